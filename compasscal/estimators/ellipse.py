"""The horizontal ellipse of a recording, before and after calibration: which samples lie near the horizontal
plane, the 2-D ellipse fitted to their x-y components, and its shape (flattening and eccentricity, each under its
own name: the paper's "eccentricity" is the flattening).

The report (``compasscal.report.metrics``, which explains both definitions of the horizontal ellipse) shows these
figures; the fit is made here, in the estimation layer.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.errors import FitRefused

#: half-width of the equatorial band, as a fraction of the z semi-axis (sin 8.6 deg)
BAND_FRACTION = 0.15
#: samples the band (or the projection) needs for an ellipse fit
MIN_ELLIPSE_SAMPLES = 20
#: azimuth octants (of 8) the selected samples must reach for an ellipse fit
MIN_ELLIPSE_OCTANTS = 6


def flattening(a: float, b: float) -> float:
    """Flattening ``1 - b/a`` of an ellipse with semi-axes a, b (order does not matter): 0 for a circle.

    This is what the paper calls "eccentricity" (0.0626 -> 0.00958)."""
    a, b = abs(float(a)), abs(float(b))
    major, minor = max(a, b), min(a, b)
    if major == 0:
        return float("nan")
    return 1.0 - minor / major


def eccentricity(a: float, b: float) -> float:
    """Eccentricity ``sqrt(1 - b^2/a^2)`` of an ellipse with semi-axes a, b (order does not matter): 0 for a circle."""
    a, b = abs(float(a)), abs(float(b))
    major, minor = max(a, b), min(a, b)
    if major == 0:
        return float("nan")
    return math.sqrt(max(0.0, 1.0 - (minor / major) ** 2))


def ellipse_axes(form: np.ndarray, level: float = 1.0) -> tuple[float, float, float]:
    """Semi-axes and orientation of the ellipse ``u^T Q u = level`` (Q symmetric positive definite 2x2).

    Returns ``(a, b, angle_deg)``: major and minor semi-axis (a >= b) and the major axis' angle from +x, in
    [0, 180) degrees. Raises ValueError when Q is not positive definite (not an ellipse).
    """
    Q = np.asarray(form, dtype=np.float64).reshape(2, 2)
    Q = (Q + Q.T) / 2
    lam, vec = np.linalg.eigh(Q)
    if not (np.all(np.isfinite(lam)) and lam[0] > 0 and level > 0):
        raise ValueError("not an ellipse: the quadratic form is not positive definite")
    a = math.sqrt(level / lam[0])
    b = math.sqrt(level / lam[1])
    angle = math.degrees(math.atan2(vec[1, 0], vec[0, 0])) % 180.0
    return a, b, angle


def fit_ellipse(x: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Ellipse through points: the same fit the vehicle workflow uses (``compasscal.geometry.solvers.ellipse_fit_2d``:
    centre and scale first, algebraic start, geometric refinement of the normalised radial residual).

    Returns centre, a >= b, angle_deg (as ``ellipse_axes``), flattening, eccentricity and the number of points.
    """
    from ..geometry.solvers import ellipse_fit_2d

    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 6:
        raise ValueError(f"an ellipse fit needs at least 6 points, got {x.size}")
    try:
        centre, A, _, _ = ellipse_fit_2d(np.column_stack([x, y]))
    except FitRefused as err:  # points on a line: the report shows no ellipse, with the reason
        raise ValueError(f"ellipse fit failed: {err}") from None
    a, b, angle = ellipse_axes(A.T @ A)  # |A (p - c)| = 1  <=>  (p - c)^T A^T A (p - c) = 1
    return {"centre": np.asarray(centre, dtype=np.float64), "a": a, "b": b, "angle_deg": angle,
            "flattening": flattening(a, b), "eccentricity": eccentricity(a, b), "n_points": int(x.size)}


def _octants(x: np.ndarray, y: np.ndarray) -> int:
    az = np.arctan2(y, x)
    return int(np.unique(np.floor((az + np.pi) / (np.pi / 4)).clip(0, 7)).size) if az.size else 0


def horizontal_samples(raw: np.ndarray, calibrated: np.ndarray, offset: np.ndarray, matrix: np.ndarray,
                       field_strength: float) -> tuple[np.ndarray | None, np.ndarray | None, str]:
    """Masks of the samples used for the data ellipse fit, before (raw) and after (calibrated), and the method:
    the equatorial band (within +-BAND_FRACTION of the z semi-axis from the centre plane) when it holds enough
    samples all round, else the x-y projection of every sample (a level turn). Returns ``(None, None, reason)`` when neither definition has enough samples.
    """
    o = np.asarray(offset, dtype=np.float64)
    F = float(field_strength)
    W = np.asarray(matrix, dtype=np.float64)
    rz = F * math.sqrt(np.linalg.inv(W.T @ W)[2, 2])  # z semi-axis of the raw ellipsoid
    finite = np.isfinite(raw).all(axis=1) & np.isfinite(calibrated).all(axis=1)
    band_raw = finite & (np.abs(raw[:, 2] - o[2]) < BAND_FRACTION * rz)
    band_cal = finite & (np.abs(calibrated[:, 2]) < BAND_FRACTION * F)

    def enough(mask, pts, centre):
        return (int(mask.sum()) >= MIN_ELLIPSE_SAMPLES
                and _octants(pts[mask, 0] - centre[0], pts[mask, 1] - centre[1]) >= MIN_ELLIPSE_OCTANTS)

    if enough(band_raw, raw, o) and enough(band_cal, calibrated, (0.0, 0.0)):
        return band_raw, band_cal, (f"equatorial band: x-y of the samples within +-{BAND_FRACTION:g} of the z "
                                    "semi-axis from the ellipsoid's centre plane (raw: z = o_z; calibrated: z = 0)")
    if enough(finite, raw, o) and enough(finite, calibrated, (0.0, 0.0)):
        return finite, finite, "x-y projection of every sample (a level turn: the paper's horizontal plane)"
    return None, None, ("too few samples near the horizontal plane and the x-y projection does not go all round: "
                        "no horizontal ellipse from the data")
