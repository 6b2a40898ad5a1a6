"""demo_node: the episode supervisor of launch/demo.launch.

For each episode of the plan (:class:`~harvest_view_planning.experiments.demo.DemoSpec`: the test scenes,
viewpoints and density of ``hvp evaluate``) it resets sim_node (``sim/reset``, viewpoint
wrapped), resets and starts planner_node (``planner/reset``, ``planner/start``; before the start
it sets ``view_planner/episode/crop`` and ``view_planner/episode/seed``, what the RVP-style
planner may know of the episode: the crop it looks for, a seed), and watches:
``view_planner/action`` (one trace row per command: tf ``base_frame -> camera_frame``,
``joint_states``, the newest ground truth), ``view_planner/ik_status`` (refused commands),
``view_planner/state`` (the planner's own stop, its compute time per step) and
``sim/target_visibility`` (the simulator's ground truth: *reached* is the first ideal view).
An episode ends when the planner stops, after ``max_steps`` commands or after
``episode_timeout_s`` of wall time, or as a *fault* when ik_node stops answering (a command
without its IkStatus ``ik_timeout_s`` of wall time after ik_node last answered in the episode, or
ik_node's publisher gone, or its IkStatus saying that no controller subscribes to its
trajectories or that the arm does not follow them, once an action was executed in the episode, or for ``ik_timeout_s`` on end before
that; or planner_node's own ``fault`` state): a faulted episode is written
with its ``fault`` in episodes.csv and counted in summary.json's ``faults``, not judged as the
planner's failure. Before each episode it waits for ik_node (a publisher on
``view_planner/ik_status``; ik.launch respawns it). A judged episode is judged twice, as ``hvp evaluate`` judges it: reached
(an ideal view within the budget) and stopped at ideal (the planner's own stop, in an ideal view,
the view after its last motion). With ``end_on_ideal`` (and always for the RVP-style planner,
whose one stop rule is its view budget) it ends at the first ideal view instead. Then it writes before/after pictures, and at the
end episodes.csv, summary.json and trajectories.png into ``out_dir``, logs a summary and shuts
down (it is ``required`` in demo.launch, so the whole launch ends with it).

For RViz it publishes ``demo/camera_path`` (Marker LINE_STRIP in ``base_frame``, this
episode's camera positions) and ``demo/status`` (a text Marker over the target).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rospy
import tf2_ros
from geometry_msgs.msg import Point
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import ColorRGBA
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from harvest_view_planning.msg import IkStatus, PlannerState, TargetVisibility, ViewAction
from harvest_view_planning.srv import ResetScene

from ..world.config import ConfigError, SimConfig, fields_of
from ..experiments.demo import (DemoSpec, EpisodeTrace, before_after_picture, clear_demo_results, target_circle,
                                trajectory_plot)
from ..episodes.episode import EpisodeRules
from ..errors import HvpError
from ..experiments.evaluate import episode_row, summarise, write_results
from ..common.images import write_png
from ..common.liveness import AnswerWatch
from ..arm.robot import BASE_FRAME, CAMERA_FRAME
from . import conversions as conv

#: What demo_node publishes for RViz (both visualization_msgs/Marker).
PATH_TOPIC = "demo/camera_path"
STATUS_TOPIC = "demo/status"


@dataclass
class DemoNodeConfig:
    out_dir: str = ""
    checkpoint: str = ""  # only reported in summary.json; planner_node loads it
    base_frame: str = BASE_FRAME
    camera_frame: str = CAMERA_FRAME
    target_frame: str = "target_fruit"
    settle_s: float = 0.3  # simulated seconds after a reset (fresh frames, tf) and after the last command
    episode_timeout_s: float = 180.0  # wall clock, per episode
    startup_timeout_s: float = 120.0  # wall clock, for sim_node's and planner_node's services
    end_when_done: bool = True  # demo.launch marks this node required: the launch ends with it
    end_on_ideal: bool = False  # end at the first ideal view (only the reached figure), not at the planner's stop
    ik_timeout_s: float = 1.0  # wall seconds a command may wait for its IkStatus before the episode is a fault (0 = not watched)

    def __post_init__(self):
        if not self.out_dir:
            raise ConfigError("out_dir must be set (an absolute folder for the pictures, episodes.csv, summary.json)")
        if not Path(self.out_dir).is_absolute():
            raise ConfigError(f"out_dir must be an absolute path (nodes run in ~/.ros), got {self.out_dir!r}")
        if self.settle_s < 0 or self.episode_timeout_s <= 0 or self.startup_timeout_s <= 0 or self.ik_timeout_s < 0:
            raise ConfigError("settle_s and ik_timeout_s must be >= 0 and the other timeouts > 0")


class DemoNode:
    def __init__(self, config: DemoNodeConfig, spec: DemoSpec, density: int, tf_buffer: tf2_ros.Buffer):
        self.config = config
        self.spec = spec
        self.density = density
        self.tf_buffer = tf_buffer
        self.out = Path(config.out_dir)
        self._lock = threading.Lock()
        self._vis: TargetVisibility | None = None
        self._image: Image | None = None
        self._info: CameraInfo | None = None
        self._target_radius_m = 0.04
        self._joints: np.ndarray | None = None
        self._state: PlannerState | None = None
        self._trace: EpisodeTrace | None = None  # the open episode, None between episodes
        self._t_start: rospy.Time | None = None  # planner/start of the open episode
        self._t0: float | None = None  # stamp of its first command
        self._action_stamps: list[float] = []
        self._step_row: dict[int, int] = {}
        self._ended = ""
        self._last_compute_step = -1
        # the episode's rules, as the in-process runner applies them (episode.EpisodeRules): the
        # RVP-style planner's one stop rule is its view budget, so its episodes end at the first ideal view
        self.rules = EpisodeRules(spec.max_steps, run_on=not config.end_on_ideal and spec.planner != "rvp")
        self._run_on = self.rules.run_on
        self.watch = AnswerWatch(config.ik_timeout_s)
        self._source = ""  # the planner's ViewAction.source in this episode
        self.pub_path = rospy.Publisher(PATH_TOPIC, Marker, queue_size=2, latch=True)
        self.pub_status = rospy.Publisher(STATUS_TOPIC, Marker, queue_size=2, latch=True)
        rospy.Subscriber("sim/target_visibility", TargetVisibility, self._on_vis, queue_size=5)
        rospy.Subscriber("camera/color/image_raw", Image, self._on_image, queue_size=1, buff_size=2 ** 24)
        rospy.Subscriber("joint_states", JointState, self._on_joints, queue_size=5)
        rospy.Subscriber("camera/color/camera_info", CameraInfo, self._on_info, queue_size=1)
        rospy.Subscriber("sim/target_marker", Marker, self._on_target_marker, queue_size=1)
        rospy.Subscriber("view_planner/state", PlannerState, self._on_state, queue_size=10)
        rospy.Subscriber("view_planner/action", ViewAction, self._on_action, queue_size=10)
        self.sub_ik = rospy.Subscriber("view_planner/ik_status", IkStatus, self._on_ik, queue_size=100)

    # ------------------------------------------------------------------ inputs
    def _on_image(self, msg: Image) -> None:
        self._image = msg

    def _on_info(self, msg: CameraInfo) -> None:
        self._info = msg

    def _on_target_marker(self, msg: Marker) -> None:
        self._target_radius_m = max(msg.scale.x / 2 - 0.005, 0.005)  # sim_node pads the diameter by 1 cm

    def _target_circle(self):
        """(u, v, r) pixels of the target in the newest colour image, from tf and camera_info."""
        if self._info is None:
            return None
        try:
            tf = self.tf_buffer.lookup_transform(self.config.camera_frame, self.config.target_frame, rospy.Time(0))
        except conv.TF_ERRORS:
            return None
        t = tf.transform.translation
        return target_circle(np.array(self._info.K).reshape(3, 3), np.array([t.x, t.y, t.z]), self._target_radius_m)

    def _on_joints(self, msg: JointState) -> None:
        q = conv.arm_joints(msg)
        if q is not None:
            self._joints = q

    def _camera_pose(self) -> np.ndarray | None:
        try:
            tf = self.tf_buffer.lookup_transform(self.config.base_frame, self.config.camera_frame, rospy.Time(0))
        except conv.TF_ERRORS:
            return None
        return conv.msg_to_transform(tf.transform)

    def _add_row(self, time_s: float) -> None:
        """Append the current view to the open trace (caller holds the lock)."""
        pose, vis = self._camera_pose(), self._vis
        if pose is None or self._joints is None or vis is None:
            return
        self._trace.add(time_s, pose, self._joints, vis.visible_fraction, vis.ideal_view)
        self._publish_path()

    def _on_action(self, msg: ViewAction) -> None:
        with self._lock:
            tr = self._trace
            # Commands keep counting until the episode is closed: the planner's last one may arrive
            # after its "done"/"aborted" state (another topic); those after an ideal view are trimmed.
            if tr is None or self._t_start is None or msg.header.stamp < self._t_start:
                return
            t = msg.header.stamp.to_sec()
            if self._t0 is None:
                self._t0 = t
            self._source = msg.source
            self.watch.sent(msg.step, time.monotonic())
            self._action_stamps.append(t)
            self._step_row[int(msg.step)] = len(tr.time_s)
            self._add_row(t - self._t0)  # the view this command was chosen from
            if self.rules.budget_used(len(self._action_stamps)) and not self._ended:
                self._ended = f"step budget of {self.spec.max_steps} used up"

    def _on_ik(self, msg: IkStatus) -> None:
        with self._lock:
            tr = self._trace
            if tr is None or self._t0 is None:
                return
            if msg.source == self._source:
                self.watch.answered(msg.step, time.monotonic(), None if msg.success else msg.reason)
            if msg.success:
                return
            tr.add_ik_failure(msg.reason)
            row = self._step_row.get(int(msg.step))
            if row is not None:
                tr.action_ok[row] = False

    def _on_vis(self, msg: TargetVisibility) -> None:
        with self._lock:
            self._vis = msg
            tr = self._trace
            if tr is None or self._t0 is None or not msg.ideal_view or tr.success:
                return
            t = msg.header.stamp.to_sec()
            if t < self._t0 or msg.scene_seed != tr.seed:
                return
            steps = sum(1 for s in self._action_stamps if s < t - 1e-6)
            tr.mark_ideal(t - self._t0, steps)
            if self.rules.ends_at_ideal(True):
                self._ended = self._ended or "ideal view"

    def _on_state(self, msg: PlannerState) -> None:
        with self._lock:
            self._state = msg
            if self._trace is None or self._t_start is None or msg.header.stamp < self._t_start:
                return
            if msg.state == "running" and msg.step > 0 and msg.step != self._last_compute_step:
                self._trace.compute_s.append(msg.step_compute_s)
                self._last_compute_step = msg.step
            elif msg.state in ("done", "aborted", "fault") and not self._ended:
                self._ended = f"planner {msg.state}: {msg.message}"
                if msg.state == "fault":
                    self._trace.fault = msg.message
                if msg.state == "done" and self._t0 is not None:
                    self._trace.stopped, self._trace.stop_step = True, int(msg.step)
                    self._trace.time_to_stop_s = msg.header.stamp.to_sec() - self._t0

    # ------------------------------------------------------------------ RViz
    def _publish_path(self) -> None:
        m = Marker()
        m.header = conv.header(rospy.Time(0), self.config.base_frame)
        m.ns, m.id, m.type, m.action = "camera_path", 0, Marker.LINE_STRIP, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = 0.004
        m.color = ColorRGBA(0.1, 0.5, 1.0, 1.0)
        m.points = [Point(*(float(v) for v in t[:3, 3])) for t in self._trace.camera_pose]
        if len(m.points) == 1:
            m.points.append(m.points[0])
        self.pub_path.publish(m)

    def _publish_status(self, text: str, ideal: bool = False) -> None:
        m = Marker()
        m.header = conv.header(rospy.Time(0), self.config.target_frame)
        m.ns, m.id, m.type, m.action = "status", 0, Marker.TEXT_VIEW_FACING, Marker.ADD
        m.pose.orientation.w = 1.0
        m.pose.position.z = 0.12
        m.scale.z = 0.03
        m.color = ColorRGBA(0.2, 1.0, 0.2, 1.0) if ideal else ColorRGBA(1.0, 1.0, 1.0, 1.0)
        m.text = text
        self.pub_status.publish(m)

    # ------------------------------------------------------------------ episodes
    def wait_for_graph(self) -> None:
        for name in ("sim/reset", "planner/start", "planner/stop", "planner/reset"):
            rospy.loginfo("demo: waiting for %s", name)
            rospy.wait_for_service(name, timeout=self.config.startup_timeout_s)
        self.srv_reset = rospy.ServiceProxy("sim/reset", ResetScene)
        self.srv_start = rospy.ServiceProxy("planner/start", Trigger)
        self.srv_stop = rospy.ServiceProxy("planner/stop", Trigger)
        self.srv_planner_reset = rospy.ServiceProxy("planner/reset", Trigger)

    def _wait_for_ik_node(self) -> None:
        """ik_node is up (a publisher on view_planner/ik_status): after a kill it respawns."""
        if self.config.ik_timeout_s == 0 or self.sub_ik.get_num_connections() > 0:
            return
        rospy.loginfo("demo: waiting for ik_node (nothing publishes view_planner/ik_status)")
        w_end = time.monotonic() + self.config.startup_timeout_s
        while self.sub_ik.get_num_connections() == 0:
            if rospy.is_shutdown() or time.monotonic() > w_end:
                raise HvpError(f"ik_node is not running: nothing published view_planner/ik_status for "
                               f"{self.config.startup_timeout_s:.0f} s")
            time.sleep(0.05)

    def _check_ik_node(self, trace: EpisodeTrace) -> None:
        """End the open episode as a fault when ik_node stopped answering (caller holds the lock)."""
        self.watch.peers(self.sub_ik.get_num_connections())
        why = self.watch.fault(time.monotonic())
        if why and not self._ended:
            trace.fault = why
            self._ended = f"fault: {why}"
            rospy.logerr("demo: %s; the episode ends as a fault (not judged as the planner's)", why)

    def _wait_sim(self, cond, sim_s: float, wall_s: float) -> bool:
        """Poll ``cond()`` until it holds; False after ``sim_s`` simulated or ``wall_s`` wall seconds."""
        t_end, w_end = rospy.Time.now() + rospy.Duration.from_sec(sim_s), time.monotonic() + wall_s
        while not rospy.is_shutdown():
            if cond():
                return True
            if rospy.Time.now() > t_end or time.monotonic() > w_end:
                return False
            time.sleep(0.01)
        return False

    def _fresh_frame(self, after: rospy.Time, seed: int) -> bool:
        vis, img = self._vis, self._image
        return (vis is not None and img is not None and vis.scene_seed == seed and vis.header.stamp >= after
                and img.header.stamp >= after and self._camera_pose() is not None)

    def run_episode(self, i: int) -> tuple[EpisodeTrace, tuple, tuple]:
        """Returns the trace and (image, target circle) before and after."""
        seed, scene_cfg, vp = self.spec.episode_plan(i)
        n = self.spec.episodes
        self.srv_planner_reset()
        res = self.srv_reset(seed=seed, crop=scene_cfg.crop, occlusion=scene_cfg.occlusion, viewpoint=vp,
                             density=self.density, wrap_viewpoint=True)
        if not res.success:
            raise HvpError(f"sim/reset refused scene {seed}: {res.message}")
        settled = rospy.Time.now() + rospy.Duration.from_sec(self.config.settle_s)
        if not self._wait_sim(lambda: self._fresh_frame(settled, seed), self.config.settle_s + 5.0, 60.0):
            raise HvpError(f"no camera frame or tf from sim_node within 60 s after resetting scene {seed}")
        before = (conv.msg_to_rgb(self._image), self._target_circle())
        trace = EpisodeTrace(seed=seed, crop=scene_cfg.crop, occlusion=scene_cfg.occlusion, viewpoint=res.viewpoint,
                             planner=self._state.planner if self._state else self.spec.planner, density=self.density,
                             max_steps=self.spec.max_steps, initial_visible_fraction=float(res.visible_fraction),
                             run_on=self._run_on)
        rospy.loginfo("demo: episode %d/%d: %s scene %d (%s occlusion), viewpoint %d of %d, visible %.2f", i + 1, n,
                      scene_cfg.crop, seed, scene_cfg.occlusion, res.viewpoint, res.n_viewpoints, res.visible_fraction)
        self._publish_status(f"episode {i + 1}/{n}: scene {seed}, visible {res.visible_fraction:.2f}")
        self._wait_for_ik_node()
        with self._lock:
            self._trace, self._t0, self._ended = trace, None, ""
            self._action_stamps, self._step_row, self._last_compute_step = [], {}, -1
            self.watch.start()
            self._t_start = rospy.Time.now()
            self._publish_path_clear()
        # What a planner may know of the episode (rvp: the crop's colour and size; a seed).
        rospy.set_param("view_planner/episode/crop", scene_cfg.crop)
        rospy.set_param("view_planner/episode/seed", int(seed))
        r = self.srv_start()
        if not r.success:
            raise HvpError(f"planner/start: {r.message}")
        w_end = time.monotonic() + self.config.episode_timeout_s
        last_report = 0
        while not rospy.is_shutdown() and not self._ended:
            if time.monotonic() > w_end:
                self._ended = f"timeout: {self.config.episode_timeout_s:.0f} s of wall time"
                break
            with self._lock:
                self._check_ik_node(trace)
            k = len(self._action_stamps)
            if k >= last_report + 10:
                last_report = k
                vf = self._vis.visible_fraction if self._vis else float("nan")
                rospy.loginfo("demo:   step %d, visible %.2f", k, vf)
                self._publish_status(f"episode {i + 1}/{n}: step {k}, visible {vf:.2f}")
            time.sleep(0.02)
        self.srv_stop()
        # The last command's motion finishes; its view closes the episode (an ideal view now
        # counts, as the runner's closing observation does).
        with self._lock:
            ended = self._ended
        self._wait_sim(lambda: trace.success, self.config.settle_s, 10.0)
        self._wait_sim(lambda: False, 0.15, 2.0)  # a frame after the motion, for the closing row and picture
        with self._lock:
            trace.stop_reason = ended
            t_close = (rospy.Time.now().to_sec() - self._t0) if self._t0 is not None else 0.0
            if trace.success and self.rules.ends_at_ideal(True):  # rows from the ideal view on are not part of it
                keep = self.rules.kept_rows(len(trace.time_s), trace.success_step)
                for name in ("time_s", "camera_pose", "joints", "action_ok", "visible_fraction", "ideal_view"):
                    del getattr(trace, name)[keep:]
                t_close = trace.time_to_ideal_s
            self._add_row(t_close)
            if not trace.time_s:
                raise HvpError(f"episode on scene {seed} recorded nothing: no tf, joint_states or visibility")
            self._trace = None
        try:
            tf = self.tf_buffer.lookup_transform(self.config.base_frame, self.config.target_frame, rospy.Time(0))
            trace.target_position = conv.msg_to_transform(tf.transform)[:3, 3]
        except conv.TF_ERRORS:
            pass
        after = (conv.msg_to_rgb(self._image), self._target_circle())
        return trace, before, after

    def _publish_path_clear(self) -> None:
        m = Marker()
        m.header = conv.header(rospy.Time(0), self.config.base_frame)
        m.ns, m.id, m.action = "camera_path", 0, Marker.DELETE
        self.pub_path.publish(m)

    def run(self) -> dict:
        t0 = time.perf_counter()
        self.out.mkdir(parents=True, exist_ok=True)
        clear_demo_results(self.out)  # never leave a previous run's results to be read as this one's
        self.wait_for_graph()
        traces, rows = [], []
        for i in range(self.spec.episodes):
            if rospy.is_shutdown():
                break
            trace, before, after = self.run_episode(i)
            row = episode_row(trace.to_episode())
            picture = write_png(self.out / f"episode_{i:02d}_scene_{row['seed']}.png",
                                before_after_picture(before[0], after[0], row, target_before=before[1],
                                                     target_after=after[1]))
            traces.append(trace)
            rows.append(row)
            verdict = f"IDEAL VIEW after {row['time_s']:.1f} s" if row["success"] else f"no ideal view ({trace.stop_reason})"
            if trace.fault:
                verdict = f"FAULT, not judged: {trace.fault}"
            elif self._run_on:
                verdict += (f"; stopped at an ideal view after {row['time_to_stop_s']:.1f} s" if row["stopped_at_ideal"]
                            else "; stopped in a view that is not ideal" if row["stopped"] else "; never stopped itself")
            rospy.loginfo("demo: episode %d/%d scene %d: %s, %d steps, visible %.2f -> %.2f, path %.3f m, "
                          "IK failures %d -> %s", i + 1, self.spec.episodes, row["seed"], verdict, row["steps"],
                          row["initial_visible_fraction"], row["final_visible_fraction"], row["path_length_m"],
                          row["ik_failures"], picture)
            self._publish_status(f"episode {i + 1}: {verdict}", ideal=row["success"])
        if not rows:
            raise HvpError("shut down before the first episode ended")
        plot = trajectory_plot(traces, self.out / "trajectories.png")
        # The camera's path per step and the fruit, in base_link: what hvp evaluate writes in-process.
        np.savez_compressed(self.out / "trajectories.npz", **{
            key: value for t in traces if t.camera_pose for key, value in (
                (f"camera_{t.seed}", np.array([p[:3, 3] for p in t.camera_pose], np.float32)),
                *(((f"target_{t.seed}", np.asarray(t.target_position, float)),) if t.target_position is not None else ()))})
        summary = {"planner": rows[0]["planner"], "checkpoint": self.config.checkpoint or None,
                   "density": self.density, "run_on": self._run_on, **summarise(rows), "wall_time_s": round(time.perf_counter() - t0, 1),
                   "ros": True, "out": str(self.out),
                   "plan": {"split": self.spec.split, "seed": self.spec.seed, "first_episode": self.spec.first_episode,
                            "crop": self.spec.crop,
                            "occlusion": self.spec.occlusion, "max_steps": self.spec.max_steps},
                   "stop_reasons": [t.stop_reason for t in traces]}
        csv_path, json_path = write_results(self.out, rows, summary)
        rospy.loginfo("demo: %d/%d episodes reached the ideal view (%.0f %%), mean time %.2f s sim, %.1f steps; "
                      "%s%s; wrote %s, %s, %s and the before/after pictures in %s", summary["successes"],
                      summary["episodes"], 100 * summary["success_rate"], summary["mean_time_s"], summary["mean_steps"],
                      (f"{summary['stopped_at_ideal']}/{summary['episodes']} stopped at an ideal view on their own"
                       if self._run_on else "stopped at ideal not judged (episodes end at the first ideal view)"),
                      (f"; {summary['faults']} more cut short by a fault of the graph (not judged)"
                       if summary["faults"] else ""), csv_path.name, json_path.name, plot.name, self.out)
        return summary


def main() -> None:
    from .params import private_params
    rospy.init_node("demo_node")
    params = private_params()
    try:
        config = DemoNodeConfig(**fields_of(DemoNodeConfig, params))
        spec = DemoSpec(**fields_of(DemoSpec, params))
    except (HvpError, TypeError) as err:
        rospy.logfatal("demo_node: cannot start: %s", err)
        raise SystemExit(1)
    density = spec.density or SimConfig().viewpoints.test_density
    buffer = tf2_ros.Buffer()
    tf2_ros.TransformListener(buffer)
    node = DemoNode(config, spec, density, buffer)
    try:
        node.run()
    except (HvpError, rospy.ROSException, rospy.ServiceException) as err:
        if rospy.is_shutdown():
            return
        rospy.logfatal("demo_node: %s", err)
        raise SystemExit(1)
    if not config.end_when_done:
        # The graph stays up, and so does this node: leaving at once could drop the closing
        # summary line still queued for /rosout (rqt_console, a rostest reading the log).
        rospy.loginfo("demo: finished; the graph stays up (end_when_done false): Ctrl-C ends it")
        rospy.spin()
        return
    rospy.loginfo("demo: finished; roslaunch now stops the other nodes (its red 'REQUIRED process [demo_node] "
                  "has died ... finished cleanly' below is the normal end)")
    rospy.signal_shutdown("demo finished")
