#!/usr/bin/env python3
"""rostest: sim_node's topics, camera_info, reset service, trajectory following and tf."""
import math
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from sensor_msgs.msg import CameraInfo, Image, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from harvest_view_planning.msg import TargetVisibility
from harvest_view_planning.robot import ARM_JOINTS, CAMERA_FRAME, default_robot
from harvest_view_planning.ros import conversions as cv
from harvest_view_planning.srv import ResetScene

TIMEOUT = 60.0


def wait(topic, cls, timeout=TIMEOUT):
    return rospy.wait_for_message(topic, cls, timeout=timeout)


class SimNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("sim_node_test")
        cls.tf_buffer = tf2_ros.Buffer()
        cls.tf_listener = tf2_ros.TransformListener(cls.tf_buffer)
        cls.cmd = rospy.Publisher("arm_controller/command", JointTrajectory, queue_size=1)
        rospy.wait_for_service("sim/reset", timeout=TIMEOUT)
        cls.reset = rospy.ServiceProxy("sim/reset", ResetScene)

    def test_1_images_encodings_and_camera_info(self):
        rgb = wait("camera/color/image_raw", Image)
        depth = wait("camera/aligned_depth_to_color/image_raw", Image)
        info = wait("camera/color/camera_info", CameraInfo)
        dinfo = wait("camera/aligned_depth_to_color/camera_info", CameraInfo)
        self.assertEqual(rgb.encoding, "rgb8")
        self.assertEqual(depth.encoding, "32FC1")
        for img in (rgb, depth):
            self.assertEqual((img.width, img.height), (640, 480))
            self.assertEqual(img.header.frame_id, "camera_color_optical_frame")
        self.assertEqual((info.width, info.height), (rgb.width, rgb.height))
        self.assertEqual(list(info.K), list(dinfo.K))
        self.assertAlmostEqual(info.K[2], (rgb.width - 1) / 2)
        self.assertAlmostEqual(info.K[5], (rgb.height - 1) / 2)
        vfov = math.degrees(2 * math.atan(info.height / 2 / info.K[4]))
        self.assertAlmostEqual(vfov, 42.0, places=6)
        d = cv.msg_to_depth(depth)
        self.assertTrue(np.isfinite(d).any())
        self.assertGreater(np.nanmin(d), 0.09)

    def test_2_visibility_ground_truth_is_occluded_at_start(self):
        vis = wait("sim/target_visibility", TargetVisibility)
        self.assertEqual(vis.scene_seed, 1000001)
        self.assertLess(vis.visible_fraction, 0.6)
        self.assertFalse(vis.ideal_view)

    def test_3_reset_service_good_and_bad(self):
        bad = self.reset(seed=5, crop="durian", occlusion="", viewpoint=0, density=0)
        self.assertFalse(bad.success)
        self.assertIn("durian", bad.message)
        bad = self.reset(seed=5, crop="apple", occlusion="", viewpoint=9999, density=0)
        self.assertFalse(bad.success)
        self.assertIn("9999", bad.message)
        vis = wait("sim/target_visibility", TargetVisibility)
        self.assertEqual(vis.scene_seed, 1000001)  # the current scene was kept
        good = self.reset(seed=1000002, crop="tomato", occlusion="light", viewpoint=1, density=0)
        self.assertTrue(good.success, good.message)
        self.assertEqual(len(good.joint_positions), 6)
        deadline = rospy.Time.now() + rospy.Duration(10)
        while rospy.Time.now() < deadline:
            vis = wait("sim/target_visibility", TargetVisibility)
            if vis.scene_seed == 1000002:
                break
        self.assertEqual((vis.scene_seed, vis.crop), (1000002, "tomato"))

    def _joints(self):
        msg = wait("joint_states", JointState)
        return np.array([msg.position[msg.name.index(n)] for n in ARM_JOINTS])

    def _send(self, positions, t=0.5, names=ARM_JOINTS):
        msg = JointTrajectory()
        msg.joint_names = list(names)
        msg.points = [JointTrajectoryPoint(positions=list(positions), time_from_start=rospy.Duration(t))]
        self.cmd.publish(msg)

    def test_4_trajectory_moves_joint_states_and_tf(self):
        rospy.sleep(0.5)  # let the publisher connect
        q0 = self._joints()
        goal = q0 + np.array([0.05, -0.04, 0.03, 0.05, -0.05, 0.1])
        self._send(goal)
        deadline = rospy.Time.now() + rospy.Duration(5.0)
        q = q0
        while rospy.Time.now() < deadline:
            q = self._joints()
            if np.allclose(q, goal, atol=1e-6):
                break
        np.testing.assert_allclose(q, goal, atol=1e-6)
        rospy.sleep(0.5)  # settle: tf follows joint_states
        expected = default_robot().fk(goal, CAMERA_FRAME, base="world")
        tf = self.tf_buffer.lookup_transform("world", CAMERA_FRAME, rospy.Time(0), rospy.Duration(5.0))
        got = cv.msg_to_transform(tf.transform)
        self.assertLess(np.linalg.norm(got[:3, 3] - expected[:3, 3]), 1e-3)
        angle = math.acos(np.clip((np.trace(got[:3, :3].T @ expected[:3, :3]) - 1) / 2, -1, 1))
        self.assertLess(math.degrees(angle), 0.1)

    def test_5_bad_trajectories_do_not_move_the_arm(self):
        rospy.sleep(0.5)
        q0 = self._joints()
        self._send([float("nan")] * 6)
        self._send(q0 + np.array([0, 0, 5.0, 0, 0, 0]))
        self._send(q0[:5] + 0.1, names=ARM_JOINTS[:5])
        self._send(q0 + 0.1, names=["bogus"] + list(ARM_JOINTS[1:]))
        rospy.sleep(1.0)
        np.testing.assert_allclose(self._joints(), q0, atol=1e-9)
        self.assertTrue(rospy.wait_for_message("camera/color/image_raw", Image, timeout=TIMEOUT))  # still running


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "sim_node_behaviour", SimNodeTest)
