#!/usr/bin/env python3
"""rostest fuzz tier (issue 13): every node of one live graph gets its bad inputs back to back.

After each input: no node died (each still answers on its XML-RPC API with the pid it started
with, so a respawned ik_node does not pass for a survivor), the camera stayed within the speed
limits (FK of every /joint_states in sim time, as ik_node_test does), the node said what it did,
and the reason was logged once (exactly one full /rosout line; repeats only as counts). At the
end the bag opened before the fuzz closes and reads back with every action sent meanwhile, and
the table of inputs is printed (and written to ROS_LOG_DIR/fuzz_table.md). Rows are collected
and the test fails at the end if any input was not handled, so the table is always complete.
"""
import hashlib
import json
import os
import re
import time
import unittest
import uuid
import xmlrpc.client
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rosbag
import rosgraph
import rospy
import rostest
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from harvest_view_planning.common.geometry import rotation_angle
from harvest_view_planning.arm.kinematics import Kinematics
from harvest_view_planning.arm.motion import MotionLimits, QueueConfig
from harvest_view_planning.msg import IkStatus, PlannerState, TargetVisibility, ViewAction
from harvest_view_planning.arm.robot import ARM_JOINTS, CAMERA_FRAME, default_robot
from harvest_view_planning.ros import conversions as conv
from harvest_view_planning.srv import ResetScene, StartEpisode
from waiting import wait_until

TIMEOUT_S = 60.0  # guards every wait against a hang; nothing is timed
LIMITS = MotionLimits()
JOINT_LIMITS = default_robot().velocity_limits()
NODES = ("/sim_node", "/robot_state_publisher", "/ik_node", "/planner_node", "/recorder_node")
REPEATS = 3  # copies of each bad message: the first is logged, the rest only counted
W, H = 320, 240  # the launch's camera size
SCENE = dict(seed=1000003, crop="pepper", occlusion="medium", viewpoint=0, density=0)  # fuzz.test's scene
EPISODE = dict(SCENE, demonstrator="fuzz")


def until(cond, what, timeout_s=TIMEOUT_S):
    """:func:`waiting.wait_until` with this test's default timeout, ``what`` first."""
    wait_until(cond, timeout_s, what)


@dataclass
class Row:
    input: str
    node: str
    does: str = ""
    handled: bool = False
    log: tuple = ()  # (node, substrings a line must hold): the reason, expected in exactly one full line
    problem: str = ""


class FuzzTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("fuzz_test")
        cls.kin = Kinematics()
        cls.log = []  # (node name, text) of every /rosout line
        rospy.Subscriber("/rosout", Log, lambda m: cls.log.append((m.name, m.msg)), queue_size=None)
        cls.joint_log = []  # (stamp s, joints (6,), velocities (6,))
        rospy.Subscriber("joint_states", JointState, cls._on_joints, queue_size=None)
        cls.statuses = []
        rospy.Subscriber("view_planner/ik_status", IkStatus, cls.statuses.append, queue_size=None)
        cls.actions = []  # every ViewAction on the topic (the planner's too)
        rospy.Subscriber("view_planner/action", ViewAction, cls.actions.append, queue_size=None)
        cls.states = []
        rospy.Subscriber("view_planner/state", PlannerState, cls.states.append, queue_size=None)
        cls.vis = []
        rospy.Subscriber("sim/target_visibility", TargetVisibility, cls.vis.append, queue_size=None)
        # (sim time received s, header stamp s, [(time_from_start, joints)]) of every trajectory to
        # sim_node: says why, if too fast (and goes to fuzz_debug.json when a row fails)
        cls.trajs = []
        rospy.Subscriber("arm_controller/command", JointTrajectory,
                         lambda m: cls.trajs.append((rospy.Time.now().to_sec(), m.header.stamp.to_sec(),
                                                     [(p.time_from_start.to_sec(), list(p.positions)) for p in m.points])),
                         queue_size=None)
        # A burst must reach its subscribers whole: the publisher's own queue must not drop it.
        cls.pub_action = rospy.Publisher("view_planner/action", ViewAction, queue_size=5000)
        cls.pub_traj = rospy.Publisher("arm_controller/command", JointTrajectory, queue_size=50)
        cls.pub_rgb = rospy.Publisher("camera/color/image_raw", Image, queue_size=50)
        cls.pub_depth = rospy.Publisher("camera/aligned_depth_to_color/image_raw", Image, queue_size=50)
        for name in ("sim/reset", "ik_node/solve", "planner/start", "recorder/start"):
            rospy.wait_for_service(name, timeout=150.0)  # planner_node loads torch and the policy first
        cls.reset = rospy.ServiceProxy("sim/reset", ResetScene)
        cls.planner_start = rospy.ServiceProxy("planner/start", Trigger)
        cls.planner_stop = rospy.ServiceProxy("planner/stop", Trigger)
        cls.rec_start = rospy.ServiceProxy("recorder/start", StartEpisode)
        cls.rec_stop = rospy.ServiceProxy("recorder/stop", Trigger)
        cls.bag_dir = Path(rospy.get_param("~bag_dir"))
        cls.sent = {}  # ViewActions this test published, per source
        cls.token = uuid.uuid4().hex[:8]  # names of this run only, should bag_dir outlive it
        # ik_node and recorder_node on the action topic, sim_node on trajectories, planner and recorder on images
        until(lambda: cls.pub_action.get_num_connections() >= 2, "ik_node and recorder_node on view_planner/action")
        until(lambda: cls.pub_traj.get_num_connections() >= 1, "sim_node on arm_controller/command")
        until(lambda: cls.pub_rgb.get_num_connections() >= 2 and cls.pub_depth.get_num_connections() >= 2,
              "planner_node and recorder_node on the image topics")
        until(lambda: cls.vis and cls.joint_log, "sim_node's first frame and joint_states")
        until(lambda: rospy.Time.now().to_sec() > 3.5, "3.5 s of sim time (a 3 s old stamp must be valid)")
        cls.pids = {n: cls.pid(n) for n in NODES}

    # ------------------------------------------------------------------ helpers
    @classmethod
    def _on_joints(cls, msg):
        idx = [msg.name.index(n) for n in ARM_JOINTS]
        cls.joint_log.append((msg.header.stamp.to_sec(), np.array([msg.position[i] for i in idx]),
                              np.array([msg.velocity[i] for i in idx])))

    @staticmethod
    def pid(node):
        """The node's pid through its own XML-RPC API (raises when it does not answer)."""
        uri = rosgraph.Master(rospy.get_name()).lookupNode(node)
        code, msg, pid = xmlrpc.client.ServerProxy(uri).getPid(rospy.get_name())
        if code != 1:
            raise AssertionError(f"{node} getPid: {msg}")
        return pid

    def lines(self, node, words):
        return [t for n, t in self.log if n == node and all(w in t for w in words)]

    def full_lines(self, node, words):
        return [t for t in self.lines(node, words) if "repeated" not in t]

    def expect_logged(self, row, node, *words):
        """The reason is on /rosout from ``node``; no second full line so far (re-checked at the end)."""
        row.log = (node, words)
        until(lambda: self.lines(node, words), f"{node} to log {words}")
        full = self.full_lines(node, words)
        self.assertEqual(len(full), 1, f"logged {len(full)} times: {full[:3]}")

    def wait_still(self, after_s):
        """Wait until joint_states stamped after ``after_s`` show the arm at rest twice in a row."""
        def still():
            log = [e for e in self.joint_log if e[0] > after_s]
            return len(log) >= 2 and not np.any(log[-1][2]) and not np.any(log[-2][2])
        until(still, "the arm to come to rest")
        return self.joint_log[-1][0]

    def settled_after(self, statuses):
        """At rest in joint_states stamped after the planned end of any motion these verdicts started."""
        lead = QueueConfig().start_lead_s
        ends = [s.header.stamp.to_sec() + lead + s.trajectory_duration_s + 0.02 for s in statuses]
        return self.wait_still(max([rospy.Time.now().to_sec() - 0.1] + ends))

    def rest_joints(self):
        self.wait_still(rospy.Time.now().to_sec() - 0.1)
        return self.joint_log[-1][1].copy()

    def assert_held(self, q0, after_s):
        self.wait_still(after_s)
        np.testing.assert_allclose(self.joint_log[-1][1], q0, atol=1e-9, err_msg="the arm moved")

    def peak(self, t_from, t_to=float("inf")):
        """Peak camera speed (m/s, rad/s) and joint speeds between joint_states stamped in [t_from, t_to]."""
        log = [e for e in list(self.joint_log) if t_from <= e[0] <= t_to]
        v = w = 0.0
        qd = np.zeros(6)
        self.peak_at = None  # (ta, tb) of the fastest linear step
        poses = [(t, self.kin.fk(q), q) for t, q, _ in log]
        for (ta, a, qa), (tb, b, qb) in zip(poses[:-1], poses[1:]):
            h = tb - ta
            self.assertGreater(h, 0.0, "joint_states stamps not increasing")
            if np.linalg.norm(b[:3, 3] - a[:3, 3]) / h > v:
                v, self.peak_at = np.linalg.norm(b[:3, 3] - a[:3, 3]) / h, (ta, tb)
            w = max(w, rotation_angle(a[:3, :3].T @ b[:3, :3]) / h)
            qd = np.maximum(qd, np.abs(qb - qa) / h)
        return v, w, qd

    def where(self):
        """Where the fastest step was and the trajectories sim_node got just before it, with how
        long after its stamp this test received each (sim_node follows a trajectory that arrives
        later than its first point from where the arm is, compressed into the time left)."""
        if self.peak_at is None:
            return ""
        ta, tb = self.peak_at
        near = [f"stamped {st:.3f} s, received here {rx - st:.3f} s later" for rx, st, _ in self.trajs if ta - 0.1 <= rx <= tb]
        return (f" between joint_states {ta:.3f}-{tb:.3f} s; trajectories in the 0.1 s before "
                f"(ik_node's start_lead_s {QueueConfig().start_lead_s} s): {'; '.join(near[:4]) or 'none'}")

    def assert_within_limits(self, t_from, t_to=float("inf")):
        v, w, qd = self.peak(t_from, t_to)
        self.assertLessEqual(v, LIMITS.max_linear_speed_mps * 1.01, f"camera at {v:.4f} m/s{self.where()}")
        self.assertLessEqual(w, LIMITS.max_angular_speed_rad_s * 1.01, f"camera at {w:.4f} rad/s")
        self.assertTrue(np.all(qd <= JOINT_LIMITS), f"joints at {qd} rad/s")
        return v, w

    def send(self, twist, source, step=0, duration=0.1, frame=CAMERA_FRAME, stamp=None):
        msg = ViewAction()
        msg.header.stamp = rospy.Time.now() if stamp is None else stamp
        msg.header.frame_id = frame
        (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z,
         msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = (float(v) for v in twist)
        msg.duration, msg.step, msg.source = duration, step, source
        self.pub_action.publish(msg)
        self.sent[source] = self.sent.get(source, 0) + 1

    def of(self, source):
        return [s for s in self.statuses if s.source == source]

    # ------------------------------------------------------------------ ik_node
    def ik_refused(self, row, source, twist, word, **kw):
        """REPEATS copies of one bad ViewAction: each refused with ``word`` in its IkStatus, the arm
        holds, one log line."""
        q0 = self.rest_joints()
        for k in range(REPEATS):
            if "stamp_offset_s" in kw:  # relative to now at each send
                kw["stamp"] = rospy.Time.now() + rospy.Duration.from_sec(kw["stamp_offset_s"])
            self.send(twist, source, step=k, **{k2: v for k2, v in kw.items() if k2 != "stamp_offset_s"})
        until(lambda: len(self.of(source)) >= REPEATS, f"{REPEATS} IkStatus for {source}")
        verdicts = self.of(source)
        self.assertEqual(len(verdicts), REPEATS)
        for s in verdicts:
            self.assertFalse(s.success, f"accepted: {s.reason}")
            self.assertIn(word, s.reason)
        self.assert_held(q0, max(s.header.stamp.to_sec() for s in verdicts) + QueueConfig().start_lead_s + 0.02)
        self.expect_logged(row, "/ik_node", f"ViewAction from {source} refused", word)
        return f"refused, arm holds: {verdicts[0].reason}"

    def ik_burst(self, row):
        """500 fast twists at 1 kHz (wall clock): the camera stays within the limits, every action
        gets an IkStatus, the drops are counted in IkStatus.dropped and logged once."""
        source, n = "fuzz_burst", 500
        t0 = self.wait_still(rospy.Time.now().to_sec() - 0.1)
        dropped_before = max((s.dropped for s in self.statuses), default=0)
        start = time.perf_counter()
        for k in range(n):
            self.send([-0.3, -0.2, -1.0, -0.5, -1.0, -2.0], source, step=k)
            while time.perf_counter() < start + (k + 1) * 1e-3:  # pacing at 1 kHz, not a wait for a condition
                pass
        sent_hz = n / (time.perf_counter() - start)
        until(lambda: len(self.of(source)) >= n, f"{n} IkStatus for the burst")
        statuses = self.of(source)
        t1 = self.wait_still(max(s.header.stamp.to_sec() for s in statuses))
        v, w = self.assert_within_limits(t0, t1)
        self.assertEqual(sorted(s.step for s in statuses), list(range(n)), "an action without its IkStatus")
        ok = [s for s in statuses if s.success]
        dropped = [s for s in statuses if s.reason.startswith("motion queue full")]
        # A graph too loaded to keep the plan (a trajectory late past max_lag_s) drops the queue;
        # until the arm is measured at rest again, actions are refused rather than started from
        # joints the arm has left.
        settling = [s for s in statuses if s.reason.startswith("waiting for the arm to settle")]
        other = sorted({s.reason for s in statuses if not s.success} - {s.reason for s in dropped + settling})
        self.assertGreater(len(ok), 0, "nothing of the burst ran")
        self.assertEqual(len(ok) + len(dropped) + len(settling), n, f"other refusals: {other[:3]}")
        self.assertEqual(max(s.dropped for s in statuses) - dropped_before, len(dropped), "drops not counted")
        self.expect_logged(row, "/ik_node", f"ViewActions from {source} arrive faster")
        return (f"{sent_hz:.0f} Hz sent: {len(ok)} run back to back, {len(dropped)} dropped and counted "
                f"(IkStatus.dropped)" + (f", {len(settling)} refused while the arm settled" if settling else "")
                + f"; camera peak {v:.4f} m/s, {w:.4f} rad/s")

    # ------------------------------------------------------------------ sim_node
    def traj_msg(self, points, names=ARM_JOINTS):
        msg = JointTrajectory()
        msg.header.stamp = rospy.Time.now()
        msg.joint_names = list(names)
        msg.points = [JointTrajectoryPoint(positions=[float(v) for v in q], time_from_start=rospy.Duration.from_sec(t))
                      for t, q in points]
        return msg

    def sim_rejects(self, row, make, word):
        q0 = self.rest_joints()
        t_sent = rospy.Time.now().to_sec()
        for _ in range(REPEATS):
            self.pub_traj.publish(make(q0))
        self.expect_logged(row, "/sim_node", "trajectory rejected, arm stopped", word)
        self.assert_held(q0, t_sent + 0.1)
        return "rejected, arm stopped: " + self.full_lines("/sim_node", ["trajectory rejected", word])[0].split(": ", 2)[-1]

    def sim_follows(self, row):
        """A valid trajectory after the bad ones on the same connection: sim_node still follows."""
        q0 = self.rest_joints()
        goal = q0 + np.array([0, 0, 0, 0, 0, 0.02])
        self.pub_traj.publish(self.traj_msg([(1.0, goal)]))
        until(lambda: np.allclose(self.joint_log[-1][1], goal, atol=1e-6), "the arm at the goal")
        return "followed to the goal (0.02 rad on wrist 3 in 1 s)"

    def reset_refused(self, row, req, words):
        q0 = self.rest_joints()
        seed, crop = self.vis[-1].scene_seed, self.vis[-1].crop
        t_call = rospy.Time.now()
        res = self.reset(**{**SCENE, **req})
        self.assertFalse(res.success, res.message)
        for w in words:
            self.assertIn(w, res.message)
        # The scene was kept and the arm did not move: a frame and joint_states after the call.
        until(lambda: self.vis[-1].header.stamp > t_call, "a frame after the call")
        self.assertEqual((self.vis[-1].scene_seed, self.vis[-1].crop), (seed, crop), "the scene changed")
        self.assert_held(q0, t_call.to_sec() + 0.05)
        self.expect_logged(row, "/sim_node", "reset refused", *words)
        return f"refused, scene and arm kept: {res.message}"

    # ------------------------------------------------------------------ planner_node
    @staticmethod
    def frames(kind, stamp):
        rng = np.random.default_rng(0)
        rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        depth = np.full((H, W), 0.45, np.float32)
        a, b = conv.rgb_to_msg(rgb, stamp, CAMERA_FRAME), conv.depth_to_msg(depth, stamp, CAMERA_FRAME)
        if kind == "nonsense":
            a.encoding = "nonsense"
        elif kind == "depth_as_colour":
            a = conv.depth_to_msg(depth, stamp, CAMERA_FRAME)
        elif kind == "colour_as_depth":
            b = conv.rgb_to_msg(rgb, stamp, CAMERA_FRAME)
        elif kind == "truncated":
            a.data = a.data[:100]
        elif kind == "tiny":
            a = conv.rgb_to_msg(rgb[:3, :4], stamp, CAMERA_FRAME)
            b = conv.depth_to_msg(depth[:3, :4], stamp, CAMERA_FRAME)
        elif kind == "sizes_differ":
            b = conv.depth_to_msg(depth[::2, ::2], stamp, CAMERA_FRAME)
        elif kind == "nan":
            b = conv.depth_to_msg(np.full_like(depth, np.nan), stamp, CAMERA_FRAME)
        elif kind == "empty":
            a = Image(header=conv.header(stamp, CAMERA_FRAME), encoding="rgb8")
            b = Image(header=conv.header(stamp, CAMERA_FRAME), encoding="32FC1")
        elif kind == "grey":
            a = conv.rgb_to_msg(np.full_like(rgb, 127), stamp, CAMERA_FRAME)
        return a, b

    def planner_refuses(self, row, kind, *words):
        """REPEATS frames of ``kind``, stamped between sim_node's frames (0.05 s off, more than the
        planner's 0.02 s sync slop), so each pairs with its own partner and not a simulated one."""
        t_case = rospy.Time.now()
        base = self.vis[-1].header.stamp.to_sec() + 0.05
        for k in range(REPEATS):
            a, b = self.frames(kind, rospy.Time.from_sec(base + 0.1 * k))
            self.pub_rgb.publish(a)
            self.pub_depth.publish(b)
        self.expect_logged(row, "/planner_node", "image refused, arm holds", *words)
        until(lambda: self.states and self.states[-1].header.stamp > t_case, "a planner state after the frames")
        return "refused: " + self.full_lines("/planner_node", words)[0].split("arm holds: ", 1)[-1]

    def planner_start_twice(self, row):
        """planner/start during an episode is refused and the episode goes on; then it is stopped."""
        t0 = rospy.Time.now().to_sec()
        first = self.planner_start()
        self.assertTrue(first.success, first.message)
        n = len([a for a in self.actions if a.source == "act"])
        until(lambda: len([a for a in self.actions if a.source == "act"]) > n, "the episode's first action")
        step = [a for a in self.actions if a.source == "act"][-1].step
        res = self.planner_start()
        self.assertFalse(res.success, "a second start during the episode succeeded")
        self.assertIn("an episode is running", res.message)
        n = len([a for a in self.actions if a.source == "act"])
        until(lambda: len([a for a in self.actions if a.source == "act"]) > n, "the next action")
        self.assertGreater([a for a in self.actions if a.source == "act"][-1].step, step, "the episode restarted")
        self.planner_stop()
        until(lambda: self.states and self.states[-1].state in ("aborted", "done"), "the planner stopped")
        self.wait_still(rospy.Time.now().to_sec() - 0.1)
        self.assert_within_limits(t0)
        self.expect_logged(row, "/planner_node", "planner/start refused", "an episode is running")
        return f"refused: {res.message}; the episode went on and was stopped"

    # ------------------------------------------------------------------ recorder_node
    def recorder_busy(self, row):
        res = self.rec_start(name=f"second_{self.token}", **EPISODE)
        self.assertFalse(res.success, res.message)
        self.assertIn("already being recorded", res.message)
        self.expect_logged(row, "/recorder_node", "start refused", "already being recorded")
        return f"refused: {res.message.split(';')[0]}; the open bag goes on"

    def recorder_bag_reads_back(self, row, sent):
        res = self.rec_stop()
        self.assertTrue(res.success, res.message)
        path = Path(self.main_bag)
        self.assertTrue(path.is_file(), f"{path} missing")
        self.assertFalse(Path(str(path) + ".active").exists())
        with rosbag.Bag(str(path)) as bag:
            metas = [json.loads(m.data) for _, m, _ in bag.read_messages(topics=["/episode/metadata"])]
            actions = [m for _, m, _ in bag.read_messages(topics=["/view_planner/action"])]
            counts = {t: i.message_count for t, i in bag.get_type_and_topic_info().topics.items()}
        self.main_digest = hashlib.sha256(path.read_bytes()).hexdigest()  # the next rows check it is kept
        self.assertTrue(metas and metas[-1].get("final"), "no closing metadata")
        final = metas[-1]
        for topic, n in final["messages"].items():
            self.assertEqual(counts.get(topic), n, f"{topic}: the recorder took {n}, the bag holds {counts.get(topic)}")
        recorded = {}
        for a in actions:
            recorded[a.source] = recorded.get(a.source, 0) + 1
        missing = {s: (n, recorded.get(s, 0)) for s, n in sent.items() if recorded.get(s, 0) != n}
        self.assertEqual(missing, {}, "sent vs recorded ViewActions per source")
        return (f"closed and read back: {sum(counts.values())} messages, {len(actions)} ViewActions "
                f"(all {sum(sent.values())} the test sent), final metadata")

    def recorder_refuses_name(self, row, name, word):
        outside = [self.bag_dir.parent / "escape.bag", Path("/tmp/fuzz_abs.bag")]
        before = sorted(p.name for p in self.bag_dir.iterdir())
        res = self.rec_start(name=name, **EPISODE)
        self.assertFalse(res.success, res.message)
        self.assertIn(word, res.message)
        self.assertEqual(sorted(p.name for p in self.bag_dir.iterdir()), before, "a file appeared in bag_dir")
        for p in outside:
            self.assertFalse(p.exists() or Path(str(p) + ".active").exists(), p)
        self.expect_logged(row, "/recorder_node", "start refused", name)
        return f"refused: {res.message}"

    def recorder_existing_name(self, row):
        name = f"fuzz_{self.token}"
        res = self.rec_start(name=name, **EPISODE)
        self.assertTrue(res.success, res.message)
        self.assertEqual(res.bag_path, str(self.bag_dir / f"{name}_1.bag"))
        self.assertIn(f"{name}.bag exists", res.message)
        stop = self.rec_stop()
        self.assertTrue(stop.success, stop.message)
        self.assertEqual(hashlib.sha256(Path(self.main_bag).read_bytes()).hexdigest(), self.main_digest,
                         "the first bag changed")
        self.expect_logged(row, "/recorder_node", f"{name}.bag exists")
        return f"recorded to {Path(res.bag_path).name} instead, said so; the first bag untouched"

    # ------------------------------------------------------------------ the fuzz
    def test_fuzz(self):
        res = self.rec_start(name=f"fuzz_{self.token}", **EPISODE)  # open before the fuzz, closed after it
        self.assertTrue(res.success, res.message)
        self.main_bag = res.bag_path
        nan, inf = float("nan"), float("inf")
        ik = [  # (input, source, twist, word in the reason, send keywords)
            ("ViewAction NaN twist", "fuzz_nan", [nan, 0, 0, 0, 0, 0], "finite", {}),
            ("ViewAction inf twist", "fuzz_inf", [0, 0, 0, inf, 0, 0], "finite", {}),
            ("ViewAction 1e308 twist", "fuzz_huge", [0, 0, 1e308, 0, 0, 0], "implausibly fast", {}),
            ("ViewAction frame_id 'map'", "fuzz_frame", [0, 0, 0.05, 0, 0, 0], "unknown frame_id", {"frame": "map"}),
            ("ViewAction duration 0", "fuzz_dur0", [0, 0, 0.05, 0, 0, 0], "duration", {"duration": 0.0}),
            ("ViewAction duration -1 s", "fuzz_durneg", [0, 0, 0.05, 0, 0, 0], "duration", {"duration": -1.0}),
            ("ViewAction duration 1e6 s", "fuzz_durhuge", [0, 0, 0.05, 0, 0, 0], "duration", {"duration": 1e6}),
            ("ViewAction stamp 3 s old", "fuzz_stale", [0, 0, 0.05, 0, 0, 0], "stale", {"stamp_offset_s": -3.0}),
            ("ViewAction stamp 5 s ahead", "fuzz_future", [0, 0, 0.05, 0, 0, 0], "future", {"stamp_offset_s": 5.0}),
        ]
        cases = [(label, "ik_node", lambda row, s=s, t=t, w=w, kw=kw: self.ik_refused(row, s, t, w, **kw))
                 for label, s, t, w, kw in ik]
        cases.append(("ViewAction burst: 500 fast twists at 1 kHz", "ik_node", self.ik_burst))
        cases += [
            ("JointTrajectory NaN positions", "sim_node",
             lambda row: self.sim_rejects(row, lambda q: self.traj_msg([(0.5, [float("nan")] * 6)]), "NaN")),
            ("JointTrajectory wrong joint names", "sim_node",
             lambda row: self.sim_rejects(row, lambda q: self.traj_msg([(0.5, q + 0.1)], ["bogus"] + list(ARM_JOINTS[1:])),
                                          "unknown joint name")),
            ("JointTrajectory non-increasing times", "sim_node",
             lambda row: self.sim_rejects(row, lambda q: self.traj_msg([(0.5, q + 0.1), (0.2, q + 0.2)]), "increasing")),
            ("JointTrajectory valid, after the bad ones (control)", "sim_node", self.sim_follows),
            ("sim/reset crop 'durian'", "sim_node",
             lambda row: self.reset_refused(row, {"crop": "durian"}, ("unknown crop", "durian"))),
            ("sim/reset viewpoint -5", "sim_node",
             lambda row: self.reset_refused(row, {"viewpoint": -5}, ("-1 for the home pose", "got -5"))),
            ("sim/reset density 2000", "sim_node",
             lambda row: self.reset_refused(row, {"density": 2000}, ("got 2000", "max_density"))),
            ("Image encoding 'nonsense'", "planner_node",
             lambda row: self.planner_refuses(row, "nonsense", "Unrecognized image encoding")),
            ("Image 32FC1 on the colour topic", "planner_node",
             lambda row: self.planner_refuses(row, "depth_as_colour", "is not a color format")),
            ("Image rgb8 on the depth topic", "planner_node",
             lambda row: self.planner_refuses(row, "colour_as_depth", "is a color format but")),
            ("Image 320x240 with 100 bytes of data", "planner_node",
             lambda row: self.planner_refuses(row, "truncated", "buffer is too small")),
            ("Image 4x3", "planner_node", lambda row: self.planner_refuses(row, "tiny", "smaller than the 128x96")),
            ("Image colour 320x240, depth 160x120", "planner_node",
             lambda row: self.planner_refuses(row, "sizes_differ", "depth must be aligned to colour")),
            ("Image all-NaN depth", "planner_node",
             lambda row: self.planner_refuses(row, "nan", "only 0.0 % of the depth pixels")),
            ("Image 0x0", "planner_node", lambda row: self.planner_refuses(row, "empty", "empty image (colour 0x0")),
            ("Image uniform grey", "planner_node", lambda row: self.planner_refuses(row, "grey", "the colour image is uniform")),
            ("planner/start while running", "planner_node", self.planner_start_twice),
            ("recorder/start while recording", "recorder_node", self.recorder_busy),
        ]
        t_fuzz = self.joint_log[-1][0]
        rows = []
        for label, node, case in cases:
            rows.append(self.run_case(Row(label, node), case))
        # What went to the recorder while the bag was open: the test's actions and the planner's.
        sent = {**self.sent, "act": len([a for a in self.actions if a.source == "act"])}
        rows.append(self.run_case(Row("bag opened before the fuzz (stop, read back)", "recorder_node"),
                                  lambda row: self.recorder_bag_reads_back(row, sent)))
        rows.append(self.run_case(Row("recorder/start name '../escape'", "recorder_node"),
                                  lambda row: self.recorder_refuses_name(row, "../escape", "path separator")))
        rows.append(self.run_case(Row("recorder/start name '/tmp/fuzz_abs'", "recorder_node"),
                                  lambda row: self.recorder_refuses_name(row, "/tmp/fuzz_abs", "path separator")))
        rows.append(self.run_case(Row("recorder/start name that exists", "recorder_node"), self.recorder_existing_name))
        self.final_log_check(rows)
        v, w, qd = self.peak(t_fuzz)
        table = self.table(rows, f"camera peak over the whole fuzz: {v:.4f} m/s, {w:.4f} rad/s, "
                                 f"joints {float(np.max(qd)):.3f} rad/s (limits {LIMITS.max_linear_speed_mps} m/s, "
                                 f"{LIMITS.max_angular_speed_rad_s} rad/s)")
        print(table, flush=True)
        rospy.loginfo("fuzz table:\n%s", table)
        if os.environ.get("ROS_LOG_DIR"):
            Path(os.environ["ROS_LOG_DIR"], "fuzz_table.md").write_text(table + "\n")
            if not all(r.handled for r in rows):  # the raw timeline, to tell what made it fail
                Path(os.environ["ROS_LOG_DIR"], "fuzz_debug.json").write_text(json.dumps({
                    "trajectories": [{"received_s": rx, "stamp_s": st, "points": pts} for rx, st, pts in self.trajs],
                    "joint_states": [[t, q.tolist(), v.tolist()] for t, q, v in self.joint_log],
                    "ik_status": [[s.header.stamp.to_sec(), s.source, s.step, s.success, s.reason,
                                   s.trajectory_duration_s] for s in self.statuses],
                    "rosout": [[n, t] for n, t in self.log if n == "/ik_node"]}))
        self.assertEqual([f"{r.input}: {r.problem}" for r in rows if not r.handled], [], "\n" + table)

    def run_case(self, row, case):
        """One input: its own checks, then every node alive (same pid) and the limits held."""
        t0 = self.joint_log[-1][0]
        try:
            row.does = case(row)
            for n in NODES:
                self.assertEqual(self.pid(n), self.pids[n], f"{n} was restarted")
            self.assert_within_limits(t0)
            row.handled = True
        except Exception as err:  # noqa: BLE001 -- the row says what went wrong; the test fails at the end
            row.handled, row.problem = False, f"{type(err).__name__}: {err}"
            row.does = row.does or "-"
        return row

    def final_log_check(self, rows):
        """Every row's reason in exactly one full line, counted after a last line from each node
        (its /rosout lines arrive in order, so nothing it logged earlier is still on the way)."""
        marks = {
            "/ik_node": lambda: self.send([0, 0, 0, 0, 0, 0], "fuzz_end", frame="fuzz_end_frame"),
            "/sim_node": lambda: self.reset(**{**SCENE, "viewpoint": -99}),
            "/recorder_node": lambda: self.rec_start(name="../fuzz_end", **EPISODE),
        }
        words = {"/ik_node": ("fuzz_end",), "/sim_node": ("got -99",), "/recorder_node": ("../fuzz_end",)}
        for node, mark in marks.items():
            if node in words:
                mark()
                until(lambda: self.lines(node, words[node]), f"{node}'s last line")
        # planner_node's last line is the start refusal; its image refusals were all logged before it.
        for row in rows:
            if row.handled and row.log:
                full = self.full_lines(*row.log)
                if len(full) != 1:
                    row.handled, row.problem = False, f"reason logged {len(full)} times: {full[:3]}"

    @staticmethod
    def table(rows, footer):
        def cell(s, n=200):
            return re.sub(r"\s+", " ", str(s)).replace("|", "/")[:n]
        out = ["| input | node | what it does | handled |", "|---|---|---|---|"]
        for r in rows:
            does = r.does if r.handled else f"{r.does} -- NOT HANDLED: {r.problem}"
            out.append(f"| {cell(r.input)} | {r.node} | {cell(does, 200 if r.handled else 600)} | {'yes' if r.handled else 'no'} |")
        return "\n".join(out + ["", footer])


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "fuzz", FuzzTest)
