"""What every estimator returns, and the pieces they share.

An estimator is a module with ``NAME``, ``N_PARAMS``, ``NEEDS_ACCEL`` and
``fit(mag, *, accel=None, field_strength=None, weights=None) -> FitResult``: it takes raw magnetometer samples
(N, 3) in any unit (and, if it uses them, specific-force samples (N, 3)) and returns offset ``o`` and matrix ``W``
with ``|W (m - o)| ~ field_strength``. ``field_strength`` fixes the scale of W; when None the estimator picks the
fitted mean radius. Estimators never decide whether a fit is good enough: ``compasscal.pipeline`` does that from
the FitResult.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data.calibration import Frame
from ..data.quality_record import FloatArray


@dataclass
class FitResult:
    model: str
    offset: FloatArray
    matrix: FloatArray
    field_strength: float
    n_params: int
    n_samples: int
    #: SENSOR, or ACCELEROMETER (W includes the magnetometer-to-accelerometer rotation)
    frame: Frame = Frame.SENSOR
    #: 12x12 covariance of (offset, matrix row-major) in the data's units, or None when the estimator has none
    covariance: FloatArray | None = None
    converged: bool = True
    iterations: int = 0
    #: estimated dip angle (deg) of the field below the horizontal plane, for fits that use gravity
    dip_deg: float | None = None
    warnings: list[str] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    def calibrated(self, mag: np.ndarray) -> np.ndarray:
        return (np.asarray(mag, dtype=np.float64) - self.offset) @ self.matrix.T

    def radial_residual(self, mag: np.ndarray) -> np.ndarray:
        """|W (m - o)| - F per sample, in the data's units."""
        return np.linalg.norm(self.calibrated(mag), axis=1) - self.field_strength

    def noise_std(self, mag: np.ndarray | None = None, *, residual: np.ndarray | None = None) -> float:
        """Noise estimate from the radial residual (of ``mag``, or given), corrected for the degrees of freedom used
        by the fit."""
        if residual is None:
            if mag is None:
                raise ValueError("noise_std needs the samples or their residual")
            r = self.radial_residual(mag)
        else:
            r = np.asarray(residual, dtype=np.float64)
        dof = max(r.size - self.n_params, 1)
        return float(np.sqrt(np.sum(r * r) / dof))
