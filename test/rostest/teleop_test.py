#!/usr/bin/env python3
"""rostest: TeleopNode (in-process, keys from a list) publishes the right ViewActions and calls
the recorder's stop/discard services, which this test advertises itself; no simulator."""
import io
import unittest

import numpy as np
import rospy
import rostest
from std_srvs.srv import Trigger, TriggerResponse

from harvest_view_planning.msg import TargetVisibility, ViewAction
from harvest_view_planning.arm.robot import CAMERA_FRAME
from harvest_view_planning.ros.teleop_node import TeleopNode, TeleopNodeConfig, configs_from_params
from harvest_view_planning.planners.teleop import Teleop, TeleopConfig

TIMEOUT = 10.0


def twist_of(msg):
    t = msg.twist
    return np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z])


class TeleopNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("teleop_test")
        cls.calls = {"stop": 0, "discard": 0}
        cls.srv_stop = rospy.Service("recorder/stop", Trigger, lambda req: cls._called("stop"))
        cls.srv_discard = rospy.Service("recorder/discard", Trigger, lambda req: cls._called("discard"))
        cls.actions = []
        cls.sub = rospy.Subscriber("view_planner/action", ViewAction, cls.actions.append, queue_size=100)
        cls.pub_vis = rospy.Publisher("sim/target_visibility", TargetVisibility, queue_size=5)

    @classmethod
    def _called(cls, name):
        cls.calls[name] += 1
        return TriggerResponse(success=True, message=f"{name} ok")

    def setUp(self):
        del self.actions[:]
        self.calls.update(stop=0, discard=0)

    def make_node(self, keys, out=None, **config):
        node = TeleopNode(TeleopNodeConfig(**config), Teleop(TeleopConfig()), keys, out=out or io.StringIO())
        deadline = rospy.Time.now() + rospy.Duration(TIMEOUT)
        while node.pub.get_num_connections() == 0 and rospy.Time.now() < deadline:
            rospy.sleep(0.05)
        self.assertGreater(node.pub.get_num_connections(), 0, "view_planner/action never connected")
        return node

    def wait_for_actions(self, node):
        """Everything ``node`` published before now: a marker sent on its own publisher arrives
        after them (one connection keeps the order), so no waiting for a count or a quiet spell."""
        marker = ViewAction(source="end_of_test_keys")
        node.pub.publish(marker)
        deadline = rospy.Time.now() + rospy.Duration(TIMEOUT)
        while not any(m.source == marker.source for m in self.actions) and rospy.Time.now() < deadline:
            rospy.sleep(0.01)
        got = list(self.actions)
        self.assertTrue(got and got[-1].source == marker.source, "the marker never arrived")
        return got[:-1]

    def test_1_keys_become_view_actions_and_enter_stops_the_recorder(self):
        node = self.make_node(["w", "d", "l", "e", "w", " ", "\r"])
        self.assertEqual(node.spin(), "end of keys")
        got = self.wait_for_actions(node)
        self.assertEqual(len(got), 5)
        expected = [[0, 0, 0.05, 0, 0, 0], [0.05, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0.25, 0],
                    [0, 0, 0.0625, 0, 0, 0], [0, 0, 0, 0, 0, 0]]
        for msg, tw in zip(got, expected):
            np.testing.assert_allclose(twist_of(msg), tw, atol=1e-12)
            self.assertEqual(msg.source, "teleop")
            self.assertEqual(msg.header.frame_id, CAMERA_FRAME)
            self.assertAlmostEqual(msg.duration, 0.1)
            self.assertGreater(msg.header.stamp.to_sec(), 0.0)
        self.assertEqual([m.step for m in got], [0, 1, 2, 3, 4])
        stamps = [m.header.stamp.to_sec() for m in got]
        self.assertEqual(stamps, sorted(stamps))
        self.assertEqual(self.calls, {"stop": 1, "discard": 0})
        self.assertEqual(node.teleop.step, 0)  # the next episode starts at step 0

    def test_2_discard_calls_the_discard_service_and_restarts_the_steps(self):
        node = self.make_node(["w", "s", "z", "a", "\x7f"])
        node.spin()
        got = self.wait_for_actions(node)
        self.assertEqual([m.step for m in got], [0, 1, 0])
        np.testing.assert_allclose(twist_of(got[2]), [-0.05, 0, 0, 0, 0, 0])
        self.assertEqual(self.calls, {"stop": 0, "discard": 2})

    def test_3_a_missing_recorder_warns_and_the_teleop_goes_on(self):
        node = self.make_node(["\r", "z", "f"], recorder_ns="no_recorder")
        self.assertFalse(node.call_recorder("stop"))  # waits service_timeout_s, warns, and says so
        self.assertEqual(node.spin(), "end of keys")  # Enter did not stop the teleop: the keys after it ran
        got = self.wait_for_actions(node)
        self.assertEqual(len(got), 1)
        np.testing.assert_allclose(twist_of(got[0]), [0, 0.05, 0, 0, 0, 0])
        self.assertEqual(self.calls, {"stop": 0, "discard": 0})

    def test_4_unknown_keys_send_nothing_and_ctrl_c_quits(self):
        node = self.make_node(iter(["?", None, "W", "\x03", "w", "\r"]))
        self.assertEqual(node.spin(), "quit")
        self.assertEqual(self.wait_for_actions(node), [])
        self.assertEqual(self.calls, {"stop": 0, "discard": 0})

    def test_5_callable_key_source_and_the_visibility_status_line(self):
        out = io.StringIO()
        keys = iter([None, None, "w", None, "\x03"])
        node = self.make_node(lambda: next(keys), out=out)
        self.assertIn("no sim/target_visibility yet", node.status_text(node.teleop.press("?")))
        deadline = rospy.Time.now() + rospy.Duration(TIMEOUT)
        while self.pub_vis.get_num_connections() == 0 and rospy.Time.now() < deadline:
            rospy.sleep(0.05)
        self.pub_vis.publish(TargetVisibility(visible_fraction=0.42, ideal_view=True, in_frame=True, distance_m=0.3))
        deadline = rospy.Time.now() + rospy.Duration(TIMEOUT)
        while node.visibility is None and rospy.Time.now() < deadline:
            rospy.sleep(0.05)
        self.assertEqual(node.spin(), "quit")
        self.assertEqual(len(self.wait_for_actions(node)), 1)
        text = out.getvalue()
        self.assertIn("visible 0.42", text)
        self.assertIn("ideal_view YES", text)

    def test_6_params_split_into_the_two_configs(self):
        node_cfg, core_cfg = configs_from_params({"linear_step_mps": 0.03, "recorder_ns": "rec", "duration_s": 0.2})
        self.assertEqual((node_cfg.recorder_ns, node_cfg.source, node_cfg.frame_id), ("rec", "teleop", CAMERA_FRAME))
        self.assertEqual((core_cfg.linear_step_mps, core_cfg.duration_s), (0.03, 0.2))
        from harvest_view_planning.errors import ConfigError
        with self.assertRaisesRegex(ConfigError, "bogus"):
            configs_from_params({"bogus": 1})


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "teleop_behaviour", TeleopNodeTest)
