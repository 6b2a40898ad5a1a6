"""``hvp collect --ros``: the same expert episodes as the in-process path, through the live ROS
graph (sim_node, robot_state_publisher, ik_node, expert_node, recorder_node from
launch/record_demos.launch on a private master), recorded as bags and converted to the same
HDF5 dataset."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ..experiments.collect import CollectSpec
from ..episodes.dataset import DatasetError, write_episode
from ..errors import HvpError


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def collect_ros(spec: CollectSpec, progress: bool = True, timeout_per_episode_s: float = 120.0) -> dict:
    port = _free_port()
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}"}
    os.environ["ROS_MASTER_URI"] = env["ROS_MASTER_URI"]  # for this process's rospy
    bag_dir = (spec.out / "bags").resolve()
    bag_dir.mkdir(parents=True, exist_ok=True)
    log = open(spec.out / "roslaunch.log", "w")
    launch = subprocess.Popen(["roslaunch", "-p", str(port), "harvest_view_planning", "record_demos.launch",
                               "demonstrator:=expert", "auto:=false", f"bag_dir:={bag_dir}"],
                              env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        return _run(spec, bag_dir, progress, timeout_per_episode_s)
    finally:
        launch.terminate()
        try:
            launch.wait(timeout=30)
        except subprocess.TimeoutExpired:
            launch.kill()
        log.close()


def _run(spec: CollectSpec, bag_dir: Path, progress: bool, timeout_s: float) -> dict:
    import rospy
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    from tqdm import tqdm

    from harvest_view_planning.srv import ResetScene, StartEpisode

    from .bags import read_episode_bag

    t0 = time.perf_counter()
    rospy.init_node("hvp_collect", anonymous=True, disable_signals=True)
    for name in ("sim/reset", "recorder/start", "expert/start"):
        rospy.wait_for_service(name, timeout=120.0)
    reset = rospy.ServiceProxy("sim/reset", ResetScene)
    rec_start = rospy.ServiceProxy("recorder/start", StartEpisode)
    rec_stop = rospy.ServiceProxy("recorder/stop", Trigger)
    exp_start = rospy.ServiceProxy("expert/start", StartEpisode)
    state = {"state": "idle"}

    def on_state(msg):
        state.update(json.loads(msg.data))
    rospy.Subscriber("expert/state", String, on_state)
    rows = []
    bar = tqdm(range(spec.episodes), desc="collect --ros", unit="ep", file=sys.stderr, disable=not progress)
    for i in bar:
        seed, scene_cfg, vp = spec.episode_plan(i)
        density = spec.density or 0
        # Find the wrapped viewpoint index as the in-process path does.
        res = reset(seed=seed, crop=scene_cfg.crop, occlusion=scene_cfg.occlusion, viewpoint=vp, density=density)
        if not res.success:
            n = _count_from_message(res.message)
            vp = vp % n if n else 0
            res = reset(seed=seed, crop=scene_cfg.crop, occlusion=scene_cfg.occlusion, viewpoint=vp, density=density)
            if not res.success:
                raise HvpError(f"sim/reset refused scene {seed}: {res.message}")
        rospy.sleep(0.3)
        name = f"episode_{i:04d}"
        r = rec_start(seed=seed, crop=scene_cfg.crop, occlusion=scene_cfg.occlusion, viewpoint=vp, density=density,
                      demonstrator="expert", name=name)
        if not r.success:
            raise HvpError(f"recorder/start: {r.message}")
        state["state"] = "starting"
        e = exp_start(seed=seed, crop=scene_cfg.crop, occlusion=scene_cfg.occlusion, viewpoint=vp, density=density,
                      demonstrator="expert", name=name)
        if not e.success:
            rec_stop()
            raise HvpError(f"expert/start: {e.message}")
        deadline = time.monotonic() + timeout_s
        while state["state"] in ("starting", "running") and time.monotonic() < deadline:
            time.sleep(0.05)
        rospy.sleep(0.2)  # the last frames after the final action
        rec_stop()
        try:
            ep = read_episode_bag(bag_dir / f"{name}.bag")
            ep.metadata.update({"seed": seed, "viewpoint": vp, "planner": "expert", "demonstrator": "expert",
                                "control_rate_hz": 10.0})
            write_episode(spec.out / f"{name}.hdf5", ep, 128, 96)
            ideal = np.nonzero(ep.ideal_view)[0]
            ep.metadata["time_to_ideal_s"] = float(ep.time_s[ideal[0]]) if len(ideal) else float("nan")
            ep.metadata["steps"] = int(ep.length - 1)
            rows.append(ep.metadata)
        except DatasetError as err:
            rows.append({"success": False, "seed": seed, "crop": scene_cfg.crop, "occlusion": scene_cfg.occlusion,
                         "viewpoint": vp, "steps": 0, "error": str(err)})
        ok = sum(bool(r["success"]) for r in rows)
        bar.set_postfix(success=f"{ok}/{len(rows)}")
    rospy.signal_shutdown("collect done")
    ok = [r for r in rows if r["success"]]
    return {
        "episodes": len(rows), "success_rate": len(ok) / len(rows), "successful": len(ok),
        "mean_steps": float(np.mean([r.get("steps", 0) for r in rows])),
        "mean_time_to_ideal_s": float(np.mean([r["time_to_ideal_s"] for r in ok])) if ok else float("nan"),
        "failed": [{"seed": r["seed"], "crop": r["crop"], "occlusion": r["occlusion"], "viewpoint": r["viewpoint"]}
                   for r in rows if not r["success"]],
        "out": str(spec.out), "bags": True, "ros": True, "wall_time_s": round(time.perf_counter() - t0, 1),
    }


def _count_from_message(message: str) -> int:
    import re
    m = re.search(r"has (\d+) occluded initial viewpoints", message)
    return int(m.group(1)) if m else 0
