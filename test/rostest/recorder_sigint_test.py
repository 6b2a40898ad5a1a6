#!/usr/bin/env python3
"""rostest: SIGINT recorder_node mid-episode; it closes the episode as it shuts down."""
import os
import signal
import unittest
import uuid
from pathlib import Path

import rospy
import rostest

from harvest_view_planning.ros.bags import read_episode_bag
from recorder_killed_test import ACTIONS, ARGS, record_episode_on_disk, wait_until_dead


class RecorderSigintTest(unittest.TestCase):
    def test_a_recorder_stopped_with_sigint_closes_its_episode_marked_interrupted(self):
        rospy.init_node("recorder_sigint_test")
        bag_dir = Path(rospy.get_param("~bag_dir"))
        name = f"sigint_{uuid.uuid4().hex[:8]}"
        active, pid = record_episode_on_disk(self, name, seed=1)  # every action received: on disk
        os.kill(pid, signal.SIGINT)  # as Ctrl-C in its terminal
        wait_until_dead(pid)
        bag = bag_dir / f"{name}.bag"
        self.assertTrue(bag.is_file(), sorted(p.name for p in bag_dir.iterdir()))
        self.assertFalse(active.exists())
        episode = read_episode_bag(bag)
        self.assertTrue(episode.metadata["interrupted"], episode.metadata)
        self.assertFalse(episode.metadata["success"], episode.metadata)
        self.assertEqual(episode.metadata["seed"], ARGS["seed"])
        self.assertEqual(episode.length, ACTIONS + 1)  # every action, and the closing observation


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "recorder_sigint", RecorderSigintTest)
