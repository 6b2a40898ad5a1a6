"""ik_node: ViewAction in, smooth joint motion out (the project's stand-in for MoveIt).

Subscribes ``view_planner/action`` (ViewAction) and ``joint_states``; reads the camera pose from
tf; hands both to the core :class:`~harvest_view_planning.motion.MotionExecutor` (the same code
the in-process runner uses) and publishes a one-point ``trajectory_msgs/JointTrajectory`` on
``arm_controller/command`` that reaches the IK solution within the action's duration and the
joints' velocity limits. Each verdict goes out on ``view_planner/ik_status`` (IkStatus). Service
``ik_node/solve`` (SolveIK) solves a given camera pose without moving anything.

While the previous motion is still running (until its planned end plus ``settle_s``), a new
action composes onto the previous target rather than onto the lagging tf pose, so a stream of
actions integrates exactly.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
import rospy
import tf2_ros
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from harvest_view_planning.msg import IkStatus, ViewAction
from harvest_view_planning.srv import SolveIK, SolveIKResponse

from ..config import ConfigError
from ..errors import HvpError
from ..kinematics import IkConfig, Kinematics
from ..motion import MotionExecutor, MotionLimits, MotionPlan, ViewCommand
from ..robot import ARM_JOINTS, BASE_FRAME, CAMERA_FRAME, default_robot
from . import conversions as cv
from .params import private_params, section


@dataclass
class IkNodeConfig:
    base_frame: str = BASE_FRAME
    camera_frame: str = CAMERA_FRAME
    settle_s: float = 0.05
    limits: MotionLimits = field(default_factory=MotionLimits)
    ik: IkConfig = field(default_factory=IkConfig)

    def __post_init__(self):
        if self.settle_s < 0:
            raise ConfigError(f"settle_s must be >= 0, got {self.settle_s}")

    @classmethod
    def from_params(cls, params: dict) -> "IkNodeConfig":
        return cls(base_frame=params.get("base_frame", BASE_FRAME), camera_frame=params.get("camera_frame", CAMERA_FRAME),
                   settle_s=float(params.get("settle_s", 0.05)), limits=section(params, "limits", MotionLimits),
                   ik=section(params, "ik", IkConfig))


def command_from_msg(msg: ViewAction) -> ViewCommand:
    t = msg.twist
    return ViewCommand(twist=np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]),
                       duration_s=float(msg.duration), frame_id=msg.header.frame_id, stamp_s=msg.header.stamp.to_sec(),
                       step=int(msg.step), source=msg.source)


class IkNode:
    def __init__(self, config: IkNodeConfig, executor: MotionExecutor, tf_buffer: tf2_ros.Buffer):
        self.config = config
        self.executor = executor
        self.tf_buffer = tf_buffer
        self._lock = threading.Lock()
        self._joints: np.ndarray | None = None
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None  # (end time, target pose, target joints)
        self._last_reason = ""
        self.pub_cmd = rospy.Publisher("arm_controller/command", JointTrajectory, queue_size=2)
        self.pub_status = rospy.Publisher("view_planner/ik_status", IkStatus, queue_size=10)
        self.sub_js = rospy.Subscriber("joint_states", JointState, self._on_joints, queue_size=5)
        self.sub_action = rospy.Subscriber("view_planner/action", ViewAction, self._on_action, queue_size=5)
        self.srv = rospy.Service("ik_node/solve", SolveIK, self._on_solve)

    def _on_joints(self, msg: JointState) -> None:
        try:
            self._joints = np.array([msg.position[msg.name.index(n)] for n in ARM_JOINTS])
        except (ValueError, IndexError):
            self._log_once(f"joint_states lacks an arm joint: {list(msg.name)}")

    def _log_once(self, reason: str) -> None:
        if reason != self._last_reason:
            rospy.logwarn("ik_node: %s", reason)
        self._last_reason = reason

    def _camera_pose_from_tf(self) -> np.ndarray | None:
        try:
            tf = self.tf_buffer.lookup_transform(self.config.base_frame, self.config.camera_frame, rospy.Time(0),
                                                 rospy.Duration(0.2))
        except (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException) as err:
            self._log_once(f"no tf {self.config.base_frame} -> {self.config.camera_frame} yet: {err}")
            return None
        return cv.msg_to_transform(tf.transform)

    def _status(self, cmd: ViewCommand, plan: MotionPlan) -> None:
        ik = plan.ik
        self.pub_status.publish(IkStatus(
            header=cv.header(rospy.Time.now(), self.config.base_frame), step=cmd.step, source=cmd.source,
            success=plan.success, reason=plan.reason, clamped=plan.clamped,
            position_error_m=ik.position_error_m if ik else 0.0, orientation_error_rad=ik.orientation_error_rad if ik else 0.0,
            solve_time_s=ik.solve_time_s if ik else 0.0, trajectory_duration_s=plan.trajectory_duration_s))

    def _on_action(self, msg: ViewAction) -> None:
        cmd = command_from_msg(msg)
        with self._lock:
            now = rospy.Time.now().to_sec()
            if self._joints is None:
                plan = MotionPlan(False, "no joint_states yet", np.zeros(6), False)
            elif self._last is not None and now < self._last[0] + self.config.settle_s:
                # The previous motion is still under way: compose onto its target.
                plan = self.executor.plan(cmd, self._last[2], self._last[1], now_s=now)
            else:
                pose = self._camera_pose_from_tf()
                plan = (MotionPlan(False, "no camera tf yet", np.zeros(6), False) if pose is None
                        else self.executor.plan(cmd, self._joints, pose, now_s=now))
            if plan.success:
                self._last_reason = ""
                traj = JointTrajectory()
                traj.header = cv.header(rospy.Time.now(), "")
                traj.joint_names = list(ARM_JOINTS)
                traj.points = [JointTrajectoryPoint(positions=[float(v) for v in plan.joints],
                                                    time_from_start=rospy.Duration.from_sec(plan.trajectory_duration_s))]
                self.pub_cmd.publish(traj)
                self._last = (now + plan.trajectory_duration_s, plan.target_pose, plan.joints)
            else:
                self._log_once(f"action {cmd.step} from {cmd.source or '?'} refused, arm holds: {plan.reason}")
        self._status(cmd, plan)

    def _on_solve(self, req) -> SolveIKResponse:
        frame = req.pose.header.frame_id or self.config.base_frame
        if frame != self.config.base_frame:
            return SolveIKResponse(success=False, message=f"pose must be in {self.config.base_frame}, got {frame!r}")
        seed = np.array(req.seed_joints, dtype=float) if len(req.seed_joints) else self._joints
        if seed is None or seed.shape != (6,):
            return SolveIKResponse(success=False, message="need 6 seed joints (none given and no joint_states yet)")
        try:
            res = self.executor.kin.ik(cv.msg_to_pose(req.pose.pose), seed)
        except HvpError as err:
            return SolveIKResponse(success=False, message=str(err))
        return SolveIKResponse(success=res.success, message=res.reason or "ok", joint_positions=list(res.joints),
                               position_error_m=res.position_error_m, orientation_error_rad=res.orientation_error_rad)


def main() -> None:
    rospy.init_node("ik_node")
    try:
        config = IkNodeConfig.from_params(private_params())
        robot = default_robot()
        executor = MotionExecutor(Kinematics(robot, config.ik), config.limits, robot)
    except HvpError as err:
        rospy.logfatal("ik_node: cannot start: %s", err)
        raise SystemExit(1)
    buffer = tf2_ros.Buffer()
    tf2_ros.TransformListener(buffer)
    IkNode(config, executor, buffer)
    rospy.loginfo("ik_node: ready (max %.2f m/s, %.2f rad/s)", config.limits.max_linear_speed_mps,
                  config.limits.max_angular_speed_rad_s)
    rospy.spin()
