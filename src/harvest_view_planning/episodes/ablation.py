"""Ablations of a planner's inputs, as a standing diagnostic of whether a policy closes the loop.

``hvp evaluate --ablate MODE`` wraps the planner so that it sees a doctored observation stream
while the world, the motion limits and the ground truth stay as they are:

* ``frozen-image``: the first frame of the episode, repeated for every step (Δp stays live).
  A closed-loop policy should lose a lot here; one that plans from its first frame loses nothing.
* ``blank-image``: a uniform grey image and a flat depth of 0.3 m throughout.
* ``zero-dp``: the live images, the pose change Δp forced to zero.
* ``first-action``: the planner is asked once, at the first step, and its twist is sent at every
  step after that; it never stops itself. A constant twist in the camera's frame is a screw
  motion, which, aimed from the first frame, can orbit the fruit as the expert does: this is what
  the task gives to no feedback at all, the floor under ``frozen-image``.

The *closed-loop gain* is success with the live stream minus success with the frozen first frame
on the same scenes (``hvp report`` prints it when both runs are given).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import HvpError

ABLATIONS = ("frozen-image", "blank-image", "zero-dp", "first-action")
BLANK_GREY = 128
BLANK_DEPTH_M = 0.3


class AblatedPlanner:
    """A planner that sees ``mode``'s doctored observations; everything else passes through."""

    def __init__(self, planner, mode: str):
        if mode not in ABLATIONS:
            raise HvpError(f"unknown ablation {mode!r}; choose one of {', '.join(ABLATIONS)}")
        self.planner, self.mode = planner, mode
        self.name = planner.name
        self._first = None
        self._first_action = None

    def __getattr__(self, item):  # config, policy, ... of the wrapped planner
        return getattr(self.planner, item)

    def reset(self, sim, reset) -> None:
        self._first = None
        self._first_action = None
        self.planner.reset(sim, reset)

    def observe(self, obs):
        """The observation the wrapped planner is given instead of ``obs``."""
        if self.mode == "zero-dp":
            return replace(obs, delta_pose=np.zeros_like(np.asarray(obs.delta_pose, float)))
        if self.mode == "frozen-image":
            if self._first is None:
                self._first = (obs.rgb.copy(), obs.depth.copy())
            return replace(obs, rgb=self._first[0], depth=self._first[1])
        rgb = np.full_like(obs.rgb, BLANK_GREY)
        depth = np.full_like(obs.depth, BLANK_DEPTH_M)
        return replace(obs, rgb=rgb, depth=depth)

    def act(self, obs) -> np.ndarray:
        if self.mode == "first-action":
            if self._first_action is None:
                self._first_action = np.array(self.planner.act(obs), dtype=float, copy=True)
            return self._first_action.copy()
        return self.planner.act(self.observe(obs))

    def done(self) -> bool:
        return False if self.mode == "first-action" else self.planner.done()
