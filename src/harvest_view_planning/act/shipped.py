"""The checkpoint that ships with the package (models/act_pepper50.pt) and how it was made."""
from __future__ import annotations

from pathlib import Path

from .. import PACKAGE_ROOT
from ..errors import HvpError

SHIPPED = PACKAGE_ROOT / "models" / "act_pepper50.pt"
HOW_TO_TRAIN = ("./env.sh hvp collect --episodes 50 --seed 0 --crop pepper --out data/pepper50 && "
                "./env.sh hvp train --data data/pepper50 --out runs/pepper50 && cp runs/pepper50/policy.pt "
                "models/act_pepper50.pt")


#: What to tell someone whose checkpoint cannot be used.
GET_ONE = (f"leave the checkpoint empty to use the shipped {SHIPPED.relative_to(PACKAGE_ROOT)}, or train one "
           f"for your images: {HOW_TO_TRAIN}")


def shipped_checkpoint() -> Path:
    if not SHIPPED.is_file():
        raise HvpError(f"the shipped ACT checkpoint {SHIPPED} is missing; train one with: {HOW_TO_TRAIN} "
                       "(or pass a checkpoint explicitly)")
    return SHIPPED
