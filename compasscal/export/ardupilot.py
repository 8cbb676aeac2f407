"""ArduPilot ``.param`` file: COMPASS_OFS*, COMPASS_DIA*, COMPASS_ODI*, COMPASS_SCALE* for one compass.

ArduPilot's correction (libraries/AP_Compass/AP_Compass_Backend.cpp, ``AP_Compass_Backend::correct_field``)::

    mag += offsets;                       // COMPASS_OFS{,2,3}_{X,Y,Z}, mGauss -- ArduPilot ADDS the offsets
    if (have_scale_factor(i)) mag *= scale_factor;   // COMPASS_SCALE{,2,3}, used when 0.85 <= s <= 1.4
    mat = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]];   // symmetric
    mag = mat * mag;
    mag += motor_offset;                  // COMPASS_MOT* * current or throttle (COMPASS_MOTCT), compasscal.export.motor

so with compasscal's ``W (raw - o)`` = ``R S (raw - o)`` and the firmware's rotation E (COMPASS_ORIENTn; see
``compasscal.export.rotation``): OFS = -E o (mGauss, body axes), [DIA, ODI] = E S E^T, SCALE = 1, ORIENT = E;
SCALE only where the log's firmware has it (ArduPilot 4.0+, PR #12899: ``core.firmware.ardupilot_lacks_compass_scale``;
before it correct_field applies no scale factor, and the file's header says it is not written).
Parameter names per compass (AP_Compass.cpp ``Compass::var_info``): "OFS", "OFS2", "OFS3", "DIA"/"DIA2"/"DIA3",
"ODI"/"ODI2"/"ODI3", "SCALE"/"SCALE2"/"SCALE3"; vector parameters get _X/_Y/_Z.

Which slot: every parameter written here (OFS, DIA, ODI, SCALE, MOT, ORIENT) belongs to the compass's *state*
slot, ``_state[k]``, not to the priority its MAG messages log (``compasscal.export.compass`` quotes the source): the
default ``instance`` is the calibration's ``parameter_slot`` + 1 (the slot whose COMPASS_DEV_IDn is the sensor the log
names by COMPASS_PRIOn_ID), or the log instance + 1 for files that do not record it, the same slot unless the
priorities were reordered. ``--instance N`` overrides it and means that state slot too: parameters COMPASS_OFSN...,
acting on whichever sensor has COMPASS_DEV_IDN on the vehicle (the file says which device it should be). The correction is applied after
``rotate_field`` (COMPASS_ORIENTn for an external compass, AHRS_ORIENTATION for an internal one), i.e. in body axes.
A calibration with ``frame="accelerometer"`` carries the rotation (written as COMPASS_ORIENTn); one with
``frame="sensor"`` determines none, so its readings must already be in body axes (as the DataFlash reader returns
them) and COMPASS_ORIENTn is left as it is.

File format: one ``NAME,VALUE`` per line, ``#`` comments -- what Mission Planner writes and both Mission Planner
and MAVProxy/pymavlink (``mavparm.MAVParmDict.load``: strips ``#`` comments, accepts ',' or blanks) load.
"""

from __future__ import annotations

import dataclasses
import os

from .._version import __version__
from ..core.atomic import write_text_atomic
from ..data.calibration import Calibration
from ..data.provenance import ardupilot_extern_parameter, read_provenance
from ..core.errors import ExportError
from ..core.firmware import ardupilot_lacks_compass_scale
from ..geometry.orientations import CUSTOM_ARDUPILOT
from .compass import compass_identity, describe_device_id, onboard_device_id, slot_of_device
from .firmware_input import resolve_rotation
from .form import ARDUPILOT_LIMITS, AutopilotForm, autopilot_form, check_autopilot_form
from .lag import lag_comment
from .motor import ardupilot_motor_comment, ardupilot_motor_params
from .onboard import identity_parameters, scale_side_effects
from .options import ExportOptions, check_instance, fmt_float, set_above

#: ArduPilot's custom compass rotations, in the form the log shows its firmware has (``core.firmware.CUSTOM_KINDS``,
#: ``ExportOptions.custom_kind``): AP_CustomRotations, CUST_ROT_ENABLE and CUST_ROTn_ROLL/PITCH/YAW define
#: ROTATION_CUSTOM_n = 100 + n, n = 1 or 2 (``ExportOptions.custom_slot``; not in ArduPlane 4.2.3); before it one
#: custom rotation shared by every external compass: COMPASS_ORIENTn = 100 (ROTATION_CUSTOM) with COMPASS_CUS_ROLL /
#: PIT / YAW (AP_Compass_Backend::rotate_field, ``_custom_external_rotation``, built once: reboot after setting)
ROTATION_CUSTOM_OLD = 100
COMPASS_CUS = ("COMPASS_CUS_ROLL", "COMPASS_CUS_PIT", "COMPASS_CUS_YAW")


def _suffix(instance: int) -> str:
    check_instance("ardupilot", instance)
    return "" if instance == 1 else str(instance)


def custom_param_text(instance: int, slot: int = 1, kind: str = "cust_rot") -> str:
    if kind == "compass_cus":
        return (f"COMPASS_ORIENT{_suffix(instance)} = {ROTATION_CUSTOM_OLD} with COMPASS_CUS_ROLL/PIT/YAW (the "
                "firmware's one custom compass rotation, shared by every compass set to 100; reboot after setting)")
    return (f"COMPASS_ORIENT{_suffix(instance)} = {CUSTOM_ARDUPILOT - 1 + slot} with CUST_ROT_ENABLE = 1 and "
            f"CUST_ROT{slot}_ROLL/PITCH/YAW (ArduPilot with custom rotations, whose parameters hold CUST_ROT_ENABLE; "
            "reboot after setting CUST_ROT_ENABLE)")


def ardupilot_parameters(cal: Calibration, *, instance: int = 1, counts_per_gauss: float | None = None,
                         options: ExportOptions = ExportOptions()) -> tuple[dict[str, float], AutopilotForm]:
    """Parameter name -> value for compass ``instance`` (1..3), and the form they express."""
    sfx = _suffix(instance)
    options, rotation_notes = resolve_rotation(cal, "ardupilot", options)
    cal, identity_notes = identity_parameters(cal, "ardupilot", instance)
    form = autopilot_form(cal, "mgauss", counts_per_gauss, label="ArduPilot", correction_frame="body",
                          options=options, custom_param=custom_param_text(instance, options.custom_slot,
                                                                          options.custom_kind))
    form.notes[:0] = identity_notes + rotation_notes
    s, o = form.matrix, form.offset
    params: dict[str, float] = {}
    for i, axis in enumerate("XYZ"):
        params[f"COMPASS_OFS{sfx}_{axis}"] = float(-o[i])  # ArduPilot adds offsets: field += OFS
    for i, axis in enumerate("XYZ"):
        params[f"COMPASS_DIA{sfx}_{axis}"] = float(s[i, i])
    for axis, (i, j) in zip("XYZ", ((0, 1), (0, 2), (1, 2))):
        params[f"COMPASS_ODI{sfx}_{axis}"] = float(s[i, j])
    if not ardupilot_lacks_compass_scale(read_provenance(cal.metadata) or {}):   # a parameter the firmware has
        params[f"COMPASS_SCALE{sfx}"] = 1.0
    rot = form.rotation
    if rot.mode == "enum":
        assert rot.nearest is not None  # an enum rotation has its entry
        params[f"COMPASS_ORIENT{sfx}"] = float(rot.nearest.value)
    elif rot.mode == "custom" and options.custom_kind == "compass_cus":
        assert rot.custom_rpy_deg is not None  # a custom rotation has its angles
        params[f"COMPASS_ORIENT{sfx}"] = float(ROTATION_CUSTOM_OLD)
        params.update(zip(COMPASS_CUS, rot.custom_rpy_deg))
    elif rot.mode == "custom":
        assert rot.custom_rpy_deg is not None  # a custom rotation has its angles
        params[f"COMPASS_ORIENT{sfx}"] = float(CUSTOM_ARDUPILOT - 1 + options.custom_slot)
        params["CUST_ROT_ENABLE"] = 1.0
        for name, value in zip(("ROLL", "PITCH", "YAW"), rot.custom_rpy_deg):
            params[f"CUST_ROT{options.custom_slot}_{name}"] = value
    # motor compensation: the fit's term, or zeros for a compensation the reader undid (export.motor)
    params.update(ardupilot_motor_params(form, instance=instance, shared_motct=options.shared_motct))
    return params, form


def _enable_comment(cal: Calibration, slot: int) -> str:
    """How to load CUST_ROTn_*: ArduPilot creates them only once CUST_ROT_ENABLE = 1 and the board rebooted
    (AP_CustomRotations var_info, AP_PARAM_FLAG_ENABLE), so a first load sets CUST_ROT_ENABLE and skips them."""
    enabled = ((read_provenance(cal.metadata) or {}).get("onboard_parameters") or {}).get("CUST_ROT_ENABLE")
    if enabled is not None and float(enabled) == 1.0:
        return (f"# the log has CUST_ROT_ENABLE = 1, so CUST_ROT{slot}_* load with this file; reboot after loading "
                "(the custom rotation is built at boot)")
    state = "0 in the log" if enabled is not None else "not recorded"
    return (f"# LOAD TWICE: CUST_ROT_ENABLE is {state}, and ArduPilot shows CUST_ROT{slot}_ROLL/PITCH/YAW only once "
            "CUST_ROT_ENABLE = 1 and the board rebooted: load this file, reboot, load it again, reboot (one load "
            "sets the orientation without its angles)")


def _rotation_comment(form: AutopilotForm, instance: int, slot: int, kind: str) -> list[str]:
    rot, sfx = form.rotation, _suffix(instance)
    if rot.mode == "keep":
        return [f"# COMPASS_ORIENT{sfx} is left as it is: this calibration (frame sensor) determined no rotation, so "
                "its readings must be in the axes ArduPilot corrects in (body, after COMPASS_ORIENT)."]
    assert rot.nearest is not None  # every mode but "keep" has one
    lines = [f"# mounting rotation {rot.fitted_deg:.2f} deg; nearest orientation {rot.nearest.label}"]
    if rot.mode == "custom":
        assert rot.custom_rpy_deg is not None
        how = ("ROTATION_CUSTOM (COMPASS_CUS_*, one rotation shared by every compass set to 100; reboot after "
               "setting)" if kind == "compass_cus" else
               f"ROTATION_CUSTOM_{slot} (needs a firmware with CUST_ROT_ENABLE and a reboot after setting it)")
        lines.append(f"# written exactly as {how}: roll {rot.custom_rpy_deg[0]:.4f}, pitch "
                     f"{rot.custom_rpy_deg[1]:.4f}, yaw {rot.custom_rpy_deg[2]:.4f} deg (Rz(yaw) Ry(pitch) Rx(roll))")
    extern = ardupilot_extern_parameter(instance)
    lines.append(f"# COMPASS_ORIENT{sfx} acts on an external compass ({extern} 1 or 2); an internal one "
                 f"follows AHRS_ORIENTATION instead: set {extern} = 2 to use this orientation.")
    return lines


def _limits(options: ExportOptions):
    if options.offsets_max_mgauss is None:
        return ARDUPILOT_LIMITS
    return dataclasses.replace(
        ARDUPILOT_LIMITS, offset_max=float(options.offsets_max_mgauss),
        offset_source=f"COMPASS_OFFS_MAX {options.offsets_max_mgauss:g} mGauss (--offsets-max; the pre-arm check "
                      "fails with 'Compass offsets too high')")


def _compass_comment(cal: Calibration, instance: int) -> tuple[list[str], list[str]]:
    """Which physical compass the offsets belong to (COMPASS_DEV_IDn, read-only on the vehicle: not written), and
    a warning when the slot written is not the one the calibration was recorded in."""
    who = compass_identity(cal)
    sfx = _suffix(instance)
    lines = [f"# slot: ArduPilot compass {instance} (1-based; parameters COMPASS_OFS{sfx}_*); the calibration is of "
             f"{who.describe('ardupilot')}"]
    notes: list[str] = []
    recorded = who.slot("ardupilot")
    if recorded is not None and recorded != instance:
        notes.append(f"the calibration is of ArduPilot compass {recorded} (COMPASS_OFS{_suffix(recorded)}_*; "
                     f"{who.describe('ardupilot')}) but is written to compass {instance} (--instance "
                     f"{instance}): check COMPASS_DEV_ID{sfx} on the vehicle is that sensor")
    dev = who.device_id
    if dev is not None:
        lines.append(f"# these offsets belong to the device with COMPASS_DEV_ID{sfx} = {dev} "
                     f"({describe_device_id(dev, 'ardupilot')}); check it on the vehicle before loading "
                     "(COMPASS_OFSn... follow COMPASS_DEV_IDn, not the priority order COMPASS_PRIOn_ID the log's MAG instances follow)")
        onboard = onboard_device_id(cal, "ardupilot", instance)
        if onboard is not None and onboard != dev:
            right = slot_of_device(cal, "ardupilot", dev)
            # no logged slot held the sensor (the log's priority names a device none of its DEV_IDn is): the slot
            # recorded is this one, so "without --instance" would only repeat this refusal
            free = [str(k) for k in (1, 2, 3) if onboard_device_id(cal, "ardupilot", k) is None]
            fix = (f"export with --instance {right} (COMPASS_DEV_ID{_suffix(right)} is {dev}), or without "
                   "--instance (the file records the slot)" if right is not None else
                   f"no COMPASS_DEV_IDn in the log is {dev}, so the log does not say which slot holds it: find it "
                   "among COMPASS_DEV_ID, COMPASS_DEV_ID2, COMPASS_DEV_ID3 on the vehicle and export with that "
                   f"--instance ({' or '.join(free)}: no other sensor's in the log)" if free else
                   f"no COMPASS_DEV_IDn in the log is {dev} and every slot holds another sensor, so the log has no "
                   "slot for it: calibrate from a log recorded with the sensor in a compass slot")
            raise ExportError(f"the log's COMPASS_DEV_ID{sfx} is {onboard} (0x{onboard:06x}), not the calibrated "
                              f"sensor's {dev} (0x{dev:06x}): compass {instance}'s parameters would correct another "
                              f"sensor with this one's calibration; {fix}")
    else:
        lines.append(f"# the calibration does not record the sensor's device id: check COMPASS_DEV_ID{sfx} on the "
                     "vehicle is the compass these readings came from")
    return lines, notes


def param_file_text(cal: Calibration, *, instance: int = 1, counts_per_gauss: float | None = None,
                    options: ExportOptions = ExportOptions(), written: tuple[int, ...] = (),
                    rotation_notes: list[str] | None = None,
                    shared_above: dict[str, str] | None = None) -> tuple[str, list[str]]:
    """The .param text of compass ``instance`` and its warnings (``written``: the other compasses in the file;
    ``rotation_notes``: what resolving ``options`` said, where the caller resolved them; ``shared_above``: the
    shared parameters earlier sections of the file set, ``options.set_above``)."""
    options, resolved_notes = resolve_rotation(cal, "ardupilot", options)
    rotation_notes = list(rotation_notes or []) + resolved_notes
    params, form = ardupilot_parameters(cal, instance=instance, counts_per_gauss=counts_per_gauss, options=options)
    form.notes[:0] = rotation_notes
    sfx = _suffix(instance)
    no_scale = f"COMPASS_SCALE{sfx}" not in params   # the log's firmware has none (before ArduPilot 4.0)
    notes = list(form.notes) + check_autopilot_form(form, _limits(options)) + (
        [] if no_scale else scale_side_effects(cal, instance, written))
    who, who_notes = _compass_comment(cal, instance)
    notes += who_notes
    lines = [
        f"# compasscal {__version__}: magnetometer calibration for ArduPilot compass {instance}",
        *who,
        f"# model {cal.model}, frame {cal.frame}, field strength {form.field_strength:.6g} mGauss: {form.field_source}",
        "# ArduPilot applies (AP_Compass_Backend.cpp): field = rotate_field(raw) (COMPASS_ORIENT), then correct_field:",
        "#   field += OFS;" + ("" if no_scale else " field *= SCALE;"),
        "#   field = [[DIA_X,ODI_X,ODI_Y],[ODI_X,DIA_Y,ODI_Z],[ODI_Y,ODI_Z,DIA_Z]] * field   (mGauss, body axes)",
        *([f"# COMPASS_SCALE{sfx} is not written: the log's parameters hold no COMPASS_SCALEn, so its firmware has "
           "none (ArduPilot added it in 4.0) and applies no scale factor; DIA/ODI carry the whole scale"]
          if no_scale else []),
    ]
    motor_lines, motor_notes = ardupilot_motor_comment(form, params, instance, written, options.motor_written)
    lines += motor_lines
    notes += motor_notes
    lines += _rotation_comment(form, instance, options.custom_slot, options.custom_kind)
    if form.rotation.mode == "custom" and options.custom_kind == "cust_rot":
        lines.append(_enable_comment(cal, options.custom_slot))
    lines += lag_comment(cal, "ardupilot")
    if options.offsets_max_mgauss is not None:
        lines.append(f"# offsets checked against COMPASS_OFFS_MAX {options.offsets_max_mgauss:g} (set it on the vehicle)")
    lines += [f"# WARNING: {n}" for n in notes]
    for name, value in params.items():
        shown = fmt_float(value)
        lines.append(set_above(name, shown, shared_above) or f"{name},{shown}")
    return "\n".join(lines) + "\n", notes


def write_param_file(cal: Calibration, path: str | os.PathLike, *, instance: int = 1,
                     counts_per_gauss: float | None = None, options: ExportOptions = ExportOptions()) -> list[str]:
    """Write the .param file atomically; return the warnings (also written into the file as comments)."""
    text, notes = param_file_text(cal, instance=instance, counts_per_gauss=counts_per_gauss, options=options)
    write_text_atomic(path, text)
    return notes
