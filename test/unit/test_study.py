"""hvp study: collect -> train -> evaluate, resumable, on a tiny budget (the stages are real)."""
import json

from harvest_view_planning.experiments.study import run_crops, run_curve


def test_curve_study_runs_every_stage_and_resumes(tmp_path, capsys):
    out = tmp_path / "curve"
    result = run_curve(out, "pepper", demos=(2, 3), steps=4, scenes=1, seed=0)
    assert set(result["points"]) == {2, 3}
    assert len(list((out / "demos").glob("episode_*.hdf5"))) == 3
    for n in (2, 3):
        summary = json.loads((out / f"eval_{n}" / "summary.json").read_text())
        assert summary["demos"] == n and summary["episodes"] == 1
        metrics = json.loads((out / f"train_{n}" / "metrics.json").read_text())
        assert metrics["episodes"]["loaded"] == n
    assert (out / "curve.png").stat().st_size > 10_000 and "| 3 |" in (out / "curve.md").read_text()
    capsys.readouterr()
    run_curve(out, "pepper", demos=(2, 3), steps=4, scenes=1, seed=0)  # everything there: all skipped
    err = capsys.readouterr().err
    assert "already trained" in err and "already evaluated" in err and "demonstrations already there" in err


def test_crops_study_trains_one_policy_per_crop(tmp_path):
    result = run_crops(tmp_path / "crops", crops=("tomato",), demos=2, steps=3, scenes=1, seed=0)
    assert list(result["crops"]) == ["tomato"]
    summary = json.loads((tmp_path / "crops" / "tomato" / "eval" / "summary.json").read_text())
    assert summary["per_crop"] == {"tomato": {"success_rate": summary["success_rate"], "episodes": 1}}
    assert "| tomato |" in (tmp_path / "crops" / "crops.md").read_text()
    assert (tmp_path / "crops" / "crops.png").stat().st_size > 10_000
