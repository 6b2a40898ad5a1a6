"""The training dataset: one HDF5 file per episode in the ACT layout, plus the command
smoothing that turns recorded camera trajectories into training actions.

Layout of ``episode_NNNN.hdf5`` (T = observed steps, H x W = the policy resolution):

* ``observations/images`` (T, H, W, 4) uint16: RGB in 0..255 and depth in millimetres
  (0 = no return), RealSense's native depth unit, lossless;
* ``observations/delta_pose`` (T, 6) float32: the camera pose of step t in the frame of step
  t-1 (translation m, rotation vector rad); zeros at t = 0;
* ``observations/camera_pose`` (T, 4, 4) float64: camera in base_link, as recorded;
* ``observations/joints`` (T, 6) float64; ``observations/visible_fraction`` (T,) and
  ``observations/ideal_view`` (T,) ground truth;
* ``action`` (T, 6) float32: the camera twist (m/s, rad/s, optical frame) taking the *smoothed*
  trajectory from step t to t+1, recomputed from the smoothed poses (zero at the last step);
* ``command`` (T, 6) float32: the twist actually commanded at step t, before smoothing;
* attributes: the episode metadata (seed, split, crop, occlusion, viewpoint, density,
  demonstrator, success, control_rate_hz, image_width, image_height, ...), and
  ``smoothing_sigma_steps``.

Smoothing (documented filter): the positions and the orientations (rotation vectors relative
to the first pose) are split into the straight line between the first and the last pose plus a
residual; the residual, zero at both ends, is filtered with a zero-phase Gaussian of
``sigma_steps`` (zero padding), and the line added back. The first and last poses are kept
exactly; jitter and corners are rounded off.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import HvpError
from ..common.geometry import invert_transform, make_transform, se3_log, so3_exp, so3_log

FORMAT_VERSION = 1
DEFAULT_SIGMA_STEPS = 1.0


class DatasetError(HvpError, ValueError):
    """A dataset file or folder cannot be used; the message names it and why."""


def _gaussian_kernel(sigma: float) -> np.ndarray:
    radius = max(1, int(np.ceil(3 * sigma)))
    x = np.arange(-radius, radius + 1)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def _smooth_pinned(x: np.ndarray, sigma: float) -> np.ndarray:
    """(T, D) -> (T, D): line between the ends + Gaussian-smoothed residual; ends kept."""
    t_len = len(x)
    if t_len < 3 or sigma <= 0:
        return x.copy()
    s = np.linspace(0.0, 1.0, t_len)[:, None]
    line = x[0] + s * (x[-1] - x[0])
    resid = x - line
    k = _gaussian_kernel(sigma)
    r = len(k) // 2
    padded = np.pad(resid, ((r, r), (0, 0)))  # zero padding: the residual is zero at both ends
    out = np.stack([np.convolve(padded[:, d], k, mode="valid") for d in range(x.shape[1])], axis=1)
    out = line + out
    out[0], out[-1] = x[0], x[-1]
    return out


def smooth_poses(poses: np.ndarray, sigma_steps: float = DEFAULT_SIGMA_STEPS) -> np.ndarray:
    """(T, 4, 4) camera poses -> smoothed (T, 4, 4); first and last pose unchanged."""
    poses = np.asarray(poses, dtype=float)
    if len(poses) < 3:
        return poses.copy()
    ref = poses[0]
    inv_ref = invert_transform(ref)
    rel = np.array([inv_ref @ p for p in poses])
    pos = _smooth_pinned(rel[:, :3, 3], sigma_steps)
    rot = _smooth_pinned(np.array([so3_log(r[:3, :3]) for r in rel]), sigma_steps)
    out = np.array([ref @ make_transform(so3_exp(w), p) for p, w in zip(pos, rot)])
    out[0], out[-1] = poses[0], poses[-1]
    return out


def actions_from_poses(poses: np.ndarray, dt: float) -> np.ndarray:
    """(T, 4, 4) -> (T, 6): the constant camera twist taking pose t to pose t+1 in dt; the last
    row is zero (nothing follows)."""
    out = np.zeros((len(poses), 6))
    for t in range(len(poses) - 1):
        out[t] = se3_log(invert_transform(poses[t]) @ poses[t + 1]) / dt
    return out


def jerk(poses: np.ndarray, dt: float) -> float:
    """Mean squared third difference of the camera positions (m/s^3)^2."""
    p = np.asarray(poses)[:, :3, 3]
    if len(p) < 4:
        return 0.0
    j = np.diff(p, n=3, axis=0) / dt ** 3
    return float(np.mean(np.sum(j ** 2, axis=1)))


def rgbd_to_uint16(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(..., H, W, 3) uint8 + (..., H, W) metres -> (..., H, W, 4) uint16 (depth in mm, 0 = none)."""
    d = np.nan_to_num(depth, nan=0.0, posinf=0.0, neginf=0.0)
    mm = np.clip(np.round(d * 1000.0), 0, 65535).astype(np.uint16)
    return np.concatenate([rgb.astype(np.uint16), mm[..., None]], axis=-1)


def uint16_to_rgbd(images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rgb = images[..., :3].astype(np.uint8)
    depth = images[..., 3].astype(np.float32) / 1000.0
    depth[images[..., 3] == 0] = np.nan
    return rgb, depth


def _resize_stack(rgb: np.ndarray, depth: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    import cv2
    if rgb.shape[1:3] == (height, width):
        return rgb, depth
    rgb_out = np.array([cv2.resize(im, (width, height), interpolation=cv2.INTER_AREA) for im in rgb])
    # Nearest for depth: averaging across an edge invents surfaces; NaN stays NaN.
    depth_out = np.array([cv2.resize(d, (width, height), interpolation=cv2.INTER_NEAREST) for d in depth])
    return rgb_out, depth_out


def write_episode(path: str | Path, episode, width: int | None = None, height: int | None = None,
                  sigma_steps: float = DEFAULT_SIGMA_STEPS, actions: np.ndarray | None = None) -> Path:
    """Write an :class:`~harvest_view_planning.episodes.episode.Episode` as one ACT-layout HDF5 file,
    resizing images to (width, height) when given.

    Args:
        actions: (T, 6) training labels to store instead of the twists recomputed from the
            smoothed trajectory (DART collection labels each step with the expert's clean
            command, as the trajectory itself carries the injected noise).
    """
    import h5py
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(episode.metadata)
    dt = 1.0 / float(meta.get("control_rate_hz", 10.0))
    rgb, depth = episode.rgb, episode.depth
    if len(rgb) != episode.length:
        raise DatasetError(f"{path.name}: episode has {episode.length} steps but {len(rgb)} images")
    if width and height:
        rgb, depth = _resize_stack(rgb, depth, width, height)
    meta["image_width"], meta["image_height"] = int(rgb.shape[2]), int(rgb.shape[1])
    if actions is None:
        action = actions_from_poses(smooth_poses(episode.camera_pose, sigma_steps), dt)
        meta["action_source"] = "smoothed_trajectory"
    else:
        action = np.asarray(actions, dtype=float)
        if action.shape != (episode.length, 6) or not np.all(np.isfinite(action)):
            raise DatasetError(f"{path.name}: actions must be ({episode.length}, 6) finite values, got {action.shape}")
        meta["action_source"] = "expert_commands"
    tmp = path.with_suffix(".tmp")
    with h5py.File(tmp, "w") as f:
        obs = f.create_group("observations")
        obs.create_dataset("images", data=rgbd_to_uint16(rgb, depth), compression="gzip", compression_opts=4,
                           chunks=(1,) + rgb.shape[1:3] + (4,))
        obs.create_dataset("delta_pose", data=episode.delta_pose.astype(np.float32))
        obs.create_dataset("camera_pose", data=episode.camera_pose.astype(np.float64))
        obs.create_dataset("joints", data=episode.joints.astype(np.float64))
        obs.create_dataset("visible_fraction", data=episode.visible_fraction.astype(np.float32))
        obs.create_dataset("ideal_view", data=episode.ideal_view.astype(bool))
        f.create_dataset("action", data=action.astype(np.float32))
        f.create_dataset("command", data=episode.command.astype(np.float32))
        f.create_dataset("time_s", data=episode.time_s.astype(np.float64))
        for k, v in meta.items():
            f.attrs[k] = v if isinstance(v, (int, float, str, bool, np.integer, np.floating)) else json.dumps(v)
        f.attrs["smoothing_sigma_steps"] = float(sigma_steps)
        f.attrs["format_version"] = FORMAT_VERSION
    tmp.replace(path)  # never leave a half-written episode behind
    return path


@dataclass
class EpisodeData:
    """One episode as loaded for training."""

    path: Path
    images: np.ndarray  # (T, H, W, 4) uint16
    delta_pose: np.ndarray  # (T, 6) float32
    action: np.ndarray  # (T, 6) float32
    metadata: dict
    ideal_view: np.ndarray | None = None  # (T,) bool ground truth (labels the done head)
    visible_fraction: np.ndarray | None = None  # (T,) ground truth
    camera_pose: np.ndarray | None = None  # (T, 4, 4) as recorded (labels the target head: episodes/targets.py)
    time_s: np.ndarray | None = None  # (T,)

    @property
    def length(self) -> int:
        return len(self.action)


_READ_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError, MemoryError)  # what h5py raises on a damaged file


def load_episode(path: str | Path) -> EpisodeData:
    """One episode file, checked: raises DatasetError naming the file and the fault if it is
    truncated, damaged (shapes, attributes or compressed data that do not read back) or holds
    non-finite Δp or actions."""
    import h5py
    path = Path(path)
    try:
        with h5py.File(path, "r") as f:
            meta = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()}
            if meta.get("format_version") != FORMAT_VERSION:
                raise DatasetError(f"{path}: format_version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
            images, dps, action = f["observations/images"], f["observations/delta_pose"], f["action"]
            t = action.shape[0] if action.ndim == 2 else -1
            size = (meta.get("image_height"), meta.get("image_width"))
            # shapes first: a damaged header can claim terabytes
            if (images.ndim != 4 or images.shape != (t,) + size + (4,) or dps.shape != (t, 6)
                    or action.shape != (t, 6)):
                raise DatasetError(f"{path}: inconsistent shapes images {images.shape}, delta_pose {dps.shape}, "
                                   f"action {action.shape} (image_width x image_height {size[1]}x{size[0]})")
            ideal = f["observations/ideal_view"][()].astype(bool) if "observations/ideal_view" in f else None
            vis = f["observations/visible_fraction"][()] if "observations/visible_fraction" in f else None
            poses = f["observations/camera_pose"][()] if "observations/camera_pose" in f else None
            times = f["time_s"][()] if "time_s" in f else None
            data = EpisodeData(path, images[()], dps[()], action[()], meta, ideal, vis, poses, times)
    except DatasetError:
        raise
    except _READ_ERRORS as err:
        raise DatasetError(f"{path}: not a complete episode file ({type(err).__name__}: {err})") from err
    for name, values in (("action", data.action), ("delta_pose", data.delta_pose)):
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise DatasetError(f"{path}: {name} has non-finite values (NaN or inf) at {len(rows)} of {len(values)} "
                               f"steps, first at step {rows[0]}")
    return data


def episode_files(folder: str | Path) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"dataset folder not found: {folder}")
    return sorted(folder.glob("episode_*.hdf5"))


def load_episodes(folder: str | Path, strict: bool = False) -> tuple[list[EpisodeData], list[DatasetError]]:
    """Every episode file of a folder that loads, and one DatasetError (naming the file and
    why) for each one that does not, as ``hvp dataset convert`` skips bad bags.

    Args:
        strict: refuse instead: raise one DatasetError naming every bad file.
    Raises:
        DatasetError: no such folder, no episode files, none usable, or (strict) any bad file.
    """
    files = episode_files(folder)
    if not files:
        raise DatasetError(f"no episode_*.hdf5 files in {folder}")
    episodes, bad = [], []
    for p in files:
        try:
            episodes.append(load_episode(p))
        except DatasetError as err:
            bad.append(err)
    if bad and (strict or not episodes):
        why = "refused (strict)" if episodes else "no usable episode"
        raise DatasetError(f"{folder}: {why}: {len(bad)} of {len(files)} episode files are bad: "
                           + "; ".join(str(e) for e in bad))
    return episodes, bad


def check_one_resolution(where: str, episodes: list[EpisodeData]) -> None:
    """Refuse episodes of different image sizes, naming a few files of each size."""
    sizes = {}
    for e in episodes:
        sizes.setdefault((int(e.metadata["image_width"]), int(e.metadata["image_height"])), []).append(e.path.name)
    if len(sizes) > 1:
        detail = "; ".join(f"{w}x{h}: {', '.join(names[:3])}{' ...' if len(names) > 3 else ''}"
                           for (w, h), names in sizes.items())
        raise DatasetError(f"{where} mixes image resolutions ({detail}); convert them to one size first")


def trainable(episode: EpisodeData) -> bool:
    """Whether training learns from ``episode``: a successful demonstration, or a DAgger
    episode (every step labelled by the expert, whatever the policy then did)."""
    return bool(episode.metadata.get("success")) or bool(episode.metadata.get("expert_labels_every_step"))


def load_dataset(folder: str | Path, include_failed: bool = False, strict: bool = True) -> list[EpisodeData]:
    """All episodes of a folder (successful ones only, by default, and DAgger episodes, whose
    every step is labelled by the expert whatever the policy then did). Refuses a folder whose
    episodes have different image sizes, naming them, and (``strict``, the default here) one
    with a bad file; ``strict=False`` skips bad files (:func:`load_episodes` says which)."""
    episodes, _ = load_episodes(folder, strict)
    check_one_resolution(str(folder), episodes)
    return [e for e in episodes if include_failed or trainable(e)]


def dataset_info(folder: str | Path) -> dict:
    episodes, bad = load_episodes(folder)
    ok = [e for e in episodes if e.metadata.get("success")]
    actions = np.concatenate([e.action for e in episodes]).astype(np.float64) if episodes else np.zeros((0, 6))
    steps = [e.length for e in episodes]
    sizes = sorted({f"{int(e.metadata['image_width'])}x{int(e.metadata['image_height'])}" for e in episodes})
    crops = sorted({str(e.metadata.get("crop")) for e in episodes})
    return {
        "folder": str(folder), "episodes": len(episodes), "successful": len(ok),
        "success_rate": len(ok) / len(episodes), "steps": int(sum(steps)),
        "steps_per_episode": {"min": int(min(steps)), "mean": float(np.mean(steps)), "max": int(max(steps))},
        "image_sizes": sizes, "crops": crops,
        "demonstrators": sorted({str(e.metadata.get("demonstrator")) for e in episodes}),
        "action_mean": actions.mean(axis=0).round(5).tolist(), "action_std": actions.std(axis=0).round(5).tolist(),
        "action_abs_max": np.abs(actions).max(axis=0).round(5).tolist(),
        "skipped": [str(e) for e in bad],
    }
