"""Position control of the arm along a commanded joint trajectory, within velocity limits.

The follower stands in for ros_control's joint trajectory controller: a validated trajectory
(names, time_from_start, positions) replaces the current one and is interpolated linearly from
the joints at the moment it arrives; each control step moves every joint towards the
interpolated set-point by at most its velocity limit times the step. As in
joint_trajectory_controller, time_from_start counts from the trajectory's start time (its
header stamp; zero = on arrival): a trajectory that arrives ``elapsed_s`` after its start skips
the points already past and reaches the next one at its own time, so a stream of overlapping
trajectories (ik_node's) keeps one continuous timing. :meth:`TrajectoryFollower.stop` holds the
joints where they are (an empty trajectory does that).

Never faster than planned. A trajectory that arrives late is shifted later rather than run on
its schedule from joints still behind it, so the arm can run behind what its sender planned.
The sender plans the next trajectory from where its schedule puts the arm; replacing a running
trajectory, the follower measures the new first segment from that point (the previous
trajectory's set-point as sent, not as shifted) and gives the arm, pro rata of the distance it
really has to go, at least that segment's time. Catching up from the late arm instead ran the
camera at 1.5 times its limit (the fuzz tier's 1 kHz burst: a first trajectory 60 ms late in
transit, the next queued behind it). An arm on its sender's schedule runs every trajectory as
sent.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import TrajectoryError
from .robot import ARM_JOINTS


@dataclass
class TrajectoryPoint:
    time_from_start_s: float
    positions: np.ndarray  # (6,) ARM_JOINTS order


def validate_trajectory(joint_names, points: list[tuple[float, list[float]]], lower: np.ndarray,
                        upper: np.ndarray) -> list[TrajectoryPoint]:
    """Check a trajectory command and reorder it to ARM_JOINTS; raise TrajectoryError naming
    what is wrong. Every arm joint must be named exactly once."""
    names = list(joint_names)
    unknown = [n for n in names if n not in ARM_JOINTS]
    if unknown:
        raise TrajectoryError(f"unknown joint name(s) {unknown}; the arm's joints are {list(ARM_JOINTS)}")
    if len(set(names)) != len(names):
        raise TrajectoryError(f"duplicate joint names in {names}")
    missing = [n for n in ARM_JOINTS if n not in names]
    if missing:
        raise TrajectoryError(f"trajectory must name every arm joint; missing {missing}")
    if not points:
        raise TrajectoryError("trajectory has no points")
    order = [names.index(n) for n in ARM_JOINTS]
    out: list[TrajectoryPoint] = []
    last_t = -np.inf
    for k, (t, pos) in enumerate(points):
        pos = np.asarray(pos, dtype=float)
        if pos.shape != (len(names),):
            raise TrajectoryError(f"point {k} has {pos.size} positions for {len(names)} joints")
        if not np.isfinite(t) or not np.all(np.isfinite(pos)):
            raise TrajectoryError(f"point {k} contains NaN or infinite values: t={t}, positions={pos.tolist()}")
        if t < 0 or t <= last_t:
            raise TrajectoryError(f"point {k}: time_from_start must be >= 0 and increasing, got {t} after {last_t}")
        pos = pos[order]
        bad = np.nonzero((pos < lower - 1e-9) | (pos > upper + 1e-9))[0]
        if bad.size:
            i = int(bad[0])
            raise TrajectoryError(f"point {k}: {ARM_JOINTS[i]} = {pos[i]:.4f} rad is outside its limits "
                                  f"[{lower[i]:.4f}, {upper[i]:.4f}]")
        out.append(TrajectoryPoint(float(t), pos))
        last_t = t
    return out


def _interpolate(start_s: float, start: np.ndarray, points: list[TrajectoryPoint], t: float) -> np.ndarray:
    """Joint-linear set-point at ``t`` (>= ``start_s``) of a motion from ``start`` at ``start_s``
    through ``points``; their last one after the end."""
    prev_t, prev_q = start_s, start
    for p in points:
        if t <= p.time_from_start_s:
            span = p.time_from_start_s - prev_t
            a = 1.0 if span <= 0 else (t - prev_t) / span
            return prev_q + a * (p.positions - prev_q)
        prev_t, prev_q = p.time_from_start_s, p.positions
    return prev_q


class TrajectoryFollower:
    def __init__(self, initial: np.ndarray, velocity_limits: np.ndarray):
        self.positions = np.asarray(initial, dtype=float).copy()
        self.velocity_limits = np.asarray(velocity_limits, dtype=float)
        self._points: list[TrajectoryPoint] = []
        self._start_positions = self.positions.copy()
        self._start_s = 0.0
        self._elapsed = 0.0
        self._sent: list[TrajectoryPoint] = []  # the running trajectory as sent (unshifted), from the point before

    @property
    def active(self) -> bool:
        return bool(self._points)

    def reset(self, positions: np.ndarray) -> None:
        self.positions = np.asarray(positions, dtype=float).copy()
        self._points = []
        self._sent = []

    def stop(self) -> None:
        """Hold the joints where they are now (drop the trajectory)."""
        self._points = []
        self._sent = []

    def set_trajectory(self, points: list[TrajectoryPoint], elapsed_s: float = 0.0) -> None:
        """Replace the current trajectory (as a new goal pre-empts the old one). ``elapsed_s``:
        how long ago the trajectory started (its stamp's age); points already past are skipped
        and the motion to the next one starts from the current joints now. An empty list stops
        the arm."""
        elapsed_s = max(0.0, float(elapsed_s))
        running = bool(self._points and self._sent)
        # Where the running trajectory, as its sender sent it, has the arm now (None at rest) ...
        scheduled = self._sent_setpoint(self._elapsed) if running else None
        # ... and the fastest it was sent to move there: a replacement that holds where that schedule
        # has the arm (no rate of its own) makes up the arm's lag no faster than this
        sent_rate = self._sent_rate(self._elapsed) if running else 0.0
        ahead = [p for p in points if p.time_from_start_s > elapsed_s]
        past = [p for p in points if p.time_from_start_s <= elapsed_s]
        if points and not ahead:  # all past: go to the last point
            ahead = [points[-1]]
            past = past[:-1]
        before = past[-1] if past else (TrajectoryPoint(elapsed_s, scheduled) if scheduled is not None else None)
        self._sent = ([before] if before is not None else [TrajectoryPoint(elapsed_s, self.positions.copy())]) + ahead
        if before is not None:
            ahead = self._no_faster_than_planned(before, ahead, elapsed_s, sent_rate)
        elif ahead[:1] and ahead[0].time_from_start_s <= elapsed_s:  # one point, past: as fast as the limits allow
            ahead = [TrajectoryPoint(elapsed_s, ahead[0].positions)]
        self._points = ahead
        self._start_positions = self.positions.copy()
        self._start_s = elapsed_s
        self._elapsed = elapsed_s

    def _no_faster_than_planned(self, before: TrajectoryPoint, ahead: list[TrajectoryPoint],
                                elapsed_s: float, hold_rate: float = 0.0) -> list[TrajectoryPoint]:
        """A trajectory that arrives late (points already past) is shifted later, never run
        faster: the arm, still near ``before``, gets at least the planned time (pro rata of the
        joint distance left) to the first point ahead. Catching up on the original schedule
        squeezed a from-rest start that arrived 0.07 s late into a fifth of its time, the camera
        at twice its limit (an ik_node clock lagging /clock during a burst). A first point that
        holds at ``before`` (no planned motion to measure against) gets the time to cover the
        arm's lag at ``hold_rate`` (rad/s, max over joints: the running trajectory's fastest as
        sent), so a lagging arm is not brought to the hold faster than it was sent to move."""
        first = ahead[0]
        planned = max(first.time_from_start_s - before.time_from_start_s, 0.0)
        span = float(np.max(np.abs(first.positions - before.positions)))
        left = float(np.max(np.abs(first.positions - self.positions)))
        if span > 1e-12:
            need = planned * (left / span)
        else:
            need = left / hold_rate if hold_rate > 1e-12 else 0.0
        shift = need - (first.time_from_start_s - elapsed_s)
        if shift <= 0:
            return ahead
        return [TrajectoryPoint(p.time_from_start_s + shift, p.positions) for p in ahead]

    def _sent_setpoint(self, t: float) -> np.ndarray:
        """The running trajectory's set-point at ``t`` on its sender's schedule (unshifted)."""
        first = self._sent[0]
        return _interpolate(first.time_from_start_s, first.positions, self._sent[1:], t)

    def _sent_rate(self, t: float) -> float:
        """The fastest joint rate (rad/s, max over joints) of the running trajectory as sent, over
        its segments begun by ``t``."""
        rate, prev = 0.0, self._sent[0]
        for p in self._sent[1:]:
            if prev.time_from_start_s >= t:
                break
            dt = p.time_from_start_s - prev.time_from_start_s
            if dt > 0:
                rate = max(rate, float(np.max(np.abs(p.positions - prev.positions))) / dt)
            prev = p
        return rate

    def setpoint(self, t: float) -> np.ndarray:
        return _interpolate(self._start_s, self._start_positions, self._points, t)

    def step(self, dt: float) -> np.ndarray:
        """Advance by ``dt`` seconds; returns the new joint positions."""
        if not self._points:
            return self.positions
        self._elapsed += dt
        goal = self.setpoint(self._elapsed)
        delta = np.clip(goal - self.positions, -self.velocity_limits * dt, self.velocity_limits * dt)
        self.positions = self.positions + delta
        final = self._points[-1]
        if self._elapsed >= final.time_from_start_s and np.allclose(self.positions, final.positions, atol=1e-9):
            self.positions = final.positions.copy()
            self._points = []
        return self.positions
