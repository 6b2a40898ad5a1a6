"""planner.launch's and ik.launch's use_sim_time: true or false sets /use_sim_time, the default
(keep) leaves it to whoever else sets it (sim.launch in demo.launch), and replay.launch runs the
planner on the bag's clock. Read as roslaunch reads the files, nothing started."""
from pathlib import Path

import pytest
import roslaunch.config

LAUNCH = Path(__file__).resolve().parents[2] / "launch"


def params(name: str, *argv: str) -> dict:
    return {k: p.value for k, p in load(name, *argv).params.items()}


def load(name: str, *argv: str):
    return roslaunch.config.load_config_default([(str(LAUNCH / name), list(argv))], None, assign_machines=False)


@pytest.mark.parametrize("name", ["planner.launch", "ik.launch"])
def test_use_sim_time_arg_sets_the_parameter_or_leaves_it(name):
    assert params(name, "use_sim_time:=true")["/use_sim_time"] is True
    assert params(name, "use_sim_time:=false")["/use_sim_time"] is False
    assert "/use_sim_time" not in params(name)


def test_demo_launch_keeps_sim_launchs_clock():
    assert params("demo.launch")["/use_sim_time"] is True


def test_replay_launch_plays_the_bag_on_its_clock_into_the_planner():
    config = load("replay.launch", "bag:=/data/run.bag")
    assert config.params["/use_sim_time"].value is True
    play = next(n for n in config.nodes if n.name == "play")
    args = play.args.split()
    assert "--clock" in args and "--bags=/data/run.bag" in args and "--pause" not in args
    assert args[args.index("--topics") + 1:] == ["/camera/color/image_raw", "/camera/aligned_depth_to_color/image_raw",
                                                 "/tf", "/tf_static"]
    assert {n.name for n in config.nodes} == {"play", "planner_node"}
    assert config.params["/planner_node/ik_timeout_s"].value == 0
