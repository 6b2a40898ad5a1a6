import numpy as np
import pytest

from harvest_view_planning.errors import TrajectoryError
from harvest_view_planning.robot import ARM_JOINTS, default_robot
from harvest_view_planning.trajectory import TrajectoryFollower, validate_trajectory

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
