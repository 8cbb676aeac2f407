"""A residual calibration of PX4 readings that already carry the onboard calibration, composed with it.

PX4's ``vehicle_magnetometer`` (and, before it, ``sensor_combined.magnetometer_ga``) is the raw reading ``r`` after
the stored calibration, as the log's firmware applied it (an older PX4's driver-calibrated ``sensor_mag``, calibrated
before the rotation, is refused)::

    b = A S0 (r - o0)

What S0, o0 and a power compensation are depends on the log's firmware, which its parameter list shows (a firmware
without a parameter logs none of its names: ``core.firmware.px4_lacks``):

* with CAL_MAGn_*ODIAG (the sensor_calibration library),
  src/lib/sensor_calibration/Magnetometer.hpp ``Correct``: ``_rotation * (_scale * ((data + _power *
  _power_compensation) - _offset))``; ``_scale`` the symmetric matrix of CAL_MAGn_{X,Y,Z}SCALE and
  CAL_MAGn_{X,Y,Z}ODIAG, ``_offset`` CAL_MAGn_{X,Y,Z}OFF (Magnetometer.cpp ``ParametersUpdate``), the power term
  CAL_MAGn_*COMP added to the raw reading before both.
* without it (an older PX4: the shared px4_sample.ulg of 2016-2017, px4_esc_status_log.ulg of PX4 1.9), the driver
  applied CAL_MAGn_* as set by MAGIOCSSCALE (e.g. src/drivers/hmc5883/hmc5883.cpp: ``((xraw_f * _range_scale) -
  _scale.x_offset) * _scale.x_scale``: a diagonal S0) and src/modules/sensors/voted_sensors_update.cpp ``mag_poll``
  rotated it: ``vect = _mag_rotation[i] * vect``; a scale with off-diagonals cannot be written, a diagonal one is
  (its loss costed, below). Such a firmware has no CAL_MAGn_*COMP (before PX4 1.11, docs.px4.io "Compass Power
  Compensation": "releases from v.1.11.0"): a fit's current term is refused.
* without ODIAG but with CAL_MAGn_*COMP and CAL_MAGn_PRIO, the sensors module's MagnetometerCalibration
  (src/modules/sensors/vehicle_magnetometer/MagnetometerCalibration.cpp ``Correct``: ``_rotation * (_scale * ((data
  + _power * _power_compensation) - _offset))``, ``_scale`` diagonal; sensor_mag raw): ``Correct``'s form with a
  diagonal scale, the current term written as for the library. With COMP but no PRIO it may be that class's first
  form (CAL_MAGx_EN) or VehicleMagnetometer still on the driver's MAGIOCSSCALE (``vect = vect + _power *
  _power_compensation[uorb_index]; vect = _mag_rotation[uorb_index] * vect;``: the term after the driver's scale),
  which the parameters do not tell apart: a current term is refused, saying so (``px4_diagonal_form``).
* ``A``: an internal magnetometer (CAL_MAGn_ROT -1) gets the board rotation with its levelling, ``R_level
  R(SENS_BOARD_ROT)`` in every version (voted_sensors_update.cpp ``parameters_update``: ``_board_rotation =
  board_rotation_offset * _board_rotation``; Magnetometer.cpp ``set_rotation``); an external one ``R(CAL_MAGn_ROT)``
  (100: CAL_MAGn_ROLL/PITCH/YAW), levelled by SENS_BOARD_X/Y/Z_OFF from PX4 1.12 only (PX4-Autopilot #16127;
  ``core.firmware.px4_mag_level_matrix``, by the log's ``ver_sw_release``: ``core.px4_release``).

A residual fit ``W (b - h - c s)`` is then ``W A S0 (r - o0 - S0^-1 A^T h - S0^-1 A^T c s)``: a calibration of the
raw reading with matrix ``W A S0`` (into the axes W maps into), offset ``o0 + S0^-1 A^T h`` and interference
``S0^-1 A^T c`` (``Correct``'s raw-reading term), which the exporter writes as it writes any fit of raw
``sensor_mag`` (its rotation into CAL_MAGn_ROT where PX4 takes one, what it cannot carry costed). For a firmware
without CAL_MAGn_*ODIAG the composed matrix is written as that firmware applies it, a diagonal scale after the
rotation it takes (an internal magnetometer's fixed A, an external one's nearest CAL_MAGn_ROT entry), and what the
dropped off-diagonals and rotation cost together (``_diagonal_loss``) is judged once, with the calibration's own
predicted error in quadrature (``export.rotation.error_with_prediction``, the rule of every drop): refused above
--max-heading-error, stated below it. ``px4_composed`` makes it, or
refuses (ResidualRefused) naming what the log does not record: the slot's CAL_MAGn_* parameters, internal or
external, SENS_BOARD_ROT, the release where an external magnetometer sits on a levelled board; or a correction PX4
applied that no CAL_MAGn_* records (thermal compensation TC_M_ENABLE, the bias estimator MBE_ENABLE, an active
power compensation CAL_MAG_COMP_TYP with nonzero CAL_MAGn_*COMP), or a current term the firmware cannot take
(above). A stream without a device id (vehicle_magnetometer before PX4 1.10,
sensor_combined) is the slot's sensor (the reader's rule, ``io.ulog``): the slot's logged CAL_MAGn_ID is written.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..core.errors import ExportError
from ..core.firmware import (PX4_ATTITUDE_FRAME, ROTATION_TOL_DEG, nearest_entry, px4_external, px4_lacks,
                             px4_level_matrix, px4_mag_level_matrix)
from ..core.limits import DEFAULT_DIP_DEG, MAX_HEADING_ERROR_DEG
from ..core.px4_release import PX4_LEVELS_EXTERNAL_SINCE, px4_levels_external, px4_release
from ..core.units import convert_field
from ..data.calibration import Calibration, Frame
from ..data.provenance import read_provenance
from ..geometry.orientations import (BY_VALUE, CUSTOM_PX4, orientation_matrix, rotation_angle_deg,
                                     rotation_heading_cost_deg, rotation_heading_errors_deg)
from ..geometry.rotations import polar_decomposition
from .motor_evidence import mapped_interference
from .onboard import _onboard_form
from .rotation import calibration_dip_deg, error_with_prediction

#: metadata key of what the composition says (the export's warnings: ``composed_notes``)
_NOTES = "composed_notes"
_HOW = "export the residual with --format c/json and apply it on top of the stored calibration"


class ResidualRefused(ExportError):
    """The calibration cannot be composed exactly into the firmware's parameters: a refusal (exit 3)."""

    exit_code = 3


def _refuse(what: str) -> ResidualRefused:
    return ResidualRefused(f"the residual fit (of readings PX4 had already calibrated) cannot be composed with the "
                           f"log's onboard calibration into the full one: {what}; {_HOW}")


def _applied_rotation(prov: dict[str, Any], params: dict[str, Any], slot: int) -> np.ndarray:
    """``A``, the rotation the log's PX4 applied after CAL_MAGn_* (see the module docstring)."""
    external, why = px4_external(prov)
    level = prov.get("board_level_deg") or [0.0, 0.0, 0.0]
    levelled = any(abs(float(v)) >= ROTATION_TOL_DEG for v in level)
    if external is None:
        raise _refuse(f"whether the magnetometer is internal (rotated by SENS_BOARD_ROT) or external (by "
                      f"CAL_MAG{slot}_ROT) is not known ({why})")
    if not external:
        board = prov.get("board_rotation")
        if board is None or int(board) not in BY_VALUE:
            raise _refuse("the log does not record SENS_BOARD_ROT as an orientation entry, the rotation PX4 "
                          f"applied to this internal magnetometer (SENS_BOARD_ROT {board})")
        return px4_level_matrix(prov) @ BY_VALUE[int(board)].matrix
    rot = params.get(f"CAL_MAG{slot}_ROT")
    if rot is not None and int(rot) == CUSTOM_PX4:
        names = [f"CAL_MAG{slot}_{a}" for a in ("ROLL", "PITCH", "YAW")]
        if not all(n in params for n in names):
            raise _refuse(f"the log does not record {' / '.join(names)}, the custom rotation of CAL_MAG{slot}_ROT 100")
        r = orientation_matrix(*(float(params[n]) for n in names))
    elif rot is not None and int(rot) in BY_VALUE:
        r = BY_VALUE[int(rot)].matrix
    else:
        raise _refuse(f"the log does not record CAL_MAG{slot}_ROT" if rot is None
                      else f"CAL_MAG{slot}_ROT {rot} is no orientation entry")
    if not levelled:
        return r
    # PX4 levels an external one from 1.12 on only (core.px4_release, the reader's rule): a version it cannot place
    # is refused here, not taken as current PX4 (the export would state parameters off by the levelling)
    _, unsure = px4_levels_external(prov)
    if unsure:
        raise _refuse(f"this external magnetometer sits on a levelled board (SENS_BOARD_X/Y/Z_OFF "
                      f"{'/'.join(f'{float(v):g}' for v in level)} deg), which PX4 applies to an external one from "
                      f"{'.'.join(map(str, PX4_LEVELS_EXTERNAL_SINCE))} on only (PX4-Autopilot #16127), and the "
                      f"log's version does not tell which ({px4_release(prov)[1]})")
    return px4_mag_level_matrix(prov) @ r


def px4_diagonal_form(params: dict[str, Any], slot: Any) -> str | None:
    """How a PX4 without CAL_MAGn_*ODIAG (a diagonal scale) applies CAL_MAG{slot}_*, as its logged parameters show
    (None where it has ODIAG): "driver" without CAL_MAGn_*COMP (before PX4 1.11: the driver's MAGIOCSSCALE, the
    sensors module rotating after it); "sensors" with COMP and CAL_MAGn_PRIO, the sensors module's
    MagnetometerCalibration (vehicle_magnetometer/MagnetometerCalibration.cpp reads CAL_MAGx_PRIO; ``Correct``:
    ``_rotation * (_scale * ((data + _power * _power_compensation) - _offset))``: the power term on the raw reading,
    as export writes it); "unsure" with COMP but no PRIO: that class's first form (it read CAL_MAGx_EN) or
    VehicleMagnetometer on the driver's MAGIOCSSCALE (``vect = vect + _power * _power_compensation[uorb_index];
    vect = _mag_rotation[uorb_index] * vect;``: the term after the driver's scale), which the parameters do not
    tell apart."""
    if not px4_lacks(params, slot, "ODIAG"):
        return None
    if px4_lacks(params, slot, "COMP"):
        return "driver"
    return "sensors" if f"CAL_MAG{slot}_PRIO" in params else "unsure"


def composed_notes(cal: Calibration) -> list[str]:
    """What ``px4_composed`` said of the calibration it made (warnings of the export), none for any other."""
    return list(cal.metadata.get(_NOTES) or []) if isinstance(cal.metadata, dict) else []


def px4_composed(cal: Calibration, max_heading_error_deg: float = MAX_HEADING_ERROR_DEG,
                 allow_rotation_loss: bool = False) -> Calibration:
    """The calibration of raw ``sensor_mag`` that the residual ``cal`` (fitted to PX4 readings with the onboard
    calibration applied) composed with the log's CAL_MAGn_* makes (module docstring), with the provenance of raw
    readings, so that the exporter writes it as any fit of raw readings; ResidualRefused naming what is missing.
    ``max_heading_error_deg``: what that drop with the calibration's predicted error may reach, unless
    ``allow_rotation_loss`` (then written, its cost stated, as every drop export judges: ``form.judge_written``)."""
    prov = dict(read_provenance(cal.metadata) or {})
    slot = prov.get("calibration_slot")
    if slot is None:
        raise _refuse("the log does not tell which CAL_MAGn slot calibrated this magnetometer (its stream records "
                      "no device id matching a CAL_MAGn_ID, and more than one slot is in use)")
    params = prov.get("onboard_parameters") or {}
    names = [f"CAL_MAG{slot}_{a}{k}" for k in ("OFF", "SCALE") for a in "XYZ"]
    missing = [n for n in names if n not in params]
    if missing:
        raise _refuse(f"the log does not record {', '.join(missing)}")
    other = prov.get("other_corrections")
    if other is None:
        raise _refuse("the calibration file does not record whether TC_M_ENABLE (thermal compensation) or "
                      "MBE_ENABLE (bias estimator) acted on the readings (written before compasscal recorded them: "
                      "run 'compasscal flight' on the log again)")
    if prov.get("mag_topic") == "sensor_mag":
        # PX4 before 1.11: the driver published sensor_mag calibrated (CAL_MAGn offsets and scales) in the sensor's
        # axes, and the sensors module rotated it (board / CAL_MAGn_ROT) after: that stream never had the rotation
        # the other calibrated topics carry (reviewer rev5: composing it as they are writes wrong offsets)
        raise _refuse("the readings are an older PX4's sensor_mag, calibrated by its driver before the board "
                      "rotation, which compasscal does not compose; fit the log's vehicle_magnetometer "
                      "(or record raw sensor_mag, PX4 1.11+)")
    if "mag_topic" not in prov:
        raise _refuse("the calibration file does not record which PX4 topic its readings were (written before "
                      "compasscal recorded it: run 'compasscal flight' on the log again)")
    changed = [n for n in prov.get("changed_during_log") or []
               if n.startswith((f"CAL_MAG{slot}_", "SENS_BOARD_"))]
    if changed:
        raise _refuse(f"the log changed {', '.join(changed)} while it recorded, so no one onboard calibration "
                      "applied to all its readings; fit a log recorded with the final parameters")
    on = [f"{k} {v}" for k, v in other.items() if v]
    if on:
        raise _refuse(f"the log has {', '.join(on)}: PX4 corrected the readings beyond CAL_MAG{slot}_* by an "
                      "amount no parameter records")
    comp = [float(params.get(f"CAL_MAG{slot}_{a}COMP", 0.0)) for a in "XYZ"]
    if int(params.get("CAL_MAG_COMP_TYP", 0)) != 0 and any(comp):
        raise _refuse(f"the log's power compensation (CAL_MAG_COMP_TYP {int(params['CAL_MAG_COMP_TYP'])}, "
                      f"CAL_MAG{slot}_*COMP {', '.join(f'{v:g}' for v in comp)}) acted on the readings, which "
                      "compasscal does not compose")
    no_odiag, no_comp = px4_lacks(params, slot, "ODIAG"), px4_lacks(params, slot, "COMP")
    # what the log's firmware cannot take of this model: said together, with the one refit that avoids both
    lacking, refit = [], []
    waivable, no_refit = False, ""
    unsure_comp = px4_diagonal_form(params, slot) == "unsure"
    if cal.interference is not None and (no_comp or unsure_comp):
        # no CAL_MAGn_*COMP before PX4 1.11 (docs.px4.io v1.11 "Compass Power Compensation": "releases from v.1.11.0")
        why = (f"no CAL_MAG{slot}_*COMP (power compensation) to write it to" if no_comp else
               f"CAL_MAG{slot}_*COMP but neither CAL_MAG{slot}_*ODIAG nor CAL_MAG{slot}_PRIO, which a firmware adding "
               "the term to the raw reading (the sensors module's MagnetometerCalibration, as written) and one adding "
               "it after its driver's scale (VehicleMagnetometer on MAGIOCSSCALE) both show: the log's parameters do "
               "not tell which (its firmware's source at the logged ver_sw does)")
        lacking.append(f"the fit has a {cal.interference['signal']} term but the log's PX4 has {why}")
        refit.append("--interference no")
    found = _onboard_form(params, "px4", slot)          # S0, o0 as export writes them back for identity
    assert found is not None                            # (its OFF and SCALE are all there: checked above)
    s0, o0_gauss, _ = found
    try:
        o0 = np.asarray(convert_field(o0_gauss, "gauss", cal.units), float)
    except Exception:
        raise _refuse(f"its unit {cal.units!r} is no field unit the gauss of CAL_MAG{slot}_*OFF converts to") from None
    a = _applied_rotation(prov, params, slot)
    back = np.linalg.solve(s0, a.T)                      # S0^-1 A^T: the logged frame's vectors in the raw one's
    matrix = cal.matrix @ a @ s0
    mapped = mapped_interference(cal, back)
    interference = mapped.interference
    notes: list[str] = []
    if no_odiag:
        dip = calibration_dip_deg(cal)
        dip = DEFAULT_DIP_DEG if dip is None else dip
        matrix, error, cost, lost = _diagonal_loss(cal.matrix, a, s0, prov, dip)
        # judged as every export judges a drop: with the calibration's own predicted error (export.rotation); the
        # composed matrix is what the firmware applies, so the later export step sees no drop left to judge
        written = error_with_prediction(cal, error, dip)
        turn = ("SENS_BOARD_ROT (fixed) cannot carry" if px4_external(prov)[0] is False
                else f"the nearest CAL_MAG{slot}_ROT entry leaves out")
        dropped = (f"the composed scale's off-diagonal terms, which the log's PX4 cannot take (it has no "
                   f"CAL_MAG{slot}_*ODIAG: a diagonal scale only), dropped together with the {lost:.3f} deg of "
                   f"its rotation that {turn}, cost up to {cost:.3f} deg of heading at level in "
                   f"total (dip {dip:.0f} deg)")
        over = written.combined_deg > max_heading_error_deg
        if cost >= ROTATION_TOL_DEG and over and not allow_rotation_loss:   # nothing dropped: nothing judged here
            # a scale (or offsets) fit composes to a diagonal scale exactly: W = k I gives A^T W A S0 = k S0; but it
            # leaves the fit's rotation in the heading, which flight counts in its figure (given_model_left): named
            # only where that rotation's RMS over yaw alone (the refit's figure is no lower) is within the limit
            left_rms = float(np.sqrt(np.mean(rotation_heading_errors_deg(polar_decomposition(cal.matrix)[0].T,
                                                                         dip) ** 2)))
            lacking.append(f"{dropped}; {written.describe()}, more than --max-heading-error "
                           f"{max_heading_error_deg:g} deg")
            waivable = len(lacking) == 1     # the drop alone: --allow-rotation-loss waives it (nothing else can)
            if left_rms <= max_heading_error_deg:
                refit.append("--model scale (or offsets)")
            else:   # no refit passes: none is named, and why (after the waiver, which still writes it)
                refit.clear()
                no_refit = (f"; a refit without a rotation (--model scale or offsets) would leave the fit's rotation, "
                            f"{left_rms:.2f} deg of heading RMS over yaw, in its predicted error: more than the "
                            "limit too")
        elif cost >= ROTATION_TOL_DEG:
            judged = (f"more than --max-heading-error {max_heading_error_deg:g} deg, written anyway: "
                      "--allow-rotation-loss" if over else f"within --max-heading-error {max_heading_error_deg:g} deg")
            notes.append(f"{dropped}; {written.describe()} ({judged}): the diagonal scale is written")
    if lacking:
        # the flag is named only where it alone would write the file (rev2: named beside a current term the
        # firmware cannot take, following it literally was refused again)
        waive = " (--allow-rotation-loss writes it anyway, its cost stated)" if waivable else ""
        advice = f" (refit with 'compasscal flight {' '.join(refit)}')" if refit else ""
        raise _refuse(" and ".join(lacking) + f"{waive}{no_refit}{advice}")
    if prov.get("device_id") is None and params.get(f"CAL_MAG{slot}_ID"):
        # a stream without a device id is the slot's sensor (the reader's rule): PX4 applies the slot to the sensor
        # whose id is CAL_MAGn_ID (FindCurrentCalibrationIndex), so the logged one is written
        prov["device_id"] = int(params[f"CAL_MAG{slot}_ID"])
        notes.append(f"the log's stream records no device id: CAL_MAG{slot}_ID is written as the log's "
                     f"{prov['device_id']}, the sensor of the one slot in use when it recorded")
    # W maps into the logged readings' body axes, levelled as the attitude's (core.firmware.px4_rotation_fate)
    prov.update(onboard_calibration_applied=False, composed_with_onboard=True, rotation_frame=PX4_ATTITUDE_FRAME)
    what = (f"the residual fit composed with the log's CAL_MAG{slot}_* (OFF, SCALE{'' if no_odiag else ', ODIAG'}) "
            "and the rotation PX4 applied after them")
    meta = {**cal.metadata, "provenance": prov, "composed_for_export": what, _NOTES: notes}
    if isinstance(meta.get("flight"), dict) and not no_comp:
        # now a fit of the raw reading, the power compensation PX4 adds to it (export.motor) included; a firmware
        # without CAL_MAGn_*COMP keeps the mark, so that none is written
        meta["flight"] = {**meta["flight"], "residual_mode": False}
    return replace(cal, matrix=matrix, offset=o0 + back @ cal.offset, interference=interference, covariance=None,
                   frame=Frame.ACCELEROMETER, metadata=meta, quality=mapped.quality)


def px4_odiag_loss(w: np.ndarray, prov: dict, dip_deg: float) -> tuple[np.ndarray, float] | None:
    """For a residual ``w`` of a PX4 log (provenance ``prov``) whose firmware has no CAL_MAGn_*ODIAG: (E, cost), the
    firmware's calibrated field being ``E`` applied to the one ``w`` gives once composed (``px4_composed`` drops the
    off-diagonals it cannot take and writes the rotation it takes: ``_diagonal_loss``) and its worst heading change
    at level at ``dip_deg``, the two losses' total; None where the firmware has
    them or the log does not record what the composition needs (``px4_composed`` refuses that, naming it). The rule
    the benchmarks hold every method's residual fits to (``benchmarks/bench_flight.py``)."""
    slot, params = prov.get("calibration_slot"), prov.get("onboard_parameters") or {}
    if slot is None or not prov.get("onboard_calibration_applied") or not px4_lacks(params, slot, "ODIAG"):
        return None
    found = _onboard_form(params, "px4", int(slot))
    if found is None:
        return None
    try:
        a = _applied_rotation(prov, params, int(slot))
    except ResidualRefused:
        return None
    _, error, cost, _ = _diagonal_loss(np.asarray(w, dtype=np.float64), a, found[0], prov, dip_deg)
    return error, cost


def _diagonal_loss(w: np.ndarray, a: np.ndarray, s0: np.ndarray, prov: dict,
                   dip_deg: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(applied, E, cost, lost_deg) of the residual ``w`` composed as ``M = w A S0`` for a firmware with a diagonal
    scale only: ``applied`` what the export writes and that firmware applies to the raw reading, ``B D`` (B the
    rotation it applies: an internal magnetometer's A, fixed by SENS_BOARD_ROT; an external one's ``L R(entry)``, the
    orientation entry nearest M's rotation, a pre-1.11 firmware taking no custom angles, L its levelling), D the
    diagonal minimising ``|B D M^-1 - I|`` (so the polar factor's dropped second-order off-diagonals are not
    silent); ``E = applied M^-1`` the error of the firmware's field against the fit's, ``cost`` its worst heading
    change at level at ``dip_deg``: the total of the dropped off-diagonals and the dropped or rounded rotation,
    costed once; ``lost_deg`` the angle of the rotation part the firmware does not carry."""
    matrix = w @ a @ s0
    if px4_external(prov)[0] is False:
        fixed = a
    else:
        level = px4_mag_level_matrix(prov)
        r, _ = polar_decomposition(level.T @ matrix)
        fixed = level @ nearest_entry(r, dip_deg)[0].matrix
    inv = np.linalg.inv(matrix)
    # E = sum_i d_i (B e_i)(e_i^T M^-1): linear in D's three entries, least squares against the identity
    basis = np.stack([np.outer(fixed[:, i], inv[i]).ravel() for i in range(3)], axis=1)
    applied = fixed @ np.diag(np.linalg.lstsq(basis, np.eye(3).ravel(), rcond=None)[0])
    error = applied @ inv
    lost = float(rotation_angle_deg(polar_decomposition(error)[0]))
    return applied, error, rotation_heading_cost_deg(error, dip_deg), lost
