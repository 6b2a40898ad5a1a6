"""Small pure helpers between ROS messages and the core's numpy arrays and dataclasses."""
from __future__ import annotations

import numpy as np
import rospy
import tf2_ros
from cv_bridge import CvBridge
from geometry_msgs.msg import Pose, Transform, TransformStamped
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header

from ..world.camera import Intrinsics
from ..common.geometry import matrix_to_quat, quat_to_matrix, make_transform
from ..arm.robot import ARM_JOINTS

_BRIDGE = CvBridge()

#: What a tf lookup raises when the transform is not there (yet): no such frame, frames not
#: connected, or a time outside the buffer.
TF_ERRORS = (tf2_ros.LookupException, tf2_ros.ConnectivityException, tf2_ros.ExtrapolationException)


def header(stamp: rospy.Time, frame_id: str) -> Header:
    h = Header()
    h.stamp = stamp
    h.frame_id = frame_id
    return h


def _image(arr: np.ndarray, encoding: str, stamp: rospy.Time, frame_id: str) -> Image:
    # Built by hand: cv_bridge's cv2_to_imgmsg calls numpy's deprecated tostring().
    arr = np.ascontiguousarray(arr)
    msg = Image(header=header(stamp, frame_id), height=arr.shape[0], width=arr.shape[1], encoding=encoding,
                is_bigendian=0, step=arr.shape[1] * arr.dtype.itemsize * (arr.shape[2] if arr.ndim == 3 else 1))
    msg.data = arr.tobytes()
    return msg


def rgb_to_msg(rgb: np.ndarray, stamp: rospy.Time, frame_id: str) -> Image:
    return _image(rgb.astype(np.uint8, copy=False), "rgb8", stamp, frame_id)


def depth_to_msg(depth: np.ndarray, stamp: rospy.Time, frame_id: str) -> Image:
    """32FC1 metres (REP 118), NaN where there is no return."""
    return _image(depth.astype("<f4", copy=False), "32FC1", stamp, frame_id)


def msg_to_rgb(msg: Image) -> np.ndarray:
    return _BRIDGE.imgmsg_to_cv2(msg, desired_encoding="rgb8")


def msg_to_depth(msg: Image) -> np.ndarray:
    """Depth in metres as float32; 16UC1 (millimetres, as a real RealSense) is converted."""
    if msg.encoding == "16UC1":
        d = _BRIDGE.imgmsg_to_cv2(msg).astype(np.float32) / 1000.0
        d[d == 0] = np.nan
        return d
    return _BRIDGE.imgmsg_to_cv2(msg, desired_encoding="32FC1").astype(np.float32)


def camera_info_msg(k: Intrinsics, stamp: rospy.Time, frame_id: str) -> CameraInfo:
    msg = CameraInfo()
    msg.header = header(stamp, frame_id)
    msg.width, msg.height = k.width, k.height
    msg.distortion_model = "plumb_bob"
    msg.D = [0.0] * 5
    msg.K = k.k.reshape(-1).tolist()
    msg.R = np.eye(3).reshape(-1).tolist()
    msg.P = k.p.reshape(-1).tolist()
    return msg


def msg_to_intrinsics(msg: CameraInfo) -> Intrinsics:
    """sensor_msgs/CameraInfo -> Intrinsics (K of the image as published; distortion ignored,
    as a RealSense's aligned colour stream has none to speak of)."""
    k = [float(v) for v in msg.K]
    if msg.width < 1 or msg.height < 1 or len(k) != 9 or not all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise ValueError(f"no usable camera model: {msg.width}x{msg.height}, K={list(msg.K)}")
    return Intrinsics(int(msg.width), int(msg.height), k[0], k[4], k[2], k[5])


def arm_joints(msg: JointState) -> np.ndarray | None:
    """(6,) positions of the arm (ARM_JOINTS order) in a sensor_msgs/JointState, or None when it
    lacks one of them (another group's joint_states, e.g. a gripper's, or a malformed message)."""
    try:
        return np.array([msg.position[msg.name.index(n)] for n in ARM_JOINTS], dtype=float)
    except (ValueError, IndexError):
        return None


def arm_joint_velocities(msg: JointState) -> np.ndarray | None:
    """(6,) velocities of the arm (ARM_JOINTS order), or None when the message carries none for
    one of them (velocity is optional in sensor_msgs/JointState) or they are not finite."""
    try:
        v = np.array([msg.velocity[msg.name.index(n)] for n in ARM_JOINTS], dtype=float)
    except (ValueError, IndexError):
        return None
    return v if np.all(np.isfinite(v)) else None


def joint_state_msg(names, positions, velocities, stamp: rospy.Time) -> JointState:
    msg = JointState()
    msg.header = header(stamp, "")
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    msg.velocity = [float(v) for v in velocities]
    return msg


def view_action_msg(twist, stamp: rospy.Time, frame_id: str, duration_s: float, step: int, source: str):
    """(6,) twist (vx vy vz wx wy wz) -> harvest_view_planning/ViewAction."""
    from harvest_view_planning.msg import ViewAction
    msg = ViewAction()
    msg.header = header(stamp, frame_id)
    (msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z,
     msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) = (float(v) for v in twist)
    msg.duration = float(duration_s)
    msg.step = int(step)
    msg.source = source
    return msg


def spin_at(rate_hz: float, tick) -> None:
    """Call ``tick()`` at ``rate_hz`` (ROS time, so simulated time under use_sim_time) until shutdown."""
    rate = rospy.Rate(rate_hz)
    while not rospy.is_shutdown():
        tick()
        try:
            rate.sleep()
        except rospy.ROSTimeMovedBackwardsException:
            pass  # the simulator was reset
        except rospy.ROSInterruptException:
            return  # shut down while sleeping (e.g. the launch ended)


def trajectory_from_msg(msg) -> tuple[list[str], list[tuple[float, list[float]]]]:
    """trajectory_msgs/JointTrajectory -> (joint names, [(time_from_start_s, positions)])."""
    return list(msg.joint_names), [(p.time_from_start.to_sec(), list(p.positions)) for p in msg.points]


def transform_to_msg(t: np.ndarray) -> Transform:
    msg = Transform()
    msg.translation.x, msg.translation.y, msg.translation.z = (float(v) for v in t[:3, 3])
    q = matrix_to_quat(t[:3, :3])
    msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = (float(v) for v in q)
    return msg


def transform_stamped(t: np.ndarray, stamp: rospy.Time, parent: str, child: str) -> TransformStamped:
    msg = TransformStamped()
    msg.header = header(stamp, parent)
    msg.child_frame_id = child
    msg.transform = transform_to_msg(t)
    return msg


def msg_to_transform(msg: Transform) -> np.ndarray:
    q = (msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w)
    return make_transform(quat_to_matrix(q), (msg.translation.x, msg.translation.y, msg.translation.z))


def pose_to_msg(t: np.ndarray) -> Pose:
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in t[:3, 3])
    q = matrix_to_quat(t[:3, :3])
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = (float(v) for v in q)
    return msg


def msg_to_pose(msg: Pose) -> np.ndarray:
    q = (msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w)
    return make_transform(quat_to_matrix(q), (msg.position.x, msg.position.y, msg.position.z))


def detections_to_msg(detections, image_header: Header, width: int, height: int):
    """[detector.boxes.Detection] -> harvest_view_planning/Detection2DArray for that image."""
    from harvest_view_planning.msg import Detection2D, Detection2DArray
    msg = Detection2DArray(header=image_header, image_width=int(width), image_height=int(height))
    for d in detections:
        x0, y0, x1, y1 = (float(v) for v in d.box)
        msg.detections.append(Detection2D(class_name=d.class_name, score=float(d.score),
                                          x_min=x0, y_min=y0, x_max=x1, y_max=y1))
    return msg

