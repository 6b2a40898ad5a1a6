"""Every launch file documents its args (roslaunch --ros-args shows the docs), and every
planner_node parameter the launch files set is one planner_node reads."""
import xml.etree.ElementTree as ET
from dataclasses import fields
from pathlib import Path

import pytest

LAUNCH = sorted((Path(__file__).resolve().parents[2] / "launch").glob("*.launch"))


def test_there_are_launch_files():
    assert {p.name for p in LAUNCH} >= {"demo.launch", "planner.launch", "sim.launch", "ik.launch"}


@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_every_declared_arg_has_a_doc(path):
    root = ET.parse(path).getroot()
    declared = root.findall("arg")  # top-level: the file's own args (an include's <arg value=> passes one on)
    undocumented = [a.get("name") for a in declared if not (a.get("doc") or "").strip()]
    assert not undocumented, f"{path.name}: args without doc=: {undocumented}"


def test_planner_launch_sets_only_parameters_planner_node_reads():
    # planner_node's module imports rospy and the generated messages: without a sourced
    # workspace this fails, as it should (make test runs under env.sh), instead of skipping.
    from harvest_view_planning.ros.planner_node import PlannerNodeConfig
    root = ET.parse(next(p for p in LAUNCH if p.name == "planner.launch")).getroot()
    node = root.find("node")
    params = {p.get("name") for p in node.findall("param")}
    assert params <= {f.name for f in fields(PlannerNodeConfig)}, params - {f.name for f in fields(PlannerNodeConfig)}
    assert {"planner", "crop", "max_views", "max_steps"} <= params


def test_ik_launch_defaults_are_the_codes_limits():
    """ik.launch's speed args override config/ik.yaml: their defaults must be the limits
    MotionLimits documents (and the in-process runner uses)."""
    from harvest_view_planning.arm.motion import MotionLimits
    root = ET.parse(next(p for p in LAUNCH if p.name == "ik.launch")).getroot()
    args = {a.get("name"): a.get("default") for a in root.findall("arg")}
    params = {p.get("name"): p.get("value") for p in root.find("node").findall("param")}
    assert params["limits/max_linear_speed_mps"] == "$(arg max_linear_speed)"
    assert params["limits/max_angular_speed_rad_s"] == "$(arg max_angular_speed)"
    assert float(args["max_linear_speed"]) == MotionLimits().max_linear_speed_mps
    assert float(args["max_angular_speed"]) == MotionLimits().max_angular_speed_rad_s
