#!/usr/bin/env python3
"""rostest: replay.launch plays a demonstration bag with --clock into planner_node (no simulator)."""
import time
import unittest
from pathlib import Path

import numpy as np
import rosbag
import rospy
import rostest
from std_srvs.srv import SetBool

from harvest_view_planning.msg import ViewAction


class ReplayTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("replay_test")
        cls.bag = Path(rospy.get_param("~bag"))  # written by test/rostest/demonstration_bag before the nodes started
        with rosbag.Bag(str(cls.bag)) as b:
            cls.t_start, cls.t_end = b.get_start_time(), b.get_end_time()
            cls.topics = set(b.get_type_and_topic_info().topics)
        received = []
        sub = rospy.Subscriber("view_planner/action", ViewAction, received.append, queue_size=100)
        rospy.wait_for_service("planner/start", timeout=90.0)  # planner_node is up (policy loaded)
        rospy.wait_for_service("play/pause_playback", timeout=90.0)
        deadline = time.monotonic() + 30.0
        while sub.get_num_connections() == 0 and time.monotonic() < deadline:  # before playback starts
            time.sleep(0.05)
        assert sub.get_num_connections() > 0, "view_planner/action never connected"
        rospy.ServiceProxy("play/pause_playback", SetBool)(False)
        deadline = time.monotonic() + 60.0  # the bag lasts 2.6 s
        while time.monotonic() < deadline and rospy.Time.now().to_sec() < cls.t_end - 0.15:
            time.sleep(0.1)
        # What arrived by the bag's end, in order; an action still in flight is left out rather
        # than waited for (none of the checks needs the last one).
        cls.actions = list(received)

    def test_0_replay_launch_runs_on_the_bags_clock(self):
        self.assertIs(rospy.get_param("/use_sim_time"), True)

    def test_1_the_bag_holds_what_the_planner_needs(self):
        for topic in ("/camera/color/image_raw", "/camera/aligned_depth_to_color/image_raw", "/tf"):
            self.assertIn(topic, self.topics)
        self.assertNotIn("/clock", self.topics)  # the clock comes from rosbag play --clock

    def test_2_the_planner_publishes_actions_from_the_bag(self):
        acts = [a for a in self.actions if a.source == "act"]
        self.assertEqual(len(acts), len(self.actions), "only planner_node publishes on view_planner/action")
        self.assertIn("/view_planner/action", self.topics)  # the expert's, which replay.launch does not play
        self.assertGreaterEqual(len(acts), 10, f"{len(acts)} actions during a {self.t_end - self.t_start:.1f} s bag")
        self.assertEqual([a.step for a in acts], list(range(len(acts))))

    def test_3_actions_are_finite_and_within_limits(self):
        for a in self.actions:
            v = np.array([a.twist.linear.x, a.twist.linear.y, a.twist.linear.z])
            w = np.array([a.twist.angular.x, a.twist.angular.y, a.twist.angular.z])
            self.assertTrue(np.all(np.isfinite(v)) and np.all(np.isfinite(w)), a)
            # The policy imitates an expert that moves within ik_node's limits (0.10 m/s, 0.5 rad/s);
            # allow its raw output twice that (ik_node scales anything faster down).
            self.assertLess(np.linalg.norm(v), 0.2, a)
            self.assertLess(np.linalg.norm(w), 1.0, a)
            self.assertAlmostEqual(a.duration, 0.1)
            self.assertEqual(a.header.frame_id, "camera_color_optical_frame")

    def test_4_stamps_come_from_the_bags_clock(self):
        stamps = np.array([a.header.stamp.to_sec() for a in self.actions])
        self.assertGreaterEqual(len(stamps), 10)
        self.assertTrue(np.all(stamps >= self.t_start - 1e-6), stamps)
        self.assertTrue(np.all(stamps <= self.t_end + 1.0), (stamps, self.t_end))
        self.assertTrue(np.all(np.diff(stamps) > 0), stamps)  # never two on one stamp (the rate is make bench's)


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "replay", ReplayTest)
