"""The detector that ships with the package (models/detector.pt) and how it was made."""
from __future__ import annotations

from pathlib import Path

from .. import PACKAGE_ROOT
from .boxes import DetectorError

SHIPPED = PACKAGE_ROOT / "models" / "detector.pt"
HOW_TO_TRAIN = ("./env.sh hvp detect data --scenes 900 --seed 0 --out data/detector900.npz && "
                "./env.sh hvp detect train --data data/detector900.npz --out runs/detector && "
                "cp runs/detector/detector.pt models/detector.pt")


def shipped_detector() -> Path:
    if not SHIPPED.is_file():
        raise DetectorError(f"the shipped detector {SHIPPED} is missing; train one with: {HOW_TO_TRAIN} "
                            "(or pass a model file explicitly)")
    return SHIPPED


def open_detector(model: str | Path | None = None, yolo: bool = False, yolo_imgsz: int = 320,
                  yolo_classes: tuple[str, ...] | None = None):
    """The detector to run: the package's own (``model``, or the shipped one), or with ``yolo``
    an Ultralytics YOLO weights file of the user's (the optional extra; see :mod:`.yolo`).
    Raises DetectorError saying how to get one."""
    if yolo:
        if not model:
            raise DetectorError("a YOLO detector needs its weights file (detector_node ~model, hvp detect "
                                "confidence --model); the shipped detector is not a YOLO")
        from .yolo import YoloDetector
        return YoloDetector(model, imgsz=yolo_imgsz, classes=yolo_classes)
    from .model import load_detector
    return load_detector(model or shipped_detector())
