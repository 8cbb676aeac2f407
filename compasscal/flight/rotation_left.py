"""What a written flight calibration leaves of the mounting rotation the flight shows, counted in its predicted
heading error (the part ``ROTATION_PART``): a rotation model the log's firmware cannot take that fits better
(``rotation_left``), what a rotation snapped to the nearest orientation entry drops (``snap_left``), and what the
default export (--rotation auto) drops of the rotation the calibration holds (``export_left``: the nearest entry,
or on a firmware that drops the rotation its own fixed one), whatever the model. Moved out of ``workflow``
(unchanged but for the last two)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from ..core.firmware import (DEFAULT_EXPORT_PART, ROTATION_PART_FROM, RotationFate, auto_writes_entry, carried_frames,
                             dropped_frame, nearest_entry, rotation_loss)
from ..core.errors import CompassCalError
from ..core.limits import DEFAULT_DIP_DEG, MAX_HEADING_ERROR_DEG
from ..core.units import convert_field
from ..geometry.rotations import polar_decomposition
from .choice import SIMPLER_WITHIN, ModelScore
from .fit import FlightFit, FlightSamples


def _heading_deg(ned: np.ndarray) -> np.ndarray:
    return np.degrees(np.arctan2(ned[:, 1], ned[:, 0]))


def _turn_deg(samples: FlightSamples, body_a: np.ndarray, lag_a: float, body_b: np.ndarray,
              lag_b: float) -> dict[str, float]:
    """How far heading ``a`` turns from ``b`` over the flight, both through the logged attitude: the RMS and the
    95th percentile of the wrapped difference (deg), ``rms_deg`` / ``p95_deg``."""
    d = (_heading_deg(samples.to_ned(body_a, lag_a)) - _heading_deg(samples.to_ned(body_b, lag_b)) + 180) % 360 - 180
    return {"rms_deg": float(np.sqrt(np.mean(d ** 2))), "p95_deg": float(np.percentile(np.abs(d), 95))}


#: the part of flight's predicted heading error (``FlightFit.prediction_parts``) that a mounting rotation the
#: firmware cannot carry costs (``rotation_left``)
ROTATION_PART = "mounting rotation the firmware cannot carry"


#: the custom compass rotation parameters of each firmware (``core.firmware.CUSTOM_KINDS``; external compasses only)
CUSTOM_ROTATION_PARAMETERS = {
    "ardupilot": "ArduPilot CUST_ROT_ENABLE = 1 with COMPASS_ORIENTn = 101 and CUST_ROT1_ROLL/PITCH/YAW, or the older "
                 "COMPASS_ORIENTn = 100 with COMPASS_CUS_ROLL/PIT/YAW",
    "px4": "PX4 CAL_MAGn_ROT = 100 with CAL_MAGn_ROLL/PITCH/YAW"}


def rotation_fixes(autopilot: Any = None) -> str:
    """The fixes of a mounting rotation the firmware cannot carry, with the custom rotation parameters of
    ``autopilot`` ("ardupilot", "px4"; None: of both) named (``CUSTOM_ROTATION_PARAMETERS``)."""
    custom = CUSTOM_ROTATION_PARAMETERS.get(str(autopilot)) or "; ".join(CUSTOM_ROTATION_PARAMETERS.values())
    return (f"re-mount the compass square to the orientation its parameter gives, or fly a firmware with custom "
            f"compass rotation ({custom}; external compasses) and fly again, or raise --max-heading-error to accept "
            "the calibration with the rotation left in")


def rotation_left(fit: FlightFit, samples: FlightSamples, refit: Callable[[ModelScore], FlightFit]) -> dict[str, Any]:
    """Where a rotation model the log's firmware cannot take (scored, no candidate: ``not_expressible``) fits the
    flight better than the model chosen, by more than the choice's own margin (``fit.SIMPLER_WITHIN``), what the
    calibration written leaves: that model refitted (``refit``) and the heading difference between it and the
    written calibration over the samples ``samples`` (the fit's, ``fitted_samples``), through the logged attitude:
    its RMS (``rms_deg``, the part ``ROTATION_PART`` of the predicted error, ``with_rotation_left``) and 95th
    percentile; {} elsewhere."""
    barred = [sc for sc in fit.scores if sc.firmware and sc.determined and sc.structure == "rotation"]
    scored = [sc for sc in fit.scores if (sc.structure, sc.with_signal, sc.enum)
              == (fit.structure, fit.with_signal, fit.orientation.get("enum", ""))]
    chosen = [sc.heldout_plain for sc in scored]
    if not barred or not chosen:
        return {}
    best = min(barred, key=lambda sc: sc.heldout_plain)
    # a rotation snapped to its entry drops its snap_drop_deg whether or not the free rotation beats it by the
    # margin (within it, 6 of 8 simulated seeds went uncounted, true / predicted 1.1-5.1x): always counted
    snapped = scored[0].enum and np.isfinite(scored[0].snap_drop_deg)
    if not snapped and not best.heldout_plain < chosen[0] * (1 - SIMPLER_WITHIN):
        return {}
    rot = refit(best)
    turn = _turn_deg(samples, rot.apply(samples.raw, samples.signal), rot.fitted_lag_s,
                     fit.apply(samples.raw, samples.signal), fit.fitted_lag_s)
    mg = convert_field(1.0, fit.units, "mgauss")
    out = {"model": best.name, "heldout_mgauss": best.heldout_plain * mg, "chosen_heldout_mgauss": chosen[0] * mg,
           "rotation_deg": rot.rotation_deg, "why": best.firmware.split(": the default export")[0].split("; ")[0],
           **turn}
    if snapped:   # the drop that made it a candidate (fit._snap_drop_deg, the same measure, at the fit's own finish)
        out.update(rms_deg=float(scored[0].snap_drop_deg), note=(
            f"the rotation written as the nearest orientation {scored[0].enum} drops {scored[0].snap_drop_deg:.2f} "
            f"deg RMS of heading over the flight (up to {out['p95_deg']:.1f} deg, 95th percentile) against "
            f"{best.name} (held-back {out['heldout_mgauss']:.1f} against {out['chosen_heldout_mgauss']:.1f} mGauss, "
            f"a {rot.rotation_deg:.1f} deg {ROTATION_PART}: {out['why']})"))
    return out


def given_model_left(fit: FlightFit, samples: FlightSamples, refit: Callable[[], FlightFit]) -> dict[str, Any]:
    """Where the model was given (--model offsets / scale / iron: no rotation model scored, so ``rotation_left``
    has none to measure against), what the calibration written leaves of the mounting rotation the flight shows:
    the rotation model with the fit's interference choice refitted (``refit``) on the same samples and, where it
    fits better by more than the choice's own margin (``fit.SIMPLER_WITHIN``, the rule ``rotation_left`` and the
    choice apply), the RMS over ``samples`` of the heading difference between it and the written calibration (the
    part ``ROTATION_PART``, ``with_rotation_left``): a model that cannot carry a rotation does not hide the one it
    leaves. {} for a rotation fit, a fit that scored a rotation model (``rotation_left``'s), or where the rotation
    model does not fit better (or cannot be fitted)."""
    if fit.structure == "rotation" or any(sc.structure == "rotation" for sc in fit.scores):
        return {}
    try:
        rot = refit()
    except CompassCalError:   # the flight does not determine the rotation model: nothing to measure against
        return {}
    if rot.structure != "rotation" or not rot.heldout_plain < fit.heldout_plain * (1 - SIMPLER_WITHIN):
        return {}
    turn = _turn_deg(samples, rot.apply(samples.raw, samples.signal), rot.fitted_lag_s,
                     fit.apply(samples.raw, samples.signal), fit.fitted_lag_s)
    mg = convert_field(1.0, fit.units, "mgauss")
    name = "rotation" + (" + interference" if fit.with_signal else "")
    return {"model": name, "heldout_mgauss": rot.heldout_plain * mg, "chosen_heldout_mgauss": fit.heldout_plain * mg,
            "rotation_deg": rot.rotation_deg, "why": f"the model given, {fit.structure}, fits no rotation", **turn,
            "turns": f"the calibration written ({fit.structure}) turns the heading from the better-fitting {name}'s"}


def export_left(fit: FlightFit, samples: FlightSamples, prov: Mapping[str, Any], fate: RotationFate) -> dict[str, Any]:
    """What the default export (--rotation auto) drops of the calibration's mounting rotation R (of W = R S: the
    rotation model's, or the axes the orientation check or a firmware frame gave the other models) on the log's
    firmware (``fate``, ``core.firmware.rotation_fate`` of the compass of provenance ``prov``): the firmware applies
    E in its place and the heading turns by E R^T, whose RMS over ``samples`` through the logged attitude is
    counted as ``rms_deg`` (``with_rotation_left``). E is the nearest orientation entry (``core.firmware
    .nearest_entry`` of the composition ``core.firmware.carried_frames`` of the logged ``orient``) where
    ``core.firmware.auto_writes_entry`` (export's own rule on export's own figure: the entry's cost with the fit's
    predicted error in quadrature, at the dip export costs a flight file at, DEFAULT_DIP_DEG: a flight file states
    none; ``stated_only`` where --rotation custom writes the angles exactly,
    the fix then), or the rotation the firmware applies itself where it drops the fitted one
    (``core.firmware.dropped_frame``). {} where export writes it exactly or refuses it."""
    if fit.structure != "rotation" and not fit.orientation.get("changed"):
        return {}   # the calibration's frame is "sensor": export writes W as it is
    R, _ = polar_decomposition(fit.W)
    custom = bool(fate.custom)
    if fate.fate == "carried" and fate.orient is not None:
        left, right = carried_frames(prov, fate.orient)
        entry, _, _, cost = nearest_entry(left @ R @ right, DEFAULT_DIP_DEG)
        own = float(fit.predicted_heading_error_deg)   # the calibration's stated figure, before this part
        judged = float(np.hypot(own, cost))
        if not auto_writes_entry(custom, judged, own, MAX_HEADING_ERROR_DEG):
            return {}
        E, written = left.T @ entry.matrix @ right.T, f"the nearest orientation {entry.label}"
        why = (f"{written} (its worst level heading cost {cost:.2f} deg with the fit's {own:.2f} deg, "
               f"{judged:.2f} deg in quadrature, is within the default --max-heading-error {MAX_HEADING_ERROR_DEG:g} "
               "deg)" if custom else f"{written} (the firmware takes no custom angles)")
    elif fate.fate == "dropped" and dropped_frame(prov) is not None:
        E, written, custom = dropped_frame(prov), "only the symmetric part", False
        why = f"{written} ({fate.reason})"
    else:
        return {}
    error = E @ R.T     # the exported calibrated field = error @ the fit's (W' = E S = E R^T W)
    _, lost, cost = rotation_loss(E, R, DEFAULT_DIP_DEG)
    if cost == 0.0:   # below ROTATION_TOL_DEG: written exactly (an entry that is the rotation)
        return {}
    cal = fit.apply(samples.raw, samples.signal)
    turn = _turn_deg(samples, cal @ error.T, fit.fitted_lag_s, cal, fit.fitted_lag_s)
    rms, p95 = turn["rms_deg"], turn["p95_deg"]
    fix = ("`compasscal export --rotation custom` writes it exactly as custom angles and removes that part"
           if custom else rotation_fixes(prov.get("autopilot")))
    return {"model": fit.structure, "rotation_deg": lost, "rms_deg": rms, "p95_deg": p95,
            ROTATION_PART_FROM: DEFAULT_EXPORT_PART,   # export counts its own drop in its place
            "why": f"the default export writes {why}", "stated_only": custom, "fixes": fix,
            "turns": f"the calibration exported turns the heading from the fitted {fit.structure}'s",
            "note": (f"`compasscal export` with its default --rotation auto writes {why}, which turns the heading "
                     f"from the fitted {fit.rotation_deg:.1f} deg rotation by {rms:.2f} deg RMS over the flight (up "
                     f"to {p95:.1f} deg, 95th percentile): counted as \"{ROTATION_PART}\"; {fix}")}


def with_rotation_left(fit: FlightFit, left: dict[str, Any]) -> FlightFit:
    """``fit`` with the mounting rotation it leaves (``rotation_left``) counted: its RMS heading difference the part
    ``ROTATION_PART`` of the predicted error, combined with the others as they are (their squares add), and stated
    in a note; ``fit`` itself where nothing is left."""
    if not left:
        return fit
    pred = float(np.hypot(fit.predicted_heading_error_deg, left["rms_deg"]))
    counted = f"({fit.predicted_heading_error_deg:.2f} deg without it, {pred:.2f} deg with it)"
    note = f"{left['note']} {counted}" if "note" in left else (
        f"{left['model']} fits this flight better (held-back {left['heldout_mgauss']:.1f} against "
        f"{left['chosen_heldout_mgauss']:.1f} mGauss) with a {left['rotation_deg']:.1f} deg {ROTATION_PART} "
        f"({left['why']}): the calibration written turns the heading from that model's by {left['rms_deg']:.2f} "
        f"deg RMS over the flight (up to {left['p95_deg']:.1f} deg, 95th percentile), counted in the predicted "
        f"heading error as its part \"{ROTATION_PART}\" {counted}")
    return replace(fit, predicted_heading_error_deg=pred, notes=[*fit.notes, note],
                   prediction_parts={**fit.prediction_parts, ROTATION_PART: float(left["rms_deg"])})

