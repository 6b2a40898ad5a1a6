import numpy as np
import pytest

from harvest_view_planning.errors import TrajectoryError
from harvest_view_planning.arm.robot import ARM_JOINTS, default_robot
from harvest_view_planning.arm.trajectory import TrajectoryPoint, TrajectoryFollower, validate_trajectory

LOWER, UPPER = default_robot().limits()
Q0 = np.array([-0.6, -1.9, 2.3, -0.3, 0.9, -1.6])


@pytest.mark.parametrize("names, points, match", [
    (["a"] + list(ARM_JOINTS[1:]), [(0.1, list(Q0))], "unknown joint"),
    (list(ARM_JOINTS[:5]), [(0.1, list(Q0[:5]))], "missing"),
    (list(ARM_JOINTS), [(0.1, [np.nan] * 6)], "NaN"),
    (list(ARM_JOINTS), [(0.1, list(Q0 + [0, 0, 2.0, 0, 0, 0]))], "elbow_joint .* outside its limits"),
    (list(ARM_JOINTS), [(0.2, list(Q0)), (0.1, list(Q0))], "increasing"),
    (list(ARM_JOINTS), [], "no points"),
])
def test_bad_trajectories_are_refused_with_the_reason(names, points, match):
    with pytest.raises(TrajectoryError, match=match):
        validate_trajectory(names, points, LOWER, UPPER)


def test_joint_order_is_taken_from_the_names():
    names = list(reversed(ARM_JOINTS))
    pts = validate_trajectory(names, [(0.5, list(reversed(Q0)))], LOWER, UPPER)
    np.testing.assert_allclose(pts[0].positions, Q0)


def test_follower_reaches_the_goal_within_velocity_limits():
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    goal = Q0 + np.array([0.5, -0.2, 0.1, 0.0, 0.3, -1.0])
    f.set_trajectory(validate_trajectory(ARM_JOINTS, [(0.1, list(goal))], LOWER, UPPER))
    prev = Q0.copy()
    for _ in range(100):
        q = f.step(0.01)
        assert np.all(np.abs(q - prev) <= 3.14 * 0.01 + 1e-12)
        prev = q.copy()
    np.testing.assert_allclose(f.positions, goal)
    assert not f.active


def test_stop_holds_the_joints_where_they_are():
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(validate_trajectory(ARM_JOINTS, [(1.0, list(Q0 + 0.2))], LOWER, UPPER))
    for _ in range(10):
        f.step(0.01)
    held = f.positions.copy()
    f.stop()
    assert not f.active
    for _ in range(50):
        f.step(0.01)
    np.testing.assert_array_equal(f.positions, held)


def test_a_trajectory_that_started_earlier_keeps_its_timing():
    # As joint_trajectory_controller does with header.stamp: the same trajectory sent again
    # 0.3 s after its start continues from where the arm is, on the same schedule.
    goal = Q0 + 0.1
    pts = validate_trajectory(ARM_JOINTS, [(1.0, list(goal))], LOWER, UPPER)
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(pts)
    for _ in range(30):
        f.step(0.01)
    np.testing.assert_allclose(f.positions, Q0 + 0.03, atol=1e-12)
    f.set_trajectory(pts, elapsed_s=0.3)
    for k in range(70):
        f.step(0.01)
        np.testing.assert_allclose(f.positions, Q0 + 0.1 * (0.31 + 0.01 * k), atol=1e-12)
    np.testing.assert_allclose(f.positions, goal, atol=1e-12)


def test_a_trajectory_entirely_in_the_past_goes_to_its_last_point():
    goal = Q0 + 0.01
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(validate_trajectory(ARM_JOINTS, [(0.1, list(goal))], LOWER, UPPER), elapsed_s=5.0)
    for _ in range(5):
        f.step(0.01)
    np.testing.assert_allclose(f.positions, goal)


def test_a_late_trajectory_runs_late_never_faster_than_planned():
    """ik_node's start from rest: hold until 0.05 s, then 0.02 rad by 0.075 s. Arriving 0.07 s
    after its stamp, the first point is past: catching up on the schedule would cover the
    segment in 0.005 s (5x). It is shifted instead: the segment still takes its 0.025 s."""
    q1 = Q0 + 0.02
    pts = [TrajectoryPoint(0.05, Q0.copy()), TrajectoryPoint(0.075, q1)]
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(pts, elapsed_s=0.07)
    dt, log = 0.001, [Q0.copy()]
    for _ in range(60):
        log.append(f.step(dt).copy())
    speed = np.max(np.abs(np.diff(log, axis=0))) / dt
    assert speed <= 0.02 / 0.025 + 1e-9  # the planned joint speed, 0.8 rad/s
    np.testing.assert_allclose(f.positions, q1, atol=1e-12)


def test_a_late_trajectory_the_arm_kept_up_with_is_not_delayed():
    """Re-sent mid-motion with the arm on schedule (the queue's usual case): nothing shifts."""
    q1, q2 = Q0 + 0.02, Q0 + 0.04
    pts = [TrajectoryPoint(0.1, q1), TrajectoryPoint(0.2, q2)]
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(pts)
    for _ in range(150):
        f.step(0.001)
    on_schedule = f.positions.copy()  # 3/4 of the way to q1... past it: 0.15 s in
    f.set_trajectory(pts, elapsed_s=0.15)
    for _ in range(50):
        f.step(0.001)
    np.testing.assert_allclose(f.positions, q2, atol=1e-12)  # at 0.2 s, as planned
    assert np.all(on_schedule > q1 - 1e-9)



def run_follower(f, steps, dt=0.001):
    """Step the follower; returns the peak joint rate (max over joints, rad/s)."""
    prev, peak = f.positions.copy(), 0.0
    for _ in range(steps):
        q = f.step(dt)
        peak = max(peak, float(np.max(np.abs(q - prev))) / dt)
        prev = q.copy()
    return peak


RATE = np.array([0.5, -0.3, 0.2, 0.4, -0.2, 0.6])  # rad/s


def sent(t0, times):
    """Points of a constant-rate motion from Q0 that began at t0, as a sender on that schedule
    sends them (times from the trajectory's stamp, t0 on the stamp's clock)."""
    return [TrajectoryPoint(t, Q0 + RATE * max(t - t0, 0.0)) for t in times]


@pytest.mark.parametrize("late_s", [0.03, 0.06])
def test_an_arm_behind_its_sender_is_not_caught_up_faster_than_planned(late_s):
    """The fuzz tier's 1 kHz burst: the first trajectory reaches the controller ``late_s`` late
    (shifted: the arm runs behind its schedule); the next, queued behind it, is planned from where
    the schedule has the arm. The arm runs no faster than planned and ends where it was sent."""
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(sent(0.005, [0.005, 0.03, 0.055, 0.08, 0.105]), elapsed_s=late_s)
    peak = run_follower(f, 1)
    # The second trajectory, stamped late_s + 1 ms on the first one's clock, its points from then.
    t1 = late_s + 0.001
    second = [TrajectoryPoint(p.time_from_start_s - t1, p.positions)
              for p in sent(0.005, [t1 + 0.015, t1 + 0.04, t1 + 0.065, t1 + 0.09, t1 + 0.115])]
    f.set_trajectory(second)
    peak = max(peak, run_follower(f, 300))
    assert peak <= np.max(np.abs(RATE)) * (1 + 1e-6), peak
    np.testing.assert_allclose(f.positions, second[-1].positions)


@pytest.mark.parametrize("late_s", [0.03, 0.06])
@pytest.mark.parametrize("then_moves", [False, True])
def test_a_late_arm_is_not_rushed_to_a_hold_where_its_schedule_ended(late_s, then_moves):
    """The sender's schedule has run out (its motion ended 0.1 s after it began) while the arm,
    its first trajectory late in transit, is still behind; the sender then holds at the end (or
    holds, then moves on). The hold has no planned rate of its own: the lag is made up at the
    running trajectory's rate as sent, not in the hold's first 15 ms (before: 1.33 x planned)."""
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(sent(0.005, [0.005, 0.03, 0.055, 0.08, 0.105]), elapsed_s=late_s)
    peak = run_follower(f, 80)
    end = Q0 + RATE * 0.1
    assert np.max(np.abs(f.positions - end)) > 0.005  # still behind
    hold = [TrajectoryPoint(0.015, end)] + ([TrajectoryPoint(0.04, end + RATE * 0.025)] if then_moves else [])
    f.set_trajectory(hold)
    peak = max(peak, run_follower(f, 300))
    assert peak <= np.max(np.abs(RATE)) * (1 + 1e-6), peak
    np.testing.assert_allclose(f.positions, hold[-1].positions)


def test_an_arm_on_its_senders_schedule_runs_a_replacement_as_sent():
    """Joint rates change along a path of constant camera speed: a replacement whose first
    segment is faster than the rest, reaching an arm on schedule, is run on its own times."""
    f = TrajectoryFollower(Q0, np.full(6, 3.14))
    f.set_trajectory(sent(0.0, [0.025, 0.05, 0.075]))
    run_follower(f, 10)  # 10 ms in, on schedule
    fast = Q0 + RATE * 0.025 * 1.3  # 30 % faster to the next point than the first trajectory ran
    f.set_trajectory([TrajectoryPoint(0.015, fast), TrajectoryPoint(0.04, fast + RATE * 0.025)])
    run_follower(f, 15)
    np.testing.assert_allclose(f.positions, fast, atol=1e-12)
