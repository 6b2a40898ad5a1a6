"""Pinhole camera model shared by the renderer, camera_info and the visibility check.

Pixel coordinates follow ROS (the centre of the top-left pixel is (0, 0)), so for a symmetric
OpenGL frustum the principal point is ((W-1)/2, (H-1)/2) and fx = fy = (H/2) / tan(vfov/2).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import CameraConfig
from ..common.geometry import invert_transform

# Optical frame (z forward, y down) -> OpenGL camera frame (z backward, y up).
_OPTICAL_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def k(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def p(self) -> np.ndarray:
        return np.hstack([self.k, np.zeros((3, 1))])

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(N, 3) points in the optical frame -> (N, 2) pixel coordinates."""
        z = points_cam[:, 2]
        return np.stack([self.fx * points_cam[:, 0] / z + self.cx, self.fy * points_cam[:, 1] / z + self.cy], axis=1)

    @property
    def hfov_deg(self) -> float:
        return float(np.degrees(2 * np.arctan(self.width / 2 / self.fx)))

    @property
    def vfov_deg(self) -> float:
        return float(np.degrees(2 * np.arctan(self.height / 2 / self.fy)))


def intrinsics(width: int, height: int, vfov_deg: float) -> Intrinsics:
    fy = (height / 2.0) / np.tan(np.radians(vfov_deg) / 2.0)
    return Intrinsics(width, height, float(fy), float(fy), (width - 1) / 2.0, (height - 1) / 2.0)


def view_matrix(t_world_cam: np.ndarray) -> list[float]:
    """PyBullet view matrix (column-major 16 floats) for an optical-frame camera pose."""
    view = invert_transform(t_world_cam @ _OPTICAL_TO_GL)
    return view.T.reshape(-1).tolist()


def projection_matrix(width: int, height: int, vfov_deg: float, near: float, far: float) -> list[float]:
    """OpenGL perspective matrix (column-major) matching :func:`intrinsics`."""
    f = 1.0 / np.tan(np.radians(vfov_deg) / 2.0)
    aspect = width / height
    m = np.array([
        [f / aspect, 0.0, 0.0, 0.0],
        [0.0, f, 0.0, 0.0],
        [0.0, 0.0, (far + near) / (near - far), 2.0 * far * near / (near - far)],
        [0.0, 0.0, -1.0, 0.0],
    ])
    return m.T.reshape(-1).tolist()


def zbuffer_to_depth(zbuf: np.ndarray, cfg: CameraConfig) -> np.ndarray:
    """OpenGL depth buffer in [0, 1] -> metric depth along the optical axis (float32, metres),
    NaN outside the sensor's valid range (no return), as REP 118 depth images."""
    near, far = cfg.near_m, cfg.far_m
    depth = (far * near / (far - (far - near) * zbuf)).astype(np.float32)
    depth[(depth < cfg.min_depth_m) | (depth > cfg.max_depth_m) | (zbuf >= 1.0)] = np.nan
    return depth


def camera_config_intrinsics(cfg: CameraConfig, policy: bool = False) -> Intrinsics:
    if policy:
        return intrinsics(cfg.policy_width, cfg.policy_height, cfg.vfov_deg)
    return intrinsics(cfg.width, cfg.height, cfg.vfov_deg)
