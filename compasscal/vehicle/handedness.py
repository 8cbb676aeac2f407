"""The turn's handedness: a magnetometer read mirrored (two columns swapped, one axis negated) turns its heading the
other way round while the vehicle turns, which no fit of a turn sees (the mirrored ellipse is as good an ellipse),
so every heading comes out wrong (referee 2: turn-only with mx/my swapped, 0.11 deg predicted, 90-180 deg wrong).
A gyro in the turn tells: the calibrated field must turn in the body as the gyro says. A turn about the vertical
checks the horizontal axes only: the z axis's sign (a mirror in z) turns the heading alike and is not checked
here (``z_sign`` holds the mounted recordings' z against the bench's where the vehicle tilts).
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
from ..geometry.attitude import wrap180
from ..geometry.heading import heading_from_accel, measured_dip_deg
from ..heading.conventions import (DIP_AGREE_DEG, HEADING_AGAINST_GYRO, accel_kept, check_conventions,
                                   gyro_disagreement, heading_rate, not_checked, unexplained_gyro)
from ..pipeline.kinematic import gyro_agreement
from ..pipeline.residual_correlation import newey_west_meat
from .common import MethodResult
from .steps import STEP_NAMES, Bench

#: why the handedness goes unchecked without a usable gyro: nothing else in the recordings can tell a mirror
_UNCHECKED = ("so the magnetometer's handedness is not checked: a magnetometer read mirrored (two columns swapped or "
              "one axis of the wrong sign) fits as well and turns every heading the wrong way round; check --columns / "
              "--axes against the sensor's datasheet, or log the gyro with the turn")
NO_GYRO_NOTE = f"{STEP_NAMES['turn']} has no gyro, {_UNCHECKED}"
#: how sure (standard errors) the slope of the gyro's yaw rate against the field's turn rate must be of its sign to
#: decide the turn's sense whatever the gyro's bias: a right turn has slope +1, a mirror -1 (the field turns the other
#: way round), and a bias shifts the intercept only. The error is Newey-West's over disjoint windows and the bound the
#: t quantile (n - 2 dof) of a normal's 5 sigma, a two-sided chance of 5.7e-7 were the slope noise. Simulated
#: (tests/vehicle/test_vehicle_handedness.py, seeds 0-5, right and mirrored): at one rate the slope is noise, |z| <= 1.7
#: in 12 turns; at a rate varying 0.5-1.5x, |z| 5.7-13.7 against a bound of 5.2 (162 windows). OLS's error over windows
#: sharing end points claimed 17-26 there. The real car (vn100, 21 windows) has z 5.1 against 7.4: the slope leaves it
#: to the heading's check (right turn accepted, mirror refused at 0.98x the field's rate).
BIAS_SLOPE_SIGMA = 5.0
#: a turn at one rate cannot tell a mirror from a gyro bias: the gyro reads w + b against the field's -w (mirror) or
#: +w (right turn), so a right turn with bias b is a mirror's with bias b + 2w. Refused there only where the mirror
#: needs no bias at all: the gyro's mean rate is the field's within this share, the gyro's scale-factor tolerance
#: (MEMS datasheets, e.g. MPU-6050: +-3 %) and 3 standard deviations of the ratio's noise on simulation (0.4 %, seeds 0-5: the
#: field's rate telescopes over a turn, so its mean is as good as the turn's end points). A right turn is then refused
#: only with a bias within 4 % of the turn rate of -2 turn rates (-0.1 rad/s at 3 deg/s is 8 % off: a note).
MIRROR_RATE_TOL = 0.03 + 3 * 0.004
#: a window's time span may differ from k sample steps by this share before it is dropped (a stalled or jumping clock)
_SPAN_TOL = 0.5
#: without a site, a known true heading of the vehicle-level pose tells a field read negated (every recording read
#: mirrored: the bench fits the rotation nearest the mirror, 180 deg, and the field comes out negated, its heading
#: 180 deg off) from the declination, which is unknown there but bounded: wherever the true dip is within 70 deg the
#: WMM's declination is within ``REFERENCE_DECLINATION_MAX_DEG`` over the model's whole span (WMM2025 on a 0.5-deg
#: grid: 79.2 deg in 2025.0, 80.5 in 2029.95; tests/vehicle/test_vehicle_handedness.py checks it on the model), and
#: the measured dip, off by a degree or two, is gated 2 deg inside that (reviewer rev6: 70 on the measured dip and 80
#: in 2026.9 only left no margin). Beyond that dip (70-75 deg, near the magnetic poles) the declination takes any
#: value and nothing tells.
REFERENCE_DIP_MARGIN_DEG = 2.0
REFERENCE_DIP_MAX_DEG = 70.0 - REFERENCE_DIP_MARGIN_DEG
REFERENCE_DECLINATION_MAX_DEG = 81.0
#: the pose's true minus magnetic heading beyond this is no declination: a right field implies at most the largest
#: declination, a negated one at least 180 deg less it; 90 is half way, 9 deg either side for the heading's own error
REFERENCE_REFUSE_DEG = 90.0


def check_turn_handedness(turn: Prepared | None, result: MethodResult) -> list[str]:
    """Refuse (InputError, one line naming the mirror and the fix) a turn whose gyro turns against the field
    ``result`` calibrates; else the notes: no gyro (not checked), or the check could not judge. A turn about the
    vertical cannot check the z axis's sign: negating z leaves the horizontal field turning the same way.
    Where the turn rate varies, the sign of the slope of the gyro's yaw rate against the field's decides whatever the
    gyro's bias (``_turn_sense``); at one rate, a heading turning against the gyro is refused only where the gyro's
    rate is the field's (a mirror with an unbiased gyro), else said unchecked."""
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
    against = bool(problems) and problems[0].startswith(HEADING_AGAINST_GYRO)
    rates = _yaw_rates(rec, field_body, force)
    sense = None if rates is None else _turn_sense(*rates[:2])
    if sense is not None and sense[0] < 0:
        _refuse_mirror(result, rec, f"{HEADING_AGAINST_GYRO}: the faster the gyro turns, the slower the field "
                                    f"does (slope {sense[0]:+.2f} +- {sense[1]:.2f}, a mirror's is -1 whatever the "
                                    "gyro's bias, a right turn's +1)")
    if sense is not None and against:
        assert rates is not None
        bias = float(np.mean(rates[1] - rates[0]))
        return [f"{STEP_NAMES['turn']}: the gyro's yaw rate agrees with the magnetometer's heading once its bias of "
                f"{np.degrees(bias):+.2f} deg/s about the vertical (the mean difference of the two rates, the slope "
                f"of one against the other {sense[0]:+.2f} +- {sense[1]:.2f}) is removed: calibrate the gyro's bias"]
    if against:
        if rates is not None:
            # one turn rate: a mirror with an unbiased gyro turns as fast as the field, a bias b leaves |b| - rate;
            # the total angles, so that no one window's rate weighs more than its time
            with np.errstate(divide="ignore", invalid="ignore"):
                size = float(np.sum(np.abs(rates[1]) * rates[2]) / np.sum(np.abs(rates[0]) * rates[2]))
            if not math.isfinite(size):
                return [f"{STEP_NAMES['turn']}: {problems[0]}, but the gyro's turn against the field's cannot be "
                        f"measured (the field did not turn, or the time stamps do not advance), {_UNCHECKED}"]
            if abs(size - 1.0) > MIRROR_RATE_TOL:
                return [f"{STEP_NAMES['turn']}: {problems[0]}, but at {size:.2f} times the field's rate, not as fast "
                        f"as a mirror would (1 within {MIRROR_RATE_TOL:.0%}): a gyro bias above the turn rate or a "
                        f"mirror with a biased gyro, which a turn at one rate cannot tell apart; calibrate the gyro's "
                        f"bias or vary the turn rate (stand still a while), {_UNCHECKED}"]
            problems[0] += (f", as fast as the field turns ({size:.2f} times): a mirror, unless the gyro's bias is "
                            "twice the turn rate against it (calibrate the gyro's bias)")
        _refuse_mirror(result, rec, problems[0])
    if not judged and sense is None:
        return [f"{STEP_NAMES['turn']}: the gyro turned too little or too few samples are usable, {_UNCHECKED}"]
    return [f"{STEP_NAMES['turn']}: {line}" for line in problems]


def _refuse_mirror(result: MethodResult, rec, finding: str) -> None:
    raise InputError(f"method {result.method}: {STEP_NAMES['turn']}: {finding}. Read mirrored, every heading "
                     "turns the wrong way round: if two magnetometer columns are swapped give them in order "
                     "(--columns mx,my,mz,...), if one axis has the wrong sign negate it (--axes, the '!' accepts "
                     "a mirror); if instead the gyro's (the IMU's) axes were mapped wrongly, fix --accel-axes, "
                     f"not the magnetometer. {accel_kept(rec)}")


def _yaw_rates(rec, field_body: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The rate the field turns in the body about the vertical (the other way round: the body's rate), the raw
    gyro's yaw rate (rad/s) and each window's duration (s), over disjoint ~1 s windows (no end point shared, so the
    noise of one does not come back negated in the next); None where too short. A window whose time stalled or
    jumped (its span not within ``_SPAN_TOL`` of k steps) is dropped, as is any rate not finite: a stalled clock
    made the field's rate infinite and the check accept a mirror (reviewer: 40 samples at one time stamp)."""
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
    k = int(max(2, min(round(1.0 / dt) + 1, tt.size // 10)))
    n = tt.size // k
    first, last = np.arange(n) * k, np.arange(n) * k + k - 1
    span_s = tt[last] - tt[first]
    with np.errstate(divide="ignore", invalid="ignore"):
        field_rate = -(phi[last] - phi[first]) / span_s
    gyro_rate = (np.asarray(w, dtype=float)[ok] @ down)[:n * k].reshape(n, k).mean(axis=1)
    keep = ((np.abs(span_s / ((k - 1) * dt) - 1.0) <= _SPAN_TOL) & np.isfinite(field_rate)
            & np.isfinite(gyro_rate))
    if np.count_nonzero(keep) < 10:
        return None
    return field_rate[keep], gyro_rate[keep], span_s[keep]


def _turn_sense(field_rate: np.ndarray, gyro_rate: np.ndarray, span_s: np.ndarray | None = None
                ) -> tuple[float, float] | None:
    """The slope of the gyro's yaw rate against the field's turn rate (``_yaw_rates``) and its Newey-West standard
    error, where its sign is sure (``BIAS_SLOPE_SIGMA``, as a t quantile for the windows there are); None where the
    turn rate varies too little to tell a bias from a slope. A bias moves the intercept only; a mirror turns the
    field the wrong way (slope -1), which no bias explains. The residuals of a drive are autocorrelated (a real car,
    0.63 and 0.48 at lags 1 and 2), which OLS's error ignores (z 7.9 there against Newey-West's 5.3).
    (Noise in the field's rate attenuates the slope, 0.6-0.7 for 1 in the test's warped turn: its sign is kept.)"""
    n = field_rate.size
    if n < 10 or not np.std(field_rate) > 0:
        return None
    design = np.column_stack([field_rate, np.ones(n)])
    coef, *_ = np.linalg.lstsq(design, gyro_rate, rcond=None)
    score = design * (gyro_rate - design @ coef)[:, None]
    meat = newey_west_meat(score)   # Newey and West's (1994) rule of thumb, as the residual's correlation takes it
    bread = np.linalg.inv(design.T @ design)
    slope, std = float(coef[0]), math.sqrt(max(float((bread @ meat @ bread)[0, 0]), 0.0))
    from scipy.special import stdtrit   # here: importing scipy.special costs 0.3-0.7 s of start-up (issue 23)

    sure = float(stdtrit(n - 2, 1.0 - 0.5 * math.erfc(BIAS_SLOPE_SIGMA / math.sqrt(2.0))))
    return (slope, std) if abs(slope) > sure * std else None




def check_dip_sign(preps: dict[str, Prepared | None], result: MethodResult, inclination_deg: float | None,
                   bench: Bench | None = None) -> list[str]:
    """Refuse (InputError, calibrate's dip-sign check) a calibration in the accelerometer's frame whose field dips
    against the site's model inclination on a mounted recording (the turn, the vehicle-level pose). Every recording
    read mirrored alike (the bench too) is fitted by the bench as the rotation nearest the mirror, 180 deg, with the
    dip reversed: the field comes out negated, which turns with the gyro as the true field does (no turn sees it)
    and puts every heading 180 deg off (paper, tilt-aware, known-heading accepted it so); known-heading's offset
    then makes its one pose dip right, so the bench's own fit (``bench``, in its frame) is checked first.
    Also refused: a mounted recording whose dip strays over ``DIP_AGREE_DEG`` from the model where the bench's agrees
    (the site is right, so that recording was read wrongly: a turn with z negated gave a z offset of -738 against
    -43.5 and 63.5 deg of heading error, said only in a dropped warning). Without a site the bench's dip stands in
    for the model's: the same sensor at the same place, so a mounted recording's dip more than ``DIP_AGREE_DEG`` from
    it is refused alike (referee: a turn with z negated, +77 against the bench's +59.5, was accepted at 1.97 deg
    predicted with ~67 deg left, said only in a warning). Else calibrate's warnings, as notes."""
    fits = [] if bench is None or bench.frame != "accelerometer" else [("bench", bench.offset, bench.matrix)]
    if result.frame == "accelerometer":
        fits += [(key, result.offset, result.matrix) for key in ("turn", "vehicle_level")]
    notes: list[str] = []
    dips: dict[str, float] = {}
    for key, offset, matrix in fits:
        prep = preps.get(key)
        if prep is None or prep.recording.accel_mps2 is None:
            continue
        rec = replace(prep.recording, gyro_rad_s=None)   # the gyro is the turn check's: the dip's sign alone here
        field_body = (np.asarray(rec.mag, dtype=float) - offset) @ matrix.T
        if inclination_deg is not None:
            try:
                warned = check_conventions(rec, field_body=field_body, expected_inclination_deg=inclination_deg)
            except InputError as err:
                raise InputError(f"method {result.method}: {STEP_NAMES[key]}: {err}; or every recording was read "
                                 "mirrored (two magnetometer columns swapped: --columns; one axis negated: --axes)"
                                 ) from None
            notes += [f"{STEP_NAMES[key]}: {line}" for line in warned]
        dip = measured_dip_deg(field_body, np.asarray(rec.accel_mps2, dtype=float))
        if np.any(np.isfinite(dip)):
            dips[key] = float(np.nanmedian(dip))
    if "bench" not in dips:
        return notes
    if inclination_deg is None:
        reference, against = dips["bench"], f"the bench's {dips['bench']:+.1f} deg"
        why = " (no site: the bench is the same sensor at the same place), so"
    elif abs(dips["bench"] - inclination_deg) <= DIP_AGREE_DEG:
        reference, against = inclination_deg, f"the model inclination {inclination_deg:+.1f} deg"
        why = f" where the bench's ({dips['bench']:+.1f} deg) agrees, so the site is right and"
    else:
        return notes
    for key in ("turn", "vehicle_level"):
        if key in dips and abs(dips[key] - reference) > DIP_AGREE_DEG:
            raise InputError(
                f"method {result.method}: {STEP_NAMES[key]}: the measured dip {dips[key]:+.1f} deg differs from "
                f"{against} by more than {DIP_AGREE_DEG:g} deg{why} the turn (whose fit it is read with) or this "
                "recording was read wrongly: a magnetometer axis of the wrong sign (negate it: --axes, e.g. z as -z), "
                "columns swapped (--columns), or a recording of another sensor or mount")
    return notes


def check_reference_heading(pose: Prepared | None, result: MethodResult, heading_deg: float | None) -> list[str]:
    """Without a site: refuse (InputError, one line naming the fix) a calibration whose field in the vehicle-level
    pose (``pose``) points further from the known true heading ``heading_deg`` than any declination can be where the
    pose's dip is (``REFERENCE_*``): the field was read negated (every recording mirrored), or the heading is off by
    180 deg. Where the dip is too steep to bound the declination, a note that nothing checked it; no pose or no
    heading: nothing (the bench's own note stands)."""
    if pose is None or heading_deg is None:
        return []
    field_body = (np.asarray(pose.recording.mag, dtype=float) - result.offset) @ result.matrix.T
    force = _specific_force(pose, result)
    dip = float(np.nanmedian(measured_dip_deg(field_body, force)))
    magnetic = heading_from_accel(field_body, force).heading_deg
    ok = np.isfinite(magnetic)
    if not ok.any() or not math.isfinite(dip):
        return []
    mean_magnetic = math.degrees(float(np.angle(np.mean(np.exp(1j * np.radians(magnetic[ok]))))))
    implied = float(wrap180(heading_deg - mean_magnetic))    # the declination this calibration implies
    where = STEP_NAMES["vehicle_level"]
    if abs(dip) > REFERENCE_DIP_MAX_DEG:
        return [f"{where}: the dip {dip:+.1f} deg is steeper than {REFERENCE_DIP_MAX_DEG:g} deg, where the declination "
                f"can be anything: the --heading given ({heading_deg:.1f} deg) cannot check the magnetometer's "
                "handedness without a site (give --lat/--lon)"]
    if abs(implied) > REFERENCE_REFUSE_DEG:
        raise InputError(
            f"method {result.method}: {where}: the calibrated field points {mean_magnetic % 360:.1f} deg magnetic "
            f"where --heading gives {heading_deg:.1f} deg true, {implied:+.1f} deg apart: no declination is that large "
            f"where the dip is {abs(dip):.0f} deg (at most {REFERENCE_DECLINATION_MAX_DEG:g} deg within "
            f"{REFERENCE_DIP_MAX_DEG:g} deg of dip), so the field came out negated: every recording was read mirrored "
            "(two magnetometer columns swapped: give them in order, --columns mx,my,mz,...; one axis negated: "
            "--axes), the sensor is mounted turned in yaw against the vehicle (map its axes to the vehicle's: "
            "--axes), or --heading is 180 deg off; --lat/--lon would check the dip's sign too")
    return []


def _specific_force(turn: Prepared, result: MethodResult) -> np.ndarray:
    """The recording's (``turn``'s) accelerometer, or where it has none the specific force of a vehicle standing in
    the fit's level frame (turn-only's; else the sensor's z axis down, as the methods assume without one)."""
    rec = turn.recording
    if rec.accel_mps2 is not None:
        return np.asarray(rec.accel_mps2, dtype=float)
    down = np.asarray(result.quality.get("level_frame_down", (0.0, 0.0, 1.0)), dtype=float)
    return np.tile(-9.80665 * down / np.linalg.norm(down), (len(rec), 1))


__all__ = ["NO_GYRO_NOTE", "REFERENCE_DECLINATION_MAX_DEG", "REFERENCE_DIP_MARGIN_DEG", "REFERENCE_DIP_MAX_DEG",
           "check_dip_sign", "check_reference_heading", "check_turn_handedness"]
