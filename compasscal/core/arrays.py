"""Per-row figures of (N, k) arrays, column by column: numpy's reductions along a short last axis are ~3-10x slower
than the same arithmetic on whole columns (issue 23: several of them on every sample of a 1e6-row recording)."""

from __future__ import annotations

import numpy as np


def row_norms(v: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(v, axis=1)`` of an (N, k) array, to the bit (the same sums in the same order), ~3x faster."""
    v = np.asarray(v, dtype=np.float64)
    total = v[:, 0] * v[:, 0]
    for j in range(1, v.shape[1]):
        total += v[:, j] * v[:, j]
    return np.sqrt(total, out=total)


def every_column(flags: np.ndarray) -> np.ndarray:
    """``flags.all(axis=1)`` of an (N, k) boolean array, ~10x faster."""
    out = np.array(flags[:, 0], dtype=bool)
    for j in range(1, flags.shape[1]):
        out &= flags[:, j]
    return out


__all__ = ["row_norms", "every_column"]
