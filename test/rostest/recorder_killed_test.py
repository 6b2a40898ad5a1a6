#!/usr/bin/env python3
"""rostest: SIGKILL recorder_node mid-episode, then convert what it left (NAME.bag.active)."""
import contextlib
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import tempfile
import unittest
import uuid
import xmlrpc.client
from pathlib import Path

import numpy as np
import rosbag
import rosgraph
import rospy
import rostest
from sensor_msgs.msg import Image, JointState

from harvest_view_planning.cli import main
from harvest_view_planning.episodes.dataset import load_episode
from harvest_view_planning.msg import ViewAction
from harvest_view_planning.arm.robot import ARM_JOINTS
from harvest_view_planning.srv import StartEpisode

ARGS = dict(seed=12, crop="pepper", occlusion="light", viewpoint=0, density=0, demonstrator="test")
W, H = 640, 480  # an image is larger than a bag chunk (768 KiB): each one closes the chunk on disk
ACTIONS = 4


def image(stamp, encoding, data):
    msg = Image(height=H, width=W, encoding=encoding, step=data.nbytes // H, data=data.tobytes())
    msg.header.stamp, msg.header.frame_id = stamp, "camera_color_optical_frame"
    return msg


def counts_on_disk(active):
    """Messages per topic in what is on disk now, read as `rosbag reindex` recovers a copy."""
    with tempfile.TemporaryDirectory() as work:
        copy = Path(work) / "copy.bag"
        shutil.copyfile(active, copy)
        subprocess.run(["rosbag", "reindex", "-q", str(copy)], check=True, capture_output=True)
        with rosbag.Bag(str(copy)) as bag:
            return {topic: info.message_count for topic, info in bag.get_type_and_topic_info().topics.items()}


def record_episode_on_disk(test, name, seed):
    """Open episode ``name`` on /recorder_node and send it ACTIONS steps (joints, depth, colour,
    an action each), then colour images until every action is on disk; returns the episode's
    NAME.bag.active and the node's pid."""
    bag_dir = Path(rospy.get_param("~bag_dir"))
    rospy.wait_for_service("recorder/start", timeout=60.0)
    pubs = {"rgb": rospy.Publisher("camera/color/image_raw", Image, queue_size=100),
            "depth": rospy.Publisher("camera/aligned_depth_to_color/image_raw", Image, queue_size=100),
            "joints": rospy.Publisher("joint_states", JointState, queue_size=100),
            "action": rospy.Publisher("view_planner/action", ViewAction, queue_size=100)}
    r = rospy.ServiceProxy("recorder/start", StartEpisode)(name=name, **ARGS)
    test.assertTrue(r.success, r.message)
    while any(p.get_num_connections() == 0 for p in pubs.values()) and not rospy.is_shutdown():
        rospy.sleep(0.05)
    rng = np.random.default_rng(seed)  # noise: LZ4 cannot shrink it below a chunk
    t0 = rospy.Time.now()
    for k in range(ACTIONS):
        stamp = t0 + rospy.Duration(0.1 * k)
        pubs["joints"].publish(JointState(header=rospy.Header(stamp=stamp), name=list(ARM_JOINTS),
                                          position=[0.0, -1.5, 1.5, -1.5, -1.5, 0.1 * k]))
        pubs["depth"].publish(image(stamp, "32FC1", rng.uniform(0.2, 2.0, (H, W)).astype(np.float32)))
        pubs["rgb"].publish(image(stamp, "rgb8", rng.integers(0, 256, (H, W, 3), dtype=np.uint8)))
        action = ViewAction(step=k, source="test", duration=0.1)
        action.header.stamp = stamp
        action.twist.linear.x = 0.05
        pubs["action"].publish(action)
    active = bag_dir / f"{name}.bag.active"
    k = ACTIONS
    # Await every action on disk: each further image closes the chunk holding what came before.
    while counts_on_disk(active).get("/view_planner/action", 0) < ACTIONS and not rospy.is_shutdown():
        pubs["rgb"].publish(image(t0 + rospy.Duration(0.1 * k), "rgb8",
                                  rng.integers(0, 256, (H, W, 3), dtype=np.uint8)))
        k += 1
    node = rosgraph.Master(rospy.get_name()).lookupNode("/recorder_node")
    return active, xmlrpc.client.ServerProxy(node).getPid(rospy.get_name())[2]


def wait_until_dead(pid):
    """Until the process is dead (a zombie until roslaunch reaps it) or gone. Reaped between the
    two reads, its /proc/PID/stat vanishes: that is gone too (a fresh-clone CI run raised
    FileNotFoundError there)."""
    while True:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().split()[2]
        except FileNotFoundError:
            return
        if state == "Z":
            return
        rospy.sleep(0.05)


class RecorderKilledTest(unittest.TestCase):
    def test_a_killed_recorders_active_bag_is_converted_marked_interrupted(self):
        rospy.init_node("recorder_killed_test")
        bag_dir = Path(rospy.get_param("~bag_dir"))
        name = f"killed_{uuid.uuid4().hex[:8]}"
        active, pid = record_episode_on_disk(self, name, seed=0)
        os.kill(pid, signal.SIGKILL)
        wait_until_dead(pid)
        self.assertTrue(active.is_file() and not (bag_dir / f"{name}.bag").exists())
        before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in bag_dir.iterdir()}

        out = bag_dir.parent / f"ds_{name}"
        stdout = io.StringIO()
        with contextlib.redirect_stdout(stdout):
            self.assertEqual(main(["dataset", "convert", str(bag_dir), "--out", str(out), "--json"]), 0)
        summary = json.loads(stdout.getvalue())
        self.assertEqual(summary["recovered"], [str(active)], summary)
        self.assertEqual(summary["converted"], 1, summary)
        episode = load_episode(next(out.glob("episode_*.hdf5")))
        self.assertTrue(episode.metadata["interrupted"] and not episode.metadata["success"], episode.metadata)
        self.assertEqual(episode.metadata["recovered_from"], active.name)
        self.assertEqual(episode.length, ACTIONS + 1)  # every action, and the closing observation
        after = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in bag_dir.iterdir()}
        self.assertEqual(after, before)  # the .active file untouched, nothing added beside it


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "recorder_killed", RecorderKilledTest)
