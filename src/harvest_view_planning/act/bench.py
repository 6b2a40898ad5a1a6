"""Timing of one ACT planner step on one CPU thread: preprocessing + network + ensemble + stop
rule, on policy-size observations (the simulator renders them at that size). The goal is well
under the 100 ms control period: < 10 ms at p50 with the default config."""
from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .config import ACTConfig
from .policy import ACTPolicy, ActPlanner, load_checkpoint, save_checkpoint


@dataclass
class _Obs:
    rgb: np.ndarray
    depth: np.ndarray
    delta_pose: np.ndarray
    step: int = 0
    time_s: float = 0.0
    last_action_ok: bool = True


def _observations(config: ACTConfig, n: int, rng: np.random.Generator) -> list[_Obs]:
    h, w = config.image_height, config.image_width
    out = []
    for i in range(n):
        depth = rng.uniform(0.2, 1.5, (h, w)).astype(np.float32)
        depth[rng.random((h, w)) < 0.1] = np.nan  # no return
        out.append(_Obs(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), depth,
                        rng.normal(0.0, 0.005, 6), step=i, time_s=0.1 * i))
    return out


def benchmark_policy_step(checkpoint: str | Path | None = None, n: int = 200, seed: int = 0) -> dict:
    """Time ``ActPlanner.act`` ``n`` times with ``torch.set_num_threads(1)``.

    Args:
        checkpoint: a trained policy; ``None``: a randomly initialised default-config policy
            (same cost), saved to a temporary file to measure its size.
    Returns:
        ``policy_step_ms_p50``, ``policy_step_ms_p99``, ``policy_step_ms_mean``, ``parameters``,
        ``checkpoint_mb``, ``threads``, ``n``, ``image_size``.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            if checkpoint is None:
                torch.manual_seed(seed)
                path = save_checkpoint(Path(tmp) / "policy.pt", ACTPolicy(ACTConfig()))
            else:
                path = Path(checkpoint)
            policy = load_checkpoint(path)
            size_mb = path.stat().st_size / 1e6
        planner = ActPlanner(policy)
        cfg = planner.config
        observations = _observations(cfg, 50, np.random.default_rng(seed))  # one episode's worth
        planner.reset()
        for obs in observations[:10]:  # warm-up
            planner.act(obs)
        ms = np.empty(n)
        planner.reset()
        for i in range(n):
            obs = observations[i % len(observations)]
            if i % len(observations) == 0 or planner.done():
                planner.reset()  # a new episode, or the stop rule fired: time real steps only
            t0 = time.perf_counter()
            planner.act(obs)
            ms[i] = (time.perf_counter() - t0) * 1000.0
    finally:
        torch.set_num_threads(threads)
    return {
        "policy_step_ms_p50": round(float(np.percentile(ms, 50)), 3),
        "policy_step_ms_p99": round(float(np.percentile(ms, 99)), 3),
        "policy_step_ms_mean": round(float(ms.mean()), 3),
        "parameters": int(policy.n_parameters),
        "checkpoint_mb": round(size_mb, 3),
        "threads": 1,
        "n": int(n),
        "image_size": f"{cfg.image_width}x{cfg.image_height}",
        "checkpoint": None if checkpoint is None else str(checkpoint),
    }
