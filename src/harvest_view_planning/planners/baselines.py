"""Simple reference planners that use no privileged information."""
from __future__ import annotations

import numpy as np

from ..arm.motion import MotionLimits


class RandomPlanner:
    """A seeded random walk in camera-twist space: the lower bound. Each step keeps 80 % of the
    previous twist and adds noise, scaled to half the motion limits."""

    name = "random"

    def __init__(self, seed: int = 0, limits: MotionLimits | None = None, inertia: float = 0.8):
        self.seed = seed
        self.limits = limits or MotionLimits()
        self.inertia = inertia
        self._episode = 0  # episodes that have acted: the k-th draws from rng (seed, k)
        self.reset(None, None)

    def reset(self, sim, reset) -> None:
        """Start an episode. Resets before its first action do not count twice, so planner_node
        (reset, then start) and the in-process runner draw the same walk for the same episode."""
        self._rng = None
        self._twist = np.zeros(6)

    def seek(self, episode: int) -> None:
        """Make the next episode the ``episode``-th walk: a Ray worker handed episodes 1, 4, ...
        of a run draws the walks one process running them all in turn would draw."""
        self._episode = int(episode)

    def act(self, obs) -> np.ndarray:
        if self._rng is None:
            self._rng = np.random.default_rng([self.seed, self._episode])
            self._episode += 1
        noise = self._rng.normal(0.0, 1.0, 6)
        self._twist = self.inertia * self._twist + (1 - self.inertia) * noise
        v = self._twist[:3] / max(np.linalg.norm(self._twist[:3]), 1e-9) * 0.5 * self.limits.max_linear_speed_mps
        w = self._twist[3:] / max(np.linalg.norm(self._twist[3:]), 1e-9) * 0.5 * self.limits.max_angular_speed_rad_s
        return np.concatenate([v, w])

    def done(self) -> bool:
        return False
