#!/usr/bin/env python3
"""rostest: planner_node refuses frames it cannot plan on (all-NaN depth, 4x3, 0x0, stale), says
why once, sends nothing meanwhile, and plans again on the next usable frame; planner/start while
an episode runs is refused (see planner_bad_input.test)."""
import threading
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from harvest_view_planning.msg import PlannerState, ViewAction
from harvest_view_planning.arm.robot import BASE_FRAME, CAMERA_FRAME
from harvest_view_planning.ros import conversions as conv
from waiting import wait_until as until

W, H = 128, 96  # the shipped policy's input size
HOLD_TICKS = 20  # control ticks (10 Hz) the refusal must hold for


class PlannerBadInputTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("planner_bad_input_test")
        pose = np.eye(4)
        pose[:3, 3] = (0.4, 0.0, 0.5)
        cls.tf = tf2_ros.StaticTransformBroadcaster()
        cls.tf.sendTransform(conv.transform_stamped(pose, rospy.Time.now(), BASE_FRAME, CAMERA_FRAME))
        cls.actions, cls.states, cls.log = [], [], []
        rospy.Subscriber("view_planner/action", ViewAction, cls.actions.append, queue_size=None)
        rospy.Subscriber("view_planner/state", PlannerState, cls.states.append, queue_size=None)
        rospy.Subscriber("/rosout", Log, lambda m: m.name == "/planner_node" and cls.log.append(m.msg), queue_size=None)
        cls.pub_rgb = rospy.Publisher("camera/color/image_raw", Image, queue_size=2)
        cls.pub_depth = rospy.Publisher("camera/aligned_depth_to_color/image_raw", Image, queue_size=2)
        cls.mode = "good"
        threading.Thread(target=cls._camera, daemon=True).start()
        rospy.wait_for_service("planner/start", timeout=150.0)

    @classmethod
    def _camera(cls):
        """Frames at 10 Hz (wall time) of the kind ``cls.mode`` names."""
        rng = np.random.default_rng(0)
        rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        depth = np.full((H, W), 0.45, np.float32)
        rate = rospy.Rate(10)
        while not rospy.is_shutdown():
            mode, stamp = cls.mode, rospy.Time.now()
            if mode == "stale":
                stamp -= rospy.Duration(3.0)
            if mode == "empty":
                a = Image(header=conv.header(stamp, CAMERA_FRAME), encoding="rgb8")
                b = Image(header=conv.header(stamp, CAMERA_FRAME), encoding="32FC1")
            else:
                r, d = (rgb[:3, :4], depth[:3, :4]) if mode == "tiny" else (rgb, depth)
                if mode == "grey":
                    r = np.full_like(rgb, 127)  # a covered lens: the done head would call it ideal
                if mode == "nan":
                    d = np.full_like(d, np.nan)
                a, b = conv.rgb_to_msg(r, stamp, CAMERA_FRAME), conv.depth_to_msg(d, stamp, CAMERA_FRAME)
            cls.pub_rgb.publish(a)
            cls.pub_depth.publish(b)
            try:
                rate.sleep()
            except rospy.ROSInterruptException:
                return

    def _actions_resume(self):
        self.__class__.mode = "good"
        n = len(self.actions)
        until(lambda: len(self.actions) > n + 2, 150.0, "actions from usable frames")

    def _refused(self, mode, reason):
        """Frames of ``mode`` are refused for ``reason``: a state says so, no action goes out for
        HOLD_TICKS ticks, the reason is logged once; then usable frames drive the planner again."""
        self._actions_resume()
        self.__class__.mode = mode
        first = []
        until(lambda: first or first.extend(s for s in self.states if s.state == "waiting" and reason in s.message),
              30.0, f"a waiting state saying {reason!r}")
        t_ref = first[0].header.stamp
        until(lambda: sum(s.header.stamp > t_ref and reason in s.message for s in self.states) >= HOLD_TICKS, 30.0,
              f"{HOLD_TICKS} ticks of {reason!r}")
        late = [a.step for a in self.actions if a.header.stamp > t_ref]
        self.assertEqual(late, [], f"actions sent on {mode} frames")
        lines = [m for m in self.log if reason in m]
        self.assertEqual(len([m for m in lines if "repeated" not in m]), 1, lines)
        self._actions_resume()  # the node is alive and plans again

    def test_1_usable_frames_drive_the_planner(self):
        self._actions_resume()
        self.assertEqual(self.actions[0].source, "act")

    def test_2_all_nan_depth_is_refused(self):
        self._refused("nan", "only 0.0 % of the depth pixels have a return")

    def test_3_a_4x3_frame_is_refused(self):
        self._refused("tiny", "a 4x3 frame is smaller than the 128x96 the planner needs")

    def test_4_a_0x0_frame_is_refused(self):
        self._refused("empty", "empty image (colour 0x0, depth 0x0)")

    def test_5_stale_frames_are_logged_once(self):
        self._refused("stale", "s old; waiting for fresh images")

    def test_5b_a_uniform_grey_frame_is_refused(self):
        self._refused("grey", "the colour image is uniform")

    def test_6_start_while_running_is_refused_and_the_episode_goes_on(self):
        self._actions_resume()
        step = self.actions[-1].step
        res = rospy.ServiceProxy("planner/start", Trigger)()
        self.assertFalse(res.success)
        self.assertIn("an episode is running", res.message)
        n = len(self.actions)
        until(lambda: len(self.actions) > n, 30.0, "the next action")
        self.assertGreater(self.actions[-1].step, step, "the episode restarted")


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "planner_bad_input", PlannerBadInputTest)
