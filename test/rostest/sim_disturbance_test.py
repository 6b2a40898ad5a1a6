#!/usr/bin/env python3
"""rostest: sim_node with disturbance:=sway: the leaves move, so the ground truth of a still
camera's view varies over simulated time, and the image stream changes with it."""
import time
import unittest

import numpy as np
import rospy
import rostest
from sensor_msgs.msg import Image

from harvest_view_planning.msg import TargetVisibility


class SimDisturbanceTest(unittest.TestCase):
    def test_swaying_leaves_change_the_view_of_a_still_camera(self):
        rospy.init_node("sim_disturbance_test")
        vis, frames = [], []
        rospy.Subscriber("sim/target_visibility", TargetVisibility, lambda m: vis.append(m.visible_fraction),
                         queue_size=None)
        rospy.Subscriber("camera/color/image_raw", Image, lambda m: frames.append(bytes(m.data)), queue_size=None)
        deadline = time.monotonic() + 90
        while len(vis) < 40 and time.monotonic() < deadline:  # 4 s of simulated time at 10 Hz
            time.sleep(0.05)
        self.assertGreaterEqual(len(vis), 40, "too few TargetVisibility messages")
        self.assertGreater(max(vis) - min(vis), 0.05, np.round(vis, 3))
        self.assertGreater(len(set(frames[-20:])), 5)  # the published image moves too


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "sim_disturbance", SimDisturbanceTest)
