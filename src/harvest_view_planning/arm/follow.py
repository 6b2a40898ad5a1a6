"""Does the arm follow the trajectories sent to it?

ik_node sees its controller's *subscription* (no subscriber: every action refused, "no
controller subscribes to ..."). A controller can keep that subscription and execute nothing:
ur_robot_driver's while External Control is not running on the teach pendant, after a
protective stop, with the speed slider at 0 %; a driver whose host lost the network. Then every
action is "executed" and the arm stands still: a planner reads an episode of zero motion as its
own failure, and on a real arm no one is told why nothing moves.

:class:`FollowWatch` notices it from joint_states alone. The arm *stands* while every joint
stays within ``tolerance_rad`` of where it stood; a trajectory sent while it stands that asks a
joint to move further than twice that *asks it to move*. joint_states stamped ``timeout_s`` or
more after the first such trajectory that still show the arm where it stood mean it does not
follow. From then on every action is refused (a reason starting :data:`NOT_FOLLOWING`, which a
planner's :class:`~harvest_view_planning.common.liveness.AnswerWatch` reads as an executor that
can execute nothing: a fault), except one every ``probe_s``, sent all the same to see whether
the arm follows again (the controller restarted: it would never move on its own, so without a
probe it could not be seen). The first joint_states showing the arm moved clears it.

Times are the caller's clock (ROS time in ik_node: simulated under /clock, where a simulator
that runs late runs its clock late too, so a busy machine cannot make a following arm look
stopped). Trajectories that ask for no motion (a planner holding still, a zero twist) ask
nothing: an arm that stands for them follows.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..common.liveness import NOT_FOLLOWING
from ..errors import ConfigError


@dataclass
class FollowConfig:
    """config/ik.yaml, section ``follow``."""

    timeout_s: float = 1.0  # joint_states this long after a trajectory asked the arm to move, still where it stood; 0 = never
    tolerance_rad: float = 0.002  # a joint further than this from where the arm stood: it moved
    probe_s: float = 1.0  # while it does not follow, one action this often is sent all the same

    def __post_init__(self):
        for name in ("timeout_s", "tolerance_rad", "probe_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 and np.isfinite(v)):
                raise ConfigError(f"follow.{name} must be a number >= 0, got {v!r}")
        if self.tolerance_rad == 0:
            raise ConfigError("follow.tolerance_rad must be > 0 (joint_states are never exact)")


class FollowWatch:
    """Whether the arm follows the trajectories sent to ``topic`` (see the module's docstring).

    Call :meth:`measured` with the newest joint_states before each action, :meth:`refusal` to
    know whether it may be sent, and :meth:`sent` with the waypoints of each trajectory sent."""

    def __init__(self, config: FollowConfig | None = None, topic: str = "arm_controller/command"):
        self.config = config or FollowConfig()
        self.topic = topic
        self.forget()

    def forget(self) -> None:
        """Start again (the caller's clock went back: its times are another clock's)."""
        self._still_q: np.ndarray | None = None  # where the arm stands
        self._asked_s: float | None = None  # when a trajectory first asked it to move from there
        self.stuck = ""  # why it does not follow; '' while it does
        self._probe_s = -np.inf  # when the last probe was let through
        self.episodes = 0  # times it was found not following

    def measured(self, joints: np.ndarray, stamp_s: float) -> str:
        """Note the newest joint_states; returns a line to log when the verdict changes
        ('' otherwise): the arm found not following, or moving again."""
        joints = np.asarray(joints, float)
        if self._still_q is None or float(np.max(np.abs(joints - self._still_q))) > self.config.tolerance_rad:
            self._still_q, self._asked_s = joints.copy(), None
            if self.stuck:
                self.stuck = ""
                return "the arm moves again: actions are executed again"
            return ""
        t = self.config.timeout_s
        if self.stuck or t == 0 or self._asked_s is None or stamp_s - self._asked_s < t:
            return ""
        self.stuck = (f"{NOT_FOLLOWING} {self.topic}: joint_states {stamp_s - self._asked_s:.1f} s after a "
                      "trajectory asked it to move still show it where it stood (a controller that is stopped "
                      "but subscribed? ur_robot_driver: External Control not running, a protective stop, the "
                      f"speed slider at 0 %); one action every {self.config.probe_s:g} s is sent to see "
                      "whether it follows again")
        self.episodes += 1
        return self.stuck

    def refusal(self, now_s: float) -> str:
        """Why an action must not be sent now ('' when it may: the arm follows, or a probe is due)."""
        if not self.stuck:
            return ""
        if now_s - self._probe_s >= self.config.probe_s or now_s < self._probe_s:
            self._probe_s = now_s
            return ""
        return self.stuck

    def sent(self, waypoints, now_s: float) -> None:
        """A trajectory with these joint waypoints was sent at ``now_s``."""
        if self._asked_s is not None or self._still_q is None:
            return
        reach = max((float(np.max(np.abs(np.asarray(q, float) - self._still_q))) for q in waypoints), default=0.0)
        if reach > 2 * self.config.tolerance_rad:
            self._asked_s = now_s
