"""The readings a calibration was fitted to, re-expressed as the firmware's own raw input (its provenance).

``firmware_input(cal, autopilot)`` returns the calibration with ``raw`` the reading the firmware's calibration
parameters act on, so that the exporters' formulas apply unchanged, or refuses (ResidualRefused, exit 3) when that
cannot be done exactly:

* no provenance (older files, other tools): the readings are taken as the firmware's raw input, as before; except
  an older flight calibration of a DataFlash or ULog log, whose readings already had an orientation the file does
  not record: its rotation is not written (its cost is checked like any rotation loss).
* ArduPilot log: the DataFlash reader undoes the offsets and matrix but not the rotation, so its readings are
  ``R_cur s`` (body axes after COMPASS_ORIENTn, n the compass's state slot ``parameter_slot`` + 1, not its log
  instance + 1 when COMPASS_PRIOn_ID reorder the compasses: ``compasscal.export.compass``). A calibration without rotation (frame sensor) acts in exactly the
  axes ArduPilot corrects in: used as it is, orientation kept. One with a rotation, of an external compass, is
  composed with the current orientation: ``W_s = W R_cur``, ``o_s = R_cur^T o`` (exact); of an internal compass
  (COMPASS_EXTERNAL / EXTERN2 / EXTERN3 = 0, rotated by AHRS_ORIENTATION) the rotation cannot go into COMPASS_ORIENTn: its cost is checked
  like any other rotation loss.
* PX4 log, raw ``sensor_mag`` (sensor axes) paired with raw ``sensor_accel``: the fitted rotation maps into the
  accelerometer's own axes, which PX4 rotates by SENS_BOARD_ROT: ``W_s = R_board W`` (the levelling
  SENS_BOARD_*_OFF acts on both alike and cancels). A flight fit's W maps into the body axes of the logged
  attitude, which include the levelling R_level PX4 applies to every magnetometer on the left of its rotation
  (``core.firmware.px4_level_matrix``) but not SENS_BOARD_ROT for an external one (CAL_MAGn_ROT,
  ``core.firmware.px4_rotation_fate``): ``W_s = R_level^T W`` (an external one before PX4 1.12 was not levelled:
  ``core.firmware.carried_frames`` composes what its release applies); for an internal one PX4 applies R_level R_board,
  so what is lost is ``(R_level R_board)^T W``'s rotation.
  Only for an external magnetometer: PX4 resets an internal one's CAL_MAGn_ROT to -1 and rotates it by
  SENS_BOARD_ROT (src/lib/sensor_calibration/Magnetometer.cpp ``ParametersUpdate``: "internal mag, CAL_MAGx_ROT
  -1 ... internal sensors follow board rotation"; custom CAL_MAGn_ROLL/PITCH/YAW likewise only for external ones),
  so an internal magnetometer's fitted rotation is a loss, costed like ArduPilot's internal compass. Internal or
  external is read from the log (``px4_external``: CAL_MAGn_ROT -1 is PX4's own mark of an internal one; else
  ``sensor_mag.is_external`` where the log has it, else the device id's bus type as PX4 judges it: DroneCAN,
  serial, MAVLink, unknown external, simulation internal);
  when it is not known the rotation is written and the export warns with what it would cost on an internal one
  (``compasscal.export.px4``).
* PX4 data with the onboard calibration already applied (``vehicle_magnetometer``, pre-1.11 ``sensor_mag``,
  ``sensor_combined``): the fit is a residual on top of CAL_MAGn_* and the rotation PX4 applied after them; where
  the log records all of it, it is composed with them into a calibration of the raw reading
  (``compasscal.export.px4_compose``; a pre-1.11 driver-calibrated ``sensor_mag``, rotated only after, is refused), which then goes the way of a raw ``sensor_mag`` fit above; else refused,
  naming what is missing. A residual rotation fitted against an accelerometer (not a flight fit's attitude) is
  refused: the axes it maps into are not recorded.
* anything else (CSV, ROS bag, simulation): the sensor's own axes are the firmware's input; an ``--axes`` mapping A
  used when calibrating becomes part of the rotation: ``W_s = W A``, ``o_s = A^T o``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..data.axes import parse_axes
from ..data.calibration import Calibration
from ..core.errors import ExportError
from ..core.firmware import (CUSTOM_KINDS, FIRMWARE_NAMES, PX4_ATTITUDE_FRAME, a_firmware,  # noqa: F401
                             auto_writes_entry, not_an_orientation,
                             carried_frames, px4_board_label, px4_external, px4_level_matrix,
                             rotation_fate)   # (px4_external: px4.py)
from ..geometry.orientations import BY_VALUE, BY_VALUE_ARDUPILOT
from ..data.provenance import (ardupilot_extern_parameter, ardupilot_parameter_slot, read_provenance,
                               recorded_axes)
from ..core.limits import DEFAULT_DIP_DEG, MAX_HEADING_ERROR_DEG
from .options import ExportOptions
from .motor_evidence import mapped_interference
from .px4_compose import ResidualRefused, composed_notes as cal_notes, px4_composed
from .rotation import RotationLossError, calibration_dip_deg, describe_loss, plan_rotation, written_error

#: flight log formats whose readings carry the firmware's orientation (tlog and CSV name no firmware)
_LOG_FORMATS = ("dataflash", "bin", "ulog", "ulg")


@dataclass(frozen=True)
class FirmwareInput:
    """A calibration of the firmware's raw readings, and whether its rotation goes into the orientation parameter."""

    cal: Calibration
    rotatable: bool
    fixed_reason: str = ""                 # why the rotation cannot be written, when it cannot
    recorded_instance: int | None = None   # in the export's numbering (ArduPilot 1-based, PX4 slot)
    notes: list[str] = field(default_factory=list)
    #: PX4: whether the magnetometer is external (True), internal (False) or not known (None), and from what
    external: bool | None = None
    external_source: str = ""
    #: the custom-angle rotation parameters the log shows its firmware has (core.firmware.CUSTOM_KINDS), "" where
    #: it shows none (``custom_reason``: why), for a rotation that goes into the orientation parameter
    custom: str = ""
    custom_reason: str = ""
    #: whether the calibration is of a log of that autopilot (then its parameters tell which custom form it takes)
    from_log: bool = False


def _enum_matrix(value, what: str, table: dict = BY_VALUE) -> np.ndarray:
    try:
        return table[int(value)].matrix
    except (KeyError, TypeError, ValueError):
        raise ResidualRefused(not_an_orientation(value, what)) from None


def board_rotation_matrix(value) -> np.ndarray:
    """The matrix of PX4's SENS_BOARD_ROT ``value`` (ResidualRefused when it is no entry of the enum)."""
    return _enum_matrix(value, "SENS_BOARD_ROT")


def composed(cal: Calibration, left: np.ndarray, right: np.ndarray, what: str) -> Calibration:
    """W' = left W right, o' = right^T o, c' = right^T c (right orthogonal): the same correction of raw
    s = right^T m, interference coefficients included."""
    meta = {**cal.metadata, "composed_for_export": what}
    cal = mapped_interference(cal, right.T)
    return replace(cal, matrix=left @ cal.matrix @ right, offset=right.T @ cal.offset, covariance=None,
                   metadata=meta)


def firmware_input(cal: Calibration, autopilot: str, max_heading_error_deg: float = MAX_HEADING_ERROR_DEG,
                   allow_rotation_loss: bool = False) -> FirmwareInput:
    """``cal`` for ``autopilot``'s raw input (see the module docstring); ResidualRefused when not exact
    (``max_heading_error_deg``: what a composed residual may lose unless ``allow_rotation_loss``,
    ``px4_compose.px4_composed``)."""
    prov = read_provenance(cal.metadata)
    has_rotation = cal.frame == "accelerometer"
    flight = cal.metadata.get("flight") if isinstance(cal.metadata, dict) else None
    if prov is None and isinstance(flight, dict) and str(flight.get("format", "")).lower() in _LOG_FORMATS:
        # an older flight file: a log's readings already carry the orientation (ArduPilot COMPASS_ORIENTn, or
        # AHRS_ORIENTATION for an internal compass; PX4 SENS_BOARD_ROT) that the file does not record
        return FirmwareInput(cal, False, "the calibration file does not record the log's orientation parameters "
                                         "(COMPASS_ORIENTn / COMPASS_EXTERNAL, EXTERNn, SENS_BOARD_ROT), so the rotation its "
                                         "readings already had is unknown (an internal ArduPilot compass follows "
                                         "AHRS_ORIENTATION, not COMPASS_ORIENTn)")
    # no provenance (a live or older calibration): a plain table's, whose --axes mapping (input_axes) still counts
    prov = prov or {}
    source = prov.get("autopilot")
    if prov.get("onboard_calibration_applied"):
        if source == "px4" == autopilot and (isinstance(flight, dict) or not has_rotation):
            # the residual W maps into the logged readings' axes (a flight fit: the attitude's, which the logged
            # body axes are): composed with the onboard calibration, a fit of raw sensor_mag into them
            full = firmware_input(px4_composed(cal, max_heading_error_deg, allow_rotation_loss), autopilot,
                                  max_heading_error_deg, allow_rotation_loss)
            slot = prov.get("calibration_slot")
            return replace(full, notes=[f"the fit is a residual on top of the log's onboard calibration: it is "
                                        f"written composed with the log's CAL_MAG{slot}_*, so these parameters "
                                        "replace the vehicle's (they are not added to them); load them only on the "
                                        "vehicle whose parameters the log recorded, unchanged since",
                                        *cal_notes(full.cal), *full.notes])
        if source == "px4" == autopilot:
            raise ResidualRefused(
                "the calibration is a residual on top of the stored parameters (fitted to PX4 readings that already "
                "had the onboard calibration applied) with a rotation fitted against an accelerometer whose axes the "
                "file does not place relative to the logged field's, so it cannot be composed with them: calibrate "
                "without the rotation (--no-accel; export then composes it with the log's CAL_MAGn_*), fit the "
                "flight ('compasscal flight'), or use the residual with --format c/json")
        raise ResidualRefused(
            f"the calibration was fitted to {source or 'autopilot'} readings that already had the onboard "
            "calibration applied: it is a residual on top of the stored parameters, in a frame the log does not "
            "fully record (board rotation, levelling), so it cannot be written as the full calibration; record raw "
            "readings (PX4 1.11+ logs sensor_mag) and calibrate those, or use the residual with --format c/json")
    axes = recorded_axes(cal.metadata) or {"mag": "frd", "accel": "frd"}
    mag_axes, accel_axes = axes["mag"], axes["accel"]
    a_mag = parse_axes(mag_axes, allow_left_handed=True)
    if source is None:
        identity = np.allclose(a_mag, np.eye(3))
        if identity:
            return FirmwareInput(cal, has_rotation, "the calibration's frame is 'sensor' (no rotation was determined)")
        note = (f"the readings were mapped with --axes {mag_axes}: the sensor's own axes are the firmware's input, so "
                "that mapping is part of the orientation written")
        return FirmwareInput(composed(cal, np.eye(3), a_mag, f"axes {mag_axes}"), True, notes=[note])
    if source != autopilot:
        raise ResidualRefused(f"the calibration was fitted to {a_firmware(source)} log, whose readings are in "
                              f"{FIRMWARE_NAMES.get(source, source)}'s frames and units; export it with --format "
                              f"{source}, or recalibrate from {a_firmware(autopilot)} log")
    if not (np.allclose(a_mag, np.eye(3)) and np.allclose(parse_axes(accel_axes, allow_left_handed=True), np.eye(3))):
        raise ResidualRefused(f"the {source} log was read with --axes {mag_axes} / --accel-axes {accel_axes}; the "
                              "log's axes are the autopilot's own, so its parameters would act in other axes: "
                              "recalibrate without --axes")
    if autopilot == "ardupilot":
        # the compass's own state slot (COMPASS_ORIENTn / EXTERNn of the slot whose COMPASS_DEV_IDn is the MAG
        # instance's COMPASS_PRIOn_ID: compasscal.export.compass), else the log instance for older files
        state = ardupilot_parameter_slot(prov)
        recorded = None if state is None else state + 1
        if not has_rotation:
            return FirmwareInput(cal, False, "the calibration's frame is 'sensor' (no rotation was determined)",
                                 recorded)
        redo = ("fit it without a rotation ('compasscal flight --model iron')" if isinstance(flight, dict)
                else "calibrate without the accelerometer's rotation (--no-accel)")
        fate = rotation_fate(prov, recorded, ardupilot_extern_parameter(recorded or 1), redo)
        if fate.fate == "refused":
            raise ResidualRefused(fate.reason)
        if fate.fate == "dropped":
            return FirmwareInput(cal, False, fate.reason, recorded)
        sfx = "" if recorded in (None, 1) else str(recorded)
        r_cur = _enum_matrix(fate.orient, f"COMPASS_ORIENT{sfx}", BY_VALUE_ARDUPILOT)
        return FirmwareInput(composed(cal, np.eye(3), r_cur, f"COMPASS_ORIENT{sfx} {fate.orient}"),
                             True, recorded_instance=recorded, custom=fate.custom, custom_reason=fate.reason,
                             from_log=True)
    # px4: raw sensor_mag, paired with raw sensor_accel
    recorded = prov.get("calibration_slot")
    external, why = px4_external(prov)
    if not has_rotation:
        return FirmwareInput(cal, False, "the calibration's frame is 'sensor' (no rotation was determined)", recorded,
                             external=external, external_source=why)
    if isinstance(flight, dict):   # a flight fit's W maps into the logged attitude's body axes (core.firmware)
        prov = {**prov, "rotation_frame": PX4_ATTITUDE_FRAME}
    # (a composed residual's maps into the logged readings' body axes: px4_compose sets rotation_frame so)
    fate = rotation_fate(prov, None, "", "")
    if fate.fate == "refused":
        raise ResidualRefused(fate.reason)
    if fate.fate == "dropped":
        # the firmware applies R_board S to the raw reading whatever CAL_MAGn_ROT says: what is lost is W's rotation
        # beyond the one PX4 applies, in the frame W maps into (the attitude's body axes: R_board^T W; the raw
        # accelerometer's, which PX4 rotates by R_board too: W itself)
        if prov.get("rotation_frame") != PX4_ATTITUDE_FRAME:
            return FirmwareInput(cal, False, fate.reason, recorded, external=external, external_source=why)
        board = prov.get("board_rotation")
        if board is None:
            raise ResidualRefused(f"{fate.reason}, and the log does not record SENS_BOARD_ROT, so what the fitted "
                                  "rotation loses is unknown; fit without a rotation ('compasscal flight --model "
                                  "iron') or use a log that records it")
        applied = px4_level_matrix(prov) @ board_rotation_matrix(board)   # core.firmware.dropped_frame
        return FirmwareInput(composed(cal, applied.T, np.eye(3), f"{px4_board_label(prov)} (internal)"), False,
                             fate.reason, recorded, external=external, external_source=why)
    left, _ = carried_frames(prov, fate.orient)
    what = f"SENS_BOARD_ROT {fate.orient}" if fate.orient else "the logged attitude's body axes"
    if prov.get("rotation_frame") == PX4_ATTITUDE_FRAME and not np.allclose(left, np.eye(3)):
        what += " less the board levelling SENS_BOARD_X/Y/Z_OFF"
    return FirmwareInput(composed(cal, left, np.eye(3), what), True,
                         recorded_instance=recorded, external=external, external_source=why, custom=fate.custom,
                         custom_reason=fate.reason, from_log=True)


#: ArduPilot's orientation value of each custom form's slot (ROTATION_CUSTOM_OLD 100, ROTATION_CUSTOM_1/2 101/102)
_CUSTOM_VALUE = {"compass_cus": {1: 100}, "cust_rot": {1: 101, 2: 102}}


def custom_slots_in_use(cal: Calibration, kind: str) -> dict[int, str]:
    """ArduPilot custom rotation slot (1, 2; COMPASS_CUS: 1) -> what uses it on the vehicle, per the log's
    parameters: AHRS_ORIENTATION or another compass's COMPASS_ORIENTn set to its value (100 + n; COMPASS_CUS: 100,
    shared by every external compass). A file that does not record those (``rotation_parameters``, older files)
    counts a slot whose logged CUST_ROTn_* / COMPASS_CUS_* angles are not all zero as in use (the default is 0)."""
    prov = read_provenance(cal.metadata) or {}
    values = _CUSTOM_VALUE.get(kind, {})
    own = f"COMPASS_ORIENT{'' if prov.get('parameter_slot') in (None, 0) else prov['parameter_slot'] + 1}"
    orients = prov.get("rotation_parameters")
    used: dict[int, str] = {}
    if orients is not None:
        for name, value in orients.items():
            for slot, v in values.items():
                if name != own and value == v and (name.startswith("COMPASS") or kind == "cust_rot"):
                    used.setdefault(slot, f"{name} = {v}")
        return used
    params = prov.get("onboard_parameters") or {}
    for slot in values:
        names = (COMPASS_CUS_NAMES if kind == "compass_cus" else
                 tuple(f"CUST_ROT{slot}_{a}" for a in ("ROLL", "PITCH", "YAW")))
        angles = [params.get(n) for n in names]
        if any(a not in (None, 0, 0.0) for a in angles):
            used[slot] = f"the log's {names[0][:-5]}_* hold {', '.join(f'{a:g}' for a in angles if a is not None)} deg"
    return used


COMPASS_CUS_NAMES = ("COMPASS_CUS_ROLL", "COMPASS_CUS_PIT", "COMPASS_CUS_YAW")


def _free_slot(cal: Calibration, kind: str, preferred: int, taken: dict[int, str]) -> tuple[int | None, str]:
    """The custom slot to write (``preferred`` first), or None and what holds every one (the vehicle's
    parameters, or ``taken``: another compass of the same file)."""
    if kind == "px4":   # PX4's CAL_MAGn_ROLL/PITCH/YAW are each magnetometer's own
        return preferred, ""
    used = {**custom_slots_in_use(cal, kind), **taken}
    slots = sorted(_CUSTOM_VALUE[kind], key=lambda n: n != preferred)
    free = [n for n in slots if n not in used]
    if free:
        return free[0], ""
    form = ("COMPASS_CUS_* (this firmware's one custom compass rotation, shared by every compass set to 100)"
            if kind == "compass_cus" else "CUST_ROT1 and CUST_ROT2 (ArduPilot's two custom rotation slots)")
    return None, f"{form} in use: " + "; ".join(f"slot {n}: {what}" for n, what in sorted(used.items()))


@dataclass(frozen=True)
class EntryCost:
    """What the nearest enum entry would leave of a calibration's heading, as the export judges it."""

    judged_deg: float           # its drop with the calibration's own stated error (export.rotation.written_error)
    stated_deg: float | None    # that stated error alone (None: the calibration states none)
    text: str                   # the sentence saying so


def _enum_cost(source: FirmwareInput) -> EntryCost:
    """The nearest enum entry's ``EntryCost`` for ``source``: what ``core.firmware.auto_writes_entry`` decides on,
    so that auto takes the custom angles wherever the entry would be refused for its drop."""
    dip = calibration_dip_deg(source.cal)
    rot, _ = plan_rotation(source.cal.matrix, True, "enum", DEFAULT_DIP_DEG if dip is None else dip)
    loss = describe_loss(rot, "the nearest orientation")
    written = written_error(source.cal, rot)
    if rot.heading_cost_deg <= 0.0:
        return EntryCost(0.0, written.stated_deg, loss)
    return EntryCost(written.combined_deg, written.stated_deg,
                     loss if written.stated_deg is None else f"{loss}; {written.describe()}")


def resolve_rotation(cal: Calibration, autopilot: str, options: ExportOptions,
                     taken: dict[int, str] | None = None) -> tuple[ExportOptions, list[str]]:
    """``options`` with ``rotation`` "enum" or "custom", ``custom_kind`` and ``custom_slot`` set for ``cal``, and
    what to say of it. "auto" (the default) writes the nearest enum entry where what it drops costs no more than
    ``max_heading_error_deg`` (as "enum"), else custom angles where the calibration's log shows its firmware has them
    (``FirmwareInput.custom``, core.firmware.rotation_fate) in a custom slot nothing else uses (``custom_slots_in_use``
    and ``taken``: slots given to other compasses of the same file), else the nearest entry (costed, refused above
    the limit). ArduPilot hides CUST_ROTn_* until CUST_ROT_ENABLE = 1 and a reboot, so an enum entry that carries
    the rotation is the one that works on one load. "custom" writes the angles in the form the log shows (ArduPilot's
    CUST_ROT or its older COMPASS_CUS), in a free slot, noting where the log shows none. Resolved options come back
    unchanged; so does a calibration export refuses anyway."""
    if options.rotation == "enum" or (options.rotation == "custom" and options.custom_kind):
        return options, []
    try:
        source = firmware_input(cal, autopilot, options.max_heading_error_deg, options.allow_rotation_loss)
    except ResidualRefused:   # refused by the export itself (autopilot_form), with its reason
        return replace(options, rotation="enum" if options.rotation == "auto" else "custom",
                       custom_kind=options.custom_kind or "cust_rot"), []
    rotation = source.rotatable and cal.frame == "accelerometer"
    kind = source.custom if source.custom in CUSTOM_KINDS else "cust_rot"
    notes: list[str] = []
    if options.rotation == "auto":   # the rule: core.firmware.auto_writes_entry (flight counts what it drops)
        if not (rotation and source.custom):
            return replace(options, rotation="enum", custom_kind=kind), []
        cost = _enum_cost(source)
        loss = cost.text
        if auto_writes_entry(bool(source.custom), cost.judged_deg, cost.stated_deg, options.max_heading_error_deg):
            return replace(options, rotation="enum", custom_kind=kind), []
        slot, held = _free_slot(cal, kind, options.custom_slot, dict(taken or {}))
        if slot is None:
            if options.allow_rotation_loss:
                return replace(options, rotation="enum", custom_kind=kind), [f"no custom rotation is free ({held})"]
            newer = ", update to a firmware with CUST_ROT_ENABLE (two slots)" if kind == "compass_cus" else ""
            raise RotationLossError(f"{loss}, more than --max-heading-error {options.max_heading_error_deg:g} deg, "
                                    f"and no custom rotation is free to carry it ({held}); nothing written: set "
                                    f"what holds a slot to a standard orientation{newer}, mount the compass so an "
                                    "orientation entry carries its rotation, or pass --allow-rotation-loss to write "
                                    "the nearest entry anyway (its cost stated)")
        param = CUSTOM_KINDS[source.custom].format(slot=source.recorded_instance)
        notes.append(f"{loss} (more than --max-heading-error {options.max_heading_error_deg:g} deg), so it is written "
                     f"exactly as custom angles (--rotation auto: the log's parameters hold {param}, so its firmware "
                     "takes them); --rotation enum --allow-rotation-loss writes the nearest instead")
        return replace(options, rotation="custom", custom_kind=kind, custom_slot=slot), notes
    slot, held = (options.custom_slot, "") if not rotation else \
        _free_slot(cal, kind, options.custom_slot, dict(taken or {}))
    if slot is None:
        raise ExportError(f"--rotation custom: {held}; nothing written: free one on the vehicle, or use --rotation "
                          "enum (the nearest orientation, its cost checked against --max-heading-error)")
    if source.from_log and rotation and not source.custom:
        notes.append(f"--rotation custom: {source.custom_reason}; the custom angles written need a firmware that has "
                     "them (--rotation auto writes what the log's firmware takes)")
    return replace(options, custom_kind=kind, custom_slot=slot), notes
