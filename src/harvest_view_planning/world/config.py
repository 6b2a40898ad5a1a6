"""Typed, validated configuration dataclasses and their YAML loading.

Each dataclass checks itself in ``__post_init__`` and raises :class:`ConfigError` naming the
bad value. ``load_config(cls, path_or_dict)`` builds one from YAML (unknown keys are refused).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .crops import CROP_NAMES
from .disturbance import DISTURBANCE_M, OFFSET_START_S
from ..errors import ConfigError

OCCLUSION_LEVELS = ("light", "medium", "heavy")

#: Scene seeds below this are the train split, seeds at or above it the test split.
TEST_SEED_OFFSET = 1_000_000
#: Seeds from here up to TEST_SEED_OFFSET form the validation split: a reserved block of the old
#: train range that no demonstration, recovery or DAgger episode uses (all tuning happens on it).
VAL_SEED_OFFSET = 900_000


def require(cond: bool, msg: str) -> None:
    """Raise ConfigError(msg) unless ``cond``: the validation step of every config dataclass."""
    if not cond:
        raise ConfigError(msg)


@dataclass
class CameraConfig:
    """A D435-like colour camera with aligned depth.

    Square pixels; the horizontal field of view follows from the aspect ratio: 54.9 deg at
    640x480 with the default 42 deg vertical (as a real D435 colour stream at 640x480), 69.4 deg
    at 848x480 (D435's 69 x 42 deg).
    """

    # Published image
    width: int = 640
    height: int = 480
    vfov_deg: float = 42.0
    # Policy input, rendered directly at this size (cheap)
    policy_width: int = 128
    policy_height: int = 96
    # Depth: render clipping planes and the sensor's valid range (outside -> NaN)
    near_m: float = 0.05
    far_m: float = 3.0
    min_depth_m: float = 0.1
    max_depth_m: float = 3.0
    # Optional noise, off by default
    depth_noise_std_m: float = 0.0  # at 1 m; grows with depth squared
    rgb_noise_std: float = 0.0  # in 0..255 units
    shadows: bool = True

    def __post_init__(self):
        for name in ("width", "height", "policy_width", "policy_height"):
            v = getattr(self, name)
            require(isinstance(v, int) and 8 <= v <= 4096, f"camera.{name} must be an integer in 8..4096, got {v!r}")
        require(1.0 < self.vfov_deg < 170.0, f"camera.vfov_deg must be in (1, 170), got {self.vfov_deg!r}")
        require(0 < self.near_m < self.far_m, f"camera near_m/far_m must satisfy 0 < near < far, got {self.near_m}, {self.far_m}")
        require(self.near_m <= self.min_depth_m < self.max_depth_m <= self.far_m,
               f"camera depth range must satisfy near <= min_depth < max_depth <= far, got "
               f"{self.min_depth_m}, {self.max_depth_m}")
        require(self.depth_noise_std_m >= 0 and self.rgb_noise_std >= 0, "camera noise must be >= 0")


@dataclass
class VisibilityConfig:
    """The definition of success: an ideal view of the target fruit."""

    min_visible_fraction: float = 0.95
    margin_frac: float = 0.02  # in_frame margin, as a fraction of the image size
    min_distance_m: float = 0.15
    max_distance_m: float = 0.60
    # Ground truth is computed from segmentation at this resolution (same aspect as the camera).
    width: int = 160
    height: int = 120

    def __post_init__(self):
        require(0.0 < self.min_visible_fraction <= 1.0,
               f"visibility.min_visible_fraction must be in (0, 1], got {self.min_visible_fraction!r}")
        require(0.0 <= self.margin_frac < 0.5, f"visibility.margin_frac must be in [0, 0.5), got {self.margin_frac!r}")
        require(0.0 <= self.min_distance_m < self.max_distance_m,
               f"visibility distance range must satisfy 0 <= min < max, got {self.min_distance_m}, {self.max_distance_m}")
        require(isinstance(self.width, int) and isinstance(self.height, int) and self.width >= 16 and self.height >= 16,
               f"visibility resolution must be integers >= 16, got {self.width}x{self.height}")


@dataclass
class LightingConfig:
    direction: tuple[float, float, float] = (0.4, -0.3, 1.0)  # towards the light, world frame
    colour: tuple[float, float, float] = (1.0, 1.0, 0.95)
    ambient: float = 0.55
    diffuse: float = 0.5
    specular: float = 0.1
    shadows: bool = True

    def __post_init__(self):
        self.direction = tuple(float(v) for v in self.direction)
        self.colour = tuple(float(v) for v in self.colour)
        require(len(self.direction) == 3 and math.hypot(*self.direction) > 1e-6,
               f"lighting.direction must be a non-zero 3-vector, got {self.direction!r}")
        require(len(self.colour) == 3 and all(0.0 <= c <= 1.0 for c in self.colour),
               f"lighting.colour must be 3 values in [0, 1], got {self.colour!r}")
        for name in ("ambient", "diffuse", "specular"):
            v = getattr(self, name)
            require(0.0 <= v <= 2.0, f"lighting.{name} must be in [0, 2], got {v!r}")


@dataclass
class SceneConfig:
    """What a scene seed is combined with. ``None`` means: drawn from the seed for this level."""

    crop: str = "pepper"
    occlusion: str = "medium"
    n_occluders: int | None = None  # leaves placed between the viewpoints and the target
    n_leaves: int | None = None  # all leaves, occluders included (10..40)
    n_neighbours: int | None = None  # neighbouring fruits around the target
    lighting: LightingConfig | None = None  # None: random lighting from the seed
    clutter: bool = False  # background clutter (crates, posts, a second plant row)
    # Plants that move during an episode (harvest_view_planning.world.disturbance): none, sway (leaves
    # oscillate), offset (the target drifts away from where the first frame shows it) or sway+offset
    disturbance: str = "none"
    sway_amplitude_m: float = DISTURBANCE_M
    target_offset_m: float = DISTURBANCE_M
    offset_start_s: float = OFFSET_START_S  # offset: when the target starts to drift (simulated s after the episode began)

    @classmethod
    def moving(cls, crop: str, occlusion: str, disturbance: str = "none", disturbance_m: float = DISTURBANCE_M,
               offset_start_s: float = OFFSET_START_S) -> "SceneConfig":
        """A scene whose plants move by one size: ``disturbance_m`` is both the target's drift and
        the leaves' amplitude (hvp evaluate/collect --disturbance-m, sim_node's disturbance_m)."""
        return cls(crop=crop, occlusion=occlusion, disturbance=disturbance, sway_amplitude_m=disturbance_m,
                   target_offset_m=disturbance_m, offset_start_s=offset_start_s)

    def __post_init__(self):
        from .disturbance import DISTURBANCES
        require(self.disturbance in DISTURBANCES,
                f"unknown disturbance {self.disturbance!r}; choose one of {', '.join(DISTURBANCES)}")
        require(isinstance(self.sway_amplitude_m, (int, float)) and 0 <= self.sway_amplitude_m <= 0.2,
                f"sway_amplitude_m must be in [0, 0.2] m, got {self.sway_amplitude_m!r}")
        require(isinstance(self.target_offset_m, (int, float)) and 0 <= self.target_offset_m <= 0.2,
                f"target_offset_m must be in [0, 0.2] m, got {self.target_offset_m!r}")
        require(isinstance(self.offset_start_s, (int, float)) and 0 <= self.offset_start_s <= 10,
                f"offset_start_s must be in [0, 10] s, got {self.offset_start_s!r}")
        if isinstance(self.lighting, dict):
            self.lighting = LightingConfig(**self.lighting)
        require(self.crop in CROP_NAMES, f"unknown crop {self.crop!r}; choose one of {', '.join(CROP_NAMES)}")
        require(self.occlusion in OCCLUSION_LEVELS,
               f"unknown occlusion level {self.occlusion!r}; choose one of {', '.join(OCCLUSION_LEVELS)}")
        if self.n_occluders is not None:
            require(isinstance(self.n_occluders, int) and 0 <= self.n_occluders <= 8,
                   f"n_occluders must be an integer in 0..8, got {self.n_occluders!r}")
        if self.n_leaves is not None:
            require(isinstance(self.n_leaves, int) and 10 <= self.n_leaves <= 40,
                   f"n_leaves must be an integer in 10..40, got {self.n_leaves!r}")
        if self.n_neighbours is not None:
            require(isinstance(self.n_neighbours, int) and 0 <= self.n_neighbours <= 8,
                   f"n_neighbours must be an integer in 0..8, got {self.n_neighbours!r}")


@dataclass
class ViewpointConfig:
    """Initial viewpoints: a spherical cap around the target, facing the robot."""

    density: int = 50  # candidate points on the cap (the paper: 50 for training)
    test_density: int = 72  # a different density for evaluation, as in the paper
    cap_half_angle_deg: float = 50.0
    cap_elevation_deg: float = 10.0  # cap axis tilted up from horizontal
    min_radius_m: float = 0.26
    max_radius_m: float = 0.36
    max_visible_fraction: float = 0.6  # an initial view must be occluded: visible_fraction below this
    max_solution_angle_deg: float = 60.0  # ... and an ideal view must exist within this angle of it

    def __post_init__(self):
        require(isinstance(self.density, int) and 1 <= self.density <= 2000,
               f"viewpoints.density must be an integer in 1..2000, got {self.density!r}")
        require(isinstance(self.test_density, int) and 1 <= self.test_density <= 2000,
               f"viewpoints.test_density must be an integer in 1..2000, got {self.test_density!r}")
        require(0.0 < self.cap_half_angle_deg <= 90.0, f"cap_half_angle_deg must be in (0, 90], got {self.cap_half_angle_deg!r}")
        require(0.05 < self.min_radius_m <= self.max_radius_m < 1.0,
               f"viewpoint radii must satisfy 0.05 < min <= max < 1, got {self.min_radius_m}, {self.max_radius_m}")
        require(0.0 < self.max_visible_fraction <= 1.0,
               f"max_visible_fraction must be in (0, 1], got {self.max_visible_fraction!r}")


@dataclass
class SimConfig:
    camera: CameraConfig = field(default_factory=CameraConfig)
    visibility: VisibilityConfig = field(default_factory=VisibilityConfig)
    viewpoints: ViewpointConfig = field(default_factory=ViewpointConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    physics_dt_s: float = 0.01
    # Home pose of the arm (ARM_JOINTS order): camera in front of the plant.
    home_joints: tuple[float, ...] = (-0.6328, -1.9176, 2.3161, -0.2988, 0.9403, -1.6297)

    def __post_init__(self):
        for name, cls in (("camera", CameraConfig), ("visibility", VisibilityConfig),
                          ("viewpoints", ViewpointConfig), ("scene", SceneConfig)):
            v = getattr(self, name)
            if isinstance(v, dict):
                setattr(self, name, from_dict(cls, v))
        require(0.0005 <= self.physics_dt_s <= 0.1, f"physics_dt_s must be in [0.0005, 0.1], got {self.physics_dt_s!r}")
        self.home_joints = tuple(float(v) for v in self.home_joints)
        require(len(self.home_joints) == 6, f"home_joints needs 6 values, got {len(self.home_joints)}")


T = TypeVar("T")


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build a config dataclass from a mapping, refusing unknown keys by name."""
    if not isinstance(data, dict):
        raise ConfigError(f"{cls.__name__} expects a mapping, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} key(s): {', '.join(unknown)}; known: {', '.join(sorted(names))}")
    try:
        return cls(**data)
    except TypeError as err:
        raise ConfigError(f"{cls.__name__}: {err}") from err


def fields_of(cls: type, data: dict[str, Any]) -> dict[str, Any]:
    """The entries of ``data`` whose keys are fields of the dataclass ``cls`` (a node's flat
    ~parameters hold the fields of more than one config)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: v for k, v in data.items() if k in names}


def load_config(cls: type[T], source: str | Path | dict | None, section: str | None = None) -> T:
    """Load ``cls`` from a YAML file (optionally one top-level ``section`` of it) or a dict."""
    if source is None:
        return cls()
    if isinstance(source, dict):
        data = source
    else:
        path = Path(source)
        if not path.is_file():
            raise ConfigError(f"config file not found: {path}")
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: not valid YAML: {err}") from err
    if section is not None:
        data = data.get(section, {}) if isinstance(data, dict) else data
    return from_dict(cls, data)
