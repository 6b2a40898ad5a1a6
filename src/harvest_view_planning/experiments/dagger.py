"""True DAgger rounds (Ross et al. 2011): the learned policy drives the whole episode and the
scripted expert labels every state the policy visits with the command it would give there.

``hvp collect --dagger CHECKPOINT`` writes these episodes in the dataset's HDF5 layout: the
observations are the policy's own (its images, its Δp, its IK refusals), the action labels the
expert's, and the ideal-view labels (the done head's targets) the ground truth of each visited
state. Unlike ``--recovery`` (HG-DAgger: the expert takes over and only its part is kept), the
policy's mistakes stay in the data together with their corrections, including the states after
it has passed an ideal view or stopped short of one. Aggregate the rounds' folders with the
demonstrations (``hvp train --init CHECKPOINT --data DEMOS --data ROUND1 ...``).

The label at a state: the expert keeps a path (its own search from where the camera was, every
waypoint aimed at the target) and answers with the twist that brings the camera from its current
pose to the waypoint ``lookahead`` steps after the nearest one on that path in that time (the
path's own speed, plus a correction of the gap spread over 0.4 s rather than demanded in one
step, which would saturate the angular limit for a few degrees of aim), scaled to the motion
limits as the executor scales it. When the camera is further than ``replan_m`` (or
``replan_rad``) from every waypoint, or at the end of the path, the label is "hold still" if the
view is ideal (a fresh search would always lead elsewhere) and otherwise comes from a new search
from the current pose (its path then starts at plateau speed: the camera is moving). Once the
label has said "hold still" ``hold_steps`` times in a row the episode ends there. A state
from which the expert finds no path ends the episode too (the labelled prefix is kept).

``--noise`` perturbs the policy's executed commands as DART perturbs the expert's (seeded
Ornstein-Uhlenbeck noise, per-episode scale), so the rounds also visit states just beside the
policy's own path; the labels are never perturbed.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..episodes.dataset import write_episode
from ..errors import HvpError
from ..common.geometry import invert_transform, rotation_angle, se3_log
from ..arm.motion import clamp_twist
from .noise import CommandNoise


class DaggerLabeller:
    """A planner that executes ``policy`` (plus optional seeded noise) and records the
    ``expert``'s label of every state in ``labels`` (None where it found no path)."""

    name = "act-dagger"

    def __init__(self, policy, expert, replan_m: float = 0.015, replan_rad: float = 0.15, hold_steps: int = 3,
                 lookahead: int = 4, noise: float = 0.0, seed: int = 0, rho: float = 0.8):
        self.policy, self.expert = policy, expert
        self.replan_m, self.replan_rad, self.hold_steps = float(replan_m), float(replan_rad), int(hold_steps)
        self.noise = CommandNoise(noise, seed, salt=11, rho=rho)
        self.lookahead = int(lookahead)
        self.labels: list[np.ndarray | None] = []
        self.searches = 0

    def reset(self, sim, reset) -> None:
        self.sim = sim
        self.policy.reset(sim, reset)
        self.expert.sim = sim
        self.noise.reset(reset.scene.seed)
        self.labels = []
        self.searches = 0
        self.held = 0
        self.unlabelled = False
        self._plan(0, ramp_up=True)

    def _plan(self, step: int, ramp_up: bool) -> None:
        self.searches += 1
        self.plan = self.expert.plan_from_here(step, ramp_up)
        if self.plan is not None:
            self.path = [self.sim.camera_pose_world()] + list(self.plan.waypoints)

    def _nearest(self, pose: np.ndarray) -> tuple[int, float, float]:
        d = [float(np.linalg.norm(w[:3, 3] - pose[:3, 3])) for w in self.path]
        j = int(np.argmin(d))
        return j, d[j], rotation_angle(pose[:3, :3].T @ self.path[j][:3, :3])

    def label(self, step: int) -> np.ndarray | None:
        """The expert's command at the current state (None: it finds no path from here)."""
        if self.plan is None:
            return None
        pose = self.sim.camera_pose_world()
        j, dist, turn = self._nearest(pose)
        if dist > self.replan_m or turn > self.replan_rad or j == len(self.path) - 1:
            if self.sim.visibility().ideal_view:
                return np.zeros(6)  # off its path or at its end, and the view is ideal: stay
            self._plan(step, ramp_up=False)
            if self.plan is None:
                return None
            j, _, _ = self._nearest(pose)
            if j == len(self.path) - 1:
                return np.zeros(6)
        k = min(self.lookahead, len(self.path) - 1 - j)
        twist = se3_log(invert_transform(pose) @ self.path[j + k]) / (k * self.expert.dt)
        return clamp_twist(twist, self.expert.limits)

    def act(self, obs) -> np.ndarray:
        label = None if self.unlabelled else self.label(obs.step)
        self.labels.append(label)
        if label is None:
            self.unlabelled = True
            return np.zeros(6)
        self.held = self.held + 1 if not np.any(label) else 0
        if self.done():
            return np.zeros(6)
        twist = np.asarray(self.policy.act(obs), dtype=float)
        if self.noise.active and np.any(twist):
            twist = self.noise.perturb(twist)
        return twist

    def done(self) -> bool:
        return self.unlabelled or self.held >= self.hold_steps

    def labelled_length(self, length: int) -> int:
        """Observations to keep: up to the first state the expert could not label."""
        for i, lab in enumerate(self.labels[:length]):
            if lab is None:
                return i
        return length

    def episode_labels(self, length: int) -> np.ndarray:
        """(length, 6) labels of the kept steps; the last observation's (nothing follows it) is
        the expert's label there when it has one, else zero."""
        out = np.zeros((length, 6))
        for i in range(min(length, len(self.labels))):
            if self.labels[i] is not None:
                out[i] = self.labels[i]
        return out


class DaggerJob:
    """``hvp collect --dagger``'s episodes as a :class:`~.parallel.EpisodeJob`: each worker loads
    the policy and builds a simulator once; an episode comes back with the labeller's counts and,
    with at least two labelled observations, the episode to write and its labels."""

    def __init__(self, spec, checkpoint: str):
        if spec.track_target:  # the labeller reads the path as planned (DaggerLabeller.label)
            raise HvpError("--track-target is not built for --dagger: its labels follow the expert's path as planned")
        self.spec, self.checkpoint = spec, checkpoint

    def open(self):
        import torch

        from ..act.policy import ActPlanner, load_checkpoint
        from ..episodes.episode import EpisodeRunner, RunnerConfig, observation_size
        from ..planners.expert import ExpertConfig, ScriptedExpert
        torch.set_num_threads(1)
        policy = ActPlanner(load_checkpoint(self.checkpoint), stop=False)
        runner = EpisodeRunner.in_new_simulator(RunnerConfig(max_steps=self.spec.max_steps, stop_on_success=False,
                                                             image_size=observation_size(policy)))
        expert = ScriptedExpert(ExpertConfig(goal_depth=self.spec.goal_depth))
        labeller = DaggerLabeller(policy, expert, noise=self.spec.noise, seed=self.spec.seed)
        return runner, labeller

    def run(self, state, i: int) -> dict:
        runner, labeller = state
        spec = self.spec
        seed, scene_cfg, vp = spec.episode_plan(i)
        ep = runner.run(labeller, seed, scene_cfg, vp, spec.density, demonstrator="act-dagger",
                        wrap_viewpoint=True,
                        extra_metadata={"dagger_checkpoint": str(self.checkpoint), "dart_noise": spec.noise,
                                        "goal_depth": spec.goal_depth})
        keep = labeller.labelled_length(ep.length)
        out = {"reached": ep.success, "searches": labeller.searches, "unlabelled": keep < ep.length,
               "episode": None, "labels": None}
        if keep >= 2:
            if keep < ep.length:
                ep = ep.rows(slice(0, keep), steps=keep - 1, truncated_unlabelled=True)
            ep.metadata["dagger_episode_scale"] = labeller.noise.episode_scale
            # training keeps successful episodes, and these: every labelled state is a
            # demonstration of what to do from it, whatever the policy then did
            ep.metadata["expert_labels_every_step"] = True
            out["episode"], out["labels"] = ep, labeller.episode_labels(ep.length)
        return out

    def close(self, state) -> None:
        state[0].sim.close()


def collect_dagger(spec, checkpoint: str, progress: bool = True, workers: int = 1, address: str | None = None) -> dict:
    """Episodes of ``spec`` (a CollectSpec: scenes, crops, occlusion, disturbance, noise, out)
    driven by the policy in ``checkpoint`` (its stop rule off: the labeller ends an episode),
    every visited state labelled by the expert; writes every episode with at least two
    labelled observations, here as each comes back from its worker (:func:`~.parallel.run_episodes`)."""
    from ..common.parallel import run_episodes

    def write(i, result) -> dict:
        ep = result.pop("episode")
        if ep is not None:
            write_episode(Path(spec.out) / f"episode_{i:04d}.hdf5", ep, actions=result.pop("labels"))
            result["states"] = ep.length
        return result

    def postfix(done):
        return {"written": sum("states" in r for r in done), "policy_reached": sum(r["reached"] for r in done)}
    t0 = time.perf_counter()
    outcome = run_episodes(DaggerJob(spec, checkpoint), spec.episodes, workers, address, on_result=write,
                           desc="dagger", progress=progress, postfix=postfix)
    if outcome.interrupted:
        raise KeyboardInterrupt
    done = outcome.in_order()
    return {"episodes": spec.episodes, "written": sum("states" in r for r in done),
            "states": sum(r.get("states", 0) for r in done), "policy_reached": sum(r["reached"] for r in done),
            "expert_searches": sum(r["searches"] for r in done), "ended_unlabelled": sum(r["unlabelled"] for r in done),
            "out": str(spec.out), "workers": outcome.workers,
            "retried_episodes": outcome.retried_with(lambda i: spec.episode_plan(i)[0]),
            "wall_time_s": round(time.perf_counter() - t0, 1)}
