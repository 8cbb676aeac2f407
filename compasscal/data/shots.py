"""Isolated static shots (issue 20): a cave-survey instrument's or a magcal fixture's recording, one averaged reading
per button press, without a gyro, and often with an uncalibrated accelerometer.

Such an accelerometer's |a| varies with attitude by its own zero-g offset and scale error (the tuning fixture
magcal_fixture_ab: 0.96-1.05 g over 24 still shots, 0.27 % about its own sphere), more than the quasi-static test's
tolerance around the recording's g (``preprocess.STATIC_ACCEL_TOLERANCE``): 8 of its 24 shots passed it. For shots
the test compares |a - c| with r instead, the sphere (centre c, radius r) fitted to the shots' own accelerometer,
as circuitpython-mag-cal fits the accelerometer before the magnetometer; the tolerance then measures what it is
meant to, acceleration other than gravity. Recordings with a gyro are never treated so. A log without a gyro is
told from shots by its rows only (``is_shots``: at least SHOT_PERIOD_S apart where time-stamped, gravity moving
SHOT_STEP_DEG or more from row to row), so a sparse continuous log passes for shots: a 1 Hz hand-held sphere
without a gyro does (reviewer2: its mask then follows the accelerometer's own sphere, no harm measured there); a
time-stamped log faster than one row per SHOT_PERIOD_S does not.
"""

from __future__ import annotations

import numpy as np

from ..core.arrays import median, row_norms
from ..core.limits import RESIDUAL_DOF_MIN
from ..core.units import STANDARD_GRAVITY_MPS2
from .recording import Recording
from .unit_factor import fitted_sphere

#: rows whose gravity direction moves by at least this (deg, median over consecutive rows) are separate attitudes,
#: not a continuous log: a log at >= 10 Hz turned at 2 rad/s (``preprocess.STATIC_GYRO_RAD_S``) moves <= 11.5 deg a
#: row (ckexplorer, tuning, logged without time stamps: 1.7 deg median); magcal_fixture_ab's shots (tuning) 48 deg
SHOT_STEP_DEG = 20.0
#: consecutive pairs of rows, evenly spread, whose step's median is taken (all of them in a recording of shots)
_STEP_SAMPLE = 4096
#: ... and, where rows are time-stamped, at least this far apart (s, median): a logger's rows are not shots
SHOT_PERIOD_S = 1.0
#: the fitted sphere is trusted only as an accelerometer calibration: |c| at most this share of standard gravity
#: (a MEMS zero-g offset; ab's is 0.052) and r within ``scale_tolerance`` of standard gravity
SHOT_ACCEL_OFFSET_MAX = 0.1
#: ... on at least this many shots: the sphere's 4 parameters and RESIDUAL_DOF_MIN more to see a moving shot by
SHOT_MIN_SAMPLES = 4 + RESIDUAL_DOF_MIN
#: ... refitted without the shots outside the tolerance, and with those back inside it, at most this many times
SHOT_REFITS = 10


def is_shots(rec: Recording, finite: np.ndarray) -> bool:
    """Whether the rows with a ``finite`` accelerometer reading are isolated shots (SHOT_STEP_DEG, SHOT_PERIOD_S):
    never with a gyro."""
    if rec.gyro_rad_s is not None or rec.accel_mps2 is None or int(finite.sum()) < SHOT_MIN_SAMPLES:
        return False
    if rec.t_s is not None:
        t = rec.t_s[finite]
        if not (np.isfinite(t).all() and median(np.diff(t)) >= SHOT_PERIOD_S):
            return False
    a = rec.accel_mps2[finite]
    first = np.arange(0, a.shape[0] - 1, max(1, (a.shape[0] - 1) // _STEP_SAMPLE))   # consecutive pairs, spread
    u, v = (a[i] / row_norms(a[i])[:, None] for i in (first, first + 1))
    step = np.degrees(np.arccos(np.clip(np.sum(u * v, axis=1), -1.0, 1.0)))
    return bool(median(step) >= SHOT_STEP_DEG)


def accel_sphere(accel: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of the sphere |a - c| = r least-squares fitted to accelerometer readings (N, 3), by its
    linear form 2 a.c + (r^2 - |c|^2) = |a|^2 (``unit_factor.fitted_sphere``, the one linear sphere fit)."""
    radius, _, centre = fitted_sphere(accel)
    return centre, radius


def shot_mask(rec: Recording, finite: np.ndarray, tolerance: float, scale_tolerance: float) -> np.ndarray | None:
    """Isolated shots' quasi-static mask: |a - c| within ``tolerance`` x r (``accel_sphere`` fitted to the shots,
    refitted on those inside until they stop changing); None where the rows are not shots (``is_shots``) or the
    sphere is no plausible accelerometer calibration (SHOT_ACCEL_OFFSET_MAX, ``scale_tolerance``)."""
    if rec.accel_mps2 is None or not is_shots(rec, finite):
        return None
    a = np.where(finite[:, None], rec.accel_mps2, 0.0)
    keep = finite
    for _ in range(SHOT_REFITS):
        centre, radius = accel_sphere(a[keep])
        mask = finite & (np.abs(row_norms(a - centre) - radius) <= tolerance * radius)
        if int(mask.sum()) < SHOT_MIN_SAMPLES:
            return None
        if np.array_equal(mask, keep):
            break
        keep = mask
    if not (float(np.linalg.norm(centre)) <= SHOT_ACCEL_OFFSET_MAX * STANDARD_GRAVITY_MPS2
            and abs(radius / STANDARD_GRAVITY_MPS2 - 1.0) <= scale_tolerance):
        return None
    return mask


__all__ = ["SHOT_STEP_DEG", "SHOT_PERIOD_S", "SHOT_ACCEL_OFFSET_MAX", "SHOT_MIN_SAMPLES", "SHOT_REFITS", "is_shots",
           "accel_sphere", "shot_mask"]
