"""Turn-only's checks of what it fitted: a given z gain against the turn's own horizontal scale, and whether the
fit is soft iron in Earth's field at all (moved out of ``turn_only``)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ..core.errors import FitRefused
from ..core.limits import EARTH_FIELD_UT
from ..estimators.gravity import Prepared, TurnGravity
from ..geometry.solvers import ellipse_fit_2d
from .steps import LEVEL_MAX_TILT_DEG, MAX_SCALE_RATIO, Bench

#: how far a given z gain (--gain) may differ from the gain the turn's own horizontal ellipse shows before
#: turn-only refuses it (relative, on top of the turn's horizontal scale spread). Derivation: the per-axis
#: sensitivity tolerance of real magnetometers is typically +-5..10 % of nominal (datasheet "sensitivity
#: tolerance"; the paper's own Table 1 has z 7 % above x), and a vehicle's soft iron / shielding changes the
#: horizontal scale the turn sees by a few % more, so up to ~20 % is physics; a wrong gain is a factor: a range
#: setting (2x, 4x), milligauss or gauss for uT (10x, 100x).
GAIN_MISMATCH_REFUSE = 0.20
#: above this (but within the refusal tolerance) the disagreement is reported as a warning with both numbers
GAIN_MISMATCH_WARN = 0.10

#: turn-only warns when the field its fit sees differs from the model's total field by more than this (relative):
#: more than local anomalies and a vehicle's soft iron usually explain, so most likely a wrong --units, a shielded or
#: steel-enclosed sensor or a gain error, any of which W silently absorbs by scaling the readings to the model's F
#: (``compasscal heading`` warns at 5 % for a calibration's field strength against the model)
FIELD_MISMATCH_WARN = 0.20


def _sig3(x: float) -> str:
    """Three significant figures, trailing zeros kept (9.00, 0.00420: a gauss sensor's gain is not 0.00)."""
    return f"{x:.3g}" if abs(x) >= 100 else f"{x:#.3g}"


def check_gain(gain: float, W_h: np.ndarray, F_uT: float, Z_uT: float, units: str) -> dict:
    """Compare a given z gain (raw units per uT) with the gain of the turn's horizontal ellipse (``W_h``: the 2x2
    horizontal block of its W, per |B|, fitted isotropic, without the gain: a fit with a wrong gain bends it towards
    the gain, referee 2: 1.25 quoted for a true 9.0); refuse (FitRefused) a disagreement beyond
    ``GAIN_MISMATCH_REFUSE`` plus the horizontal spread, warn beyond ``GAIN_MISMATCH_WARN``. The Z offset moves by
    -Z (gain - horizontal gain)."""
    hs = np.sort(1.0 / np.linalg.eigvalsh(W_h))   # the principal scales, raw units per |B|
    spread = float(abs(hs[1] - hs[0]) / (hs[1] + hs[0]))
    h_gain = float(math.sqrt(hs[0] * hs[1]) / F_uT)
    ratio = gain / h_gain
    mismatch = math.exp(abs(math.log(ratio))) - 1.0   # symmetric: 2x too large and 2x too small both give 100 %
    tol = GAIN_MISMATCH_REFUSE + spread
    shift = -Z_uT * (gain - h_gain)   # Z offset = mean(m_z) - Z gain
    both = (f"--gain {gain:g} {units}/uT against the turn's horizontal scale {_sig3(h_gain)} {units}/uT (ellipse axes "
            f"{_sig3(hs[0] / F_uT)} and {_sig3(hs[1] / F_uT)}): {ratio:.2f}x, {100 * mismatch:.0f}% apart")
    info: dict[str, Any] = {"gain": float(gain), "horizontal_gain": h_gain, "ratio": float(ratio), "mismatch_rel": mismatch,
            "tolerance_rel": tol, "z_offset_shift": float(shift), "warning": None}
    if mismatch > tol:
        raise FitRefused(f"method turn-only: {both}, beyond the {100 * tol:.0f}% that a real sensor's z-vs-horizontal "
                         f"gain tolerance and the vehicle's soft iron explain; it would move the Z offset by "
                         f"{shift:+.0f} {units}. Check the gain's units (per uT, not per gauss or milligauss: 1 G = "
                         "100 uT, 1 mG = 0.1 uT) and the sensor's range setting; or leave --gain out (z scale = the "
                         "horizontal one), or add --bench for the z scale (tilt-aware)")
    if mismatch > GAIN_MISMATCH_WARN:
        info["warning"] = (f"turn-only: {both}; the Z offset rests on the given gain ({shift:+.0f} {units} against "
                           "assuming the horizontal scale): check it against the datasheet")
    return info


def not_level_turn(rms: float, limit: float, has_accelerometer: bool) -> str:
    """The refusal of a turn whose readings do not lie on one horizontal ellipse (rms residual ``rms`` of its radius,
    above ``limit``), naming what works: with an accelerometer, a sensor tumbled through many orientations is
    ``calibrate``'s; without one, a vehicle that banks or pitches (a survey aircraft's fluxgate: ``calibrate``
    refuses its yaw-dominated coverage) needs its attitude logged, which ``flight`` fits against the field model."""
    head = (f"method turn-only: the turn's readings do not lie on one horizontal ellipse (rms residual "
            f"{100 * rms:.1f} % of its radius, above {100 * limit:.0f} %): not a level turn")
    if has_accelerometer:
        return (head + " (the sensor tilted or tumbled, or the field changed during the turn); for a recording "
                "turned through many orientations use `compasscal calibrate`, else record the turn again on level "
                "ground away from steel")
    return (head + " (the vehicle rolled or pitched during the turn, as an aircraft banks, or the field changed), "
            "and without an accelerometer turn-only cannot take the tilt out. What works: log the vehicle's attitude "
            "(roll, pitch, yaw from its INS/AHRS) with the magnetometer and run `compasscal flight LOG.csv --lat DEG "
            "--lon DEG --date YYYY-MM-DD -o cal.json` (CSV columns t, mx, my, mz, roll, pitch, yaw in deg); or "
            "record a level turn for turn-only (a circle on level ground, or only the wings-level parts of the "
            "recording if they cover every heading)")


#: without an accelerometer a turn's samples that roll or pitch (an aircraft banking for a moment) leave the level
#: turn's ellipse by about Z sin(roll): they are left out when the residual has heavy tails -- its rms more than
#: LEVEL_PART_TAILS times its robust spread (1.4826 MAD; a Gaussian's ratio is 1) -- beyond LEVEL_PART_SIGMA robust
#: sigmas (a Gaussian's share beyond it: 6e-5), keeping at least LEVEL_PART_MIN_SHARE of the samples. Set on
#: simulated turns (tests/vehicle/test_turn_only_no_accelerometer.py): no recording without accelerometer is in the
#: tuning set
LEVEL_PART_TAILS = 2.0
LEVEL_PART_SIGMA = 4.0
LEVEL_PART_MIN_SHARE = 0.5


def level_part(turn: Prepared, grav: TurnGravity, warnings: list[str]) -> tuple[Prepared, TurnGravity]:
    """Without an accelerometer, the samples of the turn that lie on one level ellipse (the rest rolled or pitched,
    constants above), the fit's ellipse refitted on them until the set holds; unchanged when the residual has no
    heavy tails or too few samples would stay. The count left out goes into ``grav.info`` and ``warnings``."""
    u = turn.mag @ grav.frame.T
    finite = np.isfinite(u).all(axis=1)
    keep = finite.copy()
    for _ in range(10):
        c, A, _, _ = ellipse_fit_2d(u[keep, :2])
        r = np.linalg.norm((u[:, :2] - c) @ A, axis=1) - 1.0
        med = float(np.median(r[keep]))
        spread = 1.4826 * float(np.median(np.abs(r[keep] - med)))
        if keep.all() and not math.sqrt(float(np.mean((r[keep] - med) ** 2))) > LEVEL_PART_TAILS * spread:
            return turn, grav
        new = finite & (np.abs(r - med) <= LEVEL_PART_SIGMA * spread)
        if new.sum() < LEVEL_PART_MIN_SHARE * finite.sum():
            return turn, grav
        if np.array_equal(new, keep):
            break
        keep = new
    dropped = int(finite.sum() - keep.sum())
    warnings.append(f"turn-only: no accelerometer: {dropped} of {int(finite.sum())} samples "
                    f"({100.0 * dropped / finite.sum():.1f} %) lie off the level turn's ellipse (beyond "
                    f"{LEVEL_PART_SIGMA:g} robust sigma: the vehicle rolled or pitched) and are left out of the fit")
    rows = np.flatnonzero(keep)
    part = replace(turn, recording=turn.recording.select(rows), static=turn.static[rows],
                   down=None if turn.down is None else turn.down[rows])
    return part, replace(grav, down=grav.down[rows], info=dict(grav.info, level_part_samples_left_out=dropped))


def plausibility(hs, Wn, to_ut, F_uT, units, warnings) -> tuple[float, float]:
    """Step 4: refuse what is not soft iron or not Earth's field; (scale ratio, field the fit sees in raw units)."""
    ratio = float(hs[1] / hs[0])
    if ratio > MAX_SCALE_RATIO:
        raise FitRefused(f"method turn-only: implausible fit: the horizontal scales differ {ratio:.1f}x "
                         f"({hs[0]:.3g}, {hs[1]:.3g} {units} per |B|; more than {MAX_SCALE_RATIO:g}x is not "
                         "soft iron): drive slow, complete circles on level ground, away from steel and traffic")
    R_raw = float(np.linalg.det(Wn) ** (-1.0 / 3.0))
    if to_ut is not None and not EARTH_FIELD_UT[0] <= R_raw * to_ut <= EARTH_FIELD_UT[1]:
        raise FitRefused(f"method turn-only: implausible field strength {R_raw * to_ut:.1f} uT seen by the fit "
                         f"(Earth's field is {EARTH_FIELD_UT[0]:g}-{EARTH_FIELD_UT[1]:g} uT): check --units, or move "
                         "the compass away from the vehicle's steel")
    if to_ut is not None and abs(R_raw * to_ut / F_uT - 1.0) > FIELD_MISMATCH_WARN:
        # W scales what the fit sees to the model's F: a large factor is a unit, shielding or gain problem, not a fit
        warnings.append(f"turn-only: the field the fit sees, {R_raw * to_ut:.1f} uT, differs from the model's total "
                        f"field F {F_uT:.2f} uT by {100 * (R_raw * to_ut / F_uT - 1.0):+.0f} % (more than "
                        f"{100 * FIELD_MISMATCH_WARN:.0f} %), so W scales the readings by {F_uT / (R_raw * to_ut):.2f}: "
                        "check --units, a sensor shielded or surrounded by steel, or a sensor gain error")
    return ratio, R_raw


def check_turn_scale(method: str, radius: float, bench: Bench, inclination_deg: float | None,
                     inclination_source: str, tilt_deg: float | None) -> tuple[dict[str, Any], str | None]:
    """The turn's horizontal circle (``radius``, in the bench's calibrated units) against the horizontal field the
    bench implies, F cos(dip): the same sensor, so they differ only by the vehicle's soft iron and the ground's
    slope; a gain, range or unit change between the recordings scales the circle, which the paper's fit takes as
    it comes (referee 2: a turn read x0.5 was accepted at 0.03 deg predicted, 14 deg wrong). The tolerance is
    ``check_gain``'s (``GAIN_MISMATCH_*``: the sensor's axis tolerance does not enter here, so it is generous)
    beyond the band the turn's tilt moves the circle in: a slope t tips the sensor's plane, which sees the vertical
    field's share, radius F cos(dip +- t) (``_slope_band``; ``tilt_deg``: the turn's largest; None without an
    accelerometer: the slope the methods assume at most).
    Without a dip (``inclination_deg`` None) only the total field bounds the circle. FitRefused beyond the
    refusal tolerance; (figures, a warning or None) below it."""
    F, u = bench.field_strength, bench.units
    if inclination_deg is None:
        info: dict[str, Any] = {"radius_over_field": radius / F}
        if radius <= F * (1.0 + GAIN_MISMATCH_REFUSE):
            return info, None
        raise FitRefused(f"method {method}: the turn's circle radius {radius:.1f} {u} is {radius / F:.2f}x the "
                         f"bench's total field {F:.1f} {u}, and the horizontal field cannot exceed it: the turn was "
                         "recorded with another gain, range setting or unit than the bench; record both with the same "
                         "sensor settings (or give the bench's accelerometer for the dip check)")
    H = F * math.cos(math.radians(inclination_deg))
    ratio = radius / H
    lo, hi, t = _slope_band(inclination_deg, tilt_deg)
    # how far outside the band the slope allows (0 inside it), symmetric: x2 and x0.5 beyond it alike
    mismatch = lo / ratio - 1.0 if ratio < lo else (ratio / hi - 1.0 if ratio > hi else 0.0)
    info = {"ratio": ratio, "band": (lo, hi), "slope_deg": t, "slope_assumed": tilt_deg is None,
            "mismatch_rel": mismatch, "warn_rel": GAIN_MISMATCH_WARN, "tolerance_rel": GAIN_MISMATCH_REFUSE,
            "horizontal_field": H}
    slope = (f"the {t:.1f} deg the methods assume at most without an accelerometer" if tilt_deg is None else
             f"the turn's {t:.1f} deg")
    both = (f"the turn's circle radius {radius:.1f} {u} against the horizontal field the bench implies, F cos(dip) = "
            f"{H:.1f} {u} (dip {inclination_deg:.1f} deg from {inclination_source}): {ratio:.2f}x, outside the "
            f"{lo:.2f}..{hi:.2f}x a ground slope up to {slope} allows by {100 * mismatch:.0f}%")
    if mismatch > GAIN_MISMATCH_REFUSE:
        raise FitRefused(f"method {method}: {both}, beyond the {100 * GAIN_MISMATCH_REFUSE:.0f}% the vehicle's soft "
                         "iron explains: the turn was recorded with another gain, range setting or unit than the bench "
                         "(record both with the same sensor settings), or the compass sits among steel")
    if mismatch > GAIN_MISMATCH_WARN:
        return info, f"method {method}: {both}: the vehicle's soft iron or a changed sensor gain, which it ignores"
    return info, None


def _slope_band(inclination_deg: float, tilt_deg: float | None) -> tuple[float, float, float]:
    """The circle radius over F cos(dip) a level-mounted sensor sees on ground sloping up to t (exact, not first
    order: the sensor's plane then makes I - t .. I + t with the field, radius F cos of that, capped at F and 0),
    t the turn's largest tilt, or without an accelerometer the slope the methods assume at most
    (``LEVEL_MAX_TILT_DEG``)."""
    t = LEVEL_MAX_TILT_DEG if tilt_deg is None else abs(tilt_deg)
    I = abs(inclination_deg)
    c = math.cos(math.radians(I))
    return (max(math.cos(math.radians(min(I + t, 90.0))), 0.0) / c,
            math.cos(math.radians(max(I - t, 0.0))) / c, t)


__all__ = ["check_turn_scale", "GAIN_MISMATCH_REFUSE", "GAIN_MISMATCH_WARN", "FIELD_MISMATCH_WARN", "check_gain",
           "not_level_turn", "level_part", "LEVEL_PART_SIGMA", "plausibility"]
