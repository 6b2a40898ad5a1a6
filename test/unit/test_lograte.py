import pytest

from harvest_view_planning.errors import ConfigError
from harvest_view_planning.common.lograte import ReasonLog, reason_key


def test_first_occurrence_then_a_count_per_period():
    log = ReasonLog(period_s=10.0)
    assert log.note("stale", "stale command: stamped 0.7 s ago", 0.0) == "stale command: stamped 0.7 s ago"
    assert [log.note("stale", "stale command", t) for t in (1.0, 2.0, 9.9)] == [None] * 3
    line = log.note("stale", "stale command: stamped 0.9 s ago", 10.0)
    assert line.startswith("stale command: stamped 0.9 s ago") and "4 more times" in line and "5 in all" in line
    assert log.note("stale", "x", 11.0) is None
    assert log.count("stale") == 6


def test_each_reason_is_its_own_line():
    log = ReasonLog()
    assert log.note("a", "A", 0.0) == "A"
    assert log.note("b", "B", 0.0) == "B"
    assert log.note("a", "A", 0.1) is None


def test_reason_key_blanks_the_values():
    a = reason_key("point 0 contains NaN or infinite values: t=0.5, positions=[nan, nan]")
    b = reason_key("point 3 contains NaN or infinite values: t=1e-3, positions=[1.0, inf]")
    assert a == b and "infinite" in a
    assert reason_key("unknown joint name(s) ['bogus']; the arm's joints") == reason_key(
        "unknown joint name(s) ['x', 'y']; the arm's joints")
    assert reason_key("stale command: stamped 0.7 s ago") != reason_key("duration must be in (0, 1.0] s, got 0")


def test_period_must_be_positive():
    with pytest.raises(ConfigError):
        ReasonLog(0)
