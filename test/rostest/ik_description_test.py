#!/usr/bin/env python3
"""rostest: ik_node's kinematics are the robot_description's (see ik_description.test)."""
import os
import signal
import subprocess
import sys
import unittest
from pathlib import Path

import numpy as np
import rospy
import rostest
import tf2_ros
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from harvest_view_planning.common.geometry import rotation_angle
from harvest_view_planning.arm.robot import ARM_JOINTS, BASE_FRAME, CAMERA_FRAME, default_robot
from harvest_view_planning.ros import conversions as conv
from harvest_view_planning.srv import SolveIK

HERE = Path(__file__).resolve().parent
TIMEOUT = 60.0
Q0 = np.array([-0.6328, -1.9176, 2.3161, -0.2988, 0.9403, -1.6297])  # sim.yaml's home pose
Q1 = Q0 + np.array([0.10, -0.08, 0.12, 0.10, -0.10, 0.15])


def lab_description(*args: str) -> str:
    return subprocess.run([sys.executable, str(HERE / "lab_description"), *args], check=True, capture_output=True,
                          text=True).stdout


class IkDescriptionTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("ik_description_test")
        cls.buffer = tf2_ros.Buffer()
        cls.listener = tf2_ros.TransformListener(cls.buffer)
        cls.pub_js = rospy.Publisher("/lab/joint_states", JointState, queue_size=1)
        rospy.wait_for_service("/lab/ik_node/solve", timeout=TIMEOUT)
        cls.solve = rospy.ServiceProxy("/lab/ik_node/solve", SolveIK)

    def tf_camera_at(self, q) -> np.ndarray:
        """base_link -> optical frame as robot_state_publisher publishes it for joints ``q``: sent
        as joint_states stamped now, read back from tf at that stamp (sent again until it is there)."""
        deadline = rospy.Time.now() + rospy.Duration(TIMEOUT)
        while not rospy.is_shutdown() and rospy.Time.now() < deadline:
            stamp = rospy.Time.now()
            self.pub_js.publish(conv.joint_state_msg(ARM_JOINTS, list(q), [0.0] * 6, stamp))
            try:
                tf = self.buffer.lookup_transform(BASE_FRAME, CAMERA_FRAME, stamp, rospy.Duration(0.5))
            except conv.TF_ERRORS:
                continue
            return conv.msg_to_transform(tf.transform)
        self.fail(f"no tf {BASE_FRAME} -> {CAMERA_FRAME} for joints {list(q)}")

    def request(self, solve, pose: np.ndarray, seed):
        msg = PoseStamped()
        msg.header.frame_id = BASE_FRAME
        msg.pose = conv.pose_to_msg(pose)
        return solve(pose=msg, seed_joints=list(seed))

    def assert_same_pose(self, a: np.ndarray, b: np.ndarray, tol_m=1e-3, tol_rad=1e-3):
        self.assertLess(np.linalg.norm(a[:3, 3] - b[:3, 3]), tol_m, (a, b))
        self.assertLess(rotation_angle(a[:3, :3].T @ b[:3, :3]), tol_rad, (a, b))

    def test_1_the_lab_mount_is_not_the_packaged_one(self):
        # Else the checks below could not tell the two descriptions apart.
        offset = np.linalg.norm(self.tf_camera_at(Q0)[:3, 3] - default_robot().fk(Q0, CAMERA_FRAME)[:3, 3])
        self.assertGreater(offset, 0.02)

    def test_2_fk_matches_tf(self):
        # Asked for the pose tf shows at Q0 and seeded there, ik_node stays at Q0: its forward
        # kinematics put the camera where tf does (else LMA moves the joints to close the gap).
        res = self.request(self.solve, self.tf_camera_at(Q0), Q0)
        self.assertTrue(res.success, res.message)
        np.testing.assert_allclose(res.joint_positions, Q0, atol=1e-4)
        self.assertLess(res.position_error_m, 1e-3)

    def test_3_ik_lands_where_tf_says(self):
        target = self.tf_camera_at(Q1)
        res = self.request(self.solve, target, Q0)
        self.assertTrue(res.success, res.message)
        self.assertGreater(np.max(np.abs(np.array(res.joint_positions) - Q0)), 0.05)  # it had to move
        self.assert_same_pose(self.tf_camera_at(res.joint_positions), target)

    def run_node(self, ns: str, node: str, *args: str, description: str | None = None):
        if description is not None:
            rospy.set_param(f"{ns}/robot_description", description)
        return subprocess.Popen([node, f"__ns:={ns}", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})

    def test_4_without_robot_description_the_packaged_urdf_stands_in(self):
        self.assertFalse(rospy.has_param("/robot_description"))
        self.assertFalse(rospy.has_param("/fallback/robot_description"))
        proc = self.run_node("/fallback", "ik_node")
        try:
            rospy.wait_for_service("/fallback/ik_node/solve", timeout=TIMEOUT)
            solve = rospy.ServiceProxy("/fallback/ik_node/solve", SolveIK)
            packaged = default_robot().fk(Q1, CAMERA_FRAME)
            res = self.request(solve, packaged, Q1)  # the packaged camera's pose at Q1: no motion needed
            self.assertTrue(res.success, res.message)
            np.testing.assert_allclose(res.joint_positions, Q1, atol=1e-4)
            lab = self.request(solve, self.tf_camera_at(Q1), Q1)  # the lab's pose is elsewhere for it
            self.assertGreater(np.max(np.abs(np.array(lab.joint_positions) - Q1)), 1e-3, lab)
        finally:
            proc.send_signal(signal.SIGINT)  # rospy shuts down cleanly on it
            out, _ = proc.communicate(timeout=TIMEOUT)
        self.assertIn("from the packaged urdf/ur5e_camera.urdf (no robot_description parameter)", out)

    def test_5_a_description_without_the_chain_stops_start_up_naming_the_frame(self):
        broken = lab_description("--no-optical-frame")
        for ns, node, args in (("/broken_ik", "ik_node", ()), ("/broken_planner", "planner_node", ("_planner:=rvp",))):
            proc = self.run_node(ns, node, *args, description=broken)
            out, _ = proc.communicate(timeout=TIMEOUT)
            self.assertEqual(proc.returncode, 1, out)
            self.assertIn(f"{ns}/robot_description", out)
            self.assertIn("has no link 'camera_color_optical_frame'", out)


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "ik_description", IkDescriptionTest)
