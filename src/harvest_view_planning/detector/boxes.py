"""Boxes, detections and the matching of a detection to the target fruit (numpy only).

Box convention everywhere: ``(x_min, y_min, x_max, y_max)`` in pixels of the image it refers to,
(0, 0) the top-left corner of the image and (W, H) its bottom-right corner, so pixel (u, v)
spans [u, u+1) x [v, v+1) and a box from segmentation pixels columns c0..c1 is [c0, c1 + 1).
(ROS pixel coordinates put the centre of the top-left pixel at (0, 0): add 0.5 to convert.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..world.camera import intrinsics
from ..errors import HvpError
from ..common.geometry import invert_transform

#: Fruits with fewer visible pixels than this (at the detector's input size) are not labelled.
MIN_BOX_PIXELS = 20
#: A detection is the target's when its IoU with the target's full box reaches this (see match_target).
MATCH_IOU = 0.3


class DetectorError(HvpError):
    """The detector cannot be built, loaded or run on the given input."""


@dataclass
class Detection:
    class_name: str
    score: float  # confidence in [0, 1]
    box: np.ndarray  # (4,) x_min y_min x_max y_max, pixels of the image it was run on

    def to_dict(self) -> dict:
        return {"class_name": self.class_name, "score": round(float(self.score), 4),
                "box": [round(float(v), 2) for v in self.box]}


def boxes_from_segmentation(seg: np.ndarray, body_ids, min_pixels: int = MIN_BOX_PIXELS) -> dict[int, tuple[np.ndarray, int]]:
    """Tight boxes of the visible pixels of each body in ``body_ids``.

    Args:
        seg: (H, W) int body ids (PyBullet's segmentation mask; -1 background).
        body_ids: the bodies to box (e.g. every fruit's id).
        min_pixels: bodies with fewer visible pixels are left out.
    Returns:
        {body_id: (box (4,) float, visible pixel count)} for the bodies seen well enough.
    """
    out = {}
    for bid in body_ids:
        rows, cols = np.nonzero(seg == bid)
        if len(rows) < max(1, min_pixels):
            continue
        out[int(bid)] = (np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], float), int(len(rows)))
    return out


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boxes (0 when either is empty)."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4) x (M, 4) boxes -> (N, M) IoU."""
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[..., 0] * wh[..., 1]
    area_a = np.prod(np.clip(a[:, 2:] - a[:, :2], 0, None), axis=1)
    area_b = np.prod(np.clip(b[:, 2:] - b[:, :2], 0, None), axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float = 0.5) -> np.ndarray:
    """Indices of the boxes kept by greedy non-maximum suppression, best score first."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    keep = []
    while len(order):
        i = order[0]
        keep.append(int(i))
        if len(order) == 1:
            break
        ious = iou_matrix(boxes[i], boxes[order[1:]])[0]
        order = order[1:][ious < iou_threshold]
    return np.array(keep, int)


def projected_box(vertices_world: np.ndarray, t_world_cam: np.ndarray, width: int, height: int,
                  vfov_deg: float, near_m: float = 0.01, clip: bool = True) -> np.ndarray | None:
    """Box of a mesh's projection (every vertex, occluders ignored), clipped to the image
    unless ``clip`` is false.

    Returns None when the mesh is behind the camera or (clipped) wholly outside the image."""
    t_cam_world = invert_transform(t_world_cam)
    pts = vertices_world @ t_cam_world[:3, :3].T + t_cam_world[:3, 3]
    pts = pts[pts[:, 2] > near_m]
    if len(pts) == 0:
        return None
    uv = intrinsics(width, height, vfov_deg).project(pts) + 0.5  # ROS pixel centres -> box convention
    box = np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])
    if not clip:
        return box
    box = np.clip(box, 0, [width, height, width, height])
    if box[2] - box[0] < 1 or box[3] - box[1] < 1:
        return None
    return box


def match_target(detections: list[Detection], target_box: np.ndarray | None, other_boxes=(),
                 min_iou: float = MATCH_IOU) -> tuple[int | None, float]:
    """Which detection is the target fruit.

    The target's detection is the one with the highest IoU with the target's full (unoccluded,
    clipped to the image) box, provided that IoU is at least ``min_iou`` and at least its IoU
    with the visible box of every other fruit in ``other_boxes`` (so a neighbouring fruit in
    front of the target is not taken for it). Returns (index or None, that IoU).
    """
    if target_box is None or not detections:
        return None, 0.0
    others = np.asarray(list(other_boxes), float).reshape(-1, 4)
    best, best_iou = None, 0.0
    for i, det in enumerate(detections):
        v = iou(det.box, target_box)
        if v < min_iou or v <= best_iou:
            continue
        if len(others) and iou_matrix(det.box, others).max() > v:
            continue
        best, best_iou = i, v
    return best, best_iou


def target_confidence(detections: list[Detection], target_box, other_boxes=(), min_iou: float = MATCH_IOU) -> float:
    """Score of the target's detection (see :func:`match_target`), 0 when it is not detected."""
    i, _ = match_target(detections, target_box, other_boxes, min_iou)
    return 0.0 if i is None else float(detections[i].score)


# --------------------------------------------------------------------------- letterbox
@dataclass(frozen=True)
class Letterbox:
    """Resize keeping the aspect ratio, then pad right/bottom to the network's input size."""

    scale: float  # input pixels per image pixel
    width: int  # network input
    height: int

    @classmethod
    def fit(cls, image_width: int, image_height: int, width: int, height: int) -> "Letterbox":
        if image_width < 1 or image_height < 1:
            raise DetectorError(f"empty image ({image_width}x{image_height})")
        return cls(min(width / image_width, height / image_height), width, height)

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        import cv2
        h, w = rgb.shape[:2]
        nw, nh = max(1, round(w * self.scale)), max(1, round(h * self.scale))
        interp = cv2.INTER_AREA if self.scale < 1 else cv2.INTER_LINEAR
        out = np.zeros((self.height, self.width, 3), np.uint8)
        out[:nh, :nw] = cv2.resize(np.ascontiguousarray(rgb), (nw, nh), interpolation=interp) if (nw, nh) != (w, h) else rgb
        return out

    def to_image(self, boxes: np.ndarray) -> np.ndarray:
        """(N, 4) boxes in network-input pixels -> image pixels."""
        return np.asarray(boxes, float) / self.scale

    def to_input(self, boxes: np.ndarray) -> np.ndarray:
        return np.asarray(boxes, float) * self.scale
