"""sim_node: the project's stand-in for Gazebo.

Owns a :class:`~harvest_view_planning.world.sim.Simulator` and drives it in simulated time: each loop
iteration advances physics by ``physics_dt_s``, publishes ``/clock``, ``/joint_states`` and, at
``camera_rate_hz`` of simulated time, the colour and aligned depth images with their
camera_info, the target's visibility ground truth, a tf frame and a marker for the target.
Rendering is not free (TinyRenderer on the CPU), so simulated time runs slower than the wall
clock when frames are large; every node uses ``use_sim_time`` and so stays in step.

Topics (relative names, remap as you like):
  out  camera/color/image_raw (rgb8), camera/color/camera_info,
       camera/aligned_depth_to_color/image_raw (32FC1, m), camera/aligned_depth_to_color/camera_info,
       joint_states, /clock, sim/target_visibility (TargetVisibility), sim/target_marker (Marker)
  in   arm_controller/command (trajectory_msgs/JointTrajectory)
Services: sim/reset (ResetScene). A reset holds the simulation (and /clock) while it builds the
scene and its viewpoints, about 13 ms per lattice point on a 2-core machine (density 72: 0.9 s,
200: 2.8 s, 2000: 24 s), so a density above ``max_density`` (200) is refused, naming the cap; a
viewpoint below -1 (the home pose) is refused too.

Trajectories follow ros_control's joint_trajectory_controller: time_from_start counts from
header.stamp (zero = on arrival; a stamp in the future is taken as now), a new trajectory
replaces the current one, and an empty one (no points) stops the arm at once. One difference,
for a camera among plants: a trajectory that arrives late, its first points already past, is
shifted later rather than caught up (the arm never runs a segment faster than planned). A trajectory that
is refused (NaN, unknown or missing joints, outside the joint limits, times not increasing)
stops the arm too, the safer choice for a camera among plants, and says so in the log, once per
reason and then a count.
"""
from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import rospy
import tf2_ros
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker

from harvest_view_planning.msg import TargetVisibility
from harvest_view_planning.srv import ResetScene, ResetSceneResponse

from ..world.camera import intrinsics
from ..world.config import CameraConfig, ConfigError, SceneConfig, SimConfig, ViewpointConfig, VisibilityConfig
from ..world.disturbance import DISTURBANCE_M, OFFSET_START_S, as_offset_start, drift_start
from ..errors import HvpError, SceneError
from ..common.lograte import ReasonLog, reason_key
from ..arm.robot import CAMERA_FRAME
from ..world.sim import Simulator
from . import conversions as conv
from .params import private_params, section


@dataclass
class SimNodeConfig:
    camera_rate_hz: float = 10.0  # simulated time
    joint_state_rate_hz: float = 50.0
    real_time_factor: float = 1.0  # pace simulated time to this multiple of the wall clock; 0 = as fast as possible
    world_frame: str = "world"
    camera_frame: str = CAMERA_FRAME
    target_frame: str = "target_fruit"
    # Scene at start-up
    seed: int = 1000000
    crop: str = "pepper"
    occlusion: str = "medium"
    viewpoint: int = 0
    density: int = 0  # 0 = from the viewpoint config
    disturbance: str = "none"  # plants that move in every scene: none, sway, offset, sway+offset
    disturbance_m: float = DISTURBANCE_M  # how far: the target's drift (offset), the leaves' amplitude (sway)
    # offset: when the target starts to drift (simulated s after a reset), or "LO:HI" (a range each
    # scene draws its start in from its seed, as hvp evaluate --offset-start-s LO:HI)
    offset_start_s: float | str | tuple = OFFSET_START_S
    # A reset stops the clock while it builds the viewpoints (~13 ms each); above this it is refused.
    max_density: int = 200
    sim: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self):
        if not 0.1 <= self.camera_rate_hz <= 100:
            raise ConfigError(f"camera_rate_hz must be in [0.1, 100], got {self.camera_rate_hz}")
        if not 1 <= self.joint_state_rate_hz <= 1000:
            raise ConfigError(f"joint_state_rate_hz must be in [1, 1000], got {self.joint_state_rate_hz}")
        if self.real_time_factor < 0:
            raise ConfigError(f"real_time_factor must be >= 0, got {self.real_time_factor}")
        try:
            self.offset_start_s = as_offset_start(self.offset_start_s)
        except ValueError as err:
            raise ConfigError(f"offset_start_s {err}") from None
        self.scene_config(self.crop, self.occlusion, self.seed)  # validates the names and sizes
        if self.max_density < 1:
            raise ConfigError(f"max_density must be >= 1, got {self.max_density}")

    def scene_config(self, crop: str, occlusion: str, seed: int) -> SceneConfig:
        """The scene of ``seed``, ``crop`` and ``occlusion`` whose plants move as this node's
        parameters say (a range of drift starts: the seed's own start)."""
        return SceneConfig.moving(crop, occlusion, self.disturbance, self.disturbance_m,
                                  drift_start(seed, self.offset_start_s))

    @classmethod
    def from_params(cls, params: dict) -> "SimNodeConfig":
        sim = SimConfig(camera=section(params, "camera", CameraConfig),
                        visibility=section(params, "visibility", VisibilityConfig),
                        viewpoints=section(params, "viewpoints", ViewpointConfig),
                        physics_dt_s=float(params.get("physics_dt_s", 0.01)),
                        home_joints=tuple(params.get("home_joints", SimConfig().home_joints)))
        keys = ("camera_rate_hz", "joint_state_rate_hz", "real_time_factor", "world_frame", "camera_frame",
                "target_frame", "seed", "crop", "occlusion", "viewpoint", "density", "disturbance", "disturbance_m", "offset_start_s",
                "max_density")
        return cls(sim=sim, **{k: params[k] for k in keys if k in params})


class SimNode:
    def __init__(self, config: SimNodeConfig, sim: Simulator):
        self.config = config
        self.sim = sim
        cam = sim.config.camera
        self._k = intrinsics(cam.width, cam.height, cam.vfov_deg)
        self._commands: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._log = ReasonLog(10.0)
        self.pub_rgb = rospy.Publisher("camera/color/image_raw", Image, queue_size=2)
        self.pub_rgb_info = rospy.Publisher("camera/color/camera_info", CameraInfo, queue_size=2)
        self.pub_depth = rospy.Publisher("camera/aligned_depth_to_color/image_raw", Image, queue_size=2)
        self.pub_depth_info = rospy.Publisher("camera/aligned_depth_to_color/camera_info", CameraInfo, queue_size=2)
        self.pub_joints = rospy.Publisher("joint_states", JointState, queue_size=10)
        self.pub_clock = rospy.Publisher("/clock", Clock, queue_size=10)
        self.pub_vis = rospy.Publisher("sim/target_visibility", TargetVisibility, queue_size=5)
        self.pub_marker = rospy.Publisher("sim/target_marker", Marker, queue_size=2, latch=True)
        self.tf = tf2_ros.TransformBroadcaster()
        self._reset(config.seed, config.crop, config.occlusion, config.viewpoint, config.density)
        self.sub_cmd = rospy.Subscriber("arm_controller/command", JointTrajectory, self._on_command, queue_size=5)
        self.srv_reset = rospy.Service("sim/reset", ResetScene, self._on_reset)

    # ----------------------------------------------------------------- callbacks
    def _on_command(self, msg: JointTrajectory) -> None:
        names, points = conv.trajectory_from_msg(msg)
        self._commands.put((names, points, msg.header.stamp.to_sec()))

    def _on_reset(self, req) -> ResetSceneResponse:
        crop = req.crop or self.sim.world.scene.config.crop
        occlusion = req.occlusion or self.sim.world.scene.config.occlusion
        try:
            with self._lock:
                res = self._reset(int(req.seed), crop, occlusion, int(req.viewpoint), int(req.density),
                                  bool(req.wrap_viewpoint))
        except (HvpError, ValueError) as err:
            rospy.logwarn("sim_node: reset refused: %s", err)
            return ResetSceneResponse(success=False, message=str(err), joint_positions=list(self.sim.joints),
                                      visible_fraction=float("nan"))
        return ResetSceneResponse(success=True, message=str(res.summary()), joint_positions=list(res.joints),
                                  visible_fraction=res.visibility.visible_fraction,
                                  viewpoint=-1 if res.viewpoint is None else res.viewpoint.index,
                                  n_viewpoints=res.n_viewpoints)

    def _reset(self, seed: int, crop: str, occlusion: str, viewpoint: int, density: int, wrap: bool = False):
        if viewpoint < -1:
            raise SceneError(f"viewpoint must be an index >= 0, or -1 for the home pose; got {viewpoint}")
        if density < 0 or density > self.config.max_density:
            raise SceneError(f"density must be in 1..{self.config.max_density} (0 = the configured default); got "
                             f"{density}: a reset stops the simulation and /clock while it builds the viewpoints, "
                             f"about 13 ms each (sim_node's max_density caps it)")
        scene_cfg = self.config.scene_config(crop, occlusion, seed)
        res = self.sim.reset(seed, scene_cfg, None if viewpoint < 0 else viewpoint, density or None,
                             wrap_viewpoint=wrap)
        # Drop commands meant for the previous scene.
        while not self._commands.empty():
            self._commands.get_nowait()
        rospy.loginfo("sim_node: scene %s", res.summary())
        self._publish_marker()
        self._force_frame = True
        return res

    # ----------------------------------------------------------------- publishing
    def _stamp(self) -> rospy.Time:
        return rospy.Time.from_sec(self.sim.time_s)

    def _publish_marker(self) -> None:
        scene = self.sim.world.scene
        m = Marker()
        m.header = conv.header(rospy.Time(0), self.config.world_frame)
        m.ns, m.id, m.type, m.action = "target", 0, Marker.SPHERE, Marker.ADD
        m.pose = conv.pose_to_msg(np.eye(4))
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in scene.target_position)
        d = 2.0 * scene.crop.radius_m + 0.01
        m.scale.x = m.scale.y = d
        m.scale.z = scene.crop.length_m + 0.01
        m.color.r, m.color.g, m.color.b, m.color.a = 1.0, 0.2, 0.2, 0.35
        self.pub_marker.publish(m)

    def publish_camera(self) -> None:
        stamp = self._stamp()
        frame = self.sim.render()
        vis = self.sim.visibility()
        fid = self.config.camera_frame
        self.pub_rgb.publish(conv.rgb_to_msg(frame.rgb, stamp, fid))
        self.pub_rgb_info.publish(conv.camera_info_msg(self._k, stamp, fid))
        self.pub_depth.publish(conv.depth_to_msg(frame.depth, stamp, fid))
        self.pub_depth_info.publish(conv.camera_info_msg(self._k, stamp, fid))
        scene = self.sim.world.scene
        msg = TargetVisibility(header=conv.header(stamp, fid), visible_fraction=vis.visible_fraction,
                               in_frame=vis.in_frame, ideal_view=vis.ideal_view, distance_m=vis.distance_m,
                               visible_pixels=vis.visible_pixels, unoccluded_pixels=vis.unoccluded_pixels,
                               crop=scene.crop.name, scene_seed=scene.seed)
        self.pub_vis.publish(msg)
        t = np.eye(4)
        t[:3, 3] = scene.target_position
        self.tf.sendTransform(conv.transform_stamped(t, stamp, self.config.world_frame, self.config.target_frame))

    def publish_joints(self, velocities: np.ndarray) -> None:
        self.pub_joints.publish(conv.joint_state_msg(self.sim.joint_names, self.sim.joints, velocities, self._stamp()))

    # ----------------------------------------------------------------- main loop
    def _apply_commands(self) -> None:
        while not self._commands.empty():
            names, points, stamp_s = self._commands.get_nowait()
            elapsed = self.sim.time_s - stamp_s if stamp_s > 0 else 0.0
            try:
                self.sim.command(names, points, elapsed)
            except HvpError as err:
                # Key on the kind of fault, not its values, so a repeating fault is one line and a count.
                line = self._log.note(reason_key(str(err)), str(err), self.sim.time_s)
                if line is not None:
                    rospy.logwarn("sim_node: trajectory rejected, arm stopped: %s", line)
                continue
            if not points:
                line = self._log.note("empty", "empty trajectory: arm stopped", self.sim.time_s)
                if line is not None:
                    rospy.loginfo("sim_node: %s", line)

    def spin(self) -> None:
        cfg = self.config
        dt = self.sim.config.physics_dt_s
        cam_period = 1.0 / cfg.camera_rate_hz
        js_period = 1.0 / cfg.joint_state_rate_hz
        next_cam = next_js = 0.0
        wall0, sim0 = time.monotonic(), self.sim.time_s
        self._force_frame = True
        while not rospy.is_shutdown():
            with self._lock:
                self._apply_commands()
                q0 = self.sim.joints
                self.sim.step(dt)
                vel = (self.sim.joints - q0) / dt
                self.pub_clock.publish(Clock(clock=self._stamp()))
                t = self.sim.time_s
                if t + 1e-9 >= next_js:
                    self.publish_joints(vel)
                    next_js = t + js_period
                if t + 1e-9 >= next_cam or self._force_frame:
                    self.publish_camera()
                    next_cam = t + cam_period
                    if self._force_frame:  # after a reset: re-anchor pacing
                        wall0, sim0 = time.monotonic(), self.sim.time_s
                    self._force_frame = False
            if cfg.real_time_factor > 0:
                ahead = (self.sim.time_s - sim0) / cfg.real_time_factor - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            else:
                time.sleep(0)  # let callbacks run


def main() -> None:
    rospy.init_node("sim_node")
    try:
        config = SimNodeConfig.from_params(private_params())
        node = SimNode(config, Simulator(config.sim))
    except HvpError as err:
        rospy.logfatal("sim_node: cannot start: %s", err)
        raise SystemExit(1)
    rospy.loginfo("sim_node: running; camera %dx%d at %.1f Hz sim time", config.sim.camera.width,
                  config.sim.camera.height, config.camera_rate_hz)
    node.spin()
