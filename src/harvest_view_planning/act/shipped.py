"""The checkpoint that ships with the package (models/act_pepper_dagger.pt) and how it was made:
100 scripted-expert pepper demonstrations plus 96 recovery demonstrations (the expert taking
over from where the 50-demonstration policy had brought the camera), 6000 steps."""
from __future__ import annotations

from pathlib import Path

from .. import PACKAGE_ROOT
from ..errors import HvpError

SHIPPED = PACKAGE_ROOT / "models" / "act_pepper_dagger.pt"
HOW_TO_TRAIN = ("make model (about an hour on 2 CPU cores; the steps are in the Makefile), or for a quick one: "
                "./env.sh hvp collect --episodes 50 --seed 0 --crop pepper --out data/pepper50 && "
                "./env.sh hvp train --data data/pepper50 --out runs/pepper50")


#: What to tell someone whose checkpoint cannot be used.
GET_ONE = (f"leave the checkpoint empty to use the shipped {SHIPPED.relative_to(PACKAGE_ROOT)}, or train one "
           f"for your images: {HOW_TO_TRAIN}")


def shipped_checkpoint() -> Path:
    if not SHIPPED.is_file():
        raise HvpError(f"the shipped ACT checkpoint {SHIPPED} is missing; train one with: {HOW_TO_TRAIN} "
                       "(or pass a checkpoint explicitly)")
    return SHIPPED
