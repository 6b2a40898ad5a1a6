"""``hvp dataset export --format act``: this project's episodes in the layout the original ACT
code (tonyzhaozh/act, ``utils.EpisodicDataset`` and ``get_norm_stats``) loads.

ACT reads ``episode_{i}.hdf5`` for i = 0..N-1 from one folder, each with

* ``observations/images/<camera>`` (T, H, W, 3) uint8 RGB, one dataset per camera name of the
  task config (``--camera``, default ``wrist``: the camera rides on the arm);
* ``observations/qpos`` (T, 6) and ``observations/qvel`` (T, 6): the UR5e's joint angles (rad)
  and their finite-difference velocities (rad/s);
* ``action`` (T, 6): the camera twist label (m/s, rad/s, optical frame; what this package's
  policy learns), or with ``--action qpos`` the next step's joint angles (canonical ACT: a
  joint-position target);
* the file attribute ``sim`` (True: ACT then aligns actions without its real-robot shift).

``get_norm_stats`` stacks every episode into one array, so ACT needs episodes of one length:
shorter ones are padded to the longest by holding still (the last observation repeated, a
zero twist, or the last joint angles as the target); ``original_length`` says where the real
episode ended. ``observations/depth`` (T, H, W) float32 metres (0 = no return) is kept beside
the images for those who want it; ACT ignores it. ``export.json`` maps each exported index to
its source file.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..episodes.dataset import DatasetError, load_dataset, uint16_to_rgbd

ACTIONS = ("twist", "qpos")


def _joints(path: Path) -> np.ndarray:
    import h5py
    with h5py.File(path, "r") as f:
        if "observations/joints" not in f:
            raise DatasetError(f"{path}: no observations/joints (recorded before joint angles were kept); "
                               "ACT's qpos needs them")
        return f["observations/joints"][()].astype(np.float64)


def _pad(a: np.ndarray, length: int, fill=None) -> np.ndarray:
    """``a`` extended to ``length`` rows: ``fill`` (or the last row repeated)."""
    extra = length - len(a)
    if extra <= 0:
        return a
    tail = np.repeat(a[-1:], extra, axis=0) if fill is None else np.broadcast_to(fill, (extra,) + a.shape[1:])
    return np.concatenate([a, tail.astype(a.dtype)], axis=0)


def export_act(folders: list[str | Path], out: str | Path, camera: str = "wrist", action: str = "twist",
               progress: bool = True) -> dict:
    """Write every trainable episode of ``folders`` into ``out`` in ACT's layout; returns the
    summary written to ``out/export.json``."""
    import h5py
    from tqdm import tqdm
    if action not in ACTIONS:
        raise DatasetError(f"--action must be one of {', '.join(ACTIONS)}, got {action!r}")
    if not camera or "/" in camera:
        raise DatasetError(f"--camera must be a plain dataset name (as in ACT's camera_names), got {camera!r}")
    episodes = [e for folder in folders for e in load_dataset(folder)]
    if not episodes:
        raise DatasetError(f"no trainable episodes in {', '.join(str(f) for f in folders)}")
    out = Path(out)
    if out.exists() and any(out.glob("episode_*.hdf5")):
        raise DatasetError(f"{out} already holds episode files; export into an empty folder")
    out.mkdir(parents=True, exist_ok=True)
    length = max(e.length for e in episodes)
    rows = []
    for i, ep in enumerate(tqdm(episodes, desc="export act", unit="ep", file=sys.stderr, disable=not progress)):
        rgb, depth = uint16_to_rgbd(ep.images)
        depth = np.nan_to_num(depth, nan=0.0)
        qpos = _joints(ep.path)
        if len(qpos) != ep.length:
            raise DatasetError(f"{ep.path}: {len(qpos)} joint rows for {ep.length} steps")
        dt = 1.0 / float(ep.metadata.get("control_rate_hz", 10.0))
        qpos_p = _pad(qpos, length)
        qvel = np.zeros_like(qpos_p)
        qvel[:-1] = np.diff(qpos_p, axis=0) / dt
        if action == "twist":
            act = _pad(ep.action.astype(np.float32), length, fill=np.zeros(6, np.float32))
        else:
            act = np.concatenate([qpos_p[1:], qpos_p[-1:]], axis=0).astype(np.float32)
        path = out / f"episode_{i}.hdf5"
        with h5py.File(path, "w") as f:
            f.attrs["sim"] = True
            f.attrs["original_length"] = int(ep.length)
            f.attrs["source"] = str(ep.path)
            f.attrs["action_kind"] = action
            f.attrs["control_rate_hz"] = 1.0 / dt
            for key in ("seed", "crop", "occlusion", "demonstrator"):
                if key in ep.metadata:
                    f.attrs[key] = ep.metadata[key]
            obs = f.create_group("observations")
            images = obs.create_group("images")
            images.create_dataset(camera, data=_pad(rgb, length), compression="gzip", compression_opts=4,
                                  chunks=(1,) + rgb.shape[1:])
            obs.create_dataset("depth", data=_pad(depth.astype(np.float32), length), compression="gzip",
                               compression_opts=4, chunks=(1,) + depth.shape[1:])
            obs.create_dataset("qpos", data=qpos_p)
            obs.create_dataset("qvel", data=qvel)
            f.create_dataset("action", data=act)
        rows.append({"index": i, "file": path.name, "source": str(ep.path), "length": int(ep.length)})
    summary = {"format": "act", "episodes": len(rows), "episode_len": int(length), "camera_names": [camera],
               "action": action, "action_dim": 6, "state_dim": 6, "out": str(out), "files": rows}
    (out / "export.json").write_text(json.dumps(summary, indent=2))
    return summary
