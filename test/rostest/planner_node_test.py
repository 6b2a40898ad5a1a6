#!/usr/bin/env python3
"""rostest: planner_node runs the ACT policy on sim images, reports its state, moves the arm,
and obeys stop/reset."""
import unittest

import numpy as np
import rospy
import rostest
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from harvest_view_planning.msg import PlannerState, ViewAction
from harvest_view_planning.robot import ARM_JOINTS


class PlannerNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("planner_node_test")
        for name in ("planner/start", "planner/stop", "planner/reset"):
            rospy.wait_for_service(name, timeout=120.0)

    def joints(self):
        msg = rospy.wait_for_message("joint_states", JointState, timeout=60)
        return np.array([msg.position[msg.name.index(n)] for n in ARM_JOINTS])

    def test_1_actions_flow_and_the_arm_moves(self):
        a = rospy.wait_for_message("view_planner/action", ViewAction, timeout=120)
        self.assertEqual(a.source, "act")
        self.assertAlmostEqual(a.duration, 0.1)
        self.assertEqual(a.header.frame_id, "camera_color_optical_frame")
        self.assertTrue(np.all(np.isfinite([a.twist.linear.x, a.twist.angular.z])))
        q0 = self.joints()
        rospy.sleep(1.0)
        state = rospy.wait_for_message("view_planner/state", PlannerState, timeout=30)
        self.assertIn(state.state, ("running", "done"))
        self.assertGreater(np.abs(self.joints() - q0).max() + (state.state == "done"), 1e-4)

    def test_2_stop_and_reset(self):
        rospy.ServiceProxy("planner/stop", Trigger)()
        rospy.sleep(0.5)
        self.assertIn(rospy.wait_for_message("view_planner/state", PlannerState, timeout=30).state, ("aborted", "done"))
        res = rospy.ServiceProxy("planner/reset", Trigger)()
        self.assertTrue(res.success)
        # autostart picks the episode up again from the current view
        a = rospy.wait_for_message("view_planner/action", ViewAction, timeout=60)
        self.assertLess(a.step, 10)


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "planner_node_behaviour", PlannerNodeTest)
