"""Shared pieces of the real-data benchmarks: where the recordings are, their frames, the baseline fits, the scores.

Used by ``benchmarks/real/bench_real.py`` (every recording, every method, the issue-12 targets) and by the two
single-recording studies ``benchmarks/eval_broad_heading.py`` and ``benchmarks/eval_vn100_heading.py``.

Frames (verified on the data by ``eval_broad_heading.py`` / ``eval_vn100_heading.py``, see their results files):

* BROAD (myon aktos-t): the IMU's axes are x forward, y left, z up (read with axes ``flu``); the optical quaternion
  (w, x, y, z) maps IMU axes to ENU, so ``R_body(FRD)_to_NED = T_ned_enu R(q) M_flu^T``. The optical frame's
  "north" is not magnetic north: heading is compared after removing one constant offset.
* VN-100 (car): FRD body, the reference yaw is a clockwise NED heading (``yaw_deg``); its magnetic reference is off
  by ~180 deg from the magnetometer's heading (a constant the log cannot resolve), removed as an offset.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from compasscal.data.axes import parse_axes
from compasscal.geometry.rotations import as_rotation_matrix
from compasscal.geometry.heading import pitch_roll_from_accel, wrap180

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

from peers.ellipse2d import fit_ellipse_2d, horizontal_calibration  # noqa: E402,F401  (re-exported)
from peers.ellipsoid import fit_ellipsoid_algebraic  # noqa: E402,F401  (re-exported)
#: the shared data directory (never copied into the repository)
DATA = ROOT / ".." / "shared" / "data"
REAL = DATA / "real"


def data_relative(text: str) -> str:
    """``text`` (a refusal message) with the shared data directory's absolute path written as ../shared/data, its
    place relative to the repository, so that results files do not change with the checkout they were made in."""
    for form in {str(DATA), str(DATA.resolve())}:
        text = text.replace(form, "../shared/data")
    return text
#: ENU -> NED (swap x/y, negate z)
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


# ---------------------------------------------------------------------------------------------------- frames
def body_to_ned(q_wxyz: np.ndarray, axes: str = "flu") -> np.ndarray:
    """R_body(FRD)_to_NED from optical quaternions (IMU->ENU, w first) of an IMU read with ``axes``."""
    M = parse_axes(axes)
    return T_NED_ENU @ as_rotation_matrix(q_wxyz) @ M.T


def yaw_pitch_tilt(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZYX yaw (deg, clockwise from north), pitch (deg) and tilt (angle of body z from down, deg)."""
    yaw = np.degrees(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    pitch = np.degrees(np.arcsin(np.clip(-R[:, 2, 0], -1, 1)))
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
    return yaw, pitch, tilt


def so3_log(M: np.ndarray) -> np.ndarray:
    """Rotation vectors (rad) of rotation matrices (..., 3, 3); NaN where a matrix is not finite."""
    M = np.asarray(M, dtype=np.float64)
    flat = M.reshape(-1, 3, 3)
    out = np.full((flat.shape[0], 3), np.nan)
    ok = np.all(np.isfinite(flat), axis=(1, 2))
    if ok.any():
        out[ok] = Rotation.from_matrix(flat[ok]).as_rotvec()
    return out.reshape(M.shape[:-2] + (3,))


def kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation Q minimising sum |Q a_i - b_i|^2 (rows are vectors)."""
    return Rotation.align_vectors(b, a)[0].as_matrix()


def angle_deg(Q: np.ndarray) -> float:
    return float(np.degrees(np.linalg.norm(so3_log(Q))))


def mag_to_body_rotation(b_body: np.ndarray, R: np.ndarray, iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Rotation Q (magnetometer axes -> reference body axes) making R_k Q b_k most constant; and the world field."""
    Q = np.eye(3)
    for _ in range(iterations):
        world = np.einsum("nij,jk,nk->ni", R, Q, b_body).mean(axis=0)
        Q = kabsch(b_body, np.einsum("nji,j->ni", R, world))
    return Q, np.einsum("nij,jk,nk->ni", R, Q, b_body).mean(axis=0)


# ---------------------------------------------------------------------------------------------------- scores
def stats(d: np.ndarray) -> dict:
    """n, RMS, p95 and max of |d| (degrees)."""
    d = np.asarray(d, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return {"n": 0, "rms": np.nan, "p95": np.nan, "max": np.nan}
    return {"n": int(d.size), "rms": float(np.sqrt(np.mean(d * d))), "p95": float(np.percentile(np.abs(d), 95)),
            "max": float(np.max(np.abs(d)))}


def remove_offset(diff_deg: np.ndarray) -> tuple[np.ndarray, float]:
    """(diff minus its circular mean, wrapped to +-180; the circular mean in degrees)."""
    d = np.radians(wrap180(np.asarray(diff_deg, dtype=np.float64)))
    offset = float(np.degrees(np.arctan2(np.nanmean(np.sin(d)), np.nanmean(np.cos(d)))))
    return wrap180(np.degrees(d) - offset), offset


def smoothed(r: np.ndarray, n_win: int) -> np.ndarray:
    """Moving average over n_win samples (centred; 'valid' part): the white noise averages out, what is left is
    the systematic heading error."""
    return np.convolve(r, np.ones(n_win) / n_win, mode="valid")


def binned_means(t_s: np.ndarray, r: np.ndarray, width_s: float = 1.0, min_share: float = 0.5) -> np.ndarray:
    """Means of r over consecutive ``width_s`` bins of time; bins with fewer than ``min_share`` of the bin's
    typical sample count of finite values are dropped (a gap in the reference does not make a short, noisy bin)."""
    t = np.asarray(t_s, dtype=np.float64)
    ok = np.isfinite(r) & np.isfinite(t)
    if not ok.any():
        return np.zeros(0)
    bins = np.floor((t - t[ok][0]) / width_s).astype(np.int64)
    b = bins[ok]
    b -= b.min()
    count = np.bincount(b)
    total = np.bincount(b, weights=r[ok])
    per_bin = width_s / np.median(np.diff(t[ok])) if ok.sum() > 1 else 1.0
    keep = count >= min_share * per_bin
    return total[keep] / count[keep]


#: the median absolute deviation of a normal variable times this is its standard deviation
MAD_TO_STD = 1.4826


def white_floor(r: np.ndarray) -> float:
    """The white (sample-to-sample independent) noise's std in r, from successive differences: for r = s + w, w
    white normal with variance sigma^2 and s the rest, d_i = r_(i+1) - r_i is normal with variance 2 sigma^2 where s
    changes little from one sample to the next (an error of amplitude A at f Hz, sampled at fs, adds ~(2 pi f A /
    fs)^2 / 2 to it). Where s does change fast (fast rotation, an unexported lag's error at high turn rates) d has
    heavy tails, so sigma is read robustly: MAD_TO_STD x the median absolute deviation of d, over sqrt 2 (on BROAD
    trial 09, tuning: 2.41 deg, where sqrt(mean(d^2) / 2) gives 3.18; on the slowly turned trial 02 2.89 and 2.83).
    Only pairs of consecutive finite samples count (a gap in the reference breaks a pair, it does not make one)."""
    r = np.asarray(r, dtype=np.float64)
    both = np.isfinite(r[1:]) & np.isfinite(r[:-1])
    if not both.any():
        return float("nan")
    d = np.diff(r)[both]
    return float(MAD_TO_STD * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def floor_removed_rms(r: np.ndarray) -> tuple[float, float]:
    """(sqrt(max(rms(r)^2 - floor^2, 0)), floor): r's RMS with only its white noise (``white_floor``) removed -- the
    part of the error that persists from one sample to the next, however fast it then changes; unlike a bin mean,
    which also averages away errors that change within the bin."""
    floor = white_floor(r)
    rms = stats(r)["rms"]
    return float(np.sqrt(max(rms * rms - floor * floor, 0.0))), floor


def stats_vs_reference(heading_deg: np.ndarray, ref_deg: np.ndarray) -> dict:
    """Constant offset (circular mean of the difference), then RMS and max |.| of what remains."""
    r, offset = remove_offset(heading_deg - ref_deg)
    return {"offset": offset, "mean": float(np.mean(r)), "rms": float(np.sqrt(np.mean(r ** 2))),
            "max": float(np.max(np.abs(r))), "p95": float(np.percentile(np.abs(r), 95))}


def white_noise_std(x: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Per-axis white-noise std from successive differences over samples at rest (std(diff)/sqrt 2)."""
    both = rest[1:] & rest[:-1]
    return np.std(np.diff(x, axis=0)[both], axis=0) / np.sqrt(2)


def dip_deg(field_body: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Angle (deg) between the field and the gravity direction -f/|f| per sample."""
    down = -np.asarray(accel, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.einsum("ij,ij->i", field_body, down) / (np.linalg.norm(field_body, axis=1) *
                                                       np.linalg.norm(down, axis=1))
    return np.degrees(np.arcsin(np.clip(s, -1, 1)))


# ---------------------------------------------------------------------------------------------------- level frame
#: quasi-static for a ground vehicle's level frame: body rate below this (rad/s) and |f| within this share of median
LEVEL_STILL_RAD_S = 0.02
LEVEL_ACCEL_SHARE = 0.01


def static_level(rec) -> tuple[float, float, int]:
    """Pitch/roll of the sensor on the (assumed flat) ground: mean specific force of the quasi-static samples.
    While circling, the centripetal acceleration would tilt a mean taken over the turns by ~5 deg."""
    f = rec.accel_mps2
    norm = np.linalg.norm(f, axis=1)
    static = (np.linalg.norm(rec.gyro_rad_s, axis=1) < LEVEL_STILL_RAD_S) & \
        (np.abs(norm / np.median(norm) - 1) < LEVEL_ACCEL_SHARE)
    pitch, roll = pitch_roll_from_accel(f[static].mean(axis=0))
    return float(pitch), float(roll), int(static.sum())
