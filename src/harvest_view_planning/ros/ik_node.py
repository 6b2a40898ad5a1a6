"""ik_node: ViewAction in, smooth joint motion out (the project's stand-in for MoveIt).

Subscribes ``view_planner/action`` (ViewAction) and ``joint_states``; a motion from rest
composes onto the camera pose of the measured joints (forward kinematics of the same
robot_description robot_state_publisher turns into tf, so the pose tf shows for them: the latest
tf instead, a message or two behind joint_states under load, paired the joints with a pose from
before the arm stopped, and waiting for tf at their stamp delayed the start); hands both to the
core :class:`~harvest_view_planning.arm.motion.MotionQueue` around the
:class:`~harvest_view_planning.arm.motion.MotionExecutor` (the same limits and IK the in-process
runner uses) and publishes a ``trajectory_msgs/JointTrajectory`` on ``arm_controller/command``,
stamped now, with the IK waypoints of every queued action still ahead, each timed within the
camera's speed limits and the joints' velocity limits. Each verdict goes out on
``view_planner/ik_status`` (IkStatus, with the running count of dropped actions). Service
``ik_node/solve`` (SolveIK) solves a given camera pose without moving anything.

The kinematics (chain ``base_frame -> camera_frame``, joint limits, the rigid frames' offsets)
come from ``robot_description`` (searched from the node's namespace upwards), the one
robot_state_publisher turns into tf, so a calibrated camera mount is the one IK solves for; the
packaged URDF stands in when the parameter does not exist. A description without the chain
stops start-up with a message naming the missing frame.

Actions run back to back in time: one that arrives while the queued motion is under way starts
where and when that motion ends, so a stream of actions integrates exactly and a burst cannot
make the camera faster than the limits; one that would wait more than ``queue/max_queue_s`` is
refused as dropped. joint_states are checked against the queued motion: an arm behind it on
its path and moving as planned (a trajectory that reached the controller late) shifts the queue
later, up to ``queue/max_lag_s``; one that left it (stopped, moved by someone else, a reset)
drops the queue, and the next action starts from the measured pose (logged). Every ViewAction
received gets an IkStatus (the subscriber queue is unbounded, so none is lost silently).
Refusals are logged once per reason, then counted. While nothing subscribes to
``arm_controller/command`` (the controller not up yet, or gone) every action is refused: a
trajectory published then would be lost while its IkStatus said it runs. A controller that
subscribes and executes nothing (stopped) is told from joint_states
(:class:`~harvest_view_planning.arm.follow.FollowWatch`, config/ik.yaml's ``follow`` section):
joint_states ``follow/timeout_s`` after a trajectory asked the arm to move that still show it
where it stood (and ``follow/timeout_s`` of wall time) mean every action is refused ("the arm
does not follow the trajectories on ...") for ``follow/retry_s``; then actions are sent again to
see whether it follows (refused again if it stands through them); its first motion ends that.
No usable joint_states for ``follow/joint_states_timeout_s`` (this node's clock and wall time)
refuses every action too ("no joint_states arrive on ..."): a motion planned from the last ones
would start where the arm was then; the next joint_states ends it. So does a second node that
publishes the arm's joint_states and disagrees with the first ("two nodes publish ..."), until
the later of the two has been silent for 2 s.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
import rospy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from harvest_view_planning.msg import IkStatus, ViewAction
from harvest_view_planning.srv import SolveIK, SolveIKResponse

from ..world.config import ConfigError, from_dict
from ..errors import HvpError
from ..arm.kinematics import IkConfig
from ..common.lograte import ReasonLog
from ..common.liveness import NO_CONTROLLER, NOT_FOLLOWING
from ..arm.follow import FollowConfig, FollowWatch, JointStatesSources, JointStatesWatch
from ..arm.motion import MotionExecutor, MotionLimits, MotionPlan, MotionQueue, QueueConfig, ViewCommand
from ..arm.robot import ARM_JOINTS, BASE_FRAME, CAMERA_FRAME
from . import conversions as conv
from .params import kinematics_from_param, private_params, section


@dataclass
class IkNodeConfig:
    base_frame: str = BASE_FRAME
    camera_frame: str = CAMERA_FRAME
    limits: MotionLimits = field(default_factory=MotionLimits)
    queue: QueueConfig = field(default_factory=QueueConfig)
    follow: FollowConfig = field(default_factory=FollowConfig)
    ik: IkConfig = field(default_factory=IkConfig)
    log_period_s: float = 10.0  # a repeating refusal is logged once, then counted once per this period
    # A ViewAction stamped ahead of this node's clock by up to this much waits (at most 1 s of wall
    # time) until the clock reaches its stamp, then runs: nodes on /clock see each tick at slightly
    # different moments (0.07 s apart at real_time_factor 0). Further ahead is refused as "future".
    await_clock_s: float = 0.2

    def __post_init__(self):
        # One chain for IK, tf and the twists' frame: base_frame -> camera_frame.
        if (self.ik.base_frame, self.ik.tip_frame) != (self.base_frame, self.camera_frame):
            raise ConfigError(f"ik/base_frame, ik/tip_frame ({self.ik.base_frame}, {self.ik.tip_frame}) differ from "
                              f"base_frame, camera_frame ({self.base_frame}, {self.camera_frame}): set only the latter")
        if self.limits.camera_frame != self.camera_frame:
            raise ConfigError(f"limits/camera_frame {self.limits.camera_frame!r} differs from camera_frame "
                              f"{self.camera_frame!r}: set only the latter")
        if not self.log_period_s > 0:
            raise ConfigError(f"log_period_s must be > 0, got {self.log_period_s}")
        if not 0 <= self.await_clock_s <= 1.0:
            raise ConfigError(f"await_clock_s must be in [0, 1] s, got {self.await_clock_s}")
        # A motion sent may begin up to start_lead_s + max_queue_s after it was sent, and run up
        # to max_lag_s late: an arm that follows must get longer than that to show it moves.
        late = self.queue.start_lead_s + self.queue.max_queue_s + self.queue.max_lag_s
        if 0 < self.follow.timeout_s <= late:
            raise ConfigError(f"follow/timeout_s ({self.follow.timeout_s} s) must exceed queue/start_lead_s + "
                              f"max_queue_s + max_lag_s ({late:.2f} s), how late a following arm may start a "
                              "motion sent to it (or be 0: not watched)")

    @classmethod
    def from_params(cls, params: dict) -> "IkNodeConfig":
        base, camera = params.get("base_frame", BASE_FRAME), params.get("camera_frame", CAMERA_FRAME)
        ik = from_dict(IkConfig, {"base_frame": base, "tip_frame": camera, **(params.get("ik") or {})})
        limits = from_dict(MotionLimits, {"camera_frame": camera, **(params.get("limits") or {})})
        return cls(base_frame=base, camera_frame=camera, limits=limits, queue=section(params, "queue", QueueConfig),
                   follow=section(params, "follow", FollowConfig), ik=ik, log_period_s=float(params.get("log_period_s", cls.log_period_s)),
                   await_clock_s=float(params.get("await_clock_s", cls.await_clock_s)))


def command_from_msg(msg: ViewAction) -> ViewCommand:
    t = msg.twist
    return ViewCommand(twist=np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]),
                       duration_s=float(msg.duration), frame_id=msg.header.frame_id, stamp_s=msg.header.stamp.to_sec(),
                       step=int(msg.step), source=msg.source)


class IkNode:
    def __init__(self, config: IkNodeConfig, executor: MotionExecutor):
        self.config = config
        self.executor = executor
        self.queue = MotionQueue(executor, config.queue)
        self.log = ReasonLog(config.log_period_s)
        self._lock = threading.Lock()
        # The last joint_states as one tuple (positions, stamp s, velocities or None, velocities
        # for the rest check: measured, or from the last two joint_states when the driver
        # publishes none, and (node clock, wall) of its arrival), replaced whole: a reader never
        # pairs one message's positions with another's velocities or arrival, and the callback
        # never waits for a lock (stale joints would hide a stopped arm).
        self._measured: tuple[np.ndarray, float, np.ndarray | None, np.ndarray | None, tuple[float, float]] | None = None
        self.pub_cmd = rospy.Publisher("arm_controller/command", JointTrajectory, queue_size=10)
        self.follow = FollowWatch(config.follow, self.pub_cmd.resolved_name)
        self.joint_watch = JointStatesWatch(config.follow.joint_states_timeout_s, rospy.resolve_name("joint_states"))
        self.sources = JointStatesSources(config.follow.joint_states_agree_rad, executor.velocity_limits,
                                          rospy.resolve_name("joint_states"), ARM_JOINTS)
        # One IkStatus per action, bursts included: room for a second of them at 1 kHz.
        self.pub_status = rospy.Publisher("view_planner/ik_status", IkStatus, queue_size=1000)
        self.sub_js = rospy.Subscriber("joint_states", JointState, self._on_joints, queue_size=5)
        # queue_size=None: rospy drops nothing silently; every action received gets an IkStatus.
        self.sub_action = rospy.Subscriber("view_planner/action", ViewAction, self._on_action, queue_size=None)
        self.srv = rospy.Service("ik_node/solve", SolveIK, self._on_solve)

    def _warn(self, key, text: str) -> None:
        line = self.log.note(key, text, rospy.Time.now().to_sec())
        if line is not None:
            rospy.logwarn("ik_node: %s", line)

    def _on_joints(self, msg: JointState) -> None:
        joints = conv.arm_joints(msg)
        if joints is None:
            self._warn("joint_states names", f"joint_states lacks an arm joint: {list(msg.name)}")
            return
        if not np.all(np.isfinite(joints)):
            self._warn("joint_states nan", f"joint_states with NaN or infinite positions ignored: {joints.tolist()}")
            return
        stamp, velocities = msg.header.stamp.to_sec(), conv.arm_joint_velocities(msg)
        now = rospy.Time.now().to_sec()
        if MotionQueue.joints_from_another_clock(stamp, now):
            self._warn("joint_states future", f"joint_states stamped {stamp:.3f} s, {stamp - now:.3f} s ahead of this "
                       "node's clock (measured before the clock went back?): ignored")
            return
        # Two publishers that disagree are found before these joints can be planned from.
        wall = time.monotonic()
        header = getattr(msg, "_connection_header", None) or {}
        line = self.sources.received(header.get("callerid", "?"), joints, wall)
        if line:
            rospy.logerr("ik_node: %s", line)
        previous = self._measured
        # A driver without velocities: whether the arm is at rest (for a motion from rest) comes
        # from the last two positions; the tracking check still sees None (any departure drops).
        rest_v = velocities
        if velocities is None and previous is not None and stamp > previous[1]:
            rest_v = (joints - previous[0]) / (stamp - previous[1])
        # ... with when it arrived (this node's clock, wall): the age judged is these joints' own
        self._measured = (joints, stamp, velocities, rest_v, (now, wall))

    @property
    def _joints(self) -> np.ndarray | None:
        return None if self._measured is None else self._measured[0]

    def _status(self, cmd: ViewCommand, plan: MotionPlan) -> None:
        ik = plan.ik
        self.pub_status.publish(IkStatus(
            header=conv.header(rospy.Time.now(), self.config.base_frame), step=cmd.step, source=cmd.source,
            success=plan.success, reason=plan.reason, clamped=plan.clamped,
            position_error_m=ik.position_error_m if ik else 0.0, orientation_error_rad=ik.orientation_error_rad if ik else 0.0,
            solve_time_s=ik.solve_time_s if ik else 0.0, trajectory_duration_s=plan.trajectory_duration_s,
            dropped=self.queue.dropped))

    def _plan(self, cmd: ViewCommand, now: float) -> MotionPlan:
        q = self.queue
        measured = self._measured  # read once: the joints planned from are the ones judged
        wall = time.monotonic()
        # joint_states that never came, or stopped coming: where the arm is now is unknown (arm/follow.py)
        why, line = self.joint_watch.verdict(None if measured is None else measured[4], now, wall)
        if line:
            (rospy.logerr if why else rospy.loginfo)("ik_node: %s", line)
        if why:
            return MotionPlan(False, why, np.zeros(6), False, code="no_joint_states")
        why, line = self.sources.refusal(wall)  # two publishers that disagree (arm/follow.py)
        if line:
            rospy.loginfo("ik_node: %s", line)
        if why:
            return MotionPlan(False, why, np.zeros(6), False, code="joint_states_disagree")
        if self.pub_cmd.get_num_connections() == 0:
            self.follow.controller_gone()
            # rospy delivers to connected subscribers only: a controller that subscribes later
            # (sim_node does once its scene is built) never sees what was published before
            return MotionPlan(False, f"{NO_CONTROLLER} {self.pub_cmd.resolved_name} (not up yet, or gone): "
                              "a trajectory sent now would be lost", np.zeros(6), False, code="no_controller")
        joints, stamp_s, velocities, rest_v, _ = measured
        verdict = self.follow.measured(joints, stamp_s, wall)
        if verdict.startswith(NOT_FOLLOWING) and self.follow.retrying:
            self._warn("not_following", verdict)  # again, after a retry: logged once, then counted
        elif verdict.startswith(NOT_FOLLOWING):
            rospy.logerr("ik_node: %s", verdict)
        elif verdict:
            rospy.loginfo("ik_node: %s", verdict)
        why = self.follow.refusal(wall)
        if why:
            return MotionPlan(False, why, np.zeros(6), False, code="not_following")
        if q.busy(now):
            resync = q.check_tracking(joints, stamp_s, velocities, now_s=now)
            if resync:
                self._warn("resync", resync)
        if q.busy(now):
            return q.submit(cmd, now, joints)  # composes onto the queued motion's end
        # From rest: submit refuses joints not measured at rest after the last motion sent
        # (from_rest_refusal, on rest_v: the velocities, or the last two positions' when the
        # driver publishes none), then composes onto the camera pose of these joints (forward
        # kinematics), not a pose from tf: the latest tf lags joint_states under load (3-8 mm off
        # in the ik_node rostest beside a training run), and tf at their stamp can take a
        # robot_state_publisher's period to come.
        return q.submit(cmd, now, joints, joints_stamp_s=stamp_s, velocities=rest_v)

    def _await_clock(self, stamp_s: float) -> None:
        """Wait until this node's clock reaches ``stamp_s`` if that is at most ``await_clock_s``
        ahead (bounded by 1 s of wall time: a paused /clock must not hang the node)."""
        ahead = stamp_s - rospy.Time.now().to_sec()
        if not 0 < ahead <= self.config.await_clock_s:
            return
        deadline = time.monotonic() + 1.0
        while rospy.Time.now().to_sec() < stamp_s and time.monotonic() < deadline and not rospy.is_shutdown():
            time.sleep(0.0005)

    def _on_action(self, msg: ViewAction) -> None:
        cmd = command_from_msg(msg)
        if cmd.stamp_s > 0:
            self._await_clock(cmd.stamp_s)
        with self._lock:
            now = rospy.Time.now().to_sec()
            jumped = self.queue.note_clock(now)
            if jumped:
                measured = self._measured
                if measured is not None and measured[1] > now + 0.05:
                    self._measured = None  # stamped on the old clock (ahead of the new one); new-clock ones are kept
                self.follow.forget()
                self.joint_watch.forget()
                self.log = ReasonLog(self.config.log_period_s)  # its report times are the old clock's too
                self._warn("clock", jumped)
            plan = self._plan(cmd, now)
            if plan.success:
                traj = JointTrajectory()
                # Stamped when sent, after planning (which under load takes longer than
                # start_lead_s): a controller (sim_node's too) counts time_from_start from the
                # stamp, and the queue shifts motion that would already be under way.
                sent = rospy.Time.now()
                traj.header = conv.header(sent, "")
                traj.joint_names = list(ARM_JOINTS)
                ahead = self.queue.trajectory(sent.to_sec())
                traj.points = [JointTrajectoryPoint(positions=[float(v) for v in q],
                                                    time_from_start=rospy.Duration.from_sec(t)) for t, q in ahead]
                self.pub_cmd.publish(traj)
                self.follow.sent([q for _, q in ahead], time.monotonic())
            elif plan.code == "queue_full":
                self._warn(("queue_full", cmd.source),
                           f"ViewActions from {cmd.source or '?'} arrive faster than the arm runs them: {plan.reason}; "
                           "further drops are counted in IkStatus.dropped")
            else:
                self._warn((plan.code, cmd.source), f"ViewAction from {cmd.source or '?'} refused, arm holds: {plan.reason}")
        self._status(cmd, plan)

    def _on_solve(self, req) -> SolveIKResponse:
        frame = req.pose.header.frame_id or self.config.base_frame
        if frame != self.config.base_frame:
            return SolveIKResponse(success=False, message=f"pose must be in {self.config.base_frame}, got {frame!r}")
        seed = np.array(req.seed_joints, dtype=float) if len(req.seed_joints) else self._joints
        if seed is None or seed.shape != (6,):
            return SolveIKResponse(success=False, message="need 6 seed joints (none given and no joint_states yet)")
        try:
            res = self.executor.kin.ik(conv.msg_to_pose(req.pose.pose), seed)
        except HvpError as err:
            return SolveIKResponse(success=False, message=str(err))
        return SolveIKResponse(success=res.success, message=res.reason or "ok", joint_positions=list(res.joints),
                               position_error_m=res.position_error_m, orientation_error_rad=res.orientation_error_rad)


def main() -> None:
    rospy.init_node("ik_node")
    try:
        config = IkNodeConfig.from_params(private_params())
        robot, kinematics, source = kinematics_from_param(config.base_frame, config.camera_frame, config.ik)
        executor = MotionExecutor(kinematics, config.limits, robot)
    except HvpError as err:
        rospy.logfatal("ik_node: cannot start: %s", err)
        raise SystemExit(1)
    rospy.loginfo("ik_node: kinematics %s -> %s from %s", config.base_frame, config.camera_frame, source)
    IkNode(config, executor)
    rospy.loginfo("ik_node: ready (max %.2f m/s, %.2f rad/s; actions queue at most %.2f s)",
                  config.limits.max_linear_speed_mps, config.limits.max_angular_speed_rad_s, config.queue.max_queue_s)
    rospy.spin()
