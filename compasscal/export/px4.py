"""PX4 parameter file: CAL_MAGn_{X,Y,Z}OFF, CAL_MAGn_{X,Y,Z}SCALE, CAL_MAGn_{X,Y,Z}ODIAG (gauss), CAL_MAGn_ID.

PX4's correction (src/lib/sensor_calibration/Magnetometer.hpp, ``calibration::Magnetometer::Correct``)::

    return _rotation * (_scale * ((data + _power * _power_compensation) - _offset));

``_offset`` = CAL_MAGn_{X,Y,Z}OFF (PX4 SUBTRACTS it), ``_scale`` a symmetric matrix with diagonal
CAL_MAGn_{X,Y,Z}SCALE and off-diagonals CAL_MAGn_{X,Y,Z}ODIAG = (S01, S02, S12) (Magnetometer.cpp
``set_scale`` / ``set_offdiagonal``), ``_rotation`` CAL_MAGn_ROT (external; 100 = custom CAL_MAGn_ROLL/PITCH/YAW since
PX4 1.15) or SENS_BOARD_ROT (internal), written from the calibration's rotation (``compasscal.export.rotation``) when
it has one (frame accelerometer; for an internal magnetometer PX4 resets CAL_MAGn_ROT to -1 and applies
SENS_BOARD_ROT, Magnetometer.cpp ``ParametersUpdate``, so its rotation is a loss: ``compasscal.export.firmware_input``;
where the log does not tell internal from external, the file warns what the rotation costs on an internal one),
and CAL_MAGn_{X,Y,Z}COMP the power compensation (``compasscal.export.motor``).
Names are built by src/lib/sensor_calibration/Utilities.cpp ``GetCalibrationParamsVector3f``: ``"CAL_%s%u_%c%s"``
-> CAL_MAG0_XOFF. ``n`` is PX4's calibration slot 0..3; a sensor uses the slot whose CAL_MAGn_ID is its device id
(Utilities.cpp ``FindCurrentCalibrationIndex``), so CAL_MAGn_ID is written whenever the calibration records the
device id (without it PX4 ignores the slot on a vehicle whose id there differs).

Parameter types (src/modules/sensors/module.yaml, sensor_params_mag.c, ekf2 params): CAL_MAGn_ID int32,
CAL_MAGn_ROT and CAL_MAGn_PRIO enum (int32), CAL_MAG_COMP_TYP int32; OFF, SCALE, ODIAG, COMP, ROLL/PITCH/YAW and
EKF2_MAG_DELAY float.

The calibration must be of raw ``sensor_mag`` readings (before CAL_MAGn_ROT), in gauss.

File format: QGroundControl's parameter file (``# Vehicle-Id Component-Id Name Value Type``, tab-separated,
type 9 = MAV_PARAM_TYPE_REAL32, 6 = MAV_PARAM_TYPE_INT32), loadable with QGC's Parameters > Tools > Load from file.
"""

from __future__ import annotations

import os

import numpy as np

from .._version import __version__
from ..core.atomic import write_text_atomic
from ..data.calibration import Calibration
from ..core.errors import ExportError
from ..data.provenance import read_provenance
from ..core.firmware import px4_lacks, rotation_loss
from ..geometry.orientations import CUSTOM_PX4
from .compass import compass_identity, describe_device_id
from .firmware_input import board_rotation_matrix, px4_external, resolve_rotation
from .form import PX4_LIMITS, AutopilotForm, autopilot_form, check_autopilot_form
from .lag import px4_lag_params, undetermined_lag_note
from .motor import px4_motor_comment, px4_motor_params
from .onboard import identity_parameters
from .options import ExportOptions, check_instance, fmt_float, set_above
from .px4_compose import px4_diagonal_form

MAX_SENSOR_COUNT = 4  # Magnetometer.hpp MAX_SENSOR_COUNT
MAV_PARAM_TYPE_REAL32 = 9
MAV_PARAM_TYPE_INT32 = 6

#: the INT32 parameters this exporter writes (module.yaml ``type: int32`` / ``type: enum``, PARAM_DEFINE_INT32);
#: every other one is a float
PX4_INT_PARAMS = ("_ID", "_ROT", "_PRIO", "CAL_MAG_COMP_TYP")


def param_type(name: str) -> int:
    """MAV_PARAM_TYPE of a PX4 parameter this exporter writes."""
    return MAV_PARAM_TYPE_INT32 if name == "CAL_MAG_COMP_TYP" or name.endswith(PX4_INT_PARAMS[:3]) \
        else MAV_PARAM_TYPE_REAL32


def custom_param_text(instance: int) -> str:
    return (f"CAL_MAG{instance}_ROT = {CUSTOM_PX4} with CAL_MAG{instance}_ROLL/PITCH/YAW (PX4 1.15 or later)")


def px4_parameters(cal: Calibration, *, instance: int = 0, counts_per_gauss: float | None = None,
                   options: ExportOptions = ExportOptions()) -> tuple[dict[str, float], AutopilotForm]:
    """Parameter name -> value for calibration slot ``instance`` (0..3), and the form they express."""
    check_instance("px4", instance)
    options, rotation_notes = resolve_rotation(cal, "px4", options)
    cal, identity_notes = identity_parameters(cal, "px4", instance)
    form = autopilot_form(cal, "gauss", counts_per_gauss, label="PX4", correction_frame="sensor", options=options,
                          custom_param=custom_param_text(instance))
    form.notes[:0] = identity_notes + rotation_notes
    s, o = form.matrix, form.offset
    params: dict[str, float] = {}
    # (of the firmware's input: a composed residual of a stream without a device id has its slot's CAL_MAGn_ID)
    device_id = compass_identity(form.source).device_id
    if device_id is not None:   # the slot applies to the sensor with this id (FindCurrentCalibrationIndex)
        params[f"CAL_MAG{instance}_ID"] = int(device_id)
    for i, axis in enumerate("XYZ"):
        params[f"CAL_MAG{instance}_{axis}OFF"] = float(o[i])  # PX4 subtracts: data - _offset
    for i, axis in enumerate("XYZ"):
        params[f"CAL_MAG{instance}_{axis}SCALE"] = float(s[i, i])
    for axis, (i, j) in zip("XYZ", ((0, 1), (0, 2), (1, 2))):
        if not lacks_odiag(cal):   # (px4_compose dropped, and costed, the off-diagonals such a firmware lacks)
            params[f"CAL_MAG{instance}_{axis}ODIAG"] = float(s[i, j])
    rot = form.rotation
    if rot.mode == "enum":
        assert rot.nearest is not None  # an enum rotation has its entry
        params[f"CAL_MAG{instance}_ROT"] = int(rot.nearest.value)
    elif rot.mode == "custom":
        assert rot.custom_rpy_deg is not None  # a custom rotation has its angles
        params[f"CAL_MAG{instance}_ROT"] = int(CUSTOM_PX4)
        for name, value in zip(("ROLL", "PITCH", "YAW"), rot.custom_rpy_deg):
            params[f"CAL_MAG{instance}_{name}"] = float(value)
    # power compensation from the fit's term; zeros where a flight fit saw the field uncompensated; else the vehicle's
    params.update(px4_motor_params(form, index=instance))
    if options.mag_delay:
        params.update(px4_lag_params(cal)[0])
    return params, form


def lacks_odiag(cal: Calibration) -> bool:
    """Whether ``cal`` is a residual of a PX4 log whose firmware has no CAL_MAGn_*ODIAG (``core.firmware.px4_lacks``;
    composed by ``px4_compose``, which drops the off-diagonals and costs them): the file then writes none, which
    that firmware would not take."""
    prov = read_provenance(cal.metadata) or {}
    return (prov.get("autopilot") == "px4" and bool(prov.get("onboard_calibration_applied"))
            and px4_lacks(prov.get("onboard_parameters") or {}, prov.get("calibration_slot"), "ODIAG"))


def _rotation_comment(form: AutopilotForm, instance: int) -> list[str]:
    rot = form.rotation
    if rot.mode == "keep" and rot.heading_cost_deg > 0.0:
        return [f"# CAL_MAG{instance}_PRIO, _ROT are left as they are: {rot.fixed_reason}."]
    if rot.mode == "keep":
        return [f"# CAL_MAG{instance}_PRIO, _ROT are left as they are: this calibration (frame sensor) determined "
                "no rotation."]
    assert rot.nearest is not None  # every mode but "keep" has one
    lines = [f"# CAL_MAG{instance}_PRIO is left as it is.",
             f"# mounting rotation {rot.fitted_deg:.2f} deg; nearest orientation {rot.nearest.label}"]
    if rot.mode == "custom":
        assert rot.custom_rpy_deg is not None
        lines.append(f"# written exactly as ROTATION_CUSTOM: roll {rot.custom_rpy_deg[0]:.4f}, pitch "
                     f"{rot.custom_rpy_deg[1]:.4f}, yaw {rot.custom_rpy_deg[2]:.4f} deg (needs PX4 1.15 or later)")
    lines.append(f"# CAL_MAG{instance}_ROT acts on an external magnetometer; an internal one follows SENS_BOARD_ROT.")
    return lines


def unknown_mounting_note(cal: Calibration, form: AutopilotForm, instance: int) -> list[str]:
    """The warning for a rotation written as CAL_MAGn_ROT where the log does not tell whether the magnetometer is
    internal (``firmware_input.px4_external``): on an internal one PX4 applies SENS_BOARD_ROT instead (as logged,
    else 0, named as assumed), and what that loses costs heading."""
    rot = form.rotation
    if rot.mode == "keep":
        return []
    prov = read_provenance(cal.metadata)
    external, why = px4_external(prov)
    if external is not None:
        return []
    board = (prov or {}).get("board_rotation")
    # in the frame CAL_MAGn_ROT acts in (before the levelling, which acts on either alike): core.firmware's rule
    applied = board_rotation_matrix(board) if board is not None else np.eye(3)
    _, lost, cost = rotation_loss(applied, rot.fitted, rot.dip_deg)
    board_text = f"SENS_BOARD_ROT {int(board)} as logged" if board is not None else "SENS_BOARD_ROT 0 (assumed)"
    return [f"CAL_MAG{instance}_ROT is written for an external magnetometer; whether this one is internal is not "
            f"known ({why}): PX4 resets an internal one's CAL_MAGn_ROT to -1 and rotates it by SENS_BOARD_ROT "
            f"(sensor_calibration/Magnetometer.cpp), which with {board_text} loses {lost:.2f} deg of the mounting "
            f"rotation and costs up to {cost:.3f} deg of heading at level (dip {rot.dip_deg:.0f} deg)"]


def _correction_comment(cal: Calibration) -> list[str]:
    """How the firmware applies the parameters: ``Correct`` of the sensor_calibration library, or, for a log whose
    firmware has no CAL_MAGn_*ODIAG (``lacks_odiag``), its driver's diagonal scale (``export.px4_compose``)."""
    if lacks_odiag(cal):
        prov = read_provenance(cal.metadata) or {}
        form = px4_diagonal_form(prov.get("onboard_parameters") or {}, prov.get("calibration_slot"))
        diag = "scale = diag(XSCALE, YSCALE, ZSCALE)"
        if form == "sensors":
            return ["# the log's PX4 (CAL_MAGn_*COMP and _PRIO, no _ODIAG) applies (sensors module, "
                    "MagnetometerCalibration::Correct):", f"#   rotation * (scale * ((data + power * COMP) - OFF)), "
                    f"{diag} (gauss)"]
        driver = [f"# the log's PX4 has no CAL_MAGn_*ODIAG: its driver applies (MAGIOCSSCALE) scale * (data - OFF), "
                  f"{diag},", "#   and the sensors module the rotation after it (gauss)"]
        if form == "unsure":
            driver += ["#   (or, which its parameters do not tell, the sensors module's MagnetometerCalibration: "
                       "rotation * (scale * ((data + power * COMP) - OFF)): the same for these parameters)"]
        return driver
    return ["# PX4 applies (sensor_calibration/Magnetometer.hpp Correct): rotation * (scale * (data - OFF)),",
            "#   scale = [[XSCALE,XODIAG,YODIAG],[XODIAG,YSCALE,ZODIAG],[YODIAG,ZODIAG,ZSCALE]] (gauss)"]


def _compass_comment(cal: Calibration, instance: int, params: dict) -> tuple[list[str], list[str]]:
    who = compass_identity(cal)
    lines = [f"# slot: PX4 CAL_MAG{instance} (0-based); the calibration is of {who.describe('px4')}"]
    notes: list[str] = []
    recorded = who.slot("px4")
    if recorded is not None and recorded != instance:
        notes.append(f"the calibration is of PX4 slot CAL_MAG{recorded} but is written to CAL_MAG{instance} "
                     f"(--instance {instance}): no other CAL_MAGn_ID on the vehicle may hold the same device id")
    if f"CAL_MAG{instance}_ID" in params:
        dev = int(params[f"CAL_MAG{instance}_ID"])
        lines.append(f"# CAL_MAG{instance}_ID {dev} ({describe_device_id(dev, 'px4')}): PX4 applies this slot to "
                     "that sensor only; if another CAL_MAGn_ID holds the same id, clear it")
    else:
        lines.append(f"# CAL_MAG{instance}_ID not written: the calibration does not record the sensor's device id, "
                     f"so PX4 applies CAL_MAG{instance} only if the vehicle's CAL_MAG{instance}_ID already is this "
                     "sensor's (check it in QGroundControl)")
    return lines, notes


def params_file_text(cal: Calibration, *, instance: int = 0, counts_per_gauss: float | None = None,
                     options: ExportOptions = ExportOptions(), written: tuple[int, ...] = (),
                     shared_above: dict[str, str] | None = None) -> tuple[str, list[str]]:
    """The .params text of slot ``instance`` and its warnings (``written``: the slots the same file writes;
    ``shared_above``: the shared parameters earlier sections of the file set, ``options.set_above``)."""
    params, form = px4_parameters(cal, instance=instance, counts_per_gauss=counts_per_gauss, options=options)
    notes = (list(form.notes) + check_autopilot_form(form, PX4_LIMITS, options.allow_radius_out_of_range)
             + unknown_mounting_note(cal, form, instance))
    who, who_notes = _compass_comment(cal, instance, params)
    notes += who_notes
    lines = [
        f"# compasscal {__version__}: magnetometer calibration for PX4 slot CAL_MAG{instance}",
        *who,
        f"# model {cal.model}, frame {cal.frame}, field strength {form.field_strength:.6g} gauss: {form.field_source}",
        *_correction_comment(cal),
    ]
    lines += px4_motor_comment(form, params, instance, written, options.motor_written)
    lines += _rotation_comment(form, instance)
    lines += px4_lag_params(cal)[1] if options.mag_delay else []
    undetermined = undetermined_lag_note(cal)    # said whether or not the delay is written (one per vehicle)
    notes += [undetermined] if undetermined else []
    lines += [f"# WARNING: {n}" for n in notes]
    lines += ["#", "# Vehicle-Id Component-Id Name Value Type"]
    for name, value in params.items():
        ptype = param_type(name)
        if ptype == MAV_PARAM_TYPE_INT32 and float(value) != int(value):
            raise ExportError(f"internal: PX4 parameter {name} is INT32 but the value is {value}")
        text = str(int(value)) if ptype == MAV_PARAM_TYPE_INT32 else fmt_float(value)
        row = f"{options.sysid}\t{options.compid}\t{name}\t{text}\t{ptype}"
        lines.append(set_above(name, text, shared_above) or row)
    return "\n".join(lines) + "\n", notes


def write_params_file(cal: Calibration, path: str | os.PathLike, *, instance: int = 0,
                      counts_per_gauss: float | None = None, options: ExportOptions = ExportOptions()) -> list[str]:
    """Write the QGC .params file atomically; return the warnings (also written into the file as comments)."""
    text, notes = params_file_text(cal, instance=instance, counts_per_gauss=counts_per_gauss, options=options)
    write_text_atomic(path, text)
    return notes
