#!/usr/bin/env python3
"""rostest: sim_node's topics, camera_info, reset service, trajectory following and tf; an empty
trajectory stops the arm at once, a rejected one stops it too and says so, once."""
import math
import time
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import CameraInfo, Image, JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from harvest_view_planning.msg import TargetVisibility
from harvest_view_planning.arm.robot import ARM_JOINTS, CAMERA_FRAME, default_robot
from harvest_view_planning.ros import conversions as conv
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
        cls.cmd = rospy.Publisher("arm_controller/command", JointTrajectory, queue_size=10)
        cls.log = []  # sim_node's log lines
        rospy.Subscriber("/rosout", Log, lambda m: m.name == "/sim_node" and cls.log.append(m.msg), queue_size=None)
        cls.joint_log = []  # (stamp s, joints, velocities)
        rospy.Subscriber("joint_states", JointState, cls._on_joints, queue_size=None)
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
        d = conv.msg_to_depth(depth)
        self.assertTrue(np.isfinite(d).any())
        self.assertGreater(np.nanmin(d), 0.09)

    def test_2_visibility_ground_truth_is_occluded_at_start(self):
        # The launch's scene, built again here, so that this test does not depend on running first.
        self.assertTrue(self.reset(seed=1000001, crop="pepper", occlusion="medium", viewpoint=0, density=0).success)
        vis = wait("sim/target_visibility", TargetVisibility)
        while vis.scene_seed != 1000001:  # one published before the reset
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

    @classmethod
    def _on_joints(cls, msg):
        idx = [msg.name.index(n) for n in ARM_JOINTS]
        cls.joint_log.append((msg.header.stamp.to_sec(), np.array([msg.position[i] for i in idx]),
                              np.array([msg.velocity[i] for i in idx])))

    def _wait_for(self, condition, what, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        while not condition():
            self.assertLess(time.monotonic(), deadline, f"timed out waiting for {what}")
            time.sleep(0.01)

    def _stops_short(self, stop):
        """Start a slow 3 s motion, call ``stop()`` once it is under way; returns (joints where
        the arm came to rest, the goal it was heading for)."""
        self._wait_for(lambda: self.cmd.get_num_connections() > 0, "sim_node to subscribe")
        q0 = self._joints()
        goal = q0 + np.array([0.3, -0.2, 0.2, 0.3, -0.3, 0.3])
        self._send(goal, t=3.0)
        self._wait_for(lambda: np.any(self.joint_log[-1][2]), "the arm to move")
        q_sent = self.joint_log[-1][1]
        stop()
        t_stop = rospy.Time.now().to_sec()
        # At rest: two joint_states in a row with zero velocity, after the stop was sent.
        self._wait_for(lambda: len([e for e in self.joint_log if e[0] > t_stop]) >= 2
                       and not np.any(self.joint_log[-1][2]) and not np.any(self.joint_log[-2][2]), "the arm to stop")
        held = self.joint_log[-1][1]
        # ... and it stays there: half a simulated second later it has not moved.
        self._wait_for(lambda: self.joint_log[-1][0] > t_stop + 0.5, "0.5 s of sim time")
        np.testing.assert_array_equal(self._joints(), held)
        # At once: at 0.1 rad/s, less than 0.03 rad after the stop was sent (0.3 s of latency).
        self.assertLess(np.max(np.abs(held - q_sent)), 0.03)
        return q0, held, goal

    def test_6_an_empty_trajectory_stops_the_arm_at_once(self):
        def stop():
            self.cmd.publish(JointTrajectory())  # no names, no points
        q0, held, goal = self._stops_short(stop)
        # A 3 s motion stopped after about a tenth of it: nowhere near the goal.
        self.assertGreater(np.max(np.abs(goal - held)), 0.2)
        self.assertGreater(np.max(np.abs(held - q0)), 0.0)
        self._wait_for(lambda: any("empty trajectory: arm stopped" in m for m in self.log), "the log line")

    def test_7_a_rejected_trajectory_stops_the_arm_and_says_so_once(self):
        def stop():
            q = self._joints()
            for _ in range(5):  # times going backwards: refused
                msg = JointTrajectory()
                msg.joint_names = list(ARM_JOINTS)
                msg.points = [JointTrajectoryPoint(positions=list(q), time_from_start=rospy.Duration(0.5)),
                              JointTrajectoryPoint(positions=list(q), time_from_start=rospy.Duration(0.2))]
                self.cmd.publish(msg)
        q0, held, goal = self._stops_short(stop)
        self.assertGreater(np.max(np.abs(goal - held)), 0.2)
        self._wait_for(lambda: any("increasing" in m for m in self.log), "the log line")
        lines = [m for m in self.log if "increasing" in m]
        self.assertEqual(len(lines), 1, lines)  # five rejections, one line
        self.assertIn("trajectory rejected, arm stopped", lines[0])

    def test_8_reset_edge_values_are_refused_and_the_scene_kept(self):
        """viewpoint < -1 is not the home pose; a density above the cap (200) is refused at once
        (2000 used to stop the simulation and /clock for 24 s), naming the cap."""
        seed = wait("sim/target_visibility", TargetVisibility).scene_seed
        q0 = self._joints()
        for req, words in ((dict(viewpoint=-5, density=0), ("-1 for the home pose", "got -5")),
                           (dict(viewpoint=0, density=2000), ("1..200", "got 2000", "max_density"))):
            t_call = rospy.Time.now()
            res = self.reset(seed=1000003, crop="apple", occlusion="light", **req)
            self.assertFalse(res.success, res.message)
            for w in words:
                self.assertIn(w, res.message)
            # The arm did not move and the scene was kept: a frame and joint_states after the call.
            self._wait_for(lambda: wait("sim/target_visibility", TargetVisibility).header.stamp > t_call, "a frame")
            self.assertEqual(wait("sim/target_visibility", TargetVisibility).scene_seed, seed)
            np.testing.assert_array_equal(self._joints(), q0)
            self._wait_for(lambda: any(words[0] in m for m in self.log), "the log line")
            self.assertEqual(len([m for m in self.log if words[1] in m]), 1)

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
        got = conv.msg_to_transform(tf.transform)
        self.assertLess(np.linalg.norm(got[:3, 3] - expected[:3, 3]), 1e-3)
        angle = math.acos(np.clip((np.trace(got[:3, :3].T @ expected[:3, :3]) - 1) / 2, -1, 1))
        self.assertLess(math.degrees(angle), 0.1)

    def test_5_bad_trajectories_do_not_move_the_arm(self):
        rospy.sleep(0.5)
        q0 = self._joints()
        before = len([m for m in self.log if "trajectory rejected" in m])
        bad = [([float("nan")] * 6, None), (q0 + np.array([0, 0, 5.0, 0, 0, 0]), None),
               (q0[:5] + 0.1, ARM_JOINTS[:5]), (q0 + 0.1, ["bogus"] + list(ARM_JOINTS[1:]))]
        for k, (positions, names) in enumerate(bad):
            # one at a time, each awaited: a dropped message must not pass for a refused one
            kw = {"names": names} if names is not None else {}
            self._send(positions, **kw)
            self._wait_for(lambda: len([m for m in self.log if "trajectory rejected" in m]) >= before + k + 1,
                           f"the rejection of bad trajectory {k}")
        np.testing.assert_allclose(self._joints(), q0, atol=1e-9)
        self.assertTrue(rospy.wait_for_message("camera/color/image_raw", Image, timeout=TIMEOUT))  # still running


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "sim_node_behaviour", SimNodeTest)
