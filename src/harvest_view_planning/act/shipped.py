"""The checkpoint that ships with the package (models/act_pepper.pt) and how it was made:
200 scripted-expert pepper demonstrations with DART noise on the expert's commands and goals 30 %
deeper inside the ideal region (hvp collect --noise 1.5 --goal-depth 0.3), 6000 steps of
config/experiments/act_closed_loop.yaml (done head, Δp dropout and noise, image augmentation),
the last step's weights, with the stop rule tuned on the val split (P(ideal) > 0.8 for 3 steps
while the policy's own twist is below 0.05). ``make model`` remakes it."""
from __future__ import annotations

from pathlib import Path

from .. import PACKAGE_ROOT
from ..errors import HvpError

SHIPPED = PACKAGE_ROOT / "models" / "act_pepper.pt"
HOW_TO_TRAIN = ("make model (about 45 minutes on 2 CPU cores; the steps are in the Makefile), or for a quick one: "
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
