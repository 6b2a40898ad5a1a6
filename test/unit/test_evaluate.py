import csv
import json

import numpy as np
import pytest

from harvest_view_planning.world.config import TEST_SEED_OFFSET
from harvest_view_planning.errors import HvpError
from harvest_view_planning.experiments.evaluate import EvalSpec, evaluate, summarise, wilson_interval


def test_wilson_interval_on_known_values():
    lo, hi = wilson_interval(13, 15)
    assert lo == pytest.approx(0.621, abs=1e-3) and hi == pytest.approx(0.963, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0


def test_summary_of_hand_made_episode_logs():
    rows = [dict(crop="pepper", success=True, time_s=1.0, steps=10, path_length_m=0.1, joint_travel_rad=1.0,
                 ik_failures=0, wall_time_per_step_s=0.01),
            dict(crop="pepper", success=False, time_s=float("nan"), steps=50, path_length_m=0.3, joint_travel_rad=3.0,
                 ik_failures=2, wall_time_per_step_s=0.01),
            dict(crop="apple", success=True, time_s=3.0, steps=30, path_length_m=0.2, joint_travel_rad=2.0,
                 ik_failures=0, wall_time_per_step_s=0.01)]
    s = summarise(rows)
    assert s["success_rate"] == pytest.approx(2 / 3) and s["mean_time_s"] == 2.0 and s["median_time_s"] == 2.0
    assert s["mean_steps"] == 30 and s["ik_failures"] == 2
    assert s["per_crop"] == {"apple": {"success_rate": 1.0, "episodes": 1}, "pepper": {"success_rate": 0.5, "episodes": 2}}


def test_evaluation_runs_on_test_scenes_and_writes_its_files(tmp_path):
    summary = evaluate(EvalSpec(planner="random", scenes=2, max_steps=3, out=tmp_path), progress=False)
    assert summary["episodes"] == 2 and summary["density"] == 72
    rows = list(csv.DictReader(open(tmp_path / "episodes.csv")))
    assert [int(r["seed"]) for r in rows] == [TEST_SEED_OFFSET, TEST_SEED_OFFSET + 1]
    assert json.loads((tmp_path / "summary.json").read_text())["planner"] == "random"


def test_evaluation_refuses_training_scenes():
    with pytest.raises(HvpError, match="training data"):
        evaluate(EvalSpec(planner="random", scenes=1, max_steps=1, training_seeds={TEST_SEED_OFFSET}), progress=False)


def test_evaluating_a_checkpoint_on_its_training_scenes_is_refused(tmp_path, capsys):
    """End to end through `hvp evaluate`: the scenes a checkpoint says it trained on (its
    extra.train_seeds) are refused, in-process and with --ros (before any graph starts); the
    same checkpoint still runs on scenes it has not seen."""
    from harvest_view_planning.act.policy import load_checkpoint, save_checkpoint
    from harvest_view_planning.act.shipped import shipped_checkpoint
    from harvest_view_planning.cli import main
    policy = load_checkpoint(shipped_checkpoint())
    seen = save_checkpoint(tmp_path / "seen.pt", policy, extra={**policy.extra, "train_seeds": [TEST_SEED_OFFSET + 1]})
    run = ["evaluate", "--planner", "act", "--checkpoint", str(seen), "--max-steps", "1", "--occlusion", "medium"]
    assert main([*run, "--scenes", "1", "--out", str(tmp_path / "unseen")]) == 0  # scene 1000000: not trained on
    capsys.readouterr()
    for ros in ([], ["--ros"]):
        assert main([*run, "--scenes", "2", "--out", str(tmp_path / "seen"), *ros]) == 1, ros
        err = capsys.readouterr().err
        assert f"scene {TEST_SEED_OFFSET + 1} is in the checkpoint's training data; evaluation refuses it" in err, (ros, err)


def test_markdown_table_of_a_summary():
    from harvest_view_planning.experiments.evaluate import markdown_table
    rows = [dict(crop="pepper", success=True, time_s=1.5, steps=15, path_length_m=0.1, joint_travel_rad=1.0,
                 ik_failures=0, wall_time_per_step_s=0.004, stopped=True, stopped_at_ideal=True, time_to_stop_s=1.7),
            dict(crop="apple", success=False, time_s=float("nan"), steps=50, path_length_m=0.3, joint_travel_rad=3.0,
                 ik_failures=1, wall_time_per_step_s=0.006, stopped=True, stopped_at_ideal=False,
                 time_to_stop_s=2.0)]
    summary = summarise(rows)
    assert summary["stopped"] == 2 and summary["stopped_at_ideal"] == 1 and summary["mean_time_to_stop_s"] == 1.7
    md = markdown_table({"planner": "act", **summary})
    assert ("| act | 2 | 1/2 = 50% (9%–91%) | 1.50 s / 1.50 s | 1/2 = 50% (9%–91%), 1.70 s | 32.5 | 0.20 m | 2.0 rad "
            "| 1 | 5.0 ms |") in md
    assert "| apple | 1 | 0% |" in md and "| pepper | 1 | 100% |" in md


def test_the_expert_through_the_harness_succeeds_on_three_scenes(tmp_path):
    summary = evaluate(EvalSpec(planner="expert", scenes=3, out=tmp_path), progress=False)
    assert summary["successes"] == 3 and summary["ik_failures"] == 0
    # the episode ran on after the first ideal view and the expert's own stop ended it, in an ideal view
    assert summary["run_on"] and summary["stopped_at_ideal"] == 3
    rows = list(csv.DictReader(open(tmp_path / "episodes.csv")))
    assert all(int(r["stop_step"]) >= int(r["success_step"]) for r in rows)
    assert 0 < summary["mean_time_s"] <= 5.0
    traj = np.load(tmp_path / "trajectories.npz")
    assert traj[f"camera_{TEST_SEED_OFFSET}"].shape[1] == 3
    assert (tmp_path / "summary.md").read_text().startswith("| planner |")


def test_every_crop_meets_every_occlusion_level_with_crop_all():
    """--crop all --occlusion mixed: each of the nine crops gets light, medium and heavy scenes
    in equal numbers (crop and level in turn together gave each crop a single level)."""
    from collections import Counter

    from harvest_view_planning.world.crops import CROP_NAMES
    plan = EvalSpec(scenes=27 * 2, crop="all").scene_plan
    pairs = Counter((plan.episode(i)[1].crop, plan.episode(i)[1].occlusion) for i in range(54))
    assert set(pairs) == {(c, o) for c in CROP_NAMES for o in ("light", "medium", "heavy")}
    assert set(pairs.values()) == {2}
    # one crop: the levels in turn as before (the pepper figures' plan is unchanged)
    one = EvalSpec(scenes=6, crop="pepper").scene_plan
    assert [one.episode(i)[1].occlusion for i in range(6)] == ["light", "medium", "heavy"] * 2
