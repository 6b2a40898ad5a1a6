#!/usr/bin/env python3
"""rostest: ik_node composes ViewActions exactly, refuses bad ones, and solves poses on request."""
import math
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from harvest_view_planning.motion import compose_view_action
from harvest_view_planning.msg import IkStatus, ViewAction
from harvest_view_planning.robot import ARM_JOINTS, CAMERA_FRAME
from harvest_view_planning.ros import conversions as cv
from harvest_view_planning.srv import SolveIK

TIMEOUT = 60.0


class IkNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("ik_node_test")
        cls.buffer = tf2_ros.Buffer()
        cls.listener = tf2_ros.TransformListener(cls.buffer)
        cls.pub = rospy.Publisher("view_planner/action", ViewAction, queue_size=10)
        cls.statuses = []
        rospy.Subscriber("view_planner/ik_status", IkStatus, cls.statuses.append)
        rospy.wait_for_service("ik_node/solve", timeout=TIMEOUT)
        cls.solve = rospy.ServiceProxy("ik_node/solve", SolveIK)
        rospy.wait_for_message("joint_states", JointState, timeout=TIMEOUT)
        while cls.pub.get_num_connections() == 0:
            rospy.sleep(0.1)

    def camera_pose(self):
        tf = self.buffer.lookup_transform("base_link", CAMERA_FRAME, rospy.Time(0), rospy.Duration(5.0))
        return cv.msg_to_transform(tf.transform)

    def joints(self):
        msg = rospy.wait_for_message("joint_states", JointState, timeout=TIMEOUT)
        return np.array([msg.position[msg.name.index(n)] for n in ARM_JOINTS])

    def send(self, twist, duration=0.1, step=0, frame=CAMERA_FRAME, stamp=None):
        msg = ViewAction()
        msg.header.stamp = rospy.Time.now() if stamp is None else stamp
        msg.header.frame_id = frame
        (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z,
         msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = (float(v) for v in twist)
        msg.duration = duration
        msg.step = step
        msg.source = "test"
        self.pub.publish(msg)

    def test_1_a_stream_of_actions_lands_on_the_composed_pose(self):
        rospy.sleep(1.0)
        start = self.camera_pose()
        rng = np.random.default_rng(7)
        twists = [np.concatenate([rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.25, 0.25, 3)]) for _ in range(12)]
        expected = start
        rate = rospy.Rate(10)
        for k, tw in enumerate(twists):
            self.send(tw, 0.1, step=k)
            expected = compose_view_action(expected, tw, 0.1)
            rate.sleep()
        rospy.sleep(1.5)  # let the last motion finish and tf catch up
        got = self.camera_pose()
        self.assertLess(np.linalg.norm(got[:3, 3] - expected[:3, 3]), 0.002)
        angle = math.acos(np.clip((np.trace(got[:3, :3].T @ expected[:3, :3]) - 1) / 2, -1, 1))
        self.assertLess(math.degrees(angle), 0.5)
        ok = [s for s in self.statuses if s.source == "test" and s.success]
        self.assertGreaterEqual(len(ok), 12)

    def test_2_bad_actions_are_refused_and_the_arm_holds(self):
        rospy.sleep(1.0)
        q0 = self.joints()
        del self.statuses[:]
        now = rospy.Time.now()
        self.send([float("nan"), 0, 0, 0, 0, 0], step=101)
        self.send([0, 0, 0.05, 0, 0, 0], duration=0.0, step=102)
        self.send([0, 0, 0.05, 0, 0, 0], stamp=rospy.Time.from_sec(max(now.to_sec() - 2.0, 0.001)), step=103)
        self.send([0, 0, 0.05, 0, 0, 0], stamp=now + rospy.Duration(5.0), step=104)
        self.send([0, 0, 0.05, 0, 0, 0], frame="map", step=105)
        self.send([0, 0, 5.0, 0, 0, 0], duration=10.0, step=106)  # too long a command
        deadline = rospy.Time.now() + rospy.Duration(10)
        while rospy.Time.now() < deadline and len([s for s in self.statuses if s.step > 100]) < 6:
            rospy.sleep(0.1)
        verdicts = {s.step: s for s in self.statuses if s.step > 100}
        self.assertEqual(sorted(verdicts), [101, 102, 103, 104, 105, 106])
        for step, word in [(101, "finite"), (102, "duration"), (103, "stale"), (104, "future"),
                           (105, "unknown frame_id"), (106, "duration")]:
            self.assertFalse(verdicts[step].success)
            self.assertIn(word, verdicts[step].reason)
        rospy.sleep(0.5)
        np.testing.assert_allclose(self.joints(), q0, atol=1e-9)

    def test_3_overspeed_is_clamped_not_refused(self):
        del self.statuses[:]
        self.send([0, 0, 1.0, 0, 0, 0], duration=0.1, step=201)
        deadline = rospy.Time.now() + rospy.Duration(10)
        while rospy.Time.now() < deadline and not [s for s in self.statuses if s.step == 201]:
            rospy.sleep(0.05)
        status = [s for s in self.statuses if s.step == 201][0]
        self.assertTrue(status.success and status.clamped)

    def test_4_solve_service(self):
        rospy.sleep(0.5)
        pose = PoseStamped()
        pose.header.frame_id = "base_link"
        pose.pose = cv.pose_to_msg(self.camera_pose())
        res = self.solve(pose=pose, seed_joints=[])
        self.assertTrue(res.success, res.message)
        np.testing.assert_allclose(res.joint_positions, self.joints(), atol=1e-3)
        pose.pose.position.x = 3.0
        res = self.solve(pose=pose, seed_joints=[])
        self.assertFalse(res.success)
        pose.header.frame_id = "map"
        self.assertFalse(self.solve(pose=pose, seed_joints=[]).success)


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "ik_node_behaviour", IkNodeTest)
