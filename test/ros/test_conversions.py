"""Message conversions with a sourced workspace and no master."""
import numpy as np
import pytest
import rospy
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from harvest_view_planning.world.camera import intrinsics
from harvest_view_planning.common.geometry import look_at
from harvest_view_planning.msg import TargetVisibility, ViewAction
from harvest_view_planning.ros import conversions as conv
from harvest_view_planning.srv import ResetScene, ResetSceneRequest


def test_generated_messages_have_the_documented_fields():
    a = ViewAction()
    assert {"header", "twist", "duration", "step", "source"} <= set(a.__slots__)
    v = TargetVisibility()
    assert {"visible_fraction", "in_frame", "ideal_view", "distance_m"} <= set(v.__slots__)
    assert {"seed", "crop", "occlusion", "viewpoint", "density"} <= set(ResetSceneRequest.__slots__)
    assert ResetScene._type == "harvest_view_planning/ResetScene"


def test_rgb_and_depth_round_trip():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.1, 3.0, (48, 64)).astype(np.float32)
    depth[0, 0] = np.nan
    stamp = rospy.Time(12, 5)
    m = conv.rgb_to_msg(rgb, stamp, "cam")
    assert m.encoding == "rgb8" and m.header.frame_id == "cam" and m.header.stamp == stamp
    np.testing.assert_array_equal(conv.msg_to_rgb(m), rgb)
    d = conv.depth_to_msg(depth, stamp, "cam")
    assert d.encoding == "32FC1"
    np.testing.assert_array_equal(conv.msg_to_depth(d), depth)


def test_realsense_16uc1_depth_is_converted_to_metres():
    from cv_bridge import CvBridge
    mm = np.array([[0, 1000], [250, 3000]], dtype=np.uint16)
    out = conv.msg_to_depth(CvBridge().cv2_to_imgmsg(mm, encoding="16UC1"))
    assert np.isnan(out[0, 0])
    np.testing.assert_allclose(out[1], [0.25, 3.0])


def test_camera_info_is_consistent_with_the_intrinsics():
    k = intrinsics(640, 480, 42.0)
    info = conv.camera_info_msg(k, rospy.Time(1), "camera_color_optical_frame")
    assert (info.width, info.height) == (640, 480)
    assert info.K[0] == info.K[4] == k.fx and info.K[2] == 319.5 and info.K[5] == 239.5
    assert info.P[0] == k.fx and info.P[3] == 0.0
    assert abs(k.vfov_deg - 42.0) < 1e-9


def test_camera_info_reads_back_as_intrinsics_and_an_empty_one_is_refused():
    import pytest
    from sensor_msgs.msg import CameraInfo
    k = intrinsics(640, 480, 42.0)
    assert conv.msg_to_intrinsics(conv.camera_info_msg(k, rospy.Time(1), "cam")) == k
    with pytest.raises(ValueError, match="no usable camera model"):
        conv.msg_to_intrinsics(CameraInfo())  # a driver that has not been calibrated publishes zeros


def test_trajectory_and_transform_conversions():
    msg = JointTrajectory()
    msg.joint_names = ["a", "b"]
    msg.points = [JointTrajectoryPoint(positions=[1.0, 2.0], time_from_start=rospy.Duration(0.1))]
    names, pts = conv.trajectory_from_msg(msg)
    assert names == ["a", "b"] and pts[0][0] == 0.1 and pts[0][1] == [1.0, 2.0]
    t = look_at(np.array([0.1, 0.2, 0.3]), np.array([1.0, 0.5, 0.2]))
    np.testing.assert_allclose(conv.msg_to_transform(conv.transform_to_msg(t)), t, atol=1e-12)
    np.testing.assert_allclose(conv.msg_to_pose(conv.pose_to_msg(t)), t, atol=1e-12)


def test_arm_joints_are_read_by_name_and_another_groups_states_are_none():
    from harvest_view_planning.arm.robot import ARM_JOINTS
    q = [0.1, -1.2, 1.5, -0.3, 0.9, 2.0]
    names = list(reversed(ARM_JOINTS)) + ["gripper_joint"]  # any order, extra joints ignored
    msg = conv.joint_state_msg(names, list(reversed(q)) + [0.04], [0.0] * 7, rospy.Time(1))
    np.testing.assert_array_equal(conv.arm_joints(msg), q)
    assert conv.arm_joints(msg).dtype == float
    assert conv.arm_joints(conv.joint_state_msg(["gripper_joint"], [0.04], [0.0], rospy.Time(1))) is None
    short = conv.joint_state_msg(ARM_JOINTS, q[:5], [0.0] * 5, rospy.Time(1))  # fewer positions than names
    assert conv.arm_joints(short) is None


def test_tf_errors_are_what_a_failed_lookup_raises():
    import tf2_ros
    buffer = tf2_ros.BufferCore()  # the lookup of tf2_ros.Buffer, without a master
    buffer.set_transform(conv.transform_stamped(np.eye(4), rospy.Time(1), "base_link", "tool0"), "test")
    for target, source, stamp in (("base_link", "camera_link", rospy.Time(0)),  # no such frame
                                  ("base_link", "tool0", rospy.Time(5))):  # beyond the buffer
        with pytest.raises(conv.TF_ERRORS):
            buffer.lookup_transform_core(target, source, stamp)
