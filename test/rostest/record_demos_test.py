#!/usr/bin/env python3
"""rostest: one expert episode recorded to a bag through the live graph; discard leaves nothing."""
import json
import time
import unittest
from pathlib import Path

import rospy
import rostest
from std_msgs.msg import String
from std_srvs.srv import Trigger

from harvest_view_planning.ros.bags import read_episode_bag
from harvest_view_planning.srv import ResetScene, StartEpisode


class RecordDemosTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("record_demos_test")
        cls.bag_dir = Path(rospy.get_param("~bag_dir"))
        for name in ("sim/reset", "recorder/start", "recorder/stop", "recorder/discard", "expert/start"):
            rospy.wait_for_service(name, timeout=120.0)
        cls.reset = rospy.ServiceProxy("sim/reset", ResetScene)
        cls.start = rospy.ServiceProxy("recorder/start", StartEpisode)
        cls.stop = rospy.ServiceProxy("recorder/stop", Trigger)
        cls.discard = rospy.ServiceProxy("recorder/discard", Trigger)
        cls.expert = rospy.ServiceProxy("expert/start", StartEpisode)
        cls.state = {"state": "idle"}
        rospy.Subscriber("expert/state", String, lambda m: cls.state.update(json.loads(m.data)))

    def test_1_one_expert_episode_becomes_a_readable_bag(self):
        args = dict(seed=11, crop="pepper", occlusion="light", viewpoint=0, density=0, demonstrator="expert")
        self.assertTrue(self.reset(seed=11, crop="pepper", occlusion="light", viewpoint=0, density=0).success)
        rospy.sleep(0.5)
        r = self.start(name="one_episode", **args)
        self.assertTrue(r.success, r.message)
        self.assertFalse(self.start(name="another", **args).success)  # one episode at a time
        self.state["state"] = "starting"
        self.assertTrue(self.expert(name="", **args).success)
        deadline = time.monotonic() + 200
        while self.state["state"] in ("starting", "running") and time.monotonic() < deadline:
            time.sleep(0.1)
        self.assertEqual(self.state["state"], "done")
        rospy.sleep(0.3)
        self.assertTrue(self.stop().success)
        bag = self.bag_dir / "one_episode.bag"
        self.assertTrue(bag.is_file())
        self.assertFalse(Path(str(bag) + ".active").exists())
        ep = read_episode_bag(bag)
        self.assertTrue(ep.metadata["success"])
        self.assertEqual(ep.metadata["seed"], 11)
        self.assertGreater(ep.length, 5)
        self.assertTrue(ep.ideal_view[-1])
        self.assertLess(ep.visible_fraction[0], 0.6)

    def test_2_discard_leaves_no_bag(self):
        r = self.start(seed=11, crop="pepper", occlusion="light", viewpoint=0, density=0, demonstrator="expert",
                       name="discarded")
        self.assertTrue(r.success)
        rospy.sleep(0.5)
        self.assertTrue(self.discard().success)
        self.assertFalse((self.bag_dir / "discarded.bag").exists())
        self.assertFalse((self.bag_dir / "discarded.bag.active").exists())
        self.assertFalse(self.stop().success)  # nothing open any more


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "record_demos", RecordDemosTest)
