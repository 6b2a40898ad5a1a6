"""recorder_node: one rosbag per episode, written with the rosbag Python API.

Records, while an episode is open: colour and aligned depth images with their camera_info,
view_planner/action (every one: its queue is unbounded, so a burst loses none), joint_states,
/tf and /tf_static, sim/target_visibility, and the episode metadata on /episode/metadata (JSON;
the closing message carries ``success``, judged by the simulator's ground truth at the end, and
``final: true``). /tf_static is latched: its
publishers (robot_state_publisher: the camera mount) send it once, long before any episode, so
the recorder keeps the newest static transform of each child frame (tf2's rule) and writes them
all as one /tf_static message at the start of every bag; a bag alone knows the mount.

Services: ``recorder/start`` (StartEpisode), ``recorder/stop`` and ``recorder/discard``
(std_srvs/Trigger). A bag is written as ``NAME.bag.active`` and renamed when it is closed, so a
finished bag is never truncated; on shutdown or SIGINT an open episode is closed with
``interrupted: true``. ``NAME`` must be a plain file name (no path separators, not ``.``/``..``,
not absolute: refused with the reason); an existing bag is never overwritten: a taken name gets
the first free suffix (``NAME_1``), and the start response and the log say so.

With ``auto: true`` (human teleop sessions) the recorder drives the scenes itself: it resets
sim_node to viewpoint ``viewpoint`` of scene ``seed``, opens an episode, and after each stop or
discard moves on to the next viewpoint.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rosbag
import rospy
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger, TriggerResponse
from tf2_msgs.msg import TFMessage

from harvest_view_planning.msg import TargetVisibility, ViewAction
from harvest_view_planning.srv import ResetScene, StartEpisode, StartEpisodeResponse

from ..world.config import ConfigError, fields_of
from ..errors import HvpError
from ..common.recording import check_episode_name, free_bag_path, publish_bag
from ..world.viewpoints import split_of
from .bags import TOPICS, metadata_msg
from .params import private_params

RECORDED = [
    (TOPICS["rgb"], Image), (TOPICS["rgb_info"], CameraInfo), (TOPICS["depth"], Image),
    (TOPICS["depth_info"], CameraInfo), (TOPICS["action"], ViewAction), (TOPICS["joints"], JointState),
    (TOPICS["tf"], TFMessage), ("/tf_static", TFMessage), (TOPICS["visibility"], TargetVisibility),
]


@dataclass
class RecorderConfig:
    bag_dir: str = "demos/bags"
    auto: bool = False
    demonstrator: str = "teleop"
    seed: int = 0
    crop: str = "pepper"
    occlusion: str = "medium"
    viewpoint: int = 0
    density: int = 0

    def __post_init__(self):
        if not self.bag_dir:
            raise ConfigError("bag_dir must not be empty")


class RecorderNode:
    def __init__(self, config: RecorderConfig):
        self.config = config
        self.bag_dir = Path(config.bag_dir).expanduser()
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._bag: rosbag.Bag | None = None
        self._path: Path | None = None
        self._meta: dict = {}
        self._last_vis: TargetVisibility | None = None
        self._counts: dict[str, int] = {}
        self._static: dict[str, object] = {}  # child frame -> newest static TransformStamped
        self.note = ""  # what open_episode changed about the requested name
        # The actions are the demonstration's labels and come in bursts (a teleop key held, a
        # planner catching up): rospy drops the oldest silently when a queue is full, and with
        # 50 a 1 kHz burst lost 9 of 500 while the bag wrote images (fuzz.test). Unbounded, as
        # ik_node's; the other topics arrive at a steady camera or joint rate.
        self._subs = [rospy.Subscriber(topic, cls, self._make_cb(topic),
                                       queue_size=None if topic == TOPICS["action"] else 50)
                      for topic, cls in RECORDED]
        self.srv_start = rospy.Service("recorder/start", StartEpisode, self._on_start)
        self.srv_stop = rospy.Service("recorder/stop", Trigger, self._on_stop)
        self.srv_discard = rospy.Service("recorder/discard", Trigger, self._on_discard)
        rospy.on_shutdown(self.shutdown)

    # ------------------------------------------------------------------ recording
    def _make_cb(self, topic: str):
        def cb(msg):
            if topic == TOPICS["visibility"]:
                self._last_vis = msg
            with self._lock:
                if topic == "/tf_static":
                    self._static.update((t.child_frame_id, t) for t in msg.transforms)
                if self._bag is None:
                    return
                stamp = getattr(getattr(msg, "header", None), "stamp", None)
                if topic in ("/tf", "/tf_static") and msg.transforms:
                    stamp = msg.transforms[0].header.stamp
                if stamp is None or stamp.is_zero():
                    stamp = rospy.Time.now()
                try:
                    self._bag.write(topic, msg, stamp)
                    self._counts[topic] = self._counts.get(topic, 0) + 1
                except (ValueError, OSError, rosbag.ROSBagException) as err:
                    rospy.logwarn_throttle(5.0, f"recorder: could not write {topic}: {err}")
        return cb

    def open_episode(self, meta: dict, name: str = "") -> Path:
        with self._lock:
            if self._bag is not None:
                raise HvpError(f"an episode is already being recorded to {self._path}; stop or discard it first")
            name = check_episode_name(name or time.strftime("episode_%Y%m%d_%H%M%S")
                                      + f"_s{meta.get('seed', 0)}_v{meta.get('viewpoint', 0)}")
            path = free_bag_path(self.bag_dir, name)
            self.note = "" if path.name == f"{name}.bag" else f"{name}.bag exists: recording to {path.name} instead"
            self._path = path
            self._bag = rosbag.Bag(str(path) + ".active", "w", compression=rosbag.Compression.LZ4)
            self._meta = {**meta, "recorded_at": time.strftime("%Y-%m-%dT%H:%M:%S"), "final": False}
            self._counts = {}
            now = rospy.Time.now()
            self._bag.write(TOPICS["metadata"], metadata_msg(self._meta), now)
            if self._static:
                self._bag.write("/tf_static", TFMessage(transforms=list(self._static.values())), now)
            static = len(self._static)
        if self.note:
            rospy.logwarn("recorder: %s", self.note)
        if not static:
            rospy.logwarn("recorder: no /tf_static received yet: %s will hold the static transforms (the camera "
                          "mount) only if they arrive during the episode; is robot_state_publisher running?", path)
        rospy.loginfo("recorder: recording %s", path)
        return path

    def close_episode(self, keep: bool, interrupted: bool = False) -> tuple[Path | None, dict]:
        with self._lock:
            if self._bag is None:
                return None, {}
            vis = self._last_vis
            meta = {**self._meta, "final": True, "interrupted": interrupted,
                    "success": bool(vis is not None and vis.ideal_view and not interrupted),
                    "final_visible_fraction": float(vis.visible_fraction) if vis is not None else float("nan"),
                    "steps": self._counts.get(TOPICS["action"], 0), "messages": dict(self._counts)}
            self._bag.write(TOPICS["metadata"], metadata_msg(meta), rospy.Time.now())
            self._bag.close()
            active = Path(str(self._path) + ".active")
            path = self._path
            self._bag, self._path = None, None
        if keep:
            final = publish_bag(active, path)  # never replaces a file that appeared meanwhile
            if final != path:
                rospy.logwarn("recorder: %s appeared while recording; the episode is in %s", path, final)
            return final, meta
        active.unlink(missing_ok=True)
        return None, meta

    # ------------------------------------------------------------------ services
    def _on_start(self, req) -> StartEpisodeResponse:
        meta = {"seed": int(req.seed), "split": split_of(int(req.seed)), "crop": req.crop, "occlusion": req.occlusion,
                "viewpoint": int(req.viewpoint), "density": int(req.density),
                "demonstrator": req.demonstrator or self.config.demonstrator, "control_rate_hz": 10.0}
        try:
            path = self.open_episode(meta, req.name)
        except (HvpError, OSError, ValueError) as err:
            rospy.logwarn("recorder: start refused: %s", err)
            return StartEpisodeResponse(success=False, message=str(err))
        return StartEpisodeResponse(success=True, message=f"recording ({self.note})" if self.note else "recording",
                                    bag_path=str(path))

    def _on_stop(self, _req) -> TriggerResponse:
        path, meta = self.close_episode(keep=True)
        if path is None:
            return TriggerResponse(success=False, message="no episode is being recorded")
        rospy.loginfo("recorder: wrote %s (success %s, %d actions)", path, meta["success"], meta["steps"])
        self._auto_next()
        return TriggerResponse(success=True, message=f"{path} success={meta['success']}")

    def _on_discard(self, _req) -> TriggerResponse:
        _, meta = self.close_episode(keep=False)
        if not meta:
            return TriggerResponse(success=False, message="no episode is being recorded")
        rospy.loginfo("recorder: discarded the episode")
        self._auto_next()
        return TriggerResponse(success=True, message="discarded")

    def _auto_next(self) -> None:
        if self.config.auto:
            self.config.viewpoint += 1
            threading.Thread(target=self.auto_start, daemon=True).start()

    def auto_start(self) -> None:
        """Reset sim_node to the configured scene and viewpoint and open an episode."""
        c = self.config
        try:
            rospy.wait_for_service("sim/reset", timeout=30.0)
            res = rospy.ServiceProxy("sim/reset", ResetScene)(seed=c.seed, crop=c.crop, occlusion=c.occlusion,
                                                             viewpoint=c.viewpoint, density=c.density)
        except (rospy.ROSException, rospy.ServiceException) as err:
            rospy.logerr("recorder: cannot reset the scene for the next episode: %s", err)
            return
        if not res.success:
            rospy.logwarn("recorder: no more viewpoints (%s); recording stopped", res.message)
            return
        rospy.sleep(0.3)  # let the new scene's first frames arrive
        self.open_episode({"seed": c.seed, "split": split_of(c.seed), "crop": c.crop, "occlusion": c.occlusion,
                           "viewpoint": c.viewpoint, "density": c.density, "demonstrator": c.demonstrator,
                           "control_rate_hz": 10.0})

    def shutdown(self) -> None:
        path, _ = self.close_episode(keep=True, interrupted=True)
        if path is not None:
            rospy.logwarn("recorder: shut down mid-episode; closed %s marked interrupted", path)


def main() -> None:
    rospy.init_node("recorder_node")
    params = private_params()
    try:
        config = RecorderConfig(**fields_of(RecorderConfig, params))
        node = RecorderNode(config)
    except (HvpError, OSError, TypeError) as err:
        rospy.logfatal("recorder_node: cannot start: %s", err)
        raise SystemExit(1)
    rospy.loginfo("recorder_node: bags go to %s%s", node.bag_dir, " (auto: scenes driven by the recorder)" if config.auto else "")
    if config.auto:
        threading.Thread(target=node.auto_start, daemon=True).start()
    rospy.spin()
