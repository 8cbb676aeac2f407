"""Is a recording a yaw-only turn? Judged from what determines the fit: the rotation the gyro saw, else the distinct
gravity directions, else the shape of the magnetometer cloud -- never from how many samples sit in one pose.

A hand-held recording often rests for a long time in one attitude before and after turning through the whole
sphere (BROAD trials: 93-99 % of the quasi-static samples in one gravity cell). Judged by the share of samples, it
looks like a level turn; judged by the rotation the sensor went through, it is not.
"""

from __future__ import annotations

import math

import numpy as np

from ..quality import figures as quality
from ..geometry.attitude import tilt_deg_about
from ..data.recording import Recording

#: with a gyro: a yaw-only turn rotates (almost) only about gravity; the share of the rotation (integrated |omega x
#: g_hat| over integrated |omega|) about horizontal axes below which it is one. Set on the tuning set
#: (benchmarks/real/manifest.toml): its hand-held BROAD trials give 0.72-0.88 (broad_09, fast with breaks, the
#: least), a simulated car (simulation.driving: circles both ways and a town drive) 0.25: centripetal acceleration
#: tilts the "gravity" it is judged against (~9 deg in a tight circle, sin 9 deg = 0.16), grade and roll add a little
YAW_ONLY_TILT_ROTATION_SHARE = 0.4
#: without a gyro: tilt (deg) of the distinct gravity directions (coverage cells of the quasi-static samples, each
#: cell once, so that a long rest counts once) from their mean, 90th percentile; the cells are ~20 deg wide, so a
#: level turn with vehicle wobble reaches up to about one cell spacing
YAW_ONLY_CELL_TILT_DEG = 25.0
YAW_ONLY_TILT_PERCENTILE = 90.0
#: without an accelerometer: a raw cloud this flat (smallest / largest principal spread) is a level turn
YAW_ONLY_FLATNESS = 0.1


def horizontal_rotation_share(accel_mps2: np.ndarray, gyro_rad_s: np.ndarray) -> float:
    """Share of the rotation (integrated |omega|) about axes perpendicular to gravity: 0 for a level turn, ~2/pi
    for rotation about random axes. Gravity per sample is -f/|f| (the specific force); NaN rows are left out."""
    f = np.asarray(accel_mps2, dtype=np.float64)
    w = np.asarray(gyro_rad_s, dtype=np.float64)
    ok = np.all(np.isfinite(f), axis=1) & np.all(np.isfinite(w), axis=1)
    norm = np.linalg.norm(f[ok], axis=1)
    ok[ok] = norm > 0
    down = -f[ok] / np.linalg.norm(f[ok], axis=1, keepdims=True)
    total = float(np.linalg.norm(w[ok], axis=1).sum())
    if total <= 0:
        return 0.0
    return float(np.linalg.norm(np.cross(w[ok], down), axis=1).sum() / total)


def distinct_gravity_tilt_deg(accel_mps2: np.ndarray) -> tuple[float, int]:
    """90th percentile tilt (deg) of the distinct gravity coverage cells from their mean direction, and their count."""
    down = -np.asarray(accel_mps2, dtype=np.float64)
    down = down / np.linalg.norm(down, axis=1, keepdims=True)
    cells = np.unique(quality.cell_index(down))
    centres = quality.fibonacci_sphere()[cells[cells >= 0]]
    if centres.shape[0] == 0:
        return 0.0, 0
    mean = centres.mean(axis=0)
    if np.linalg.norm(mean) == 0:
        return 180.0, centres.shape[0]
    tilt = tilt_deg_about(centres, mean / np.linalg.norm(mean))
    return float(np.percentile(tilt, YAW_ONLY_TILT_PERCENTILE)), int(centres.shape[0])


def is_yaw_only(rec: Recording, static: np.ndarray, min_static: int) -> tuple[bool, str]:
    """(whether the recording is a yaw-only turn, the figure that says so)."""
    if rec.accel_mps2 is not None and rec.gyro_rad_s is not None and int(static.sum()) >= min_static:
        share = horizontal_rotation_share(rec.accel_mps2, rec.gyro_rad_s)
        return share < YAW_ONLY_TILT_ROTATION_SHARE, (
            f"the gyro says {100 * share:.0f}% of the rotation is about horizontal axes, below "
            f"{100 * YAW_ONLY_TILT_ROTATION_SHARE:.0f}%")
    if rec.accel_mps2 is not None and int(static.sum()) >= min_static:
        tilt, n = distinct_gravity_tilt_deg(rec.accel_mps2[static])
        return tilt < YAW_ONLY_CELL_TILT_DEG, (
            f"the {n} distinct gravity directions tilt less than {tilt:.0f} deg from their mean")
    spread = np.linalg.eigvalsh(np.cov(rec.mag.T))
    flat = math.sqrt(max(spread[0], 0.0) / spread[-1]) if spread[-1] > 0 else 0.0
    return flat < YAW_ONLY_FLATNESS, f"the readings lie in a plane (flatness {flat:.3f})"


__all__ = ["YAW_ONLY_TILT_ROTATION_SHARE", "YAW_ONLY_CELL_TILT_DEG", "YAW_ONLY_FLATNESS", "horizontal_rotation_share",
           "distinct_gravity_tilt_deg", "is_yaw_only"]
