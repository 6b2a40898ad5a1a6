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

