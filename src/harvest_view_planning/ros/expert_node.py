"""expert_node: the scripted expert as a ROS planner.

The expert needs privileged ground truth, so this node keeps its own copy of the world: on
``expert/start`` (StartEpisode) it builds the same seeded scene sim_node has (scenes are
deterministic), then at ``rate_hz`` (simulated time) it mirrors the arm from ``joint_states``,
asks the same :class:`~harvest_view_planning.planners.expert.ScriptedExpert` as the in-process runner for
a twist, and publishes it as a ViewAction on ``view_planner/action``. ``view_planner/ik_status``
tells it when the arm refused a step. Its state (idle, running, done, failed, with the step)
goes out on ``expert/state`` (std_msgs/String, JSON).
"""
from __future__ import annotations

import json
import threading

import numpy as np
import rospy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from harvest_view_planning.msg import IkStatus, ViewAction
from harvest_view_planning.srv import StartEpisode, StartEpisodeResponse

from ..world.config import SceneConfig
from ..episodes.episode import Observation
from ..errors import HvpError
from ..planners.expert import ScriptedExpert
from ..arm.motion import MotionExecutor, ViewCommand
from ..arm.robot import CAMERA_FRAME
from ..world.sim import Simulator
from . import conversions as conv
from .params import private_params


class ExpertNode:
    def __init__(self, sim: Simulator, expert: ScriptedExpert, rate_hz: float = 10.0, max_steps: int = 50,
                 hold_steps: int = 3):
        self.sim = sim
        self.expert = expert
        self.rate_hz = rate_hz
        self.max_steps = max_steps
        self.hold_steps = hold_steps
        self._lock = threading.Lock()
        self._joints: np.ndarray | None = None
        self._last_ok = True
        self.executor = MotionExecutor(sim.kinematics)
        self.state = "idle"
        self.step = 0
        self._held = 0
        self.pub_action = rospy.Publisher("view_planner/action", ViewAction, queue_size=5)
        self.pub_state = rospy.Publisher("expert/state", String, queue_size=5, latch=True)
        rospy.Subscriber("joint_states", JointState, self._on_joints, queue_size=5)
        rospy.Subscriber("view_planner/ik_status", IkStatus, self._on_ik, queue_size=10)
        self.srv = rospy.Service("expert/start", StartEpisode, self._on_start)
        self._publish_state()

    def _on_joints(self, msg: JointState) -> None:
        q = conv.arm_joints(msg)
        if q is not None:
            self._joints = q

    def _on_ik(self, msg: IkStatus) -> None:
        if msg.source == self.expert.name and not msg.success:
            self._last_ok = False

    def _publish_state(self) -> None:
        self.pub_state.publish(String(data=json.dumps({"state": self.state, "step": self.step})))

    def _on_start(self, req) -> StartEpisodeResponse:
        try:
            with self._lock:
                reset = self.sim.reset(int(req.seed), SceneConfig(crop=req.crop, occlusion=req.occlusion),
                                       int(req.viewpoint), int(req.density) or None)
                if self._joints is not None:
                    self._mirror()
                self.expert.reset(self.sim, reset)
                self.step, self._held, self._last_ok = 0, 0, True
                self.state = "running"
        except (HvpError, ValueError) as err:
            rospy.logwarn("expert_node: start refused: %s", err)
            return StartEpisodeResponse(success=False, message=str(err))
        self._publish_state()
        return StartEpisodeResponse(success=True, message=f"expert running on scene {req.seed}")

    def _mirror(self) -> None:
        self.sim.follower.reset(self._joints)
        self.sim.world.set_joints(self._joints)

    def tick(self) -> None:
        with self._lock:
            if self.state != "running" or self._joints is None:
                return
            # The copy of the arm follows the expert's own commands as ik_node executes them (the
            # same MotionExecutor), like the in-process runner; it re-syncs from joint_states at
            # the start and whenever ik_node refused a step. Mirroring the lagging joint_states
            # every tick made the closed loop chase its own delay.
            if self.step == 0 or not self._last_ok:
                self._mirror()
            obs = Observation(np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1), np.float32), np.zeros(6), self.step,
                              self.step / self.rate_hz, self._last_ok)
            self._last_ok = True
            twist = np.asarray(self.expert.act(obs), dtype=float)
            plan = self.executor.plan(ViewCommand(twist, 1.0 / self.rate_hz), self.sim.joints)
            if plan.success and plan.joints is not None:
                self.sim.follower.reset(plan.joints)
                self.sim.world.set_joints(plan.joints)
            done = self.expert.done() and not np.any(twist)
            if self.expert.failed:
                self.state = "failed"
            elif done:
                self._held += 1
                if self._held > self.hold_steps:
                    self.state = "done"
            elif self.step >= self.max_steps:
                self.state = "failed"
            if self.state == "running":
                self.pub_action.publish(conv.view_action_msg(twist, rospy.Time.now(), CAMERA_FRAME, 1.0 / self.rate_hz,
                                                             self.step, self.expert.name))
                self.step += 1
        if self.state != "running":
            rospy.loginfo("expert_node: episode %s after %d steps", self.state, self.step)
        self._publish_state()

    def spin(self) -> None:
        conv.spin_at(self.rate_hz, self.tick)


def main() -> None:
    rospy.init_node("expert_node")
    params = private_params()
    node = ExpertNode(Simulator(), ScriptedExpert(), float(params.get("rate_hz", 10.0)),
                      int(params.get("max_steps", 50)), int(params.get("hold_steps", 3)))
    rospy.loginfo("expert_node: ready; call expert/start")
    node.spin()
