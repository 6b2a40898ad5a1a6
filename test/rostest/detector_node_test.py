#!/usr/bin/env python3
"""rostest: detector_node finds the target fruit in a rendered test scene, publishes an annotated
image, and skips images it cannot use (saying why on /rosout) without dying."""
import threading
import unittest

import numpy as np
import rospy
import rostest
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import Image

from harvest_view_planning.world.config import SceneConfig
from harvest_view_planning.detector.boxes import iou, projected_box
from harvest_view_planning.common.geometry import look_at
from harvest_view_planning.msg import Detection2DArray
from harvest_view_planning.ros import conversions as conv
from harvest_view_planning.world.sim import Simulator


def rendered_view():
    """Test scene 1000000 (pepper, heavy occlusion) seen whole from an ideal probe direction."""
    sim = Simulator()
    try:
        sim.reset(1000000, SceneConfig(crop="pepper", occlusion="heavy"), 0)
        target = sim.world.scene.target_position
        pose = look_at(target + 0.3 * sim.check.ideal_directions[0], target)
        cam = sim.config.camera
        frame = sim.world.render(pose, cam.width, cam.height, segmentation=False)
        box = projected_box(sim.world.scene.target_vertices_world(), pose, cam.width, cam.height, cam.vfov_deg)
    finally:
        sim.close()
    return frame.rgb, box


class DetectorNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("detector_node_test")
        cls.rgb, cls.target_box = rendered_view()
        cls.pub = rospy.Publisher("test_camera/image_raw", Image, queue_size=5)
        cls.got = {}
        cls.cond = threading.Condition()
        rospy.Subscriber("test_camera/detections", Detection2DArray, cls._store("detections"))
        rospy.Subscriber("test_camera/detections_image", Image, cls._store("image"))
        rospy.Subscriber("/rosout", Log, cls._store("rosout"))
        deadline = rospy.Time.now() + rospy.Duration(90)
        while cls.pub.get_num_connections() == 0 and rospy.Time.now() < deadline:
            rospy.sleep(0.1)  # the node loads torch and the model first

    @classmethod
    def _store(cls, key):
        def cb(msg):
            with cls.cond:
                cls.got.setdefault(key, []).append(msg)
                cls.cond.notify_all()
        return cb

    def send_until(self, key, make_msg, timeout_s=30.0):
        """Publish (re-publishing every 0.5 s) until a ``key`` message for that image's frame arrives."""
        with self.cond:
            self.got.pop(key, None)
        deadline = rospy.Time.now() + rospy.Duration(timeout_s)
        msg = make_msg()
        while rospy.Time.now() < deadline:
            self.pub.publish(msg)
            with self.cond:
                self.cond.wait_for(lambda: any(m.header.frame_id == msg.header.frame_id for m in self.got.get(key, [])),
                                   timeout=0.5)
                for m in self.got.get(key, []):
                    if m.header.frame_id == msg.header.frame_id:
                        return msg, m
        self.fail(f"no {key} message within {timeout_s} s")

    def good(self, frame_id):
        return conv.rgb_to_msg(self.rgb, rospy.Time.now(), frame_id)

    def test_1_bad_images_are_skipped_and_the_node_keeps_working(self):
        bad = conv._image(np.zeros((480, 640), np.uint16), "mono16", rospy.Time.now(), "bad_encoding")
        empty = Image(encoding="rgb8", width=0, height=0, step=0)
        empty.header.frame_id = "empty"
        truncated = Image(encoding="rgb8", width=640, height=480, step=1920, data=b"\0" * 100)
        truncated.header.frame_id = "truncated"
        def warned(reason):
            return any(reason in m.msg for m in self.got.get("rosout", []) if m.name == "/detector_node"
                       and m.level == Log.WARN)
        # The node keeps only the newest image: send the next one once it has warned about this one.
        for m, reason in ((bad, "'mono16' is not a colour image"), (empty, "empty image (0x0)"),
                          (truncated, "truncated image")):
            self.pub.publish(m)
            with self.cond:
                self.assertTrue(self.cond.wait_for(lambda: warned(reason), timeout=30.0), reason)
        sent, reply = self.send_until("detections", lambda: self.good("after_bad_images"))
        self.assertEqual(reply.header.stamp, sent.header.stamp)
        # Its answer to the good image came after anything it sent for the bad ones: there was none.
        self.assertFalse([d for d in self.got.get("detections", []) if d.header.frame_id in ("bad_encoding", "empty", "truncated")])

    def test_2_the_target_fruit_is_detected(self):
        sent, reply = self.send_until("detections", lambda: self.good("camera_color_optical_frame"))
        self.assertEqual((reply.image_width, reply.image_height), (640, 480))
        self.assertGreater(len(reply.detections), 0)
        scores = [d.score for d in reply.detections]
        self.assertEqual(scores, sorted(scores, reverse=True))
        best = max(reply.detections, key=lambda d: iou(np.array([d.x_min, d.y_min, d.x_max, d.y_max]), self.target_box))
        self.assertEqual(best.class_name, "fruit")
        self.assertGreater(iou(np.array([best.x_min, best.y_min, best.x_max, best.y_max]), self.target_box), 0.6)
        self.assertGreater(best.score, 0.6)

    def test_3_an_annotated_image_for_rviz(self):
        _, img = self.send_until("image", lambda: self.good("annotated"))
        self.assertEqual((img.encoding, img.width, img.height), ("rgb8", 640, 480))
        drawn = np.frombuffer(img.data, np.uint8).reshape(480, 640, 3)
        self.assertGreater(np.abs(drawn.astype(int) - self.rgb.astype(int)).sum(), 0)  # boxes were drawn


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "detector_node_behaviour", DetectorNodeTest)
