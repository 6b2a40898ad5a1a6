"""Temporal ensemble of overlapping action chunks, as written in the paper:

    â_t = Σ_{i=0}^{k-1} w_i · â_t^{(t-i)},   w_i = exp(−m·i) / Σ_j exp(−m·j)

where ``â_t^{(t-i)}`` is the action for step t predicted at step t−i (entry i of that chunk), so
i = 0 is this step's own prediction. At the start of an episode fewer than k predictions exist
and the weights are normalised over those available.

Two deliberate differences from the original ACT code: the index i counts back from the newest
prediction as in the formula (ACT's ``exp(-m * arange)`` weights the *oldest* one most), and an
all-zero prediction is kept -- "hold still" is a real action here, ACT drops zeros as unfilled.
"""
from __future__ import annotations

from collections import deque

import numpy as np


class TemporalEnsembler:
    """Online ensembler; one instance per episode stream (call :meth:`reset` between episodes)."""

    def __init__(self, chunk_size: int, decay: float, enabled: bool = True):
        if not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
            raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
        if not np.isfinite(decay) or decay < 0:
            raise ValueError(f"decay must be a finite number >= 0, got {decay!r}")
        self.chunk_size = int(chunk_size)
        self.decay = float(decay)
        self.enabled = bool(enabled)
        self.weights = np.exp(-self.decay * np.arange(self.chunk_size))  # (k,) unnormalised w_i
        self._chunks: deque[np.ndarray] = deque(maxlen=self.chunk_size)  # newest first

    def reset(self) -> None:
        self._chunks.clear()

    @property
    def n_predictions(self) -> int:
        """Predictions that went into the last action (1..k)."""
        return len(self._chunks)

    def update(self, chunk) -> np.ndarray:
        """Add the chunk predicted at this step and return the action to execute now.

        Args:
            chunk: (k, D) predicted actions for steps t .. t+k-1.
        Returns:
            (D,) float64 action for step t.
        """
        chunk = np.array(chunk, dtype=np.float64)  # a copy: the caller may reuse its buffer
        if chunk.ndim != 2 or chunk.shape[0] != self.chunk_size:
            raise ValueError(f"expected a chunk of shape ({self.chunk_size}, D), got {chunk.shape}")
        if not self.enabled:
            return chunk[0].copy()
        if self._chunks and self._chunks[0].shape != chunk.shape:
            raise ValueError(f"chunk shape changed within an episode: {self._chunks[0].shape} -> {chunk.shape}")
        self._chunks.appendleft(chunk)
        n = len(self._chunks)
        preds = np.stack([self._chunks[i][i] for i in range(n)])  # (n, D): â_t^{(t-i)}
        w = self.weights[:n]  # (n,)
        return (w[:, None] * preds).sum(axis=0) / w.sum()  # (D,)
