"""Procedural triangle meshes for plants and fruits, as (vertices (N, 3), indices (M, 3),
normals (N, 3)) numpy arrays in a body's local frame. Pure numpy, deterministic."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Mesh:
    vertices: np.ndarray  # (N, 3) float, metres
    indices: np.ndarray  # (M, 3) int
    normals: np.ndarray  # (N, 3) float, unit

    def double_sided(self) -> "Mesh":
        """Both faces of a thin sheet: duplicated vertices with flipped normals and winding."""
        n = len(self.vertices)
        return Mesh(
            vertices=np.vstack([self.vertices, self.vertices]),
            indices=np.vstack([self.indices, self.indices[:, ::-1] + n]),
            normals=np.vstack([self.normals, -self.normals]),
        )


def _grid_indices(nu: int, nv: int, wrap_v: bool) -> np.ndarray:
    """Triangles of a (nu x nv) vertex grid; their normal is (d/dv) x (d/du) of the grid."""
    tris = []
    cols = nv if wrap_v else nv - 1
    for i in range(nu - 1):
        for j in range(cols):
            a = i * nv + j
            b = i * nv + (j + 1) % nv
            c = (i + 1) * nv + j
            d = (i + 1) * nv + (j + 1) % nv
            tris.append((a, b, d))
            tris.append((a, d, c))
    return np.array(tris, dtype=np.int64)


def _vertex_normals(vertices: np.ndarray, indices: np.ndarray) -> np.ndarray:
    tri = vertices[indices]  # (M, 3, 3)
    face = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # (M, 3), area-weighted
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, indices[:, k], face)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.maximum(norm, 1e-12)


def fruit_mesh(radius_m: float, length_m: float, profile: str, lobes: int = 0, lobe_depth: float = 0.0,
               bend_m: float = 0.0, n_around: int = 20, n_along: int = 14) -> Mesh:
    """A closed fruit-like surface of revolution along +z (stalk end at +z).

    Args:
        radius_m: largest radius.
        length_m: extent along z.
        profile: shape of r(t) for t in [0, 1] bottom -> top: "sphere", "oblate", "blocky"
            (pepper), "pointed" (lemon), "cone" (strawberry), "teardrop" (eggplant),
            "elongated" (banana), "dimpled" (apple, peach).
        lobes, lobe_depth: radial ripples r *= 1 + depth * cos(lobes * phi) (pepper, tomato).
        bend_m: sideways bend of the centreline along +x at mid length (banana).
    """
    # Polar parameterisation (theta from the bottom pole to the top) so that round fruit are
    # round: z = -cos(theta) L / 2, r = R sin(theta) shaped per profile. Spindle-like fruit
    # (lemon, banana) use a linear z instead, which gives pointed ends.
    t = np.linspace(0.0, 1.0, n_along)
    theta = np.pi * t
    s = np.sin(theta)
    z = -np.cos(theta) * 0.5 * length_m
    if profile in ("sphere", "oblate", "dimpled"):
        r = s
    elif profile == "blocky":  # pepper: square shoulders, tapering to the blossom end
        r = s ** 0.45 * (0.78 + 0.22 * t)
    elif profile == "pointed":  # lemon: spindle with nipples at both ends
        z = (t - 0.5) * length_m
        r = s ** 1.15
    elif profile == "cone":  # strawberry: wide under the calyx, pointed tip
        r = s ** 0.9 * (0.35 + 0.65 * t)
    elif profile == "teardrop":  # eggplant: bulbous bottom, narrow neck at the stalk
        r = s ** 0.8 * (1.0 - 0.5 * t ** 1.5)
    elif profile == "elongated":  # banana
        z = (t - 0.5) * length_m
        r = s ** 0.3
    else:
        raise ValueError(f"unknown fruit profile {profile!r}")
    r = np.maximum(r, 0.0)
    r[0] = 0.0
    r[-1] = 0.0
    if profile == "dimpled":
        # Pull the top pole down into a dimple where the stalk sits (apple, peach).
        z = z - 0.18 * length_m * np.exp(-(r / 0.45) ** 2) * (t > 0.5)
    phi = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    ripple = 1.0 + lobe_depth * np.cos(lobes * phi) if lobes else np.ones_like(phi)
    rr = radius_m * r[:, None] * ripple[None, :]  # (n_along, n_around)
    x = rr * np.cos(phi)[None, :]
    y = rr * np.sin(phi)[None, :]
    zz = np.repeat(z[:, None], n_around, axis=1)
    if bend_m:
        x = x + bend_m * (1.0 - (2.0 * t[:, None] - 1.0) ** 2)
    vertices = np.stack([x, y, zz], axis=-1).reshape(-1, 3)
    indices = _grid_indices(n_along, n_around, wrap_v=True)  # outward: e_phi x e_z = e_r
    return Mesh(vertices, indices, _vertex_normals(vertices, indices))


def leaf_mesh(length_m: float, width_m: float, arch_m: float = 0.0, cup_m: float = 0.0,
              tip_power: float = 1.0, twist_rad: float = 0.0, n_u: int = 9, n_v: int = 5) -> Mesh:
    """A thin curved leaf blade along +x from its base at the origin, normal roughly +z.

    Args:
        length_m, width_m: blade size.
        arch_m: droop of the midrib at the tip (negative z).
        cup_m: rise of the blade's edges (+z), a slightly cupped leaf.
        tip_power: > 1 narrows the tip (lanceolate), < 1 rounds it (ovate).
        twist_rad: twist of the blade about the midrib from base to tip.
    """
    u = np.linspace(0.0, 1.0, n_u)
    v = np.linspace(-1.0, 1.0, n_v)
    # Ovate outline: zero at base and tip, widest at ~40 % of the length.
    half_w = 0.5 * width_m * np.sin(np.pi * u ** 0.8) ** tip_power
    x = length_m * np.repeat(u[:, None], n_v, axis=1)
    y = half_w[:, None] * v[None, :]
    z = -arch_m * (u ** 2)[:, None] + cup_m * (v ** 2)[None, :] * np.sin(np.pi * u)[:, None]
    if twist_rad:
        ang = twist_rad * u[:, None]
        y, z = y * np.cos(ang) - z * np.sin(ang), y * np.sin(ang) + z * np.cos(ang)
    vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    indices = _grid_indices(n_u, n_v, wrap_v=False)
    return Mesh(vertices, indices, _vertex_normals(vertices, indices)).double_sided()


def tube_mesh(length_m: float, radius_m: float, sides: int = 6, segment_m: float = 0.025) -> Mesh:
    """An open low-poly tube along +z centred at the origin (stems, branches, petioles).

    Split into short rings: PyBullet's TinyRenderer scans each triangle's screen bounding box, so
    long thin diagonal triangles cost far more than many short ones.
    """
    n_along = max(2, int(np.ceil(length_m / segment_m)) + 1)
    z = np.linspace(-length_m / 2, length_m / 2, n_along)
    phi = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    x = np.repeat((radius_m * np.cos(phi))[None, :], n_along, axis=0)
    y = np.repeat((radius_m * np.sin(phi))[None, :], n_along, axis=0)
    zz = np.repeat(z[:, None], sides, axis=1)
    vertices = np.stack([x, y, zz], axis=-1).reshape(-1, 3)
    indices = _grid_indices(n_along, sides, wrap_v=True)
    normals = np.stack([np.cos(phi)[None, :].repeat(n_along, 0), np.sin(phi)[None, :].repeat(n_along, 0),
                        np.zeros((n_along, sides))], axis=-1).reshape(-1, 3)
    return Mesh(vertices, indices, normals)


def quad_mesh(half_u_m: float, half_v_m: float, tiles: int = 1) -> Mesh:
    """A flat single-sided rectangle in the xy plane facing +z, split into tiles x tiles cells."""
    u = np.linspace(-half_u_m, half_u_m, tiles + 1)
    v = np.linspace(-half_v_m, half_v_m, tiles + 1)
    x = np.repeat(u[:, None], tiles + 1, axis=1)
    y = np.repeat(v[None, :], tiles + 1, axis=0)
    vertices = np.stack([x, y, np.zeros_like(x)], axis=-1).reshape(-1, 3)
    indices = _grid_indices(tiles + 1, tiles + 1, wrap_v=False)[:, ::-1]  # face +z
    normals = np.tile([0.0, 0.0, 1.0], (len(vertices), 1))
    return Mesh(vertices, indices, normals)
