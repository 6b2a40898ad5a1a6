"""``hvp collect``: scripted-expert demonstrations on the train split, written as the training
dataset (one HDF5 per episode) and, with ``--bags``, one rosbag per episode too.

Episode i uses train scene ``seed + i``, the crop given (or the nine in turn with ``all``),
the occlusion level given (or light/medium/heavy in turn with ``mixed``) and initial viewpoint
``i`` modulo the scene's count at the given density (a :class:`~.sceneplan.ScenePlan`). Failed episodes are kept with
success = false; training skips them by default.

``--noise SCALE`` injects seeded, temporally correlated noise into the expert's commands while it
demonstrates (DART, Laskey et al. 2017): the camera drifts off the expert's path, the expert's
closed loop corrects it, and the training label of each step is the expert's own (clean,
speed-limited) command in the state actually reached. The pose change Δp then shows the noisy
motion, not the label, so a learner cannot copy its last motion; the correction can only be read
from the image. ``--goal-depth`` makes the expert end its paths deeper inside the ideal region.

``--expert feedback`` demonstrates with :class:`~.planners.expert.FeedbackExpert`: each command a
function of the current pose, the last step's motion and the goal, instead of a pull back to the
waypoint of a path planned at the start (what the path expert's DART labels ask, and no single
frame shows).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..world.config import SceneConfig
from ..episodes.dataset import write_episode
from ..errors import HvpError, SceneError
from ..world.disturbance import DISTURBANCE_M, OFFSET_START_S
from ..world.sceneplan import ScenePlan
from .noise import CommandNoise


EXPERTS = ("path", "feedback")


@dataclass
class CollectSpec:
    episodes: int
    seed: int = 0
    crop: str = "pepper"  # or "all"
    occlusion: str = "mixed"  # or a level
    density: int | None = None
    out: Path = Path("out/demos")
    bags: bool = False
    hold_steps: int = 3
    max_steps: int = 50
    split: str = "train"
    noise: float = 0.0  # DART noise scale: 1 = OU noise of 0.025 m/s and 0.125 rad/s (stationary std)
    goal_depth: float = 0.0  # ExpertConfig.goal_depth
    takeover_max_step: int = 25  # --recovery: the expert takes over at a seeded step in 3..this
    disturbance: str = "none"  # plants that move (disturbance.DISTURBANCES)
    disturbance_m: float = DISTURBANCE_M  # how far they move (ScenePlan.disturbance_m)
    offset_start_s: float | tuple = OFFSET_START_S  # offset: when the target starts to drift (or a range: ScenePlan)
    track_target: bool = False  # ExpertConfig.track_target: the expert's path follows a target that moves
    image_size: tuple[int, int] | None = None  # (width, height) of the recorded images; None: the camera config's
    expert: str = "path"  # "path": ScriptedExpert follows the path it planned; "feedback": FeedbackExpert

    def __post_init__(self):
        if self.episodes < 1:
            raise SceneError(f"--episodes must be >= 1, got {self.episodes}")
        self.scenes = ScenePlan(self.episodes, self.seed, self.crop, self.occlusion, self.split, self.disturbance,
                                self.disturbance_m, self.offset_start_s)
        if not 0 <= self.noise <= 3:
            raise SceneError(f"--noise must be in [0, 3], got {self.noise}")
        if not 3 <= self.takeover_max_step <= 500:
            raise SceneError(f"--takeover-max-step must be in 3..500, got {self.takeover_max_step}")
        if not 0 <= self.goal_depth <= 1:
            raise SceneError(f"--goal-depth must be in [0, 1], got {self.goal_depth}")
        if self.expert not in EXPERTS:
            raise SceneError(f"--expert must be one of {', '.join(EXPERTS)}, got {self.expert!r}")
        if self.expert == "feedback" and self.track_target:
            raise SceneError("--track-target is how the path expert follows a moving target: --expert feedback "
                             "always heads for the target where it is now")
        self.out = Path(self.out)

    def episode_plan(self, i: int) -> tuple[int, SceneConfig, int]:
        return self.scenes.episode(i)


class NoisyExpert:
    """The expert with DART noise on its commands: ``act`` returns the expert's twist plus a
    :class:`~.noise.CommandNoise` perturbation, seeded per episode by ``(seed, scene seed)``;
    every episode draws its own scale in [0, ``scale``]. No noise while the expert holds still
    (so its stop is kept). ``labels`` holds the clean commands, scaled to the motion limits as
    the executor scales them, one per step."""

    name = "expert"

    def __init__(self, expert, scale: float, seed: int = 0, rho: float = 0.8):
        self.expert = expert
        self.noise = CommandNoise(scale, seed, salt=7, rho=rho)
        self.labels: list[np.ndarray] = []

    def reset(self, sim, reset) -> None:
        self.expert.reset(sim, reset)
        self.noise.reset(reset.scene.seed)
        self.labels = []

    def act(self, obs) -> np.ndarray:
        from ..arm.motion import clamp_twist
        clean = np.asarray(self.expert.act(obs), dtype=float)
        self.labels.append(clamp_twist(clean, self.expert.limits))
        if not np.any(clean) or not self.noise.active:
            self.noise.hold()
            return clean
        return self.noise.perturb(clean)

    def done(self) -> bool:
        return self.expert.done()

    def episode_labels(self, length: int) -> np.ndarray:
        """(length, 6): the clean commands, zero for the last observation (nothing follows)."""
        out = np.zeros((length, 6))
        n = min(len(self.labels), length - 1)
        out[:n] = np.array(self.labels[:n]).reshape(-1, 6)
        return out


class CollectJob:
    """``hvp collect``'s episodes as a :class:`~.parallel.EpisodeJob`: each worker builds a
    simulator, the runner and the expert once; an episode comes back with its training labels
    (the clean commands under DART noise, else None) for the driver to write."""

    def __init__(self, spec: CollectSpec):
        self.spec = spec

    def open(self):
        from ..episodes.episode import EpisodeRunner, RunnerConfig
        from ..planners.expert import ExpertConfig, FeedbackExpert, ScriptedExpert
        spec = self.spec
        runner = EpisodeRunner.in_new_simulator(RunnerConfig(hold_steps=spec.hold_steps, max_steps=spec.max_steps,
                                                             image_size=spec.image_size))
        expert = ScriptedExpert(ExpertConfig(goal_depth=spec.goal_depth, track_target=spec.track_target))
        if spec.expert == "feedback":
            expert = FeedbackExpert(expert)
        noisy = NoisyExpert(expert, spec.noise, spec.seed) if spec.noise > 0 else None
        return runner, expert, noisy

    def run(self, state, i: int):
        runner, expert, noisy = state
        spec = self.spec
        seed, scene_cfg, vp = spec.episode_plan(i)
        extra = {"dart_noise": spec.noise, "goal_depth": spec.goal_depth,
                 **({"track_target": True} if spec.track_target else {}),
                 **({"expert": spec.expert} if spec.expert != "path" else {})}
        ep = runner.run(noisy or expert, seed, scene_cfg, vp, spec.density, demonstrator="expert",
                        wrap_viewpoint=True, extra_metadata=extra)
        if noisy is None:
            return ep, None
        ep.metadata["dart_episode_scale"] = noisy.noise.episode_scale
        return ep, noisy.episode_labels(ep.length)

    def close(self, state) -> None:
        state[0].sim.close()


def collect(spec: CollectSpec, progress: bool = True, write_bag=None, workers: int = 1,
            address: str | None = None) -> dict:
    """Run the expert in-process (or on ``workers`` Ray workers, :func:`~.parallel.run_episodes`)
    over ``spec.episodes`` episodes; returns the summary. Each episode's file is written here as
    it comes back, the same bytes whichever worker played it. ``write_bag(path, episode,
    vfov_deg)`` writes each episode's rosbag when ``spec.bags``. Ctrl-C keeps the files of the
    episodes that finished and raises KeyboardInterrupt again."""
    from ..world.config import SimConfig
    from ..common.parallel import run_episodes
    if spec.bags and write_bag is None:
        raise HvpError("bags were asked for but no bag writer was given (the command line passes "
                       "ros.bags.write_episode_bag; the core does not import the ROS edge)")
    vfov_deg = SimConfig().camera.vfov_deg

    def write(i, result) -> dict:
        ep, actions = result
        name = f"episode_{i:04d}"
        write_episode(spec.out / f"{name}.hdf5", ep, actions=actions)
        if spec.bags:
            write_bag(spec.out / "bags" / f"{name}.bag", ep, vfov_deg)
        return ep.metadata

    def postfix(rows):
        return {"success": f"{sum(r['success'] for r in rows)}/{len(rows)}", "steps": rows[-1]["steps"]}
    t0 = time.perf_counter()
    outcome = run_episodes(CollectJob(spec), spec.episodes, workers, address, on_result=write, desc="collect",
                           progress=progress, postfix=postfix)
    if outcome.interrupted:
        raise KeyboardInterrupt
    rows = outcome.in_order()
    wall = time.perf_counter() - t0
    ok = [r for r in rows if r["success"]]
    return {
        "episodes": len(rows), "success_rate": len(ok) / len(rows), "successful": len(ok),
        "mean_steps": float(np.mean([r["steps"] for r in rows])),
        "mean_time_to_ideal_s": float(np.mean([r["time_to_ideal_s"] for r in ok])) if ok else float("nan"),
        "failed": [{"seed": r["seed"], "crop": r["crop"], "occlusion": r["occlusion"], "viewpoint": r["viewpoint"]}
                   for r in rows if not r["success"]],
        "out": str(spec.out), "bags": spec.bags, "noise": spec.noise, "goal_depth": spec.goal_depth,
        "workers": outcome.workers, "retried_episodes": outcome.retried_with(lambda i: spec.episode_plan(i)[0]),
        "wall_time_s": round(wall, 1),
    }
