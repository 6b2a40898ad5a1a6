"""A dead executor is noticed (AnswerWatch); frames without usable depth are named
(images.rgbd_problem); a faulted episode is counted as a fault, not judged (evaluate.summarise)."""
import numpy as np
import pytest

from harvest_view_planning.errors import ConfigError
from harvest_view_planning.experiments.evaluate import summarise
from harvest_view_planning.common.images import rgbd_problem
from harvest_view_planning.common.liveness import NO_CONTROLLER, AnswerWatch


def test_an_unanswered_command_is_a_fault_only_once_the_peer_answered_and_the_deadline_passed():
    w = AnswerWatch(timeout_s=1.0)
    w.sent(0, now_s=0.0)  # lost while the subscriber connected: not armed yet
    assert w.fault(5.0) is None
    w.answered(0, 5.0)
    w.sent(1, now_s=5.0)
    assert w.fault(5.9) is None
    why = w.fault(6.1)
    assert "ik_node did not answer step 1 within 1.0 s" in why and "wall time" in why
    w.answered(1, 6.2)
    assert w.fault(9.0) is None
    w.start()  # a new episode forgets the old one
    w.sent(0, now_s=10.0)
    assert w.fault(20.0) is None


def test_the_answer_topic_losing_its_publisher_is_a_fault():
    w = AnswerWatch(timeout_s=1.0)
    w.peers(0)
    assert w.fault(0.0) is None  # never had one (no ik_node in this graph)
    w.peers(1)
    w.peers(0)
    assert "ik_node is gone" in w.fault(0.0)


NO_CTRL = f"{NO_CONTROLLER} /arm_controller/command (not up yet, or gone): a trajectory sent now would be lost"


def test_before_any_executed_action_a_second_of_no_controller_answers_is_a_fault_a_shorter_run_is_not():
    w = AnswerWatch(timeout_s=1.0)
    w.answered(0, 0.0, NO_CTRL)  # the controller subscribes a moment late: not yet a fault
    w.answered(1, 0.1, NO_CTRL)
    assert w.fault(5.0) is None  # silence after them is not a run of them (unanswered commands are the pending check's)
    w.answered(2, 0.2, "IK failed: swing")  # an ordinary refusal: a controller listens, the run is over
    w.answered(3, 3.0, NO_CTRL)
    w.answered(4, 3.9, NO_CTRL)
    assert w.fault(3.95) is None
    w.answered(5, 4.0, NO_CTRL)
    why = w.fault(4.0)
    assert "ik_node cannot move the arm" in why and "1.0 s of wall time" in why and "/arm_controller/command" in why
    w.start()
    assert w.fault(20.0) is None  # a new episode starts afresh
    off = AnswerWatch(timeout_s=0)  # not watched
    off.answered(0, 0.0, NO_CTRL)
    off.answered(1, 9.0, NO_CTRL)
    assert off.fault(100.0) is None


def test_after_an_executed_action_one_no_controller_answer_is_a_fault_at_once():
    w = AnswerWatch(timeout_s=1.0)
    w.answered(0, 0.0, NO_CTRL)  # the start-up race
    w.answered(1, 0.1)  # executed
    w.answered(2, 0.2, "IK failed: swing")
    assert w.fault(0.3) is None
    w.answered(3, 0.3, NO_CTRL)  # the controller was there and is gone
    assert "ik_node lost the arm's controller in the episode" in w.fault(0.3)
    w.answered(4, 0.4)  # a fault stays one for the episode
    assert w.fault(0.4) is not None
    w.start()
    w.answered(0, 1.0, NO_CTRL)  # a new episode: the race again, not a loss
    assert w.fault(1.0) is None


def test_timeout_zero_never_faults_and_negative_is_refused():
    w = AnswerWatch(timeout_s=0)
    w.answered(0, 0.0)
    w.sent(1, 0.0)
    w.peers(1)
    w.peers(0)
    assert w.fault(100.0) is None
    with pytest.raises(ConfigError, match="-1"):
        AnswerWatch(timeout_s=-1)


def test_rgbd_problem_names_what_makes_a_frame_unusable():
    rgb = np.random.default_rng(0).integers(0, 256, (96, 128, 3), dtype=np.uint8)
    depth = np.full((96, 128), 0.5, np.float32)
    assert rgbd_problem(rgb, depth, 128, 96, 0.05) is None
    assert "4x3 frame is smaller than the 128x96" in rgbd_problem(rgb[:3, :4], depth[:3, :4], 128, 96, 0.05)
    nan = np.full_like(depth, np.nan)
    assert "only 0.0 % of the depth pixels" in rgbd_problem(rgb, nan, 128, 96, 0.05)
    assert "differ" in rgbd_problem(rgb, depth[:, :64], 128, 96, 0.05)
    grey = np.full_like(rgb, 127)  # hvp evaluate --ablate blank-image's frame: the done head calls it ideal
    assert "uniform" in rgbd_problem(grey, depth, 128, 96, 0.05)
    assert rgbd_problem(grey + (np.arange(grey.shape[1]) % 16).astype(np.uint8)[None, :, None], depth, 128, 96, 0.05) is None
    depth[:90] = np.nan  # 6 of 96 rows with returns: 6 %
    assert rgbd_problem(rgb, depth, 128, 96, 0.05) is None


def _row(seed, success, fault=""):
    return {"seed": seed, "crop": "pepper", "success": success, "time_s": 1.0 if success else float("nan"),
            "stopped_at_ideal": False, "stopped": False, "time_to_stop_s": float("nan"), "steps": 10,
            "path_length_m": 0.1, "joint_travel_rad": 0.2, "ik_failures": 0, "wall_time_per_step_s": 0.004,
            "fault": fault}


def test_a_faulted_episode_is_counted_as_a_fault_not_a_failure():
    s = summarise([_row(1, True), _row(2, False, fault="ik_node did not answer step 3 within 1.0 s")])
    assert (s["episodes"], s["successes"], s["success_rate"], s["faults"]) == (1, 1, 1.0, 1)
    assert s["fault_episodes"] == [{"seed": 2, "fault": "ik_node did not answer step 3 within 1.0 s"}]
    assert summarise([_row(1, True), _row(2, False)])["success_rate"] == 0.5


def test_an_arm_that_does_not_follow_is_a_fault_as_a_missing_controller_is():
    """ik_node's refusal for a stopped controller (arm/follow.py) counts as "cannot execute"."""
    from harvest_view_planning.arm.follow import FollowWatch
    watch = FollowWatch(topic="/arm_controller/command")
    watch.measured(np.zeros(6), 0.0, 0.0)
    watch.sent([np.full(6, 0.01)], 0.0)
    reason = watch.measured(np.zeros(6), 1.0, 1.0)
    w = AnswerWatch(timeout_s=1.0)
    w.answered(0, 0.0)  # executed
    w.answered(1, 0.1, "IK failed: swing")
    assert w.fault(0.1) is None
    w.answered(2, 0.2, reason)
    assert w.fault(0.2).startswith('ik_node cannot move the arm: "the arm does not follow the trajectories on '
                                   '/arm_controller/command')


def test_joint_states_that_stopped_are_a_fault_as_a_stopped_arm_is():
    """ik_node's refusal when no joint_states arrive (arm/follow.py JointStatesWatch) counts as
    "cannot execute": at once after an executed action, and as a run before one."""
    from harvest_view_planning.arm.follow import JointStatesWatch
    reason, _ = JointStatesWatch(0.5, "/joint_states").verdict((10.0, 10.0), 10.6, 10.6)
    after = AnswerWatch(timeout_s=1.0)
    after.answered(0, 0.0)  # executed
    after.answered(1, 0.1, reason)
    assert after.fault(0.1) == f'ik_node cannot move the arm: "{reason}"'
    before = AnswerWatch(timeout_s=1.0)
    before.answered(0, 0.0, reason)
    before.answered(1, 0.5, reason)
    assert before.fault(0.5) is None
    before.answered(2, 1.0, reason)
    assert before.fault(1.0).startswith("ik_node cannot move the arm: its answers for 1.0 s of wall time all said "
                                        '"no joint_states arrive on /joint_states')


def test_two_publishers_that_disagree_are_a_fault_as_a_stopped_arm_is():
    from harvest_view_planning.arm.follow import JointStatesSources
    s = JointStatesSources(0.05, np.full(6, 3.14), "/joint_states")
    s.received("/driver", np.full(6, 1.0), 0.0)
    reason = s.received("/joint_state_publisher", np.zeros(6), 0.001)
    w = AnswerWatch(timeout_s=1.0)
    w.answered(0, 0.0)  # executed
    w.answered(1, 0.1, reason)
    assert w.fault(0.1) == f'ik_node cannot move the arm: "{reason}"'
