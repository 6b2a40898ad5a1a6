"""The demo's bookkeeping (demo.py): the episode plan, traces as evaluate rows, result files and
pictures. No ROS."""
from pathlib import Path

import numpy as np
import pytest

from harvest_view_planning.experiments.evaluate import EvalSpec
from harvest_view_planning.world.config import SceneConfig
from harvest_view_planning.experiments.demo import DemoSpec, EpisodeTrace, before_after_picture, trajectory_plot
from harvest_view_planning.experiments.evaluate import read_results, write_results
from harvest_view_planning.episodes.episode import EpisodeRunner, RunnerConfig
from harvest_view_planning.errors import HvpError
from harvest_view_planning.experiments.evaluate import episode_row, summarise
from harvest_view_planning.arm.motion import MotionExecutor


def test_the_plan_is_hvp_evaluates():
    evaluate_plan = EvalSpec(scenes=10, seed=0, crop="pepper", occlusion="mixed").scene_plan
    demo = DemoSpec(episodes=2, seed=0, first_episode=3)
    assert demo.episode_plan(0) == evaluate_plan.episode(3)
    assert demo.episode_plan(1) == evaluate_plan.episode(4)
    seed, cfg, vp = DemoSpec().episode_plan(0)
    assert (seed, cfg.occlusion, vp) == (1000000, "light", 0)
    # split:=val (hvp evaluate --ros --split val): the validation scenes, in hvp evaluate's order.
    val = EvalSpec(scenes=10, seed=0, split="val").scene_plan
    assert DemoSpec(episodes=2, first_episode=3, split="val").episode_plan(1) == val.episode(4)
    assert DemoSpec(split="val").episode_plan(0)[0] == 900000


@pytest.mark.parametrize("bad", [dict(episodes=0), dict(first_episode=-1), dict(max_steps=0), dict(crop="kiwi"),
                                 dict(occlusion="dense"), dict(density=-1), dict(split="train")])
def test_bad_specs_are_refused(bad):
    with pytest.raises(HvpError):
        DemoSpec(**bad)


def _trace(success: bool) -> EpisodeTrace:
    tr = EpisodeTrace(seed=1000003, crop="pepper", occlusion="light", viewpoint=3, planner="act", density=72,
                      max_steps=50, initial_visible_fraction=0.18)
    for k in range(4):
        t = np.eye(4)
        t[:3, 3] = [0.35 + 0.01 * k, 0.08, 0.25]
        tr.add(0.1 * k, t, np.full(6, 0.1 * k), 0.2 + 0.25 * k, success and k == 3)
    tr.compute_s = [0.004, 0.006]
    if success:
        tr.mark_ideal(0.3, 3)
        tr.mark_ideal(0.5, 5)  # only the first ideal view counts
    return tr


class _Recorder:
    """A planner that drives the camera forward: enough to get an in-process Episode."""
    name = "recorder"

    def reset(self, sim, reset):
        pass

    def act(self, obs):
        return np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])

    def done(self):
        return False


def test_trace_rows_have_exactly_the_in_process_fields(sim):
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics), RunnerConfig(max_steps=3, record_images=False))
    ep = runner.run(_Recorder(), 1000003, SceneConfig(crop="pepper", occlusion="light"), 0, 72)
    assert list(episode_row(_trace(True).to_episode())) == list(episode_row(ep))


def test_trace_row_values():
    row = episode_row(_trace(True).to_episode())
    assert row["success"] and row["time_s"] == pytest.approx(0.3) and row["steps"] == 3
    assert row["path_length_m"] == pytest.approx(0.03)
    assert row["joint_travel_rad"] == pytest.approx(6 * 0.3)
    assert row["initial_visible_fraction"] == pytest.approx(0.18)
    assert row["final_visible_fraction"] == pytest.approx(0.95)
    assert row["wall_time_per_step_s"] == pytest.approx(0.005)
    fail = episode_row(_trace(False).to_episode())
    assert not fail["success"] and np.isnan(fail["time_s"]) and fail["steps"] == 3


def test_a_trace_that_ran_on_is_judged_on_its_stop_as_the_runner_judges_it():
    tr = _trace(True)  # first ideal view after 3 commands, at the last row
    tr.run_on, tr.stopped, tr.stop_step, tr.time_to_stop_s = True, True, 3, 0.4
    row = episode_row(tr.to_episode())
    assert row["success"] and row["stopped"] and row["stopped_at_ideal"] and row["time_to_stop_s"] == pytest.approx(0.4)
    tr.add(0.4, np.eye(4), np.zeros(6), 0.5, False)  # the view after its last motion is not ideal
    row = episode_row(tr.to_episode())
    assert row["success"] and not row["stopped_at_ideal"] and row["steps"] == 4  # ran on: every command counts
    never = _trace(True)
    never.run_on = True
    assert not episode_row(never.to_episode())["stopped_at_ideal"]


def test_results_round_trip(tmp_path):
    rows = [episode_row(_trace(s).to_episode()) for s in (True, False)]
    summary = summarise(rows)
    write_results(tmp_path, rows, {"planner": "act", **summary})
    back, s = read_results(tmp_path)
    assert [r["success"] for r in back] == [True, False]
    assert back[0]["seed"] == 1000003 and back[0]["time_s"] == pytest.approx(0.3) and np.isnan(back[1]["time_s"])
    assert s["successes"] == 1 and s["median_time_s"] == pytest.approx(0.3)


def test_pictures(tmp_path):
    row = episode_row(_trace(True).to_episode())
    img = np.full((240, 320, 3), 90, np.uint8)
    pic = before_after_picture(img, img, row)
    assert pic.shape[0] > 288 and pic.shape[1] > 2 * 384 and pic.dtype == np.uint8
    tr = _trace(True)
    tr.target_position = np.array([0.65, 0.06, 0.22])
    path = trajectory_plot([tr, _trace(False)], tmp_path / "trajectories.png")
    assert path.stat().st_size > 10000


def test_hvp_demo_in_process_runs_act_as_hvp_evaluate_does(tmp_path, capsys):
    """``hvp demo --in-process``: every crop's initial view, then the shipped ACT policy through
    evaluate()'s own loop (the same rows as ``hvp evaluate``), a before/after picture each."""
    import json

    from harvest_view_planning.cli import main
    from harvest_view_planning.world.crops import CROP_NAMES
    from harvest_view_planning.experiments.evaluate import evaluate
    assert main(["demo", "--in-process", "--episodes", "1", "--out", str(tmp_path), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((tmp_path / "summary.json").read_text())
    assert [s["crop"] for s in printed["scenes"]] == list(CROP_NAMES)
    assert (tmp_path / "crops.png").is_file() and all(Path(s["files"]["panel"]).is_file() for s in printed["scenes"])
    (row,) = printed["act_episodes"]
    assert Path(row.pop("picture")) == tmp_path / "act" / "episode_00_scene_1000000.png"
    assert (tmp_path / "act" / "episode_00_scene_1000000.png").is_file()
    evaluated = evaluate(EvalSpec(planner="act", scenes=1, max_steps=50, out=tmp_path / "eval"), progress=False)
    rows, _ = read_results(tmp_path / "eval")
    assert evaluated["episodes"] == 1
    assert {k: v for k, v in row.items() if k != "wall_time_per_step_s"} == {
        k: v for k, v in rows[0].items() if k != "wall_time_per_step_s"}


def test_a_new_demo_run_removes_the_last_runs_results_and_nothing_else(tmp_path):
    from harvest_view_planning.experiments.demo import clear_demo_results
    old = ["summary.json", "episodes.csv", "trajectories.png", "trajectories.npz", "episode_00_scene_1000001.png",
           "episode_03_scene_1000003.png"]
    kept = ["roslaunch.log", "notes.txt", "my_picture.png"]
    for name in old + kept:
        (tmp_path / name).write_text("x")
    gone = clear_demo_results(tmp_path)
    assert sorted(p.name for p in gone) == sorted(old)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept)


def test_hvp_demo_reports_both_success_figures_and_the_faults(tmp_path):
    """`hvp demo`'s closing lines, from the files demo_node writes (read back as the CLI reads
    them): each episode's reach and its own stop, the count stopped in an ideal view, and the
    faulted episode named, not judged."""
    from harvest_view_planning.cli import demo_report
    stopped = _trace(True)
    stopped.run_on, stopped.stopped, stopped.stop_step, stopped.time_to_stop_s = True, True, 3, 0.4
    missed = _trace(False)
    missed.run_on = True
    faulted = _trace(False)
    faulted.run_on, faulted.fault = True, "ik_node lost the arm's controller in the episode: \"no controller ...\""
    rows = [episode_row(t.to_episode()) for t in (stopped, missed, faulted)]
    write_results(tmp_path, rows, {"planner": "act", "run_on": True, **summarise(rows)})  # as demo_node writes it
    back, summary = read_results(tmp_path)
    lines = demo_report({"rows": back, "summary": summary, "wall_time_s": 12.0})
    assert "ideal view after 0.3 s; stopped itself at 0.4 s, in an ideal view" in lines[0]
    assert "no ideal view; did not stop itself" in lines[1]
    assert "FAULT, not judged: ik_node lost the arm's controller" in lines[2]
    assert ("1/2 episodes reached the ideal view" in lines[3] and "1/2 stopped themselves in an ideal view (mean 0.40 s)" in lines[3]
            and "1 more cut short by a fault of the graph (not judged)" in lines[3])
    summary["run_on"] = False  # ended at the first ideal view: the stop was not judged
    assert "stopped" not in " ".join(demo_report({"rows": back, "summary": summary, "wall_time_s": 1.0}))
