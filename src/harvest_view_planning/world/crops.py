"""The nine crops: fruit shape, size and colour, and the look of their leaves."""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import SceneError


@dataclass(frozen=True)
class CropSpec:
    name: str
    radius_m: float  # largest fruit radius
    length_m: float  # fruit extent along its axis
    profile: str  # see meshes.fruit_mesh
    rgb: tuple[float, float, float]
    lobes: int = 0
    lobe_depth: float = 0.0
    bend_m: float = 0.0
    pedicel_m: float = 0.03  # stalk from branch to fruit
    leaf_length_m: float = 0.13
    leaf_aspect: float = 0.5  # width / length
    leaf_tip_power: float = 1.0
    leaf_rgb: tuple[float, float, float] = (0.18, 0.45, 0.14)
    colour_jitter: float = 0.06  # per-fruit random brightness change


CROPS: dict[str, CropSpec] = {c.name: c for c in (
    CropSpec("pepper", 0.038, 0.090, "blocky", (0.78, 0.09, 0.06), lobes=4, lobe_depth=0.07,
             pedicel_m=0.035, leaf_length_m=0.13, leaf_aspect=0.45, leaf_rgb=(0.16, 0.42, 0.12)),
    CropSpec("tomato", 0.034, 0.055, "oblate", (0.86, 0.14, 0.08), lobes=6, lobe_depth=0.04,
             pedicel_m=0.03, leaf_length_m=0.11, leaf_aspect=0.55, leaf_tip_power=1.2, leaf_rgb=(0.20, 0.46, 0.16)),
    CropSpec("apple", 0.040, 0.072, "dimpled", (0.70, 0.16, 0.10), pedicel_m=0.03,
             leaf_length_m=0.09, leaf_aspect=0.5, leaf_rgb=(0.20, 0.44, 0.13)),
    CropSpec("orange", 0.040, 0.078, "sphere", (0.96, 0.50, 0.05), pedicel_m=0.025,
             leaf_length_m=0.10, leaf_aspect=0.45, leaf_rgb=(0.10, 0.34, 0.10)),
    CropSpec("lemon", 0.030, 0.080, "pointed", (0.95, 0.86, 0.16), pedicel_m=0.025,
             leaf_length_m=0.10, leaf_aspect=0.42, leaf_rgb=(0.12, 0.36, 0.10)),
    CropSpec("banana", 0.019, 0.180, "elongated", (0.90, 0.84, 0.22), bend_m=0.025, pedicel_m=0.03,
             leaf_length_m=0.24, leaf_aspect=0.38, leaf_rgb=(0.22, 0.50, 0.18)),
    CropSpec("strawberry", 0.022, 0.042, "cone", (0.86, 0.06, 0.10), pedicel_m=0.04,
             leaf_length_m=0.08, leaf_aspect=0.7, leaf_rgb=(0.18, 0.46, 0.16)),
    CropSpec("peach", 0.037, 0.072, "dimpled", (0.96, 0.58, 0.38), lobes=1, lobe_depth=0.05, pedicel_m=0.02,
             leaf_length_m=0.13, leaf_aspect=0.25, leaf_tip_power=1.5, leaf_rgb=(0.22, 0.48, 0.14)),
    CropSpec("eggplant", 0.034, 0.150, "teardrop", (0.28, 0.08, 0.30), pedicel_m=0.035,
             leaf_length_m=0.15, leaf_aspect=0.55, leaf_rgb=(0.20, 0.40, 0.15)),
)}

CROP_NAMES = tuple(CROPS)


def get_crop(name: str) -> CropSpec:
    try:
        return CROPS[name]
    except KeyError:
        raise SceneError(f"unknown crop {name!r}; choose one of {', '.join(CROP_NAMES)}") from None
