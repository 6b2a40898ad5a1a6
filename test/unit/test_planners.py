"""One planner factory for every path (hvp evaluate, tune-stop, demo and planner_node)."""
import pytest

from harvest_view_planning.errors import ConfigError
from harvest_view_planning.planners.factory import PLANNER_NAMES, make_planner, needs_arm_model


def test_every_name_builds_its_planner_and_only_rvp_needs_the_arm_model():
    built = {name: make_planner(name, seed=3) for name in PLANNER_NAMES}
    assert {name: p.name for name, p in built.items()} == {n: n for n in PLANNER_NAMES}
    assert [n for n, p in built.items() if needs_arm_model(p)] == ["rvp"]
    assert built["act"].stop and not make_planner("act", stop=False).stop


def test_a_name_outside_the_allowed_ones_is_refused_with_the_choices():
    with pytest.raises(ConfigError, match="choose act, rvp or random"):
        make_planner("expert", allowed=("act", "rvp", "random"))
    with pytest.raises(ConfigError, match="unknown planner 'nbv'"):
        make_planner("nbv")


def test_stop_overrides_reach_the_policy():
    planner = make_planner("act", stop_overrides={"done_threshold": 0.55, "done_patience": 7})
    assert (planner.config.done_threshold, planner.config.done_patience) == (0.55, 7)
