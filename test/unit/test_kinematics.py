import numpy as np
import pytest

from harvest_view_planning.config import SimConfig
from harvest_view_planning.errors import KinematicsError
from harvest_view_planning.geometry import make_transform
from harvest_view_planning.kinematics import Kinematics

HOME = np.array(SimConfig().home_joints)


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def test_fk_ik_fk_round_trip_on_1000_seeded_poses_near_the_seed(kin):
    rng = np.random.default_rng(42)
    ok, pos_err, rot_err = 0, [], []
    for _ in range(1000):
        q = HOME + rng.uniform(-0.4, 0.4, 6)
        target = kin.fk(q)
        res = kin.ik(target, HOME)
        if res.success:
            ok += 1
            p, r = kin.errors(res.joints, target)
            pos_err.append(p)
            rot_err.append(r)
    assert ok >= 990
    assert max(pos_err) < 1e-4  # 0.1 mm
    assert np.degrees(max(rot_err)) < 0.01


def test_solution_is_the_one_nearest_the_seed(kin):
    q = HOME + 0.05
    res = kin.ik(kin.fk(q), HOME)
    assert res.success
    np.testing.assert_allclose(res.joints, q, atol=1e-5)


def test_unreachable_pose_fails_clearly_and_returns_the_seed(kin):
    target = make_transform(translation=[2.0, 0.0, 0.3])
    res = kin.ik(target, HOME)
    assert not res.success
    assert "no solution" in res.reason
    np.testing.assert_array_equal(res.joints, HOME)
    assert res.position_error_m > 1.0


def test_a_large_jump_is_rejected_as_a_swing(kin):
    far = HOME + np.array([1.2, 0.3, -0.4, 0.5, 0.4, 0.2])
    res = kin.ik(kin.fk(far), HOME, max_joint_step_rad=0.3)
    assert not res.success and "swing" in res.reason
    np.testing.assert_array_equal(res.joints, HOME)


def test_bad_input_raises(kin):
    with pytest.raises(KinematicsError):
        kin.fk([0.0] * 5)
    with pytest.raises(KinematicsError):
        kin.ik(np.full((4, 4), np.nan), HOME)
