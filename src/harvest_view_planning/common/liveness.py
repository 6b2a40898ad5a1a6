"""Noticing a dead executor: every command sent is due an answer within a deadline.

ik_node answers each ViewAction with one IkStatus (executed, refused or dropped). A planner or a
supervisor that sees commands go out and no answers come back knows ik_node is gone (killed,
crashed, hung) and must not read the episode as an ordinary planner failure.

The deadline is wall-clock time, not ROS time: an answer's latency is ik_node's processing time,
which the simulator's pace does not change. Under ``real_time_factor:=0`` simulated time can run
several times faster than the wall clock, so a deadline in simulated seconds would trip whenever
a loaded machine delays ik_node for a fraction of a wall second; and a stalled /clock would never
trip it at all.

:class:`AnswerWatch` arms only once the executor has answered in this episode: the first command
after a (re)connection can be lost while the subscriber connects, which is not a fault. Once armed,
an unanswered command older than ``timeout_s`` is one, and so is the executor's answer topic
losing its last publisher (the node's connection closed).

An executor can also be alive and unable to execute anything: ik_node answers every command with
a refusal starting :data:`NO_CONTROLLER` while nothing subscribes to its trajectory topic (the
controller's node gone, its subscription closed, or not up yet). Such answers keep the watch
armed but do not count as the executor working. After an executed action in the episode one of
them is a fault at once: the controller was there and is gone. Before any, a run of them from
the first to the latest lasting ``timeout_s`` of wall time is a fault (the controller never came,
or the trajectory topic is wrong); a shorter run is the start-up race of a controller that
subscribes a moment late. A controller that keeps its subscription while it executes nothing (a
stopped one) is told by ik_node's :class:`~harvest_view_planning.arm.follow.FollowWatch` from
joint_states: its refusals then start :data:`NOT_FOLLOWING`, and count the same way (it finds
that only after sending trajectories, so the first of them is a fault at once: "ik_node cannot
move the arm: ...").
Nor can it once the arm's joint_states stop (:class:`~harvest_view_planning.arm.follow.JointStatesWatch`):
its refusals then start :data:`NO_JOINT_STATES` and count the same way; and so do those starting
:data:`JOINT_STATES_DISAGREE`, when two nodes publish the arm's joint_states and disagree.
"""
from __future__ import annotations

from ..errors import ConfigError

#: How ik_node's refusal begins when no controller subscribes to its trajectory topic.
NO_CONTROLLER = "no controller subscribes to"
#: ... and when the arm stood still through trajectories that asked it to move (arm/follow.py).
NOT_FOLLOWING = "the arm does not follow the trajectories on"
#: ... and when no joint_states has arrived for a while: where the arm is is unknown (arm/follow.py).
NO_JOINT_STATES = "no joint_states arrive on"
#: ... and when two nodes publish the arm's joint_states and disagree (arm/follow.py).
JOINT_STATES_DISAGREE = "two nodes publish"


def cannot_execute(reason: str) -> bool:
    """An executor's refusal that says it can execute nothing now (not that this command was bad)."""
    return str(reason).startswith((NO_CONTROLLER, NOT_FOLLOWING, NO_JOINT_STATES, JOINT_STATES_DISAGREE))


class AnswerWatch:
    """Commands sent and answers received in one episode; says when the executor is overdue.

    Args:
        timeout_s: wall seconds a command may wait for its answer once armed; 0 = never a fault.
        peer: what answers, for the messages (``"ik_node"``).
        topic: where the answers come from, for the messages.
    """

    def __init__(self, timeout_s: float = 1.0, peer: str = "ik_node", topic: str = "view_planner/ik_status"):
        if not timeout_s >= 0:
            raise ConfigError(f"timeout_s must be >= 0 (0 = not watched), got {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self.peer, self.topic = peer, topic
        self.start()

    def start(self) -> None:
        """A new episode: forget the previous one's commands and answers."""
        self._pending: dict[int, float] = {}  # step -> wall time it was sent
        self.armed = False  # the peer answered in this episode
        self._had_peer = False  # the answer topic had a publisher during this episode
        self._peer_count = 0
        self._executed = False  # an action was executed in this episode
        self._unable: list | None = None  # [first, latest wall time, reason] of a run of "cannot execute"
        self._lost = ""  # a "cannot execute" after an executed action: the controller went

    def sent(self, step: int, now_s: float) -> None:
        self._pending.setdefault(int(step), now_s)

    def answered(self, step: int, now_s: float, refusal: str | None = None) -> None:
        """An answer to ``step`` arrived at wall time ``now_s`` (answers to earlier steps are implied:
        they come in order); ``refusal``: None when the action was executed, else the reason it was not."""
        self.armed = True
        for s in [s for s in self._pending if s <= int(step)]:
            del self._pending[s]
        if refusal is None:
            self._executed = True
        if refusal is None or not cannot_execute(refusal):
            self._unable = None
        elif self._executed:
            self._lost = self._lost or str(refusal)
        elif self._unable is None:
            self._unable = [now_s, now_s, str(refusal)]
        else:
            self._unable[1] = now_s

    def peers(self, count: int) -> None:
        """How many publishers the answer topic has now."""
        if count > 0:
            self._had_peer = True
        self._peer_count = count

    def fault(self, now_s: float) -> str | None:
        """Why the peer counts as gone, or None while it is alive (or not watched)."""
        if self.timeout_s == 0:
            return None
        if self._had_peer and self._peer_count == 0:
            return f"{self.peer} is gone: nothing publishes {self.topic} any more"
        if self._lost.startswith(NO_CONTROLLER):
            return f"{self.peer} lost the arm's controller in the episode: \"{self._lost}\""
        if self._lost:  # the arm never moved for the actions it executed, or its joint_states stopped
            return f"{self.peer} cannot move the arm: \"{self._lost}\""
        if self._unable is not None and self._unable[1] - self._unable[0] >= self.timeout_s:
            first, latest, reason = self._unable
            return (f"{self.peer} cannot move the arm: its answers for {latest - first:.1f} s of wall time "
                    f"all said \"{reason}\"")
        if self.armed and self._pending:
            step, t = min(self._pending.items(), key=lambda kv: kv[1])
            waited = now_s - t
            if waited > self.timeout_s:
                return (f"{self.peer} did not answer step {step} within {self.timeout_s:.1f} s "
                        f"(waited {waited:.1f} s of wall time on {self.topic})")
        return None
