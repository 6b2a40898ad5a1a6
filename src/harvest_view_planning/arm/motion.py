"""Camera motion algebra and the one place where a ViewAction becomes arm motion.

* A ViewAction is a twist (vx, vy, vz, wx, wy, wz) in the camera's optical frame, held for
  ``duration_s``: the target camera pose is ``T_base_cam @ exp(duration * twist)`` (SE(3)).
* The policy's spatial observation Δp between two steps is the later camera pose expressed in
  the earlier camera frame, as (translation, rotation vector): ``delta_pose(T0, T1)``;
  ``apply_delta(T0, Δp) == T1``.
* :class:`MotionExecutor` validates a command (the rules below), clamps its speed, composes the
  target pose, solves IK near the current joints and times the joint motion within velocity
  limits. ik_node wraps it and the in-process episode runner calls it directly, so both paths
  move the camera under the same limits.
* :class:`MotionQueue` (ik_node) runs actions back to back in time: each starts where and when
  the previous one ends, so the camera's speed is the clamped twist at every instant whatever
  the rate or burst of commands (integrated against time, not per message). Its joint path has
  IK waypoints along the screw motion, each timed so that the camera, moving joint-linearly
  between them, stays within the speed limits and the joints within theirs.

Command rules (each refusal names its reason and a short ``code``; the arm then holds still):

* NaN or infinite twist, duration <= 0 or above ``max_duration_s``: refused.
* Speed above the limits: clamped by scaling the whole twist by one factor, so that
  |v| <= max_linear_speed_mps and |w| <= max_angular_speed_rad_s (the direction is kept).
  A twist more than ``max_speed_factor`` times the limits (an overflow such as 1e308, or a unit
  error) is refused instead: clamping it would hide the fault.
* Stamp older than ``max_age_s`` or more than ``max_future_s`` ahead of the clock: refused
  (a zero stamp means "now", as many ROS tools send).
* frame_id: the optical frame, '' (taken as the optical frame), or another frame rigidly
  attached to the camera (tool0, camera_link); the twist is then moved into the optical frame
  by the adjoint. Anything else: refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError, HvpError
from ..common.geometry import invert_transform, make_transform, rotation_angle, se3_exp, skew, so3_exp, so3_log
from .kinematics import IkResult, Kinematics
from .robot import ARM_JOINTS, CAMERA_FRAME, TOOL_FRAME, RobotModel


class ActionError(HvpError, ValueError):
    """A ViewAction that breaks the command rules. ``code`` names the rule (for counting and
    logging once per reason): nonfinite, too_fast, duration, frame, stale, future."""

    def __init__(self, message: str, code: str = "invalid"):
        super().__init__(message)
        self.code = code


def delta_pose(t_prev: np.ndarray, t_curr: np.ndarray) -> np.ndarray:
    """(6,) translation and rotation vector of ``t_curr`` expressed in ``t_prev``'s frame."""
    rel = invert_transform(t_prev) @ t_curr
    return np.concatenate([rel[:3, 3], so3_log(rel[:3, :3])])


def apply_delta(t_prev: np.ndarray, dp: np.ndarray) -> np.ndarray:
    return t_prev @ make_transform(so3_exp(np.asarray(dp[3:], float)), np.asarray(dp[:3], float))


def compose_view_action(t_cam: np.ndarray, twist: np.ndarray, duration_s: float) -> np.ndarray:
    """Camera pose after holding ``twist`` (in the camera frame) for ``duration_s``."""
    return t_cam @ se3_exp(np.asarray(twist, float) * duration_s)


def adjoint(t: np.ndarray) -> np.ndarray:
    """6x6 adjoint of T_a_b: maps a twist expressed in b to the same motion expressed in a."""
    r, p = t[:3, :3], t[:3, 3]
    ad = np.zeros((6, 6))
    ad[:3, :3] = r
    ad[3:, 3:] = r
    ad[:3, 3:] = skew(p) @ r
    return ad


@dataclass
class MotionLimits:
    """Limits every planner moves the camera under (config/ik.yaml)."""

    max_linear_speed_mps: float = 0.10
    max_angular_speed_rad_s: float = 0.5
    max_duration_s: float = 1.0
    max_age_s: float = 0.5  # stale command
    max_future_s: float = 0.05
    max_joint_step_rad: float = 0.35  # per command: a bigger IK jump is a swing
    joint_speed_fraction: float = 0.9  # of the URDF velocity limits, when timing a motion
    max_speed_factor: float = 100.0  # a twist this many times faster than the limits is refused, not clamped
    camera_frame: str = CAMERA_FRAME
    rigid_frames: tuple[str, ...] = (TOOL_FRAME, "camera_link")

    def __post_init__(self):
        for name in ("max_linear_speed_mps", "max_angular_speed_rad_s", "max_duration_s", "max_age_s",
                     "max_joint_step_rad", "joint_speed_fraction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise ConfigError(f"{name} must be > 0, got {v!r}")
        if self.max_future_s < 0:
            raise ConfigError(f"max_future_s must be >= 0, got {self.max_future_s!r}")
        if not (isinstance(self.max_speed_factor, (int, float)) and self.max_speed_factor >= 1):
            raise ConfigError(f"max_speed_factor must be >= 1, got {self.max_speed_factor!r}")
        if not 0 < self.joint_speed_fraction <= 1:
            raise ConfigError(f"joint_speed_fraction must be in (0, 1], got {self.joint_speed_fraction!r}")
        self.rigid_frames = tuple(self.rigid_frames)


def _speed_scale(v: float, w: float, lim: MotionLimits) -> float:
    """The factor (<= 1) that brings linear speed ``v`` and angular speed ``w`` within ``lim``."""
    return min(1.0, lim.max_linear_speed_mps / v if v > 0 else 1.0, lim.max_angular_speed_rad_s / w if w > 0 else 1.0)


def clamp_twist(twist, limits: MotionLimits) -> np.ndarray:
    """``twist`` (optical frame) scaled down as a whole to the speed limits, as the executor
    scales a command (direction kept); unchanged when already within them."""
    twist = np.asarray(twist, dtype=float)
    return twist * _speed_scale(float(np.linalg.norm(twist[:3])), float(np.linalg.norm(twist[3:])), limits)


@dataclass
class ViewCommand:
    twist: np.ndarray  # (6,) m/s, rad/s
    duration_s: float
    frame_id: str = CAMERA_FRAME
    stamp_s: float = 0.0  # 0 = now
    step: int = 0
    source: str = ""


@dataclass
class MotionPlan:
    success: bool
    reason: str
    twist: np.ndarray  # (6,) after clamping, in the optical frame
    clamped: bool
    target_pose: np.ndarray | None = None  # (4, 4) camera in base
    joints: np.ndarray | None = None  # (6,) target joints
    trajectory_duration_s: float = 0.0
    ik: IkResult | None = None
    joint_names: tuple[str, ...] = field(default=ARM_JOINTS)
    code: str = ""  # short name of the refusal reason (ActionError.code, ik, swing, queue_full, ...)
    # (time from the action's start in s, joints (6,)) along the motion; the last is (duration, joints)
    path: list[tuple[float, np.ndarray]] = field(default_factory=list)
    start_s: float = 0.0  # MotionQueue: when the action starts (the queue's clock)


class MotionExecutor:
    def __init__(self, kinematics: Kinematics, limits: MotionLimits | None = None, robot: RobotModel | None = None):
        self.kin = kinematics
        self.limits = limits or MotionLimits()
        self.robot = robot or kinematics.robot
        self.velocity_limits = self.robot.velocity_limits()
        self._frame_adjoint = {self.limits.camera_frame: np.eye(6), "": np.eye(6)}
        for f in self.limits.rigid_frames:
            # twist in f -> twist in the optical frame: Ad(T_cam_f)
            t_cam_f = self.robot.fk(np.zeros(6), f, base=self.limits.camera_frame)
            self._frame_adjoint[f] = adjoint(t_cam_f)

    def check(self, cmd: ViewCommand, now_s: float | None = None) -> tuple[np.ndarray, bool]:
        """Validate and clamp; returns (twist in the optical frame, clamped?) or raises ActionError."""
        lim = self.limits
        twist = np.asarray(cmd.twist, dtype=float)
        if twist.shape != (6,) or not np.all(np.isfinite(twist)):
            raise ActionError(f"twist must be 6 finite numbers, got {np.asarray(cmd.twist).tolist()}", "nonfinite")
        if not np.isfinite(cmd.duration_s) or cmd.duration_s <= 0 or cmd.duration_s > lim.max_duration_s:
            raise ActionError(f"duration must be in (0, {lim.max_duration_s}] s, got {cmd.duration_s}", "duration")
        if cmd.frame_id not in self._frame_adjoint:
            raise ActionError(f"unknown frame_id {cmd.frame_id!r}; known: {sorted(k for k in self._frame_adjoint if k)}",
                              "frame")
        if now_s is not None and cmd.stamp_s > 0:
            age = now_s - cmd.stamp_s
            if age > lim.max_age_s:
                raise ActionError(f"stale command: stamped {age:.3f} s ago (max {lim.max_age_s} s)", "stale")
            if -age > lim.max_future_s:
                raise ActionError(f"command stamped {-age:.3f} s in the future (max {lim.max_future_s} s)", "future")
        with np.errstate(over="ignore", invalid="ignore"):
            twist = self._frame_adjoint[cmd.frame_id] @ twist
            v, w = np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:])
        # `not <=` also catches a norm that overflowed to inf (a 1e308 twist would scale to zero: "hold").
        if not (v <= lim.max_speed_factor * lim.max_linear_speed_mps and w <= lim.max_speed_factor * lim.max_angular_speed_rad_s):
            raise ActionError(f"twist is implausibly fast (|v| = {v:.3g} m/s, |w| = {w:.3g} rad/s; refused above "
                              f"{lim.max_speed_factor:g} x the limits {lim.max_linear_speed_mps} m/s, "
                              f"{lim.max_angular_speed_rad_s} rad/s rather than clamped)", "too_fast")
        scale = _speed_scale(v, w, lim)
        return twist * scale, scale < 1.0

    def _begin(self, cmd: ViewCommand, joints, camera_pose, now_s):
        """What :meth:`plan` and :meth:`plan_path` share: check and clamp ``cmd``, the start and
        target poses. Returns (the finished plan of a refused or zero command, else None), the
        clamped twist, clamped?, joints as an array, start pose, target pose."""
        try:
            twist, clamped = self.check(cmd, now_s)
        except ActionError as err:
            return MotionPlan(False, str(err), np.zeros(6), False, code=err.code), None, False, None, None, None
        joints = np.asarray(joints, dtype=float)
        start = self.kin.fk(joints) if camera_pose is None else camera_pose
        target = compose_view_action(start, twist, cmd.duration_s)
        if not np.any(twist):
            hold = MotionPlan(True, "hold", twist, clamped, target, joints.copy(), cmd.duration_s,
                              path=[(cmd.duration_s, joints.copy())])
            return hold, twist, clamped, joints, start, target
        return None, twist, clamped, joints, start, target

    def plan(self, cmd: ViewCommand, joints: np.ndarray, camera_pose: np.ndarray | None = None,
             now_s: float | None = None) -> MotionPlan:
        """Plan the joint motion for ``cmd`` from ``joints`` (and the camera pose they give,
        unless a reference pose is passed). Never raises for a bad command: returns
        success=False with the reason."""
        done, twist, clamped, joints, start, target = self._begin(cmd, joints, camera_pose, now_s)
        if done is not None:
            return done
        res = self.kin.ik(target, joints, max_joint_step_rad=self.limits.max_joint_step_rad)
        if not res.success:
            return MotionPlan(False, f"IK failed: {res.reason}", twist, clamped, target, None, 0.0, res,
                              code="swing" if res.reason.startswith("swing") else "ik")
        speed = self.velocity_limits * self.limits.joint_speed_fraction
        duration = max(cmd.duration_s, float(np.max(np.abs(res.joints - joints) / speed)))
        return MotionPlan(True, "clamped to the speed limits" if clamped else "", twist, clamped, target,
                          res.joints, duration, res, path=[(duration, res.joints)])

    def segment_time(self, q0: np.ndarray, q1: np.ndarray, samples: int = 4) -> float:
        """Shortest time in which moving joint-linearly from ``q0`` to ``q1`` keeps every joint
        within ``joint_speed_fraction`` of its velocity limit and the camera within the speed
        limits at every instant, not only on average.

        FK is not linear in the joints, so the camera's speed varies along the piece: the path is
        cut into ``samples`` equal pieces, each piece's mean speed measured, and the peak taken as
        the fastest piece's plus the largest change from one piece to the next (the mean of a
        piece is its speed halfway; the change bounds how much faster its ends can be). The
        fastest piece alone bounded the average only: near the wrist singularity a 10 Hz stream
        at the limit ran 2.5 % over it between samples (a follower stepped at 0.5 ms), the
        ik_node rostest's 10 s stream 2.2 % over between two joint_states."""
        lim = self.limits
        t = float(np.max(np.abs(q1 - q0) / (self.velocity_limits * lim.joint_speed_fraction)))
        poses = [self.kin.fk(q0 + (q1 - q0) * (k / samples)) for k in range(samples + 1)]
        pairs = list(zip(poses[:-1], poses[1:]))

        def peak(means: np.ndarray) -> float:  # the fastest piece plus the largest change between pieces
            return float(means.max() + (np.abs(np.diff(means)).max() if samples > 1 else 0.0))
        lin = samples * np.array([np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in pairs])  # mean speeds x the time
        ang = samples * np.array([rotation_angle(a[:3, :3].T @ b[:3, :3]) for a, b in pairs])
        return max(t, peak(lin) / lim.max_linear_speed_mps, peak(ang) / lim.max_angular_speed_rad_s)

    def plan_path(self, cmd: ViewCommand, joints: np.ndarray, camera_pose: np.ndarray | None = None,
                  now_s: float | None = None, waypoints: int = 4) -> MotionPlan:
        """As :meth:`plan`, with ``waypoints`` IK solutions along the screw motion instead of one.

        Each piece of the path takes ``duration / waypoints`` or longer where the joints' or the
        camera's speed limits need it (:meth:`segment_time`), so the executed joint-linear motion,
        not only the commanded twist, stays within the limits. ``plan.path`` lists the waypoints
        as (time from the action's start, joints); ``trajectory_duration_s`` is the last time.
        """
        if waypoints < 1:
            raise ConfigError(f"waypoints must be >= 1, got {waypoints}")
        done, twist, clamped, joints, start, target = self._begin(cmd, joints, camera_pose, now_s)
        if done is not None:
            return done
        lim = self.limits
        path: list[tuple[float, np.ndarray]] = []
        q, t, res = joints, 0.0, None
        for k in range(1, waypoints + 1):
            sub = target if k == waypoints else compose_view_action(start, twist, cmd.duration_s * k / waypoints)
            res = self.kin.ik(sub, q, max_joint_step_rad=lim.max_joint_step_rad)
            if not res.success:
                return MotionPlan(False, f"IK failed: {res.reason}", twist, clamped, target, None, 0.0, res,
                                  code="swing" if res.reason.startswith("swing") else "ik")
            t += max(cmd.duration_s / waypoints, self.segment_time(q, res.joints))
            path.append((t, res.joints))
            q = res.joints
        step = float(np.max(np.abs(q - joints)))
        if step > lim.max_joint_step_rad:
            return MotionPlan(False, f"IK failed: swing: the path moves a joint {step:.3f} rad > "
                              f"{lim.max_joint_step_rad:.3f} rad", twist, clamped, target, None, 0.0, res, code="swing")
        return MotionPlan(True, "clamped to the speed limits" if clamped else "", twist, clamped, target, q, t, res,
                          path=path)


@dataclass
class QueueConfig:
    """How ik_node strings ViewActions together in time (config/ik.yaml, section ``queue``)."""

    max_queue_s: float = 0.2  # an action that would wait longer behind the queued motion is refused
    start_lead_s: float = 0.05  # motion from rest starts this long after now: the trajectory's time to arrive
    waypoints: int = 4  # IK waypoints per action along its screw motion
    settle_s: float = 0.05  # after the queued motion's end, the next action starts from the measured pose
    max_tracking_error_rad: float = 0.002  # measured joints further than this from the plan: drop the queue
    max_lag_s: float = 0.2  # an arm this far behind on the planned path (a late trajectory) shifts the plan later
    history_s: float = 1.0  # how long past waypoints are kept to compare joint_states against

    def __post_init__(self):
        for name in ("max_queue_s", "start_lead_s", "settle_s", "max_tracking_error_rad", "max_lag_s", "history_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise ConfigError(f"queue.{name} must be >= 0, got {v!r}")
        if self.start_lead_s > self.max_queue_s:
            raise ConfigError(f"queue.start_lead_s ({self.start_lead_s}) must not exceed max_queue_s ({self.max_queue_s})")
        if not (isinstance(self.waypoints, int) and 1 <= self.waypoints <= 50):
            raise ConfigError(f"queue.waypoints must be an integer in 1..50, got {self.waypoints!r}")


#: a hold before the next action shorter than this is no hold: the action starts at the queue's end
MIN_HOLD_S = 1e-3


class MotionQueue:
    """ViewActions back to back in time: the camera's motion is the time integral of the
    commanded (clamped) twists, never faster, whatever the rate or burst of commands.

    An action that arrives while queued motion is still under way starts where and when that
    motion ends (composing onto its target pose), so a 10 Hz stream integrates exactly and a
    1 kHz burst does not speed the camera up. One that would have to wait more than
    ``max_queue_s`` is refused ("motion queue full") and counted in :attr:`dropped`. When the
    arm is idle, the action starts from the measured joints and camera pose, ``start_lead_s``
    after now: no action starts sooner, so a trajectory that takes up to that long to reach the
    controller still finds the arm on schedule (arriving later, the controller would have to
    catch up, faster than planned). An arm that follows the planned path but behind its
    schedule (a trajectory that reached the controller late, which then runs it late rather than
    faster: sim_node's follower, :mod:`trajectory`) shifts the queue later by that lag, up to
    ``max_lag_s`` in all, so the composed motion stays exact. If the measured joints leave the
    planned motion (someone else moved or stopped the arm, a scene reset, a lag beyond
    ``max_lag_s``), the queue is dropped and the next action starts from the measurement.

    Times are the caller's clock (ROS time in ik_node); :meth:`trajectory` gives the joint
    waypoints still ahead, relative to now, for a trajectory stamped now.
    """

    def __init__(self, executor: MotionExecutor, config: QueueConfig | None = None):
        self.executor = executor
        self.config = config or QueueConfig()
        self._points: list[tuple[float, np.ndarray]] = []  # (time, joints), increasing time
        self._end_pose: np.ndarray | None = None
        self.dropped = 0  # actions refused because the queue was full
        self.resyncs = 0  # times the queue was dropped because the arm left the plan
        self.lag_s = 0.0  # how far the queued motion has been shifted later (the arm behind schedule)
        # A dropped motion may still be running on the controller (late, so up to max_lag_s past
        # its end): a motion from rest starts only from a measurement after that.
        self._dropped_until_s = -np.inf
        self._sent_until_s = -np.inf  # the last queued time a trajectory has carried to the controller
        self._latest_now_s = -np.inf  # the latest time the caller's clock has shown (note_clock)
        self.clock_resets = 0  # times the clock went back and the queue was forgotten

    @property
    def end_s(self) -> float:
        return self._points[-1][0] if self._points else -np.inf

    def busy(self, now_s: float) -> bool:
        """Queued motion is under way (or ended less than ``settle_s`` ago)."""
        return bool(self._points) and now_s < self.end_s + self.config.settle_s

    def clear(self) -> None:
        self._points, self._end_pose, self.lag_s = [], None, 0.0
        self._sent_until_s = -np.inf

    def expected(self, t_s: float) -> np.ndarray | None:
        """Joints the plan puts the arm at at time ``t_s`` (joint-linear between waypoints, as a
        trajectory controller interpolates); None before the kept history."""
        pts = self._points
        if not pts or t_s < pts[0][0]:
            return None
        for (t0, q0), (t1, q1) in zip(pts[:-1], pts[1:]):
            if t_s <= t1:
                return q0 + (q1 - q0) * ((t_s - t0) / (t1 - t0) if t1 > t0 else 1.0)
        return pts[-1][1].copy()

    def velocity(self, t_s: float) -> np.ndarray:
        """Joint velocities the plan gives the arm just before ``t_s`` (the segment ending at or
        containing it; zero in a hold, before the history and after the end)."""
        pts = self._points
        for (t0, q0), (t1, q1) in zip(pts[:-1], pts[1:]):
            if t0 < t_s <= t1:
                return (q1 - q0) / (t1 - t0)
        return np.zeros(6)

    def check_tracking(self, joints: np.ndarray, stamp_s: float, velocities: np.ndarray | None = None,
                       now_s: float | None = None) -> str:
        """Drop the queue if ``joints`` (measured at ``stamp_s``) are off the plan; returns the
        reason when it did, '' otherwise. With the measured ``velocities``, an arm on the planned
        path but behind it (each joint moving as the plan moves it there, within
        ``VELOCITY_TOLERANCE``; at rest where it holds) shifts the queue later instead
        (``max_lag_s`` in all); at rest, so that its motion starts no sooner
        than ``start_lead_s`` after ``now_s``, as a motion from rest would."""
        want = self.expected(stamp_s)
        if want is None or not self._points:
            return ""
        joints = np.asarray(joints, float)
        err = float(np.max(np.abs(joints - want)))
        tol = self.config.max_tracking_error_rad
        if err <= tol:
            return ""
        lag = self._lag_behind(joints, stamp_s, velocities, stamp_s if now_s is None else now_s)
        if lag is not None:
            self._points = [(t + lag, q) for t, q in self._points]
            self._sent_until_s += lag  # what was sent is the same motion, later
            self.lag_s += lag
            return ""
        self._dropped_until_s = self.end_s + self.config.max_lag_s
        self.clear()
        self.resyncs += 1
        return (f"the arm left the queued motion (joints off by {err:.4f} rad > "
                f"{self.config.max_tracking_error_rad} rad): queue dropped, starting from the measured pose")

    #: joints slower than this (rad/s) are at rest, for telling a late arm from a stopped one
    REST_RAD_S = 0.01
    #: a late arm moves as the plan moves where it is: each joint within this fraction of the
    #: planned velocity (plus REST_RAD_S), in the same direction
    VELOCITY_TOLERANCE = 0.3

    def _lag_behind(self, joints: np.ndarray, stamp_s: float, velocities: np.ndarray | None, now_s: float,
                    resolution_s: float = 0.0025) -> float | None:
        """How far to shift the plan later for an arm that is on its path but late, or None
        when it is not (off the path, not moving as the plan moves where it would be: stopped,
        braking, on another leg of a path that doubles back; velocities unknown; or more than
        what is left of ``max_lag_s`` behind). The match is the closest plan point in the look
        back that also moves as the arm moves (of equally close ones the latest)."""
        budget = self.config.max_lag_s - self.lag_s
        if velocities is None or budget <= 0:
            return None
        velocities = np.asarray(velocities, float)
        tol = self.config.max_tracking_error_rad
        best, best_err, planned = None, np.inf, None
        for lag in np.arange(resolution_s, budget + 1e-12, resolution_s):
            want = self.expected(stamp_s - lag)
            if want is None:
                break
            err = float(np.max(np.abs(joints - want)))
            if err > tol or err >= best_err - 1e-12:
                continue
            v = self.velocity(stamp_s - lag)
            if np.any(np.abs(velocities - v) > self.VELOCITY_TOLERANCE * np.abs(v) + self.REST_RAD_S):
                continue
            best, best_err, planned = float(lag), err, v
        if best is None:
            return None
        at_rest = float(np.max(np.abs(planned))) < self.REST_RAD_S
        if at_rest:  # its motion has not started: it starts as one from rest would
            starts = min((t for (t, q), (t1, q1) in zip(self._points[:-1], self._points[1:])
                          if t >= stamp_s - best and np.any(q1 != q)), default=None)
            if starts is not None:
                best = max(best, now_s + self.config.start_lead_s - starts)
        return best if best <= budget else None

    #: the caller's clock going back by more than this (s) is a jump: a restarted simulator's
    #: /clock, a bag played again; less (a wall clock stepped by NTP) keeps the queue as it is
    CLOCK_JUMP_BACK_S = 0.1

    def note_clock(self, now_s: float) -> str | None:
        """Note the caller's time; when it has gone back by more than :attr:`CLOCK_JUMP_BACK_S`
        since the latest time noted, forget the queue and the dropped motion's horizon (times of
        the old clock, which would otherwise keep the queue "busy", or every motion from rest
        "waiting for the arm to settle", until the new clock passed them) and say why. The
        caller must then also forget joints measured on the old clock: a motion from rest still
        needs joints measured at rest after the jump."""
        latest = self._latest_now_s
        jumped = now_s < latest - self.CLOCK_JUMP_BACK_S
        self._latest_now_s = now_s if jumped else max(latest, now_s)
        if not jumped:
            return None
        queued = bool(self._points)
        self.clear()
        self._dropped_until_s = -np.inf
        self.clock_resets += 1
        return (f"the clock went back from {latest:.3f} s to {now_s:.3f} s (a restarted simulator or bag?): "
                f"{'the queued motion was' if queued else 'the queue is'} forgotten; the next action starts "
                "from joints measured at rest on the new clock")

    FUTURE_JOINTS_S = 1.0

    @classmethod
    def joints_from_another_clock(cls, joints_stamp_s: float, now_s: float) -> bool:
        """Joints stamped more than :attr:`FUTURE_JOINTS_S` ahead of the caller's clock: measured
        on a clock that has since gone back (a restarted simulator's last joint_states still in
        flight after the jump). A motion from rest planned from them would start from where the
        arm was before the restart. ``now_s`` 0 (no clock yet) judges nothing."""
        return now_s > 0 and joints_stamp_s > now_s + cls.FUTURE_JOINTS_S

    def from_rest_refusal(self, joints_stamp_s: float | None, velocities: np.ndarray | None) -> MotionPlan | None:
        """Why a motion from rest must not start from this measurement, or None when it may.

        A motion from rest is planned from the measured joints; its trajectory asks the
        controller to be there ``start_lead_s`` from now. Measured while the arm still moves
        (a dropped motion still running on the controller, a trajectory that ran late past the
        queue's end, someone else moving the arm), or before the last motion sent can have
        ended, those joints are behind the arm: the controller would bring it back to them, in
        a hair of time, faster than the limits (replayed in test_motion: trajectories 0.25 s
        late in transit and joints 20 ms stale dropped the queue, and the restart from them
        moved the camera at 0.104 m/s against 0.1 m/s). Such an action is refused; the next one
        after the arm is measured at rest starts normally."""
        if joints_stamp_s is None:
            return None
        last_end = max(self.end_s, self._dropped_until_s)
        if joints_stamp_s < last_end:
            return MotionPlan(False, f"waiting for the arm to settle: the last motion sent may run until "
                              f"{last_end:.3f} s and the newest joint_states is from {joints_stamp_s:.3f} s",
                              np.zeros(6), False, code="settling")
        if velocities is not None:
            v = np.abs(np.asarray(velocities, float))
            if v.size and float(np.max(v)) > self.REST_RAD_S:
                return MotionPlan(False, f"waiting for the arm to settle: it moves ({float(np.max(v)):.3f} rad/s) "
                                  "with no motion of this node queued; a new motion starts only from rest",
                                  np.zeros(6), False, code="settling")
        return None

    def submit(self, cmd: ViewCommand, now_s: float, joints: np.ndarray, joints_stamp_s: float | None = None,
               velocities: np.ndarray | None = None) -> MotionPlan:
        """Plan ``cmd`` behind the queued motion (or from the measured ``joints`` and their camera
        pose, by forward kinematics, when idle) and queue it. Never raises for a bad command:
        success=False with the reason.

        With ``joints_stamp_s`` (and ``velocities``) a motion from rest starts only from a
        measurement of the arm at rest after the last motion sent (:meth:`from_rest_refusal`)."""
        if self.busy(now_s) and joints_stamp_s is not None:
            self.check_tracking(joints, joints_stamp_s, velocities, now_s=now_s)
        cfg = self.config
        if not self.busy(now_s):
            refusal = self.from_rest_refusal(joints_stamp_s, velocities)
            if refusal is not None:
                return refusal
        if self.busy(now_s):
            start_s = max(now_s + cfg.start_lead_s, self.end_s)
            if start_s - self.end_s < MIN_HOLD_S:
                # no hold point a hair after the queue's end: a trajectory in nanoseconds would
                # carry two waypoints at one time, which a controller rejects (sim_node did)
                start_s = self.end_s
            wait = start_s - now_s
            if wait > cfg.max_queue_s:
                self.dropped += 1
                return MotionPlan(False, f"motion queue full: the queued motion ends {wait:.3f} s from now "
                                  f"(max {cfg.max_queue_s} s); action dropped", np.zeros(6), False,
                                  code="queue_full", start_s=start_s)
            start_q, start_pose = self._points[-1][1], self._end_pose
        else:
            # from rest: the start pose is that of the measured joints (plan_path's forward kinematics)
            start_s, start_q, start_pose = now_s + cfg.start_lead_s, np.asarray(joints, dtype=float), None
        plan = self.executor.plan_path(cmd, start_q, start_pose, now_s=now_s, waypoints=cfg.waypoints)
        plan.start_s = start_s
        if not plan.success:
            return plan
        if not self.busy(now_s):  # from rest: hold until the start
            self.lag_s = 0.0
            self._sent_until_s = -np.inf
            self._points = [(now_s, start_q.copy())] + ([(start_s, start_q.copy())] if start_s > now_s else [])
        elif start_s > self.end_s:  # arrived after (or just before) the end: hold until the start
            self._points.append((start_s, start_q.copy()))
        self._points.extend((start_s + t, q.copy()) for t, q in plan.path)
        self._end_pose = plan.target_pose
        self._forget(now_s)
        return plan

    def _forget(self, now_s: float) -> None:
        """Keep the waypoints after ``now - history_s`` (and the one just before them)."""
        horizon = now_s - self.config.history_s
        k = 0
        while k + 1 < len(self._points) and self._points[k + 1][0] <= horizon:
            k += 1
        del self._points[:k]

    def trajectory(self, now_s: float) -> list[tuple[float, np.ndarray]]:
        """(time from now, joints) of the waypoints still ahead: the trajectory to send now,
        stamped ``now_s``, the time it is sent (after planning, not before).

        Queued motion that no trajectory has carried yet and that would start sooner than
        ``start_lead_s`` from now is first shifted later, the arm holding where the motion
        already sent ends: planning that took longer than the lead (IK under load) must not hand
        the controller a motion already under way, which it would run to catch up. In CI a
        from-rest start planned in 70 ms reached the controller 20 ms into its motion; the next
        trajectory, on time, then asked the still arm to be 3 mm along in 5 ms (the camera at
        0.15 m/s over a joint_states period against 0.1 m/s)."""
        self._reanchor(now_s)
        if self._points:
            self._sent_until_s = self.end_s
        return [(t - now_s, q) for t, q in self._points if t > now_s]

    def _reanchor(self, now_s: float) -> None:
        """Shift the motion not yet sent so that it starts ``start_lead_s`` after ``now_s`` or later."""
        pts = self._points
        earliest = now_s + self.config.start_lead_s
        for k in range(1, len(pts)):
            if pts[k][0] <= self._sent_until_s or not np.any(pts[k][1] != pts[k - 1][1]):
                continue  # already sent, or a hold
            delta = earliest - pts[k - 1][0]  # the first new motion starts at pts[k - 1]
            if delta > MIN_HOLD_S:
                self._points = pts[:k] + [(earliest, pts[k - 1][1].copy())] + [(t + delta, q) for t, q in pts[k:]]
            return
