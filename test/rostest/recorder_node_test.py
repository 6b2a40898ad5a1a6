#!/usr/bin/env python3
"""rostest: recorder_node refuses episode names that are paths, never overwrites a bag, and
writes the static transforms into every bag."""
import hashlib
import unittest
import uuid
import xmlrpc.client
from pathlib import Path

import rosbag
import rosgraph
import rospy
import rostest
from geometry_msgs.msg import TransformStamped
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from harvest_view_planning.msg import ViewAction
from harvest_view_planning.arm.robot import default_robot
from harvest_view_planning.srv import StartEpisode

ARGS = dict(seed=11, crop="pepper", occlusion="light", viewpoint=0, density=0, demonstrator="test")


def digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def inbound_connections(node, topic):
    """How many publishers of ``topic`` the node is connected to (its getBusInfo)."""
    uri = rosgraph.Master(rospy.get_name()).lookupNode(node)
    _, _, info = xmlrpc.client.ServerProxy(uri).getBusInfo(rospy.get_name())
    return sum(1 for c in info if c[4] == topic and c[2] == "i")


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

    def test_3_every_bag_carries_the_static_transforms(self):
        # robot_state_publisher latched the URDF's fixed joints once, long before any episode; a
        # second static publisher (as a calibration node would be) adds a frame of its own.
        calib = TransformStamped()
        calib.header.stamp = rospy.Time.now()
        calib.header.frame_id, calib.child_frame_id = "camera_color_optical_frame", f"calib_{self.token}"
        calib.transform.rotation.w = 1.0
        pub = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
        pub.publish(TFMessage(transforms=[calib]))
        fixed = {j.child for j in default_robot().joints.values() if not j.actuated}
        self.assertIn("camera_color_optical_frame", fixed)
        while inbound_connections("/recorder_node", "/tf_static") < 2 and not rospy.is_shutdown():
            rospy.sleep(0.05)  # the latched messages go out as the recorder connects
        for name in (f"static_a_{self.token}", f"static_b_{self.token}"):
            path = self.record(name, 3).bag_path
            with rosbag.Bag(path) as bag:
                first = next(bag.read_messages(topics=["/episode/metadata"]))
                static = [(msg, t) for _, msg, t in bag.read_messages(topics=["/tf_static"])]
            self.assertTrue(static, f"{path} holds no /tf_static")
            msg, t = static[0]
            self.assertEqual(t, first.timestamp)  # written with the opening metadata
            self.assertEqual({x.child_frame_id for x in msg.transforms}, fixed | {calib.child_frame_id})


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "recorder_node_names", RecorderNodeTest)
