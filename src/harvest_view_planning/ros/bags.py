"""Episodes as rosbags: one bag per episode, the same topics whether it was recorded from the
live graph (recorder_node) or written in-process (``hvp collect --bags``).

Topics: camera/color/image_raw (rgb8), camera/color/camera_info,
camera/aligned_depth_to_color/image_raw (32FC1), its camera_info, view_planner/action
(ViewAction), joint_states, /tf (robot links from the URDF), sim/target_visibility, and
/episode/metadata (std_msgs/String, JSON; the last one on the topic is final and carries
``success``).

Reading a bag back aligns every ViewAction with the newest colour and depth images stamped at
or before it, and the camera pose with forward kinematics of the joint state at the image's
stamp (what tf would say); the observation after the last action closes the episode.

A recorder killed mid-episode (SIGKILL, power loss) leaves ``NAME.bag.active``: no index and no
closing metadata. :func:`recover_active_bag` reindexes a *copy* (as ``rosbag reindex`` does:
the chunks written so far; the one still in the recorder's memory is lost) and reads it, marked
``interrupted``; the original file is never modified.
"""
from __future__ import annotations

import bisect
import json
import shutil
from pathlib import Path

import numpy as np
import rosbag
import rospy
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from harvest_view_planning.msg import TargetVisibility

from ..world.camera import intrinsics
from ..episodes.dataset import DatasetError
from ..episodes.episode import Episode
from ..arm.motion import delta_pose
from ..arm.robot import ARM_JOINTS, CAMERA_FRAME, RobotModel, default_robot
from . import conversions as conv

TOPICS = {
    "rgb": "/camera/color/image_raw", "rgb_info": "/camera/color/camera_info",
    "depth": "/camera/aligned_depth_to_color/image_raw", "depth_info": "/camera/aligned_depth_to_color/camera_info",
    "action": "/view_planner/action", "joints": "/joint_states", "tf": "/tf", "visibility": "/sim/target_visibility",
    "metadata": "/episode/metadata",
}
T0 = 1.0  # bag time of step 0 for in-process episodes (ROS time 0 means "unset")


def metadata_msg(meta: dict) -> String:
    return String(data=json.dumps(meta, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def robot_tf(robot: RobotModel, q: np.ndarray, stamp: rospy.Time) -> TFMessage:
    """What robot_state_publisher would send for joints ``q``: every URDF joint, parent -> child."""
    positions = dict(zip(ARM_JOINTS, q))
    msg = TFMessage()
    for j in robot.joints.values():
        t = j.transform(positions.get(j.name, 0.0) if j.actuated else 0.0)
        msg.transforms.append(conv.transform_stamped(t, stamp, j.parent, j.child))
    return msg


def write_episode_bag(path: str | Path, episode: Episode, vfov_deg: float = 42.0,
                      robot: RobotModel | None = None) -> Path:
    """Write an in-process episode with the recorder's topics (images at the episode's size)."""
    robot = robot or default_robot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = episode.rgb.shape[1:3]
    k = intrinsics(w, h, vfov_deg)
    tmp = path.with_suffix(".bag.active")
    with rosbag.Bag(str(tmp), "w", compression=rosbag.Compression.LZ4) as bag:
        start = rospy.Time.from_sec(T0)
        bag.write(TOPICS["metadata"], metadata_msg({**episode.metadata, "final": False}), start)
        for i in range(episode.length):
            stamp = rospy.Time.from_sec(T0 + float(episode.time_s[i]))
            fid = CAMERA_FRAME
            bag.write(TOPICS["joints"], conv.joint_state_msg(ARM_JOINTS, episode.joints[i], np.zeros(6), stamp), stamp)
            bag.write(TOPICS["tf"], robot_tf(robot, episode.joints[i], stamp), stamp)
            bag.write(TOPICS["rgb"], conv.rgb_to_msg(episode.rgb[i], stamp, fid), stamp)
            bag.write(TOPICS["rgb_info"], conv.camera_info_msg(k, stamp, fid), stamp)
            bag.write(TOPICS["depth"], conv.depth_to_msg(episode.depth[i], stamp, fid), stamp)
            bag.write(TOPICS["depth_info"], conv.camera_info_msg(k, stamp, fid), stamp)
            vis = TargetVisibility(header=conv.header(stamp, fid), visible_fraction=float(episode.visible_fraction[i]),
                                   ideal_view=bool(episode.ideal_view[i]), crop=str(episode.metadata.get("crop", "")),
                                   scene_seed=int(episode.metadata.get("seed", 0)))
            bag.write(TOPICS["visibility"], vis, stamp)
            if i < episode.length - 1:  # the last row is the closing observation, no command
                a = conv.view_action_msg(episode.command[i], stamp, fid,
                                         1.0 / float(episode.metadata.get("control_rate_hz", 10.0)), i,
                                         str(episode.metadata.get("demonstrator", "")))
                bag.write(TOPICS["action"], a, stamp)
        end = rospy.Time.from_sec(T0 + float(episode.time_s[-1]) + 1e-3)
        bag.write(TOPICS["metadata"], metadata_msg({**episode.metadata, "final": True}), end)
    tmp.replace(path)
    return path


def _latest_before(stamps: list[float], t: float) -> int:
    i = bisect.bisect_right(stamps, t + 1e-9) - 1
    return max(i, 0)


def read_episode_bag(path: str | Path, robot: RobotModel | None = None, recovered_from: Path | None = None) -> Episode:
    """Read a recorded episode back; raises DatasetError naming the file if it is unusable.

    Args:
        recovered_from: the ``.bag.active`` file that ``path`` is a reindexed copy of: errors
            name it, and an episode without closing metadata is accepted and marked interrupted.
    """
    robot = robot or default_robot()
    path = Path(path)
    name = recovered_from or path
    try:
        bag = rosbag.Bag(str(path), "r")
    except (rosbag.ROSBagException, OSError, ValueError) as err:
        raise DatasetError(f"{name}: cannot be read as a bag ({err})") from err
    rgb, depth, joints, actions, vis, meta = [], [], [], [], [], {}
    try:
        with bag:
            for topic, msg, t in bag.read_messages(topics=list(TOPICS.values())):
                if topic == TOPICS["rgb"]:
                    rgb.append((msg.header.stamp.to_sec(), conv.msg_to_rgb(msg)))
                elif topic == TOPICS["depth"]:
                    depth.append((msg.header.stamp.to_sec(), conv.msg_to_depth(msg)))
                elif topic == TOPICS["joints"]:
                    q = conv.arm_joints(msg)
                    if q is None:
                        continue
                    joints.append((msg.header.stamp.to_sec(), q))
                elif topic == TOPICS["action"]:
                    tw = msg.twist
                    actions.append((msg.header.stamp.to_sec(), msg.step, np.array(
                        [tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z])))
                elif topic == TOPICS["visibility"]:
                    vis.append((msg.header.stamp.to_sec(), msg.visible_fraction, msg.ideal_view))
                elif topic == TOPICS["metadata"]:
                    meta = json.loads(msg.data)
    except (rosbag.ROSBagException, OSError, ValueError, KeyError) as err:
        raise DatasetError(f"{name}: truncated or corrupted bag ({err})") from err
    if not meta:
        raise DatasetError(f"{name}: no /episode/metadata message: not an episode bag")
    if not rgb or not depth or not joints:
        raise DatasetError(f"{name}: missing images or joint states (rgb {len(rgb)}, depth {len(depth)}, "
                           f"joint_states {len(joints)})")
    if not meta.get("final", True):
        if recovered_from is None:
            raise DatasetError(f"{name}: the episode was not closed (no final metadata): truncated recording")
        # as recorder_node closes an episode cut short: interrupted, not a success
        meta.update(interrupted=True, success=False)
    if recovered_from is not None:
        meta["recovered_from"] = Path(recovered_from).name
    rgb.sort(key=lambda x: x[0])
    depth.sort(key=lambda x: x[0])
    joints.sort(key=lambda x: x[0])
    vis.sort(key=lambda x: x[0])
    actions.sort(key=lambda x: (x[1], x[0]))
    rgb_t, depth_t, js_t, vis_t = [x[0] for x in rgb], [x[0] for x in depth], [x[0] for x in joints], [x[0] for x in vis]
    # One observation per action, plus the closing one after the last action.
    obs_times = [a[0] for a in actions] + [rgb_t[-1]]
    t_start = obs_times[0]
    rows = []
    for i, t in enumerate(obs_times):
        ri = _latest_before(rgb_t, t)
        t_img = rgb_t[ri]
        di = _latest_before(depth_t, t_img)
        q = joints[_latest_before(js_t, t_img)][1]
        v = vis[_latest_before(vis_t, t_img)] if vis else (t_img, float("nan"), False)
        rows.append((t, rgb[ri][1], depth[di][1], q, v))
    poses = np.array([robot.fk(r[3], CAMERA_FRAME) for r in rows])
    dps = np.array([np.zeros(6)] + [delta_pose(poses[i - 1], poses[i]) for i in range(1, len(poses))])
    command = np.array([a[2] for a in actions] + [np.zeros(6)])
    meta.pop("final", None)
    return Episode(metadata=meta, rgb=np.array([r[1] for r in rows], np.uint8),
                   depth=np.array([r[2] for r in rows], np.float32), delta_pose=dps, camera_pose=poses,
                   joints=np.array([r[3] for r in rows]), command=command, action_ok=np.ones(len(rows), bool),
                   visible_fraction=np.array([r[4][1] for r in rows], float),
                   ideal_view=np.array([r[4][2] for r in rows], bool), time_s=np.array([r[0] - t_start for r in rows]))


def recover_active_bag(active: str | Path, workdir: str | Path, robot: RobotModel | None = None) -> Episode:
    """The episode in a killed recorder's ``NAME.bag.active``, from a reindexed copy in
    ``workdir`` (the original is only read). Without closing metadata it is marked
    ``interrupted: true`` and ``success: false``; ``recovered_from`` names the file.

    Raises:
        DatasetError: naming ``active``, with the commands to try by hand.
    """
    active = Path(active)
    copy = Path(workdir) / active.name.removesuffix(".active")
    by_hand = (f"to try by hand: mkdir /tmp/recovered && cp {active} /tmp/recovered/{copy.name} && rosbag reindex "
               f"/tmp/recovered/{copy.name} && hvp dataset convert /tmp/recovered --out OUT")
    try:
        shutil.copyfile(active, copy)
        with rosbag.Bag(str(copy), "a", allow_unindexed=True) as bag:  # rosbag reindex's own steps
            for _ in bag.reindex():
                pass
    except (rosbag.ROSBagException, OSError, ValueError, EOFError) as err:
        raise DatasetError(f"{active}: an interrupted recording that could not be reindexed ({err}); {by_hand}") from err
    return read_episode_bag(copy, robot, recovered_from=active)


def convert_bags(folder: str | Path, out: str | Path, width: int, height: int) -> dict:
    """``hvp dataset convert``: every episode bag of ``folder`` -> ``OUT/episode_NNNN.hdf5`` with
    images at ``width`` x ``height``. A bad bag is reported by name (on stderr) and the others
    still converted. A killed recorder's ``NAME.bag.active`` (without a ``NAME.bag`` beside it:
    then the recorder was renaming it, and the .bag is the episode) is converted from a reindexed
    copy (the original is never modified), marked interrupted. Returns what was converted,
    failed (every bag is one or the other) and recovered.

    Raises:
        HvpError: there is no bag in ``folder``.
    """
    import tempfile

    from ..episodes.dataset import write_episode
    from ..errors import HvpError
    from ..common.jsonio import info
    given, folder = folder, Path(folder)
    bags = sorted([*folder.glob("*.bag"), *(p for p in folder.glob("*.bag.active") if not p.with_suffix("").exists())])
    if not bags:
        raise HvpError(f"no .bag (or .bag.active) files in {given}")
    out = Path(out)
    done, errors, recovered = [], [], []
    for i, bag in enumerate(bags):
        try:
            if bag.suffix == ".active":
                with tempfile.TemporaryDirectory(prefix="hvp_reindex_") as work:
                    ep = recover_active_bag(bag, work)
                recovered.append(str(bag))
                info(f"recovered {bag}: converted from a reindexed copy (the file is unchanged)"
                     + (", marked interrupted" if ep.metadata.get("interrupted") else ""))
            else:
                ep = read_episode_bag(bag)
            done.append(str(write_episode(out / f"episode_{i:04d}.hdf5", ep, width, height)))
        except DatasetError as err:
            errors.append(str(err))
            info(f"skipped: {err}")
    return {"converted": len(done), "failed": len(errors), "errors": errors, "recovered": recovered,
            "out": str(out)}
