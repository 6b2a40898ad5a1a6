"""``hvp study``: the multi-stage experiments of the evaluation, one command each.

* ``hvp study curve``: collect the largest number of demonstrations once, train one policy on
  the first N of them for each N (10, 25, 50, 100 by default), evaluate each on the same unseen
  test scenes, and tabulate and plot success against N.
* ``hvp study crops``: for each crop, collect its own demonstrations, train, evaluate on that
  crop's unseen test scenes, and tabulate (crops.md) and plot (crops.png).

Every stage writes into its own folder and is skipped when its output is already there, so an
interrupted study resumes where it stopped (training alone takes ~20 minutes on 2 CPU cores).
Layout: ``OUT/demos`` (hvp collect), ``OUT/train_N`` (hvp train), ``OUT/eval_N`` (hvp evaluate)
for a curve; ``OUT/<crop>/{demos,train,eval}`` for crops.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..act.config import CHECKPOINT_NAME
from ..world.crops import CROP_NAMES
from ..episodes.dataset import episode_files
from ..errors import HvpError
from ..common.jsonio import dumps


def _say(msg: str) -> None:
    print(f"[study] {msg}", file=sys.stderr, flush=True)


def _collect(out: Path, crop: str, episodes: int, seed: int, workers: dict) -> None:
    from .collect import CollectSpec, collect
    have = len(episode_files(out)) if out.is_dir() else 0
    if have >= episodes:
        _say(f"{out}: {have} demonstrations already there")
        return
    _say(f"collecting {episodes} {crop} demonstrations into {out}")
    collect(CollectSpec(episodes=episodes, seed=seed, crop=crop, out=out), progress=True, **workers)


def _train(data: Path, out: Path, steps: int | None, seed: int, max_episodes: int | None) -> Path:
    ckpt = out / CHECKPOINT_NAME
    if ckpt.is_file() and (out / "metrics.json").is_file():
        _say(f"{ckpt}: already trained")
        return ckpt
    from ..act.train import train
    _say(f"training on {max_episodes or 'all'} demonstrations of {data} -> {out}")
    train(data, out, steps=steps, seed=seed, max_episodes=max_episodes, progress=True)
    return ckpt


def _evaluate(ckpt: Path, out: Path, crop: str, scenes: int, seed: int, extra: dict, workers: dict) -> dict:
    summary_path = out / "summary.json"
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text())
        if summary.get("episodes") == scenes:
            _say(f"{out}: already evaluated")
            return summary
    from .evaluate import EvalSpec, evaluate, training_seeds
    seen, _ = training_seeds("act", str(ckpt))
    _say(f"evaluating {ckpt} on {scenes} unseen {crop} scenes -> {out}")
    summary = evaluate(EvalSpec(planner="act", checkpoint=str(ckpt), scenes=scenes, seed=seed, crop=crop, out=out,
                                training_seeds=seen), **workers)
    summary.update(extra)
    summary_path.write_text(dumps(summary, indent=2) + "\n")
    return summary


def run_curve(out: str | Path, crop: str = "pepper", demos=(10, 25, 50, 100), steps: int | None = None,
              scenes: int = 100, seed: int = 0, workers: int = 1, address: str | None = None) -> dict:
    """``workers``/``address``: the collection and every evaluation on Ray workers (training
    stays one process: ``torchrun`` scales it); the same tables whatever they are."""
    out = Path(out)
    pool = {"workers": workers, "address": address}
    demos = sorted({int(n) for n in demos})
    if not demos or demos[0] < 2:
        raise HvpError(f"demonstration counts must be >= 2 (a train and a validation episode), got {demos}")
    _collect(out / "demos", crop, demos[-1], seed, pool)
    results = {}
    for n in demos:
        ckpt = _train(out / "demos", out / f"train_{n}", steps, seed, n)
        results[n] = _evaluate(ckpt, out / f"eval_{n}", crop, scenes, seed, {"demos": n}, pool)
    from .report import curve_table, load_run, plot_curve
    points = [(n, load_run(out / f"eval_{n}")) for n in demos]
    plot_curve(points, out / "curve.png")
    (out / "curve.md").write_text(curve_table(points))
    return {"out": str(out), "crop": crop, "points": {n: {k: results[n][k] for k in
                                                           ("success_rate", "success_rate_ci95", "mean_time_s",
                                                            "episodes")} for n in demos}}


def run_crops(out: str | Path, crops=CROP_NAMES, demos: int = 50, steps: int | None = None, scenes: int = 50,
              seed: int = 0, workers: int = 1, address: str | None = None) -> dict:
    """``workers``/``address`` as :func:`run_curve`."""
    out = Path(out)
    pool = {"workers": workers, "address": address}
    for c in crops:
        if c not in CROP_NAMES:
            raise HvpError(f"unknown crop {c!r}; choose from {', '.join(CROP_NAMES)}")
    results = {}
    for c in crops:
        _collect(out / c / "demos", c, demos, seed, pool)
        ckpt = _train(out / c / "demos", out / c / "train", steps, seed, demos)
        results[c] = _evaluate(ckpt, out / c / "eval", c, scenes, seed, {"demos": demos}, pool)
    from .report import crop_table, load_run, plot_crops
    runs = {c: load_run(out / c / "eval") for c in crops}
    (out / "crops.md").write_text(crop_table(runs))
    plot_crops(runs, out / "crops.png")
    return {"out": str(out), "crops": {c: {k: r[k] for k in ("success_rate", "success_rate_ci95", "mean_time_s",
                                                             "episodes")} for c, r in results.items()}}
