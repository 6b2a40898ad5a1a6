"""Which scenes a run visits: one plan shared by collection, evaluation, the demo and tune-stop.

Episode i of a plan uses scene ``scene_seed(split, seed + i)``, the crop given (or the nine in
turn with ``all``), the occlusion level given (or light, medium, heavy in turn with ``mixed``),
the disturbance given, and initial viewpoint ``i`` (wrapped modulo the scene's count). A drift's
start given as a range (lo, hi) is drawn per scene from its seed (disturbance.drift_start).
"""
from __future__ import annotations

from dataclasses import dataclass

from .config import OCCLUSION_LEVELS, SceneConfig
from .crops import CROP_NAMES
from .disturbance import DISTURBANCE_M, OFFSET_START_S, as_offset_start, drift_start
from ..errors import SceneError
from .viewpoints import scene_seed


@dataclass(frozen=True)
class ScenePlan:
    count: int
    seed: int = 0
    crop: str = "pepper"  # or "all"
    occlusion: str = "mixed"  # or a level
    split: str = "train"
    disturbance: str = "none"  # plants that move (disturbance.DISTURBANCES)
    disturbance_m: float = DISTURBANCE_M  # how far: the target's drift (offset) and the leaves' amplitude (sway)
    # offset: when the drift begins, or a range (lo, hi) each scene draws its start from
    offset_start_s: float | tuple[float, float] = OFFSET_START_S

    def __post_init__(self):
        if self.count < 1:
            raise SceneError(f"a scene plan needs at least one episode, got {self.count}")
        if self.crop != "all" and self.crop not in CROP_NAMES:
            raise SceneError(f"unknown crop {self.crop!r}; choose all or one of {', '.join(CROP_NAMES)}")
        if self.occlusion != "mixed" and self.occlusion not in OCCLUSION_LEVELS:
            raise SceneError(f"unknown occlusion {self.occlusion!r}; choose mixed or one of {', '.join(OCCLUSION_LEVELS)}")
        from .disturbance import DISTURBANCES
        if self.disturbance not in DISTURBANCES:
            raise SceneError(f"unknown disturbance {self.disturbance!r}; choose one of {', '.join(DISTURBANCES)}")
        if not (isinstance(self.disturbance_m, (int, float)) and 0 <= self.disturbance_m <= 0.2):
            raise SceneError(f"disturbance_m (--disturbance-m) must be in [0, 0.2] m, got {self.disturbance_m!r}")
        try:
            object.__setattr__(self, "offset_start_s", as_offset_start(self.offset_start_s))
        except ValueError as err:
            raise SceneError(f"offset_start_s (--offset-start-s) {err}") from None

    def episode(self, i: int) -> tuple[int, SceneConfig, int]:
        """(scene seed, scene config, initial viewpoint index) of episode ``i``."""
        n = len(CROP_NAMES)
        crop = CROP_NAMES[i % n] if self.crop == "all" else self.crop
        # mixed occlusion in turn; with every crop in turn, per round of the nine crops, so that
        # each crop meets every level (i % 3 alone gave crop k only level k % 3: 9 is a multiple of 3)
        turn = i // n if self.crop == "all" else i
        occ = OCCLUSION_LEVELS[turn % 3] if self.occlusion == "mixed" else self.occlusion
        seed = scene_seed(self.split, self.seed + i)
        return seed, SceneConfig.moving(crop, occ, self.disturbance, self.disturbance_m,
                                        drift_start(seed, self.offset_start_s)), i

    def seeds(self) -> list[int]:
        return [self.episode(i)[0] for i in range(self.count)]
