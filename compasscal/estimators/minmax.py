"""The paper's rotation calibration, eq. (7): per axis offset = (max + min) / 2, scale = (max - min) / 2.

Biased by noise (extremes are noise peaks) and by partial coverage (an axis never pointed along the field has a
scale that is too small); kept because it is what the paper and many tools do, and as a transparent baseline.
"""

from __future__ import annotations

import numpy as np

from ..data.calibration import Model
from .base import FitResult

NAME = Model.MINMAX
N_PARAMS = 6
NEEDS_ACCEL = False


def extremes(mag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis (max, min) of finite samples."""
    mag = np.asarray(mag, dtype=np.float64)
    return np.nanmax(mag, axis=0), np.nanmin(mag, axis=0)


def offsets_and_scales(mag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (7): offset = (max + min) / 2 and scale = (max - min) / 2 per axis, in the data's units."""
    high, low = extremes(mag)
    return (high + low) / 2.0, (high - low) / 2.0


def fit(mag, *, accel=None, field_strength=None, weights=None, progress=None) -> FitResult:
    mag = np.asarray(mag, dtype=np.float64)
    offset, scale = offsets_and_scales(mag)
    warnings: list[str] = []
    if np.any(scale <= 0):
        warnings.append("an axis never changed: min/max cannot scale it")
        scale = np.where(scale > 0, scale, 1.0)
    # the calibrated field has radius F on every axis: W = F diag(1/scale); F defaults to the mean scale
    strength = float(np.mean(scale)) if field_strength is None else float(field_strength)
    matrix = np.diag(strength / scale)
    return FitResult(model=NAME, offset=offset, matrix=matrix, field_strength=strength, n_params=N_PARAMS,
                     n_samples=int(mag.shape[0]), warnings=warnings,
                     info={"max": extremes(mag)[0], "min": extremes(mag)[1], "scale": scale,
                           "condition_number": float(np.max(scale) / np.min(scale)),
                           "determinant": float(np.linalg.det(matrix))})
