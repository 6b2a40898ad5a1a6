#!/usr/bin/env python3
"""rostest: planner_node runs the ACT policy on sim images, reports its state, moves the arm,
and obeys stop/reset."""
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from harvest_view_planning.msg import PlannerState, ViewAction
from harvest_view_planning.arm.robot import ARM_JOINTS


class PlannerNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("planner_node_test")
        cls.lock, cls.seen = threading.Lock(), []  # every arm joint vector since the test began
        rospy.Subscriber("joint_states", JointState, cls._on_joints, queue_size=50)
        for name in ("planner/start", "planner/stop", "planner/reset"):
            rospy.wait_for_service(name, timeout=120.0)

    @classmethod
    def _on_joints(cls, msg):
        with cls.lock:
            cls.seen.append([msg.position[msg.name.index(n)] for n in ARM_JOINTS])

    def joint_range(self):
        """The largest change of any joint among the joint_states seen so far (rad)."""
        with self.lock:
            return float(np.ptp(np.array(self.seen), axis=0).max()) if self.seen else 0.0

    def wait_for_state(self, states, timeout_s=30.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            state = rospy.wait_for_message("view_planner/state", PlannerState, timeout=timeout_s).state
            if state in states:
                return state
        self.fail(f"view_planner/state never in {states} within {timeout_s} s (last: {state})")

    def test_1_actions_flow_and_the_arm_moves(self):
        a = rospy.wait_for_message("view_planner/action", ViewAction, timeout=120)
        self.assertEqual(a.source, "act")
        self.assertAlmostEqual(a.duration, 0.1)
        self.assertEqual(a.header.frame_id, "camera_color_optical_frame")
        self.assertTrue(np.all(np.isfinite([a.twist.linear.x, a.twist.angular.z])))
        state = rospy.wait_for_message("view_planner/state", PlannerState, timeout=30)
        self.assertIn(state.state, ("running", "done"))
        # The arm itself moved (joint_states), not only the planner's state: await it.
        deadline = time.monotonic() + 30.0
        while self.joint_range() <= 1e-3 and time.monotonic() < deadline:
            time.sleep(0.05)
        self.assertGreater(self.joint_range(), 1e-3, "the arm never moved")

    def test_2_stop_and_reset(self):
        rospy.ServiceProxy("planner/stop", Trigger)()
        self.wait_for_state(("aborted", "done"))
        res = rospy.ServiceProxy("planner/reset", Trigger)()
        self.assertTrue(res.success)
        # autostart picks the episode up again from the current view
        a = rospy.wait_for_message("view_planner/action", ViewAction, timeout=60)
        self.assertLess(a.step, 10)


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "planner_node_behaviour", PlannerNodeTest)
