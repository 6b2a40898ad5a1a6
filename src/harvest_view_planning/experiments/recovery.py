"""Recovery demonstrations (DAgger-style, as in HG-DAgger): the learned policy drives, and at a
seeded step (or at its first refused action) the scripted expert takes over from wherever the
policy has brought the camera and finishes the episode. Only the expert's part is kept, as a
demonstration that starts in a state the policy itself reaches: the states behind the
compounding errors that plain behaviour cloning never sees.

``hvp collect --recovery CHECKPOINT`` writes these episodes in the same HDF5 layout as ordinary
demonstrations; train on both folders' episodes together (``hvp train --data A --data B``).

The expert takes over at the speed the camera already has (its path starts on its plateau,
``ExpertConfig.ramp_up = False``), and each kept step is labelled with the expert's own command
there, so the first labels say "go on from here", not "brake and start again from rest".
``--goal-depth`` applies as in plain collection.
"""
from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..episodes.dataset import write_episode
from ..episodes.episode import Episode
from ..arm.motion import clamp_twist


class TakeoverPlanner:
    """The policy until ``takeover_step`` (or its first refused action, or its own stop), then
    the expert."""

    name = "act+expert"

    def __init__(self, policy, expert, min_step: int = 3, max_step: int = 25, seed: int = 0):
        self.policy, self.expert = policy, expert
        self.min_step, self.max_step = min_step, max_step
        self.seed = seed
        self.switch_step: int | None = None
        self.labels: list[np.ndarray] = []  # the expert's commands from the takeover on

    def reset(self, sim, reset) -> None:
        self.sim, self._reset = sim, reset
        self.rng = np.random.default_rng([self.seed, int(reset.scene.seed)])
        self.takeover_step = int(self.rng.integers(self.min_step, self.max_step + 1))
        self.switch_step = None
        self.labels = []
        self.policy.reset(sim, reset)

    def act(self, obs) -> np.ndarray:
        if self.switch_step is None and (obs.step >= self.takeover_step or not obs.last_action_ok):
            self._take_over(obs)
        if self.switch_step is None:
            twist = np.asarray(self.policy.act(obs), dtype=float)
            if not self.policy.done():
                return twist
            self._take_over(obs)  # it stopped (often just short of the ideal view): the expert answers instead
        twist = np.asarray(self.expert.act(obs), dtype=float)
        self.labels.append(twist)
        return twist

    def _take_over(self, obs) -> None:
        self.switch_step = obs.step
        self.expert.reset(self.sim, self._reset)  # searches from the camera's current pose
        if self.expert.plan is not None:
            self.expert.plan.start_step = obs.step

    def segment_labels(self, length: int) -> np.ndarray:
        """(length, 6) labels of the kept segment (from the takeover on): the expert's commands
        scaled to the motion limits as the executor scales them, zero for the last observation."""
        out = np.zeros((length, 6))
        for i, twist in enumerate(self.labels[:length - 1]):
            out[i] = clamp_twist(twist, self.expert.limits)
        return out

    def done(self) -> bool:
        return self.expert.done() if self.switch_step is not None else False  # a policy stop is a takeover


def slice_episode(ep: Episode, start: int) -> Episode:
    """The steps from ``start`` on, as an episode of its own (times from zero)."""
    # its times count steps from the takeover only: no thinking time of the whole episode's
    rate = float(ep.metadata.get("control_rate_hz", 10.0))
    meta = {"takeover_step": int(start), "steps": int(ep.length - start - 1), "compute_overflow_s": 0.0}
    if ep.metadata.get("success_step", -1) >= 0:
        meta["success_step"] = int(ep.metadata["success_step"] - start)
        meta["time_to_ideal_s"] = float(meta["success_step"] / rate)
    stop = int(ep.metadata.get("stop_step", -1))
    if stop >= start:
        meta["stop_step"], meta["time_to_stop_s"] = stop - start, float((stop - start) / rate)
    elif stop >= 0:  # stopped before the takeover: not a stop of this segment
        meta.update(stop_step=-1, time_to_stop_s=float("nan"), stopped=False, stopped_at_ideal=False)
    part = ep.rows(slice(start, None), **meta)
    return replace(part, time_s=part.time_s - ep.time_s[start])


class RecoveryJob:
    """``hvp collect --recovery``'s episodes as a :class:`~.parallel.EpisodeJob`: each worker
    loads the policy and builds a simulator once; an episode comes back as its kept segment and
    labels (None when the policy solved it or the expert failed after the takeover)."""

    def __init__(self, spec, checkpoint: str):
        self.spec, self.checkpoint = spec, checkpoint

    def open(self):
        import torch

        from ..act.policy import ActPlanner, load_checkpoint
        from ..episodes.episode import EpisodeRunner, RunnerConfig, observation_size
        from ..planners.expert import ExpertConfig, ScriptedExpert
        spec = self.spec
        torch.set_num_threads(1)
        policy = ActPlanner(load_checkpoint(self.checkpoint))
        runner = EpisodeRunner.in_new_simulator(RunnerConfig(hold_steps=spec.hold_steps, max_steps=spec.max_steps + 25,
                                                             image_size=observation_size(policy)))
        expert = ScriptedExpert(ExpertConfig(goal_depth=spec.goal_depth, ramp_up=False))
        planner = TakeoverPlanner(policy, expert, seed=spec.seed, max_step=spec.takeover_max_step)
        return runner, planner

    def run(self, state, i: int) -> tuple[str, Episode | None, np.ndarray | None]:
        runner, planner = state
        seed, scene_cfg, vp = self.spec.episode_plan(i)
        ep = runner.run(planner, seed, scene_cfg, vp, self.spec.density, demonstrator="expert-recovery",
                        wrap_viewpoint=True, extra_metadata={"recovery_checkpoint": str(self.checkpoint)})
        if planner.switch_step is None:
            return "policy_solved", None, None  # the policy reached the ideal view itself: nothing to correct
        if not ep.success:
            return "expert_failed", None, None
        seg = slice_episode(ep, planner.switch_step)
        return "written", seg, planner.segment_labels(seg.length)

    def close(self, state) -> None:
        state[0].sim.close()


def collect_recovery(spec, checkpoint: str, progress: bool = True, workers: int = 1, address: str | None = None) -> dict:
    """Episodes of ``spec`` (a CollectSpec: scenes, crops, occlusion, out) driven by the policy
    in ``checkpoint`` until the expert takes over; writes the expert's parts that succeed, here
    as each comes back from its worker (:func:`~.parallel.run_episodes`)."""
    from ..common.parallel import run_episodes

    def write(i, result) -> str:
        kind, seg, labels = result
        if kind == "written":
            write_episode(Path(spec.out) / f"episode_{i:04d}.hdf5", seg, actions=labels)
        return kind

    def postfix(kinds):
        return {"written": kinds.count("written"), "policy_solved": kinds.count("policy_solved")}
    t0 = time.perf_counter()
    outcome = run_episodes(RecoveryJob(spec, checkpoint), spec.episodes, workers, address, on_result=write,
                           desc="recovery", progress=progress, postfix=postfix)
    if outcome.interrupted:
        raise KeyboardInterrupt
    kinds = outcome.in_order()
    return {"episodes": spec.episodes, "written": kinds.count("written"),
            "policy_solved_before_takeover": kinds.count("policy_solved"),
            "expert_failed_after_takeover": kinds.count("expert_failed"), "out": str(spec.out),
            "workers": outcome.workers, "retried_episodes": outcome.retried_with(lambda i: spec.episode_plan(i)[0]),
            "wall_time_s": round(time.perf_counter() - t0, 1)}
