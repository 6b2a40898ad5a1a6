#!/usr/bin/env python3
"""rostest: demo.launch reaches the ideal view on scene 1000003, viewpoint 3 (see demo.test)."""
import time
import unittest
from pathlib import Path

import rospy
import rostest

from harvest_view_planning.experiments.evaluate import read_results
from harvest_view_planning.msg import TargetVisibility

SCENE = 1000003
# At least these (evaluate.episode_row's fields; test_demo.py checks that the rows have exactly its fields).
ROW_FIELDS = ["seed", "crop", "occlusion", "viewpoint", "planner", "success", "time_s", "steps", "path_length_m",
              "joint_travel_rad", "ik_failures", "initial_visible_fraction", "final_visible_fraction",
              "wall_time_per_step_s"]


class DemoTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("demo_test")
        cls.out = Path(rospy.get_param("~out_dir"))
        cls.ideal = []
        rospy.Subscriber("sim/target_visibility", TargetVisibility,
                         lambda m: m.ideal_view and m.scene_seed == SCENE and cls.ideal.append(m), queue_size=20)
        started = time.time()
        summary = cls.out / "summary.json"
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline:
            if summary.is_file() and summary.stat().st_mtime > started:
                try:  # demo_node writes summary.json last, after episodes.csv and the pictures
                    cls.rows, cls.summary = read_results(cls.out)
                    break
                except ValueError:  # read while being written: not whole JSON yet
                    pass
            time.sleep(0.2)
        else:
            raise AssertionError(f"no complete {summary} within 150 s")

    def test_1_the_episode_reaches_the_ideal_view_within_50_steps(self):
        self.assertEqual(len(self.rows), 1)
        row = self.rows[0]
        self.assertEqual((row["seed"], row["viewpoint"], row["occlusion"], row["planner"]),
                         (SCENE, 3, "light", "act"))
        self.assertTrue(row["success"], row)
        self.assertLessEqual(row["steps"], 50)
        self.assertLessEqual(row["time_s"], 5.0)
        self.assertGreater(row["final_visible_fraction"], 0.95)
        self.assertEqual(self.summary["successes"], 1)

    def test_2_the_simulators_ground_truth_saw_it(self):
        self.assertTrue(self.ideal, "no TargetVisibility with ideal_view on the scene")

    def test_3_results_have_hvp_evaluates_fields_and_the_pictures(self):
        self.assertLessEqual(set(ROW_FIELDS), set(self.rows[0]))
        for key in ("success_rate", "success_rate_ci95", "mean_time_s", "mean_steps", "mean_path_length_m",
                    "mean_joint_travel_rad", "ik_failures", "wall_time_per_step_ms", "per_crop"):
            self.assertIn(key, self.summary)
        self.assertTrue((self.out / "trajectories.png").is_file())
        self.assertTrue((self.out / f"episode_00_scene_{SCENE}.png").is_file())


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "demo", DemoTest)
