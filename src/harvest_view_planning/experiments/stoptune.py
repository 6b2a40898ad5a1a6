"""Tune a checkpoint's stop rule on the validation split from one set of rollouts (hvp tune-stop).

A stop rule (stop when P(ideal view) > ``done_threshold`` for ``done_patience`` steps in a row,
while the policy's own twist norm stays below ``done_max_twist``, and then ``done_run_on`` steps
later) changes nothing before it stops: an episode with the rule and the same episode without any
stop are identical up to the stop step.
So the policy runs once per scene with its stop switched off, every step's P(ideal view), twist
norm and ground-truth ideal flag are recorded, and every candidate rule is replayed on those
records, without rendering again. The replay judges a stop at step s on the view observed at s
(the real run holds still there for one period and judges the view after it; on static scenes the
two are the same view up to the arm's settling). ``hvp evaluate --done-threshold ...`` then
confirms the chosen rule with real episodes.

Only validation scenes are allowed: a rule chosen on the test scenes would make the test figure a
tuning figure.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HvpError

THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98)
PATIENCES = (1, 2, 3, 4, 5)
MAX_TWISTS = (0.0, 0.02, 0.03, 0.05, 0.08)
RUN_ONS = (0, 1, 2, 3, 4, 6, 8)


@dataclass
class Rollout:
    """One no-stop episode: per control step s = 0..T-1, what the stop rule saw, and whether the
    view at s was ideal (ground truth, for judging only)."""
    seed: int
    p_done: np.ndarray  # (T,)
    twist_norm: np.ndarray  # (T,) before any refusal back-off
    ideal: np.ndarray  # (T,) bool: the view observed at step s
    dt: float = 0.1


@dataclass
class RuleResult:
    done_threshold: float
    done_patience: int
    done_max_twist: float
    done_run_on: int = 0
    reached: int = 0
    stopped: int = 0
    stopped_at_ideal: int = 0
    episodes: int = 0
    stop_times: list = field(default_factory=list)

    @property
    def mean_time_to_stop_s(self) -> float:
        return float(np.mean(self.stop_times)) if self.stop_times else float("nan")

    def as_dict(self) -> dict:
        return {"done_threshold": self.done_threshold, "done_patience": self.done_patience,
                "done_max_twist": self.done_max_twist, "done_run_on": self.done_run_on, "episodes": self.episodes,
                "reached": self.reached,
                "stopped": self.stopped, "stopped_at_ideal": self.stopped_at_ideal,
                "mean_time_to_stop_s": self.mean_time_to_stop_s}


def stop_step(r: Rollout, threshold: float, patience: int, max_twist: float, run_on: int = 0) -> int | None:
    """The step at which the rule stops the policy (ActPlanner.act's logic: it fires, then drives
    on for ``run_on`` steps), or None (also when the run-on would outlast the rollout)."""
    below = (r.p_done > threshold) & ((max_twist <= 0) | (r.twist_norm < max_twist))
    run = 0
    for s, b in enumerate(below):
        run = run + 1 if b else 0
        if run >= patience:
            return s + run_on if s + run_on < len(below) else None
    return None


def replay(rollouts: list[Rollout], threshold: float, patience: int, max_twist: float, run_on: int = 0) -> RuleResult:
    res = RuleResult(threshold, patience, max_twist, run_on, episodes=len(rollouts))
    for r in rollouts:
        s = stop_step(r, threshold, patience, max_twist, run_on)
        end = len(r.ideal) if s is None else s + 1
        res.reached += bool(np.any(r.ideal[:end]))
        if s is not None:
            res.stopped += 1
            res.stopped_at_ideal += bool(r.ideal[s])
            res.stop_times.append(s * r.dt)
    return res


def sweep(rollouts: list[Rollout], thresholds=THRESHOLDS, patiences=PATIENCES, max_twists=MAX_TWISTS,
          run_ons=RUN_ONS) -> list[RuleResult]:
    """Every rule of the grid, best first: most stops at an ideal view, then most reached, then
    the earliest stops."""
    results = [replay(rollouts, t, p, m, d) for t, p, m, d in itertools.product(thresholds, patiences, max_twists, run_ons)]
    results.sort(key=lambda r: (-r.stopped_at_ideal, -r.reached, r.mean_time_to_stop_s
                                if r.stop_times else float("inf")))
    return results


class StopSignals:
    """hvp tune-stop's recorder, an :class:`~.evaluate.EpisodeHook`: in each worker (or this
    process) it keeps what the policy's stop rule (switched off: ``EvalSpec.planner_stop``) saw at
    every step;
    :meth:`gather` leaves the episodes' :class:`Rollout` s, in episode order, in ``rollouts``."""

    def __init__(self):
        self.rollouts: list[Rollout] = []

    def open(self):
        return None

    def wrap(self, planner, state):
        recording = _Recording(planner)
        return recording, recording

    def __call__(self, recording: "_Recording", ep, sim) -> dict:
        n = len(recording.steps)
        return {"seed": int(ep.metadata["seed"]), "p_done": np.array([s["p_done"] for s in recording.steps], float),
                "twist_norm": np.array([s["twist_norm"] for s in recording.steps], float),
                "ideal": np.asarray(ep.ideal_view[:n], bool), "dt": 1.0 / float(ep.metadata["control_rate_hz"])}

    def gather(self, results: list) -> None:
        self.rollouts = [Rollout(**r) for r in results]


class _Recording:
    """The policy, its stop off, keeping what its stop rule saw at every step."""

    def __init__(self, planner):
        self.planner, self.steps = planner, []
        self.name, self.config = planner.name, planner.config
        self.image_size = planner.image_size  # rendered at the policy's size, as hvp evaluate renders it

    def reset(self, sim, reset):
        self.steps.clear()
        self.planner.reset(sim, reset)

    def act(self, obs):
        twist = self.planner.act(obs)
        self.steps.append(self.planner.last_step)
        return twist

    def done(self):
        return False


def record(checkpoint: str | None, scenes: int, seed: int = 0, split: str = "val", crop: str = "pepper",
           max_steps: int = 50, progress: bool = True, disturbance: str = "none", workers: int = 1,
           address: str | None = None) -> list[Rollout]:
    """Run the policy with its stop switched off on ``scenes`` validation scenes, in this
    process or on ``workers`` Ray workers (the same rollouts)."""
    if split != "val":
        raise HvpError(f"hvp tune-stop tunes on the val split only, not {split!r}: a rule chosen on the test "
                       "scenes would turn the test figure into a tuning figure")
    from .evaluate import EvalSpec, evaluate
    from ..planners.factory import make_planner
    if not make_planner("act", checkpoint, stop=False).config.done_head:
        raise HvpError("this checkpoint has no done head: its stop rule is the twist norm "
                       "(stop_threshold, stop_patience), which hvp tune-stop does not tune")
    hook = StopSignals()
    # hvp evaluate's own loop (scenes, runner, workers, progress bar): the rollouts are its episodes
    evaluate(EvalSpec(planner="act", checkpoint=checkpoint, scenes=scenes, seed=seed, crop=crop, split=split,
                      max_steps=max_steps, run_on=True, disturbance=disturbance, planner_stop=False),
             progress=progress, hook=hook, workers=workers, address=address)
    return hook.rollouts


def tune(out: str | Path, checkpoint: str | None, scenes: int, seed: int = 0, crop: str = "pepper",
         max_steps: int = 50, rollouts_from=None, disturbance: str = "none", workers: int = 1,
         address: str | None = None) -> tuple[list[RuleResult], list[Rollout]]:
    """``hvp tune-stop``: record no-stop rollouts on validation scenes (``OUT/rollouts.npz``), or
    read ``rollouts_from`` (a path or several: their scene sets pooled, so one rule serves them
    all), replay every rule on them and write ``OUT/sweep.json``, ``sweep.md`` and
    ``sweep.png``; returns the rules best first and the rollouts."""
    from ..common.jsonio import dumps
    out = Path(out)
    paths = [] if not rollouts_from else [rollouts_from] if isinstance(rollouts_from, (str, Path)) else list(rollouts_from)
    if paths:
        rollouts = [r for p in paths for r in load(p)]
    else:
        rollouts = record(checkpoint, scenes, seed, "val", crop, max_steps, disturbance=disturbance, workers=workers,
                          address=address)
        save(out / "rollouts.npz", rollouts)
    if not rollouts:
        raise HvpError("no rollouts to replay the stop rules on")
    results = sweep(rollouts)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(dumps({"checkpoint": checkpoint, "scenes": len(rollouts),
                                           "first_seed": rollouts[0].seed, "rollouts_from": [str(p) for p in paths] or None,
                                           "rules": [r.as_dict() for r in results]}))
    (out / "sweep.md").write_text(markdown(results))
    plot(results, out / "sweep.png")
    return results, rollouts


def save(path: str | Path, rollouts: list[Rollout]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {}
    for r in rollouts:
        arrays[f"p_done_{r.seed}"] = r.p_done
        arrays[f"twist_norm_{r.seed}"] = r.twist_norm
        arrays[f"ideal_{r.seed}"] = r.ideal
    arrays["seeds"] = np.array([r.seed for r in rollouts])
    arrays["dt"] = np.array(rollouts[0].dt if rollouts else 0.1)
    np.savez_compressed(path, **arrays)
    return path


def load(path: str | Path) -> list[Rollout]:
    path = Path(path)
    if not path.is_file():
        raise HvpError(f"{path}: no such rollouts file (hvp tune-stop --out DIR writes DIR/rollouts.npz)")
    with np.load(path) as z:
        dt = float(z["dt"])
        return [Rollout(int(s), z[f"p_done_{s}"], z[f"twist_norm_{s}"], z[f"ideal_{s}"].astype(bool), dt)
                for s in z["seeds"]]


def markdown(results: list[RuleResult], top: int = 12) -> str:
    lines = ["| done_threshold | done_patience | done_max_twist | done_run_on | stopped at ideal | reached | stopped | "
             "mean time to stop |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results[:top]:
        lines.append(f"| {r.done_threshold:g} | {r.done_patience} | {r.done_max_twist:g} | {r.done_run_on} | "
                     f"{r.stopped_at_ideal}/{r.episodes} | {r.reached}/{r.episodes} | {r.stopped}/{r.episodes} | "
                     f"{r.mean_time_to_stop_s:.2f} s |")
    return "\n".join(lines) + "\n"


def plot(results: list[RuleResult], path: str | Path) -> Path:
    """Stopped-at-ideal over threshold x patience, each cell at its best max-twist and run-on."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    thresholds = sorted({r.done_threshold for r in results})
    patiences = sorted({r.done_patience for r in results})
    grid = np.zeros((len(patiences), len(thresholds)))
    n = results[0].episodes if results else 1
    for r in results:
        i, j = patiences.index(r.done_patience), thresholds.index(r.done_threshold)
        grid[i, j] = max(grid[i, j], r.stopped_at_ideal / max(n, 1))
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    im = ax.imshow(grid * 100, cmap="viridis", aspect="auto", origin="lower", vmin=0, vmax=100)
    ax.set_xticks(range(len(thresholds)), [f"{t:g}" for t in thresholds])
    ax.set_yticks(range(len(patiences)), [str(p) for p in patiences])
    ax.set_xlabel("done_threshold (P(ideal view) above)")
    ax.set_ylabel("done_patience (steps)")
    for i, j in itertools.product(range(len(patiences)), range(len(thresholds))):
        ax.text(j, i, f"{grid[i, j] * 100:.0f}", ha="center", va="center", fontsize=8,
                color="white" if grid[i, j] < 0.6 else "black")
    best = results[0]
    twist = f", twist < {best.done_max_twist:g}" if best.done_max_twist > 0 else ""
    twist += f", then {best.done_run_on} more" if best.done_run_on else ""
    ax.set_title(f"stopped at an ideal view, % of {n} val scenes (each cell: its best twist bound, run-on)\n"
                 f"best: P > {best.done_threshold:g} for {best.done_patience} steps{twist}: "
                 f"{best.stopped_at_ideal}/{n}", fontsize=9)
    fig.colorbar(im, ax=ax, label="%")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
