"""Procedural harvest scenes: a plant with stem, branches, leaves and fruits, one of which is the
target, plus ground, backdrop and optional clutter. ``generate_scene(seed, config)`` is pure:
the same seed and config give the same :class:`SceneSpec`, which ``world.HarvestWorld`` turns into
PyBullet bodies.

Frames: ``world`` as in the URDF; the arm's pedestal stands at the origin and the plant in front
of it along +x. Every scene's occluding leaves sit between the target and a spherical cap of
initial viewpoints that faces the robot (``SceneSpec.cap_axis``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import OCCLUSION_LEVELS, LightingConfig, SceneConfig, ViewpointConfig
from .crops import CROP_NAMES, CropSpec, get_crop
from ..common.geometry import axis_angle_to_matrix, make_transform, matrix_to_quat
from .meshes import Mesh, fruit_mesh, leaf_mesh, quad_mesh, tube_mesh

# Per occlusion level: (occluders lo, hi), occluder scale (lo, hi), neighbours (lo, hi), leaves (lo, hi)
LEVELS = {
    "light": dict(occluders=(1, 2), scale=(0.9, 1.1), neighbours=(0, 2), leaves=(10, 20)),
    "medium": dict(occluders=(2, 3), scale=(1.05, 1.3), neighbours=(1, 3), leaves=(18, 30)),
    "heavy": dict(occluders=(3, 5), scale=(1.2, 1.5), neighbours=(2, 4), leaves=(26, 40)),
}
PLANT_X_M = 0.78  # nominal pot position in front of the robot
STEM_TOP_M = 1.35


@dataclass
class BodySpec:
    """One rigid body of the scene. ``kind`` names its role: target, fruit, leaf, occluder,
    petiole, stem, branch, pedicel, pot, ground, backdrop, clutter."""

    kind: str
    shape: str  # mesh, cylinder, box, sphere
    position: np.ndarray  # (3,) world
    orientation: np.ndarray  # (4,) quaternion xyzw
    rgba: tuple[float, float, float, float]
    mesh: Mesh | None = None
    radius: float = 0.0
    length: float = 0.0
    half_extents: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def transform(self) -> np.ndarray:
        from ..common.geometry import quat_to_matrix
        return make_transform(quat_to_matrix(self.orientation), self.position)


@dataclass
class SceneSpec:
    seed: int
    config: SceneConfig
    crop: CropSpec
    bodies: list[BodySpec]
    target_index: int
    lighting: LightingConfig
    cap_axis: np.ndarray  # (3,) unit, from the target towards the viewpoint cap
    counts: dict[str, int] = field(default_factory=dict)
    attempt: int = 0

    @property
    def target(self) -> BodySpec:
        return self.bodies[self.target_index]

    @property
    def target_position(self) -> np.ndarray:
        return self.target.position

    def target_vertices_world(self) -> np.ndarray:
        """(N, 3) the target mesh's vertices in world, for exact in-frame checks."""
        t = self.target.transform()
        v = self.target.mesh.vertices
        return v @ t[:3, :3].T + t[:3, 3]

    def summary(self) -> dict:
        return {"seed": self.seed, "crop": self.crop.name, "occlusion": self.config.occlusion,
                "target_position": [round(float(x), 4) for x in self.target_position], **self.counts}


def _rot_z_to(direction: np.ndarray) -> np.ndarray:
    """Rotation taking +z to ``direction``."""
    d = direction / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s = np.linalg.norm(axis)
    if s < 1e-9:
        return np.eye(3) if d[2] > 0 else axis_angle_to_matrix(np.array([1.0, 0, 0]), np.pi)
    return axis_angle_to_matrix(axis / s, float(np.arctan2(s, d[2])))


def _cylinder(kind: str, a: np.ndarray, b: np.ndarray, radius: float, rgba) -> BodySpec:
    """A thin tube from ``a`` to ``b`` (a low-poly mesh: cheap to rasterise)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.linalg.norm(d))
    return BodySpec(kind, "mesh", (a + b) / 2, matrix_to_quat(_rot_z_to(d)), tuple(rgba),
                    mesh=tube_mesh(length, radius, sides=6 if radius > 0.004 else 4), radius=radius, length=length)


def _jitter_rgb(rng, rgb, amount: float) -> tuple[float, float, float, float]:
    f = 1.0 + rng.uniform(-amount, amount)
    c = np.clip(np.asarray(rgb) * f + rng.uniform(-amount / 3, amount / 3, 3), 0.0, 1.0)
    return (float(c[0]), float(c[1]), float(c[2]), 1.0)


def _random_lighting(rng) -> LightingConfig:
    az = rng.uniform(0, 2 * np.pi)
    el = rng.uniform(np.radians(30), np.radians(80))
    warm = rng.uniform(-0.08, 0.08)
    return LightingConfig(
        direction=(float(np.cos(el) * np.cos(az)), float(np.cos(el) * np.sin(az)), float(np.sin(el))),
        colour=(float(np.clip(1.0 + warm, 0, 1)), 1.0, float(np.clip(1.0 - warm, 0, 1))),
        ambient=float(rng.uniform(0.5, 0.7)), diffuse=float(rng.uniform(0.35, 0.6)),
        specular=float(rng.uniform(0.02, 0.2)), shadows=bool(rng.random() < 0.7),
    )


def cap_axis_for(target: np.ndarray, elevation_deg: float) -> np.ndarray:
    """Unit vector from the target towards the robot's side, tilted up by ``elevation_deg``."""
    horiz = -np.array([target[0], target[1], 0.0])
    horiz /= np.linalg.norm(horiz)
    el = np.radians(elevation_deg)
    return np.array([horiz[0] * np.cos(el), horiz[1] * np.cos(el), np.sin(el)])


def _leaf_body(kind: str, rng, crop: CropSpec, base: np.ndarray, midrib: np.ndarray, normal_hint: np.ndarray,
               scale: float) -> BodySpec:
    """A leaf whose blade starts at ``base`` along ``midrib`` with its face towards ``normal_hint``."""
    length = crop.leaf_length_m * scale * rng.uniform(0.85, 1.15)
    width = length * crop.leaf_aspect * rng.uniform(0.9, 1.1)
    mesh = leaf_mesh(length, width, arch_m=length * rng.uniform(0.05, 0.2), cup_m=width * rng.uniform(0.05, 0.2),
                     tip_power=crop.leaf_tip_power, twist_rad=rng.uniform(-0.3, 0.3))
    x = midrib / np.linalg.norm(midrib)
    z = normal_hint - x * (normal_hint @ x)
    if np.linalg.norm(z) < 1e-6:
        z = np.cross(x, [0.0, 1.0, 0.0])
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    r = np.column_stack([x, y, z])
    return BodySpec(kind, "mesh", np.asarray(base, float), matrix_to_quat(r), _jitter_rgb(rng, crop.leaf_rgb, 0.12),
                    mesh=mesh)


def generate_scene(seed: int, config: SceneConfig | None = None,
                   viewpoints: ViewpointConfig | None = None, attempt: int = 0) -> SceneSpec:
    """Build the scene for ``seed`` (any non-negative integer) and ``config``.

    ``attempt`` > 0 re-draws the scene from another stream of the same seed; the world uses it
    (deterministically) when a drawn scene fails validation (see ``world_scene.build_scene``).
    """
    config = config or SceneConfig()
    viewpoints = viewpoints or ViewpointConfig()
    crop = get_crop(config.crop)
    level = LEVELS[config.occlusion]
    # One stream per (seed, crop, level) so that scenes of different crops are independent.
    rng = np.random.default_rng([int(seed), CROP_NAMES.index(crop.name), OCCLUSION_LEVELS.index(config.occlusion),
                                 int(attempt)])

    n_occ = config.n_occluders if config.n_occluders is not None else int(rng.integers(level["occluders"][0], level["occluders"][1] + 1))
    n_leaves = config.n_leaves if config.n_leaves is not None else int(rng.integers(level["leaves"][0], level["leaves"][1] + 1))
    n_leaves = max(n_leaves, n_occ)
    n_nb = config.n_neighbours if config.n_neighbours is not None else int(rng.integers(level["neighbours"][0], level["neighbours"][1] + 1))
    lighting = config.lighting or _random_lighting(rng)

    bodies: list[BodySpec] = []
    stem_rgb = (0.30, 0.42, 0.16, 1.0)
    # Ground, backdrop (a greenhouse wall) and the pot.
    # Single-sided quads: a box would rasterise several screen-sized faces.
    bodies.append(BodySpec("ground", "mesh", np.array([1.0, 0.0, 0.0]), np.array([0, 0, 0, 1.0]),
                           (0.36, 0.28, 0.20, 1.0), mesh=quad_mesh(3.0, 3.0, tiles=2)))
    bodies.append(BodySpec("backdrop", "mesh", np.array([2.8, 0.0, 2.0]),
                           matrix_to_quat(_rot_z_to(np.array([-1.0, 0.0, 0.0]))),
                           (0.78, 0.82, 0.80, 1.0), mesh=quad_mesh(2.0, 4.0, tiles=2)))
    pot = np.array([PLANT_X_M + rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.0])
    bodies.append(BodySpec("pot", "cylinder", pot + [0, 0, 0.14], np.array([0, 0, 0, 1.0]), (0.62, 0.32, 0.18, 1.0),
                           radius=0.14, length=0.28))

    # Stem: three slightly bent segments.
    lean = rng.uniform(-0.04, 0.04, 2)
    stem_pts = [pot + [0, 0, 0.28]]
    for k in (1, 2, 3):
        z = 0.28 + (STEM_TOP_M - 0.28) * k / 3
        stem_pts.append(pot + [lean[0] * k / 3 + rng.uniform(-0.01, 0.01), lean[1] * k / 3 + rng.uniform(-0.01, 0.01), z])
    for a, b in zip(stem_pts[:-1], stem_pts[1:]):
        bodies.append(_cylinder("stem", a, b, 0.011, stem_rgb))

    def stem_at(z: float) -> np.ndarray:
        zs = np.array([p[2] for p in stem_pts])
        return np.array([np.interp(z, zs, [p[0] for p in stem_pts]), np.interp(z, zs, [p[1] for p in stem_pts]), z])

    # Target fruit, hanging in front of the stem (towards the robot).
    z_t = rng.uniform(0.88, 1.02)
    s_t = stem_at(z_t)
    target = s_t + np.array([-rng.uniform(0.08, 0.11), rng.uniform(-0.06, 0.06), 0.0])
    cap_axis = cap_axis_for(target, viewpoints.cap_elevation_deg)
    r_h = crop.radius_m + crop.bend_m  # horizontal extent of the fruit

    def fruit_body(kind: str, centre: np.ndarray) -> tuple[BodySpec, np.ndarray]:
        mesh = fruit_mesh(crop.radius_m * rng.uniform(0.92, 1.08), crop.length_m * rng.uniform(0.92, 1.08),
                          crop.profile, crop.lobes, crop.lobe_depth, crop.bend_m)
        tilt_axis = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0.0])
        r = axis_angle_to_matrix(tilt_axis, rng.uniform(0, np.radians(15))) @ \
            axis_angle_to_matrix(np.array([0.0, 0, 1]), rng.uniform(0, 2 * np.pi))
        body = BodySpec(kind, "mesh", centre, matrix_to_quat(r), _jitter_rgb(rng, crop.rgb, crop.colour_jitter), mesh=mesh)
        top = centre + r @ np.array([0.0, 0.0, mesh.vertices[:, 2].max()])
        return body, top

    def hang(kind: str, centre: np.ndarray) -> None:
        body, top = fruit_body(kind, centre)
        bodies.append(body)
        knot = top + np.array([0.0, 0.0, crop.pedicel_m])
        bodies.append(_cylinder("pedicel", top, knot, 0.003, (0.35, 0.45, 0.15, 1.0)))
        bodies.append(_cylinder("branch", stem_at(knot[2] + 0.03), knot, 0.005, stem_rgb))

    target_index = len(bodies)
    hang("target", target)

    # The side of the cap that leaves and neighbouring fruits crowd; the other side stays open.
    leaf_side = rng.uniform(0, 2 * np.pi)
    spread_az = np.radians({"light": 60, "medium": 80, "heavy": 100}[config.occlusion])

    # Neighbouring fruits: beside, above or below the target, never overlapping it.
    placed = [target]
    for _ in range(n_nb):
        for _attempt in range(20):
            ang = leaf_side + rng.uniform(-spread_az - 0.4, spread_az + 0.4)
            dist = rng.uniform(2.3, 3.6) * max(crop.radius_m, 0.5 * crop.length_m * 0.6)
            side = np.cross(cap_axis, [0.0, 0.0, 1.0])
            side = axis_angle_to_matrix(cap_axis, ang) @ (side / np.linalg.norm(side))
            off = dist * side * np.array([1.0, 1.0, 0.6]) + cap_axis * rng.uniform(-0.03, 0.02)
            c = target + off
            if all(np.linalg.norm(c - p) > 2.2 * max(crop.radius_m, 0.5 * crop.length_m) for p in placed):
                placed.append(c)
                hang("fruit", c)
                break

    # Occluding leaves between the target and the cap's centre, on the crowded side, so that the
    # opposite side of the cap keeps a way to see the fruit whole.
    perp0 = np.cross(cap_axis, [0.0, 0.0, 1.0])
    perp0 /= np.linalg.norm(perp0)
    for k in range(n_occ):
        off_axis = np.radians(rng.uniform(0, 10) if k == 0 else rng.uniform(8, 28))
        az = leaf_side + (0.0 if k == 0 else rng.uniform(-spread_az, spread_az))
        perp = axis_angle_to_matrix(cap_axis, az) @ perp0
        d = axis_angle_to_matrix(np.cross(cap_axis, perp), off_axis) @ cap_axis  # leans towards perp
        dist = r_h + rng.uniform(0.03, 0.06)
        centre = target + dist * d
        scale = rng.uniform(*level["scale"])
        # Midrib roughly downward/sideways in the leaf plane; the leaf hangs from a petiole.
        in_plane = np.cross(d, np.cross([0.0, 0.0, -1.0], d))
        in_plane = axis_angle_to_matrix(d, rng.uniform(-1.0, 1.0)) @ (in_plane / np.linalg.norm(in_plane))
        normal = axis_angle_to_matrix(np.cross(d, in_plane), rng.uniform(-0.35, 0.35)) @ d
        length_est = crop.leaf_length_m * scale
        base = centre - 0.5 * length_est * in_plane
        leaf = _leaf_body("occluder", rng, crop, base, in_plane, normal, scale)
        bodies.append(leaf)
        bodies.append(_cylinder("petiole", stem_at(base[2] + 0.05), base, 0.0025, stem_rgb))

    # Other leaves along branches, kept off the space between the target and the cap.
    n_branches = int(rng.integers(5, 9))
    branch_tips = []
    for _ in range(n_branches):
        z = rng.uniform(0.45, STEM_TOP_M - 0.05)
        az = rng.uniform(0, 2 * np.pi)
        length = rng.uniform(0.12, 0.28)
        slope = rng.uniform(np.radians(10), np.radians(40))
        start = stem_at(z)
        direction = np.array([np.cos(az) * np.cos(slope), np.sin(az) * np.cos(slope), np.sin(slope)])
        tip = start + length * direction
        bodies.append(_cylinder("branch", start, tip, 0.006, stem_rgb))
        branch_tips.append((start, tip, direction))
    n_placed, tries = 0, 0
    while n_placed < n_leaves - n_occ and tries < 400:
        tries += 1
        start, tip, direction = branch_tips[int(rng.integers(len(branch_tips)))]
        base = start + rng.uniform(0.3, 1.0) * (tip - start)
        az = rng.uniform(-0.9, 0.9)
        midrib = axis_angle_to_matrix(np.array([0.0, 0, 1]), az) @ direction
        midrib[2] -= rng.uniform(0.1, 0.5)
        midrib /= np.linalg.norm(midrib)
        centre = base + 0.5 * crop.leaf_length_m * midrib
        rel = centre - target
        if np.linalg.norm(rel) < 0.20 and rel @ cap_axis > -0.02:
            continue  # would be an unplanned occluder; the occlusion level sets those
        if np.linalg.norm(rel) < r_h + 0.06:
            continue
        normal = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), 1.0])
        bodies.append(_leaf_body("leaf", rng, crop, base, midrib, normal, rng.uniform(0.8, 1.2)))
        n_placed += 1

    if config.clutter:
        for _ in range(int(rng.integers(4, 8))):
            he = tuple(float(v) for v in rng.uniform([0.1, 0.1, 0.1], [0.3, 0.4, 0.35]))
            pos = np.array([rng.uniform(1.5, 2.6), rng.uniform(-1.5, 1.5), he[2]])
            bodies.append(BodySpec("clutter", "box", pos, matrix_to_quat(axis_angle_to_matrix(np.array([0, 0, 1.0]), rng.uniform(0, np.pi))),
                                   _jitter_rgb(rng, rng.uniform(0.2, 0.8, 3), 0.1), half_extents=he))
        for _ in range(int(rng.integers(2, 5))):
            x, y = rng.uniform(1.6, 2.6), rng.uniform(-1.5, 1.5)
            bodies.append(_cylinder("clutter", [x, y, 0.0], [x, y, rng.uniform(1.2, 2.2)], 0.03, (0.55, 0.55, 0.58, 1.0)))

    counts = {"occluders": n_occ, "leaves": n_occ + n_placed, "neighbours": len(placed) - 1, "bodies": len(bodies)}
    return SceneSpec(seed=int(seed), config=config, crop=crop, bodies=bodies, target_index=target_index,
                     lighting=lighting, cap_axis=cap_axis, counts=counts, attempt=int(attempt))
