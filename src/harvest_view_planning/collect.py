"""``hvp collect``: scripted-expert demonstrations on the train split, written as the training
dataset (one HDF5 per episode) and, with ``--bags``, one rosbag per episode too.

Episode i uses train scene ``seed + i``, the crop given (or the nine in turn with ``all``),
the occlusion level given (or light/medium/heavy in turn with ``mixed``) and initial viewpoint
``i`` modulo the scene's count at the given density. Failed episodes are kept with
success = false; training skips them by default.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import OCCLUSION_LEVELS, SceneConfig
from .crops import CROP_NAMES
from .dataset import write_episode
from .errors import SceneError
from .viewpoints import scene_seed


@dataclass
class CollectSpec:
    episodes: int
    seed: int = 0
    crop: str = "pepper"  # or "all"
    occlusion: str = "mixed"  # or a level
    density: int | None = None
    out: Path = Path("out/demos")
    bags: bool = False
    hold_steps: int = 3
    max_steps: int = 50
    split: str = "train"

    def __post_init__(self):
        if self.episodes < 1:
            raise SceneError(f"--episodes must be >= 1, got {self.episodes}")
        if self.crop != "all" and self.crop not in CROP_NAMES:
            raise SceneError(f"unknown crop {self.crop!r}; choose all or one of {', '.join(CROP_NAMES)}")
        if self.occlusion != "mixed" and self.occlusion not in OCCLUSION_LEVELS:
            raise SceneError(f"unknown occlusion {self.occlusion!r}; choose mixed or one of {', '.join(OCCLUSION_LEVELS)}")
        self.out = Path(self.out)

    def episode_plan(self, i: int) -> tuple[int, SceneConfig, int]:
        crop = CROP_NAMES[i % len(CROP_NAMES)] if self.crop == "all" else self.crop
        occ = OCCLUSION_LEVELS[i % 3] if self.occlusion == "mixed" else self.occlusion
        return scene_seed(self.split, self.seed + i), SceneConfig(crop=crop, occlusion=occ), i


def collect(spec: CollectSpec, progress: bool = True) -> dict:
    """Run the expert in-process over ``spec.episodes`` episodes; returns the summary."""
    import sys

    from tqdm import tqdm

    from .episode import EpisodeRunner, RunnerConfig
    from .expert import ScriptedExpert
    from .motion import MotionExecutor
    from .sim import Simulator
    sim = Simulator()
    runner = EpisodeRunner(sim, MotionExecutor(sim.kinematics),
                           RunnerConfig(hold_steps=spec.hold_steps, max_steps=spec.max_steps))
    expert = ScriptedExpert()
    write_bag = None
    if spec.bags:
        from .ros.bags import write_episode_bag as write_bag
    t0 = time.perf_counter()
    rows = []
    bar = tqdm(range(spec.episodes), desc="collect", unit="ep", file=sys.stderr, disable=not progress)
    try:
        for i in bar:
            seed, scene_cfg, vp = spec.episode_plan(i)
            ep = runner.run(expert, seed, scene_cfg, vp, spec.density, demonstrator="expert", wrap_viewpoint=True)
            name = f"episode_{i:04d}"
            write_episode(spec.out / f"{name}.hdf5", ep)
            if write_bag is not None:
                write_bag(spec.out / "bags" / f"{name}.bag", ep, sim.config.camera.vfov_deg)
            m = ep.metadata
            rows.append(m)
            ok = sum(r["success"] for r in rows)
            bar.set_postfix(success=f"{ok}/{len(rows)}", steps=m["steps"])
    finally:
        sim.close()
    wall = time.perf_counter() - t0
    ok = [r for r in rows if r["success"]]
    return {
        "episodes": len(rows), "success_rate": len(ok) / len(rows), "successful": len(ok),
        "mean_steps": float(np.mean([r["steps"] for r in rows])),
        "mean_time_to_ideal_s": float(np.mean([r["time_to_ideal_s"] for r in ok])) if ok else float("nan"),
        "failed": [{"seed": r["seed"], "crop": r["crop"], "occlusion": r["occlusion"], "viewpoint": r["viewpoint"]}
                   for r in rows if not r["success"]],
        "out": str(spec.out), "bags": spec.bags, "wall_time_s": round(wall, 1),
    }
