#!/usr/bin/env python3
"""rostest: ik_node composes ViewActions exactly, refuses bad ones, and solves poses on request;
bursts of actions at any rate never move the camera faster than the limits (measured from
/joint_states in sim time), every action gets an IkStatus, and a repeated refusal is logged once."""
import math
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from harvest_view_planning.common.geometry import rotation_angle
from harvest_view_planning.arm.kinematics import Kinematics
from harvest_view_planning.arm.motion import MotionLimits, QueueConfig, compose_view_action
from harvest_view_planning.msg import IkStatus, ViewAction
from harvest_view_planning.arm.robot import ARM_JOINTS, CAMERA_FRAME, default_robot
from harvest_view_planning.ros import conversions as conv
from harvest_view_planning.srv import SolveIK
from waiting import wait_for_ik_node, wait_until

TIMEOUT = 60.0
LIMITS = MotionLimits()
JOINT_LIMITS = default_robot().velocity_limits()


class IkNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("ik_node_test")
        cls.buffer = tf2_ros.Buffer()
        cls.listener = tf2_ros.TransformListener(cls.buffer)
        # A burst must reach ik_node whole: the publisher's own queue must not drop it.
        cls.pub = rospy.Publisher("view_planner/action", ViewAction, queue_size=5000)
        cls.statuses = []
        rospy.Subscriber("view_planner/ik_status", IkStatus, cls.statuses.append, queue_size=None)
        cls.joint_log = []  # (stamp s, joints (6,), velocities (6,)) from every joint_states
        rospy.Subscriber("joint_states", JointState, cls._on_joints, queue_size=None)
        cls.warnings = []  # ik_node's log lines
        rospy.Subscriber("/rosout", Log, lambda m: m.name == "/ik_node" and cls.warnings.append(m.msg),
                         queue_size=None)
        rospy.wait_for_service("ik_node/solve", timeout=TIMEOUT)
        cls.solve = rospy.ServiceProxy("ik_node/solve", SolveIK)
        rospy.wait_for_message("joint_states", JointState, timeout=TIMEOUT)
        while cls.pub.get_num_connections() == 0:
            rospy.sleep(0.1)
        wait_for_ik_node(cls.pub, cls.statuses, TIMEOUT)

    @classmethod
    def _on_joints(cls, msg):
        idx = [msg.name.index(n) for n in ARM_JOINTS]
        cls.joint_log.append((msg.header.stamp.to_sec(), np.array([msg.position[i] for i in idx]),
                              np.array([msg.velocity[i] for i in idx])))

    def camera_pose(self, at_s):
        """The camera's pose in tf at sim time ``at_s`` (a joint_states stamp), waiting for it: the
        latest tf instead lags joint_states under load (robot_state_publisher behind by a message
        or two put the camera 3 mm short of an arm already at rest)."""
        tf = self.buffer.lookup_transform("base_link", CAMERA_FRAME, rospy.Time.from_sec(at_s), rospy.Duration(TIMEOUT))
        return conv.msg_to_transform(tf.transform)

    def joints(self):
        msg = rospy.wait_for_message("joint_states", JointState, timeout=TIMEOUT)
        return np.array([msg.position[msg.name.index(n)] for n in ARM_JOINTS])

    def settled_after(self, statuses):
        """Wait until the arm is at rest in joint_states stamped after the planned end of any
        motion these verdicts started (from rest a motion starts start_lead_s after its verdict
        and lasts trajectory_duration_s; a refused one has none)."""
        lead = QueueConfig().start_lead_s
        ends = [s.header.stamp.to_sec() + lead + s.trajectory_duration_s + 0.02 for s in statuses]
        return self.wait_still(max([rospy.Time.now().to_sec() - 0.1] + ends))

    def test_1_a_stream_of_actions_lands_on_the_composed_pose(self):
        rest = self.settled_after(self.statuses)  # whatever earlier tests sent is over
        del self.statuses[:]
        start = self.camera_pose(rest)
        rng = np.random.default_rng(7)
        twists = [np.concatenate([rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.25, 0.25, 3)]) for _ in range(12)]
        expected = start
        rate = rospy.Rate(10)
        for k, tw in enumerate(twists):
            self.send(tw, 0.1, step=k)
            expected = compose_view_action(expected, tw, 0.1)
            rate.sleep()
        mine = lambda: [s for s in self.statuses if s.source == "test"]  # noqa: E731
        wait_until(lambda: len(mine()) >= 12, what="12 IkStatus")
        got = self.camera_pose(self.settled_after(mine()))  # the pose the last motion ends at
        self.assertLess(np.linalg.norm(got[:3, 3] - expected[:3, 3]), 0.002)
        angle = math.acos(np.clip((np.trace(got[:3, :3].T @ expected[:3, :3]) - 1) / 2, -1, 1))
        self.assertLess(math.degrees(angle), 0.5)
        ok = [s for s in self.statuses if s.source == "test" and s.success]
        self.assertGreaterEqual(len(ok), 12)

    def test_2_bad_actions_are_refused_and_the_arm_holds(self):
        self.settled_after(self.statuses)  # whatever earlier tests sent is over
        q0 = self.joints()
        del self.statuses[:]
        now = rospy.Time.now()
        self.send([float("nan"), 0, 0, 0, 0, 0], step=101)
        self.send([0, 0, 0.05, 0, 0, 0], duration=0.0, step=102)
        self.send([0, 0, 0.05, 0, 0, 0], stamp=rospy.Time.from_sec(max(now.to_sec() - 2.0, 0.001)), step=103)
        self.send([0, 0, 0.05, 0, 0, 0], stamp=now + rospy.Duration(5.0), step=104)
        self.send([0, 0, 0.05, 0, 0, 0], frame="map", step=105)
        self.send([0, 0, 5.0, 0, 0, 0], duration=10.0, step=106)  # too long a command
        self.send([0, 0, 1e308, 0, 0, 0], step=107)  # its norm overflows: once scaled to "hold", success
        deadline = rospy.Time.now() + rospy.Duration(10)
        while rospy.Time.now() < deadline and len([s for s in self.statuses if s.step > 100]) < 7:
            rospy.sleep(0.1)
        verdicts = {s.step: s for s in self.statuses if s.step > 100}
        self.assertEqual(sorted(verdicts), [101, 102, 103, 104, 105, 106, 107])
        for step, word in [(101, "finite"), (102, "duration"), (103, "stale"), (104, "future"),
                           (105, "unknown frame_id"), (106, "duration"), (107, "implausibly fast")]:
            self.assertFalse(verdicts[step].success)
            self.assertIn(word, verdicts[step].reason)
        self.settled_after(verdicts.values())
        np.testing.assert_allclose(self.joint_log[-1][1], q0, atol=1e-9)

    def test_3_overspeed_is_clamped_not_refused(self):
        del self.statuses[:]
        self.send([0, 0, 1.0, 0, 0, 0], duration=0.1, step=201)
        deadline = rospy.Time.now() + rospy.Duration(10)
        while rospy.Time.now() < deadline and not [s for s in self.statuses if s.step == 201]:
            rospy.sleep(0.05)
        status = [s for s in self.statuses if s.step == 201][0]
        self.assertTrue(status.success and status.clamped)

    def test_3b_a_command_a_little_ahead_of_the_clock_waits_for_it(self):
        """0.1 s ahead (past limits/max_future_s 0.05, within await_clock_s 0.2): the skew of nodes
        on one /clock; ik_node waits for its clock and runs the action instead of refusing it."""
        del self.statuses[:]
        sent = rospy.Time.now() + rospy.Duration(0.1)
        self.send([0, 0, 0.02, 0, 0, 0], stamp=sent, step=251)
        deadline = rospy.Time.now() + rospy.Duration(10)
        while rospy.Time.now() < deadline and not [s for s in self.statuses if s.step == 251]:
            rospy.sleep(0.05)
        status = [s for s in self.statuses if s.step == 251][0]
        self.assertTrue(status.success, status.reason)
        self.assertGreaterEqual(status.header.stamp, sent)  # it ran once the clock had reached the stamp

    def test_4_solve_service(self):
        rest = self.settled_after(self.statuses)  # whatever earlier tests sent is over
        at_rest = [q for t, q, _ in self.joint_log if t == rest][-1]
        pose = PoseStamped()
        pose.header.frame_id = "base_link"
        pose.pose = conv.pose_to_msg(self.camera_pose(rest))
        res = self.solve(pose=pose, seed_joints=[])
        self.assertTrue(res.success, res.message)
        np.testing.assert_allclose(res.joint_positions, at_rest, atol=1e-3)
        pose.pose.position.x = 3.0
        res = self.solve(pose=pose, seed_joints=[])
        self.assertFalse(res.success)
        pose.header.frame_id = "map"
        self.assertFalse(self.solve(pose=pose, seed_joints=[]).success)

    # ------------------------------------------------------------ limits against time, bursts
    def wait_still(self, after_s):
        """Wait until joint_states stamped after ``after_s`` show the arm at rest twice in a row."""
        def still():
            log = [e for e in self.joint_log if e[0] > after_s]
            return len(log) >= 2 and not np.any(log[-1][2]) and not np.any(log[-2][2])
        wait_until(still, what="the arm to come to rest")
        return self.joint_log[-1][0]

    def burst(self, source, twist, n, rate_hz=None):
        """Send ``n`` actions (at ``rate_hz`` in sim time, or as fast as possible), wait for all
        their IkStatus and for the arm to stop; returns (statuses, joint log while it moved)."""
        t0 = self.wait_still(rospy.Time.now().to_sec() - 0.1)
        self.dropped_before = max((s.dropped for s in self.statuses), default=0)
        rate = rospy.Rate(rate_hz) if rate_hz else None
        for k in range(n):
            self.send(twist, 0.1, step=k)
            if rate:
                rate.sleep()
        mine = lambda: [s for s in self.statuses if s.source == source]  # noqa: E731
        wait_until(lambda: len(mine()) >= n, what=f"{n} IkStatus for {source} (got {len(mine())})")
        statuses = mine()
        t1 = self.wait_still(max(s.header.stamp.to_sec() for s in statuses))
        moving = [e for e in self.joint_log if t0 <= e[0] <= t1]
        return statuses, moving

    def assert_within_limits(self, moving, expect_linear=None):
        kin = Kinematics()
        poses = [(t, kin.fk(q), q) for t, q, _ in moving]
        v = w = 0.0
        qd = np.zeros(6)
        for (ta, a, qa), (tb, b, qb) in zip(poses[:-1], poses[1:]):
            h = tb - ta
            self.assertGreater(h, 0.0)
            v = max(v, np.linalg.norm(b[:3, 3] - a[:3, 3]) / h)
            w = max(w, rotation_angle(a[:3, :3].T @ b[:3, :3]) / h)
            qd = np.maximum(qd, np.abs(qb - qa) / h)
        self.assertLessEqual(v, LIMITS.max_linear_speed_mps * 1.01, f"camera at {v:.4f} m/s")
        self.assertLessEqual(w, LIMITS.max_angular_speed_rad_s * 1.01, f"camera at {w:.4f} rad/s")
        self.assertTrue(np.all(qd <= JOINT_LIMITS), f"joints at {qd} rad/s")
        if expect_linear:  # the test moved the camera at all, and at the limit
            self.assertGreater(v, expect_linear)
        return v, w, qd

    def check_burst(self, source, twist, n, rate_hz=None, expect_linear=None):
        self.source = source
        statuses, moving = self.burst(source, twist, n, rate_hz)
        v, w, qd = self.assert_within_limits(moving, expect_linear)
        self.assertEqual(len(statuses), n)  # every action answered: none lost silently
        self.assertEqual(sorted(s.step for s in statuses), list(range(n)))
        ok = [s for s in statuses if s.success]
        dropped = [s for s in statuses if s.reason.startswith("motion queue full")]
        # Reached after the queue drained, the tail of a burst that took ik_node longer than
        # limits/max_age_s (0.5 s) to read is refused as stale (CI: 241 of 1000 at 0.59 s old).
        stale = [s for s in statuses if s.reason.startswith("stale command")]
        # A loaded machine can put the arm more than max_tracking_error_rad behind the plan in a
        # way the lag check does not match (CI: 4.2 mrad, once in a 1 kHz burst): ik_node drops
        # the queue and holds the rest of the burst until the arm has settled.
        settling = [s for s in statuses if s.reason.startswith("waiting for the arm to settle")]
        self.assertGreater(len(ok), 0)
        self.assertEqual(len(ok) + len(dropped) + len(stale) + len(settling), n,
                         [s.reason for s in statuses if not s.success][:3])
        self.assertEqual(max(s.dropped for s in statuses) - self.dropped_before, len(dropped))  # counted
        rospy.loginfo("%s: %d actions, %d run, %d dropped, %d stale, %d held while the arm settled; camera peak "
                      "%.4f m/s %.4f rad/s, joints %.3f rad/s", source, n, len(ok), len(dropped), len(stale),
                      len(settling), v, w, float(np.max(qd)))
        return ok, dropped + stale + settling

    def send(self, twist, duration=0.1, step=0, frame=CAMERA_FRAME, stamp=None, source=None):
        msg = ViewAction()
        msg.header.stamp = rospy.Time.now() if stamp is None else stamp
        msg.header.frame_id = frame
        (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z,
         msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = (float(v) for v in twist)
        msg.duration = duration
        msg.step = step
        msg.source = source or getattr(self, "source", "test")
        self.pub.publish(msg)

    def test_5_a_50hz_stream_moves_the_camera_at_the_limit_not_faster(self):
        # Once 0.97 m/s: each action composed onto the last one's target, per message.
        ok, dropped = self.check_burst("hz50", [0, 0, 1.0, 0, 0, 0], 100, rate_hz=50,
                                       expect_linear=0.95 * LIMITS.max_linear_speed_mps)
        self.assertGreater(len(dropped), 0)

    def test_6_a_1khz_burst_does_not_speed_the_camera_up(self):
        # Once 1.33 m/s and 3.2 rad/s, and 759 of 1000 dropped silently by the subscriber queue.
        ok, refused = self.check_burst("khz", [-0.3, -0.2, -1.0, -0.5, -1.0, -2.0], 1000)
        self.assertGreater(len(refused), 900)  # dropped behind the queue, stale, or held while the arm settled

    def test_7_a_rotation_burst_stays_within_the_angular_limit(self):
        self.check_burst("spin", [0, 0, 0, 0, 0, 3.0], 300)

    def test_8_a_repeated_refusal_is_logged_once_without_step_numbers(self):
        self.source = "flood"
        del self.warnings[:]
        for k in range(50):
            self.send([float("nan"), 0, 0, 0, 0, 0], step=5000 + k)
        wait_until(lambda: len([s for s in self.statuses if s.source == "flood"]) >= 50, what="50 IkStatus")
        wait_until(lambda: any("finite" in w for w in self.warnings), what="the warning")
        lines = [w for w in self.warnings if "finite" in w]
        self.assertEqual(len(lines), 1, lines)
        self.assertNotIn("5000", lines[0])
        self.assertIn("flood", lines[0])
        # The bursts above dropped hundreds of actions: one line said so (and maybe a count after 10 s).
        drops = [w for w in self.warnings if "queue full" in w]
        self.assertLessEqual(len(drops), 3, drops)

    def test_9_a_constant_forward_stream_for_10s_stays_within_the_limits(self):
        # Once 0.16 m/s with joints at 2.8 rad/s near a singularity. Forward then back, so the
        # arm ends near where it began; IK may refuse near a singularity, never speed up.
        # 'back' runs whatever 'fwd' found, so that the arm returns for test_9_b (in CI a failed
        # 'fwd' once left it at the singularity, where 9_b's first action was refused as a swing).
        failures = []
        for source, sign in (("fwd", 1.0), ("back", -1.0)):
            self.source = source
            statuses, moving = self.burst(source, [0, 0, sign * 0.3, 0, 0, 0], 100, rate_hz=10)
            try:
                self.check_stream(statuses, moving)
            except AssertionError as err:
                failures.append(f"{source}: {err}")
        self.assertEqual(failures, [])

    def check_stream(self, statuses, moving):
        self.assert_within_limits(moving, expect_linear=0.9 * LIMITS.max_linear_speed_mps)
        self.assertEqual(len(statuses), 100)
        # A 10 Hz stream of 0.1 s actions keeps the queue short: an action is dropped only
        # behind actions whose path ran longer than 0.1 s (stretched to the joint limits near
        # the singularity; once 0.217 s queued in 'back'), never while the arm keeps pace.
        # Each drop is behind a backlog that such actions built, and takes 0.1 s off it (the slot
        # it leaves empty): so at most one drop per 0.1 s that the accepted actions ran over, plus
        # a few for messages that reached ik_node bunched on a loaded machine.
        stretch, drops = 0.0, 0
        for s in sorted(statuses, key=lambda s: s.step):
            if s.reason.startswith("motion queue full"):
                drops += 1
                self.assertLessEqual(drops, stretch / 0.1 + 3, f"step {s.step}: {drops} actions dropped behind "
                                     f"{stretch:.3f} s that earlier ones ran over 0.1 s ({s.reason})")
            elif s.success:
                stretch += max(0.0, s.trajectory_duration_s - 0.1)
        rospy.loginfo("stream %s: %d dropped, accepted actions ran %.3f s over 0.1 s each", self.source, drops, stretch)

    def test_9_b_the_arm_stopped_under_the_queue_does_not_catch_up(self):
        # Someone stops the arm (an empty trajectory to the controller) while actions are queued:
        # ik_node notices from joint_states and starts the next one from where the arm is.
        self.source = "stopped"
        stopper = rospy.Publisher("arm_controller/command", JointTrajectory, queue_size=1)
        wait_until(lambda: stopper.get_num_connections() > 0, what="sim_node to subscribe")
        t0 = self.wait_still(rospy.Time.now().to_sec() - 0.1)
        for k in range(3):
            self.send([0, 0, 0.1, 0, 0, 0], 0.1, step=k)
        wait_until(lambda: np.any(self.joint_log[-1][2]), what="the arm to move")
        stopper.publish(JointTrajectory())
        t_stop = rospy.Time.now().to_sec()
        wait_until(lambda: self.joint_log[-1][0] > t_stop + 0.02, what="joint_states after the stop")
        for k in range(3, 6):
            self.send([0, 0, 0.1, 0, 0, 0], 0.1, step=k)
        wait_until(lambda: len([s for s in self.statuses if s.source == "stopped"]) >= 6, what="6 IkStatus")
        last = max(s.header.stamp.to_sec() for s in self.statuses if s.source == "stopped")
        t1 = self.wait_still(last)
        self.assert_within_limits([e for e in self.joint_log if t0 <= e[0] <= t1])


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "ik_node_behaviour", IkNodeTest)
