"""The magnetometer's lag behind the gyro: measured after a first fit, compensated in the fit when significant, and
what it costs heading where the firmware does not remove it (a predicted part of the heading error).

The fit is compensated, the vehicle is not: no exported parameter carries a lag into ArduPilot (PX4 takes it as
EKF2_MAG_DELAY, ``export.lag``), so the lag costs heading all the same. ArduPilot's EKF fuses every compass reading
as if it were a fixed delay late (``core.firmware``: 60 ms in EKF2/EKF3); what that leaves on a vehicle is not
measured by a recording other than the vehicle's own log (``compasscal flight`` fits an ArduPilot log at its EKF's
delay and costs the rest), so calibrate states the delay and no cost for it. On the BROAD trials (9-12 ms late) the
lag is most of the realised error a
prediction without it misses (tuning set, benchmarks/real/manifest.toml: broad_31 realised 4.36 deg, predicted 1.27
without it, 3.78 with it; broad_35's magnet phase 4.37, 2.31 without, 3.64 with).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np

from ..core.firmware import ardupilot_text
from ..data.preprocess import Cleaned
from ..data.provenance import is_vehicle_provenance, provenance_from_recording
from ..data.recording import Recording
from ..estimators.timing import kinematic_lag, shift_in_time
from ..io.csv_stream import THINNED
from . import assumed_dip

#: the magnetometer's lag behind the gyro is compensated (resample, refit) when it is at least this share of the
#: sample interval: the kinematic estimate (estimators.timing) resolves a fraction of a sample by its parabolic
#: refinement, and on simulated data without lag it stays below a tenth of a sample (tests/pipeline/test_pipeline_lag.py) ...
LAG_MIN_SAMPLES = 0.25
#: ... and at least this many of its standard errors: the standard error assumes white residuals, and a slow,
#: tilt-limited simulation (46 fast samples) gives 0.8 +- 0.35-0.49 samples where there is no lag; the BROAD
#: trials give 0.6-0.8 +- 0.02-0.09 samples
LAG_SIGNIFICANCE_SIGMA = 3.0
#: gravity's direction in the body is the accelerometer's averaged over this long in a gyro-integrated frame. Set
#: on the tuning trials (benchmarks/real/manifest.toml: broad_01, 03, 09, 16, 27, 31, 35, whole, as logged) against
#: their optical attitude. Its angle to the optical down, median (p90) per trial: raw accelerometer 2.1-11.7 deg
#: (7.3-114), 1 s 0.3-2.3 (1.1-14), 2 s 0.3-1.4 (0.9-5.7). The lag part it gives, against the heading error the
#: same measured lag causes with the optical attitude (1-s means; mean |log ratio| over the 7): raw 0.21, 1 s 0.25,
#: 2 s 0.13, flat to 4 s; the raw accelerometer's linear accelerations halve it where turns are fast (broad_31:
#: 1.84 raw, 3.69 at 1 s, 3.95 at 2 s, 3.88 with the optical attitude), a 1-s window leaves fast translation in
#: (broad_16: 1.36 at 1 s, 0.56 at 2 s, 0.55 with the optical attitude). 2 s is the shortest window on the plateau
#: (a gyro bias turns gravity by bias x window). broad_09 misses at every window (1.0 for 1.97, and 2.85 with the
#: optical down), so not through the gravity estimate; what else (its turns reach 1200 deg/s) is not measured.
#: (These figures are 1-s means, the lag part's old definition; per sample, as it is now, 2 s still states the
#: truth within the tolerance its alternatives miss: tests/pipeline/test_prediction_tuning.py.)
GRAVITY_WINDOW_S = 2.0

UNMEASURED_THINNED = ("the magnetometer's timing (not measured on a thinned recording, whose rows are irregularly "
                      "spaced: calibrate a section of the recording to measure it)")
UNMEASURED_SLOW = ("the magnetometer's timing (too little fast rotation to measure it against the gyro, or a lag "
                   "beyond the searched range)")


def measure(fitted: Recording, field_body: np.ndarray) -> tuple[dict, float | None]:
    """(lag figures for quality and notes, the lag to compensate or None) from a first fit's calibrated field
    ``field_body`` on the cleaned recording ``fitted``: the rows the fit used, so that what the cleaning dropped
    (rows recorded twice, NaN) decides nothing (``shifted`` resamples the same rows)."""
    if fitted.gyro_rad_s is None or fitted.t_s is None:
        return {}, None
    if fitted.metadata.get(THINNED):
        # a thinned recording's rows are irregularly spaced in time, and the lag estimate from them is biased (a
        # spurious 2.5 ms "lag", compensated, moved the matrix 8 sigma from the full-data fit at 1 row in 107 kept)
        return {"unmeasured": UNMEASURED_THINNED}, None
    estimate = kinematic_lag(field_body, fitted.gyro_rad_s, fitted.t_s)
    if not math.isfinite(estimate.lag_s):
        return {"unmeasured": UNMEASURED_SLOW}, None
    dt = float(np.median(np.diff(fitted.t_s)))
    lag = estimate.lag_s
    info = {"lag_s": lag, "std_s": estimate.std_s, "sample_interval_s": dt, "compensated": False}
    compensate = abs(lag) >= max(LAG_MIN_SAMPLES * dt, LAG_SIGNIFICANCE_SIGMA * estimate.std_s) and \
        bool(np.all(np.diff(fitted.t_s) > 0))
    return info, (lag if compensate else None)


def shifted(recording: Recording, lag_s: float) -> Recording:
    """The (cleaned) recording with its magnetometer resampled onto the other sensors' instants (extrapolated ends
    dropped)."""
    assert recording.t_s is not None  # a lag is measured only on a recording with time stamps
    mag, inside = shift_in_time(recording.mag, recording.t_s, lag_s)
    return replace(recording, mag=mag).select(inside)


def shifted_cleaning(cleaned: Cleaned | None, lag_s: float) -> Cleaned:
    """The cleaning of a first pass with its rows resampled (``shifted``), its notes kept: the compensated pass is
    not cleaned again, and never resamples the input, whose NaN rows would spread to their neighbours in the
    interpolation (counted as bad input: 584 for 292 NaN rows) and whose rows recorded twice would stop the
    compensation by their repeated time stamps (every row of broad_03 twice: axis 2.7 deg for full-accel 1.5)."""
    assert cleaned is not None   # every pass is made from a cleaning (``run._fit_pass``)
    return replace(cleaned, recording=shifted(cleaned.recording, lag_s))


def refused_note(lag_s: float, exc: Exception) -> str:
    return (f"the magnetometer {'lags' if lag_s < 0 else 'leads'} the gyro by {1e3 * abs(lag_s):.1f} ms, but the fit "
            f"with it compensated is refused ({exc}); the uncompensated fit is used")


def lag_statement(lag_s: float, std_s: float | None, compensated: bool, cost_deg: float | None = None,
                  vehicle_log: bool = False) -> str:
    """The one statement of the magnetometer's measured timing, as the notes and the summary both give it: compensated,
    measured but not compensated (under a quarter sample, or its compensated fit refused) with what it costs, or
    within its noise (no lag shown, no cost). ``vehicle_log``: the recording is the vehicle's own log
    (``data.provenance.vehicle_log``, export's rule), whose lag is the vehicle's."""
    word = "lags" if lag_s < 0 else "leads"
    pm = f" (+- {1e3 * std_s:.1f} ms)" if std_s is not None and math.isfinite(std_s) else ""
    head = f"the magnetometer {word} the gyro/accelerometer by {1e3 * abs(lag_s):.1f} ms{pm}"
    if compensated:
        status = "compensated (resampled onto their instants and fitted again; quality mag_lag_s)"
    elif std_s is not None and abs(lag_s) < LAG_SIGNIFICANCE_SIGMA * std_s:
        return (f"{head}: within {LAG_SIGNIFICANCE_SIGMA:g} standard errors of zero, so no lag is shown and none "
                f"costs heading where the firmware pairs a reading with its own time; {ardupilot_text(vehicle_log)}")
    else:
        status = "measured but not compensated (under a quarter sample, or its compensated fit was refused)"
    cost = "" if not cost_deg else (
        "; where the firmware does not remove it (PX4 does with EKF2_MAG_DELAY, which the PX4 export writes from a "
        f"vehicle log and only suggests from any other recording) it costs {cost_deg:.2f} deg of heading (RMS per "
        "sample) at this recording's turn rates: part of the predicted heading error (from_lag), not judged against "
        f"--max-heading-error (slower turns cost less, and no calibration removes it); {ardupilot_text(vehicle_log)}")
    return f"{head}: {status}{cost}"


def notes_and_cost(info: dict, rec: Recording, field_body: np.ndarray | Callable[[], np.ndarray],
                   dip_deg: float | None) -> tuple[list[str], float | None, list[str]]:
    """(notes, the heading part the measured lag costs where the firmware does not remove it, what could not be
    predicted). The prediction states the cost at this recording's rates (``from_lag``, quality
    ``lag_heading_error_deg``); the refusal threshold does not judge it (``quality.judged_heading_error_deg``).
    ``field_body``: the calibrated field, or the function that makes it (called only for a lag beyond its noise)."""
    if "unmeasured" in info:
        return [], None, [info["unmeasured"]]
    if not info:
        if rec.accel_mps2 is not None and rec.gyro_rad_s is None:
            return [], None, ["the magnetometer's timing against the accelerometer (no gyro to measure it)"]
        return [], None, []
    lag = info["lag_s"]
    if abs(lag) < LAG_SIGNIFICANCE_SIGMA * info["std_s"]:
        # within its noise: the recording shows no lag to cost heading (a slow tilted sweep estimated 80 +- 40 ms
        # where there was none, and stated 1.9 deg for it)
        return [], 0.0, []
    cost = heading_cost_deg(field_body() if callable(field_body) else field_body, rec.gyro_rad_s, rec.accel_mps2,
                            rec.t_s, lag, dip_deg)
    text = lag_statement(lag, info["std_s"], info["compensated"], cost,
                         is_vehicle_provenance(provenance_from_recording(rec)))
    if info["compensated"]:
        # a late magnetometer (lag < 0) shows at t the attitude of t - |lag| (estimators.timing's convention)
        text += (f"; pair each magnetometer reading at t with the attitude at t {'-' if lag < 0 else '+'} "
                 f"{1e3 * abs(lag):.1f} ms when computing heading")
    return ([text] if cost or info["compensated"] else []), cost, []


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternion rows (w, x, y, z)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.column_stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Each row of ``v`` rotated by the unit quaternion row of ``q``: v + 2 w (u x v) + 2 u x (u x v)."""
    u = q[:, 1:]
    c = 2.0 * np.cross(u, v)
    return v + q[:, :1] * c + np.cross(u, c)


def _carried(gyro_rad_s: np.ndarray, dt_s: np.ndarray) -> np.ndarray:
    """Unit quaternions C_k = C_(k-1) exp(omega_(k-1) dt_k / 2) (C_0 = 1): body k to body 0, by inclusive prefix
    products in log2(n) vectorised steps (a loop over samples costs seconds at 1e6 rows)."""
    v = np.zeros((gyro_rad_s.shape[0], 3))
    v[1:] = gyro_rad_s[:-1] * dt_s[1:, None]
    angle = np.linalg.norm(v, axis=1)
    half = 0.5 * angle
    scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    q = np.column_stack([np.cos(half), v * scale[:, None]])
    s = 1
    while s < q.shape[0]:
        q = np.concatenate([q[:s], _qmul(q[:-s], q[s:])])
        s *= 2
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def down_in_body(accel_mps2: np.ndarray, gyro_rad_s: np.ndarray, t_s: np.ndarray,
                 window_s: float = GRAVITY_WINDOW_S) -> np.ndarray:
    """Unit down vectors (N, 3) in the body: the specific force averaged over ``window_s`` in a frame the gyro
    carries along (C_k = C_(k-1) exp(omega dt), the attitude update), so linear accelerations average out while the
    rotation does not smear gravity. Only rotations inside a window matter: gyro bias drift over the recording
    cancels in C_k^T C_j."""
    t = np.asarray(t_s, dtype=np.float64)
    dt = np.diff(t, prepend=t[0])
    C = _carried(np.nan_to_num(np.asarray(gyro_rad_s, dtype=np.float64)), dt)
    a_fixed = _rotate(C, np.nan_to_num(np.asarray(accel_mps2, dtype=np.float64)))
    step = float(np.median(dt[1:])) if dt.size > 1 else window_s
    n = max(1, int(round(window_s / max(step, 1e-12))))
    from scipy.ndimage import uniform_filter1d   # here: scipy.ndimage is ~0.5 s of every calibrate's start-up

    mean = uniform_filter1d(a_fixed, size=n, axis=0, mode="nearest")
    down = -_rotate(C * np.array([1.0, -1.0, -1.0, -1.0]), mean)   # C^T: the conjugate
    with np.errstate(invalid="ignore", divide="ignore"):
        return down / np.linalg.norm(down, axis=1, keepdims=True)


#: samples the lag's cost is evaluated on at most: evenly spaced LAG_COST_CHUNK_S stretches beyond (on 1e6 rows
#: the gravity carried by the gyro took 6.5 s, under load, where calibrate takes ~40)
LAG_COST_MAX_SAMPLES = 100_000
LAG_COST_CHUNK_S = 10.0


def _chunks(t: np.ndarray) -> list[slice]:
    """The whole recording, or evenly spaced stretches of LAG_COST_CHUNK_S totalling LAG_COST_MAX_SAMPLES."""
    n = t.shape[0]
    if n <= LAG_COST_MAX_SAMPLES:
        return [slice(0, n)]
    step = float(np.median(np.diff(t)))
    size = max(2, int(LAG_COST_CHUNK_S / max(step, 1e-12)))
    count = max(1, LAG_COST_MAX_SAMPLES // size)
    return [slice(int(s), int(s) + size) for s in np.linspace(0, n - size, count)]


def _heading_rate(field_body, gyro_rad_s, accel_mps2, t_s, dip_deg) -> np.ndarray:
    """The heading rate (rad/s) a lag turns into heading error, per sample (see ``heading_cost_deg``)."""
    b = np.asarray(field_body, dtype=np.float64)
    turn = np.cross(np.asarray(gyro_rad_s, dtype=np.float64), b)
    with np.errstate(invalid="ignore", divide="ignore"):
        if accel_mps2 is not None:
            e = np.cross(down_in_body(accel_mps2, gyro_rad_s, t_s), b)   # east, |d x b| = H
            return np.einsum("ij,ij->i", turn, e) / np.einsum("ij,ij->i", e, e)
        # the dip the prediction is stated at: where it is not measured, the assumed span's upper end
        cos_dip = math.cos(math.radians(assumed_dip.stated_dip(dip_deg)))
        return np.linalg.norm(turn, axis=1) / (math.sqrt(2.0) * np.linalg.norm(b, axis=1) * cos_dip)


def heading_cost_deg(field_body: np.ndarray, gyro_rad_s: np.ndarray | None, accel_mps2: np.ndarray | None,
                     t_s: np.ndarray | None, lag_s: float | None, dip_deg: float | None = None) -> float | None:
    """Heading error (deg, RMS per sample) a magnetometer lag of ``lag_s`` costs where it is not removed, at the
    recording's own rates. Per sample, not averaged over windows: the heading error a user reads (and the real-data
    benchmark's realised error, white noise apart) carries the to-and-fro of every turn; a 1-s average left out
    2-4x of it on the BROAD trials' hand-held motion.

    A reading ``lag`` late is the field of an attitude turned back by omega x lag: the calibrated field is off by
    lag (omega x b), and heading moves by that error's east component over the horizontal field,
    lag ((omega x b) . e) / H, with e = d x b / |d x b| and H = |d x b| (d: down, ``down_in_body``). Turns about the
    vertical move heading one for one; tilt rates move it through the vertical field, tan(dip) times more. Without
    an accelerometer, e is taken uniformly around b: |omega x b| / (sqrt(2) |b| cos(dip)) x lag per sample (its
    sign unknown, its RMS is taken), at ``dip_deg`` where measured, else (None, or the default a prediction states
    where none was) at ``assumed_dip.stated_dip``, the assumed span's upper end, as the prediction's other parts."""
    if gyro_rad_s is None or t_s is None or lag_s is None or not math.isfinite(lag_s):
        return None
    t = np.asarray(t_s, dtype=np.float64)
    parts = [_heading_rate(field_body[s], gyro_rad_s[s], None if accel_mps2 is None else accel_mps2[s], t[s],
                           dip_deg) for s in _chunks(t)]
    rate = np.concatenate(parts)
    t = np.concatenate([t[s] for s in _chunks(t)])
    ok = np.isfinite(rate) & np.isfinite(t)
    if not ok.any():
        return None
    return float(np.degrees(math.sqrt(float(np.mean(rate[ok] ** 2))) * abs(lag_s)))


__all__ = ["LAG_MIN_SAMPLES", "LAG_SIGNIFICANCE_SIGMA", "GRAVITY_WINDOW_S", "LAG_COST_MAX_SAMPLES",
           "measure", "shifted", "shifted_cleaning", "refused_note", "lag_statement", "notes_and_cost", "down_in_body",
           "heading_cost_deg"]
