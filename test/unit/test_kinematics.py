import numpy as np
import pytest

from harvest_view_planning.world.config import SimConfig
from harvest_view_planning.errors import KinematicsError
from harvest_view_planning.common.geometry import make_transform
from harvest_view_planning.arm.kinematics import Kinematics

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


PACKAGED_MOUNT = '<origin xyz="0 0 0.035" rpy="0 -1.570796326794897 0"/>'
LAB_MOUNT = '<origin xyz="0.031 -0.024 0.052" rpy="0.12 -1.42 0.21"/>'


def lab_urdf() -> str:
    from harvest_view_planning import URDF_PATH
    text = URDF_PATH.read_text()
    assert text.count(PACKAGED_MOUNT) == 1
    return text.replace(PACKAGED_MOUNT, LAB_MOUNT)


def test_kinematics_follow_the_description_they_are_given():
    """A robot_description with another camera mount gives that mount's FK and IK (nodes hand it
    robot_description's text); without one, the packaged model's."""
    from harvest_view_planning.arm.kinematics import kinematics_from_description
    from harvest_view_planning.arm.robot import CAMERA_FRAME, RobotModel, default_robot
    robot, kin = kinematics_from_description(lab_urdf())
    expected = RobotModel.from_urdf_string(lab_urdf()).fk(HOME, CAMERA_FRAME)
    np.testing.assert_allclose(kin.fk(HOME), expected, atol=1e-12)
    assert np.linalg.norm(expected[:3, 3] - default_robot().fk(HOME, CAMERA_FRAME)[:3, 3]) > 0.02
    np.testing.assert_allclose(robot.fk(HOME, CAMERA_FRAME), expected, atol=1e-12)
    res = kin.ik(RobotModel.from_urdf_string(lab_urdf()).fk(HOME + 0.1, CAMERA_FRAME), HOME)
    assert res.success and res.position_error_m < 1e-5
    for blank in (None, "", "  \n"):
        robot, kin = kinematics_from_description(blank)
        assert robot is default_robot()
        np.testing.assert_allclose(kin.fk(HOME), default_robot().fk(HOME, CAMERA_FRAME), atol=1e-12)


def test_kinematics_from_description_take_the_frames_asked_for():
    from harvest_view_planning.arm.kinematics import IkConfig, kinematics_from_description
    from harvest_view_planning.arm.robot import RobotModel
    _, kin = kinematics_from_description(lab_urdf(), "base_link", "camera_link", IkConfig(restarts=0))
    assert (kin.config.base_frame, kin.config.tip_frame, kin.config.restarts) == ("base_link", "camera_link", 0)
    np.testing.assert_allclose(kin.fk(HOME), RobotModel.from_urdf_string(lab_urdf()).fk(HOME, "camera_link"), atol=1e-12)


@pytest.mark.parametrize("base, tip, missing", [("base_link", "camera_optical", "camera_optical"),
                                                ("robot_base", "camera_color_optical_frame", "robot_base")])
def test_a_description_without_the_frame_is_refused_naming_it(base, tip, missing):
    from harvest_view_planning.errors import UrdfError
    from harvest_view_planning.arm.kinematics import kinematics_from_description
    with pytest.raises(UrdfError, match=f"has no link '{missing}'"):
        kinematics_from_description(lab_urdf(), base, tip)


def test_a_chain_that_skips_the_arm_is_refused():
    from harvest_view_planning.arm.kinematics import kinematics_from_description
    with pytest.raises(KinematicsError, match="expected"):
        kinematics_from_description(lab_urdf(), "tool0", "camera_color_optical_frame")
