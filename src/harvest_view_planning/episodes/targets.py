"""Where the target fruit was, in the camera's optical frame, at every recorded step of an episode:
the ground truth of ACT's auxiliary target head (``act.target_weight``; training only, it never
reaches a planner).

An episode file holds the scene it was played in (seed, crop, occlusion, ``scene_attempt``) and how
its plants moved (``disturbance``, ``target_offset_m``, ``offset_start_s``: see
:func:`~.episode.moving_metadata`), so the scene is generated again (no rendering, no physics) and
the target's centre at ``time_s`` is put into the frame of the recorded camera pose. A file without
a ``disturbance`` attribute was recorded before episodes carried it and may hold moving plants: its
labels are unknown (NaN: the head does not learn from them) until ``hvp dataset annotate`` says once
how the data set was collected.

The label is three numbers, scaled so that each is about [-1, 1] over what the camera sees:
``x / z / tan(hfov / 2)``, ``y / z / tan(vfov / 2)`` (the image position: -1 and 1 at the image's
edges, x right and y down as in the optical frame) and ``(z - 0.3 m) / 0.1 m`` (the distance
along the optical axis, 0 at the demonstrations' goal depth).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import HvpError
from ..common.geometry import invert_transform

LABEL_DEPTH_M = 0.3  # the label's distance is (z - LABEL_DEPTH_M) / LABEL_DEPTH_SCALE_M
LABEL_DEPTH_SCALE_M = 0.1
MOVING_KEYS = ("disturbance", "sway_amplitude_m", "target_offset_m", "offset_start_s")


class TargetLabelError(HvpError, ValueError):
    """An episode's scene cannot be generated again from its attributes; the message says why."""


def scene_config_of(meta: dict):
    """The SceneConfig an episode was played in, from its attributes."""
    from ..world.config import SceneConfig
    from ..world.disturbance import DISTURBANCE_M, OFFSET_START_S
    if "disturbance" not in meta:
        raise TargetLabelError("the episode does not say how its plants moved (recorded before episodes carried "
                               "it): hvp dataset annotate DIR --disturbance KIND says it for its data set")
    try:
        return SceneConfig(crop=str(meta["crop"]), occlusion=str(meta["occlusion"]),
                           disturbance=str(meta["disturbance"]),
                           sway_amplitude_m=float(meta.get("sway_amplitude_m", DISTURBANCE_M)),
                           target_offset_m=float(meta.get("target_offset_m", DISTURBANCE_M)),
                           offset_start_s=float(meta.get("offset_start_s", OFFSET_START_S)))
    except (KeyError, ValueError, TypeError) as err:
        raise TargetLabelError(f"the episode's scene is not in its attributes ({type(err).__name__}: {err})") from None


@lru_cache(maxsize=1)
def _t_base_world() -> np.ndarray:
    """world -> base_link (4x4), fixed by the arm's mount: computed once, not per episode."""
    from ..arm.robot import default_robot
    return default_robot().base_from_world()


def target_world_track(meta: dict, time_s: np.ndarray) -> np.ndarray:
    """(T, 3) the target's centre in base_link at each ``time_s`` (s since the episode began)."""
    from ..world.disturbance import UPDATE_PERIOD_S, Disturbance
    from ..world.scene import generate_scene
    try:
        seed, attempt = int(meta["seed"]), int(meta.get("scene_attempt", 0))
    except (KeyError, ValueError, TypeError) as err:
        raise TargetLabelError(f"the episode's scene seed is not in its attributes ({type(err).__name__}: {err})") from None
    config = scene_config_of(meta)
    try:
        scene = generate_scene(seed, config, attempt=attempt)
    except ValueError as err:
        raise TargetLabelError(f"scene {seed} cannot be generated again: {err}") from None
    moving = Disturbance(scene, config.disturbance, config.sway_amplitude_m, config.target_offset_m,
                         config.offset_start_s)
    rest = np.asarray(scene.target_position, float)
    # the world is moved on a UPDATE_PERIOD_S grid (Disturbance.apply): the same quantisation
    times = np.floor(np.asarray(time_s, float) / UPDATE_PERIOD_S + 1e-9) * UPDATE_PERIOD_S
    world = np.array([rest + moving.target_shift(t) for t in times]).reshape(-1, 3)
    t_bw = _t_base_world()
    return world @ t_bw[:3, :3].T + t_bw[:3, 3]


def target_labels(meta: dict, camera_pose: np.ndarray, time_s: np.ndarray, vfov_deg: float | None = None) -> np.ndarray:
    """(T, 3) float32 labels (module docstring) from an episode's attributes, its recorded camera
    poses (T, 4, 4: optical frame in base_link) and times (T,)."""
    from ..world.config import SimConfig
    cam = SimConfig().camera
    vfov = np.radians(vfov_deg if vfov_deg is not None else cam.vfov_deg)
    tan_v = np.tan(vfov / 2)
    aspect = float(meta.get("image_width", cam.policy_width)) / float(meta.get("image_height", cam.policy_height))
    tan_h = tan_v * aspect  # a square-pixel pinhole (camera.intrinsics: fx = fy)
    poses = np.asarray(camera_pose, float)
    world = target_world_track(meta, time_s)
    if len(poses) != len(world):
        raise TargetLabelError(f"{len(poses)} camera poses but {len(world)} times")
    cam_pts = np.array([(invert_transform(p) @ np.append(w, 1.0))[:3] for p, w in zip(poses, world)]).reshape(-1, 3)
    z = np.maximum(cam_pts[:, 2], 0.02)  # never behind the camera in a recorded episode; keep it finite
    out = np.stack([cam_pts[:, 0] / z / tan_h, cam_pts[:, 1] / z / tan_v,
                    (cam_pts[:, 2] - LABEL_DEPTH_M) / LABEL_DEPTH_SCALE_M], axis=1)
    return out.astype(np.float32)


def annotate_folder(folder: str | Path, disturbance: str, disturbance_m: float, offset_start_s) -> dict:
    """Write how the plants moved into the attributes of every episode file of ``folder`` that does
    not say (files recorded before ``moving_metadata`` existed), as :class:`~..world.sceneplan.ScenePlan`
    would have drawn it for each file's scene seed. A file that already says something else is
    refused by name and left as it is. Returns {"annotated", "unchanged", "refused": [why, ...]}."""
    import h5py
    from ..world.config import SceneConfig
    from ..world.disturbance import as_offset_start, drift_start
    from .dataset import episode_files
    from .episode import moving_metadata
    start = as_offset_start(offset_start_s)
    out = {"folder": str(folder), "annotated": 0, "unchanged": 0, "refused": []}
    files = episode_files(folder)
    if not files:
        raise TargetLabelError(f"{folder}: no episode_*.hdf5 files")
    for path in files:
        with h5py.File(path, "r+") as f:
            seed = int(f.attrs["seed"])
            want = moving_metadata(SceneConfig.moving(str(f.attrs["crop"]), str(f.attrs["occlusion"]), disturbance,
                                                      disturbance_m, drift_start(seed, start)))
            have = {k: f.attrs[k] for k in MOVING_KEYS if k in f.attrs}
            if have:
                same = set(have) <= set(want) and all(
                    (have[k] == want[k]) if isinstance(want[k], str) else np.isclose(float(have[k]), float(want[k]))
                    for k in have)
                if same:
                    out["unchanged"] += 1
                else:
                    out["refused"].append(f"{path.name}: already says {have}, not {want}")
                continue
            for k, v in want.items():
                f.attrs[k] = v
            out["annotated"] += 1
    return out
