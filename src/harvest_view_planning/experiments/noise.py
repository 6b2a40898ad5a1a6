"""DART's seeded command noise, one class for the expert's demonstrations (``hvp collect
--noise``) and the policy's DAgger rollouts (``hvp collect --dagger --noise``).

An Ornstein-Uhlenbeck perturbation of a 6-D twist: per step ``state = rho * state + sqrt(1 -
rho²) * std * N(0, 1)``, stationary std ``scale × (0.025 m/s, 0.125 rad/s)``, where each
episode draws its own scale in [0, ``scale``]. The generator is seeded by ``(seed, scene seed,
salt)``, so the same seed and scene give the same noise, and the expert's and the policy's
streams differ (their salts do).
"""
from __future__ import annotations

import numpy as np


class CommandNoise:
    LINEAR_STD_MPS = 0.025
    ANGULAR_STD_RAD_S = 0.125

    def __init__(self, scale: float, seed: int = 0, salt: int = 0, rho: float = 0.8):
        self.scale, self.seed, self.salt, self.rho = float(scale), int(seed), int(salt), float(rho)
        self.episode_scale = 0.0
        self.state = np.zeros(6)

    def reset(self, scene_seed: int) -> None:
        """A new episode: its generator, its scale, the perturbation back to zero."""
        self.rng = np.random.default_rng([self.seed, int(scene_seed), self.salt])
        self.episode_scale = self.scale * float(self.rng.uniform(0.0, 1.0))
        self.state = np.zeros(6)

    @property
    def active(self) -> bool:
        return self.episode_scale > 0

    def perturb(self, twist: np.ndarray) -> np.ndarray:
        """``twist`` plus the next step of the perturbation."""
        std = np.array([self.LINEAR_STD_MPS] * 3 + [self.ANGULAR_STD_RAD_S] * 3) * self.episode_scale
        self.state = self.rho * self.state + np.sqrt(1 - self.rho ** 2) * std * self.rng.standard_normal(6)
        return twist + self.state

    def hold(self) -> None:
        """The perturbation back to zero (the expert holds still: its stop is kept)."""
        self.state[:] = 0.0
