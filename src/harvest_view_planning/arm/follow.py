"""Does the arm follow the trajectories sent to it?

ik_node sees its controller's *subscription* (no subscriber: every action refused, "no
controller subscribes to ..."). A controller can keep that subscription and execute nothing:
ur_robot_driver's while External Control is not running on the teach pendant, after a
protective stop, with the speed slider at 0 %. Then every action is "executed" and the arm
stands still: a planner reads an episode of zero motion as its
own failure, and on a real arm no one is told why nothing moves.

:class:`FollowWatch` notices it from joint_states alone. The arm *stands* while every joint
stays within ``tolerance_rad`` of where it stood; a trajectory sent while it stands that asks a
joint to move further than twice that *asks it to move*. joint_states stamped ``timeout_s`` or
more after the first such trajectory (counted from the stamp of the joint_states it was planned
from: the driver's clock throughout, whatever the skew to ik_node's), that arrive ``timeout_s``
of wall time or more after it too (a starved ik_node whose trajectory waited in its publisher
while a simulator at real_time_factor 0 ran on), and that still show the arm where it stood mean
it does not follow. Then every action is refused for ``retry_s`` (a reason starting
:data:`NOT_FOLLOWING`, which a planner's
:class:`~harvest_view_planning.common.liveness.AnswerWatch` reads as an executor that can
execute nothing: a fault), and after that they are sent again, the arm having ``timeout_s``
once more to show that it moves: a controller started again would never move the arm on its
own, so without trying it could not be seen (and one trial action, refusing the next until it
shows, would refuse the action after a trial of a fraction of a milliradian: a fault for a
planner whose episode had just begun). Standing through them, it is refused again. The first
joint_states showing the arm moved ends it all.

Trajectories that ask for no motion (a planner holding still, a zero twist) ask nothing: an arm
that stands for them follows.

A driver that stops publishing joint_states too (its host cut off from the network, its state
broadcaster dead, joint_states that all hold NaN) leaves nothing new to measure, so nothing is
found standing; and a motion from rest planned from the last joint_states would start where the
arm was then: an arm moved since (by hand, by another node) would be brought back there in the
trajectory's first tens of milliseconds, far faster than the limits. :class:`JointStatesWatch`
refuses every action once no usable joint_states has arrived for ``joint_states_timeout_s`` by
the receiver's clock and by wall time (both: a paused simulator stops its clock and its
joint_states together, and nothing moves), with a reason starting :data:`NO_JOINT_STATES`, which
the planners' watch reads as an executor that can execute nothing; the next joint_states ends
it.

A second node that publishes the arm's joint_states (a ``joint_state_publisher`` left running
beside the driver, a test publisher, a bag played on the live graph) makes ik_node plan from
positions the arm is not at: measured in the simulator with one publishing zeros at 10 Hz beside
sim_node, the camera ran at 1.95 m/s and 7.7 rad/s (limits 0.1 and 0.5), the arm jerked towards
the zero pose at its joints' velocity limits. :class:`JointStatesSources` keeps each publisher's
latest joints; two that differ on a joint by more than ``joint_states_agree_rad`` plus what the
arm could have moved between their arrivals (the joints' velocity limits times the gap, at most
0.1 s of it: a publisher heard a while ago is no excuse for a wildly different one now) are two
accounts of the arm that cannot both be true, and every action is refused (a reason starting
:data:`JOINT_STATES_DISAGREE`, a fault for the planners' watch) until the later of the two has
been silent for :data:`JointStatesSources.MEMORY_S` (the earlier one going silent instead ends
nothing: which of them is right cannot be told, and the earlier is the one planned from so far).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from ..common.liveness import JOINT_STATES_DISAGREE, NO_JOINT_STATES, NOT_FOLLOWING
from ..errors import ConfigError


@dataclass
class FollowConfig:
    """config/ik.yaml, section ``follow``."""

    timeout_s: float = 1.0  # joint_states this long after a trajectory asked the arm to move, still where it stood; 0 = never
    tolerance_rad: float = 0.002  # a joint further than this from where the arm stood: it moved
    retry_s: float = 1.0  # found not following, actions are refused this long, then sent again to see if it does
    joint_states_timeout_s: float = 0.5  # no usable joint_states for this long (node clock and wall): actions refused; 0 = never
    joint_states_agree_rad: float = 0.05  # two publishers of the arm's joints further apart than this (+ motion): refused; 0 = not checked

    def __post_init__(self):
        for name in ("timeout_s", "tolerance_rad", "retry_s", "joint_states_timeout_s", "joint_states_agree_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 and np.isfinite(v)):
                raise ConfigError(f"follow.{name} must be a number >= 0, got {v!r}")
        if self.tolerance_rad == 0:
            raise ConfigError("follow.tolerance_rad must be > 0 (joint_states are never exact)")
        if self.retry_s == 0:
            raise ConfigError("follow.retry_s must be > 0 (0 would refuse nothing: set timeout_s 0 to turn the watch off)")


class FollowWatch:
    """Whether the arm follows the trajectories sent to ``topic`` (see the module's docstring).

    Call :meth:`measured` with the newest joint_states before each action, :meth:`refusal` to
    know whether it may be sent, and :meth:`sent` with the waypoints of each trajectory sent.
    ``wall_s`` is a monotonic wall clock (``time.monotonic()``)."""

    def __init__(self, config: FollowConfig | None = None, topic: str = "arm_controller/command"):
        self.config = config or FollowConfig()
        self.topic = topic
        self.forget()

    def forget(self) -> None:
        """Start again (the caller's clock went back: its times are another clock's)."""
        self._still_q: np.ndarray | None = None  # where the arm stands
        self._stamp_s = -np.inf  # the newest joint_states' stamp
        # when a trajectory first asked it to move from there: (that joint_states stamp, wall time)
        self._asked: tuple[float, float] | None = None
        self.stuck = ""  # why it does not follow; '' while it does
        self.retrying = False  # a refusal was lifted to try again, and the arm has not moved since
        self._stuck_wall_s = -np.inf  # when it was last found not following

    def measured(self, joints: np.ndarray, stamp_s: float, wall_s: float) -> str:
        """Note the newest joint_states (stamped ``stamp_s``, the newest at wall time ``wall_s``);
        returns a line to log when the verdict changes ('' otherwise): the arm found not
        following, or moving again."""
        joints = np.asarray(joints, float)
        self._stamp_s = stamp_s
        if self._still_q is None or float(np.max(np.abs(joints - self._still_q))) > self.config.tolerance_rad:
            self._still_q, self._asked = joints.copy(), None
            was = self.stuck or self.retrying
            self.stuck, self.retrying = "", False
            return "the arm moves again: actions are executed again" if was else ""
        t = self.config.timeout_s
        if self.stuck or t == 0 or self._asked is None:
            return ""
        asked_stamp, asked_wall = self._asked
        if stamp_s - asked_stamp < t or wall_s - asked_wall < t:
            return ""
        self.stuck = (f"{NOT_FOLLOWING} {self.topic}: joint_states {stamp_s - asked_stamp:.1f} s after a "
                      "trajectory asked it to move still show it where it stood (a controller that is stopped "
                      "but subscribed? ur_robot_driver: External Control not running, a protective stop, the "
                      f"speed slider at 0 %); actions are refused for {self.config.retry_s:g} s, then sent "
                      "again to see whether it follows")
        self._stuck_wall_s = wall_s
        return self.stuck

    def refusal(self, wall_s: float) -> str:
        """Why an action must not be sent now ('' when it may: the arm follows, or ``retry_s``
        has passed since it was found not following: the refusal is lifted, and the arm has
        ``timeout_s`` again to show it moves)."""
        if not self.stuck:
            return ""
        if wall_s - self._stuck_wall_s < self.config.retry_s:
            return self.stuck
        self.stuck, self.retrying, self._asked = "", True, None
        return ""

    def sent(self, waypoints, wall_s: float) -> None:
        """A trajectory with these joint waypoints was sent at wall time ``wall_s``, planned from
        the joint_states last given to :meth:`measured`."""
        if self._asked is not None or self._still_q is None:
            return
        reach = max((float(np.max(np.abs(np.asarray(q, float) - self._still_q))) for q in waypoints), default=0.0)
        if reach > 2 * self.config.tolerance_rad:
            self._asked = (self._stamp_s, wall_s)

    def controller_gone(self) -> None:
        """Nothing subscribes to the trajectories (ik_node refuses for that): what was asked
        while the subscription closed may have been lost, and is no evidence against the next
        controller."""
        self._asked = None


class JointStatesWatch:
    """Whether the joint_states a motion would be planned from are recent enough (see the
    module's docstring).

    Before each action, :meth:`verdict` is given when the joint_states it would start from
    arrived: by the receiver's clock and by a monotonic wall clock, times of arrival, not stamps
    (a driver's clock may be skewed from this node's). The caller keeps those times with the
    joints themselves, replaced whole in one assignment, so that the age judged is that of the
    joints planned from: a separate "newest arrival" could be a joint_states handled between
    reading the joints and asking, and pass stale joints as fresh."""

    def __init__(self, timeout_s: float = 0.5, topic: str = "joint_states"):
        self.timeout_s = float(timeout_s)
        self.topic = topic
        self.forget()

    def forget(self) -> None:
        """Start again (the caller's clock went back)."""
        self.silent = False  # refusing for old joint_states since the last verdict

    def verdict(self, received: tuple[float, float] | None, clock_s: float, wall_s: float) -> tuple[str, str]:
        """(why no action may be planned now from joint_states that arrived at ``received`` =
        (clock, wall), '' when one may; a line to log when that changes, '' otherwise). None:
        no joint_states has arrived (since the clock went back)."""
        if received is None:
            return (f"{NO_JOINT_STATES} {self.topic}: none yet (is the arm's driver up, and publishing "
                    "there?)"), ""
        clock_age, wall_age = clock_s - received[0], wall_s - received[1]
        if self.timeout_s == 0 or clock_age < self.timeout_s or wall_age < self.timeout_s:
            if self.silent:
                self.silent = False
                return "", f"joint_states arrive again on {self.topic}: actions are executed again"
            return "", ""
        why = (f"{NO_JOINT_STATES} {self.topic}: the last came {wall_age:.2f} s ago (follow/joint_states_timeout_s "
               f"{self.timeout_s:g} s); where the arm is now is unknown, and a trajectory planned from the last "
               "ones could jerk an arm that moved since (a driver stopped or cut off, joint_states all NaN?)")
        line = "" if self.silent else why
        self.silent = True
        return why, line


class JointStatesSources:
    """Whether two nodes publish the arm's joint_states and disagree (see the module's docstring).

    Call :meth:`received` for every usable joint_states *before* it becomes the joints planned
    from (a disagreement found then is already refused when a planner reads them), with the
    publishing node's name and a monotonic wall clock, and :meth:`refusal` before each action.
    Thread-safe: rospy runs each publisher's callbacks in a thread of its own.

    Which of two disagreeing publishers is right cannot be told from their messages. The one
    heard first (the *incumbent*, whose joints ik_node was planning from) is kept; the disagreement
    ends when the other (the *newcomer*) has been silent for :data:`MEMORY_S`. If the incumbent
    goes silent instead and the newcomer goes on (the driver died and a joint_state_publisher
    stays), actions stay refused: planning from the newcomer's joints would jerk the arm, which
    it never agreed with. A newcomer that is the driver (a publisher that was there before it)
    needs that publisher stopped and ik_node restarted."""

    MEMORY_S = 2.0  # a publisher silent this long (wall) is forgotten
    MAX_GAP_S = 0.1  # the arm's motion allowed between two publishers' messages counts at most this gap

    def __init__(self, agree_rad: float, velocity_limits, topic: str = "joint_states", names=None):
        self.agree_rad = float(agree_rad)
        self.velocity_limits = np.asarray(velocity_limits, float)
        self.topic = topic
        self.names = list(names) if names is not None else [f"joint {i}" for i in range(len(self.velocity_limits))]
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[np.ndarray, float, float]] = {}  # publisher -> (joints, wall time, first heard)
        self._conflict: tuple[str, str, str] | None = None  # (newcomer, incumbent, why)

    def received(self, source: str, joints: np.ndarray, wall_s: float) -> str:
        """A usable joint_states from ``source``; returns a line to log when a disagreement starts."""
        joints = np.asarray(joints, float)
        with self._lock:
            self._latest = {k: v for k, v in self._latest.items() if wall_s - v[1] < self.MEMORY_S}
            first = self._latest[source][2] if source in self._latest else wall_s
            line = ""
            if self.agree_rad > 0 and self._conflict is None:
                for other, (q, t, other_first) in self._latest.items():
                    if other == source:
                        continue
                    gap = abs(wall_s - t)
                    off = np.abs(joints - q) - (self.agree_rad + self.velocity_limits * min(gap, self.MAX_GAP_S))
                    i = int(np.argmax(off))
                    if off[i] > 0:
                        newcomer, incumbent = (source, other) if first >= other_first else (other, source)
                        self._conflict = (newcomer, incumbent, (
                            f"{JOINT_STATES_DISAGREE} {self.topic} for the arm, and they disagree: {source} and {other} "
                            f"put {self.names[i]} {abs(joints[i] - q[i]):.3f} rad apart, further than it can move in "
                            f"the {gap * 1000:.0f} ms between them; only the arm's driver may publish them (a "
                            f"joint_state_publisher left running?): every action is refused until {newcomer}, the "
                            f"later of the two, has been silent for {self.MEMORY_S:g} s"))
                        line = self._conflict[2]
                        break
            self._latest[source] = (joints.copy(), wall_s, first)
            return line

    def refusal(self, wall_s: float) -> tuple[str, str]:
        """(why no action may be planned now, '' when one may; a line to log when a disagreement
        ends because the newcomer went silent, '' otherwise)."""
        with self._lock:
            if self._conflict is None:
                return "", ""
            newcomer, incumbent, why = self._conflict
            heard = lambda s: s in self._latest and wall_s - self._latest[s][1] < self.MEMORY_S  # noqa: E731
            if not heard(newcomer):
                self._conflict = None
                return "", (f"{newcomer} has been silent for {self.MEMORY_S:g} s: joint_states on {self.topic} come "
                            "from one node again, actions are executed again")
            if not heard(incumbent):
                return (f"{why}; {incumbent} has stopped and {newcomer}, which disagreed with it, goes on: its joints "
                        f"are not trusted (if {newcomer} is the arm's driver, stop the other publisher and restart "
                        "ik_node: rosnode kill /ik_node, it respawns)"), ""
            return why, ""
