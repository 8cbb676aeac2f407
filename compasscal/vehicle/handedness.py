"""The turn's handedness: a magnetometer read mirrored (two columns swapped, one axis negated) turns its heading the
other way round while the vehicle turns, which no fit of a turn sees (the mirrored ellipse is as good an ellipse),
so every heading comes out wrong (referee 2: turn-only with mx/my swapped, 0.11 deg predicted, 90-180 deg wrong).
A gyro in the turn tells: the calibrated field must turn in the body as the gyro says. A turn about the vertical
checks the horizontal axes only: the z axis's sign (a mirror in z) turns the heading alike and is not checked.
The check is calibrate's (``heading.conventions.gyro_disagreement`` on ``pipeline.kinematic.gyro_agreement``'s figures), refused here in
either frame: a vehicle method's heading takes the field in the axes it was fitted in, so a magnetometer mounted
turned against the IMU (which the gyro cannot tell from a mirror) needs --axes as much as a mirror does. A vehicle
turns too slowly for it (about 1.5 deg of field direction per second against the 10 it needs), so where it cannot
judge, the older check on the heading alone decides (``conventions.heading_rate``: the gyro's yaw rate and the
magnetometer's heading must turn the same way), with the turn's level frame standing in for an accelerometer that
is not there."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..core.errors import InputError
from ..estimators.gravity import Prepared
from ..heading.conventions import (HEADING_AGAINST_GYRO, accel_kept, gyro_disagreement, heading_rate, not_checked,
                                   unexplained_gyro)
from ..pipeline.kinematic import gyro_agreement
from .common import MethodResult
from .steps import STEP_NAMES
from .turn_checks import GAIN_MISMATCH_REFUSE

#: why the handedness goes unchecked without a usable gyro: nothing else in the recordings can tell a mirror
_UNCHECKED = ("so the magnetometer's handedness is not checked: a magnetometer read mirrored (two columns swapped or "
              "one axis of the wrong sign) fits as well and turns every heading the wrong way round; check --columns / "
              "--axes against the sensor's datasheet, or log the gyro with the turn")
NO_GYRO_NOTE = f"{STEP_NAMES['turn']} has no gyro, {_UNCHECKED}"
#: how sure the slope of the gyro's yaw rate against the field's turn rate must be positive (standard errors) before
#: its intercept is taken as the gyro's bias
BIAS_SLOPE_SIGMA = 5.0
#: a turn at one rate: the gyro's rate over the field's a mirror leaves (1, but for the gyro's scale error and the
#: vehicle's soft iron bending the field's rate, ``turn_checks.GAIN_MISMATCH_REFUSE``)
MIRROR_RATE_TOL = 1.0 + GAIN_MISMATCH_REFUSE


def check_turn_handedness(turn: Prepared | None, result: MethodResult) -> list[str]:
    """Refuse (InputError, one line naming the mirror and the fix) a turn whose gyro turns against the field
    ``result`` calibrates; else the notes: no gyro (not checked), or the check could not judge. A turn about the
    vertical cannot check the z axis's sign: negating z leaves the horizontal field turning the same way.
    Where the raw gyro's heading turns the other way, its bias about the vertical (``_yaw_bias``) is removed and
    the check run again; at one turn rate, where that cannot be fitted, a rate unlike a mirror's is a note."""
    if turn is None:
        return []
    rec = turn.recording
    if rec.gyro_rad_s is None:
        return [NO_GYRO_NOTE]
    field_body = (np.asarray(rec.mag, dtype=float) - result.offset) @ result.matrix.T
    figures = gyro_agreement(rec, field_body)
    found = gyro_disagreement(rec, field_body, figures, sensor_frame=result.frame == "sensor")
    if found is not None:
        raise InputError(f"method {result.method}: {STEP_NAMES['turn']}: {found}")
    if figures is not None and not_checked(figures) is None:   # judged, and they agree
        return [f"{STEP_NAMES['turn']}: {line}" for line in (unexplained_gyro(figures),) if line]
    force = _specific_force(turn, result)
    problems, judged = heading_rate(rec, field_body, force)
    # its first warning is the sign's (the mirror), else the rate's size (gyro units: a note, the heading is right)
    if problems and problems[0].startswith(HEADING_AGAINST_GYRO):
        rates = _yaw_rates(rec, field_body, force)   # the raw gyro integrated: a bias above the turn rate flips it
        bias = None if rates is None else _yaw_bias(*rates)
        if rates is not None and bias is None:
            # one turn rate: a mirror turns the field as fast as the gyro, a bias b leaves |b| - rate: refused
            # only where the sizes agree as a mirror's would (within MIRROR_RATE_TOL)
            size = float(np.mean(np.abs(rates[1])) / max(float(np.mean(np.abs(rates[0]))), 1e-12))
            if not 1.0 / MIRROR_RATE_TOL <= size <= MIRROR_RATE_TOL:
                return [f"{STEP_NAMES['turn']}: {problems[0]}, but at {size:.2f} times the field's rate, not as fast "
                        "as a mirror would: most likely a gyro bias above the turn rate, which a turn at one rate "
                        f"cannot tell from a mirror; calibrate the gyro's bias, {_UNCHECKED}"]
        if bias is not None:
            down = -force.mean(axis=0) / np.linalg.norm(force.mean(axis=0))
            unbiased = replace(rec, gyro_rad_s=np.asarray(rec.gyro_rad_s, dtype=float) - bias * down)
            again, _ = heading_rate(unbiased, field_body, force)
            if not (again and again[0].startswith(HEADING_AGAINST_GYRO)):
                return [f"{STEP_NAMES['turn']}: the gyro's yaw rate agrees with the magnetometer's heading once its "
                        f"bias of {np.degrees(bias):+.2f} deg/s about the vertical (the mean difference of the two rates) is "
                        "removed: calibrate the gyro's bias"]
        raise InputError(f"method {result.method}: {STEP_NAMES['turn']}: {problems[0]}. Read mirrored, every heading "
                         "turns the wrong way round: if two magnetometer columns are swapped give them in order "
                         "(--columns mx,my,mz,...), if one axis has the wrong sign negate it (--axes, the '!' accepts "
                         "a mirror); if instead the gyro's (the IMU's) axes were mapped wrongly, fix --accel-axes, "
                         f"not the magnetometer. {accel_kept(rec)}")
    if not judged:
        return [f"{STEP_NAMES['turn']}: the gyro turned too little or too few samples are usable, {_UNCHECKED}"]
    return [f"{STEP_NAMES['turn']}: {line}" for line in problems]


def _yaw_rates(rec, field_body: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The rate the field turns in the body about the vertical (the other way round: the body's rate) and the raw
    gyro's yaw rate (rad/s), over ~1 s steps taken a step apart (independent noise); None where too short."""
    t, w = rec.t_s, rec.gyro_rad_s
    if t is None or w is None or len(rec) < 20:
        return None
    down = -force.mean(axis=0) / np.linalg.norm(force.mean(axis=0))
    e1 = np.cross(down, [1.0, 0.0, 0.0] if abs(down[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(down, e1)
    ok = np.isfinite(field_body).all(axis=1) & np.isfinite(w).all(axis=1) & np.isfinite(t)
    tt, phi = t[ok], np.unwrap(np.arctan2(field_body[ok] @ e2, field_body[ok] @ e1))
    dt = float(np.median(np.diff(tt))) if tt.size > 1 else 0.0
    if not dt > 0:
        return None
    k = int(max(1, min(round(1.0 / dt), tt.size // 4)))
    field_rate = -(phi[k:] - phi[:-k]) / (tt[k:] - tt[:-k])
    gyro_rate = np.convolve(np.asarray(w, dtype=float)[ok] @ down, np.ones(k) / k, mode="valid")[:field_rate.size]
    if field_rate[::k].size < 10:
        return None
    return field_rate[::k], gyro_rate[::k]


def _yaw_bias(field_rate: np.ndarray, gyro_rate: np.ndarray) -> float | None:
    """The gyro's bias about the vertical (rad/s): its yaw rate's mean excess over the field's (``_yaw_rates``) once
    the slope of one against the other is surely positive; None where the turn rate varies too little to tell a bias
    from a slope (the slope not
    ``BIAS_SLOPE_SIGMA`` standard errors above zero): a mirror turns the field the wrong way (slope -1), which no
    bias explains."""
    if not np.std(field_rate) > 0:
        return None
    coef, cov = np.polyfit(field_rate, gyro_rate, 1, cov=True)
    slope = float(coef[0])
    if not slope > BIAS_SLOPE_SIGMA * math.sqrt(max(cov[0, 0], 0.0)):
        return None
    # the sign settled, the bias is the mean difference (the fitted intercept is biased by the slope, which the
    # field rate's noise and soft iron attenuate: 0.58 for 1 in the test's warped turn)
    return float(np.mean(gyro_rate - field_rate))


def _specific_force(turn: Prepared, result: MethodResult) -> np.ndarray:
    """The turn's accelerometer, or where it has none the specific force of a vehicle standing in the fit's level
    frame (turn-only's; else the sensor's z axis down, as the methods assume without an accelerometer)."""
    rec = turn.recording
    if rec.accel_mps2 is not None:
        return np.asarray(rec.accel_mps2, dtype=float)
    down = np.asarray(result.quality.get("level_frame_down", (0.0, 0.0, 1.0)), dtype=float)
    return np.tile(-9.80665 * down / np.linalg.norm(down), (len(rec), 1))


__all__ = ["NO_GYRO_NOTE", "check_turn_handedness"]
