import numpy as np
import pytest

from harvest_view_planning.errors import UrdfError
from harvest_view_planning.arm.kinematics import Kinematics
from harvest_view_planning.arm.robot import (ARM_JOINTS, CAMERA_FRAME, RobotModel, TOOL_FRAME, default_robot, dh_fk)


def test_urdf_fk_of_tool0_equals_dh_formula_at_random_joints():
    robot = default_robot()
    rng = np.random.default_rng(0)
    lower, upper = robot.limits()
    for _ in range(200):
        q = rng.uniform(lower, upper)
        np.testing.assert_allclose(robot.fk(q, TOOL_FRAME, base="base"), dh_fk(q), atol=1e-12)


def test_base_link_is_dh_base_rotated_by_pi_as_ur_description():
    robot = default_robot()
    t = robot.fk(np.zeros(6), "base", base="base_link")
    np.testing.assert_allclose(t[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-12)


def test_base_from_world_puts_world_points_in_base_link_at_any_joint_position():
    robot = default_robot()
    t_bw = robot.base_from_world()
    np.testing.assert_allclose(t_bw[:3, 3], [0.0, 0.0, -0.70], atol=1e-12)  # the 0.70 m pedestal
    # a camera pose in base_link and the same pose in world agree through it, whatever the joints
    q = np.random.default_rng(1).uniform(*robot.limits())
    np.testing.assert_allclose(t_bw @ robot.fk(q, CAMERA_FRAME, base="world"), robot.fk(q, CAMERA_FRAME), atol=1e-12)
    with pytest.raises(UrdfError, match="shoulder_pan_joint.*not fixed"):
        robot.base_from_world(TOOL_FRAME)  # the arm lies between: no fixed mount


def test_joint_limits_and_velocities_match_the_ur5e():
    robot = default_robot()
    lower, upper = robot.limits()
    np.testing.assert_allclose(upper, [2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])
    np.testing.assert_allclose(lower, -upper)
    np.testing.assert_allclose(robot.velocity_limits(), 3.14)


def test_optical_frame_looks_along_tool0_z_with_x_right_y_down():
    robot = default_robot()
    t_tool_cam = robot.fk(np.zeros(6), CAMERA_FRAME, base=TOOL_FRAME)
    np.testing.assert_allclose(t_tool_cam[:3, 2], [0, 0, 1], atol=1e-12)  # optical z = tool z
    # camera_link is x forward, y left, z up; optical x = -y(camera_link), y = -z(camera_link)
    t_link_cam = robot.fk(np.zeros(6), CAMERA_FRAME, base="camera_link")
    np.testing.assert_allclose(t_link_cam[:3, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-12)


def test_camera_frames_follow_realsense2_camera():
    """camera_link -> camera_color_frame -> camera_color_optical_frame, as the driver publishes
    them (one parent each when its tf runs next to a description without them): the colour frame
    oriented as camera_link, 15 mm along its y; the optical frame only rotated. The optical frame
    sits where it sat before camera_color_frame existed (tool0 -> optical pinned)."""
    robot = default_robot()
    assert [j.child for j in robot.chain("camera_link", CAMERA_FRAME)] == ["camera_color_frame", CAMERA_FRAME]
    t_link_color = robot.fk(np.zeros(6), "camera_color_frame", base="camera_link")
    np.testing.assert_allclose(t_link_color, [[1, 0, 0, 0], [0, 1, 0, 0.015], [0, 0, 1, 0], [0, 0, 0, 1]], atol=1e-15)
    t_color_optical = robot.fk(np.zeros(6), CAMERA_FRAME, base="camera_color_frame")
    np.testing.assert_allclose(t_color_optical[:3, 3], 0, atol=1e-15)
    np.testing.assert_allclose(t_color_optical[:3, :3], [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(robot.fk(np.zeros(6), CAMERA_FRAME, base=TOOL_FRAME),
                               [[0, 1, 0, 0], [-1, 0, 0, 0.015], [0, 0, 1, 0.035], [0, 0, 0, 1]], atol=1e-15)


def test_kdl_chain_agrees_with_urdf_fk():
    robot = default_robot()
    kin = Kinematics(robot)
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(-3, 3, 6)
        np.testing.assert_allclose(kin.fk(q), robot.fk(q, CAMERA_FRAME), atol=1e-12)
    assert [j.name for j in robot.actuated_joints("base_link", CAMERA_FRAME)] == list(ARM_JOINTS)


@pytest.mark.parametrize("xml, match", [
    ("<robot", "not valid XML"),
    ("<model/>", "expected <robot>"),
    ('<robot name="r"><link name="a"/><link name="b"/></robot>', "exactly one root"),
    ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="ball"><parent link="a"/>'
     '<child link="b"/></joint></robot>', "unsupported type"),
])
def test_bad_urdf_is_refused_with_the_reason(xml, match):
    with pytest.raises(UrdfError, match=match):
        RobotModel.from_urdf_string(xml)
