"""Evaluation on unseen scenes: success rate (with a Wilson 95 % interval), time to the
ideal view, steps, camera path length, joint travel, IK failures, per episode and overall.

Two success figures: *reached* (``success``, the paper's: an ideal view within the budget, timed
at the first ideal step) and *stopped at ideal* (the planner declared itself done within the
budget and the view then was ideal, timed at its stop). The episode runs on after the first ideal
step until the planner stops or the budget ends; only the RVP-style baseline, whose one stop rule
is its view budget, ends at the first ideal step (its stopped-at-ideal figure is not measured).

Episode i uses scene ``seed + i`` of the split (test: ``TEST_SEED_OFFSET + seed + i``, the
reported figures; val: ``VAL_SEED_OFFSET + seed + i``, for tuning; never a training scene), the test
viewpoint density (72 by default, the training data uses 50, as the paper uses another density
for testing) and viewpoint i modulo the scene's count; crops and occlusion levels cycle as in
``hvp collect``. Every planner runs through the same EpisodeRunner and MotionExecutor.
"""
from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..errors import HvpError
from ..common.jsonio import dumps
from ..planners.factory import make_planner
from ..world.disturbance import DISTURBANCE_M, OFFSET_START_S
from ..world.sceneplan import ScenePlan


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (0.0, 0.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def episode_row(ep) -> dict:
    m = ep.metadata
    pos = ep.camera_pose[:, :3, 3]
    return {
        "seed": m["seed"], "crop": m["crop"], "occlusion": m["occlusion"], "viewpoint": m["viewpoint"],
        "planner": m["planner"], "success": bool(m["success"]), "time_s": m["time_to_ideal_s"],
        "success_step": m.get("success_step", -1),
        "stopped": bool(m.get("stopped", False)), "stopped_at_ideal": bool(m.get("stopped_at_ideal", False)),
        "stop_step": m.get("stop_step", -1), "time_to_stop_s": m.get("time_to_stop_s", float("nan")),
        "steps": m["steps"], "path_length_m": float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1))),
        "joint_travel_rad": float(np.sum(np.abs(np.diff(ep.joints, axis=0)))),
        "ik_failures": m["ik_failures"], "initial_visible_fraction": m["initial_visible_fraction"],
        "final_visible_fraction": m["final_visible_fraction"], "wall_time_per_step_s": m["wall_time_per_step_s"],
        "compute_overflow_s": m.get("compute_overflow_s", 0.0),  # older episodes: none recorded
        # '' or why the episode was cut short by a fault of the graph (a dead ik_node), not by the planner
        "fault": m.get("fault", ""),
    }


def summarise(rows: list[dict]) -> dict:
    """Figures over the episodes the planner was judged on; a faulted episode (the graph failed
    it, e.g. ik_node died: the row's ``fault``) is counted in ``faults``, not as a failure."""
    faulted = [r for r in rows if r.get("fault")]
    rows = [r for r in rows if not r.get("fault")]
    n = len(rows)
    ok = [r for r in rows if r["success"]]
    lo, hi = wilson_interval(len(ok), n)
    times = [r["time_s"] for r in ok]
    stopped_ok = [r for r in rows if r.get("stopped_at_ideal")]
    slo, shi = wilson_interval(len(stopped_ok), n)
    stop_times = [r["time_to_stop_s"] for r in stopped_ok]

    def mean(key, subset=rows):
        return float(np.mean([r[key] for r in subset])) if subset else float("nan")
    per_crop = {}
    for r in rows:
        c = per_crop.setdefault(r["crop"], [0, 0])
        c[0] += r["success"]
        c[1] += 1
    return {
        "episodes": n, "successes": len(ok), "success_rate": len(ok) / n if n else float("nan"),
        "success_rate_ci95": [lo, hi],
        "mean_time_s": float(np.mean(times)) if times else float("nan"),
        "median_time_s": float(np.median(times)) if times else float("nan"),
        "stopped_at_ideal": len(stopped_ok), "stopped_at_ideal_rate": len(stopped_ok) / n if n else float("nan"),
        "stopped_at_ideal_ci95": [slo, shi],
        "stopped": int(sum(bool(r.get("stopped")) for r in rows)),
        "mean_time_to_stop_s": float(np.mean(stop_times)) if stop_times else float("nan"),
        "mean_steps": mean("steps"), "mean_path_length_m": mean("path_length_m"),
        "mean_joint_travel_rad": mean("joint_travel_rad"), "ik_failures": int(sum(r["ik_failures"] for r in rows)),
        "wall_time_per_step_ms": 1000 * mean("wall_time_per_step_s"),
        "per_crop": {c: {"success_rate": s / t, "episodes": t} for c, (s, t) in sorted(per_crop.items())},
        "faults": len(faulted), "fault_episodes": [{"seed": r["seed"], "fault": r["fault"]} for r in faulted],
    }


def markdown_table(summary: dict) -> str:
    """One summary as a markdown table, overall then per crop."""
    def f(v, fmt):
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)
    lo, hi = summary["success_rate_ci95"]
    slo, shi = summary.get("stopped_at_ideal_ci95", [float("nan")] * 2)
    stopped = (f"{summary['stopped_at_ideal']}/{summary['episodes']} = {f(summary['stopped_at_ideal_rate'], '.0%')} "
               f"({slo:.0%}–{shi:.0%}), {f(summary.get('mean_time_to_stop_s'), '.2f')} s"
               if summary.get("run_on", True) and "stopped_at_ideal" in summary else "not measured")
    lines = ["| planner | scenes | reached (95 % CI) | mean / median time to ideal view | stopped at ideal, time | "
             "steps | path | joint travel | IK refusals | wall per step |",
             "| --- | ---: | --- | --- | --- | ---: | ---: | ---: | ---: | ---: |",
             f"| {summary['planner']}{' (' + summary['ablation'] + ')' if summary.get('ablation') else ''} | "
             f"{summary['episodes']} | {summary['successes']}/{summary['episodes']} = "
             f"{f(summary['success_rate'], '.0%')} ({lo:.0%}–{hi:.0%}) | {f(summary['mean_time_s'], '.2f')} s / "
             f"{f(summary['median_time_s'], '.2f')} s | {stopped} | {f(summary['mean_steps'], '.1f')} | "
             f"{f(summary['mean_path_length_m'], '.2f')} m | {f(summary['mean_joint_travel_rad'], '.1f')} rad | "
             f"{summary['ik_failures']} | {f(summary['wall_time_per_step_ms'], '.1f')} ms |"]
    if summary.get("interrupted"):
        lines += ["", f"Interrupted: {summary['episodes']} of {summary['scenes']['count']} episodes finished "
                  f"(missing: {', '.join(map(str, summary['episodes_missing']))})"]
    if summary.get("faults"):
        lines += ["", f"Not judged: {summary['faults']} episode(s) cut short by a fault of the graph, not the planner: "
                  + "; ".join(f"scene {e['seed']}: {e['fault']}" for e in summary.get("fault_episodes", []))]
    if len(summary.get("per_crop", {})) > 1:
        lines += ["", "| crop | episodes | success |", "| --- | ---: | ---: |"]
        lines += [f"| {c} | {v['episodes']} | {v['success_rate']:.0%} |" for c, v in summary["per_crop"].items()]
    return "\n".join(lines) + "\n"


def refuse_training_scenes(plan: ScenePlan, training: set) -> None:
    """Raise HvpError naming the first scene of ``plan`` that is among a checkpoint's ``training``
    scenes: evaluating on them would measure memory, not generalisation."""
    seen = sorted(set(plan.seeds()) & set(training))
    if seen:
        raise HvpError(f"scene {seen[0]} is in the checkpoint's training data; evaluation refuses it")


def training_seeds(planner: str, checkpoint: str | None) -> tuple[set, str | None]:
    """Scenes an ACT checkpoint was trained on (evaluation refuses them) and the checkpoint path
    (the shipped one when none is given); other planners learned from no scenes."""
    if planner != "act":
        return set(), checkpoint
    from ..act.policy import load_checkpoint
    from ..act.shipped import shipped_checkpoint
    ckpt = checkpoint or str(shipped_checkpoint())
    meta = getattr(load_checkpoint(ckpt), "extra", {}) or {}
    return set(int(s) for s in meta.get("train_seeds", [])), ckpt


@dataclass
class EvalSpec:
    planner: str = "act"
    checkpoint: str | None = None
    scenes: int = 100
    seed: int = 0
    crop: str = "pepper"
    occlusion: str = "mixed"
    density: int | None = None
    max_steps: int = 50
    out: Path | None = None
    training_seeds: set = field(default_factory=set)
    temporal_ensemble: bool | None = None  # act: override the checkpoint's setting (None = keep it)
    split: str = "test"  # test: the reported figures; val: tuning, ablations, checkpoint selection
    ablation: str | None = None  # ablation.ABLATIONS: doctor what the planner sees
    run_on: bool | None = None  # run on after the first ideal step (None: all but rvp)
    disturbance: str = "none"  # plants that move during the episode (disturbance.DISTURBANCES)
    disturbance_m: float = DISTURBANCE_M  # how far they move: the target's drift, the leaves' amplitude
    offset_start_s: float | tuple = OFFSET_START_S  # offset: when the target starts to drift (or a range: ScenePlan)
    expert_track_target: bool = False  # expert: its path follows a target that moves (ExpertConfig.track_target)
    stop_overrides: dict = field(default_factory=dict)  # act: ACTConfig stop-rule fields to override
    record_images: bool = False  # keep each episode's camera images (for on_episode: hvp demo --in-process)
    planner_stop: bool = True  # act: False plays every episode to its budget (hvp tune-stop's rollouts)

    def __post_init__(self):
        if self.split not in ("val", "test"):
            raise HvpError(f"evaluation runs on the val or test split, not {self.split!r} (train scenes are seen)")
        if self.run_on is None:
            self.run_on = self.planner != "rvp"

    @property
    def scene_plan(self) -> ScenePlan:
        return ScenePlan(self.scenes, self.seed, self.crop, self.occlusion, self.split, self.disturbance,
                         self.disturbance_m, self.offset_start_s)

    @property
    def runner_max_steps(self) -> int:
        """Control steps of the runner. For RVP ``max_steps`` counts planning iterations (views,
        as the paper's RVP plans one view per step), each followed by an open-loop move; its
        episode is capped at 120 simulated seconds."""
        return RVP_MAX_CONTROL_STEPS if self.planner == "rvp" else self.max_steps


RVP_MAX_CONTROL_STEPS = 1200
#: ACTConfig fields of the planner's stop rule, which hvp evaluate may override for tuning
STOP_RULE_KEYS = ("done_threshold", "done_patience", "done_max_twist", "done_run_on", "stop_threshold", "stop_patience",
                  "refusal_backoff", "refusal_hold_steps", "creep_floor_mps")


class EvalJob:
    """``hvp evaluate``'s episodes as a :class:`~.parallel.EpisodeJob`: each worker builds a
    simulator, the planner and the runner once and plays the episodes it is handed by index.
    ``planner`` and ``on_episode`` (see :func:`evaluate`) exist in-process only."""

    def __init__(self, spec: EvalSpec, planner=None, on_episode=None, hook=None):
        self.spec, self.planner, self.on_episode, self.hook = spec, planner, on_episode, hook

    def open(self):
        from ..episodes.episode import EpisodeRunner, RunnerConfig, observation_size
        spec = self.spec
        planner = self.planner or build_planner(spec)
        runner = EpisodeRunner.in_new_simulator(RunnerConfig(max_steps=spec.runner_max_steps,
                                                             record_images=spec.record_images,
                                                             stop_on_success=not spec.run_on,
                                                             image_size=observation_size(planner)))
        acting = planner
        if spec.ablation:
            from ..episodes.ablation import AblatedPlanner
            acting = AblatedPlanner(planner, spec.ablation)
        t_bw = runner.sim.robot.base_from_world()
        hook_state = self.hook.open() if self.hook is not None else None
        wrap = getattr(self.hook, "wrap", None)  # a hook that watches every step (hvp tune-stop's recorder)
        if wrap is not None:
            acting, hook_state = wrap(acting, hook_state)
        return runner, planner, acting, t_bw, hook_state

    def run(self, state, i: int) -> dict:
        runner, planner, acting, t_bw, hook_state = state
        sim = runner.sim
        seed, scene_cfg, vp = self.spec.scene_plan.episode(i)
        seek = getattr(planner, "seek", None)  # a planner whose episodes draw from a counter
        if seek is not None:
            seek(i)
        ep = runner.run(acting, seed, scene_cfg, vp, eval_density(self.spec), wrap_viewpoint=True)
        if self.on_episode is not None:
            self.on_episode(ep, sim)
        # For the report's pictures: the camera's path and (ground truth) the fruit, in base_link.
        out = {"row": episode_row(ep), "camera": ep.camera_pose[:, :3, 3].astype(np.float32),
               "target": (t_bw @ np.append(sim.world.scene.target_position, 1.0))[:3]}
        if self.hook is not None:
            out["extra"] = self.hook(hook_state, ep, sim)
        return out

    def close(self, state) -> None:
        state[0].sim.close()


def build_planner(spec: EvalSpec):
    return make_planner(spec.planner, spec.checkpoint, spec.seed, max_views=spec.max_steps,
                        temporal_ensemble=spec.temporal_ensemble, stop_overrides=spec.stop_overrides,
                        stop=spec.planner_stop, expert_track_target=spec.expert_track_target)


def eval_density(spec: EvalSpec) -> int:
    from ..world.config import SimConfig
    return spec.density or SimConfig().viewpoints.test_density


class EpisodeHook(Protocol):
    """More work on each evaluation episode while its scene is still built, wherever it runs
    (in this process or on a Ray worker: the hook is pickled to each). ``hvp detect
    confidence`` is one: it renders the first and last view and runs the detector on them."""

    def open(self) -> Any:
        """In each worker, once (a detector to load)."""

    def __call__(self, state: Any, episode, sim) -> Any:
        """Episode ``episode`` just ended in ``sim``: a picklable result for :meth:`gather`.
        A hook may also have ``wrap(planner, state) -> (planner, state)``, called once in each
        worker after :meth:`open`: the episodes are then played by the planner it returns."""

    def gather(self, results: list) -> None:
        """In the driver: every episode's result, in episode order."""


def evaluate(spec: EvalSpec, progress: bool = True, on_episode=None, planner=None, workers: int = 1,
             address: str | None = None, hook: EpisodeHook | None = None) -> dict:
    """Run ``spec``'s episodes; ``on_episode(episode, sim)``, if given, is called after each one
    while its scene is still built, in-process only; ``hook`` (an :class:`EpisodeHook`) does the
    same on Ray workers too and gathers what it returns.
    ``planner``: an already built planner standing for ``spec.planner`` (``hvp tune-stop`` passes
    the policy with its stop off and a recorder around it); by default
    :func:`~harvest_view_planning.planners.factory.make_planner` builds it from the spec.

    ``workers`` > 1 or a Ray ``address`` plays the episodes on Ray workers
    (:func:`~.parallel.run_episodes`; not with ``on_episode`` or ``planner``): the same rows, in
    episode order. After Ctrl-C the episodes that finished are written (``interrupted`` and
    ``episodes_missing`` in summary.json) and KeyboardInterrupt is raised again."""
    from ..common.parallel import run_episodes, uses_ray
    plan = spec.scene_plan
    refuse_training_scenes(plan, spec.training_seeds)
    if uses_ray(workers, address) and (on_episode is not None or planner is not None):
        raise HvpError("an evaluation with a planner or an episode callback of its own runs in-process (--workers 1)")
    density = eval_density(spec)
    if planner is None:
        planner = build_planner(spec)  # here for the summary's settings; each Ray worker builds its own
    job = EvalJob(spec, None if uses_ray(workers, address) else planner, on_episode, hook)

    def reached(rows):
        return {"reached": f"{sum(r['row']['success'] for r in rows)}/{len(rows)}",
                "stopped_ok": sum(r["row"]["stopped_at_ideal"] for r in rows)}
    t0 = time.perf_counter()
    outcome = run_episodes(job, spec.scenes, workers, address, desc=f"evaluate {spec.planner}", progress=progress,
                           postfix=reached)
    done = outcome.in_order()
    rows = [r["row"] for r in done]
    if hook is not None:
        hook.gather([r["extra"] for r in done])
    trajectories = {}
    for r in done:
        trajectories[f"camera_{r['row']['seed']}"] = r["camera"]
        trajectories[f"target_{r['row']['seed']}"] = r["target"]
    summary = {"planner": spec.planner, "checkpoint": spec.checkpoint, "density": density,
               "split": spec.split, "ablation": spec.ablation, "run_on": spec.run_on,
               "disturbance": spec.disturbance,
               **({"expert_track_target": True} if spec.expert_track_target else {}),
               "scenes": {"first_seed": plan.episode(0)[0], "count": spec.scenes, "crop": spec.crop,
                          "occlusion": spec.occlusion, "split": spec.split, "disturbance": spec.disturbance,
                          **({"disturbance_m": spec.disturbance_m, "offset_start_s": spec.offset_start_s}
                             if spec.disturbance != "none" else {})},
               "max_steps": spec.max_steps, "runner_max_steps": spec.runner_max_steps,
               **({"temporal_ensemble": planner.config.temporal_ensemble} if spec.planner == "act" else {}),
               **({"stop_rule": {k: getattr(planner.config, k) for k in STOP_RULE_KEYS}, "done_head": planner.config.done_head}
                  if spec.planner == "act" else {}),
               **({"stop_overrides": spec.stop_overrides} if spec.stop_overrides else {}),
               **summarise(rows),
               "workers": outcome.workers,
               "retried_episodes": outcome.retried_with(lambda i: plan.episode(i)[0]),
               **({"interrupted": True, "episodes_missing": sorted(set(range(spec.scenes)) - set(outcome.results))}
                  if outcome.interrupted else {}),
               "wall_time_s": round(time.perf_counter() - t0, 1)}
    if spec.out and rows:
        out = Path(spec.out)
        write_results(out, rows, summary)
        np.savez_compressed(out / "trajectories.npz", **trajectories)
        (out / "summary.md").write_text(markdown_table(summary))
    if outcome.interrupted:
        raise KeyboardInterrupt
    return summary


def write_results(out: str | Path, rows: list[dict], summary: dict) -> tuple[Path, Path]:
    """episodes.csv (one row per episode, evaluate.episode_row's fields) and summary.json
    (NaN written as null)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out / "episodes.csv", out / "summary.json"
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    json_path.write_text(dumps(summary, indent=2) + "\n")
    return csv_path, json_path


def read_results(out: str | Path) -> tuple[list[dict], dict]:
    """(rows with typed values, summary) of a run folder written by :func:`write_results`."""
    out = Path(out)
    types = {"seed": int, "viewpoint": int, "steps": int, "ik_failures": int,
             "success": lambda v: v == "True", "stopped": lambda v: v == "True",
             "stopped_at_ideal": lambda v: v == "True"}
    rows = []
    with open(out / "episodes.csv", newline="") as f:
        for r in csv.DictReader(f):
            rows.append({k: types.get(k, _float_or_str)(v) for k, v in r.items()})
    return rows, json.loads((out / "summary.json").read_text())


def _float_or_str(v: str):
    try:
        return float(v)
    except ValueError:
        return v
