"""Where a heading's pitch and roll come from, and what the accelerometer's tilt costs where it is not a tilt.

An accelerometer measures tilt only while the body does not accelerate. In flight it does not: a multicopter's
specific force stays near its body z axis whatever it tilts (the thrust), so the accelerometer reads "level" at
10-15 deg of pitch; a car's centripetal acceleration (v w) reads as roll. Where the recording says so, the heading's
tilt comes from somewhere else by default (``resolve_tilt``): a log's own attitude (ArduPilot ATT/AHR2/XKQ, PX4
vehicle_attitude: the autopilot's fusion of gyro and accelerometer, right in motion) or, for a calibration whose
fit found per-sample tilt unreliable (a vehicle's: ``estimators.gravity.turn_gravity``), one mean level frame.
Asked explicitly for the accelerometer there, the heading states what that choice costs, measured on the recording
(``accel_tilt_cost``): the RMS difference between its headings and the better source's.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..data.calibration import Calibration
from ..data.recording import Recording
from ..estimators.gravity import LEVEL_FRAME_MAX_RATE, LEVEL_FRAME_MIN_SAMPLES, LEVEL_FRAME_TILT_PERCENTILE
from ..geometry.attitude import pitch_roll_from_accel, tilt_deg_about, wrap180
from ..geometry.heading import tilt_compensated_heading
from ..geometry.quaternions import QuaternionRotations
from ..geometry.slerp import AttitudeSlerp

#: what ``--tilt`` may ask for; "auto" picks one (``resolve_tilt``)
TILT_CHOICES = ("auto", "attitude", "accel", "mean", "level")
#: a logged attitude is interpolated no further than this from its nearest logged sample (a logging gap)
ATTITUDE_MAX_GAP_S = 1.0
#: accelerometer samples whose tilt differs from the logged attitude's by more are flagged unreliable: a tilt error
#: of e moves the heading by up to e tan(dip), so 2 deg is ~3.5 deg of heading at a 60 deg dip
ACCEL_ATTITUDE_TOLERANCE_DEG = 2.0


def log_times_s(recording: Recording) -> np.ndarray | None:
    """The recording's times on its log's clock (``Log.recording`` starts them at zero and keeps ``t0_us``; a
    CSV's are its own t column)."""
    meta = recording.metadata or {}
    if recording.t_s is None:
        return None
    return np.asarray(recording.t_s, dtype=np.float64) + float(meta.get("t0_us", 0)) * 1e-6


def attitude_down(attitude, t_log_s: np.ndarray) -> np.ndarray:
    """The body's "down" (n, 3) from a logged attitude (``io.log.Attitude``) at the log times ``t_log_s``; NaN rows
    outside the attitude's span or inside a gap between logged attitudes longer than ATTITUDE_MAX_GAP_S."""
    t = np.asarray(attitude.t_s, dtype=np.float64)
    q = np.asarray(attitude.R_body_to_ned.as_quat(scalar_first=True), dtype=np.float64)
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    keep = np.concatenate(([True], np.diff(t) > 0)) & np.all(np.isfinite(q), axis=1)
    t, q = t[keep], q[keep]
    out = np.full((t_log_s.shape[0], 3), np.nan)
    if t.size < 2:
        return out
    inside = (t_log_s >= t[0]) & (t_log_s <= t[-1])
    nearest = np.clip(np.searchsorted(t, t_log_s), 1, t.size - 1)
    # the interval a sample sits in, not the distance to its nearer end: a sample 1 s into a 20-s logging gap was
    # slerped between attitudes 20 s apart (reviewer rev4: 24 deg RMS of heading, unflagged)
    on_a_stamp = (t_log_s == t[nearest - 1]) | (t_log_s == t[nearest])
    rows = inside & ((t[nearest] - t[nearest - 1] <= ATTITUDE_MAX_GAP_S) | on_a_stamp)
    if rows.any():
        slerp = AttitudeSlerp(t, QuaternionRotations(q))
        # R_body_to_ned^T (0, 0, 1): the NED down axis seen in the body
        down_ned = np.tile([0.0, 0.0, 1.0], (int(rows.sum()), 1))
        out[rows] = slerp.rotate_to_body(t_log_s[rows], down_ned)
    return out


def unreliable_tilt_reasons(calibration: Calibration) -> list[str]:
    """Why the calibration's own fit found per-sample accelerometer tilt unreliable (a vehicle fit that used one
    mean level frame: centripetal acceleration, not quasi-static samples); empty when it did not say so."""
    extra = getattr(calibration.quality, "extra", None) or {}
    if extra.get("method_gravity_mode") != "mean level frame":
        return []
    reasons = [str(r) for r in extra.get("method_gravity_reasons") or [] if "level frame from" not in str(r)]
    return reasons or ["the fit used one mean level frame"]


def resolve_tilt(requested: str, has_attitude: bool, calibration: Calibration, has_accel: bool) -> tuple[str, str]:
    """(the tilt source to apply, the note that says why) for ``--tilt requested``; "auto": the logged attitude
    where there is one, one mean level frame for a calibration whose fit found per-sample tilt unreliable, else the
    accelerometer (level without one)."""
    if requested != "auto":
        return requested, ""
    if has_attitude:
        return "attitude", ("tilt: from the log's attitude (--tilt attitude, the default for a log with one: the "
                            "accelerometer does not measure tilt in flight)")
    reasons = unreliable_tilt_reasons(calibration)
    if reasons and has_accel:
        return "mean", ("tilt: one mean level frame (--tilt mean, the default here: the calibration's fit found "
                        f"per-sample tilt unreliable: {'; '.join(reasons)}); --tilt accel to use it anyway")
    return ("accel" if has_accel else "level"), ""


def calm_tilts_deg(prepared, down: np.ndarray) -> np.ndarray:
    """How far (deg) each quasi-static sample that is not turning tilts from a mean frame's ``down``: the
    vehicle's real tilt (a road's slope; also a straight line's braking, which passes as still). Turning samples are left out (with a
    gyro): a car circling at 5 m/s on 12 m passes the quasi-static test (|f| 0.6 % off g) with 12 deg of
    centripetal "tilt", which is what the mean frame is for."""
    rows = prepared.gravity_rows()
    gyro = prepared.recording.gyro_rad_s
    if gyro is not None:
        calm = rows & (np.abs(np.nan_to_num(gyro @ down)) < LEVEL_FRAME_MAX_RATE)
        rows = calm if calm.sum() >= LEVEL_FRAME_MIN_SAMPLES else rows
    return tilt_deg_about(prepared.down_rows[rows], down) if rows.any() else np.zeros(1)


def level_frame_spread_deg(prepared, down: np.ndarray) -> float:
    """The LEVEL_FRAME_TILT_PERCENTILE of ``calm_tilts_deg``: a frame whose samples tilt more is refused."""
    return float(np.percentile(calm_tilts_deg(prepared, down), LEVEL_FRAME_TILT_PERCENTILE))


def heading_from_down(field_body: np.ndarray, down: np.ndarray, gimbal_limit_deg: float):
    """The tilt-compensated heading with the body's "down" per sample (a logged attitude's); rows without one
    are unreliable."""
    pitch, roll = pitch_roll_from_accel(-down)
    res = tilt_compensated_heading(field_body, pitch, roll, gimbal_limit_deg=gimbal_limit_deg)
    return replace(res, unreliable=res.unreliable | ~np.all(np.isfinite(down), axis=1))


def down_from_pitch_roll(pitch_deg: np.ndarray, roll_deg: np.ndarray) -> np.ndarray:
    """The body's "down" (n, 3) for pitch and roll (FRD): ``(-sin theta, cos theta sin phi, cos theta cos phi)``."""
    p, r = np.radians(pitch_deg), np.radians(roll_deg)
    return np.column_stack([-np.sin(p), np.cos(p) * np.sin(r), np.cos(p) * np.cos(r)])


def predicted_calibration_error(calibration: Calibration, tilt_deg: np.ndarray) -> np.ndarray | None:
    """The calibration's predicted heading error per sample, interpolated linearly in tilt between its "level" and
    "tilt30" figures (held at "tilt30" beyond 30 deg). None when the calibration carries no prediction."""
    pred = calibration.quality.predicted_heading_error_deg
    if pred is None:
        return None
    level, tilt30 = pred.level, pred.tilt30
    known = [v for v in (level, tilt30) if v is not None and math.isfinite(v)]
    if not known:
        return None
    low = level if level is not None and math.isfinite(level) else known[0]
    high = tilt30 if tilt30 is not None and math.isfinite(tilt30) else low
    frac = np.clip(np.nan_to_num(tilt_deg, nan=30.0) / 30.0, 0.0, 1.0)
    return low + (high - low) * frac


def accel_tilt_cost(accel_res, better_res, better: str, warnings_: list[str]) -> tuple[float, np.ndarray]:
    """What ``--tilt accel`` costs where a better source exists (``better``: "attitude" or "mean"): the RMS
    heading difference from that source's headings, stated as a warning, and the samples whose accelerometer tilt
    is more than ACCEL_ATTITUDE_TOLERANCE_DEG off the logged attitude's (flagged; none for "mean", whose frame is
    one constant)."""
    diff = wrap180(accel_res.heading_deg - better_res.heading_deg)
    ok = np.isfinite(diff)
    rms = float(np.sqrt(np.mean(diff[ok] ** 2))) if ok.any() else float("nan")
    off = np.zeros(diff.shape[0], dtype=bool)
    if better == "attitude":
        a = down_from_pitch_roll(accel_res.pitch_deg, accel_res.roll_deg)
        b = down_from_pitch_roll(better_res.pitch_deg, better_res.roll_deg)
        with np.errstate(invalid="ignore"):
            off = ~(np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0))) <= ACCEL_ATTITUDE_TOLERANCE_DEG)
        off &= np.all(np.isfinite(b), axis=1)
        where = (f"the log's attitude (its tilt differs from the accelerometer's by more than "
                 f"{ACCEL_ATTITUDE_TOLERANCE_DEG:g} deg in {100 * float(np.mean(off)):.0f} % of the samples, flagged "
                 "unreliable: in flight the accelerometer does not measure tilt); drop --tilt accel (the default "
                 "takes the log's attitude)")
    else:
        where = ("one mean level frame (the calibration's fit found per-sample tilt unreliable on this vehicle: "
                 "its accelerations read as tilt); drop --tilt accel (the default is --tilt mean here)")
    if math.isfinite(rms):
        warnings_.append(f"--tilt accel: the headings differ from those with the tilt of {where}: by {rms:.1f} deg "
                         "RMS, counted in the true-heading uncertainty")
    return rms, off


__all__ = ["TILT_CHOICES", "ATTITUDE_MAX_GAP_S", "ACCEL_ATTITUDE_TOLERANCE_DEG", "log_times_s", "attitude_down",
           "unreliable_tilt_reasons", "resolve_tilt", "level_frame_spread_deg", "calm_tilts_deg", "predicted_calibration_error", "heading_from_down",
           "down_from_pitch_roll", "accel_tilt_cost"]
