"""hvp report on evaluation folders written by the harness itself."""
import json

import pytest

from harvest_view_planning.errors import HvpError
from harvest_view_planning.experiments.evaluate import EvalSpec, evaluate
from harvest_view_planning.experiments.report import build_report, load_run, table_one


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("evals")
    out = {}
    for planner, steps in (("expert", 50), ("random", 5)):
        out[planner] = root / planner
        evaluate(EvalSpec(planner=planner, scenes=2, max_steps=steps, out=out[planner]), progress=False)
    return out


def test_table_one_has_the_papers_rows_and_the_measured_ones(folders):
    md = table_one([load_run(folders["expert"]), load_run(folders["random"])])
    assert "| paper: ACT | closed loop | 10 Hz | 3.1 s | 86.7 % (13/15) |" in md
    assert "| paper: RVP | open loop |" in md and "53.7 s" in md
    expert = next(line for line in md.splitlines() if line.startswith("| scripted expert"))
    assert "2/2 = 100%" in expert and "test seeds from 1000000" in expert
    assert "0/2 = 0%" in next(line for line in md.splitlines() if line.startswith("| random walk"))


def test_report_writes_markdown_and_pictures(folders, tmp_path):
    curve = []
    for n in (10, 25):  # curve points are evaluation folders tagged with their demonstration count
        s = json.loads((folders["expert"] / "summary.json").read_text())
        d = tmp_path / f"eval_{n}"
        d.mkdir()
        for f in ("episodes.csv", "trajectories.npz"):
            (d / f).write_bytes((folders["expert"] / f).read_bytes())
        (d / "summary.json").write_text(json.dumps({**s, "demos": n}))
        curve.append(d)
    written = build_report([folders["expert"], folders["random"]], tmp_path / "docs" / "RESULTS.md",
                           tmp_path / "docs" / "images", curve=curve, crops=[folders["expert"], folders["random"]])
    md = (tmp_path / "docs" / "RESULTS.md").read_text()
    assert "## Table I" in md and "## Success vs number of demonstrations" in md
    assert "](images/report_success_vs_time.png)" in md and "](images/report_crops.png)" in md
    # Both folders are pepper runs: a row each, named by folder; only the expert meets the target.
    assert "| pepper (random) | ? | ? | 0/2 = 0%" in md and "| pepper (expert) | ? | ? | 2/2 = 100%" in md
    assert "1 of 2 crops reach the 90 % target (pepper (expert)); best pepper (expert) 100%." in md
    for p in written["images"]:
        assert (tmp_path / "docs" / "images" / p.split("/")[-1]).stat().st_size > 10_000
    assert len(written["images"]) == 5


def test_report_refuses_a_folder_that_is_not_an_evaluation(tmp_path):
    with pytest.raises(HvpError, match="not an evaluation folder"):
        build_report([tmp_path], tmp_path / "R.md", tmp_path / "img")


def test_a_crop_evaluated_with_and_without_the_temporal_ensemble_gets_a_row_each(folders, tmp_path):
    runs = []
    for te in (False, True):
        s = json.loads((folders["expert"] / "summary.json").read_text())
        d = tmp_path / f"eval_te{int(te)}"
        d.mkdir()
        (d / "episodes.csv").write_bytes((folders["expert"] / "episodes.csv").read_bytes())
        (d / "summary.json").write_text(json.dumps({**s, "planner": "act", "temporal_ensemble": te, "demos": 50}))
        runs.append(d)
    build_report([folders["expert"]], tmp_path / "R.md", tmp_path / "img", crops=runs)
    md = (tmp_path / "R.md").read_text()
    assert "| pepper | 50 | newest chunk | 2/2 = 100%" in md and "| pepper | 50 | temporal ensemble | 2/2 = 100%" in md
    assert "newest chunk: 1 of 1 crops reach the 90 % target (pepper)" in md
    assert (tmp_path / "img" / "report_crops.png").stat().st_size > 10_000


def test_plants_that_move_further_or_later_are_named_rerun_and_kept_apart(tmp_path):
    from harvest_view_planning.experiments.report import ablation_table, commands, run_label
    runs = {}
    for name, sizes in (("default", {}), ("far_late", dict(disturbance_m=0.06, offset_start_s=1.0)),
                        ("any_time", dict(offset_start_s=(0.1, 1.5)))):
        evaluate(EvalSpec(planner="expert", scenes=1, max_steps=3, split="val", disturbance="offset",
                          out=tmp_path / name, **sizes), progress=False)
        runs[name] = load_run(tmp_path / name)
    assert runs["far_late"].summary["scenes"]["disturbance_m"] == 0.06
    assert run_label(runs["default"]).endswith("plants: offset")
    assert run_label(runs["far_late"]).endswith("plants: offset (6 cm, drifting from 1 s)")
    lines = commands(list(runs.values())).splitlines()
    assert "--disturbance offset --out" in lines[1] and "--disturbance-m" not in lines[1]
    assert "--disturbance offset --disturbance-m 0.06 --offset-start-s 1 --out" in lines[2]
    assert run_label(runs["any_time"]).endswith("plants: offset (drifting from a seeded time in 0.1–1.5 s)")
    assert runs["any_time"].summary["scenes"]["offset_start_s"] == [0.1, 1.5]
    assert "--disturbance offset --offset-start-s 0.1:1.5 --out" in lines[3]
    assert len(ablation_table(list(runs.values())).splitlines()) == 5  # a row each: not one policy's modes
    evaluate(EvalSpec(planner="expert", scenes=1, max_steps=3, split="val", disturbance="offset",
                      expert_track_target=True, out=tmp_path / "track"), progress=False)
    track = load_run(tmp_path / "track")
    assert run_label(track).endswith("following the fruit, plants: offset")
    assert commands([track]).splitlines()[1].endswith("--disturbance offset --expert-track-target --out " + str(tmp_path / "track"))


def test_a_stop_rule_override_is_in_the_command_that_reruns_it(folders, tmp_path):
    from harvest_view_planning.experiments.report import commands
    s = json.loads((folders["expert"] / "summary.json").read_text())
    d = tmp_path / "overridden"
    d.mkdir()
    for f in ("episodes.csv", "trajectories.npz"):
        (d / f).write_bytes((folders["expert"] / f).read_bytes())
    (d / "summary.json").write_text(json.dumps({**s, "stop_overrides": {"done_patience": 100, "done_threshold": 0.7}}))
    assert "--done-patience 100 --done-threshold 0.7 --out" in commands([load_run(d)])
