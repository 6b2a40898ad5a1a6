#!/usr/bin/env python3
"""rostest: recorder_node refuses episode names that are paths, and never overwrites a bag."""
import hashlib
import unittest
import uuid
from pathlib import Path

import rosbag
import rospy
import rostest
from std_srvs.srv import Trigger

from harvest_view_planning.msg import ViewAction
from harvest_view_planning.srv import StartEpisode

ARGS = dict(seed=11, crop="pepper", occlusion="light", viewpoint=0, density=0, demonstrator="test")


def digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class RecorderNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("recorder_node_test")
        cls.bag_dir = Path(rospy.get_param("~bag_dir"))
        for name in ("recorder/start", "recorder/stop"):
            rospy.wait_for_service(name, timeout=60.0)
        cls.start = rospy.ServiceProxy("recorder/start", StartEpisode)
        cls.stop = rospy.ServiceProxy("recorder/stop", Trigger)
        cls.pub = rospy.Publisher("view_planner/action", ViewAction, queue_size=100)
        cls.token = uuid.uuid4().hex[:8]  # names of this run only, should bag_dir outlive it

    def test_1_names_that_are_paths_are_refused_and_nothing_is_written(self):
        outside = [self.bag_dir.parent / f"escape_{self.token}.bag", Path(f"/tmp/abs_{self.token}.bag")]
        before = sorted(p.name for p in self.bag_dir.iterdir())
        for name in (f"../escape_{self.token}", f"/tmp/abs_{self.token}", f"sub/{self.token}", "..", ".",
                     f"..\\{self.token}"):
            r = self.start(name=name, **ARGS)
            self.assertFalse(r.success, name)
            self.assertTrue("path separator" in r.message or "not allowed" in r.message, r.message)
        for p in outside:
            self.assertFalse(p.exists() or Path(str(p) + ".active").exists(), p)
        self.assertEqual(sorted(p.name for p in self.bag_dir.iterdir()), before)
        # ... and the recorder still works.
        r = self.start(name=f"fine_{self.token}", **ARGS)
        self.assertTrue(r.success, r.message)
        self.assertTrue(self.stop().success)
        self.assertTrue((self.bag_dir / f"fine_{self.token}.bag").is_file())

    def record(self, name, actions):
        r = self.start(name=name, **ARGS)
        self.assertTrue(r.success, r.message)
        while self.pub.get_num_connections() == 0:
            rospy.sleep(0.05)
        for k in range(actions):
            msg = ViewAction(step=k, source="test", duration=0.1)
            msg.header.stamp = rospy.Time.now()
            self.pub.publish(msg)
        stop = self.stop()  # however many actions made it in: the bag holds at least its metadata
        self.assertTrue(stop.success, stop.message)
        return r

    def test_2_a_reused_name_never_overwrites_the_bag(self):
        name = f"episode_{self.token}"
        first = self.record(name, 20)
        self.assertEqual(first.bag_path, str(self.bag_dir / f"{name}.bag"))
        self.assertEqual(first.message, "recording")
        original = digest(first.bag_path)
        second = self.record(name, 3)
        self.assertEqual(second.bag_path, str(self.bag_dir / f"{name}_1.bag"))
        self.assertIn(f"{name}.bag exists", second.message)  # it says so
        self.assertEqual(digest(first.bag_path), original)  # the first bag is untouched
        with rosbag.Bag(second.bag_path) as bag:
            self.assertTrue(bag.get_message_count() > 0)
        third = self.start(name=f"{name}.bag", **ARGS)  # a .bag suffix is the same name
        self.assertTrue(third.success, third.message)
        self.assertEqual(third.bag_path, str(self.bag_dir / f"{name}_2.bag"))
        self.assertTrue(self.stop().success)


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "recorder_node_names", RecorderNodeTest)
