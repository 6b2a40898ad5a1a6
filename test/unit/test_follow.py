"""ik_node's watch on whether the arm follows its trajectories (arm/follow.py): a controller
that keeps its subscription and executes nothing is told from joint_states."""
import numpy as np
import pytest

from harvest_view_planning.arm.follow import FollowConfig, FollowWatch
from harvest_view_planning.common.liveness import NOT_FOLLOWING
from harvest_view_planning.errors import ConfigError

Q0 = np.array([0.0, -1.5, 1.5, -1.5, -1.5, 0.0])
STEP = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.02])  # one action's joint motion


def test_joint_states_a_timeout_after_a_motion_was_asked_still_where_the_arm_stood_refuse_actions():
    w = FollowWatch(FollowConfig(timeout_s=1.0, probe_s=1.0), topic="/arm_controller/command")
    assert w.measured(Q0, 10.0) == "" and w.refusal(10.0) == ""
    w.sent([Q0, Q0 + STEP], 10.0)
    w.sent([Q0 + STEP, Q0 + 2 * STEP], 10.1)  # the first ask counts, not the latest
    assert w.measured(Q0 + 1e-4, 10.99) == "" and w.refusal(10.99) == ""  # encoder noise is standing
    line = w.measured(Q0, 11.0)
    assert line.startswith(f"{NOT_FOLLOWING} /arm_controller/command: joint_states 1.0 s after")
    assert "External Control" in line and w.episodes == 1
    # Refused, but for one action a probe_s: sent all the same, to see whether the arm follows again.
    assert w.refusal(11.0) == ""  # the first probe
    assert w.refusal(11.1) == line and w.refusal(11.99) == line
    assert w.measured(Q0, 12.0) == ""  # still stuck: said once
    assert w.refusal(12.0) == "" and w.refusal(12.1) == line
    # The probe moved it: the controller is back.
    assert w.measured(Q0 + STEP, 12.2) == "the arm moves again: actions are executed again"
    assert w.refusal(12.2) == "" and w.refusal(12.3) == ""


def test_an_arm_that_follows_late_or_a_planner_that_holds_still_is_no_fault():
    w = FollowWatch(FollowConfig(timeout_s=1.0))
    w.measured(Q0, 0.0)
    w.sent([Q0, Q0 + STEP], 0.0)
    assert w.measured(Q0, 0.9) == ""
    assert w.measured(Q0 + STEP / 4, 0.95) == ""  # late, but it moved: a new standing point, nothing asked of it
    assert w.measured(Q0 + STEP / 4, 5.0) == "" and w.refusal(5.0) == ""
    # Trajectories that ask for less than twice the tolerance ask nothing (a zero twist, a hold).
    w.sent([Q0 + STEP / 4, Q0 + STEP / 4 + 0.003], 5.0)
    assert w.measured(Q0 + STEP / 4, 9.0) == "" and w.refusal(9.0) == ""


def test_forget_starts_again_and_timeout_zero_never_refuses():
    w = FollowWatch(FollowConfig(timeout_s=0.5))
    w.measured(Q0, 0.0)
    w.sent([Q0 + STEP], 0.0)
    assert w.measured(Q0, 0.5).startswith(NOT_FOLLOWING)
    w.forget()  # a clock that went back: nothing of the old clock holds
    assert w.stuck == "" and w.refusal(0.0) == ""
    off = FollowWatch(FollowConfig(timeout_s=0))
    off.measured(Q0, 0.0)
    off.sent([Q0 + STEP], 0.0)
    assert off.measured(Q0, 100.0) == "" and off.refusal(100.0) == ""


@pytest.mark.parametrize("bad", [dict(timeout_s=-1), dict(probe_s=float("nan")), dict(tolerance_rad=0),
                                 dict(timeout_s=True), dict(probe_s="1")])
def test_bad_settings_are_refused_with_their_name(bad):
    with pytest.raises(ConfigError, match=next(iter(bad))):
        FollowConfig(**bad)
