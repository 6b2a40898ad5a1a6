"""Forward and inverse kinematics of the camera on the UR5e with PyKDL.

The KDL chain is built from a URDF by :mod:`robot` (kdl_parser_py is not in Debian), from
``base_link`` to ``camera_color_optical_frame``: the project's, or a lab's ``robot_description``
(:func:`kinematics_from_description`). Inverse kinematics uses KDL's
Levenberg-Marquardt solver seeded with the current joints, then seeded random restarts when it
fails; joint values are wrapped by 2 pi towards the seed inside the limits, and the solution
closest to the seed wins. A solution that moves any joint more than ``max_joint_step_rad`` is
rejected as a swing.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import PyKDL as kdl

from ..errors import KinematicsError
from ..common.geometry import rotation_angle
from .robot import ARM_JOINTS, BASE_FRAME, CAMERA_FRAME, Joint, RobotModel, default_robot, robot_from_description


@dataclass
class IkConfig:
    base_frame: str = BASE_FRAME
    tip_frame: str = CAMERA_FRAME
    max_iterations: int = 500
    restarts: int = 12  # seeded random restarts after the first attempt fails
    restart_spread_rad: float = 1.0  # restarts sample seed +- this (then the whole range)
    position_tolerance_m: float = 1e-5
    orientation_tolerance_rad: float = 1e-4
    random_seed: int = 0

    def __post_init__(self):
        from ..errors import ConfigError
        if self.max_iterations < 1 or self.restarts < 0:
            raise ConfigError(f"ik max_iterations must be >= 1 and restarts >= 0, got {self.max_iterations}, {self.restarts}")
        if self.position_tolerance_m <= 0 or self.orientation_tolerance_rad <= 0:
            raise ConfigError("ik tolerances must be > 0")


@dataclass
class IkResult:
    success: bool
    joints: np.ndarray  # (6,) solution, or the seed when it failed
    position_error_m: float
    orientation_error_rad: float
    solve_time_s: float
    reason: str = ""
    attempts: int = 1

    def to_dict(self) -> dict:
        return {"success": self.success, "joints": [float(v) for v in self.joints],
                "position_error_m": self.position_error_m, "orientation_error_rad": self.orientation_error_rad,
                "solve_time_s": self.solve_time_s, "reason": self.reason, "attempts": self.attempts}


def _kdl_frame(t: np.ndarray) -> kdl.Frame:
    r = t[:3, :3]
    return kdl.Frame(kdl.Rotation(*r.reshape(-1).tolist()), kdl.Vector(*t[:3, 3].tolist()))


def _np_frame(f: kdl.Frame) -> np.ndarray:
    t = np.eye(4)
    for i in range(3):
        for j in range(3):
            t[i, j] = f.M[i, j]
        t[i, 3] = f.p[i]
    return t


def build_chain(joints: list[Joint]) -> kdl.Chain:
    """KDL chain from URDF joints, as kdl_parser does: each segment's joint sits at the joint
    origin with its axis rotated into the parent frame, and the segment tip is the origin."""
    chain = kdl.Chain()
    for j in joints:
        origin = _kdl_frame(j.origin)
        if j.type in ("revolute", "continuous"):
            kj = kdl.Joint(j.name, origin.p, origin.M * kdl.Vector(*j.axis.tolist()), kdl.Joint.RotAxis)
        elif j.type == "prismatic":
            kj = kdl.Joint(j.name, origin.p, origin.M * kdl.Vector(*j.axis.tolist()), kdl.Joint.TransAxis)
        else:
            kj = kdl.Joint(j.name)  # fixed
        chain.addSegment(kdl.Segment(j.child, kj, origin))
    return chain


class Kinematics:
    """Camera FK/IK for the arm. Not thread-safe (KDL solvers hold state)."""

    def __init__(self, robot: RobotModel | None = None, config: IkConfig | None = None):
        self.robot = robot or default_robot()
        self.config = config or IkConfig()
        chain_joints = self.robot.chain(self.config.base_frame, self.config.tip_frame)
        names = [j.name for j in chain_joints if j.actuated]
        if tuple(names) != ARM_JOINTS:
            raise KinematicsError(f"chain {self.config.base_frame} -> {self.config.tip_frame} has joints {names}, "
                                  f"expected {list(ARM_JOINTS)}")
        self.chain = build_chain(chain_joints)
        self.lower, self.upper = self.robot.limits()
        self._fk = kdl.ChainFkSolverPos_recursive(self.chain)
        self._ik = kdl.ChainIkSolverPos_LMA(self.chain, 1e-10, self.config.max_iterations, 1e-15)

    @staticmethod
    def _array(q) -> kdl.JntArray:
        a = kdl.JntArray(len(q))
        for i, v in enumerate(q):
            a[i] = float(v)
        return a

    def fk(self, q) -> np.ndarray:
        """Camera pose in the base frame (4x4) at joints ``q`` (ARM_JOINTS order)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise KinematicsError(f"fk needs 6 finite joint values, got {q.tolist()}")
        out = kdl.Frame()
        self._fk.JntToCart(self._array(q), out)
        return _np_frame(out)

    def errors(self, q: np.ndarray, target: np.ndarray) -> tuple[float, float]:
        t = self.fk(q)
        return float(np.linalg.norm(t[:3, 3] - target[:3, 3])), rotation_angle(t[:3, :3].T @ target[:3, :3])

    def _wrap_towards(self, q: np.ndarray, seed: np.ndarray) -> np.ndarray:
        """Shift each joint by multiples of 2 pi to be nearest the seed, inside the limits."""
        out = q.copy()
        for i in range(6):
            k = np.round((seed[i] - q[i]) / (2 * np.pi))
            cand = q[i] + 2 * np.pi * k
            for c in (cand, cand - 2 * np.pi, cand + 2 * np.pi):
                if self.lower[i] - 1e-9 <= c <= self.upper[i] + 1e-9 and abs(c - seed[i]) < abs(out[i] - seed[i]) + 1e-12:
                    out[i] = c
            if not (self.lower[i] - 1e-9 <= out[i] <= self.upper[i] + 1e-9):
                # Could not bring it inside by wrapping the candidates above: any inside value.
                for c in (q[i] - 2 * np.pi, q[i] + 2 * np.pi, q[i] - 4 * np.pi, q[i] + 4 * np.pi):
                    if self.lower[i] <= c <= self.upper[i]:
                        out[i] = c
                        break
        return out

    def _within_limits(self, q: np.ndarray) -> bool:
        return bool(np.all(q >= self.lower - 1e-9) and np.all(q <= self.upper + 1e-9))

    def ik(self, target: np.ndarray, seed, max_joint_step_rad: float | None = None) -> IkResult:
        """Joints that put the camera at ``target`` (4x4 in the base frame), near ``seed``.

        Returns an :class:`IkResult`; ``success`` is False (joints = seed) when no solution within
        tolerance and limits exists, or when the best one moves a joint more than
        ``max_joint_step_rad`` (a swing).
        """
        t0 = time.perf_counter()
        seed = np.asarray(seed, dtype=float)
        target = np.asarray(target, dtype=float)
        if seed.shape != (6,) or not np.all(np.isfinite(seed)):
            raise KinematicsError(f"ik seed must be 6 finite joint values, got {seed.tolist()}")
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            raise KinematicsError("ik target must be a finite 4x4 transform")
        cfg = self.config
        goal = _kdl_frame(target)
        rng = None
        best: np.ndarray | None = None
        best_dist = np.inf
        attempts = 0
        out = kdl.JntArray(6)
        for attempt in range(cfg.restarts + 1):
            attempts += 1
            if attempt == 0:
                start = seed
            else:
                if rng is None:
                    rng = np.random.default_rng(cfg.random_seed)
                spread = cfg.restart_spread_rad * (1 + attempt // 4)
                start = np.clip(seed + rng.uniform(-spread, spread, 6), self.lower, self.upper)
            self._ik.CartToJnt(self._array(start), goal, out)
            q = np.array([out[i] for i in range(6)])
            if not np.all(np.isfinite(q)):
                continue
            q = self._wrap_towards(q, seed)
            if not self._within_limits(q):
                continue
            pos_err, rot_err = self.errors(q, target)
            if pos_err > cfg.position_tolerance_m or rot_err > cfg.orientation_tolerance_rad:
                continue
            dist = float(np.max(np.abs(q - seed)))
            if dist < best_dist:
                best, best_dist = q, dist
            # The seeded attempt found a nearby solution: restarts would only find farther ones.
            if attempt == 0 or (max_joint_step_rad is not None and dist <= max_joint_step_rad):
                break
        elapsed = time.perf_counter() - t0
        if best is None:
            pos_err, rot_err = self.errors(seed, target)
            return IkResult(False, seed.copy(), pos_err, rot_err, elapsed, "no solution within tolerance and joint limits",
                            attempts)
        pos_err, rot_err = self.errors(best, target)
        if max_joint_step_rad is not None and best_dist > max_joint_step_rad:
            return IkResult(False, seed.copy(), pos_err, rot_err, elapsed,
                            f"swing: nearest solution moves a joint {best_dist:.3f} rad > {max_joint_step_rad:.3f} rad",
                            attempts)
        return IkResult(True, best, pos_err, rot_err, elapsed, "", attempts)


def kinematics_from_description(urdf_xml: str | None, base_frame: str = BASE_FRAME, tip_frame: str = CAMERA_FRAME,
                                config: IkConfig | None = None) -> tuple[RobotModel, Kinematics]:
    """The robot a ``robot_description`` (URDF text; ``None`` = the packaged model) describes and
    the kinematics of its chain ``base_frame -> tip_frame``, whatever frames ``config`` names.

    Raises UrdfError naming a frame the description lacks, KinematicsError when the chain does
    not run through the six arm joints."""
    robot = robot_from_description(urdf_xml)
    return robot, Kinematics(robot, replace(config or IkConfig(), base_frame=base_frame, tip_frame=tip_frame))
