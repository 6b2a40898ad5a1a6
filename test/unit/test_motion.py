import numpy as np
import pytest

from harvest_view_planning.config import SimConfig
from harvest_view_planning.geometry import axis_angle_to_matrix, look_at
from harvest_view_planning.kinematics import Kinematics
from harvest_view_planning.motion import (MotionExecutor, MotionLimits, ViewCommand, apply_delta,
                                          compose_view_action, delta_pose)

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
    (cmd([0, 0, 0.05, 0, 0, 0], stamp_s=10.0), 11.0, "stale"),
    (cmd([0, 0, 0.05, 0, 0, 0], stamp_s=12.0), 11.0, "future"),
    (cmd([0, 0, 0.05, 0, 0, 0], frame_id="map"), None, "unknown frame_id"),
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
