"""The in-process runner and the live ROS graph (demo.launch on a private master: sim_node,
robot_state_publisher, ik_node, planner_node, demo_node) agree on the same seeded scene."""
import math

import pytest

from harvest_view_planning.experiments.evaluate import EvalSpec, evaluate
from harvest_view_planning.ros.demo_ros import run_demo_launch


def _both(planner, tmp_path, seed=0):
    inproc = evaluate(EvalSpec(planner=planner, scenes=1, seed=seed, out=tmp_path / "inproc"), progress=False)
    ros = run_demo_launch(tmp_path / "ros", {"episodes": 1, "seed": seed, "planner": planner, "real_time_factor": 0},
                          private_master=True, echo=False, timeout_s=400)
    from harvest_view_planning.experiments.report import load_run
    return load_run(tmp_path / "inproc").rows[0], ros["rows"][0], inproc, ros["summary"]


def test_random_walk_follows_the_same_path_in_process_and_through_ros(tmp_path):
    """The random walk ignores images: both paths send the same twists, so the camera paths
    must coincide (the ROS path differs only by message timing at the IK node: where along the
    path each row is sampled)."""
    import numpy as np
    a, b, _, _ = _both("random", tmp_path)
    assert (a["seed"], a["viewpoint"], a["success"], a["steps"]) == (b["seed"], b["viewpoint"], b["success"], b["steps"])
    assert b["initial_visible_fraction"] == pytest.approx(a["initial_visible_fraction"], abs=0.02)
    # The camera paths themselves, step by step (base_link), not just their lengths.
    with np.load(tmp_path / "inproc" / "trajectories.npz") as za, np.load(tmp_path / "ros" / "trajectories.npz") as zb:
        key = f"camera_{a['seed']}"
        pa, pb = za[key], zb[key]
        np.testing.assert_allclose(za[f"target_{a['seed']}"], zb[f"target_{a['seed']}"], atol=1e-6)
    assert len(pa) == len(pb)
    # Each ROS row is tf when demo_node sees command k arrive; at real_time_factor 0 the planner
    # may send it while ik_node still executes command k-1 (a loaded machine: a step late). So
    # row k must lie within 1 cm of the in-process path between its rows k-2 and k: on the same
    # path, lagging by at most two steps, never ahead of it.
    for k, p in enumerate(pb):
        assert _distance_to_polyline(p, pa[max(0, k - 2):k + 1]) < 0.01, (k, p, pa[max(0, k - 2):k + 1])
    assert np.linalg.norm(pa[-1] - pb[-1]) < 0.01  # and both end at the same place


def _distance_to_polyline(p, points):
    """Distance (m) from point p to the polyline through ``points`` (one point: to that point)."""
    import numpy as np
    if len(points) == 1:
        return float(np.linalg.norm(p - points[0]))
    best = np.inf
    for a, b in zip(points[:-1], points[1:]):
        ab = b - a
        t = 0.0 if not np.any(ab) else float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(p - (a + t * ab))))
    return best


def test_act_reaches_the_ideal_view_in_process_and_through_ros(tmp_path):
    """Test scene 1000001 (pepper, light occlusion, viewpoint 0): the shipped ACT reaches the
    ideal view on both paths (in-process after 1.5 s, and it stops there itself at 3.0 s). Images
    differ slightly (the ROS path resizes the published 640x480 frames), so the step counts may
    too; the outcome must not."""
    a, b, sa, sb = _both("act", tmp_path, seed=1)
    assert a["seed"] == b["seed"] == 1000001 and a["viewpoint"] == b["viewpoint"]
    assert a["success"] and b["success"], (a, b)
    assert sa["success_rate"] == sb["success_rate"] == 1.0
    assert not math.isnan(b["time_s"]) and b["time_s"] <= 5.0


def test_rvp_reaches_the_ideal_view_in_process_and_through_ros(tmp_path):
    """``hvp evaluate --planner rvp --ros``: planner_node hosts the RVP-style planner (camera_info,
    joint_states, ik_status, the crop from demo_node's episode parameters), paced to the wall
    clock so its planning time passes. Test scene 1000002 (pepper, heavy occlusion, viewpoint 0):
    one planned view reaches the ideal view on both paths (published at the in-process 128x96,
    so both see the same pixels)."""
    import json

    from harvest_view_planning.cli import main
    args = ["evaluate", "--planner", "rvp", "--scenes", "1", "--seed", "2", "--occlusion", "heavy", "--json"]
    assert main(args + ["--out", str(tmp_path / "inproc")]) == 0
    assert main(args + ["--ros", "--out", str(tmp_path / "ros")]) == 0
    from harvest_view_planning.experiments.report import load_run
    a, b = load_run(tmp_path / "inproc").rows[0], load_run(tmp_path / "ros").rows[0]
    assert (a["seed"], a["viewpoint"], a["planner"]) == (b["seed"], b["viewpoint"], b["planner"]) == (1000002, 0, "rvp")
    assert a["success"] and b["success"], (a, b)
    summary = json.loads((tmp_path / "ros" / "summary.json").read_text())
    assert summary["ros"] and summary["planner"] == "rvp"


def test_the_ros_path_runs_the_validation_scenes_with_split_val(tmp_path):
    """``hvp evaluate --ros --split val``: demo.launch's split:=val, scenes from 900000, so the ROS
    path can be tuned and checked without touching the test scenes."""
    import json

    from harvest_view_planning.cli import main
    assert main(["evaluate", "--planner", "random", "--scenes", "1", "--split", "val", "--ros", "--json",
                 "--out", str(tmp_path / "ros")]) == 0
    from harvest_view_planning.experiments.report import load_run
    assert load_run(tmp_path / "ros").rows[0]["seed"] == 900000
    summary = json.loads((tmp_path / "ros" / "summary.json").read_text())
    assert summary["ros"] and summary["plan"]["split"] == "val"
