"""Plants that move: seeded disturbances of a scene during an episode.

Real plants sway and leaves shift while the arm moves, so a plan made from the first frame goes
stale; a closed-loop policy should notice from the image stream. A scene config's
``disturbance`` chooses what moves (``none``, ``sway``, ``offset`` or ``sway+offset``):

* ``sway``: every leaf (occluders included) oscillates along its own direction,
  ``p(t) = p0 + a sin(2 pi t / T + phi) u``, with amplitude ``a`` in [0.5, 1] x
  ``sway_amplitude_m`` (default 0.03 m), period ``T`` in [1.5, 3] s, phase ``phi`` and unit
  direction ``u`` drawn per leaf. Petioles and stems stay where they are.
* ``offset``: the target fruit is not where the first frame shows it: from the first control
  period on it drifts by ``target_offset_m`` (default 0.03 m) along a direction perpendicular to
  the viewpoint cap's axis (sideways or up/down as the camera sees it), along a smooth cosine
  ramp over ``offset_ramp_s`` (0.5 s), and stays there. The ground truth (visible fraction, in
  frame, distance) follows the moved fruit.

Everything is drawn from ``(scene seed, "disturbance")``: the same seed gives the same motion,
independent of the planner. A plan of scenes (:class:`~.sceneplan.ScenePlan`) may give the drift's
start as a range ``(lo, hi)``: each scene then draws its own start from its seed
(:func:`drift_start`), so one collection demonstrates drifts that come at any time. The scene itself (and its validity check and initial viewpoints) is
the undisturbed one at t = 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DISTURBANCES = ("none", "sway", "offset", "sway+offset")
DISTURBANCE_M = 0.03  # default: how far the target drifts (offset) and the leaves sway (sway), m
OFFSET_START_S = 0.1  # default: when the target starts to drift, s after the episode began
SWAYING_KINDS = ("leaf", "occluder")
UPDATE_PERIOD_S = 0.02  # the world is moved at this interval of simulated time
MAX_OFFSET_START_S = 10.0  # the latest a drift may start, s


def offset_start_problem(start) -> str:
    """Why ``start`` is not a drift start (a time in [0, 10] s, or a range (lo, hi) of them with
    lo <= hi), '' when it is one."""
    def is_time(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= MAX_OFFSET_START_S
    if isinstance(start, (tuple, list)):
        if len(start) == 2 and all(is_time(v) for v in start) and start[0] <= start[1]:
            return ""
        return f"a range of drift starts is (lo, hi) with 0 <= lo <= hi <= {MAX_OFFSET_START_S:g} s, got {start!r}"
    return "" if is_time(start) else f"must be in [0, {MAX_OFFSET_START_S:g}] s, got {start!r}"


def as_offset_start(value):
    """A drift start as given: seconds, a (lo, hi) pair (a list from JSON or YAML too), or text
    "S" or "LO:HI" (the command line, roslaunch). Returns a float or a (lo, hi) tuple; ValueError
    saying why for anything else."""
    text = value if isinstance(value, str) else None
    if text is not None:
        try:
            parts = [float(v) for v in text.split(":")]
        except ValueError:
            parts = []
        if not 1 <= len(parts) <= 2:
            raise ValueError(f"expected seconds (1.0) or a range LO:HI (0.1:1.5), got {text!r}")
        value = parts[0] if len(parts) == 1 else tuple(parts)
    elif isinstance(value, list):
        value = tuple(value)
    problem = offset_start_problem(value)
    if problem:
        raise ValueError(f"{text!r}: {problem}" if text is not None else problem)
    return value


def drift_start(scene_seed: int, start) -> float:
    """The drift start of the scene of ``scene_seed``: ``start`` itself, or for a range (lo, hi) a
    time drawn uniformly in it from the scene's seed (to 0.01 s; the same seed, the same start)."""
    if isinstance(start, (tuple, list)):
        lo, hi = (float(v) for v in start)
        return round(float(np.random.default_rng([int(scene_seed), 0x57A27]).uniform(lo, hi)), 2)
    return float(start)


@dataclass
class _Sway:
    index: int  # body index in the scene
    rest: np.ndarray  # (3,)
    direction: np.ndarray  # (3,) unit
    amplitude_m: float
    period_s: float
    phase: float


class Disturbance:
    """The motion of one episode's scene; :meth:`apply` puts the world at time ``t_s``."""

    def __init__(self, scene, kind: str = "none", sway_amplitude_m: float = DISTURBANCE_M,
                 target_offset_m: float = DISTURBANCE_M, offset_start_s: float = OFFSET_START_S,
                 offset_ramp_s: float = 0.5):
        if kind not in DISTURBANCES:
            raise ValueError(f"unknown disturbance {kind!r}; choose one of {', '.join(DISTURBANCES)}")
        self.kind = kind
        self.scene = scene
        rng = np.random.default_rng([int(scene.seed), 0xD157])
        self.sways: list[_Sway] = []
        if "sway" in kind:
            for i, b in enumerate(scene.bodies):
                if b.kind in SWAYING_KINDS:
                    u = rng.normal(size=3)
                    self.sways.append(_Sway(i, np.array(b.position, float), u / np.linalg.norm(u),
                                            float(sway_amplitude_m * rng.uniform(0.5, 1.0)),
                                            float(rng.uniform(1.5, 3.0)), float(rng.uniform(0, 2 * np.pi))))
        self.target_rest = np.array(scene.target.position, float)
        self.offset = np.zeros(3)
        if "offset" in kind:
            axis = np.asarray(scene.cap_axis, float)
            ref = np.cross(axis, [0.0, 0.0, 1.0])
            ref = ref / np.linalg.norm(ref) if np.linalg.norm(ref) > 1e-6 else np.array([1.0, 0.0, 0.0])
            up = np.cross(ref, axis)
            ang = rng.uniform(0, 2 * np.pi)
            self.offset = target_offset_m * (np.cos(ang) * ref + np.sin(ang) * up)
        self.offset_start_s, self.offset_ramp_s = float(offset_start_s), float(offset_ramp_s)
        self._applied_at: float | None = None

    @property
    def active(self) -> bool:
        return self.kind != "none"

    def target_shift(self, t_s: float) -> np.ndarray:
        """(3,) how far the target has moved from its rest position at time ``t_s``."""
        if not np.any(self.offset) or t_s <= self.offset_start_s:
            return np.zeros(3)
        s = min(1.0, (t_s - self.offset_start_s) / self.offset_ramp_s)
        return self.offset * 0.5 * (1 - np.cos(np.pi * s))

    def sway_position(self, sway: _Sway, t_s: float) -> np.ndarray:
        return sway.rest + sway.amplitude_m * np.sin(2 * np.pi * t_s / sway.period_s + sway.phase) * sway.direction

    def apply(self, world, t_s: float) -> None:
        """Move the world's bodies to their places at ``t_s`` (every UPDATE_PERIOD_S at most)."""
        if not self.active:
            return
        t_q = np.floor(t_s / UPDATE_PERIOD_S + 1e-9) * UPDATE_PERIOD_S
        if self._applied_at is not None and abs(t_q - self._applied_at) < 1e-9:
            return
        self._applied_at = t_q
        for sw in self.sways:
            world.move_body(sw.index, self.sway_position(sw, t_q))
        if np.any(self.offset):
            world.move_body(self.scene.target_index, self.target_rest + self.target_shift(t_q))

    def restore(self, world) -> None:
        """Put every moved body back at rest (the scene as generated)."""
        for sw in self.sways:
            world.move_body(sw.index, sw.rest)
        if np.any(self.offset):
            world.move_body(self.scene.target_index, self.target_rest)
        self._applied_at = None
