#!/usr/bin/env python3
"""rostest: a motion from rest composes onto the camera pose of the measured joints, whatever a
lagging tf says (see ik_tf_lag.test); without a controller, or with one that subscribes and never
moves the arm (this test's), actions are refused, and each refusal ends as it should."""
import subprocess
import threading
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from harvest_view_planning.arm.kinematics import Kinematics
from harvest_view_planning.arm.motion import compose_view_action
from harvest_view_planning.arm.robot import ARM_JOINTS, BASE_FRAME, CAMERA_FRAME
from harvest_view_planning.msg import IkStatus, ViewAction
from harvest_view_planning.ros import conversions as conv
from waiting import wait_until

TIMEOUT = 30.0
Q0 = np.array([-0.6328, -1.9176, 2.3161, -0.2988, 0.9403, -1.6297])  # sim.yaml's home pose
Q1 = Q0 + np.array([0.02, -0.015, 0.02, 0.01, -0.01, 0.02])  # the camera 16 mm from Q0's pose
TWIST = np.array([0.0, 0.0, 0.03, 0.0, 0.0, 0.0])  # 3 mm forward in 0.1 s
TF_LAG_S = 0.08


class IkTfLagTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("ik_tf_lag_test")
        cls.kin = Kinematics()
        cls.pub_js = rospy.Publisher("joint_states", JointState, queue_size=10)
        cls.tf = tf2_ros.TransformBroadcaster()
        cls.pub_action = rospy.Publisher("view_planner/action", ViewAction, queue_size=10)
        cls.trajectories, cls.statuses = [], []
        cls.controller = controller = rospy.Subscriber("arm_controller/command", JointTrajectory,
                                                       cls.trajectories.append, queue_size=None)
        rospy.Subscriber("view_planner/ik_status", IkStatus, cls.statuses.append, queue_size=None)
        cls.log = []
        rospy.Subscriber("/rosout", Log, lambda m: cls.log.append((m.name, m.msg)), queue_size=None)
        # ik_node refuses actions until a controller (this test) is connected to its trajectories
        wait_until(lambda: cls.pub_js.get_num_connections() > 0 and cls.pub_action.get_num_connections() > 0
                   and controller.get_num_connections() > 0, TIMEOUT, what="ik_node to subscribe and connect")

    def arm(self, q, stamp, with_tf=True):
        """joint_states for ``q`` at rest, stamped ``stamp``, and (unless told not to) its tf."""
        self.pub_js.publish(conv.joint_state_msg(ARM_JOINTS, list(q), [0.0] * 6, stamp))
        if with_tf:
            self.tf.sendTransform(conv.transform_stamped(self.kin.fk(q), stamp, BASE_FRAME, CAMERA_FRAME))

    def test_a_motion_from_rest_starts_from_the_pose_of_the_measured_joints(self):
        for _ in range(10):  # the arm at rest at Q0, joints and tf in step
            self.arm(Q0, rospy.Time.now())
            rospy.sleep(0.02)
        # It came to rest at Q1: joint_states say so, the lagging tf does not yet.
        stamps = []
        for _ in range(3):
            stamps.append(rospy.Time.now())
            self.arm(Q1, stamps[-1], with_tf=False)
            rospy.sleep(0.02)
        msg = ViewAction()
        msg.header.stamp, msg.header.frame_id, msg.duration, msg.step, msg.source = (
            rospy.Time.now(), CAMERA_FRAME, 0.1, 1, "lag")
        (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z,
         msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = (float(v) for v in TWIST)
        threading.Timer(TF_LAG_S, lambda: [self.tf.sendTransform(
            conv.transform_stamped(self.kin.fk(Q1), s, BASE_FRAME, CAMERA_FRAME)) for s in stamps]).start()
        self.pub_action.publish(msg)
        wait_until(lambda: any(s.source == "lag" for s in self.statuses), TIMEOUT, what="the action's IkStatus")
        status = [s for s in self.statuses if s.source == "lag"][0]
        self.assertTrue(status.success, status.reason)
        wait_until(lambda: self.trajectories, TIMEOUT, what="its trajectory")
        end = self.kin.fk(np.array(self.trajectories[-1].points[-1].positions))
        want = compose_view_action(self.kin.fk(Q1), TWIST, 0.1)
        stale = compose_view_action(self.kin.fk(Q0), TWIST, 0.1)
        self.assertGreater(np.linalg.norm(want[:3, 3] - stale[:3, 3]), 0.005)  # the two are told apart
        self.assertLess(np.linalg.norm(end[:3, 3] - want[:3, 3]), 5e-4,
                        f"ended {np.linalg.norm(end[:3, 3] - stale[:3, 3]) * 1000:.1f} mm from the stale tf's target")

    def test_b_without_a_controller_actions_are_refused_and_nothing_is_sent(self):
        """A trajectory published while nothing subscribes is lost (rospy delivers to connected
        subscribers only), so its IkStatus must not say it runs."""
        self.controller.unregister()
        sent = len(self.trajectories)

        # once ik_node has seen the connection close
        self.send_until("alone", Q1, lambda s: not s.success, "a refusal without a controller", 0.2)
        verdict = next(s for s in self.statuses if s.source == "alone" and not s.success)
        self.assertIn("no controller subscribes to", verdict.reason)
        self.assertEqual(len(self.trajectories), sent)
        type(self).controller = rospy.Subscriber("arm_controller/command", JointTrajectory, self.trajectories.append,
                                                 queue_size=None)

        self.send_until("back", Q1, lambda s: s.success, "an action accepted once a controller is back", 0.2)

    def send_until(self, source, q, answered, what, wait_s=0.1):
        """:meth:`send` again and again until an IkStatus of ``source`` satisfies ``answered``."""
        def done():
            self.send(source, q, wait_s)
            return any(s.source == source and answered(s) for s in self.statuses)
        wait_until(done, TIMEOUT, what=what)

    def send(self, source, q, wait_s=0.1):
        """The arm at rest at ``q`` (joint_states; none when ``q`` is None), then an action 2 mm
        forward, then ``wait_s`` (0.2 s: no action queues behind another, the arm standing through both)."""
        if q is not None:
            self.arm(q, rospy.Time.now())
        msg = ViewAction()
        msg.header.stamp, msg.header.frame_id, msg.duration, msg.source = rospy.Time.now(), CAMERA_FRAME, 0.1, source
        msg.twist.linear.z = 0.02
        self.pub_action.publish(msg)
        rospy.sleep(wait_s)

    def test_c_an_arm_that_stands_through_its_trajectories_is_told_and_its_first_motion_ends_it(self):
        """This test's controller subscribes and never moves the arm (a stopped one): a second
        after a trajectory asked the arm to move, joint_states still showing it at Q1, ik_node
        refuses actions as 'the arm does not follow'; the arm moving (the controller back) ends it."""
        why = "the arm does not follow the trajectories on /arm_controller/command"

        # among the queue's own refusals ('waiting for the arm to settle')
        self.send_until("standing", Q1,
                        lambda s: s.reason.startswith(why), "a 'does not follow' refusal for an arm that stands")

        def moving():
            self.send("moved", Q1 + 0.01)
            return any(n == "/ik_node" and "the arm moves again" in m for n, m in self.log)
        wait_until(moving, TIMEOUT, what="ik_node seeing the arm move again")

        # after the queue's 'waiting for the arm to settle' for the motion it dropped
        self.send_until("moved", Q1 + 0.01, lambda s: s.success, "an action executed once the arm moved")

    def test_d_joint_states_that_stop_refuse_every_action_until_they_come_again(self):
        """The arm's joint_states stop (a driver cut off) with the arm at rest after the last
        motion sent, so that a motion from rest may start from them: an action 0.6 s later
        (past follow/joint_states_timeout_s, 0.5 s) is refused and nothing sent, for where the
        arm is now is unknown (without the watch it was planned from them and sent); the next
        joint_states ends it."""
        why = "no joint_states arrive on /joint_states"
        q = Q1 + 0.02  # the arm moved: no 'does not follow' evidence from before

        self.send_until("last", q, lambda s: s.success, "an action executed")
        # The arm at rest at q until well after the last motion's end (lead 0.05 s + 0.1 s, and
        # any queued), so that the last joint_states are ones a motion from rest may start from.
        def settled():
            self.arm(q, rospy.Time.now())
            rospy.sleep(0.02)
            last = max(s.header.stamp for s in self.statuses if s.source == "last")
            return rospy.Time.now() > last + rospy.Duration(0.5)
        wait_until(settled, TIMEOUT, what="the arm at rest after its last motion")
        # The last joint_states (the arm at rest, after its last motion), then silence past
        # follow/joint_states_timeout_s: an action planned from them now would start from joints 0.6 s old.
        self.refused_after_the_last_joint_states("silent", q, 0.6, why)
        errors = lambda: [m for n, m in self.log if n == "/ik_node" and m.startswith(f"ik_node: {why}")]  # noqa: E731
        wait_until(lambda: errors(), TIMEOUT, what="ik_node's error line")
        self.assertEqual(len(errors()), 1, errors())  # once (beside the rate-limited refusal line)

        # the arm (moved again) measured: after 'waiting for the arm to settle' for what was sent
        self.send_until("resumed", q + 0.01, lambda s: s.success, "an action executed once joint_states came again")
        wait_until(lambda: any(n == "/ik_node" and "joint_states arrive again" in m for n, m in self.log), TIMEOUT,
                   what="ik_node's line that joint_states arrive again")

    def test_e_a_second_publisher_that_disagrees_refuses_every_action_until_it_is_silent(self):
        """A second node publishing the arm's joint_states beside this test's (zeros at 20 Hz, as
        a joint_state_publisher left running would): ik_node planned from them jerked the arm
        towards the zero pose (in the simulator the camera ran at 1.95 m/s). Every action is
        refused and nothing sent; 2 s after that node stops, actions run again."""
        why = "two nodes publish /joint_states for the arm, and they disagree"
        rogue = self.rogue()
        q = Q1 + 0.04
        before = len(self.trajectories)
        try:
            self.send_until("rogue", q,
                            lambda s: s.reason.startswith(why), "a refusal with a second joint_states publisher")
            sent, answered = len(self.trajectories), len([s for s in self.statuses if s.source == "rogue"])
            self.send("rogue", q)
            wait_until(lambda: len([s for s in self.statuses if s.source == "rogue"]) > answered, TIMEOUT,
                       what="the next action's IkStatus")
            last = [s for s in self.statuses if s.source == "rogue"][-1]
            self.assertTrue(last.reason.startswith(why), last.reason)
            self.assertIn(rospy.get_name(), last.reason)  # both publishers named
            self.assertIn("/rostopic_", last.reason)
            self.assertEqual(len(self.trajectories), sent)
            # What was sent meanwhile (before the second publisher's first message) started at q,
            # none from its zeros.
            starts = [np.max(np.abs(np.array(t.points[0].positions) - q)) for t in self.trajectories[before:]]
            self.assertTrue(all(d < 0.05 for d in starts), starts)
        finally:
            rogue.terminate()
            rogue.wait(10)
        errors = lambda: [m for n, m in self.log if n == "/ik_node" and m.startswith(f"ik_node: {why}")]  # noqa: E731
        wait_until(lambda: errors(), TIMEOUT, what="ik_node's error line")
        self.assertEqual(len(errors()), 1, errors())  # once (beside the rate-limited refusal line)

        # once the other publisher has been silent for 2 s
        self.send_until("single", q + 0.01, lambda s: s.success, "an action executed once the second publisher stopped")
        wait_until(lambda: any(n == "/ik_node" and "has been silent for 2 s" in m for n, m in self.log), TIMEOUT,
                   what="ik_node's line that the disagreement ended")

    def refused_after_the_last_joint_states(self, source, q, wait_s, why):
        """This test's last joint_states (at rest at ``q``), ``wait_s`` without any, then one
        action: it must be refused for ``why`` and nothing sent; returns its IkStatus."""
        last_js = rospy.Time.now()
        self.arm(q, last_js)
        wait_until(lambda: rospy.Time.now() > last_js + rospy.Duration(wait_s), TIMEOUT, what=f"{wait_s} s")
        sent = len(self.trajectories)
        self.send(source, None)
        wait_until(lambda: any(s.source == source for s in self.statuses), TIMEOUT, what="the action's IkStatus")
        verdict = next(s for s in self.statuses if s.source == source)
        self.assertTrue(verdict.reason.startswith(why), verdict.reason)
        self.assertEqual(len(self.trajectories), sent)
        return verdict

    def rogue(self):
        """A second node publishing the arm's joint_states: zeros at 20 Hz (rostopic pub)."""
        names = ", ".join(ARM_JOINTS)
        return subprocess.Popen(["rostopic", "pub", "-r", "20", "-s", "/joint_states", "sensor_msgs/JointState",
                                 f"{{header: {{stamp: now}}, name: [{names}], position: [0, 0, 0, 0, 0, 0]}}"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def test_f_the_first_publisher_stopping_while_the_second_goes_on_trusts_neither(self):
        """The arm's joint_states (this test's) stop while the second publisher goes on, as a
        driver that dies beside a joint_state_publisher: its zeros are not trusted, actions stay
        refused past 2 s; the second publisher stopping too, and the arm's coming back, end it."""
        why = "two nodes publish /joint_states for the arm, and they disagree"
        q = Q1 + 0.06
        rogue = self.rogue()
        try:
            self.send_until("pair", q,
                            lambda s: s.reason.startswith(why), "a refusal with a second joint_states publisher")
            # this test's last joint_states: then only the second publisher's, for 2.5 s
            verdict = self.refused_after_the_last_joint_states("orphan", q, 2.5, why)
            self.assertIn(f"{rospy.get_name()} has stopped and /rostopic_", verdict.reason)
        finally:
            rogue.terminate()
            rogue.wait(10)

        # once the second publisher has been silent for 2 s
        self.send_until("pair_done", q + 0.01,
                        lambda s: s.success, "an action executed once the second publisher stopped")


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "ik_tf_lag", IkTfLagTest)
