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

Command rules (each refusal names its reason; the arm then holds still):

* NaN or infinite twist, duration <= 0 or above ``max_duration_s``: refused.
* Speed above the limits: clamped by scaling the whole twist by one factor, so that
  |v| <= max_linear_speed_mps and |w| <= max_angular_speed_rad_s (the direction is kept).
* Stamp older than ``max_age_s`` or more than ``max_future_s`` ahead of the clock: refused
  (a zero stamp means "now", as many ROS tools send).
* frame_id: the optical frame, '' (taken as the optical frame), or another frame rigidly
  attached to the camera (tool0, camera_link); the twist is then moved into the optical frame
  by the adjoint. Anything else: refused.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError, HvpError
from .geometry import invert_transform, make_transform, se3_exp, skew, so3_exp, so3_log
from .kinematics import IkResult, Kinematics
from .robot import ARM_JOINTS, CAMERA_FRAME, TOOL_FRAME, RobotModel


class ActionError(HvpError, ValueError):
    """A ViewAction that breaks the command rules."""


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
        if not 0 < self.joint_speed_fraction <= 1:
            raise ConfigError(f"joint_speed_fraction must be in (0, 1], got {self.joint_speed_fraction!r}")
        self.rigid_frames = tuple(self.rigid_frames)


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
            raise ActionError(f"twist must be 6 finite numbers, got {np.asarray(cmd.twist).tolist()}")
        if not np.isfinite(cmd.duration_s) or cmd.duration_s <= 0 or cmd.duration_s > lim.max_duration_s:
            raise ActionError(f"duration must be in (0, {lim.max_duration_s}] s, got {cmd.duration_s}")
        if cmd.frame_id not in self._frame_adjoint:
            raise ActionError(f"unknown frame_id {cmd.frame_id!r}; known: {sorted(k for k in self._frame_adjoint if k)}")
        if now_s is not None and cmd.stamp_s > 0:
            age = now_s - cmd.stamp_s
            if age > lim.max_age_s:
                raise ActionError(f"stale command: stamped {age:.3f} s ago (max {lim.max_age_s} s)")
            if -age > lim.max_future_s:
                raise ActionError(f"command stamped {-age:.3f} s in the future (max {lim.max_future_s} s)")
        twist = self._frame_adjoint[cmd.frame_id] @ twist
        v, w = np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:])
        scale = min(1.0, lim.max_linear_speed_mps / v if v > 0 else 1.0,
                    lim.max_angular_speed_rad_s / w if w > 0 else 1.0)
        return twist * scale, scale < 1.0

    def plan(self, cmd: ViewCommand, joints: np.ndarray, camera_pose: np.ndarray | None = None,
             now_s: float | None = None) -> MotionPlan:
        """Plan the joint motion for ``cmd`` from ``joints`` (and the camera pose they give,
        unless a reference pose is passed). Never raises for a bad command: returns
        success=False with the reason."""
        try:
            twist, clamped = self.check(cmd, now_s)
        except ActionError as err:
            return MotionPlan(False, str(err), np.zeros(6), False)
        joints = np.asarray(joints, dtype=float)
        start = self.kin.fk(joints) if camera_pose is None else camera_pose
        target = compose_view_action(start, twist, cmd.duration_s)
        if not np.any(twist):
            return MotionPlan(True, "hold", twist, clamped, target, joints.copy(), cmd.duration_s)
        res = self.kin.ik(target, joints, max_joint_step_rad=self.limits.max_joint_step_rad)
        if not res.success:
            return MotionPlan(False, f"IK failed: {res.reason}", twist, clamped, target, None, 0.0, res)
        speed = self.velocity_limits * self.limits.joint_speed_fraction
        duration = max(cmd.duration_s, float(np.max(np.abs(res.joints - joints) / speed)))
        return MotionPlan(True, "clamped to the speed limits" if clamped else "", twist, clamped, target,
                          res.joints, duration, res)
