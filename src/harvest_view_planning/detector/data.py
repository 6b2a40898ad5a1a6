"""The detector's training data: simulator images labelled automatically from the segmentation.

Scene i of a data set is train-split scene ``seed + i`` (never a test scene), crop
``CROP_NAMES[i % 9]`` and occlusion ``OCCLUSION_LEVELS[(i // 9) % 3]``, so every crop meets
every occlusion level. From each scene ``views`` camera poses are drawn around the target (the
viewpoint cap widened by 15 degrees, 0.20-0.45 m away, aimed near the target with some roll),
so the images hold heavily occluded, partly occluded and clear views of the target and of its
neighbouring fruits. Images are rendered at twice the detector's input size and area-averaged
down to it, as a 640x480 camera image is when the detector runs on it.

Labels: every fruit (target and neighbours) with at least ``MIN_BOX_PIXELS`` visible pixels gets
the tight box of its visible pixels and a quality = its visible pixels / the pixels it covers
with every leaf, stem and other non-fruit body removed (the visible fraction of the project's
success definition, per fruit), times the share of its projected box inside the image (a fruit
cut by the image border is not seen whole either). The detector learns that quality as its confidence
(GFL-style soft targets), so the score falls as a fruit is hidden: that choice, not an accident
of training, is why a half-hidden fruit scores about one half.

The same (seed, scenes, views, size) always gives the same data.
"""
from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..world.config import OCCLUSION_LEVELS, CameraConfig, SceneConfig, TEST_SEED_OFFSET
from ..world.crops import CROP_NAMES
from ..common.geometry import axis_angle_to_matrix, look_at
from ..world.scene import generate_scene
from ..world.viewpoints import cap_directions, split_of
from .boxes import MIN_BOX_PIXELS, DetectorError, boxes_from_segmentation, projected_box

FRUIT_KINDS = ("target", "fruit")


@dataclass
class DataSpec:
    scenes: int = 540
    seed: int = 0  # first train scene
    views: int = 6  # camera poses per scene
    width: int = 160  # detector input size
    height: int = 120
    render_scale: int = 2  # render this many times larger, then area-average down

    def __post_init__(self):
        if self.scenes < 1 or self.views < 1:
            raise DetectorError(f"scenes and views must be >= 1, got {self.scenes} and {self.views}")
        if self.seed < 0 or self.seed + self.scenes > TEST_SEED_OFFSET:
            raise DetectorError(f"detector data uses train scenes only: seed {self.seed} + {self.scenes} scenes "
                                f"must stay below {TEST_SEED_OFFSET}")
        if self.width < 32 or self.height < 32 or self.render_scale < 1:
            raise DetectorError(f"bad image size {self.width}x{self.height} (x{self.render_scale})")

    def scene_plan(self, i: int) -> tuple[int, SceneConfig]:
        seed = self.seed + i
        assert split_of(seed) == "train"
        return seed, SceneConfig(crop=CROP_NAMES[i % len(CROP_NAMES)],
                                 occlusion=OCCLUSION_LEVELS[(i // len(CROP_NAMES)) % len(OCCLUSION_LEVELS)])


@dataclass
class DetectorData:
    """N images with their labels. Box k of image n is ``boxes[offsets[n] + k]``."""

    images: np.ndarray  # (N, H, W, 3) uint8
    boxes: np.ndarray  # (B, 4) float32, input pixels
    quality: np.ndarray  # (B,) float32 in [0, 1]: visible fraction of that fruit
    is_target: np.ndarray  # (B,) bool
    offsets: np.ndarray  # (N + 1,) int64
    scene_seed: np.ndarray  # (N,) int64
    crop: np.ndarray  # (N,) str
    occlusion: np.ndarray  # (N,) str
    target_quality: np.ndarray  # (N,) float32, 0 when the target is not labelled in that image

    def __len__(self) -> int:
        return len(self.images)

    def labels(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.offsets[n], self.offsets[n + 1]
        return self.boxes[a:b], self.quality[a:b]

    def subset(self, idx) -> "DetectorData":
        idx = np.asarray(idx, int)
        parts = [np.arange(self.offsets[n], self.offsets[n + 1]) for n in idx]
        sel = np.concatenate(parts) if parts else np.zeros(0, int)
        counts = np.array([len(p) for p in parts], np.int64)
        return DetectorData(self.images[idx], self.boxes[sel], self.quality[sel], self.is_target[sel],
                            np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), self.scene_seed[idx],
                            self.crop[idx], self.occlusion[idx], self.target_quality[idx])

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **{f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        return path

    @classmethod
    def load(cls, path: str | Path) -> "DetectorData":
        path = Path(path)
        if not path.is_file():
            raise DetectorError(f"no detector data at {path}; make it with: hvp detect data --out {path}")
        try:
            with np.load(path, allow_pickle=False) as z:
                return cls(**{f.name: z[f.name] for f in dataclasses.fields(cls)})
        except (KeyError, ValueError, OSError) as err:
            raise DetectorError(f"{path} is not detector data ({err})") from err

    def summary(self) -> dict:
        tq = self.target_quality
        return {"images": len(self), "boxes": int(len(self.boxes)), "size": [int(self.images.shape[2]), int(self.images.shape[1])],
                "scenes": int(len(np.unique(self.scene_seed))), "target_labelled": int(np.count_nonzero(tq > 0)),
                "target_quality_histogram": np.histogram(tq, bins=[0, 1e-6, 0.25, 0.5, 0.75, 0.95, 1.0001])[0].tolist()}


def _random_pose(rng: np.random.Generator, target: np.ndarray, cap_axis: np.ndarray, half_angle_deg: float) -> np.ndarray:
    # A uniform direction on the cap: one Fibonacci point of a fine lattice, picked at random.
    d = cap_directions(400, cap_axis, half_angle_deg)[int(rng.integers(400))]
    eye = target + rng.uniform(0.20, 0.45) * d
    pose = look_at(eye, target + rng.normal(0.0, 0.025, 3))
    roll = axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), rng.uniform(-0.45, 0.45))
    pose[:3, :3] = pose[:3, :3] @ roll
    return pose


def in_image_share(body, pose: np.ndarray, width: int, height: int, camera: CameraConfig) -> float:
    """Share of a body's projected box (all vertices) that lies inside the image."""
    t = body.transform()
    full = projected_box(body.mesh.vertices @ t[:3, :3].T + t[:3, 3], pose, width, height, camera.vfov_deg,
                         clip=False)
    if full is None:
        return 0.0
    clipped = np.clip(full, 0, [width, height, width, height])
    area = (full[2] - full[0]) * (full[3] - full[1])
    return float((clipped[2] - clipped[0]) * (clipped[3] - clipped[1]) / area) if area > 0 else 0.0


def render_labels(world, fruit_world, pose: np.ndarray, spec: DataSpec, camera: CameraConfig):
    """One labelled image from ``pose``: (rgb (H, W, 3), boxes (K, 4), quality (K,), is_target (K,))."""
    import cv2
    s = spec.render_scale
    w, h = spec.width * s, spec.height * s
    frame = world.render(pose, w, h, segmentation=True)
    alone = fruit_world.render(pose, w, h, segmentation=True)
    rgb = cv2.resize(frame.rgb, (spec.width, spec.height), interpolation=cv2.INTER_AREA) if s > 1 else frame.rgb
    fruit_ids = [bid for bid, b in zip(world.body_ids, world.scene.bodies) if b.kind in FRUIT_KINDS]
    alone_ids = [bid for bid, b in zip(fruit_world.body_ids, fruit_world.scene.bodies)]
    fruits = [b for b in world.scene.bodies if b.kind in FRUIT_KINDS]
    seen = boxes_from_segmentation(frame.segmentation, fruit_ids, MIN_BOX_PIXELS * s * s)
    boxes, quality, is_target = [], [], []
    for bid, alone_id, body in zip(fruit_ids, alone_ids, fruits):
        if bid not in seen:
            continue
        box, n_visible = seen[bid]
        n_alone = int(np.count_nonzero(alone.segmentation == alone_id))
        boxes.append(box / s)
        quality.append(min(1.0, n_visible / max(n_alone, 1)) * in_image_share(body, pose, w, h, camera))
        is_target.append(bid == world.target_id)
    return (rgb, np.array(boxes, np.float32).reshape(-1, 4), np.array(quality, np.float32),
            np.array(is_target, bool))


def generate_data(spec: DataSpec, progress: bool = True) -> DetectorData:
    """Render and label ``spec.scenes * spec.views`` images (see the module docstring)."""
    from tqdm import tqdm

    from ..world.config import SimConfig, ViewpointConfig
    from ..world.world import HarvestWorld
    sim_config = SimConfig()
    vp_config: ViewpointConfig = sim_config.viewpoints
    world = HarvestWorld(sim_config.camera, sim_config.visibility, load_robot=False)
    fruit_world = HarvestWorld(sim_config.camera, sim_config.visibility, load_robot=False)
    images, boxes, quality, is_target, counts = [], [], [], [], []
    seeds, crops, occlusions, target_q = [], [], [], []
    try:
        for i in tqdm(range(spec.scenes), desc="detector data", unit="scene", file=sys.stderr, disable=not progress):
            seed, cfg = spec.scene_plan(i)
            scene = generate_scene(seed, cfg, vp_config)
            world.build(scene)
            fruits = [b for b in scene.bodies if b.kind in FRUIT_KINDS]
            fruit_world.build(dataclasses.replace(scene, bodies=fruits,
                                                  target_index=[b.kind for b in fruits].index("target")))
            rng = np.random.default_rng([spec.seed, i, 7])
            for _ in range(spec.views):
                pose = _random_pose(rng, scene.target_position, scene.cap_axis, vp_config.cap_half_angle_deg + 15.0)
                rgb, b, q, t = render_labels(world, fruit_world, pose, spec, sim_config.camera)
                images.append(rgb)
                boxes.append(b)
                quality.append(q)
                is_target.append(t)
                counts.append(len(b))
                seeds.append(seed)
                crops.append(cfg.crop)
                occlusions.append(cfg.occlusion)
                target_q.append(float(q[t][0]) if t.any() else 0.0)
    finally:
        world.close()
        fruit_world.close()
    return DetectorData(
        images=np.array(images, np.uint8), boxes=np.concatenate(boxes).astype(np.float32).reshape(-1, 4),
        quality=np.concatenate(quality).astype(np.float32), is_target=np.concatenate(is_target).astype(bool),
        offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), scene_seed=np.array(seeds, np.int64),
        crop=np.array(crops), occlusion=np.array(occlusions), target_quality=np.array(target_q, np.float32))
