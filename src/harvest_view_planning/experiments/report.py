"""``hvp report``: the paper's Table I for this project's planners beside the paper's figures,
success per crop, the success-vs-demonstrations curve, and pictures, from evaluation folders.

Every number comes from an ``hvp evaluate`` (or ``hvp study``) output folder: its summary.json,
episodes.csv and trajectories.npz. Nothing is typed in except the paper's own figures.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..act.config import CHECKPOINT_NAME
from ..world.config import TEST_SEED_OFFSET, VAL_SEED_OFFSET
from ..world.disturbance import DISTURBANCE_M, OFFSET_START_S
from ..errors import HvpError
from .evaluate import read_results

# Li & Kasaei, Table I (15 occluded test scenes, pepper): what they report.
PAPER = {
    "act": {"control": "closed loop", "rate": "10 Hz", "time_s": 3.1, "success": "86.7 % (13/15)"},
    "rvp": {"control": "open loop", "rate": "one plan per view", "time_s": 53.7, "success": "almost always (not given)"},
}
CONTROL = {"act": ("closed loop", "10 Hz"), "rvp": ("open loop", "one plan per view"),
           "expert": ("closed loop (privileged)", "10 Hz"), "random": ("random walk", "10 Hz")}
LABELS = {"act": "ACT (ours)", "rvp": "RVP-style (ours)", "expert": "scripted expert (upper bound)",
          "random": "random walk (lower bound)"}
COLOURS = {"act": "tab:blue", "rvp": "tab:orange", "expert": "tab:green", "random": "tab:gray"}


@dataclass
class EvalRun:
    folder: Path
    summary: dict
    rows: list[dict]
    trajectories: dict

    @property
    def planner(self) -> str:
        return self.summary["planner"]


def load_run(folder: str | Path) -> EvalRun:
    folder = Path(folder)
    summary_path, csv_path = folder / "summary.json", folder / "episodes.csv"
    if not summary_path.is_file() or not csv_path.is_file():
        raise HvpError(f"{folder} is not an evaluation folder (no summary.json / episodes.csv); "
                       f"make one with `hvp evaluate ... --out {folder}`")
    rows, summary = read_results(folder)
    if summary.get("planner") == "act" and ("temporal_ensemble" not in summary or "demos" not in summary):
        for key, value in _checkpoint_facts(summary.get("checkpoint")).items():
            summary.setdefault(key, value)  # folders written before evaluate recorded them
    traj_path = folder / "trajectories.npz"
    trajectories = dict(np.load(traj_path)) if traj_path.is_file() else {}
    return EvalRun(folder, summary, rows, trajectories)


def _checkpoint_facts(checkpoint: str | None) -> dict:
    """How the checkpoint acts (temporal ensemble or not) and how many demonstrations trained
    it, read from the checkpoint itself; {} when it is not there."""
    if not checkpoint or not Path(checkpoint).is_file():
        return {}
    from ..common.torchfiles import load_weights_only
    try:
        payload = load_weights_only(checkpoint)
        extra = payload.get("extra") or {}
        count = [len(v) if isinstance(v, list) else int(v) for v in (extra["train_episodes"], extra["val_episodes"])]
        return {"temporal_ensemble": bool(payload["config"]["temporal_ensemble"]), "demos": sum(count)}
    except Exception:  # a foreign or older file: the report just shows less
        return {}


def _crop_of(label: str) -> str:
    """A per-crop row's crop: "tomato, newest chunk" -> "tomato"."""
    for setting in ("newest chunk", "temporal ensemble"):
        label = label.removesuffix(f", {setting}")
    return label


def _actions(summary: dict) -> str:
    te = summary.get("temporal_ensemble")
    return "?" if te is None else ("temporal ensemble" if te else "newest chunk")


def _fmt(v, fmt: str, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    return format(v, fmt) + unit


def run_label(run: EvalRun) -> str:
    """The planner, and for ACT its checkpoint and how it acts: "ACT (ours, pepper50, newest chunk)"."""
    s = run.summary
    label = LABELS.get(run.planner, run.planner)
    if run.planner == "act" and s.get("checkpoint"):
        c = Path(s["checkpoint"])
        label = f"ACT (ours, {c.name if c.name != CHECKPOINT_NAME else c.parent.name})"
    if run.planner == "act" and s.get("temporal_ensemble") is not None:
        label = f"{label[:-1]}, {_actions(s)})"
    if s.get("ablation"):
        label = f"{label}, {s['ablation']}"
    if s.get("expert_track_target"):
        label = f"{label}, following the fruit"
    if s.get("disturbance", "none") != "none":
        label = f"{label}, plants: {_plants(s)}"
    return label


#: hvp evaluate's flag for each stop-rule override a summary records (its stop_overrides)
STOP_FLAGS = {"done_threshold": "--done-threshold", "done_patience": "--done-patience",
              "done_max_twist": "--done-max-twist", "done_run_on": "--done-run-on",
              "refusal_backoff": "--refusal-backoff", "refusal_hold_steps": "--refusal-hold",
              "creep_floor_mps": "--creep-floor"}


def _sizes(s: dict) -> tuple:
    """(how far the plants move, when the target starts to drift: seconds or a (lo, hi) range) of a
    summary, each None where it is the default (older summaries record neither)."""
    sc = s.get("scenes", {})
    size, start = float(sc.get("disturbance_m", DISTURBANCE_M)), sc.get("offset_start_s", OFFSET_START_S)
    start = tuple(float(v) for v in start) if isinstance(start, (list, tuple)) else float(start)
    return ((None if abs(size - DISTURBANCE_M) < 1e-9 else size),
            (None if isinstance(start, float) and abs(start - OFFSET_START_S) < 1e-9 else start))


def _start_flag(start) -> str:
    """--offset-start-s's value for a start of _sizes: 1 or 0.1:1.5."""
    return ":".join(f"{v:g}" for v in start) if isinstance(start, tuple) else f"{start:g}"


def _plants(s: dict) -> str:
    """How the plants of a summary's scenes move: its disturbance, and its size where not the default."""
    kind, (size, start) = s.get("disturbance", "none"), _sizes(s)
    drift = ([] if "offset" not in kind or start is None else
             [f"drifting from a seeded time in {start[0]:g}–{start[1]:g} s"] if isinstance(start, tuple)
             else [f"drifting from {start:g} s"])
    extra = ([f"{size * 100:g} cm"] if size is not None else []) + drift
    return kind + (f" ({', '.join(extra)})" if extra else "")


def _stopped(s: dict) -> str:
    """The stopped-at-ideal figure of a summary, or why there is none."""
    if "stopped_at_ideal" not in s:
        return "not measured (older run)"
    if not s.get("run_on", True):
        return "not measured (ends at the first ideal view)"
    lo, hi = s.get("stopped_at_ideal_ci95", [0.0, 0.0])
    return (f"{s['stopped_at_ideal']}/{s['episodes']} = {s['stopped_at_ideal_rate']:.0%} (95 % CI {lo:.0%}–{hi:.0%}), "
            f"{_fmt(s.get('mean_time_to_stop_s'), '.2f', ' s')}")


def table_one(runs: list[EvalRun]) -> str:
    """The paper's Table I (control type, control frequency, average time, success rate), with
    this project's rows measured on its own unseen scenes, plus path, joint travel and scenes."""
    lines = ["| method | control type | control frequency | average time to ideal view | success rate (reached) | "
             "stopped at ideal, mean time | camera path | joint travel | IK refusals per episode | scenes |",
             "| --- | --- | --- | ---: | --- | --- | ---: | ---: | ---: | --- |"]
    for key in ("act", "rvp"):
        p = PAPER[key]
        lines.append(f"| paper: {key.upper()} | {p['control']} | {p['rate']} | {p['time_s']} s | {p['success']} "
                     f"| not reported | | | | 15 (paper's) |")
    for run in runs:
        s = run.summary
        control, rate = CONTROL.get(run.planner, ("?", "?"))
        lo, hi = s["success_rate_ci95"]
        scenes = s.get("scenes", {})
        crop = scenes.get('crop', '')
        where = (f"{s['episodes']} unseen {'scenes of the nine crops' if crop == 'all' else crop} "
                 f"({s.get('split', 'test')} seeds from {scenes.get('first_seed', '?')})")
        lines.append(f"| {run_label(run)} | {control} | {rate} | "
                     f"{_fmt(s['mean_time_s'], '.2f', ' s')} (median {_fmt(s['median_time_s'], '.2f', ' s')}) | "
                     f"{s['successes']}/{s['episodes']} = {s['success_rate']:.0%} (95 % CI {lo:.0%}–{hi:.0%}) | "
                     f"{_stopped(s)} | "
                     f"{_fmt(s['mean_path_length_m'], '.2f', ' m')} | {_fmt(s['mean_joint_travel_rad'], '.1f', ' rad')} "
                     f"| {s['ik_failures'] / max(s['episodes'], 1):.2f} | {where} |")
    return "\n".join(lines) + "\n"


def commands(runs: list[EvalRun]) -> str:
    """The hvp evaluate command behind each row, from its summary."""
    out = []
    for run in runs:
        s, sc = run.summary, run.summary.get("scenes", {})
        ckpt = ""
        if s.get("checkpoint"):
            c = Path(s["checkpoint"])
            ckpt = f" --checkpoint {os.path.relpath(c) if c.is_absolute() and Path.cwd() in c.parents else c}"
        ens = "" if s.get("temporal_ensemble") is None else f" --temporal-ensemble {'on' if s['temporal_ensemble'] else 'off'}"
        split = s.get("split", "test")
        offset = {"val": VAL_SEED_OFFSET}.get(split, TEST_SEED_OFFSET)
        size, start = _sizes(s)
        extra = ((f" --split {split}" if split != "test" else "") + (f" --ablate {s['ablation']}" if s.get("ablation") else "")
                 + (f" --disturbance {s['disturbance']}" if s.get("disturbance", "none") != "none" else "")
                 + (f" --disturbance-m {size:g}" if size is not None else "")
                 + (f" --offset-start-s {_start_flag(start)}" if start is not None else "")
                 + (" --expert-track-target" if s.get("expert_track_target") else "")
                 + "".join(f" {STOP_FLAGS[k]} {v:g}" for k, v in s.get("stop_overrides", {}).items() if k in STOP_FLAGS))
        out.append(f"hvp evaluate --planner {s['planner']}{ckpt}{ens} --scenes {s['episodes']} "
                   f"--seed {int(sc.get('first_seed', offset)) - offset} --crop {sc.get('crop', 'pepper')}{extra} "
                   f"--out {run.folder}")
    return "```\n" + "\n".join(out) + "\n```\n"


def crop_table(runs: dict[str, EvalRun]) -> str:
    """Per-crop results of ``hvp study crops``: one policy per crop, its own demonstrations."""
    lines = ["| crop | demos | actions | success (95 % CI) | mean time | joint travel | scenes |",
             "| --- | ---: | --- | --- | ---: | ---: | ---: |"]
    order = list(dict.fromkeys(_crop_of(k) for k in runs))  # a crop's rows together
    for crop, run in sorted(runs.items(), key=lambda kv: order.index(_crop_of(kv[0]))):
        s = run.summary
        lo, hi = s["success_rate_ci95"]
        lines.append(f"| {_crop_of(crop)} | {s.get('demos', '?')} | {_actions(s)} | {s['successes']}/{s['episodes']} = {s['success_rate']:.0%} "
                     f"({lo:.0%}–{hi:.0%}) | {_fmt(s['mean_time_s'], '.2f', ' s')} | "
                     f"{_fmt(s['mean_joint_travel_rad'], '.1f', ' rad')} | {s['episodes']} |")
    return "\n".join(lines) + "\n"


def curve_table(points: list[tuple[int, EvalRun]]) -> str:
    lines = ["| demonstrations | actions | success (95 % CI) | mean time | IK refusals | scenes |",
             "| ---: | --- | --- | ---: | ---: | ---: |"]
    for n, run in points:
        s = run.summary
        lo, hi = s["success_rate_ci95"]
        lines.append(f"| {n} | {_actions(s)} | {s['successes']}/{s['episodes']} = {s['success_rate']:.0%} ({lo:.0%}–{hi:.0%}) | "
                     f"{_fmt(s['mean_time_s'], '.2f', ' s')} | {s['ik_failures']} | {s['episodes']} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- pictures
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path)
    _plt().close(fig)
    return path


def plot_success_vs_time(runs: list[EvalRun], path: Path) -> Path:
    """Fraction of episodes at the ideal view by simulated time (a survival curve)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=110)
    t_max = 1.0
    for run in runs:
        times = np.array([r["time_s"] for r in run.rows if r["success"]], float)
        n = len(run.rows)
        t_max = max(t_max, float(times.max()) if len(times) else 0.0)
        ts = np.sort(times)
        ax.step(np.concatenate([[0.0], ts]), np.arange(len(ts) + 1) / n, where="post",
                color=COLOURS.get(run.planner), label=f"{run_label(run)}: {len(ts)}/{n}")
    ax.axvline(5.0, color="k", lw=0.8, ls=":")
    ax.text(5.0, 1.0, " 5 s = 50 steps at 10 Hz", fontsize=8, va="top")
    ax.set_xscale("symlog", linthresh=5.0, linscale=2.0)
    ax.set_xlim(0, max(6.0, t_max * 1.1))
    ticks = [t for t in (0, 1, 2, 3, 4, 5, 10, 20, 50, 100) if t <= max(6.0, t_max * 1.1)]
    ax.set_xticks(ticks)
    ax.set_xticklabels([str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("simulated time since the first command, s (linear to 5 s, log beyond)")
    ax.set_ylabel("fraction of episodes at the ideal view")
    splits = {r.summary.get("split", "test") for r in runs}
    where = {frozenset({"test"}): "the unseen test scenes", frozenset({"val"}): "the validation scenes"}
    ax.set_title(f"Success vs time on {where.get(frozenset(splits), 'unseen scenes (test and val)')}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def plot_time_distribution(runs: list[EvalRun], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.8), dpi=110)
    data, labels = [], []
    for run in runs:
        times = [r["time_s"] for r in run.rows if r["success"]]
        if times:
            data.append(times)
            labels.append(f"{run_label(run)}\n(n={len(times)})")
    if data:
        parts = ax.boxplot(data, orientation="horizontal", tick_labels=labels, showmeans=True, patch_artist=True)
        for patch, run in zip(parts["boxes"], [r for r in runs if any(x["success"] for x in r.rows)]):
            patch.set_facecolor(COLOURS.get(run.planner, "white"))
            patch.set_alpha(0.5)
    ax.axvline(PAPER["act"]["time_s"], color="tab:blue", ls="--", lw=1)
    ax.text(PAPER["act"]["time_s"], ax.get_ylim()[1], " paper ACT 3.1 s", color="tab:blue", fontsize=8, va="top")
    ax.set_xscale("log")
    ticks = [0.5, 1, 2, 3, 5, 10, 20, 50, 100]
    lo_t = min(min(d) for d in data) if data else 0.5
    hi_t = max(max(d) for d in data) if data else 5
    ticks = [t for t in ticks if lo_t / 1.5 <= t <= hi_t * 1.5]
    ax.set_xticks(ticks)
    ax.set_xticklabels([str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("simulated s to the ideal view (successes), log scale; triangle = mean")
    ax.set_title("Time distribution")
    ax.grid(alpha=0.3, axis="x")
    return _save(fig, path)


def plot_trajectories(runs: list[EvalRun], path: Path, n: int = 3) -> Path:
    """Camera paths of the same scenes under each planner, seen from above and from the side,
    centred on the fruit."""
    plt = _plt()
    with_traj = [r for r in runs if r.trajectories]  # older folders have none
    seeds = sorted({int(k.split("_")[1]) for r in with_traj for k in r.trajectories if k.startswith("camera_")})
    shared = [s for s in seeds if all(f"camera_{s}" in r.trajectories for r in with_traj)][:n]
    if not shared:
        raise HvpError("no trajectories.npz shared by the evaluation folders; re-run hvp evaluate with --out")
    fig, axes = plt.subplots(2, len(shared), figsize=(4.2 * len(shared), 7.2), dpi=110, squeeze=False)
    for j, seed in enumerate(shared):
        for run in with_traj:
            target = run.trajectories[f"target_{seed}"]
            p = run.trajectories[f"camera_{seed}"] - target
            row = next((r for r in run.rows if int(r["seed"]) == seed), {})
            ok = "ideal" if row.get("success") else "not reached"
            label = f"{run_label(run)} ({ok})"
            for i, (a, b, names) in enumerate(((0, 1, ("x", "y")), (0, 2, ("x", "z")))):
                ax = axes[i, j]
                ax.plot(p[:, a], p[:, b], "-", color=COLOURS.get(run.planner), lw=1.4, label=label if i == 0 else None)
                ax.plot(p[0, a], p[0, b], "o", color=COLOURS.get(run.planner), ms=4)
                ax.plot(p[-1, a], p[-1, b], "*", color=COLOURS.get(run.planner), ms=9)
                ax.set_xlabel(f"{names[0]} from the fruit, m (base_link)")
                ax.set_ylabel(f"{names[1]} from the fruit, m")
        for i in range(2):
            axes[i, j].plot(0, 0, "o", color="crimson", ms=10, alpha=0.6)
            axes[i, j].set_aspect("equal", adjustable="datalim")
            axes[i, j].grid(alpha=0.3)
        axes[0, j].set_title(f"scene {seed}: top view")
        axes[1, j].set_title("side view")
        axes[0, j].legend(fontsize=7, loc="best")
    fig.suptitle("Camera paths (dot = start, star = end, red = fruit)")
    return _save(fig, path)


def plot_curve(points: list[tuple[int, EvalRun]], path: Path) -> Path:
    """Success against demonstrations, one line per way of acting (newest chunk, ensemble)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=110)
    ns = sorted({n for n, _ in points})
    styles = {"newest chunk": ("o-", "tab:blue"), "temporal ensemble": ("s--", "tab:cyan"), "?": ("o-", "tab:blue")}
    for setting in dict.fromkeys(_actions(r.summary) for _, r in points):
        series = sorted((n, r) for n, r in points if _actions(r.summary) == setting)
        xs = [n for n, _ in series]
        rates = np.array([r.summary["success_rate"] for _, r in series])
        ci = np.array([r.summary["success_rate_ci95"] for _, r in series])
        fmt, colour = styles.get(setting, ("o-", "tab:blue"))
        label = "ACT, this project" + (f", {setting}" if setting != "?" else "") + " (95 % CI)"
        ax.errorbar(xs, 100 * rates, yerr=100 * np.vstack([rates - ci[:, 0], ci[:, 1] - rates]), fmt=fmt, capsize=4,
                    color=colour, label=label)
    ax.axhline(86.7, color="tab:blue", ls="--", lw=1, label="paper: ACT, 50 demos (15 scenes)")
    ax.axhline(95, color="k", ls=":", lw=1, label="target 95 %")
    ax.set_xscale("log")
    ax.set_xticks(ns)
    ax.set_xticklabels([str(n) for n in ns])
    ax.set_ylim(0, 100)
    ax.set_xlabel("pepper demonstrations")
    ax.set_ylabel("success on unseen scenes, %")
    ax.set_title(f"Success vs number of demonstrations ({points[0][1].summary['episodes']} test scenes each)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def plot_crops(runs: dict[str, EvalRun], path: Path) -> Path:
    """Success per crop with its 95 % interval, against the paper's ACT figure and the target;
    side-by-side bars where a crop was evaluated both with and without the temporal ensemble."""
    plt = _plt()
    crops = list(dict.fromkeys(_crop_of(k) for k in runs))
    settings = list(dict.fromkeys(_actions(r.summary) for r in runs.values()))
    fig, ax = plt.subplots(figsize=(max(5.5, 0.75 * len(crops) * len(settings) + 1.5), 4.4), dpi=110)
    width = 0.8 / len(settings)
    colours = {"newest chunk": "tab:green", "temporal ensemble": "tab:olive", "?": "tab:green"}
    for j, setting in enumerate(settings):
        xs, rates, ci, counts = [], [], [], []
        for i, crop in enumerate(crops):
            run = next((r for k, r in runs.items() if _crop_of(k) == crop and _actions(r.summary) == setting), None)
            if run is None:
                continue
            xs.append(i + (j - (len(settings) - 1) / 2) * width)
            rates.append(run.summary["success_rate"])
            ci.append(run.summary["success_rate_ci95"])
            counts.append(f"{run.summary['successes']}/{run.summary['episodes']}")
        rates, ci = np.array(rates), np.array(ci).reshape(-1, 2)
        label = "ACT, own demonstrations per crop" + (f" ({setting})" if setting != "?" else "")
        ax.bar(xs, 100 * rates, width=width * 0.95, color=colours.get(setting, "tab:green"), alpha=0.8, label=label)
        ax.errorbar(xs, 100 * rates, yerr=100 * np.vstack([rates - ci[:, 0], ci[:, 1] - rates]), fmt="none",
                    ecolor="k", capsize=3, lw=1, label="95 % CI" if j == 0 else None)
        for x, c in zip(xs, counts):
            ax.text(x, 2, c, ha="center", va="bottom", fontsize=6, rotation=90 if len(settings) > 1 else 0)
    ax.axhline(86.7, color="tab:blue", ls="--", lw=1, label="paper: ACT on pepper (15 scenes)")
    ax.axhline(90, color="k", ls=":", lw=1, label="target 90 % per crop")
    ax.set_xticks(np.arange(len(crops)))
    ax.set_xticklabels(crops, rotation=30, ha="right")
    ax.set_ylim(0, 100)
    ax.set_ylabel("success on unseen scenes, %")
    demos = sorted({str(r.summary.get("demos", "?")) for r in runs.values()})
    ax.set_title(f"One policy per crop ({'/'.join(demos)} demonstrations each)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=2, frameon=False)
    return _save(fig, path)


def _gain(live: EvalRun | None, frozen: EvalRun | None, column: str) -> str:
    """Live minus frozen-first-frame share of ``column`` over the scenes both runs share."""
    if not (live and frozen):
        return "n/a"
    a = {r["seed"]: bool(r[column]) for r in live.rows}
    b = {r["seed"]: bool(r[column]) for r in frozen.rows}
    shared = sorted(set(a) & set(b))
    if not shared:
        return "n/a"
    return f"{100 * (sum(a[x] for x in shared) - sum(b[x] for x in shared)) / len(shared):+.0f} points ({len(shared)} scenes)"


def ablation_table(runs: list[EvalRun]) -> str:
    """One row per policy (checkpoint, how it acts) and scene set: success with the live stream
    and under each ablation, and the closed-loop gain (live minus frozen first frame), computed
    only over the scenes both runs share."""
    groups: dict = {}
    for run in runs:
        s = run.summary
        ckpt = s.get("checkpoint")
        key = (str(Path(ckpt).resolve()) if ckpt else None, s.get("temporal_ensemble"), s.get("split", "test"),
               _plants(s))
        groups.setdefault(key, {})[s.get("ablation") or "live"] = run
    modes = ("live", "frozen-image", "blank-image", "zero-dp", "first-action")
    lines = ["| policy | scenes | " + " | ".join(modes) + " | closed-loop gain (live − frozen) | stopped at ideal (live) "
             "| stopped at ideal (frozen) | closed-loop gain, stopped at ideal |",
             "| --- | --- | " + " | ".join("---" for _ in modes) + " | ---: | --- | --- | ---: |"]
    for (_, _, split, _), by_mode in groups.items():
        any_run = next(iter(by_mode.values()))
        name = run_label(any_run).removesuffix(f", {any_run.summary.get('ablation')}")
        cells = []
        for mode in modes:
            r = by_mode.get(mode)
            cells.append("" if r is None else f"{r.summary['successes']}/{r.summary['episodes']} = "
                                              f"{r.summary['success_rate']:.0%}")
        live, frozen = by_mode.get("live"), by_mode.get("frozen-image")
        gain, stop_gain = _gain(live, frozen, "success"), _gain(live, frozen, "stopped_at_ideal")
        counts = sorted({r.summary["episodes"] for r in by_mode.values()})
        stopped = _stopped(live.summary) if live else ""
        stopped_frozen = _stopped(frozen.summary) if frozen else ""
        lines.append(f"| {name} | {split}, {'/'.join(map(str, counts))} | " + " | ".join(cells)
                     + f" | {gain} | {stopped} | {stopped_frozen} | {stop_gain} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the report
def build_report(runs: list[str | Path], out_md: str | Path, images: str | Path,
                 curve: list[str | Path] | None = None, crops: list[str | Path] | None = None,
                 command: str = "hvp report", ablations: list[str | Path] | None = None) -> dict:
    """Write the markdown report and its pictures; returns what it wrote."""
    loaded = [load_run(r) for r in runs]
    if not loaded:
        raise HvpError("hvp report needs at least one evaluation folder (--run DIR)")
    images = Path(images)
    images.mkdir(parents=True, exist_ok=True)
    out_md = Path(out_md)
    out_md.parent.mkdir(parents=True, exist_ok=True)
    written = {"markdown": str(out_md), "images": []}

    def img(name: str) -> str:  # links relative to the markdown file
        return os.path.relpath(images / name, out_md.parent)

    parts = [f"# Results\n\nGenerated by `{command}` from evaluation folders; every figure below is measured, "
             "except the rows marked *paper*, which are Li & Kasaei's.\n\n",
             "## Table I: the paper's comparison, measured here\n\n", table_one(loaded),
             "\nTime to the ideal view is simulated seconds from the first command to the first ideal step, "
             "over successful episodes; the RVP-style planner's own computing time beyond the 0.1 s control period "
             "counts, as the paper counts RVP's planning and motion. ACT, random and expert get 50 control steps "
             "(5 s); RVP gets 50 planning iterations, each with its open-loop move (episodes capped at 120 s). "
             "*Stopped at ideal* counts the episodes whose planner stopped itself, in an ideal view (the episode "
             "runs on after the first ideal view until that stop or the budget's end; path and joint travel "
             "count the whole episode); the RVP-style planner, whose one stop rule is its view budget, ends at "
             "the first ideal view, so its figure is not measured.\n\n",
             "Made by:\n\n", commands(loaded)]
    # The pictures show the first folder of each planner (the table shows them all): one line per planner.
    plotted = [r for i, r in enumerate(loaded) if r.planner not in {q.planner for q in loaded[:i]}]
    for fn, name, title in ((plot_success_vs_time, "report_success_vs_time.png", "Success vs time"),
                            (plot_time_distribution, "report_time_distribution.png", "Time distribution"),
                            (plot_trajectories, "report_trajectories.png", "Example camera paths")):
        if fn is plot_trajectories and not any(r.trajectories for r in plotted):
            parts.append(f"\n### {title}\n\n(no trajectories.npz in the folders: re-run hvp evaluate with --out)\n")
            continue
        p = fn(plotted, images / name)
        written["images"].append(str(p))
        parts.append(f"\n### {title}\n\n![{title}]({img(name)})\n")
    if ablations:
        loaded_ab = [load_run(folder) for folder in ablations]
        parts += ["\n## Closed loop: what the policy uses (input ablations)\n\n",
                  "Each row is one policy on one scene set; every column the same scenes with its input doctored "
                  "(`hvp evaluate --ablate`): *frozen-image* repeats the episode's first frame (Δp live), "
                  "*blank-image* gives a grey image and 0.3 m depth, *zero-dp* forces the pose change to zero, "
                  "*first-action* sends the policy's first twist at every step (no feedback at all: a constant "
                  "twist in the camera frame can orbit the fruit, so this is the floor the task itself gives). "
                  "The closed-loop gain is success with the live stream minus success with the frozen first frame, "
                  "over the scenes both runs share: near zero means the policy plans its motion from its first frame "
                  "and does not use the stream to move. The last column is the same difference for *stopped at "
                  "ideal* (the planner's own stop, in an ideal view: what ends an episode on a real arm); it shows "
                  "whether the policy reads from the stream when it is done.\n\n", ablation_table(loaded_ab), "\nMade by:\n\n", commands(loaded_ab)]
    if curve:
        points = []
        for folder in curve:
            run = load_run(folder)
            n = run.summary.get("demos")
            if n is None:
                raise HvpError(f"{folder}: summary.json has no 'demos' count; curves come from `hvp study curve`")
            points.append((int(n), run))
        points.sort(key=lambda p: (p[0], _actions(p[1].summary)))
        p = plot_curve(points, images / "report_demos_curve.png")
        written["images"].append(str(p))
        parts += ["\n## Success vs number of demonstrations (pepper)\n\n", curve_table(points),
                  f"\n![Success vs demonstrations]({img('report_demos_curve.png')})\n"]
    if crops:
        loaded_crops = [load_run(folder) for folder in crops]
        names = [r.summary.get("scenes", {}).get("crop", Path(r.folder).name) for r in loaded_crops]
        per = {}  # a crop evaluated twice (with and without the temporal ensemble) gets a row each
        for name, run in zip(names, loaded_crops):
            if names.count(name) > 1:
                name = f"{name}, {_actions(run.summary)}" if _actions(run.summary) != "?" else f"{name} ({run.folder.name})"
            per[name] = run
        p = plot_crops(per, images / "report_crops.png")
        written["images"].append(str(p))
        verdicts = []
        for setting in dict.fromkeys(_actions(r.summary) for r in per.values()):
            these = {c: r for c, r in per.items() if _actions(r.summary) == setting}
            met = [_crop_of(c) for c, r in these.items() if r.summary["success_rate"] >= 0.9]
            best = max(these, key=lambda c: these[c].summary["success_rate"])
            verdicts.append(f"{'' if setting == '?' else setting + ': '}{len(met)} of {len(these)} crops reach the "
                            f"90 % target{' (' + ', '.join(met) + ')' if met else ''}; best {_crop_of(best)} "
                            f"{these[best].summary['success_rate']:.0%}.")
        parts += ["\n## Generalisation: one policy per crop\n\n", crop_table(per), "\n" + "\n".join(verdicts) + "\n",
                  f"\n![Success per crop]({img('report_crops.png')})\n"]
    out_md.write_text("".join(parts))
    return written
