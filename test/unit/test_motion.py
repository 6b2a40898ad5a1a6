import numpy as np
import pytest

from harvest_view_planning.world.config import SimConfig
from harvest_view_planning.common.geometry import axis_angle_to_matrix, look_at, rotation_angle
from harvest_view_planning.arm.kinematics import Kinematics
from harvest_view_planning.arm.motion import (MotionExecutor, MotionLimits, MotionQueue, QueueConfig, ViewCommand, adjoint,
                                          apply_delta, clamp_twist, compose_view_action, delta_pose)
from harvest_view_planning.arm.robot import CAMERA_FRAME, default_robot
from harvest_view_planning.arm.trajectory import TrajectoryFollower, TrajectoryPoint

HOME = np.array(SimConfig().home_joints)
T0 = look_at(np.array([0.3, 0.1, 0.4]), np.array([0.8, 0.0, 0.3]))


def test_pure_translation_along_the_optical_axis():
    t1 = compose_view_action(T0, np.array([0, 0, 0.1, 0, 0, 0]), 0.1)
    np.testing.assert_allclose(t1[:3, 3], T0[:3, 3] + 0.01 * T0[:3, 2], atol=1e-12)
    np.testing.assert_allclose(t1[:3, :3], T0[:3, :3], atol=1e-12)


def test_pure_yaw_about_the_optical_axis():
    t1 = compose_view_action(T0, np.array([0, 0, 0, 0, 0, 0.5]), 0.2)
    np.testing.assert_allclose(t1[:3, 3], T0[:3, 3], atol=1e-12)
    np.testing.assert_allclose(t1[:3, :3], T0[:3, :3] @ axis_angle_to_matrix(np.array([0, 0, 1.0]), 0.1), atol=1e-12)
    np.testing.assert_allclose(t1[:3, 2], T0[:3, 2], atol=1e-12)  # still looking the same way


def test_translation_with_rotation_follows_the_screw():
    # Rotating about y at 1 rad/s while moving along x at 1 m/s for pi/2 s: a quarter circle
    # of radius 1 in the x-z plane of the start frame.
    t1 = compose_view_action(np.eye(4), np.array([1.0, 0, 0, 0, 1.0, 0]), np.pi / 2)
    np.testing.assert_allclose(t1[:3, 3], [1.0, 0.0, -1.0], atol=1e-12)


def test_delta_pose_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        t1 = compose_view_action(T0, rng.normal(size=6) * 0.3, 0.5)
        dp = delta_pose(T0, t1)
        assert dp.shape == (6,)
        np.testing.assert_allclose(apply_delta(T0, dp), t1, atol=1e-10)


@pytest.fixture(scope="module")
def executor():
    return MotionExecutor(Kinematics(), MotionLimits())


def cmd(twist, duration=0.1, **kw):
    return ViewCommand(np.asarray(twist, float), duration, **kw)


@pytest.mark.parametrize("command, now, match", [
    (cmd([np.nan, 0, 0, 0, 0, 0]), None, "finite"),
    (cmd([0, 0, np.inf, 0, 0, 0]), None, "finite"),
    (cmd([0, 0, 0.05, 0, 0, 0], duration=0.0), None, "duration"),
    (cmd([0, 0, 0.05, 0, 0, 0], duration=-0.1), None, "duration"),
    (cmd([0, 0, 0.05, 0, 0, 0], duration=np.nan), None, "duration"),  # compares false both ways
    (cmd([0, 0, 0.05, 0, 0, 0], duration=np.inf), None, "duration"),
    (cmd([0, 0, 0.05, 0, 0, 0], stamp_s=10.0), 11.0, "stale"),
    (cmd([0, 0, 0.05, 0, 0, 0], stamp_s=12.0), 11.0, "future"),
    (cmd([0, 0, 0.05, 0, 0, 0], frame_id="map"), None, "unknown frame_id"),
    (cmd([0, 0, 1e308, 0, 0, 0]), None, "implausibly fast"),  # its norm overflows: once scaled to "hold"
    (cmd([1e200, 1e200, 0, 0, 0, 0]), None, "implausibly fast"),
    (cmd([0, 0, 0, 0, 0, 51.0]), None, "implausibly fast"),  # > 100 x 0.5 rad/s
])
def test_bad_commands_are_refused_with_the_reason(executor, command, now, match):
    plan = executor.plan(command, HOME, now_s=now)
    assert not plan.success and match in plan.reason
    assert plan.joints is None


def test_overspeed_is_clamped_keeping_the_direction(executor):
    twist, clamped = executor.check(cmd([0.3, 0.0, 0.4, 0.0, 0.0, 0.2]))
    assert clamped
    assert np.linalg.norm(twist[:3]) == pytest.approx(0.10)
    np.testing.assert_allclose(twist / np.linalg.norm(twist), np.array([0.3, 0, 0.4, 0, 0, 0.2]) / np.linalg.norm([0.3, 0, 0.4, 0, 0, 0.2]))
    twist, clamped = executor.check(cmd([0.0, 0.0, 0.01, 0.0, 2.0, 0.0]))
    assert clamped and np.linalg.norm(twist[3:]) == pytest.approx(0.5)


def test_a_twist_in_tool0_is_the_same_motion_in_the_optical_frame(executor):
    # tool0's z is the optical z: forward motion reads the same in both frames.
    a, _ = executor.check(cmd([0, 0, 0.05, 0, 0, 0], frame_id="tool0"))
    np.testing.assert_allclose(a, [0, 0, 0.05, 0, 0, 0], atol=1e-12)


def test_plan_reaches_the_composed_pose_within_velocity_limits(executor):
    kin = executor.kin
    plan = executor.plan(cmd([0.02, -0.03, 0.05, 0.1, -0.2, 0.3]), HOME)
    assert plan.success, plan.reason
    expected = compose_view_action(kin.fk(HOME), plan.twist, 0.1)
    np.testing.assert_allclose(kin.fk(plan.joints), expected, atol=1e-5)
    assert plan.trajectory_duration_s >= 0.1
    assert np.all(np.abs(plan.joints - HOME) <= 3.14 * 0.9 * plan.trajectory_duration_s + 1e-9)


def test_zero_twist_holds(executor):
    plan = executor.plan(cmd([0, 0, 0, 0, 0, 0]), HOME)
    assert plan.success and plan.reason == "hold"
    np.testing.assert_array_equal(plan.joints, HOME)


def test_a_fast_but_plausible_twist_is_still_clamped(executor):
    twist, clamped = executor.check(cmd([0, 0, 9.0, 0, 0, 0]))  # 90 x the limit: clamped, not refused
    assert clamped
    np.testing.assert_allclose(twist, [0, 0, 0.10, 0, 0, 0])


def test_refusals_carry_a_code_without_the_values(executor):
    codes = {executor.plan(c, HOME, now_s=11.0).code for c in (
        cmd([np.nan] * 6), cmd([0, 0, 1e308, 0, 0, 0]), cmd([0, 0, 0.1, 0, 0, 0], duration=0.0),
        cmd([0, 0, 0.1, 0, 0, 0], frame_id="map"), cmd([0, 0, 0.1, 0, 0, 0], stamp_s=1.0),
        cmd([0, 0, 0.1, 0, 0, 0], stamp_s=12.0))}
    assert codes == {"nonfinite", "too_fast", "duration", "frame", "stale", "future"}


def test_random_twists_in_every_accepted_frame_move_the_camera_within_the_limits(executor):
    """The limits hold for the optical frame's motion whatever frame the command names. The
    optical frame is 1.5 to 3.5 cm off tool0's and camera_link's origins, so clamping the twist
    as sent and converting it afterwards let the camera reach 0.11 m/s."""
    rng = np.random.default_rng(17)
    lim, robot, start = executor.limits, executor.robot, executor.kin.fk(HOME)
    for frame in (CAMERA_FRAME, "", "tool0", "camera_link"):
        ad = adjoint(robot.fk(np.zeros(6), frame, base=CAMERA_FRAME)) if frame else np.eye(6)
        for k in range(60):
            sent = rng.normal(size=6) * (0.02, 0.2, 2.0)[k % 3]  # within, around and well above the limits
            got, clamped = executor.check(cmd(sent, frame_id=frame))
            v, w = np.linalg.norm(got[:3]), np.linalg.norm(got[3:])
            assert v <= lim.max_linear_speed_mps * (1 + 1e-9) and w <= lim.max_angular_speed_rad_s * (1 + 1e-9), \
                (frame, sent, v, w)
            motion = ad @ sent  # the same motion, in the optical frame
            scale = min(1.0, lim.max_linear_speed_mps / np.linalg.norm(motion[:3]),
                        lim.max_angular_speed_rad_s / np.linalg.norm(motion[3:]))
            np.testing.assert_allclose(got, motion * scale, rtol=1e-9, atol=1e-12)  # direction kept, scaled once
            assert clamped == (scale < 1.0)
            if k < 3:  # the arm really moves the camera that much in 0.1 s, no more
                plan = executor.plan_path(cmd(sent, frame_id=frame), HOME)
                assert plan.success, plan.reason
                end = executor.kin.fk(plan.joints)
                np.testing.assert_allclose(end, compose_view_action(start, got, 0.1), atol=1e-5)
                assert np.linalg.norm(end[:3, 3] - start[:3, 3]) <= lim.max_linear_speed_mps * 0.1 + 1e-5
                assert rotation_angle(start[:3, :3].T @ end[:3, :3]) <= lim.max_angular_speed_rad_s * 0.1 + 1e-5


def test_clamp_twist_is_the_executors_clamp(executor):
    """DART and recovery labels go through motion.clamp_twist: the same scaling as commands."""
    rng = np.random.default_rng(5)
    for k in range(60):
        twist = rng.normal(size=6) * (0.02, 0.2, 2.0)[k % 3]
        got = clamp_twist(twist, executor.limits)
        np.testing.assert_allclose(got, executor.check(cmd(twist))[0], rtol=1e-12, atol=1e-15)
        assert np.linalg.norm(got[:3]) <= LIN * (1 + 1e-12) and np.linalg.norm(got[3:]) <= ANG * (1 + 1e-12)


def test_a_swing_is_refused_by_plan_and_by_plan_path(executor):
    """A yaw of 0.2 rad in one command turns the wrist about 0.2 rad: fine under the default
    0.35 rad, a swing under 0.1 rad, whether IK jumps there at once (plan) or in four waypoints
    of 0.05 rad that each pass the limit (plan_path sums them)."""
    yaw = cmd([0, 0, 0, 0, 0, 0.5], duration=0.4)
    free = executor.plan_path(yaw, HOME)
    assert free.success and executor.plan(yaw, HOME).success, free.reason
    assert 0.15 < np.max(np.abs(free.joints - HOME)) < 0.35
    tight = MotionExecutor(executor.kin, MotionLimits(max_joint_step_rad=0.1))
    single = tight.plan(yaw, HOME)
    assert not single.success and single.code == "swing" and single.joints is None, single.reason
    path = tight.plan_path(yaw, HOME, waypoints=4)
    assert not path.success and path.code == "swing" and "the path moves a joint" in path.reason, path.reason
    assert path.joints is None


def test_ik_yaml_holds_the_codes_limits():
    """config/ik.yaml is what ik_node runs; the in-process runner uses the dataclass defaults."""
    from harvest_view_planning import CONFIG_DIR
    from harvest_view_planning.world.config import load_config
    assert load_config(MotionLimits, CONFIG_DIR / "ik.yaml", "limits") == MotionLimits()
    assert load_config(QueueConfig, CONFIG_DIR / "ik.yaml", "queue") == QueueConfig()


def test_plan_path_lands_on_the_composed_pose_through_waypoints(executor):
    kin = executor.kin
    twist = np.array([0.02, -0.03, 0.05, 0.1, -0.2, 0.3])
    plan = executor.plan_path(cmd(twist), HOME, waypoints=4)
    assert plan.success, plan.reason
    assert len(plan.path) == 4
    times = [t for t, _ in plan.path]
    assert times == sorted(times) and times[-1] == pytest.approx(plan.trajectory_duration_s)
    assert plan.trajectory_duration_s >= 0.1
    np.testing.assert_allclose(kin.fk(plan.joints), compose_view_action(kin.fk(HOME), twist, 0.1), atol=1e-5)
    np.testing.assert_allclose(kin.fk(plan.path[1][1]), compose_view_action(kin.fk(HOME), twist, 0.05), atol=1e-5)


# ---------------------------------------------------------------- MotionQueue: limits against time
LIN, ANG = MotionLimits().max_linear_speed_mps, MotionLimits().max_angular_speed_rad_s
JOINT = default_robot().velocity_limits()


def run_stream(executor, rate_hz, twist, n, dt=0.001, duration=0.1, frame_id=CAMERA_FRAME):
    """Send ``n`` actions at ``rate_hz`` through a MotionQueue to a trajectory follower (what
    sim_node runs), stepping in ``dt``; returns the joints every step, the queue and the
    twists it accepted."""
    queue = MotionQueue(executor)
    follower = TrajectoryFollower(HOME, JOINT)
    log, accepted, plans = [HOME.copy()], [], []
    t, sent, period = 0.0, 0, 1.0 / rate_hz
    while t < n * period + 1.0:
        if sent < n and t + 1e-9 >= sent * period:
            q = follower.positions
            plan = queue.submit(cmd(twist, duration, step=sent, frame_id=frame_id), t, q)
            plans.append(plan)
            if plan.success:
                accepted.append(plan.twist)
                follower.set_trajectory([TrajectoryPoint(tt, qq) for tt, qq in queue.trajectory(t)])
            sent += 1
        follower.step(dt)
        t += dt
        log.append(follower.positions.copy())
    return np.array(log), queue, accepted, plans


def camera_speeds(executor, joints, dt, every=20):
    """Peak linear and angular camera speed and peak joint speed, from poses ``every`` steps
    apart (as joint_states at 50 Hz would give them)."""
    poses = [executor.kin.fk(q) for q in joints[::every]]
    h = dt * every
    v = max(np.linalg.norm(b[:3, 3] - a[:3, 3]) for a, b in zip(poses[:-1], poses[1:])) / h
    w = max(rotation_angle(a[:3, :3].T @ b[:3, :3]) for a, b in zip(poses[:-1], poses[1:])) / h
    qd = np.max(np.abs(np.diff(joints, axis=0)), axis=0) / dt
    return v, w, qd


@pytest.mark.parametrize("rate_hz, twist, n", [
    (10, [0.02, -0.03, 0.05, 0.1, -0.2, 0.3], 12),
    (20, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], 40),  # clamped forward at twice the rate: once 0.216 m/s
    (50, [0.05, 0.0, 0.1, 0.0, 0.4, 0.0], 100),
    (1000, [0.3, 0.2, 1.0, 0.5, 1.0, 2.0], 1000),  # a 1 kHz burst: once 1.33 m/s and 3.2 rad/s
    (1000, [0.0, 0.0, 0.0, 0.0, 0.0, 3.0], 500),
])
def test_camera_speed_holds_whatever_the_rate(executor, rate_hz, twist, n):
    joints, queue, accepted, plans = run_stream(executor, rate_hz, twist, n)
    v, w, qd = camera_speeds(executor, joints, 0.001)
    assert v <= LIN * 1.001 and w <= ANG * 1.001, (v, w)
    assert np.all(qd <= JOINT * 0.9 + 1e-9), qd
    # Nothing lost silently: every action is either run or refused as dropped, and counted.
    assert len(plans) == n and queue.dropped == sum(p.code == "queue_full" for p in plans) == n - len(accepted)
    # What ran is exactly the composition of the accepted actions.
    expected = executor.kin.fk(HOME)
    for tw in accepted:
        expected = compose_view_action(expected, tw, 0.1)
    got = executor.kin.fk(joints[-1])
    assert np.linalg.norm(got[:3, 3] - expected[:3, 3]) < 1e-6
    assert rotation_angle(got[:3, :3].T @ expected[:3, :3]) < 1e-6


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_stream_past_the_wrist_singularity_keeps_the_camera_within_its_limit_at_every_instant(executor, sign):
    """The ik_node rostest's 10 s stream (10 Hz, 0.3 m/s forward, clamped to 0.1; then back)
    drives the wrist to its singularity, where the joints run at their speed fraction: a
    follower stepped at 1 ms (a controller interpolates that finely) must never see the camera
    faster than the limit. Timing the pieces by their mean speeds alone let it run 2.3 % over."""
    joints, _, accepted, _ = run_stream(executor, 10, [0.0, 0.0, sign * 0.3, 0.0, 0.0, 0.0], 100)
    v, w, qd = camera_speeds(executor, joints, 0.001, every=1)
    assert len(accepted) > 10 and np.max(qd) > 0.8 * JOINT.max()  # it did reach the singular region
    assert v <= LIN * 1.001 and w <= ANG * 1.001, (v, w)


@pytest.mark.parametrize("frame, twist", [
    (CAMERA_FRAME, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), (CAMERA_FRAME, [0.6, -0.8, 0.0, 0.0, 0.0, 0.0]),
    (CAMERA_FRAME, [0.0, 0.0, 0.0, 0.0, 3.0, 0.0]), ("tool0", [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ("camera_link", [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ("tool0", [0.0, 0.0, 0.0, 0.0, 0.0, 3.0])])
def test_an_overspeed_command_moves_the_camera_exactly_as_far_as_the_limit_allows(executor, frame, twist):
    """Ten times a limit for one 0.1 s period, through the queue and the trajectory follower
    (what ik_node and sim_node run): the camera ends 0.01 m or 0.05 rad from where it started,
    along the commanded motion, whatever frame the command was in."""
    joints, _, accepted, _ = run_stream(executor, 10, twist, 1, frame_id=frame)
    start, end = executor.kin.fk(HOME), executor.kin.fk(joints[-1])
    motion = adjoint(executor.robot.fk(np.zeros(6), frame, base=CAMERA_FRAME)) @ np.asarray(twist)  # optical frame
    moved = np.linalg.norm(end[:3, 3] - start[:3, 3])
    turned = rotation_angle(start[:3, :3].T @ end[:3, :3])
    if np.any(motion[3:]):
        assert turned == pytest.approx(ANG * 0.1, abs=1e-6)
    else:
        assert moved == pytest.approx(LIN * 0.1, abs=1e-6)
    v, w = np.linalg.norm(motion[:3]), np.linalg.norm(motion[3:])
    scale = min(LIN / v if v else np.inf, ANG / w if w else np.inf)
    expected = compose_view_action(start, motion * scale, 0.1)
    assert np.linalg.norm(end[:3, 3] - expected[:3, 3]) < 1e-6 and rotation_angle(end[:3, :3].T @ expected[:3, :3]) < 1e-6
    assert len(accepted) == 1


def test_a_10hz_stream_is_not_dropped(executor):
    _, queue, accepted, _ = run_stream(executor, 10, [0.0, 0.0, 0.05, 0.0, 0.0, 0.1], 30)
    assert queue.dropped == 0 and len(accepted) == 30


def test_a_burst_fills_the_queue_then_drops(executor):
    queue = MotionQueue(executor, QueueConfig(max_queue_s=0.2))
    plans = [queue.submit(cmd([0, 0, 0.05, 0, 0, 0]), 0.0, HOME) for _ in range(10)]
    # 0.1 s actions start after the 0.05 s lead: at 0.05, 0.15; the third would wait 0.25 s > 0.2 s.
    assert [p.success for p in plans] == [True] * 2 + [False] * 8
    assert [p.start_s for p in plans[:2]] == pytest.approx([0.05, 0.15])
    assert queue.dropped == 8 and "queue full" in plans[2].reason and plans[2].code == "queue_full"
    traj = queue.trajectory(0.0)  # hold until 0.05, then 2 x 4 waypoints
    assert traj[0] == (0.05, pytest.approx(HOME)) and len(traj) == 9
    assert traj[-1][0] == pytest.approx(0.25, abs=1e-3)


@pytest.mark.parametrize("late_s", [0.0, 1e-12, 1e-9, 5e-4])
def test_an_action_arriving_as_the_queue_ends_gives_strictly_increasing_times(executor, late_s):
    """The next action arrives so that its start (now + lead) falls a hair after the queued
    motion's end: no hold point at (almost) the end's time, so the trajectory, in nanoseconds as
    ROS sends it, never has two waypoints at one time (sim_node rejected such trajectories)."""
    queue = MotionQueue(executor)
    assert queue.submit(cmd([0, 0, 0.05, 0, 0, 0]), 0.0, HOME).success
    now = queue.end_s - queue.config.start_lead_s + late_s
    assert queue.submit(cmd([0, 0, 0.05, 0, 0, 0]), now, HOME).success
    ns = [round(t * 1e9) for t, _ in queue.trajectory(now)]
    assert all(b > a for a, b in zip(ns[:-1], ns[1:])), ns


def test_the_queue_is_dropped_when_the_arm_leaves_the_plan(executor):
    queue = MotionQueue(executor)
    fk = executor.kin.fk
    rest = np.zeros(6)
    for now in (0.0, 0.05, 0.1):  # 0.3 s of motion queued, from 0.05 s to 0.35 s
        assert queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), now, HOME).success
    on_plan = queue.expected(0.2)
    assert queue.check_tracking(on_plan, 0.2, queue.velocity(0.2), now_s=0.2) == ""
    # Stopped half way (an empty trajectory to the controller): on the path, but at rest where
    # the plan moves: no late trajectory explains it.
    stopped = queue.expected(0.15)
    assert "left the queued motion" in queue.check_tracking(stopped, 0.2, rest, now_s=0.2)
    assert not queue.busy(0.2) and queue.resyncs == 1
    for now in (0.0, 0.05, 0.1):
        queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), now, HOME)
    # Velocities unknown (a driver that publishes none): any departure drops the queue.
    assert "left the queued motion" in queue.check_tracking(queue.expected(0.15), 0.2, None, now_s=0.2)
    for now in (0.0, 0.05, 0.1):
        queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), now, HOME)
    # Still at the start 0.2 s after the motion was due (sim_node refused the trajectory): more
    # than max_lag_s late, start again from it.
    assert "left the queued motion" in queue.check_tracking(HOME, 0.25, rest, now_s=0.25)
    assert not queue.busy(0.25)
    plan = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.25, HOME)
    assert plan.start_s == pytest.approx(0.3)
    np.testing.assert_allclose(fk(plan.joints)[:3, 3], fk(HOME)[:3, 3] + 0.01 * fk(HOME)[:3, 2], atol=1e-5)
    # An arm on another path altogether (moved by someone else) is dropped at once.
    queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.3, plan.joints)
    moved = queue.expected(0.4) + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.01])
    assert "left the queued motion" in queue.check_tracking(moved, 0.4, queue.velocity(0.4), now_s=0.4)


def test_an_arm_running_a_late_trajectory_shifts_the_plan_and_keeps_the_composed_end(executor):
    """A trajectory that reached the controller late runs late (never faster): the arm is on
    the planned path, moving as planned, behind its schedule. The queue shifts later by that
    lag instead of dropping the motion, so the actions still compose onto the queued end (the CI
    flake in ik_node.test: a dropped queue landed 6.7 mm short of the composed pose)."""
    queue = MotionQueue(executor)
    twist = np.array([0.02, 0, 0.08, 0, 0.2, 0])
    for now in (0.0, 0.05, 0.1):
        assert queue.submit(cmd(twist), now, HOME).success
    end_s, end_q, end_pose = queue.end_s, queue._points[-1][1].copy(), queue._end_pose.copy()
    late, late_v = queue.expected(0.2 - 0.04), queue.velocity(0.2 - 0.04)  # the arm 40 ms behind
    assert np.max(np.abs(late - queue.expected(0.2))) > queue.config.max_tracking_error_rad
    assert queue.check_tracking(late, 0.2, late_v, now_s=0.21) == ""
    assert queue.resyncs == 0 and queue.lag_s == pytest.approx(0.04, abs=0.003)
    assert queue.end_s == pytest.approx(end_s + queue.lag_s)
    np.testing.assert_allclose(queue.expected(0.2), late, atol=queue.config.max_tracking_error_rad)
    np.testing.assert_allclose(queue._points[-1][1], end_q)
    assert queue.submit(cmd(twist), 0.2, late).success  # composes onto the queued end
    np.testing.assert_allclose(queue._end_pose, compose_view_action(end_pose, twist, 0.1), atol=1e-9)
    # The lags add up; past max_lag_s in all the arm counts as stopped.
    t = 0.25
    budget = queue.config.max_lag_s - queue.lag_s
    assert queue.check_tracking(queue.expected(t), t + budget - 0.01, queue.velocity(t), now_s=t + budget) == ""
    assert queue.lag_s == pytest.approx(queue.config.max_lag_s - 0.01, abs=0.003)
    t = 0.3
    assert "left the queued motion" in queue.check_tracking(queue.expected(t), t + 0.02, queue.velocity(t), now_s=t + 0.02)
    assert queue.resyncs == 1 and queue.lag_s == 0.0


def test_an_arm_late_to_start_starts_as_from_rest(executor):
    """The first trajectory late to the controller: the arm still at rest at its start after
    the motion was due. The plan waits for it, starting ``start_lead_s`` from now as any motion
    from rest does, so the trajectory sent next never asks it to catch up."""
    queue = MotionQueue(executor)
    assert queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.0, HOME).success
    end_pose = queue._end_pose.copy()
    assert queue.check_tracking(HOME, 0.08, np.zeros(6), now_s=0.09) == ""
    lead = queue.config.start_lead_s
    np.testing.assert_allclose(queue.expected(0.09 + lead), HOME)
    assert np.any(queue.expected(0.09 + lead + 0.01) != HOME)
    assert queue.lag_s == pytest.approx(0.09)
    np.testing.assert_allclose(queue._end_pose, end_pose)


def test_a_braking_arm_is_stopped_not_late(executor):
    """Stopped on the path with a little velocity left (a driver's filtered velocities, a
    protective stop braking): not moving as the plan moves there, so the queue is dropped, never
    shifted (a shift would give the stopped arm less time than planned for the rest)."""
    queue = MotionQueue(executor)
    for now in (0.0, 0.05, 0.1):
        queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), now, HOME)
    braking = queue.velocity(0.15) * 0.0
    braking[np.argmax(np.abs(queue.velocity(0.15)))] = 0.02 * np.sign(queue.velocity(0.15)).max()
    assert "left the queued motion" in queue.check_tracking(queue.expected(0.15), 0.2, braking, now_s=0.2)


def test_a_path_that_doubles_back_is_matched_on_the_leg_the_arm_is_on(executor):
    """Forward then back: an arm late on the forward leg is near a point of the return leg
    too; the match must move as the arm moves (forward), never the return leg's."""
    queue = MotionQueue(executor)
    queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.0, HOME)  # forward 0.05-0.15 s
    queue.submit(cmd([0, 0, -0.1, 0, 0, 0]), 0.05, HOME)  # back 0.15-0.25 s
    # The arm 0.11875 s late on the forward leg (between two points of the 2.5 ms look-back grid),
    # where the plan returns 0.02 s ago (on the grid: the closer point by position alone).
    t_arm, stamp = 0.100625, 0.219375
    forward = queue.velocity(t_arm)
    np.testing.assert_allclose(queue.expected(stamp - 0.02), queue.expected(t_arm), atol=queue.config.max_tracking_error_rad)
    assert np.dot(forward, queue.velocity(stamp - 0.02)) < 0  # the return leg there runs the other way
    assert queue.check_tracking(queue.expected(t_arm), stamp, forward, now_s=stamp) == ""
    assert queue.lag_s == pytest.approx(0.11875, abs=0.0015)


def test_the_lag_budget_is_per_motion_from_rest(executor):
    queue = MotionQueue(executor)
    assert queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.0, HOME).success
    assert queue.check_tracking(HOME, 0.08, np.zeros(6), now_s=0.09) == "" and queue.lag_s > 0
    later = 5.0  # the motion long over: the next one starts from rest with the whole budget
    assert queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), later, HOME).success
    assert queue.lag_s == 0.0


def run_late_stream(executor, rate_hz, twist, n, late_s, stale_s, velocities=True, plan_s=0.0, dt=0.001):
    """As :func:`run_stream`, with the delays of a loaded graph (ik_node and sim_node on two
    busy cores): planning an accepted action takes ``plan_s`` (IK at four waypoints; a number,
    or a function of how many were accepted before), during which later actions wait in turn; its trajectory, stamped when planning began, reaches the
    follower ``late_s`` (the same, or a function) after planning ends, never before the one sent before it. The queue sees the joints (and their velocities,
    unless ``velocities`` is False) as measured ``stale_s`` before it plans, as ik_node does
    with a joint_states callback behind. Returns the joints every step and the plans."""
    queue = MotionQueue(executor)
    follower = TrajectoryFollower(HOME, JOINT)
    log, pending, plans = [(0.0, HOME.copy(), np.zeros(6))], [], []
    t, sent, period, free_at, last_arrival = 0.0, 0, 1.0 / rate_hz, 0.0, 0.0
    while t < n * period + 1.5:
        while pending and pending[0][0] <= t + 1e-12:
            _, stamp, points = pending.pop(0)
            follower.set_trajectory([TrajectoryPoint(tt, qq) for tt, qq in points], elapsed_s=t - stamp)
        while sent < n and t + 1e-9 >= sent * period and t + 1e-9 >= free_at:
            stamp, q, v = ([e for e in log if e[0] <= t - stale_s + 1e-12] or log[:1])[-1]
            plan = queue.submit(cmd(twist, step=sent), t, q, joints_stamp_s=stamp,
                                velocities=v if velocities else None)
            plans.append(plan)
            sent += 1
            if plan.success:  # sent, stamped when planning is over (as ik_node does)
                k = sum(p.success for p in plans) - 1
                took = plan_s(k) if callable(plan_s) else plan_s
                late = late_s(k) if callable(late_s) else late_s
                # One publisher, one connection: a trajectory never overtakes the one before it.
                arrives = max(t + took + late, pending[-1][0] if pending else 0.0, last_arrival)
                last_arrival = arrives
                pending.append((arrives, t + took, queue.trajectory(t + took)))
                free_at = t + took
        before = follower.positions.copy()
        follower.step(dt)
        t += dt
        log.append((t, follower.positions.copy(), (follower.positions - before) / dt))
    return np.array([q for _, q, _ in log]), plans


def first_plan_slow(k):
    return 0.07 if k == 0 else 0.0


def first_transit_late(k):
    return 0.06 if k == 0 else 0.0


@pytest.mark.parametrize("plan_s, late_s, stale_s, velocities", [
    # The fuzz tier's CI failure: the first plan took 70 ms and its trajectory, stamped before
    # planning, reached the controller 20 ms into its motion; the second, on time, asked the still
    # arm to catch up (0.30 m/s here over 10 ms, 0.15 m/s in CI over 20 ms) -- fixed by stamping
    # when sent and shifting motion not yet sent (MotionQueue.trajectory).
    (first_plan_slow, 0.0, 0.02, True), (first_plan_slow, 0.0, 0.02, False), (0.07, 0.0, 0.03, False),
    # Trajectories late in transit, stale joints: the queue dropped, a motion from rest from joints
    # the arm had left (up to 0.104 m/s) -- fixed by waiting for the arm to settle.
    (0.0, 0.07, 0.05, True), (0.0, 0.25, 0.02, True), (0.0, 0.25, 0.05, False),
    (0.0, 0.0, 0.06, True), (0.02, 0.12, 0.0, True),
    # Session 10's CI failure (0.150 m/s): the first trajectory 60 ms late in transit, the next
    # queued behind it, planned from where the arm should have been by then; the follower caught
    # up from the late arm (0.166 m/s here) -- fixed by running no faster than the trajectory's
    # fastest segment (TrajectoryFollower).
    (0.0, first_transit_late, 0.0, True), (0.01, first_transit_late, 0.02, True),
], ids=["ci-first-plan-70ms", "ci-first-plan-70ms-no-velocities", "every-plan-70ms", "transit-70ms-stale-50ms",
        "transit-250ms", "transit-250ms-no-velocities", "stale-60ms", "plan-20ms-transit-120ms",
        "ci-first-transit-60ms", "ci-first-transit-60ms-plan-10ms-stale-20ms"])
def test_camera_speed_holds_with_late_trajectories_and_stale_joints(executor, plan_s, late_s, stale_s, velocities):
    """A 1 kHz burst through a loaded graph: slow planning, trajectories late to the controller,
    joint_states late to the queue. The camera never exceeds the limits (from the follower's
    joints every 10 ms): no trajectory asks the arm to catch up with motion it was never sent in
    time, and no motion starts from joints the arm has already left (refused as 'settling')."""
    joints, plans = run_late_stream(executor, 1000, [0.3, 0.2, 1.0, 0.5, 1.0, 2.0], 400, late_s, stale_s, velocities,
                                    plan_s=plan_s)
    v, w, qd = camera_speeds(executor, joints, 0.001, every=10)
    assert v <= LIN * 1.001 and w <= ANG * 1.001, (v, w)
    assert np.all(qd <= JOINT + 1e-9), qd
    codes = {p.code for p in plans if not p.success}
    assert codes <= {"queue_full", "settling"}, codes
    assert sum(p.success for p in plans) >= 3, "nothing of the burst ran"


def test_a_trajectory_sent_after_slow_planning_starts_its_new_motion_a_lead_later(executor):
    queue = MotionQueue(executor)
    plan = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.0, HOME)  # from rest: motion due at 0.05
    assert plan.success
    traj = queue.trajectory(0.07)  # sent 70 ms later
    lead = queue.config.start_lead_s
    moving = [t for (t, q), (t1, q1) in zip(traj[:-1], traj[1:]) if np.any(q1 != q)]
    assert moving[0] == pytest.approx(lead) and np.all(traj[0][1] == HOME)
    assert queue.end_s == pytest.approx(0.07 + lead + plan.trajectory_duration_s, abs=1e-9)
    # Sent already: the next action composes onto its end and the sent part is not moved again.
    sent_end = queue.end_s
    assert queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.08, HOME).success
    before = [t for t, _ in queue._points if t <= sent_end + 1e-9]
    queue.trajectory(0.08)
    assert [t for t, _ in queue._points][:len(before)] == pytest.approx(before)
    # A second action planned so slowly that the sent motion ends before the trajectory can
    # arrive: the arm holds at its end until the new motion starts a lead after sending.
    end_sent = queue.end_s
    late = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), end_sent - 0.06, HOME)
    assert late.success
    queue.trajectory(end_sent + 0.01)
    pts = queue._points
    starts = [t for (t, q), (t1, q1) in zip(pts[:-1], pts[1:]) if t > end_sent - 1e-9 and np.any(q1 != q)]
    assert starts[0] == pytest.approx(end_sent + 0.01 + lead)


def test_a_motion_from_rest_waits_for_a_measurement_of_the_arm_at_rest(executor):
    queue = MotionQueue(executor)
    assert queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.0, HOME, joints_stamp_s=0.0, velocities=np.zeros(6)).success
    end = queue.end_s
    later = end + queue.config.settle_s + 0.01  # the queue idle
    # The newest joint_states predates the motion's end: where the arm is now is unknown.
    stale = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), later, HOME, joints_stamp_s=end - 0.01, velocities=np.zeros(6))
    assert not stale.success and stale.code == "settling" and "newest joint_states" in stale.reason
    # Measured after the end but still moving (a trajectory that ran late): not from there either.
    moving = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), later, HOME, joints_stamp_s=later,
                          velocities=np.array([0, 0, 0.05, 0, 0, 0]))
    assert not moving.success and moving.code == "settling" and "0.050 rad/s" in moving.reason
    q_end = queue.expected(end)
    ok = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), later, q_end, joints_stamp_s=later, velocities=np.zeros(6))
    assert ok.success, ok.reason
    # Without a stamp (the in-process callers, which pass the true joints) nothing is refused.
    assert MotionQueue(executor).submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.0, HOME).success


@pytest.mark.parametrize("dropped", [False, True])
def test_a_clock_that_goes_back_forgets_the_queue_of_the_old_clock(executor, dropped):
    """A restarted simulator's /clock starts again near 0: the queue end (and a dropped motion's
    horizon) from the old clock would keep the queue busy, or motion from rest waiting to
    settle, until the new clock passed them. A jump back forgets them; a small step back does not."""
    queue = MotionQueue(executor)
    for now in (100.0, 100.05, 100.1):
        assert queue.note_clock(now) is None
        queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), now, HOME)
    if dropped:  # the arm left the plan: the dropped motion's horizon now guards a restart
        assert queue.check_tracking(queue.expected(100.15) + 0.01, 100.15, None, now_s=100.15)
    assert queue.note_clock(100.15 - queue.CLOCK_JUMP_BACK_S / 2) is None  # a wall clock stepped a little
    assert queue.busy(100.12) != dropped
    restart = 3.0
    assert queue.from_rest_refusal(restart, np.zeros(6)) is not None  # the old clock's times block it
    why = queue.note_clock(restart)
    assert why and "clock went back" in why and queue.clock_resets == 1
    assert not queue.busy(restart)
    assert queue.from_rest_refusal(restart, np.zeros(6)) is None
    plan = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), restart, HOME, joints_stamp_s=restart, velocities=np.zeros(6))
    assert plan.success, plan.reason
    assert queue.trajectory(restart)[0][0] == pytest.approx(queue.config.start_lead_s, abs=1e-6)  # starts now, not at 100 s
    assert queue.note_clock(restart + 0.01) is None and queue.clock_resets == 1


def test_after_a_resync_the_dropped_motion_is_given_max_lag_s_to_end(executor):
    queue = MotionQueue(executor)
    for now in (0.0, 0.05, 0.1):
        queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), now, HOME)
    end = queue.end_s
    assert "left the queued motion" in queue.check_tracking(queue.expected(0.15), 0.2, None, now_s=0.2)
    until = end + queue.config.max_lag_s
    early = queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), 0.2, HOME, joints_stamp_s=until - 0.01, velocities=np.zeros(6))
    assert not early.success and early.code == "settling"
    assert queue.submit(cmd([0, 0, 0.1, 0, 0, 0]), until + 0.01, HOME, joints_stamp_s=until,
                        velocities=np.zeros(6)).success


def test_a_lag_shift_moves_what_was_sent_with_it(executor):
    """After the plan shifts later for a late arm, the motion sent before is still 'sent': the
    next trajectory carries it unchanged (no hold inserted in the middle of a motion under way)."""
    queue = MotionQueue(executor)
    twist = np.array([0.02, 0, 0.08, 0, 0.2, 0])
    for now in (0.0, 0.05, 0.1):
        assert queue.submit(cmd(twist), now, HOME).success
        queue.trajectory(now)
    # Near the end of the queued motion, the arm 40 ms behind: the last pieces, shifted past
    # where the sent motion ended, start sooner than a lead from now.
    stamp = queue.end_s - 0.05
    late, late_v = queue.expected(stamp - 0.04), queue.velocity(stamp - 0.04)
    assert queue.check_tracking(late, stamp, late_v, now_s=stamp + 0.01) == "" and queue.lag_s > 0.03
    shifted = list(queue._points)
    queue.trajectory(stamp + 0.01)
    assert len(queue._points) == len(shifted)
    assert [t for t, _ in queue._points] == pytest.approx([t for t, _ in shifted])


def test_joints_stamped_on_a_clock_that_went_back_are_told_apart():
    """After a restarted simulator's clock jump, its last joint_states (old clock, seconds ahead)
    must not seed a motion from rest; joints a little ahead of a lagging /clock are fine."""
    assert MotionQueue.joints_from_another_clock(25.0, 0.5)
    assert not MotionQueue.joints_from_another_clock(0.55, 0.5)  # /clock a step behind
    assert not MotionQueue.joints_from_another_clock(0.5 + MotionQueue.FUTURE_JOINTS_S, 0.5)
    assert not MotionQueue.joints_from_another_clock(25.0, 0.0)  # no clock yet: nothing to judge by
