"""ik_node's watch on whether the arm follows its trajectories (arm/follow.py): a controller
that keeps its subscription and executes nothing is told from joint_states."""
import numpy as np
import pytest

from harvest_view_planning.arm.follow import FollowConfig, FollowWatch, JointStatesSources, JointStatesWatch
from harvest_view_planning.common.liveness import JOINT_STATES_DISAGREE, NO_JOINT_STATES, NOT_FOLLOWING
from harvest_view_planning.errors import ConfigError

Q0 = np.array([0.0, -1.5, 1.5, -1.5, -1.5, 0.0])
STEP = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.02])  # one action's joint motion


def stuck_watch(**config) -> tuple[FollowWatch, str]:
    """A watch that has just found the arm standing through a trajectory (stamps = wall times 10-11 s)."""
    w = FollowWatch(FollowConfig(timeout_s=1.0, retry_s=1.0, **config), topic="/arm_controller/command")
    w.measured(Q0, 10.0, 10.0)
    w.sent([Q0, Q0 + STEP], 10.0)
    return w, w.measured(Q0, 11.0, 11.0)


def test_joint_states_a_timeout_after_a_motion_was_asked_still_where_the_arm_stood_refuse_actions():
    w = FollowWatch(FollowConfig(timeout_s=1.0), topic="/arm_controller/command")
    assert w.measured(Q0, 10.0, 50.0) == "" and w.refusal(50.0) == ""
    w.sent([Q0, Q0 + STEP], 50.0)
    w.measured(Q0, 10.1, 50.1)
    w.sent([Q0 + STEP, Q0 + 2 * STEP], 50.1)  # the first ask counts, not the latest
    assert w.measured(Q0 + 1e-4, 10.99, 50.99) == "" and w.refusal(50.99) == ""  # encoder noise is standing
    line = w.measured(Q0, 11.0, 51.0)
    assert line.startswith(f"{NOT_FOLLOWING} /arm_controller/command: joint_states 1.0 s after")
    assert "External Control" in line and w.refusal(51.0) == line
    assert w.measured(Q0, 11.5, 51.5) == ""  # said once
    assert w.refusal(51.99) == line


def test_both_clocks_must_pass_the_timeout():
    """Stamps a second on (a simulator at real_time_factor 0 ran on while a starved ik_node's
    trajectory waited to go out) but a tenth of a wall second: not yet; and the other way round
    (a driver's clock behind, joint_states a wall second late in their stamps)."""
    w = FollowWatch(FollowConfig(timeout_s=1.0))
    w.measured(Q0, 10.0, 50.0)
    w.sent([Q0 + STEP], 50.0)
    assert w.measured(Q0, 11.5, 50.1) == ""
    assert w.measured(Q0, 10.5, 51.5) == ""
    assert w.measured(Q0, 11.5, 51.5).startswith(NOT_FOLLOWING)


def test_after_retry_s_actions_go_again_and_the_arm_has_timeout_s_to_show_it_follows():
    w, line = stuck_watch()
    assert w.refusal(11.0) == line and w.refusal(11.99) == line
    assert w.refusal(12.0) == ""  # retried: the refusal is lifted
    w.sent([Q0, Q0 + STEP], 12.0)
    # The next actions are not refused while the trial's motion is too small to show yet.
    assert w.measured(Q0 + 1e-3, 12.1, 12.1) == "" and w.refusal(12.1) == ""
    # The controller is back: the first motion ends it.
    assert w.measured(Q0 + STEP, 12.2, 12.2) == "the arm moves again: actions are executed again"
    assert w.refusal(12.3) == "" and not w.retrying


def test_an_arm_that_still_stands_after_the_retry_is_refused_again():
    w, line = stuck_watch()
    assert w.refusal(12.0) == ""
    w.sent([Q0 + STEP], 12.0)
    assert w.measured(Q0, 12.9, 12.9) == "" and w.refusal(12.9) == ""
    again = w.measured(Q0, 13.0, 13.0)
    assert again.startswith(NOT_FOLLOWING) and w.retrying  # ik_node logs it rate-limited
    assert w.refusal(13.5) == again and w.refusal(14.0) == ""


def test_an_arm_that_follows_late_or_a_planner_that_holds_still_is_no_fault():
    w = FollowWatch(FollowConfig(timeout_s=1.0))
    w.measured(Q0, 0.0, 0.0)
    w.sent([Q0, Q0 + STEP], 0.0)
    assert w.measured(Q0, 0.9, 0.9) == ""
    assert w.measured(Q0 + STEP / 4, 0.95, 0.95) == ""  # late, but it moved: a new standing point, nothing asked of it
    assert w.measured(Q0 + STEP / 4, 5.0, 5.0) == "" and w.refusal(5.0) == ""
    # Trajectories that ask for less than twice the tolerance ask nothing (a zero twist, a hold).
    w.sent([Q0 + STEP / 4, Q0 + STEP / 4 + 0.003], 5.0)
    assert w.measured(Q0 + STEP / 4, 9.0, 9.0) == "" and w.refusal(9.0) == ""


def test_what_was_asked_while_the_controller_went_is_no_evidence_against_the_next():
    w = FollowWatch(FollowConfig(timeout_s=1.0))
    w.measured(Q0, 0.0, 0.0)
    w.sent([Q0 + STEP], 0.0)  # reported sent while the subscription closed: lost
    w.controller_gone()
    assert w.measured(Q0, 5.0, 5.0) == "" and w.refusal(5.0) == ""


def test_forget_starts_again_and_timeout_zero_never_refuses():
    w, line = stuck_watch(tolerance_rad=0.002)
    assert line.startswith(NOT_FOLLOWING)
    w.forget()  # a clock that went back: nothing of the old clock holds
    assert w.stuck == "" and w.refusal(11.0) == ""
    off = FollowWatch(FollowConfig(timeout_s=0))
    off.measured(Q0, 0.0, 0.0)
    off.sent([Q0 + STEP], 0.0)
    assert off.measured(Q0, 100.0, 100.0) == "" and off.refusal(100.0) == ""


@pytest.mark.parametrize("bad", [dict(timeout_s=-1), dict(retry_s=float("nan")), dict(tolerance_rad=0),
                                 dict(retry_s=0), dict(timeout_s=True), dict(retry_s="1"),
                                 dict(joint_states_timeout_s=-0.5)])
def test_bad_settings_are_refused_with_their_name(bad):
    with pytest.raises(ConfigError, match=next(iter(bad))):
        FollowConfig(**bad)


def test_joint_states_older_than_the_timeout_on_both_clocks_refuse_actions_until_fresh_ones():
    """Joints that arrived joint_states_timeout_s ago by the node's clock and by wall time:
    where the arm is is unknown, every action is refused (said once); fresh ones end it (said
    once); none at all is refused as none yet."""
    w = JointStatesWatch(0.5, "/joint_states")
    why, line = w.verdict(None, 100.0, 100.0)
    assert why.startswith(f"{NO_JOINT_STATES} /joint_states: none yet") and line == ""
    assert w.verdict((10.0, 50.0), 10.49, 50.49) == ("", "")
    why, line = w.verdict((10.0, 50.0), 10.5, 50.6)
    assert why.startswith(f"{NO_JOINT_STATES} /joint_states: the last came 0.60 s ago")
    assert "joint_states_timeout_s 0.5 s" in why and line == why and w.silent
    why, line = w.verdict((10.0, 50.0), 20.0, 60.0)
    assert why.startswith(NO_JOINT_STATES) and line == ""  # said once
    assert w.verdict((20.1, 60.1), 20.12, 60.12) == ("", "joint_states arrive again on /joint_states: actions are executed again")
    assert w.verdict((20.1, 60.1), 20.2, 60.2) == ("", "") and not w.silent


def test_the_age_judged_is_that_of_the_joints_given_not_of_a_newer_arrival():
    """The caller passes the arrival of the very joints it plans from: joints read before a
    fresh joint_states came in are judged by their own age (a plan from them was once possible
    when the watch kept its own newest arrival)."""
    w = JointStatesWatch(0.5)
    assert w.verdict((10.0, 50.0), 12.0, 52.0)[0].startswith(NO_JOINT_STATES)
    assert w.verdict((11.99, 51.99), 12.0, 52.0)[0] == ""  # the fresh ones, when they are the ones planned from


def test_a_paused_clock_or_a_quick_wall_is_not_silence_and_timeout_zero_never_refuses():
    """A simulator paused (its clock stopped with its joint_states: nothing moves) is no silence,
    nor a node clock that ran on at real_time_factor 0 in a tenth of a wall second."""
    w = JointStatesWatch(0.5)
    assert w.verdict((10.0, 50.0), 10.0, 59.0) == ("", "")  # paused clock
    assert w.verdict((10.0, 50.0), 15.0, 50.1) == ("", "")  # fast clock
    off = JointStatesWatch(0)
    assert off.verdict((0.0, 0.0), 100.0, 100.0) == ("", "")
    assert off.verdict(None, 100.0, 100.0)[0].startswith(NO_JOINT_STATES)  # none at all is refused still


VEL = np.full(6, 3.14)  # the UR5e's joint velocity limits


def test_a_second_publisher_that_disagrees_refuses_every_action_until_one_is_silent():
    """A joint_state_publisher left running beside the driver (zeros at 10 Hz): two accounts of
    the arm that cannot both be true. Named in the refusal, logged once; the rogue silent for
    MEMORY_S ends it."""
    s = JointStatesSources(0.05, VEL, "/joint_states", ["a", "b", "c", "d", "e", "f"])
    for k in range(5):  # the driver at 500 Hz
        assert s.received("/driver", Q0, 10.0 + 0.002 * k) == ""
    assert s.refusal(10.01) == ("", "")
    line = s.received("/joint_state_publisher", np.zeros(6), 10.011)
    assert line.startswith(f"{JOINT_STATES_DISAGREE} /joint_states for the arm, and they disagree: "
                           "/joint_state_publisher and /driver put b 1.500 rad apart")
    why, _ = s.refusal(10.012)
    assert why == line
    assert s.received("/driver", Q0, 10.013) == ""  # said once
    assert s.refusal(11.9)[0] == why  # the rogue silent 1.9 s: not yet
    why, end = s.refusal(12.02)
    assert why == "" and end.startswith("/joint_state_publisher has been silent for 2 s")
    assert s.received("/driver", Q0, 12.03) == "" and s.refusal(12.04) == ("", "")


def test_publishers_that_agree_within_what_the_arm_can_move_between_them_are_no_conflict():
    """A relay or a second driver interface publishing the same arm: apart by at most
    joint_states_agree_rad plus the joints' speed times the gap between their arrivals."""
    s = JointStatesSources(0.05, VEL)
    s.received("/driver", Q0, 10.0)
    assert s.received("/relay", Q0 + 0.04, 10.001) == ""
    assert s.received("/relay", Q0 + 0.05 + 3.14 * 0.1 - 1e-3, 10.1) == ""  # 0.1 s after the driver's
    assert s.refusal(10.1) == ("", "")
    assert s.received("/relay", Q0 + 0.5, 10.11).startswith(JOINT_STATES_DISAGREE)
    off = JointStatesSources(0.0, VEL)  # 0: not checked
    off.received("/driver", Q0, 10.0)
    assert off.received("/rogue", np.zeros(6), 10.001) == "" and off.refusal(10.002) == ("", "")


def test_when_the_first_publisher_stops_and_the_later_one_goes_on_actions_stay_refused():
    """The driver dies while a joint_state_publisher goes on: which one was right cannot be told
    from the messages, and planning from the later one's joints (never agreed with) would jerk
    the arm. Refused until the later one has been silent for MEMORY_S."""
    s = JointStatesSources(0.05, VEL, "/joint_states")
    s.received("/driver", Q0, 10.0)
    assert s.received("/rogue", Q0 + 0.5, 10.01).startswith(JOINT_STATES_DISAGREE)
    for k in range(30):  # the rogue goes on at 10 Hz, the driver is gone
        s.received("/rogue", Q0 + 0.5, 10.1 + 0.1 * k)
    why, _ = s.refusal(13.0)
    assert why.startswith(JOINT_STATES_DISAGREE) and "/driver has stopped and /rogue, which disagreed with it, goes on" in why
    why, end = s.refusal(15.0)  # the rogue silent since 13.0
    assert why == "" and end.startswith("/rogue has been silent for 2 s")


def test_the_later_publisher_is_the_newcomer_whichever_message_shows_the_disagreement():
    """A publisher that started first, then the driver: the driver is the later one, and the
    first one stopping leaves actions refused, with advice to restart ik_node."""
    s = JointStatesSources(0.05, VEL)
    s.received("/joint_state_publisher", np.zeros(6), 10.0)
    s.received("/driver", Q0, 10.5)  # the first message of the later one shows it
    assert s.received("/joint_state_publisher", np.zeros(6), 10.51) == ""  # one line, already said
    for k in range(30):
        s.received("/driver", Q0, 10.6 + 0.1 * k)
    why, _ = s.refusal(13.0)
    assert "/joint_state_publisher has stopped and /driver, which disagreed with it, goes on" in why
    assert "restart ik_node" in why


def test_a_publisher_heard_a_while_ago_is_no_excuse_for_a_wildly_different_one_now():
    """The motion allowed between two publishers' messages counts at most MAX_GAP_S: with the
    driver's last message 0.5 s old, a second publisher 0.5 rad off is still a disagreement."""
    s = JointStatesSources(0.05, VEL)
    s.received("/driver", Q0, 10.0)
    assert s.received("/rogue", Q0 + 0.5, 10.5).startswith(JOINT_STATES_DISAGREE)
