"""``run_flight``: read a flight log, fit each requested compass, compare the compasses, build calibration files."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..data.calibration import Calibration, CalibrationQuality, Frame
from ..data.recording import require_plausible_magnitude
from ..core.errors import CompassCalError, FitRefused, InputError
from ..core.firmware import (ROTATION_PART_FROM, carried_frames, custom_rotation, dropped_frame, px4_board_label,
                             rotation_fate)
from ..data.provenance import ardupilot_extern_parameter, ardupilot_parameter_slot
from ..core.arrays import median
from ..core.limits import MAX_HEADING_ERROR_DEG
from ..io import resample
from ..quality.verdict import compass_consistency
from ..core.units import convert_field
from .choice import ModelScore
from .checks import check_options, without_disturbed
from .fit import FlightFit, FlightSamples, prepare_samples
from .inputs import FlightLog, flight_provenance, read_flight
from .lag import lag_costs_deg, lag_determined
from .orientation import EnumOnly, EnumSnap, FirmwareFrame
from .rotation_left import (ROTATION_PART, export_left, given_model_left, rotation_fixes, rotation_left,
                            with_rotation_left)
from .reference import YAW_PRIOR_DEG
from .samples import with_fix
from .still import STILL_VERDICT, StillFit, date_rate_ned, fit_any

#: straight, fast flight for the EKF-yaw check: ground speed above this and course steady
COURSE_MIN_SPEED_M_S = 5.0
COURSE_MAX_TURN_DEG_S = 3.0


class FlightRefused(FitRefused):
    """A flight fit refused on its predicted heading error; ``reason`` holds the figures, ``fit`` and ``samples``
    the refused fit and its samples (for a refusal page's figures), where given."""

    def __init__(self, message: str, reason: dict[str, Any], fit: Any = None, samples: Any = None) -> None:
        super().__init__(message)
        self.reason, self.fit, self.samples = reason, fit, samples


@dataclass
class CompassResult:
    instance: int
    fit: FlightFit
    calibration: Calibration
    samples: FlightSamples
    heading_vs_logged_yaw_deg: dict[str, float]


@dataclass
class FlightResult:
    log: FlightLog
    compasses: dict[int, CompassResult]
    refused: dict[int, str]
    inter_compass: list[dict[str, Any]]
    yaw_reference: dict[str, Any]
    notes: list[str] = field(default_factory=list)

    @property
    def trusted(self) -> int | None:
        """The compass with the lowest held-back residual (in mGauss)."""
        if not self.compasses:
            return None
        return min(self.compasses, key=lambda i: convert_field(self.compasses[i].fit.heldout_rms,
                                                               self.compasses[i].fit.units, "mgauss"))


def _window(samples: FlightSamples, start_s: float | None, end_s: float | None, t0: float) -> FlightSamples:
    if start_s is None and end_s is None:
        return samples
    lo = -np.inf if start_s is None else t0 + start_s
    hi = np.inf if end_s is None else t0 + end_s
    keep = (samples.t_s >= lo) & (samples.t_s <= hi)
    if np.count_nonzero(keep) < 20:
        raise InputError(f"--start/--end leave {np.count_nonzero(keep)} samples; the log spans "
                         f"0-{samples.t_s[-1] - t0:.1f} s")
    return replace(samples, t_s=samples.t_s[keep], raw=samples.raw[keep], field_ned=samples.field_ned[keep],
                   signal=None if samples.signal is None else samples.signal[keep])


def to_calibration(fit: FlightFit, samples: FlightSamples, log: FlightLog, instance: int,
                   rotation_part_from: str = "") -> Calibration:
    """The fit as a compasscal/1 calibration (with the "interference" key when the model has the term);
    ``rotation_part_from``: what its rotation part counts (``core.firmware.ROTATION_PART_FROM``: the default
    export's drop, which export counts itself in its place, or a model the firmware cannot take)."""
    interference = None
    if fit.with_signal:
        per = "per A" if fit.signal_name == "current" else "per unit throttle"
        interference = {"signal": fit.signal_name, "coefficients": fit.coefficients.tolist(),
                        "units": f"{fit.units} {per}"}
    to_mg = convert_field(1.0, fit.units, "mgauss")
    lag_cost, lag_cost_end = lag_costs_deg(samples, fit.lag, fit.fitted_lag_s)
    quality = {
        "heldout_residual_mgauss": fit.heldout_rms * to_mg, "heldout_residual_plain_mgauss": fit.heldout_plain * to_mg,
        "residual_mgauss": fit.residual_rms * to_mg,
        # the form compasscal.geometry.heading reads; the flight fit predicts it for level flight only
        "predicted_heading_error_deg": flight_prediction(fit),
        # the lag as measured (or given), in calibrate's sign (negative: the magnetometer is late, as
        # quality["mag_lag_s"] of a calibrate run); PX4 takes it (EKF2_MAG_DELAY = -1000 mag_lag_s ms); where no
        # firmware does (ArduPilot), lag_heading_error_deg is what it costs at this flight's turn rates
        "mag_lag_s": -fit.lag_s if fit.lag.get("estimated") or fit.lag.get("given") else None,
        # beyond the delay the firmware applies itself (ArduPilot's EKF: fitted at it, see fit_flight): at the
        # estimate and at the end of its interval (estimate +- LAG_INTERVAL_SE jackknife standard errors)
        "lag_heading_error_deg": lag_cost, "lag_heading_error_interval_deg": lag_cost_end,
        "attitude_coverage": fit.coverage, "direction_spread_deg": fit.direction_spread_deg,
        "lag_s": fit.lag_s, "rotation_deg": fit.rotation_deg, "samples": fit.n_samples,
        "models": [{"model": sc.name, "heldout_residual_mgauss": sc.heldout_rms * to_mg,
                    "heldout_residual_plain_mgauss": sc.heldout_plain * to_mg,
                    "insample_residual_mgauss": sc.insample_rms * to_mg, "determined": sc.determined,
                    "reason": sc.reason, **({"firmware_cannot_take": sc.firmware} if sc.firmware else {})}
                   for sc in fit.scores],
    }
    if fit.with_signal:
        quality["interference_std"] = fit.coefficient_std.tolist()
    if fit.lag.get("estimated"):   # its jackknife standard error, and whether the flight determines it
        quality.update(mag_lag_measured_s=-fit.lag_s, mag_lag_std_s=fit.lag.get("std_s"),
                       mag_lag_determined=lag_determined(fit.lag))
    if isinstance(fit, StillFit):   # a flight that barely turned: say what the offsets are, in the file too
        quality.update(verdict=STILL_VERDICT, still_flight=True)
    warnings = list(fit.notes)
    if fit.structure == "rotation" and log.firmware is not None:   # carried exactly (else not chosen): say how
        kind, why_none = custom_rotation(flight_provenance(log, instance))
        how = {"cust_rot": "CUST_ROT_ENABLE: COMPASS_ORIENTn 101 with CUST_ROT1_*",
               "compass_cus": "COMPASS_CUS_ROLL: COMPASS_ORIENTn 100 with COMPASS_CUS_ROLL/PIT/YAW",
               "px4": "CAL_MAGn_ROLL: CAL_MAGn_ROT 100 with CAL_MAGn_ROLL/PITCH/YAW"}.get(kind)
        counted = fit.prediction_parts.get(ROTATION_PART)
        warnings.append((f"the fitted {fit.rotation_deg:.1f} deg rotation is written exactly by `compasscal export "
                         f"--rotation custom`, as custom angles (the log's parameters hold {how}); the default "
                         f"--rotation auto writes the nearest orientation, whose {counted:.2f} deg of heading the "
                         "prediction counts" if counted else
                         f"the fitted {fit.rotation_deg:.1f} deg rotation is written exactly by `compasscal export` "
                         f"with its default --rotation auto, as custom angles (the log's parameters hold {how})")
                        if how else f"the fitted {fit.rotation_deg:.1f} deg rotation is written exactly only as "
                        f"custom angles, which this log's firmware does not take ({why_none}): `compasscal export` "
                        "writes the nearest orientation entry and judges what it drops against --max-heading-error; "
                        f"to carry it exactly, {rotation_fixes(log.firmware)}")
    if samples.residual_mode:
        composed = (" (`compasscal export --format px4` composes it with the log's CAL_MAGn_* into parameters that "
                    "do replace them, where the log records all it needs)" if str(log.firmware) == "px4" else "")
        warnings.append("residual calibration: the log's field was already calibrated onboard; apply this on top of "
                        "the stored calibration, do not replace it" + composed)
    # "signal": the interference signal the fit tested (chosen or not), which export's motor compensation states
    meta = {"flight": {"source": log.source, "format": log.format, "instance": instance, "signal": samples.signal_name,
                       "attitude_source": log.attitude_source, "residual_mode": samples.residual_mode,
                       "orientation_zyx_deg": fit.orientation["euler_zyx_deg"],
                       "orientation_changed": fit.orientation["changed"],
                       **({ROTATION_PART_FROM: rotation_part_from} if rotation_part_from else {})},
            "input_axes": {"mag": "frd", "accel": "frd"},
            # which compass (firmware, instance, device id) and what its readings had been through, for export
            "provenance": flight_provenance(log, instance)}
    finite = None if samples.signal is None else samples.signal[np.isfinite(samples.signal)]
    if finite is not None and finite.size:   # the signal's range, which export's motor compensation rule states
        meta["provenance"]["signal_range"] = {"signal": samples.signal_name, "min": float(finite.min()),
                                              "max": float(finite.max())}
    frame = "accelerometer" if fit.structure == "rotation" or fit.orientation["changed"] else "sensor"
    return Calibration(offset=fit.offset, matrix=fit.W, field_strength=fit.field_strength, units=fit.units,
                       model=f"flight-{fit.structure}", quality=CalibrationQuality.from_dict(quality),
                       frame=Frame(frame), covariance=fit.covariance,
                       warnings=tuple(warnings), metadata=meta, interference=interference)


def flight_prediction(fit: FlightFit) -> dict[str, Any]:
    """The predicted heading error of a flight fit, level flight: from the recording -- the parameter covariance,
    whose jackknife over time blocks carries the logged attitude's wandering error and the residuals' correlation
    -- and, apart and not counted, the assumed mean error of the logged yaw, which level flight cannot tell from a
    mounting rotation about the vertical (the EKF fused the old calibration; banked flight can, where the yaw-wander
    fit is kept); where the flight shows a mounting rotation the firmware cannot carry, its part (``ROTATION_PART``,
    ``with_rotation_left``) is in ``level`` and not in ``level_from_parameters``. A still fit (``still.StillFit``): its
    assumed terms (field model, assumed date, logged tilt and yaw), the offsets' errors at the one attitude flown."""
    if isinstance(fit, StillFit):
        return {"level": fit.predicted_heading_error_deg, "tilt30": None,
                "level_from_parameters": fit.predicted_heading_error_deg, "assumed": fit.assumed}
    rotated = fit.structure == "rotation"
    term = ("the mean error of the logged yaw (the attitude reference), which maps into the fitted rotation about the "
            "vertical" if rotated else
            f"the mean error of the logged yaw (the attitude reference) would map into a rotation about the vertical, "
            f"which the {fit.structure} model does not fit: it leaves the heading unmoved to first order (the "
            "symmetric part it fits takes none of a small rotation; the rest stays in the residual)")
    # the parameters' part: the whole figure but the mounting rotation the firmware cannot carry (with_rotation_left)
    left = fit.prediction_parts.get(ROTATION_PART, 0.0)
    return {"level": fit.predicted_heading_error_deg, "tilt30": None,
            "level_from_parameters": float(np.sqrt(max(fit.predicted_heading_error_deg ** 2 - left ** 2, 0.0))),
            "reference_yaw_wander_rms_deg": fit.reference_yaw.get("rms_deg"),
            "assumed": {"term": term, "reference_yaw_prior_deg": YAW_PRIOR_DEG, "into_heading": rotated,
                        "how_to_measure": "compare the logged yaw with the GPS ground course on a windless, straight, "
                                          "fast forward leg (the report's course check), or with a known heading on "
                                          "the ground"}}


def fitted_samples(fit: FlightFit, samples: Any) -> Any:
    """The samples ``fit`` used: ``samples`` without the disturbed segments the fit left out (``without_disturbed``,
    the same deterministic rule on the same samples; a fit that left none out used them all)."""
    if samples is None or fit.n_samples == samples.t_s.size:
        return samples
    kept, _, _ = without_disturbed(samples)
    return kept


def check_heading_error(fit: FlightFit, instance: int, max_heading_error_deg: float, samples: Any = None,
                        left: dict[str, Any] | None = None) -> None:
    """--max-heading-error on the whole predicted figure: FlightRefused (exit 3) with its structured reason, which
    carries the samples the fit used (``fitted_samples``). ``left``: the mounting rotation the firmware cannot carry
    (``rotation_left``, with its ``fixes``), whose part the figure counts (``with_rotation_left``): where the figure
    is over the limit only with it, the refusal names it as the cause, with its fixes."""
    pred = fit.predicted_heading_error_deg
    if np.isfinite(pred) and pred <= max_heading_error_deg:
        return
    reason = {"kind": "predicted_heading_error", "instance": instance, "predicted_deg": float(pred),
              "limit_deg": float(max_heading_error_deg), "model": fit.structure, "with_signal": fit.with_signal,
              "attitude_coverage": fit.coverage, "direction_spread_deg": fit.direction_spread_deg,
              "heldout_residual": fit.heldout_rms, "units": fit.units, "samples": fit.n_samples,
              "prediction_parts_deg": dict(getattr(fit, "prediction_parts", {}))}   # FlightFit.prediction_parts
    still = f"; a flight that barely turned: {STILL_VERDICT}" if isinstance(fit, StillFit) else ""
    # the models the firmware cannot take, scored but not candidates (choice.firmware_choice): named, with why
    barred = {sc.firmware: [x.name for x in fit.scores if x.firmware == sc.firmware and x.determined]
              for sc in fit.scores if sc.firmware and sc.determined}
    reason["not_candidates"] = {", ".join(names): why for why, names in barred.items()}
    part = float(getattr(fit, "prediction_parts", {}).get(ROTATION_PART, 0.0))
    without = float(np.sqrt(max(pred ** 2 - part ** 2, 0.0)))
    if left and part and np.isfinite(without) and without <= max_heading_error_deg:
        reason.update(kind="rotation_firmware_cannot_carry", rotation_left=dict(left))
        raise FlightRefused(
            f"compass {instance}: the flight shows a {left['rotation_deg']:.1f} deg {ROTATION_PART} ({left['why']}): "
            + left.get("turns", f"the calibration written ({fit.structure}) turns the heading from the better-fitting "
                                f"{left['model']}'s")
            + f" by {part:.2f} deg RMS over the flight, which makes its predicted heading error {pred:.3g} deg > "
            f"{max_heading_error_deg:g} deg ({without:.2f} deg without it); {left['fixes']}",
            reason, fit, fitted_samples(fit, samples))
    still += "".join(f"; not candidates: {', '.join(names)}, which the firmware cannot take ({why})"
                     for why, names in barred.items())
    if left and part:
        still += f"; of the figure, {part:.2f} deg is the {ROTATION_PART} ({left['fixes']})"
        reason["rotation_left"] = dict(left)
    raise FlightRefused(f"compass {instance}: the flight determines the calibration too poorly: predicted heading "
                        f"error {pred:.3g} deg > {max_heading_error_deg:g} deg (model {fit.structure}, attitude "
                        f"coverage {fit.coverage:.0%}){still}; fly slow 360 deg yaw turns and banked turns in "
                        "several directions, or raise --max-heading-error", reason, fit, fitted_samples(fit, samples))


def count_rotation_left(fit: FlightFit, samples: FlightSamples, log: FlightLog, instance: int,
                        refit: Callable[[ModelScore], FlightFit]) -> tuple[FlightFit, dict[str, Any]]:
    """``fit`` with the mounting rotation the log's firmware cannot carry counted in its predicted error
    (``rotation_left`` over the samples the fit used, ``with_rotation_left``; for a --model without a rotation,
    against the rotation model refitted on them, ``given_model_left``), and what is left (with its ``fixes``
    for the log's firmware, for ``check_heading_error``; {} where nothing is), or else what the default export
    drops of the rotation the calibration holds (``export_left``, whatever the model, chosen or given by --model:
    the nearest entry, or the firmware's own rotation where it drops the fitted one; ``stated_only`` where
    --rotation custom writes it exactly): what ``run_flight`` judges. A still fit checks no rotation: itself."""
    if isinstance(fit, StillFit):
        return fit, {}
    used = fitted_samples(fit, samples)
    prov = flight_provenance(log, instance)
    given = given_model_left(fit, used, lambda: refit(ModelScore("rotation", fit.with_signal, np.nan, np.nan, True)))
    if given:   # a --model without a rotation: the fix is the rotation model, where the firmware can take it
        given["fixes"] = (rotation_fixes(prov.get("autopilot")) if "rotation" in not_expressible(log, instance) else
                          "`compasscal flight` without --model (or with --model rotation) fits it, and export writes "
                          "it; or raise --max-heading-error to accept the calibration with the rotation left in")
        return with_rotation_left(fit, given), given
    left = rotation_left(fit, used, refit)
    if left:
        left["fixes"] = rotation_fixes(prov.get("autopilot"))
    elif prov.get("autopilot") and not prov.get("onboard_calibration_applied"):
        left = export_left(fit, used, prov, _fate(prov, fit.structure))
    return with_rotation_left(fit, left), left


def heading_vs_logged_yaw(fit: FlightFit, samples: FlightSamples) -> dict[str, float]:
    """How far the new calibration's heading is from the logged yaw: the angle about the vertical between the
    calibrated field rotated to NED by the logged attitude and the model field (median, 95th percentile)."""
    cal = fit.apply(samples.raw, samples.signal)
    ned = samples.to_ned(cal, fit.fitted_lag_s)
    d = np.degrees(np.arctan2(ned[:, 1], ned[:, 0]) - np.arctan2(samples.field_ned[:, 1], samples.field_ned[:, 0]))
    d = (d + 180) % 360 - 180
    return {"median_deg": median(d), "p95_abs_deg": float(np.percentile(np.abs(d), 95))}


def yaw_reference_check(log: FlightLog, t_range: tuple[float, float]) -> dict[str, Any]:
    """Logged yaw against the GPS ground course in straight, fast flight (where such flight exists)."""
    out: dict[str, Any] = {"note": "the logged yaw comes from an EKF that fused the old compass calibration: a "
                           "yaw error of the reference maps into the fitted rotation (and, where the yaw error "
                           "changes with heading, into the offsets)"}
    g = log.ground_course
    if g is None:
        out["course_check"] = "no GPS ground course in the log"
        return out
    keep = (g.t_s >= t_range[0]) & (g.t_s <= t_range[1])
    t, course, speed = g.t_s[keep], g.values[keep, 0], g.values[keep, 1]
    if t.size < 10:
        out["course_check"] = "too little GPS data in the flight"
        return out
    turn = np.abs(np.gradient(np.unwrap(np.radians(course)), t)) if t.size > 2 else np.zeros(t.size)
    straight = (speed > COURSE_MIN_SPEED_M_S) & (np.degrees(turn) < COURSE_MAX_TURN_DEG_S)
    if np.count_nonzero(straight) < 10:
        out["course_check"] = (f"no straight flight above {COURSE_MIN_SPEED_M_S:g} m/s to compare the logged yaw "
                               "with the GPS course")
        return out
    yaw = np.degrees(log.attitude[np.clip(np.searchsorted(log.attitude_t_s, t[straight]), 0,
                                          log.attitude_t_s.size - 1)].as_euler("ZYX")[:, 0])
    d = (yaw - course[straight] + 180) % 360 - 180
    out.update({"course_check": "done", "straight_samples": int(np.count_nonzero(straight)),
                "yaw_minus_course_median_deg": float(np.median(d)),
                "yaw_minus_course_iqr_deg": float(np.subtract(*np.percentile(d, [75, 25]))),
                "caveat": "a multicopter may fly sideways and wind makes a plane crab: a difference is a bound on the "
                          "reference's yaw error only on a windless straight forward leg"})
    return out


def _angle_deg(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    c = np.sum(x * y, 1) / (np.linalg.norm(x, axis=1) * np.linalg.norm(y, axis=1))
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def inter_compass(results: dict[int, CompassResult]) -> list[dict[str, Any]]:
    """For each pair of compasses: the angle between their calibrated fields over the flight, before (as read)
    and after calibration -- what the autopilot's "compasses inconsistent" pre-arm check measures."""
    out = []
    keys = sorted(results)
    for a_i, a in enumerate(keys):
        for b in keys[a_i + 1:]:
            ra, rb = results[a], results[b]
            t = ra.samples.t_s

            cal_a = ra.fit.apply(ra.samples.raw, ra.samples.signal)
            cal_b = resample(rb.samples.t_s, rb.fit.apply(rb.samples.raw, rb.samples.signal), t, max_gap_s=0.5)
            raw_b = resample(rb.samples.t_s, rb.samples.raw, t, max_gap_s=0.5)
            raw_b = convert_field(raw_b, rb.fit.units, ra.fit.units)
            cal_b = convert_field(cal_b, rb.fit.units, ra.fit.units)
            ok = np.all(np.isfinite(cal_b), axis=1)
            if np.count_nonzero(ok) < 10:
                continue
            after = _angle_deg(cal_a[ok], cal_b[ok])
            before = _angle_deg(ra.samples.raw[ok], raw_b[ok])
            to_mg = convert_field(1.0, ra.fit.units, "mgauss")   # the pre-arm limits are in mGauss
            out.append({"compasses": (a, b), "t_s": t[ok], "angle_deg": after, "angle_before_deg": before,
                        "consistency": compass_consistency(cal_a[ok] * to_mg, cal_b[ok] * to_mg),
                        "median_deg": float(np.median(after)), "p95_deg": float(np.percentile(after, 95)),
                        "median_before_deg": float(np.median(before)),
                        "p95_before_deg": float(np.percentile(before, 95))})
    return out


def _firmware_lag_s(log: FlightLog) -> float | None:
    """The delay to fit at: ArduPilot's EKF applies a fixed one (no parameter), so its parameters are fitted at
    it; PX4 takes the measured lag as EKF2_MAG_DELAY (the export), so its fit uses the measured lag (None)."""
    delay_s, _ = log.firmware_mag_delay
    return delay_s if log.firmware is not None and str(log.firmware) == "ardupilot" and delay_s > 0 else None


def _fate(prov: dict[str, Any], structure: str) -> Any:
    """``core.firmware.rotation_fate`` of the compass ``prov`` describes (the rule export applies), its remedy the
    one for ``structure`` (``not_expressible``)."""
    slot = ardupilot_parameter_slot(prov)
    compass = None if slot is None else slot + 1
    return rotation_fate(prov, compass, ardupilot_extern_parameter(compass or 1), _redo(structure))


def _redo(structure: str) -> str:
    return ("fit without a rotation (--model iron)" if structure == "rotation"
            else "the flight fits only the models without a rotation")


def not_expressible(log: FlightLog, instance: int, structure: str = "auto",
                    max_heading_error_deg: float = MAX_HEADING_ERROR_DEG) -> dict[str, str]:
    """Structure -> why the log's firmware cannot take its parameters, for compass ``instance`` and the model asked
    (``structure``: the remedy named is "fit without a rotation" only where one was asked; with "auto" the models
    with a rotation are no candidates, so the fit already is without one): "rotation" where
    the compass's orientation parameter cannot carry a fitted rotation (``core.firmware.rotation_fate``, the rule
    export applies: ArduPilot's internal compass or COMPASS_ORIENTn 38, PX4's internal magnetometer, orientation
    parameters the log does not record), and where it carries one only as the nearest enum entry: the log's firmware
    shows no custom-angle parameters, so export's default (--rotation auto: custom where the log's firmware has
    them, else the nearest entry) would not write what the flight scored (an ``EnumOnly`` reason: the rotation
    snapped to that entry is then a candidate of its own where the snap drops no more than
    ``max_heading_error_deg``, ``choice.snapped_candidates``); where the firmware applies a fixed rotation of its
    own instead (a PX4 internal magnetometer: SENS_BOARD_ROT, ``core.firmware.dropped_frame``), a ``FirmwareFrame``
    reason, in whose axes the models are fitted. Nothing for readings with the onboard calibration applied (export
    refuses every model of those: a refusal of the log, not of a model) or a log of no autopilot (a CSV: every model goes
    into the c/json export). The interference term has no such limit: every ArduPilot log the readers take has
    COMPASS_MOTCT and every PX4 raw sensor_mag log CAL_MAG_COMP_TYP (export.motor)."""
    prov = flight_provenance(log, instance)
    if prov.get("onboard_calibration_applied"):
        return {}
    fate = _fate(prov, structure)
    if fate.fate == "carried" and (fate.custom or not prov.get("autopilot")):
        return {}
    if fate.fate == "carried":   # only the nearest enum entry: the default export would drop the fitted part
        return {"rotation": EnumOnly(f"{fate.reason}: the default export would write the nearest orientation and "
                                     f"drop the fitted rotation; {_redo(structure)}", EnumSnap(*carried_frames(
                                         prov, fate.orient), max_heading_error_deg))}
    frame = dropped_frame(prov) if fate.fate == "dropped" else None
    if frame is not None and not np.allclose(frame, np.eye(3)):   # the models are fitted in its axes (fit_flight)
        return {"rotation": FirmwareFrame(fate.reason, frame, px4_board_label(prov))}
    return {"rotation": fate.reason}


def _undetermined_lag_s(log: FlightLog) -> float | None:
    """The delay to fit at where the flight does not determine the lag: PX4's EKF2_MAG_DELAY as logged (0 without
    EKF2), which its export then keeps; None elsewhere (ArduPilot is fitted at its EKF's delay anyway)."""
    return log.firmware_mag_delay[0] if log.firmware is not None and str(log.firmware) == "px4" else None


def _assumed_date_rate(log: FlightLog, date: Any, position: tuple[float, float, float] | None, field_model: str,
                       units: str) -> Any:
    """The model field's rate (units per year) where the date is assumed (the log has no GPS time: ``date`` is
    the user's), for a still fit's secular-variation term; None where the log's own time dates the field."""
    if log.utc_at_zero is not None or date is None:
        return None
    if position is None and log.position is not None:   # the fixes the field model is evaluated at (_track's)
        pos = log.position.values[with_fix(log.position.values)]
        position = tuple(np.median(pos, axis=0)) if pos.size else None
    return None if position is None else date_rate_ned(position, date, field_model, units)


def run_flight(path: str | os.PathLike, *, instances: str | int | list[int] = 0, signal: str | None = "auto",
               structure: str = "auto", with_signal: bool | None = None, date: Any = None,
               position: tuple[float, float, float] | None = None, field_model: str = "auto",
               start_s: float | None = None, end_s: float | None = None, lag_s: float | None = None,
               units: str | None = None, max_heading_error_deg: float = MAX_HEADING_ERROR_DEG) -> FlightResult:
    """Calibrate compass(es) from a flight log.

    ``instances``: an index, a list, or "all". ``signal``: "current", "throttle", None, or "auto". ``structure``:
    "auto" or offsets / scale / iron / rotation. ``start_s``/``end_s``: a window in seconds from the first
    magnetometer sample. ``max_heading_error_deg``: a compass whose predicted heading error exceeds it is refused
    (``FlightRefused``, with the figures in ``reason``). A compass the flight cannot calibrate is in ``refused``
    with the reason (with one compass requested, the FitRefused is raised instead); when no compass can be
    calibrated, a FitRefused naming each compass's reason (an InputError where one of them is the input's fault)."""
    if not (np.isfinite(max_heading_error_deg) and max_heading_error_deg > 0):
        raise InputError(f"--max-heading-error must be a positive number of degrees, not {max_heading_error_deg}")
    check_options(structure, lag_s)   # before reading: a bad option is named whatever the log holds
    log = read_flight(path, units=units)
    for stream in log.mags.values():  # a unit or scaling problem is the input's, whichever compass is asked for
        require_plausible_magnitude(stream.field, stream.units)
    if isinstance(instances, str) and instances == "all":
        wanted = sorted(log.mags)
    elif isinstance(instances, (list, tuple, np.ndarray)):
        wanted = [int(i) for i in instances]
    else:
        wanted = [int(instances)]
    t0 = min(m.t_s[0] for m in log.mags.values())
    results: dict[int, CompassResult] = {}
    refused: dict[int, str] = {}
    errors: list[CompassCalError] = []
    for inst in wanted:
        try:
            samples = prepare_samples(log, inst, signal=signal, date=date, position=position, model=field_model)
            samples = _window(samples, start_s, end_s, t0)
            options = dict(lag_s=lag_s, firmware_lag_s=_firmware_lag_s(log), undetermined_lag_s=_undetermined_lag_s(log),
                           date_rate=_assumed_date_rate(log, date, position, field_model, samples.units))
            fit = fit_any(samples, structure=structure, with_signal=with_signal,
                          not_expressible=not_expressible(log, inst, structure, max_heading_error_deg), **options)
            # the mounting rotation the firmware cannot carry, counted in the predicted error before it is judged
            # (whatever the model: an explicit --model rotation's export drops it as auto's would)
            counted, left = count_rotation_left(
                fit, samples, log, inst,
                lambda sc: fit_any(samples, structure=sc.structure, with_signal=sc.with_signal, **options))
            # what only the default export drops (``export_left``: --rotation custom writes it) is stated, not
            # judged: a refusal would leave nothing to export with --rotation custom
            stated = bool(left.get("stated_only"))
            check_heading_error(fit if stated else counted, inst, max_heading_error_deg, samples,
                                {} if stated else left)
            fit = counted
        except CompassCalError as err:
            if len(wanted) == 1:
                raise
            refused[inst] = str(err)
            errors.append(err)
            continue
        part_from = str(left.get(ROTATION_PART_FROM, "rotation_left" if left else ""))
        results[inst] = CompassResult(inst, fit, to_calibration(fit, samples, log, inst, part_from), samples,
                                      heading_vs_logged_yaw(fit, samples))
    if not results:
        # nothing calibrated: a refusal of the data (exit 3) when every compass was refused, else the input error
        kind = next((type(e) for e in errors if not isinstance(e, FitRefused)), FitRefused)
        raise kind("no compass could be calibrated: " + "; ".join(f"compass {k}: {v}" for k, v in refused.items()))
    span = (min(r.samples.t_s[0] for r in results.values()), max(r.samples.t_s[-1] for r in results.values())) \
        if results else (t0, t0)
    return FlightResult(log, results, refused, inter_compass(results), yaw_reference_check(log, span),
                        list(log.notes))
