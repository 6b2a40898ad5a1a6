"""Detections drawn onto images (for the confidence report and detector_node's debug image)."""
from __future__ import annotations

import cv2
import numpy as np

from .boxes import Detection

TARGET_RGB = (40, 230, 60)
OTHER_RGB = (255, 220, 0)
TRUTH_RGB = (255, 255, 255)


def draw_detections(rgb: np.ndarray, detections: list[Detection], target_index: int | None = None,
                    target_box: np.ndarray | None = None, scale: float = 1.0, top_margin: int = 0) -> np.ndarray:
    """Copy of ``rgb`` (resized by ``scale``) with every detection's box and score; the target's
    detection (``target_index``) thick and green, the others yellow, and the target's true full
    box (``target_box``, if given) as a thin white frame. Scores go above their box unless that
    is within ``top_margin`` pixels of the top (where a caption will go), then below it."""
    out = np.ascontiguousarray(rgb).copy()
    if scale != 1.0:
        out = cv2.resize(out, (round(out.shape[1] * scale), round(out.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    font = max(0.35, 0.45 * min(out.shape[:2]) / 240)
    if target_box is not None:
        b = np.round(np.asarray(target_box) * scale).astype(int)
        cv2.rectangle(out, (b[0], b[1]), (b[2] - 1, b[3] - 1), TRUTH_RGB, 1, cv2.LINE_AA)
    order = [i for i in range(len(detections)) if i != target_index] + ([target_index] if target_index is not None else [])
    for i in order:
        d = detections[i]
        is_target = i == target_index
        colour = TARGET_RGB if is_target else OTHER_RGB
        b = np.round(d.box * scale).astype(int)
        cv2.rectangle(out, (b[0], b[1]), (b[2] - 1, b[3] - 1), colour, 2 if is_target else 1, cv2.LINE_AA)
        text = f"{'target ' if is_target else ''}{d.score:.2f}"
        (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, font, 1)
        y = b[1] - 3 if b[1] - th - 4 >= top_margin else min(out.shape[0] - 2, b[3] + th + 3)
        cv2.rectangle(out, (b[0], y - th - 2), (b[0] + tw + 2, y + 2), (0, 0, 0), -1)
        cv2.putText(out, text, (b[0] + 1, y), cv2.FONT_HERSHEY_SIMPLEX, font, colour, 1, cv2.LINE_AA)
    return out
