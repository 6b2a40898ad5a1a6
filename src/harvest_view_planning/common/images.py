"""Pictures for people: colour-mapped depth, segmentation by role, labelled panels."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

KIND_COLOURS = {  # RGB
    "target": (230, 30, 30), "fruit": (255, 170, 40), "occluder": (40, 200, 60), "leaf": (20, 120, 40),
    "petiole": (120, 160, 60), "stem": (120, 90, 50), "branch": (150, 110, 60), "pedicel": (150, 110, 60),
    "pot": (170, 90, 60), "ground": (90, 70, 50), "backdrop": (200, 200, 210), "clutter": (100, 100, 160),
}


def resize_rgbd(rgb: np.ndarray, depth: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """An RGB-D pair at ``width`` x ``height``: colour area-averaged, depth nearest-neighbour (no
    invented surfaces at edges); unchanged when already that size."""
    if depth.shape[:2] == (height, width):
        return rgb, depth
    return (cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA),
            cv2.resize(depth, (width, height), interpolation=cv2.INTER_NEAREST))


def rgbd_problem(rgb: np.ndarray, depth: np.ndarray, min_width: int, min_height: int,
                 min_valid_depth_fraction: float) -> str | None:
    """Why an RGB-D frame cannot drive a planner, or None when it can.

    Args:
        rgb: (H, W, 3) uint8; depth: (H, W) metres, NaN, inf or <= 0 = no return.
        min_width, min_height: the smallest frame worth resizing to the planner's input (px).
        min_valid_depth_fraction: the least share of pixels with a depth return (0-1).
    """
    h, w = depth.shape[:2]
    if rgb.shape[:2] != (h, w):
        return (f"colour {rgb.shape[1]}x{rgb.shape[0]} and depth {w}x{h} differ: depth must be aligned to colour")
    if w < min_width or h < min_height:
        return f"a {w}x{h} frame is smaller than the {min_width}x{min_height} the planner needs"
    with np.errstate(invalid="ignore"):
        valid = float(np.mean(np.isfinite(depth) & (depth > 0)))
    if valid < min_valid_depth_fraction:
        return (f"only {100 * valid:.1f} % of the depth pixels have a return (NaN, inf or <= 0 elsewhere; "
                f"at least {100 * min_valid_depth_fraction:.0f} % needed)")
    spread = float(np.ptp(rgb)) if rgb.size else 0.0
    if spread < MIN_COLOUR_SPREAD:
        # A covered lens or a dead sensor: the learned done head has never seen such a frame and
        # may call it ideal (on a blank grey image the shipped one stops within 3 steps).
        return (f"the colour image is uniform (values span {spread:.0f} of 255): lens covered or camera fault")
    return None


#: a colour frame whose values span less than this (of 255) shows nothing
MIN_COLOUR_SPREAD = 8


def colourize_depth(depth: np.ndarray, max_m: float | None = None) -> np.ndarray:
    """(H, W) metres -> (H, W, 3) RGB with the turbo colour map; NaN (no return) black."""
    valid = np.isfinite(depth)
    hi = max_m or (float(np.nanpercentile(depth, 99)) if valid.any() else 1.0)
    lo = float(np.nanmin(depth)) if valid.any() else 0.0
    norm = np.zeros(depth.shape, np.uint8)
    norm[valid] = np.clip(255 * (depth[valid] - lo) / max(hi - lo, 1e-6), 0, 255).astype(np.uint8)
    bgr = cv2.applyColorMap(255 - norm, cv2.COLORMAP_TURBO)  # near = red, far = blue
    bgr[~valid] = 0
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def colourize_segmentation(seg: np.ndarray, id_to_kind: dict[int, str]) -> np.ndarray:
    out = np.zeros(seg.shape + (3,), np.uint8)
    for body_id, kind in id_to_kind.items():
        out[seg == body_id] = KIND_COLOURS.get(kind, (128, 128, 128))
    return out


def label(img: np.ndarray, text: str, scale: float = 0.5) -> np.ndarray:
    """Copy of an RGB image with ``text`` on a dark band at the top."""
    out = img.copy()
    h = int(22 * scale / 0.5)
    out[:h] = (out[:h] * 0.35).astype(np.uint8)
    cv2.putText(out, text, (5, int(h * 0.72)), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def hstack(images: list[np.ndarray], gap: int = 4) -> np.ndarray:
    h = max(i.shape[0] for i in images)
    parts = []
    for k, img in enumerate(images):
        if img.shape[0] != h:
            img = cv2.resize(img, (int(img.shape[1] * h / img.shape[0]), h), interpolation=cv2.INTER_NEAREST)
        parts.append(img)
        if k < len(images) - 1:
            parts.append(np.full((h, gap, 3), 255, np.uint8))
    return np.hstack(parts)


def vstack(images: list[np.ndarray], gap: int = 4) -> np.ndarray:
    w = max(i.shape[1] for i in images)
    parts = []
    for k, img in enumerate(images):
        if img.shape[1] != w:
            img = np.hstack([img, np.full((img.shape[0], w - img.shape[1], 3), 255, np.uint8)])
        parts.append(img)
        if k < len(images) - 1:
            parts.append(np.full((gap, w, 3), 255, np.uint8))
    return np.vstack(parts)


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path
