#!/usr/bin/env python3
"""rostest: kill -9 of ik_node mid-episode is reported as a fault, not as the planner's failure,
and the respawned ik_node serves the next episode. ``~detector`` says whose watch is on:
``planner`` (ik_fault.test: planner_node notices, demo_node reads its fault state) or ``demo``
(ik_fault_demo.test: planner_node's watch is off, demo_node notices on its own).

``~break: controller`` (ik_controller_fault.test): ik_node lives, its arm controller goes. ik_node
sends its trajectories to ``relay/command``, which this node forwards to sim_node's
``arm_controller/command``; mid-episode it drops that subscription, so ik_node refuses every
action ("no controller subscribes to ...") and the episode must end as a fault all the same;
the relay is back for the second episode.

``~break: stopped`` (ik_controller_stopped_demo.test): the relay keeps its subscription and
forwards nothing, as a stopped controller that stays subscribed (ur_robot_driver without External
Control): ik_node must tell it from joint_states ("the arm does not follow the trajectories on
...") and the episode end as a fault; the relay forwards again for the second episode.

``~break: silent`` (ik_joint_states_silent.test): ik_node reads the arm's joint states from
``relay/joint_states``, which this node forwards from sim_node's ``joint_states`` and stops
forwarding mid-episode (a driver cut off): ik_node must refuse every action ("no joint_states
arrive on ...") and the episode end as a fault; the relay forwards again for the second episode."""
import os
import signal
import time
import unittest
import xmlrpc.client
from pathlib import Path

import rosgraph
import rospy
import rostest
from rosgraph_msgs.msg import Log
from sensor_msgs.msg import JointState

from harvest_view_planning.experiments.evaluate import read_results
from trajectory_msgs.msg import JointTrajectory

from harvest_view_planning.msg import IkStatus, PlannerState, ViewAction
from waiting import wait_until as until

FIRST, SECOND = 1000003, 1000004


def pid_of(node: str) -> int:
    api = rosgraph.Master(rospy.get_name()).lookupNode(node)
    code, msg, pid = xmlrpc.client.ServerProxy(api).getPid(rospy.get_name())
    assert code == 1, msg
    return int(pid)


class IkFaultTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rospy.init_node("ik_fault_test")
        cls.out = Path(rospy.get_param("~out_dir"))
        cls.detector = rospy.get_param("~detector")
        cls.states, cls.actions, cls.answers, cls.log = [], [], [], []
        # Arrival order (wall clock), not stamps.
        cls.arrived = {}
        rospy.Subscriber("view_planner/state", PlannerState, lambda m: cls._arrive(cls.states, m), queue_size=None)
        rospy.Subscriber("view_planner/action", ViewAction, lambda m: cls._arrive(cls.actions, m), queue_size=None)
        rospy.Subscriber("view_planner/ik_status", IkStatus, lambda m: cls._arrive(cls.answers, m), queue_size=None)
        rospy.Subscriber("/rosout", Log, lambda m: cls.log.append((m.name, m.msg)), queue_size=None)
        cls.breaks = rospy.get_param("~break", "kill")
        cls.forwarding = True
        if cls.breaks in ("controller", "stopped"):
            cls.to_sim = rospy.Publisher("arm_controller/command", JointTrajectory, queue_size=10)
            cls._relay()
        elif cls.breaks == "silent":
            cls.to_ik = rospy.Publisher("relay/joint_states", JointState, queue_size=10)
            rospy.Subscriber("joint_states", JointState, cls._forward, callback_args=cls.to_ik, queue_size=10)
        started = time.time()
        # A few commands into the first episode, ik_node having answered them, break it for real.
        until(lambda: any(a.step >= 3 for a in cls.actions) and cls.answers, 200.0, "the first episode's commands")
        cls.killed_pid = pid_of("/ik_node")
        if cls.breaks == "controller":
            cls.relay.unregister()
        elif cls.breaks in ("stopped", "silent"):
            cls.forwarding = False  # subscribed, and executing (or publishing) nothing
        else:
            os.kill(cls.killed_pid, signal.SIGKILL)
        cls.t_kill, cls.t_kill_wall = rospy.Time.now(), time.monotonic()
        if cls.detector == "planner":
            until(lambda: cls._fault(), 60.0, "planner_node's fault state")
        cls.t_relay_wall = None
        if cls.breaks in ("controller", "stopped", "silent"):
            if cls.detector == "demo":
                until(lambda: any("the episode ends as a fault" in m for n, m in cls.log if n == "/demo_node"), 60.0,
                      "demo_node's fault line")
            if cls.breaks == "controller":
                cls._relay()  # the controller back for the second episode
            cls.forwarding = True
            cls.t_relay_wall = time.monotonic()
        summary = cls.out / "summary.json"
        until(lambda: summary.is_file() and summary.stat().st_mtime > started, 240.0, "demo_node's summary.json")
        until(lambda: any("episodes reached the ideal view" in m for n, m in cls.log if n == "/demo_node"), 30.0,
              "demo_node's closing summary line (written after summary.json)")
        cls.rows, cls.summary = read_results(cls.out)

    @classmethod
    def _relay(cls):
        cls.relay = rospy.Subscriber("relay/command", JointTrajectory, cls._forward, callback_args=cls.to_sim,
                                     queue_size=10)

    @classmethod
    def _forward(cls, msg, to):
        if cls.forwarding:
            to.publish(msg)

    @classmethod
    def _arrive(cls, into, msg):
        cls.arrived[id(msg)] = time.monotonic()
        into.append(msg)

    @classmethod
    def _fault(cls):
        return next((s for s in cls.states if s.state == "fault"), None)

    def test_1_planner_node_ends_the_episode_as_a_fault_and_sends_nothing_more(self):
        if self.detector != "planner":
            self.skipTest("planner_node's watch is off here")
        fault = self._fault()
        self.assertGreater(fault.header.stamp, self.t_kill)
        self.assertIn("ik_node", fault.message)
        # Nothing more until demo_node resets it for the next episode (its "idle" state after the fault).
        t_fault = self.arrived[id(fault)]
        t_next = next(self.arrived[id(s)] for s in self.states if s.state == "idle" and self.arrived[id(s)] > t_fault)
        late = [a.step for a in self.actions if t_fault < self.arrived[id(a)] < t_next]
        self.assertEqual(late, [])
        lines = [m for n, m in self.log if n == "/planner_node" and "aborted as a fault" in m]
        self.assertEqual(len(lines), 1, lines)

    def test_2_demo_node_writes_it_as_a_fault_not_a_failure(self):
        self.assertEqual([r["seed"] for r in self.rows], [FIRST, SECOND])
        self.assertIn("ik_node", self.rows[0]["fault"])
        self.assertEqual(self.summary["faults"], 1)
        self.assertEqual([e["seed"] for e in self.summary["fault_episodes"]], [FIRST])
        self.assertEqual(self.summary["episodes"], 1)  # judged: the second one only
        lines = [m for n, m in self.log if n == "/demo_node" and "FAULT, not judged" in m]
        self.assertEqual(len(lines), 1, lines)
        self.assertIn(f"scene {FIRST}", lines[0])
        own = [m for n, m in self.log if n == "/demo_node" and "the episode ends as a fault" in m]
        self.assertEqual(len(own), 1 if self.detector == "demo" else 0, own)

    def test_3_ik_node_respawned_and_served_the_next_episode(self):
        if self.breaks in ("controller", "stopped", "silent"):  # the same ik_node, which said why it could not move the arm
            self.assertEqual(pid_of("/ik_node"), self.killed_pid)
            why = {"controller": "lost the arm's controller in the episode: \"no controller subscribes to /relay/command",
                   "stopped": "cannot move the arm: \"the arm does not follow the trajectories on /relay/command",
                   "silent": "cannot move the arm: \"no joint_states arrive on /relay/joint_states: the last came"}[self.breaks]
            self.assertIn(why, self.rows[0]["fault"])
            self.assertTrue(any(a.success and self.arrived[id(a)] > self.t_relay_wall for a in self.answers),
                            "no action executed once the controller was back")
        else:
            self.assertNotEqual(pid_of("/ik_node"), self.killed_pid)
        self.assertEqual(self.rows[1]["fault"], "")
        self.assertTrue(any(self.arrived[id(a)] > self.t_kill_wall for a in self.answers),
                        "no IkStatus from the respawned ik_node")


if __name__ == "__main__":
    rostest.rosrun("harvest_view_planning", "ik_fault", IkFaultTest)
