"""planner_node: a view planner (ACT by default) closing the loop at ``rate_hz`` on real topics.

Inputs: colour and aligned depth images, time-synchronised with message_filters (remap them to
a RealSense's ``/camera/color/image_raw`` and ``/camera/aligned_depth_to_color/image_raw``; 16UC1
depth in mm is converted), and tf ``base_frame -> camera_frame`` for the pose change Δp between
steps. The RVP-style planner (``planner:=rvp``) also reads ``camera/color/camera_info`` (its
intrinsics), ``joint_states`` (the arm's joints, for its IK checks) and ``view_planner/ik_status``
(a refused step makes it look and plan again), and builds its IK from ``robot_description`` (the packaged
URDF when there is none; a description without ``base_frame -> camera_frame`` stops start-up
naming the frame); it looks for the fruit colour and size of the
``crop`` parameter, which ``view_planner/episode/crop`` overrides per episode (demo_node sets it,
with ``view_planner/episode/seed`` for its frontier sampling). Output: ViewAction on ``view_planner/action``; its state on ``view_planner/state``
(PlannerState). Services ``planner/start``, ``planner/stop``, ``planner/reset``
(std_srvs/Trigger); ``planner/start`` while an episode runs is refused (stop or reset it first).
With ``autostart`` the first episode starts as soon as images and tf arrive.

A dead ik_node is noticed: every action is due its IkStatus on ``view_planner/ik_status`` within
``ik_timeout_s`` of wall time (see :mod:`~harvest_view_planning.common.liveness` for why wall time) once
ik_node has answered in this episode, ik_node's publisher must not vanish, and ik_node must not
refuse actions with "no controller subscribes to ..." or "the arm does not follow the
trajectories on ..." (nothing would move the arm) once one was
executed in the episode, nor, before that, for ``ik_timeout_s`` on end; otherwise the episode ends
in state ``fault`` with the reason and no further actions go out.

Bad input never crashes the node: images of another size are resized (same aspect); frames that
cannot drive the planner (empty, smaller than its input, colour and depth of different sizes,
fewer than ``min_valid_depth_fraction`` of the depth pixels with a return, an encoding cv_bridge
refuses) are refused with the reason and the arm holds (the planner sends nothing until a usable
frame arrives); NaN depth elsewhere is no return; without tf or images the planner waits, sends
nothing and says what it waits for in its state (``waiting``). Each reason is logged once, then
counted every ``log_period_s`` of wall time while it repeats. A planner that cannot be built (no
checkpoint, wrong image size) stops start-up with a message saying how to get one.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import message_filters
import numpy as np
import rospy
import tf2_ros
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger, TriggerResponse

from harvest_view_planning.msg import IkStatus, PlannerState, ViewAction

from ..world.config import ConfigError, fields_of
from ..episodes.episode import EpisodeRules, Observation
from ..errors import HvpError
from ..common.images import rgbd_problem
from ..common.liveness import AnswerWatch
from ..common.lograte import ReasonLog, reason_key
from ..arm.motion import delta_pose
from ..planners.factory import make_planner, needs_arm_model
from ..arm.robot import BASE_FRAME, CAMERA_FRAME
from . import conversions as conv


@dataclass
class PlannerNodeConfig:
    planner: str = "act"
    checkpoint: str = ""  # '' = the shipped checkpoint
    rate_hz: float = 10.0
    max_steps: int = 50
    autostart: bool = False
    use_stop_rule: bool = True  # false: run to max_steps even when the planner thinks it is there
    base_frame: str = BASE_FRAME
    camera_frame: str = CAMERA_FRAME
    max_image_age_s: float = 0.5
    sync_slop_s: float = 0.02
    seed: int = 0  # for the random planner
    image_width: int = 0  # the camera's image size, checked against the policy at start-up (0 = not checked)
    image_height: int = 0
    crop: str = "pepper"  # rvp: the crop whose fruit colour and size it looks for
    max_views: int = 50  # rvp: planning iterations per episode (each followed by an open-loop move)
    ik_timeout_s: float = 1.0  # wall seconds an action may wait for ik_node's IkStatus (0 = not watched)
    min_valid_depth_fraction: float = 0.05  # frames with fewer depth returns are refused
    min_image_width: int = 32  # smaller frames are refused (the ACT planner: its own input size)
    min_image_height: int = 24
    log_period_s: float = 10.0  # a repeating warning is logged once, then counted once per this (wall) period

    def __post_init__(self):
        if not 0.5 <= self.rate_hz <= 100:
            raise ConfigError(f"rate_hz must be in [0.5, 100], got {self.rate_hz}")
        if self.max_steps < 1:
            raise ConfigError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.max_views < 1:
            raise ConfigError(f"max_views must be >= 1, got {self.max_views}")
        if not 0 <= self.min_valid_depth_fraction <= 1:
            raise ConfigError(f"min_valid_depth_fraction must be in [0, 1], got {self.min_valid_depth_fraction}")
        if self.min_image_width < 1 or self.min_image_height < 1:
            raise ConfigError(f"min_image_width/height must be >= 1, got {self.min_image_width}x{self.min_image_height}")
        if not self.log_period_s > 0:
            raise ConfigError(f"log_period_s must be > 0, got {self.log_period_s}")
        from ..world.crops import get_crop
        get_crop(self.crop)  # an unknown crop fails at start-up, naming the choices


class PlannerNode:
    def __init__(self, config: PlannerNodeConfig, planner, tf_buffer: tf2_ros.Buffer, kinematics=None):
        self.config = config
        self.rules = EpisodeRules(config.max_steps, run_on=True)  # planner_node never sees the ground truth
        self.planner = planner
        self.kinematics = kinematics  # rvp: the arm's IK for its reachability checks
        self.tf_buffer = tf_buffer
        self._lock = threading.Lock()
        self._images = None  # (rgb, depth, stamp)
        self._last_step_time = None  # ROS time of the last action
        self._prev_pose = None
        self.log = ReasonLog(config.log_period_s)
        self.watch = AnswerWatch(config.ik_timeout_s)
        policy_cfg = getattr(getattr(planner, "policy", None), "config", None)  # act: frames below its input are refused
        self.min_size = ((policy_cfg.image_width, policy_cfg.image_height) if policy_cfg is not None
                         else (config.min_image_width, config.min_image_height))
        self._refused = ""  # why the newest frame was refused ('' = it was not)
        self.state = "idle"
        self.step = 0
        self._t0 = None
        self.message = ""
        self._compute_s = 0.0
        self._joints = None  # (6,) from joint_states, ARM_JOINTS order
        self._last_ok = True  # ik_node's verdict on the last action
        self._intrinsics = None  # from camera_info
        self._needs_begin = False  # rvp: begin() waits for camera_info and joints
        self.pub_action = rospy.Publisher("view_planner/action", ViewAction, queue_size=5)
        self.pub_state = rospy.Publisher("view_planner/state", PlannerState, queue_size=5, latch=True)
        rgb = message_filters.Subscriber("camera/color/image_raw", Image)
        depth = message_filters.Subscriber("camera/aligned_depth_to_color/image_raw", Image)
        self._sync = message_filters.ApproximateTimeSynchronizer([rgb, depth], queue_size=5, slop=config.sync_slop_s)
        self._sync.registerCallback(self._on_images)
        # Every planner: ik_node's answers tell that it is alive (and rvp which steps it refused).
        self.sub_ik = rospy.Subscriber("view_planner/ik_status", IkStatus, self._on_ik, queue_size=100)
        if needs_arm_model(planner):  # rvp: the planner needs the arm and the camera model
            rospy.Subscriber("camera/color/camera_info", CameraInfo, self._on_info, queue_size=2)
            rospy.Subscriber("joint_states", JointState, self._on_joints, queue_size=5)
        self.srv_start = rospy.Service("planner/start", Trigger, self._on_start)
        self.srv_stop = rospy.Service("planner/stop", Trigger, self._on_stop)
        self.srv_reset = rospy.Service("planner/reset", Trigger, self._on_reset)
        self._publish_state()

    # ------------------------------------------------------------------ inputs
    def _warn(self, msg: str) -> None:
        """Log a warning once per kind (its values blanked), then a count per ``log_period_s`` of wall time."""
        line = self.log.note(reason_key(msg), msg, time.monotonic())
        if line is not None:
            rospy.logwarn("planner_node: %s", line)

    def _refuse(self, reason: str) -> None:
        """The newest frame cannot drive the planner: say why and hold (no frame to act on)."""
        self._warn(f"image refused, arm holds: {reason}")
        with self._lock:
            self._images, self._refused = None, reason

    def _on_images(self, rgb_msg: Image, depth_msg: Image) -> None:
        if 0 in (rgb_msg.width, rgb_msg.height, depth_msg.width, depth_msg.height):
            self._refuse(f"empty image (colour {rgb_msg.width}x{rgb_msg.height}, depth {depth_msg.width}x{depth_msg.height})")
            return
        try:
            rgb = conv.msg_to_rgb(rgb_msg)
            depth = conv.msg_to_depth(depth_msg)
        except Exception as err:  # cv_bridge raises its own error types for bad encodings
            self._refuse(f"({rgb_msg.encoding}/{depth_msg.encoding}): {err}")
            return
        problem = rgbd_problem(rgb, depth, *self.min_size, self.config.min_valid_depth_fraction)
        if problem:
            self._refuse(problem)
            return
        with self._lock:
            self._images, self._refused = (rgb, depth, rgb_msg.header.stamp), ""

    def _on_info(self, msg: CameraInfo) -> None:
        try:
            k = conv.msg_to_intrinsics(msg)
        except ValueError as err:
            self._warn(f"camera_info refused: {err}")
            return
        self._intrinsics = k

    def _on_joints(self, msg: JointState) -> None:
        q = conv.arm_joints(msg)
        if q is None:
            return  # another group's joint_states (e.g. a gripper): not the arm
        if np.all(np.isfinite(q)):
            self._joints = q

    def _on_ik(self, msg: IkStatus) -> None:
        with self._lock:
            # Only answers to this episode's actions (not teleop's, not the previous episode's).
            if self.state != "running" or msg.source != getattr(self.planner, "name", "planner") or (
                    self._t0 is not None and msg.header.stamp < self._t0):
                return
            self._last_ok = bool(msg.success)
            self.watch.answered(msg.step, time.monotonic(), None if msg.success else msg.reason)

    def _episode_settings(self):
        """The crop (CropSpec) and seed of this episode: demo_node's per-episode parameters, else the node's."""
        from ..world.crops import get_crop
        name = str(rospy.get_param("view_planner/episode/crop", self.config.crop))
        try:
            crop = get_crop(name)
        except HvpError as err:
            self._warn(f"{err}; looking for {self.config.crop} instead")
            crop = get_crop(self.config.crop)
        return crop, int(rospy.get_param("view_planner/episode/seed", self.config.seed))

    def _begin_rvp(self) -> bool:
        """rvp: hand the planner the camera model, the arm and the crop once they are known."""
        if self._intrinsics is None or self._joints is None:
            self._wait("rvp waits for camera/color/camera_info and joint_states")
            return False
        crop, seed = self._episode_settings()
        self.planner.begin(self.kinematics, self._intrinsics, crop, seed)
        self._needs_begin = False
        return True

    def _camera_pose(self):
        try:
            tf = self.tf_buffer.lookup_transform(self.config.base_frame, self.config.camera_frame, rospy.Time(0))
        except conv.TF_ERRORS as err:
            self._wait(f"waiting for tf {self.config.base_frame} -> {self.config.camera_frame}: {err}")
            return None
        return conv.msg_to_transform(tf.transform)

    # ------------------------------------------------------------------ services
    def _on_start(self, _req) -> TriggerResponse:
        with self._lock:
            if self.state == "running":
                msg = (f"an episode is running (step {self.step}): not restarted; call planner/stop or "
                       "planner/reset first")
                rospy.logwarn("planner_node: planner/start refused: %s", msg)
                return TriggerResponse(success=False, message=msg)
            self._begin()
        return TriggerResponse(success=True, message="running")

    def _begin(self) -> None:
        self.planner.reset(None, None)
        self._needs_begin = needs_arm_model(self.planner)
        self._last_ok = True
        self.watch.start()
        self.step = 0
        self._prev_pose = None
        self._last_step_time = None
        self._t0 = rospy.Time.now()
        self.state = "running"
        self.message = ""

    def _on_stop(self, _req) -> TriggerResponse:
        with self._lock:
            was = self.state
            if self.state == "running":
                self.state, self.message = "aborted", "stopped by request"
        self._publish_state()
        return TriggerResponse(success=was == "running", message=f"was {was}")

    def _on_reset(self, _req) -> TriggerResponse:
        with self._lock:
            self.planner.reset(None, None)
            self.state, self.step, self.message, self._prev_pose = "idle", 0, "", None
        self._publish_state()
        return TriggerResponse(success=True, message="idle")

    # ------------------------------------------------------------------ loop
    def _publish_state(self, waiting: str = "") -> None:
        """The state; ``waiting``: a running episode that cannot step now, and why."""
        elapsed = (rospy.Time.now() - self._t0).to_sec() if self._t0 is not None else 0.0
        self.pub_state.publish(PlannerState(header=conv.header(rospy.Time.now(), self.config.camera_frame),
                                            state="waiting" if waiting else self.state,
                                            planner=getattr(self.planner, "name", "?"), step=self.step,
                                            elapsed_s=elapsed, message=waiting or self.message,
                                            step_compute_s=self._compute_s))

    def _wait(self, why: str) -> None:
        """A running episode cannot step now: log why (once per kind) and say so in the state."""
        self._warn(why)
        self._publish_state(waiting=why)

    def _check_ik_node(self) -> bool:
        """False (and the episode ended as a fault) when ik_node stopped answering (caller holds the lock)."""
        self.watch.peers(self.sub_ik.get_num_connections())
        why = self.watch.fault(time.monotonic())
        if why is None:
            return True
        self.state, self.message = "fault", why
        rospy.logerr("planner_node: %s; episode aborted as a fault, no further actions", why)
        self._publish_state()
        return False

    def tick(self) -> None:
        with self._lock:
            images = self._images
            if self.state == "idle" and self.config.autostart and images is not None:
                self._begin()
            if self.state != "running":
                self._publish_state()  # a heartbeat at the control rate
                return
            if not self._check_ik_node():
                return
            if images is None:
                if self._refused:  # already logged as it arrived
                    self._publish_state(waiting=f"image refused, arm holds: {self._refused}")
                else:
                    self._wait("waiting for synchronised colour and depth images")
                return
            now = rospy.Time.now()
            if self._last_step_time is not None and now == self._last_step_time:
                return  # the clock has not moved since the last step (a loaded machine caught up): one step per instant
            rgb, depth, stamp = images
            age = (now - stamp).to_sec()
            if age > self.config.max_image_age_s:
                self._wait(f"newest image is {age:.2f} s old; waiting for fresh images")
                return
            pose = self._camera_pose()
            if pose is None:
                return
            if self._needs_begin and not self._begin_rvp():
                return
            dp = np.zeros(6) if self._prev_pose is None else delta_pose(self._prev_pose, pose)
            obs = Observation(rgb, depth, dp, self.step, (now - self._t0).to_sec(), last_action_ok=self._last_ok,
                              camera_pose=pose, joints=self._joints)
            w0 = time.perf_counter()
            try:
                twist = np.asarray(self.planner.act(obs), dtype=float)
                self._compute_s = time.perf_counter() - w0
            except (HvpError, ValueError) as err:
                self.state, self.message = "aborted", str(err)
                rospy.logerr("planner_node: planner failed, aborting the episode: %s", err)
                self._publish_state()
                return
            self._prev_pose = pose
            # Stamped when issued, not when observed: a planner that thinks for a while (RVP:
            # ~0.3 s per view, the arm waiting) would otherwise send commands ik_node finds stale.
            # The next step waits for the clock to move past this stamp, so two actions never
            # share one (the clock may advance while the planner thinks, then stand still).
            issued = rospy.Time.now()
            self._last_step_time = issued
            self.watch.sent(self.step, time.monotonic())
            self.pub_action.publish(conv.view_action_msg(twist, issued, self.config.camera_frame,
                                                         1.0 / self.config.rate_hz, self.step,
                                                         getattr(self.planner, "name", "planner")))
            self.step += 1
            # the episode's rules, as the in-process runner applies them (episode.EpisodeRules)
            if self.config.use_stop_rule and EpisodeRules.planner_stops(self.planner.done(), twist):
                self.state, self.message = "done", "the planner considers the view reached"
            elif self.rules.budget_used(self.step):
                self.state, self.message = "aborted", f"step budget of {self.config.max_steps} used up"
        self._publish_state()

    def spin(self) -> None:
        conv.spin_at(self.config.rate_hz, self.tick)


def build_planner(config: PlannerNodeConfig):
    """The planner named in the config (the core's one factory; the expert, which reads the
    simulator's ground truth, is expert_node's); raises HvpError with a hint when it cannot be built."""
    return make_planner(config.planner, config.checkpoint, seed=config.seed, max_views=config.max_views,
                        camera_size=(config.image_width, config.image_height), allowed=("act", "rvp", "random"))


def main() -> None:
    from .params import kinematics_from_param, private_params
    rospy.init_node("planner_node")
    params = private_params()
    kinematics = None
    try:
        config = PlannerNodeConfig(**fields_of(PlannerNodeConfig, params))
        planner = build_planner(config)
        if needs_arm_model(planner):  # rvp: IK for its reachability checks, on the arm tf describes
            _, kinematics, source = kinematics_from_param(config.base_frame, config.camera_frame)
            rospy.loginfo("planner_node: kinematics %s -> %s from %s", config.base_frame, config.camera_frame, source)
    except HvpError as err:
        rospy.logfatal("planner_node: cannot start: %s", err)
        raise SystemExit(1)
    buffer = tf2_ros.Buffer()
    tf2_ros.TransformListener(buffer)
    node = PlannerNode(config, planner, buffer, kinematics)
    rospy.loginfo("planner_node: %s planner at %.1f Hz%s", config.planner, config.rate_hz,
                  " (autostart)" if config.autostart else "; call planner/start")
    node.spin()
