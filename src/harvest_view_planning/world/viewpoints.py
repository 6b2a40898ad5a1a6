"""Initial viewpoints and scene splits.

Initial camera poses lie on a spherical cap around the target that faces the robot (a Fibonacci
lattice of ``density`` points, radii drawn from the scene seed), each aimed at the target, kept
when the arm can reach it (IK from the home pose) and when the target is occluded from it
(visible_fraction below ``max_visible_fraction``), so every episode starts with a real occlusion.
The paper used 50 viewpoints at one density for training and another density for testing.

Scene seeds below ``VAL_SEED_OFFSET`` (900 000) form the train split, seeds from there up to
``TEST_SEED_OFFSET`` (1 000 000) the validation split (tuning, ablations, checkpoint selection),
seeds from ``TEST_SEED_OFFSET`` on the test split (the reported figures); the three never overlap.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import TEST_SEED_OFFSET, VAL_SEED_OFFSET, ViewpointConfig
from ..errors import SceneError
from ..common.geometry import axis_angle_to_matrix, look_at
from ..arm.kinematics import Kinematics
from .world import HarvestWorld

SPLITS = ("train", "val", "test")
_SPLIT_OFFSET = {"train": 0, "val": VAL_SEED_OFFSET, "test": TEST_SEED_OFFSET}
_SPLIT_SIZE = {"train": VAL_SEED_OFFSET, "val": TEST_SEED_OFFSET - VAL_SEED_OFFSET, "test": TEST_SEED_OFFSET}
GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def split_of(seed: int) -> str:
    if seed < 0:
        raise SceneError(f"scene seeds are non-negative integers, got {seed}")
    if seed < VAL_SEED_OFFSET:
        return "train"
    return "val" if seed < TEST_SEED_OFFSET else "test"


def scene_seed(split: str, index: int) -> int:
    """The ``index``-th scene seed of ``split`` (train: 0..899 999, val: 900 000..999 999,
    test: from 1 000 000)."""
    if split not in SPLITS:
        raise SceneError(f"unknown split {split!r}; choose {', '.join(SPLITS)}")
    size = _SPLIT_SIZE[split]
    if not 0 <= index < size:
        raise SceneError(f"{split} scene index must be in 0..{size - 1}, got {index}"
                         + (" (seeds from 900000 are the reserved validation split)" if split == "train" else ""))
    return _SPLIT_OFFSET[split] + index


@dataclass
class Viewpoint:
    index: int  # index among this scene's occluded, reachable viewpoints
    cap_index: int  # index on the cap lattice
    pose_world: np.ndarray  # (4, 4) world -> camera optical frame
    joints: np.ndarray  # (6,) IK solution
    visible_fraction: float
    radius_m: float

    def to_dict(self) -> dict:
        from ..common.geometry import transform_to_pose
        p, q = transform_to_pose(self.pose_world)
        return {"index": self.index, "cap_index": self.cap_index, "position": p.tolist(), "orientation_xyzw": q.tolist(),
                "joints": self.joints.tolist(), "visible_fraction": self.visible_fraction, "radius_m": self.radius_m}


def cap_directions(n: int, axis: np.ndarray, half_angle_deg: float) -> np.ndarray:
    """(n, 3) unit vectors spread evenly (Fibonacci lattice) on a cap around ``axis``."""
    i = np.arange(n) + 0.5
    cos_max = np.cos(np.radians(half_angle_deg))
    cos_t = 1.0 - (1.0 - cos_max) * i / n
    sin_t = np.sqrt(1.0 - cos_t ** 2)
    phi = i * GOLDEN_ANGLE
    local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
    # Rotate local +z onto the axis.
    z = np.array([0.0, 0.0, 1.0])
    a = axis / np.linalg.norm(axis)
    c = np.cross(z, a)
    s = np.linalg.norm(c)
    r = np.eye(3) if s < 1e-9 else axis_angle_to_matrix(c / s, float(np.arctan2(s, a @ z)))
    return local @ r.T


def generate_viewpoints(world: HarvestWorld, kin: Kinematics, home_joints, config: ViewpointConfig | None = None,
                        density: int | None = None, occluded_only: bool = True,
                        ideal_directions: np.ndarray | None = None) -> list[Viewpoint]:
    """The scene's initial viewpoints at ``density`` (default: config.density), in lattice order.

    With ``ideal_directions`` (from :func:`check_scene`), a viewpoint is kept only if an ideal
    probe view lies within ``max_solution_angle_deg`` of it: the fruit can be seen whole by a
    modest move, as in the paper's set-up.
    """
    config = config or ViewpointConfig()
    scene = world.scene
    if scene is None:
        raise SceneError("build a scene before generating viewpoints")
    density = density or config.density
    target = scene.target_position
    dirs = cap_directions(density, scene.cap_axis, config.cap_half_angle_deg)
    rng = np.random.default_rng([scene.seed, density, 17])
    radii = rng.uniform(config.min_radius_m, config.max_radius_m, density)
    t_base_world = world.robot.base_from_world()
    home = np.asarray(home_joints, dtype=float)
    out: list[Viewpoint] = []
    for k, (d, r) in enumerate(zip(dirs, radii)):
        pose = look_at(target + r * d, target)
        vis = world.visibility(pose)
        if occluded_only and vis.visible_fraction >= config.max_visible_fraction:
            continue
        if not vis.in_frame:
            continue
        if ideal_directions is not None and (len(ideal_directions) == 0 or np.max(ideal_directions @ d) <
                                             np.cos(np.radians(config.max_solution_angle_deg))):
            continue
        res = kin.ik(t_base_world @ pose, home)
        if not res.success:
            continue
        out.append(Viewpoint(len(out), k, pose, res.joints, vis.visible_fraction, float(r)))
    return out


@dataclass
class SceneCheck:
    """How a drawn scene fared on the probe lattice."""

    attempt: int
    occluded: int  # reachable probe views with visible_fraction below the initial threshold
    ideal: int  # reachable probe views that are ideal
    probes: int
    ideal_directions: np.ndarray | None = None  # (ideal, 3) unit vectors target -> ideal probe

    @property
    def valid(self) -> bool:
        return self.occluded >= MIN_OCCLUDED_PROBES and self.ideal >= MIN_IDEAL_PROBES


MIN_OCCLUDED_PROBES = 4
MIN_IDEAL_PROBES = 3
PROBE_DENSITY = 40
MAX_SCENE_ATTEMPTS = 8


def check_scene(world: HarvestWorld, kin: Kinematics, home_joints, config: ViewpointConfig) -> SceneCheck:
    """Probe the built scene: a coarse lattice over a slightly wider cap at mid radius."""
    scene = world.scene
    target = scene.target_position
    dirs = cap_directions(PROBE_DENSITY, scene.cap_axis, config.cap_half_angle_deg + 5.0)
    radius = 0.5 * (config.min_radius_m + config.max_radius_m)
    t_base_world = world.robot.base_from_world()
    occluded = ideal = 0
    ideal_dirs = []
    for d in dirs:
        pose = look_at(target + radius * d, target)
        vis = world.visibility(pose)
        if vis.visible_fraction >= config.max_visible_fraction and not vis.ideal_view:
            continue
        if not kin.ik(t_base_world @ pose, home_joints).success:
            continue
        occluded += vis.visible_fraction < config.max_visible_fraction
        ideal += vis.ideal_view
        if vis.ideal_view:
            ideal_dirs.append(d)
    return SceneCheck(scene.attempt, occluded, ideal, PROBE_DENSITY, np.array(ideal_dirs).reshape(-1, 3))
