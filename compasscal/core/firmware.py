"""Fixed facts of the autopilot firmwares that several layers state: the compass delay ArduPilot's EKFs assume, and
whether a compass's orientation parameter can carry a fitted rotation (``rotation_fate``: the rule ``export`` applies
when it writes a calibration and ``flight`` when it chooses a model, so that it chooses only what export writes).

ArduPilot's EKFs fuse a compass reading against their state at the reading's time minus a fixed delay that no
parameter sets: EKF1 (``AP_NavEKF``) ``msecMagDelay(40)``; EKF2 (AP_NavEKF2.h ``const uint8_t magDelay_ms = 60``)
and EKF3 (AP_NavEKF3.h ``const uint16_t magDelay_ms = 60; // Magnetometer measurement delay (msec)``), used as
``magDataNew.time_ms = imuSampleTime_ms - magDelay_ms`` (then half the filter step, 5-10 ms with the loop rate,
not modelled here). A magnetometer whose own lag differs from that delay costs heading while turning: the cost of
the difference, not of the lag.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .px4_release import px4_levels_external
from ..geometry.orientations import (BY_VALUE, BY_VALUE_ARDUPILOT, CUSTOM_ARDUPILOT, Orientation, nearest_orientation,
                                     orientation_matrix, rotation_angle_deg, rotation_heading_cost_deg)

#: the magnetometer delay each ArduPilot EKF assumes (ms), by EKF (AHRS_EKF_TYPE)
ARDUPILOT_EKF_MAG_DELAY_MS = {1: 40.0, 2: 60.0, 3: 60.0}


def ardupilot_text(vehicle_log: bool = False) -> str:
    """What ArduPilot's fixed compass delay means for a lag measured in a recording that is not a flight fit of the
    vehicle's own log (``compasscal flight`` fits and costs that at the log's EKF delay). A recording that is no
    vehicle log measures its own magnetometer and gyro samples' timing, not the vehicle's compass driver timing; a
    vehicle log given to calibrate (``vehicle_log``) measures the vehicle's, but was not fitted at the EKF's delay.
    Either way what the fixed delay leaves on the vehicle is not measured: no cost is stated for it (an outside
    review found 3-15 deg stated from hand-held recordings' 9-12 ms lags, a figure the recording cannot support).
    The same rule decides PX4's EKF2_MAG_DELAY (``export.lag.px4_lag_params``): written from vehicle logs only."""
    d = ARDUPILOT_EKF_MAG_DELAY_MS
    why = ("this log's lag is the vehicle's magnetometer against its gyro, but calibrate did not fit at that delay"
           if vehicle_log else "this recording's lag is between its own magnetometer and gyro samples, not the "
           "vehicle's compass timing")
    return (f"ArduPilot's EKF fuses every compass reading as {d[3]:g} ms late (EKF2/EKF3's fixed magDelay_ms; EKF1 "
            f"{d[1]:g} ms), whatever the sensor's own delay: {why}, so what that delay leaves on an ArduPilot "
            "vehicle is not measured here (`compasscal flight` on the vehicle's log fits at its EKF's delay and costs "
            "the rest)")


#: how a message names each firmware
FIRMWARE_NAMES = {"ardupilot": "ArduPilot", "px4": "PX4"}


def a_firmware(name: Any) -> str:
    """The firmware ``name`` ("ardupilot", "px4") as a message says it, with its article: "an ArduPilot", "a PX4"."""
    shown = FIRMWARE_NAMES.get(str(name), str(name))
    return f"{'an' if shown[:1].lower() in 'aeiou' else 'a'} {shown}"


#: ROTATION_ROLL_90_PITCH_68_YAW_293: ArduPilot applies it as a hand-written matrix that is not a rotation
#: (compasscal.geometry.orientations), so nothing can be composed with it
NOT_A_ROTATION = 38
_ARDUPILOT_VALUES = frozenset(BY_VALUE_ARDUPILOT)
_PX4_VALUES = frozenset(BY_VALUE)

#: PX4's verdict on a magnetometer from its device id's bus_type (lib/drivers/device/Device.hpp DeviceBusType:
#: UNKNOWN 0, I2C 1, SPI 2, UAVCAN 3, SIMULATION 4, SERIAL 5, MAVLINK 6), as src/lib/sensor_calibration/Utilities.cpp
#: ``DeviceExternal`` gives it (commit 172eda5f; later device::device_is_external, the same cases): ``case
#: DeviceBusType_UAVCAN / _SERIAL / _MAVLINK / _UNKNOWN: external = true``, ``case DeviceBusType_SIMULATION:
#: external = false``. I2C and SPI are external or not by the board's bus (px4_i2c_device_external,
#: px4_spi_bus_external), which a log does not record: not known from the id.
PX4_BUS_EXTERNAL = {0: (True, "UNKNOWN"), 3: (True, "UAVCAN"), 4: (False, "SIMULATION"), 5: (True, "SERIAL"),
                    6: (True, "MAVLINK")}


def px4_lacks(params: Mapping[str, Any], slot: Any, name: str) -> bool:
    """Whether the PX4 firmware of a log lacks CAL_MAG{slot}_{X,Y,Z}{name} ("ODIAG": a diagonal scale only, before
    the sensor_calibration library; "COMP": no power compensation, before PX4 1.11), as its logged parameters
    ``params`` show: the slot's CAL_MAGn_*OFF logged (so its parameters are), not every axis of ``name`` (a firmware
    without them logs none of their names). False where the log records no such slot. The one test of
    ``export.px4_compose``, ``export.px4`` and the benchmarks' MAGFit peer."""
    if slot is None or f"CAL_MAG{slot}_XOFF" not in params:
        return False
    return not all(f"CAL_MAG{slot}_{a}{name}" in params for a in "XYZ")


def ardupilot_lacks_compass_scale(prov: Mapping[str, Any]) -> bool:
    """Whether the ArduPilot firmware of the log of provenance ``prov`` lacks COMPASS_SCALE{,2,3} (added in ArduPilot
    4.0, PR #12899, "Added estimation of compass scale factor"; ArduCopter 3.3 has none), as its logged parameters
    show: the parameters kept for the scale check (``scale_parameters``: every COMPASS_SCALEn, COMPASS_PRIOn_ID and
    COMPASS_DEV_IDn the log has) hold a COMPASS_DEV_IDn, so the log recorded its compass parameters, but no
    COMPASS_SCALEn (a firmware with them logs all three) and no COMPASS_PRIOn_ID (ArduPilot 4.1+, after the scale: a
    firmware with them has it). False where the log or the file does not say."""
    params = prov.get("scale_parameters") if prov.get("autopilot") == "ardupilot" else None
    if not isinstance(params, Mapping) or not any(str(k).startswith("COMPASS_DEV_ID") for k in params):
        return False
    return not any(str(k).startswith(("COMPASS_SCALE", "COMPASS_PRIO")) for k in params)


@dataclass(frozen=True)
class RotationFate:
    """What a compass's firmware does with a fitted rotation (a calibration in frame "accelerometer"):
    ``carried`` (its orientation parameter holds it; ``orient``: the entry the fitted rotation is composed with,
    ``orientation_frames``: the value ArduPilot's readings were rotated by; PX4's SENS_BOARD_ROT for a rotation into
    the raw accelerometer's axes, 0 for one into the logged attitude's body axes, ``PX4_ATTITUDE_FRAME``), ``dropped`` (the parameter cannot carry it: export writes the symmetric part and costs
    the rest, ``reason`` says why) or ``refused`` (export refuses the calibration outright, ``reason``). A carried
    rotation is carried exactly only by custom angles: ``custom`` names the parameters the log shows its firmware
    has (``custom_rotation``), "" where it shows none (``reason`` then says so: only the nearest enum entry)."""

    fate: str
    reason: str = ""
    orient: int | None = None
    custom: str = ""


def not_an_orientation(value: Any, what: str) -> str:
    """The refusal of an orientation parameter that is no entry of the shared enum."""
    return (f"the log's {what} is {value!r}, which is not an orientation of the shared enum (custom rotations "
            f"{CUSTOM_ARDUPILOT - 1}..{CUSTOM_ARDUPILOT + 1} keep their angles in parameters the log's compass set "
            "does not hold); record with a standard orientation or calibrate a CSV of the raw sensor")


def _enum_value(value: Any, table: frozenset[int]) -> int | None:
    try:
        v = int(value)
        return v if v in table else None
    except (TypeError, ValueError):
        return None


def ardupilot_rotation_fate(onboard: Mapping[str, Any], orient_name: str, extern_name: str,
                            redo: str) -> RotationFate:
    """ArduPilot (the compass's own ``orient_name`` COMPASS_ORIENTn and ``extern_name`` COMPASS_EXTERNAL/EXTERNn, as
    the log recorded them in ``onboard``; ``redo``: how to fit without a rotation): the DataFlash reader undoes
    the offsets and matrix but not the rotation, so a fitted rotation is composed with the current orientation --
    refused where the log does not record it or it is no enum entry; dropped for an internal compass (EXTERN 0,
    rotated by AHRS_ORIENTATION) and for orientation 38 (not a rotation)."""
    extern = onboard.get(extern_name)
    if extern is None or orient_name not in onboard:
        missing = " / ".join(n for n in (extern_name, orient_name) if n not in onboard)
        return RotationFate("refused", f"the log does not record {missing}, so the rotation its readings already "
                                       f"have is unknown; {redo}, or use a log that records it")
    if int(extern) == 0:
        return RotationFate("dropped", f"an internal compass ({extern_name} = 0) follows AHRS_ORIENTATION, not "
                                       "COMPASS_ORIENT")
    if onboard[orient_name] == NOT_A_ROTATION:   # like an internal compass: the rotation stays out
        return RotationFate("dropped", f"{orient_name} 38 (ROTATION_ROLL_90_PITCH_68_YAW_293) is applied by "
                                       "ArduPilot as a hand-written matrix that is not a rotation, so none can be "
                                       f"composed with it; to lose none, {redo}")
    value = _enum_value(onboard[orient_name], _ARDUPILOT_VALUES)
    if value is None:
        return RotationFate("refused", not_an_orientation(onboard[orient_name], orient_name))
    return RotationFate("carried", orient=value)


def px4_external(prov: Mapping[str, Any] | None) -> tuple[bool | None, str]:
    """Whether a PX4 log's magnetometer is external (True) or internal (False), None when the log does not tell,
    and what says so: its slot's CAL_MAGn_ROT as logged (PX4 keeps an internal one's at -1, Magnetometer.cpp
    ParametersUpdate; an external one's is its rotation, >= 0), else ``sensor_mag.is_external`` where the log has it
    (VehicleMagnetometer.cpp Run(): ``set_device_id(report.device_id, report.is_external)``), else its device id's
    bus type as PX4 judges it (``PX4_BUS_EXTERNAL``; an I2C or SPI id does not tell)."""
    if not prov:
        return None, "no log provenance"
    slot = prov.get("calibration_slot")
    rot = (prov.get("onboard_parameters") or {}).get(f"CAL_MAG{slot}_ROT") if slot is not None else None
    flag = prov.get("is_external")   # sensor_mag.is_external: what PX4 passed to the calibration (ulog._is_external)
    if rot is not None:
        also = "" if flag is None or flag == (int(rot) != -1) else \
            f" (sensor_mag.is_external says {'ex' if flag else 'in'}ternal)"
        return int(rot) != -1, f"CAL_MAG{slot}_ROT = {int(rot)} in the log{also}"
    if isinstance(flag, bool):
        return flag, f"sensor_mag.is_external = {str(flag).lower()} in the log"
    dev = prov.get("device_id")
    if dev:   # 0 is no device id (PX4 finds no calibration slot for it), not bus type UNKNOWN
        verdict = PX4_BUS_EXTERNAL.get(int(dev) & 0x7)
        if verdict is not None:
            return verdict[0], f"a {verdict[1]} device id, which PX4 takes as {'ex' if verdict[0] else 'in'}ternal"
    return None, ("the log records no CAL_MAGn_ROT for it" if prov.get("autopilot") == "px4"
                  else "not a PX4 log")


#: provenance key ``rotation_frame``: what a fitted rotation maps the raw sensor_mag into. "attitude" for a flight
#: fit (the body axes of the logged vehicle_attitude, which PX4 estimates from the board-rotated IMU); absent for a
#: fit against raw sensor_accel (its own axes, before SENS_BOARD_ROT)
PX4_ATTITUDE_FRAME = "attitude"

#: provenance key ``board_level_deg``: PX4's SENS_BOARD_X_OFF, _Y_OFF, _Z_OFF as logged (deg)
PX4_LEVEL_NAMES = ("SENS_BOARD_X_OFF", "SENS_BOARD_Y_OFF", "SENS_BOARD_Z_OFF")


def px4_level_matrix(prov: Mapping[str, Any]) -> np.ndarray:
    """PX4's board levelling R_level from SENS_BOARD_X/Y/Z_OFF (provenance ``board_level_deg``; the identity, PX4's
    default 0, where not recorded). PX4-Autopilot src/lib/sensor_calibration/Utilities.cpp
    ``GetSensorLevelAdjustment`` (commit 172eda5f, lines ~207-216): ``return Eulerf{radians(x_offset),
    radians(y_offset), radians(z_offset)}``, i.e. roll X_OFF, pitch Y_OFF, yaw Z_OFF, as ``Dcmf`` = Rz Ry Rx; and
    Magnetometer.cpp ``set_rotation`` (commit 3e1c9d75, line ~149): ``_rotation = Dcmf(GetSensorLevelAdjustment())
    * get_rot_matrix(rotation)``, "always apply board level adjustments": on the LEFT, for every magnetometer,
    internal (rotation = SENS_BOARD_ROT) and external (CAL_MAGn_ROT; custom angles likewise, set_custom_rotation);
    Accelerometer.cpp / Gyroscope.cpp ``set_rotation`` the same, so the logged attitude includes it. An external
    magnetometer before PX4 1.12 was not levelled: what a magnetometer gets is ``px4_mag_level_matrix``."""
    level = prov.get("board_level_deg")
    return np.eye(3) if not level else orientation_matrix(*(float(v) for v in level))


def px4_mag_level_matrix(prov: Mapping[str, Any]) -> np.ndarray:
    """The levelling PX4 applies to the magnetometer of provenance ``prov`` (on the left of its rotation): R_level
    (``px4_level_matrix``) for an internal one and, from PX4 1.12 on, an external one; the identity for an external
    one (or one the log does not tell, which ``px4_rotation_fate`` carries as external) of a release before 1.12,
    which did not level it (``core.px4_release``: PX4-Autopilot #16127; before it Magnetometer.cpp gave an external
    magnetometer ``get_rot_matrix(CAL_MAGn_ROT)`` only, and voted_sensors_update.cpp before that library the same).
    A log whose version is unsure gets the current rule (the reader notes it: ``px4_levels_external``)."""
    if px4_external(prov)[0] is False or px4_levels_external(prov)[0]:
        return px4_level_matrix(prov)
    return np.eye(3)


def px4_board_label(prov: Mapping[str, Any]) -> str:
    """"SENS_BOARD_ROT b", with the levelling offsets where any is one (over ROTATION_TOL_DEG: a SITL log's 1e-6
    deg is float rounding) (what ``dropped_frame`` applies)."""
    level = prov.get("board_level_deg") or ()
    label = f"SENS_BOARD_ROT {prov.get('board_rotation')}"
    if any(abs(float(v)) >= ROTATION_TOL_DEG for v in level):
        label += f" with SENS_BOARD_X/Y/Z_OFF {'/'.join(f'{float(v):g}' for v in level)} deg"
    return label


def px4_rotation_fate(prov: Mapping[str, Any]) -> RotationFate:
    """PX4 (raw ``sensor_mag``), as src/lib/sensor_calibration/Magnetometer.cpp ``ParametersUpdate`` and
    ``set_rotation`` apply it: an external magnetometer's body field is ``R_level R(CAL_MAGn_ROT) S (m - o)``, an
    internal one's ``R_level R(SENS_BOARD_ROT) S (m - o)`` whatever CAL_MAGn_ROT says ("internal sensors follow
    board rotation"; it is reset to -1), and the accelerometer's ``R_level R(SENS_BOARD_ROT) a`` (Accelerometer.cpp,
    the same rule), R_level from SENS_BOARD_X/Y/Z_OFF (Utilities.cpp ``GetSensorLevelAdjustment``). So a rotation
    fitted against raw sensor_accel is carried as ``R_board W`` (``orient`` SENS_BOARD_ROT: refused where the log does
    not record it or it is no enum entry), one fitted against the logged attitude (a flight fit, ``rotation_frame``
    "attitude") as ``R_level^T W`` (``orient`` 0: SENS_BOARD_ROT does not act on an external magnetometer); dropped for
    an internal magnetometer (its cost: ``export.firmware_input``). The levelling R_level (``px4_level_matrix``)
    cancels for a fit against sensor_accel; a flight fit's W maps into the attitude's axes, which include it, so
    what CAL_MAGn_ROT must carry is ``R_level^T W`` (``carried_frames``)."""
    external, why = px4_external(prov)
    if external is False:
        return RotationFate("dropped", f"an internal magnetometer ({why}): PX4 resets its CAL_MAGn_ROT to -1 and "
                                       "rotates it by SENS_BOARD_ROT (sensor_calibration/Magnetometer.cpp)")
    if prov.get("rotation_frame") == PX4_ATTITUDE_FRAME:
        return RotationFate("carried", orient=0)
    board = prov.get("board_rotation")
    if board is None:
        return RotationFate("refused", "the log does not record SENS_BOARD_ROT, the rotation PX4 applies to the raw "
                                       "accelerometer the rotation was fitted against; calibrate with --no-accel or "
                                       "from a log that has it")
    value = _enum_value(board, _PX4_VALUES)
    if value is None:
        return RotationFate("refused", not_an_orientation(board, "SENS_BOARD_ROT"))
    return RotationFate("carried", orient=value)


#: the custom-angle parameters a firmware may have, as the log's parameter list shows them (a firmware without them
#: logs none of their names): ArduPilot's AP_CustomRotations (CUST_ROT_ENABLE, CUST_ROTn_ROLL/PITCH/YAW, orientation
#: 100 + n; not in ArduPlane 4.2.3, whose log has the older form), ArduPilot's older one custom compass rotation
#: shared by every compass (COMPASS_CUS_ROLL/PIT/YAW with COMPASS_ORIENTn = 100 ROTATION_CUSTOM, external compasses
#: only: AP_Compass_Backend::rotate_field ``_custom_external_rotation``), PX4's CAL_MAGn_ROLL/PITCH/YAW with
#: CAL_MAGn_ROT = 100 (sensor_calibration/Magnetometer.cpp ParametersUpdate, external magnetometers only)
CUSTOM_KINDS = {"cust_rot": "CUST_ROT_ENABLE", "compass_cus": "COMPASS_CUS_ROLL", "px4": "CAL_MAG{slot}_ROLL"}


def custom_rotation(prov: Mapping[str, Any]) -> tuple[str, str]:
    """Which custom-angle rotation parameters the firmware of the log of provenance ``prov`` has (a key of
    CUSTOM_KINDS), from the parameters the log records; "" and why where it shows none (a log of no autopilot, or
    one whose parameter list lacks them: an older firmware, or a calibration file written before they were kept)."""
    autopilot = prov.get("autopilot")
    params = prov.get("onboard_parameters") or {}
    if autopilot == "ardupilot":
        for kind in ("cust_rot", "compass_cus"):
            if CUSTOM_KINDS[kind] in params:
                return kind, ""
        if "rotation_parameters" not in prov:   # a file written before compasscal kept every orientation parameter
            return "", ("the calibration file records neither CUST_ROT_ENABLE (ArduPilot's custom rotations) nor "
                        "COMPASS_CUS_ROLL (its older COMPASS_ORIENTn = 100): its firmware has neither, or the file "
                        "predates compasscal recording them (calibrate the log again with this version to know)")
        return "", ("the log's parameters hold neither CUST_ROT_ENABLE (ArduPilot's custom rotations) nor "
                    "COMPASS_CUS_ROLL (its older COMPASS_ORIENTn = 100), so its firmware takes no custom compass "
                    "rotation")
    if autopilot == "px4":
        slot = prov.get("calibration_slot")
        name = CUSTOM_KINDS["px4"].format(slot=slot if slot is not None else "n")
        if slot is not None and name in params:
            return "px4", ""
        return "", (f"the log's parameters hold no {name} (PX4's custom magnetometer rotation, CAL_MAGn_ROT = 100), "
                    "so its firmware takes no custom rotation")
    return "", "not a log of an autopilot"


def rotation_fate(prov: Mapping[str, Any], compass: int | None, extern_name: str, redo: str) -> RotationFate:
    """What the firmware of the log of provenance ``prov`` does with a fitted rotation of its compass (``compass``:
    ArduPilot's 1-based state slot, None when not recorded; ``extern_name``: its COMPASS_EXTERNAL/EXTERNn; ``redo``:
    how to fit without a rotation): ``ardupilot_rotation_fate`` / ``px4_rotation_fate``, a carried one with the custom
    rotation parameters the log shows (``custom_rotation``); "carried" for a log of no autopilot (the sensor's own
    axes are the firmware's input: every model goes into the c/json export)."""
    autopilot = prov.get("autopilot")
    if autopilot == "ardupilot":
        sfx = "" if compass in (None, 1) else str(compass)
        fate = ardupilot_rotation_fate(prov.get("onboard_parameters") or {}, f"COMPASS_ORIENT{sfx}", extern_name, redo)
    elif autopilot == "px4":
        fate = px4_rotation_fate(prov)
    else:
        return RotationFate("carried")
    if fate.fate != "carried":
        return fate
    kind, why = custom_rotation(prov)
    return replace(fate, custom=kind, reason=why)


def orientation_frames(autopilot: Any, orient: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(left, right): the orientation entry a firmware's parameter takes for a calibration W of its log's readings
    (a carried ``RotationFate`` of value ``orient``) is the one nearest the rotation of ``left W right``, the
    composition ``export.firmware_input`` makes: ArduPilot's readings are already rotated by COMPASS_ORIENTn
    (``W R_cur``), PX4's raw sensor_mag is in the sensor's axes and its accelerometer rotated by SENS_BOARD_ROT
    (``R_board W``; a flight fit's ``orient`` is 0: its W already maps into the attitude's body axes,
    ``px4_rotation_fate``)."""
    if orient is None:
        raise ValueError("only a carried rotation fate has an orientation to compose with")
    m = BY_VALUE_ARDUPILOT[int(orient)].matrix
    return (m, np.eye(3)) if str(autopilot) == "px4" else (np.eye(3), m)


def carried_frames(prov: Mapping[str, Any], orient: int | None) -> tuple[np.ndarray, np.ndarray]:
    """``orientation_frames`` of the compass of provenance ``prov``, with PX4's levelling: PX4 applies ``L
    R(CAL_MAGn_ROT)`` to the magnetometer (L = ``px4_mag_level_matrix``: R_level, or the identity for an external
    one before PX4 1.12) and R_level to the IMU, so for a rotation into the logged attitude's axes (``rotation_frame``
    "attitude", which include R_level) the entry is the one nearest ``L^T W``, and for one into the raw
    sensor_accel's axes the one nearest ``L^T R_level R_board W`` (where L = R_level the levelling cancels)."""
    left, right = orientation_frames(prov.get("autopilot"), orient)
    if prov.get("autopilot") == "px4":
        mag_level = px4_mag_level_matrix(prov)
        frame_level = np.eye(3) if prov.get("rotation_frame") == PX4_ATTITUDE_FRAME else px4_level_matrix(prov)
        left = mag_level.T @ frame_level @ left
    return left, right


#: a rotation smaller than this (deg) is rounding (float32 parameters: ~1e-5 deg), not a rotation the file cannot
#: express; a thousandth of a degree changes no heading
ROTATION_TOL_DEG = 1e-3


def rotation_loss(applied: np.ndarray, r: np.ndarray, dip_deg: float) -> tuple[np.ndarray, float, float]:
    """What a firmware that applies the rotation ``applied`` where a calibration holds ``r`` (both in the frame its
    orientation parameter acts in) drops: the error ``applied r^T`` (the firmware's body field = error @ the
    calibration's), its angle (deg) and its worst heading error at level at ``dip_deg`` (0 below
    ROTATION_TOL_DEG: rounding). What export states (``export.rotation.plan_rotation``) and flight counts."""
    error = applied @ r.T
    lost = float(rotation_angle_deg(error))
    return error, lost, 0.0 if lost < ROTATION_TOL_DEG else rotation_heading_cost_deg(error, dip_deg)


def nearest_entry(r: np.ndarray, dip_deg: float) -> tuple[Orientation, np.ndarray, float, float]:
    """The orientation entry nearest the rotation ``r`` (in the frame the parameter acts in) and what writing it
    drops (``rotation_loss``: error, angle, level heading cost at ``dip_deg``)."""
    entry, _ = nearest_orientation(r)
    return (entry, *rotation_loss(entry.matrix, r, dip_deg))


def auto_writes_entry(custom: bool, entry_judged_deg: float, stated_deg: float | None,
                      max_heading_error_deg: float) -> bool:
    """``--rotation auto``, the default export, for a rotation the firmware carries: the nearest orientation entry
    (True) where the firmware takes no custom angles (``custom`` false: the log's parameters show none,
    ``custom_rotation``), where that entry's figure as written (``entry_judged_deg``: its level heading cost,
    ``nearest_entry``, with the calibration's own stated error ``stated_deg`` in quadrature,
    ``export.rotation.written_error``) is within ``max_heading_error_deg`` (an entry loads at once; ArduPilot's
    CUST_ROTn_* only after CUST_ROT_ENABLE = 1 and a reboot), or where ``stated_deg`` alone is above it (custom
    angles drop nothing but cannot cure that: export refuses either way, naming the limit); else the exact custom
    angles (False). The one rule: ``export.firmware_input.resolve_rotation`` applies it and
    ``flight.rotation_left.export_left`` counts the drop of what it writes, both on that figure."""
    own_over = stated_deg is not None and stated_deg > max_heading_error_deg
    return not custom or entry_judged_deg <= max_heading_error_deg or own_over


#: a flight file's ``metadata["flight"]`` key naming what the rotation part of its level counts: DEFAULT_EXPORT_PART
#: where it is the default export's drop (``flight.rotation_left.export_left``), which export then counts itself in
#: its place (``export.rotation.error_with_prediction``); anything else (a rotation model the firmware cannot take,
#: ``flight.rotation_left.rotation_left``, or a file that does not say) stays in the stated figure
ROTATION_PART_FROM = "rotation_part_from"
DEFAULT_EXPORT_PART = "default_export"


def dropped_frame(prov: Mapping[str, Any]) -> np.ndarray | None:
    """Where the firmware drops a fitted rotation (a ``dropped`` RotationFate), the rotation it applies instead to
    the symmetric part export writes, in the axes of the log's readings: none for ArduPilot (its readings already
    carry COMPASS_ORIENTn or AHRS_ORIENTATION), R(SENS_BOARD_ROT) for a PX4 internal magnetometer (None where the
    log does not record it or it is no entry: export then refuses the rotation; ``px4_rotation_fate``), levelled
    (``R_level R_board``, ``px4_level_matrix``) for a rotation into the logged attitude's axes (a flight fit)."""
    if prov.get("autopilot") != "px4":
        return np.eye(3)
    value = _enum_value(prov.get("board_rotation"), _PX4_VALUES)
    if value is None:
        return None
    r_board = orientation_frames("px4", value)[0]
    return px4_level_matrix(prov) @ r_board if prov.get("rotation_frame") == PX4_ATTITUDE_FRAME else r_board


__all__ = ["FIRMWARE_NAMES", "a_firmware", "ARDUPILOT_EKF_MAG_DELAY_MS", "CUSTOM_KINDS", "NOT_A_ROTATION", "PX4_ATTITUDE_FRAME", "PX4_BUS_EXTERNAL", "RotationFate", "px4_lacks", "ardupilot_text",
           "ardupilot_rotation_fate", "custom_rotation", "not_an_orientation", "orientation_frames", "px4_external", "px4_rotation_fate",
           "rotation_fate", "ROTATION_PART_FROM", "DEFAULT_EXPORT_PART", "ROTATION_TOL_DEG", "rotation_loss", "nearest_entry", "auto_writes_entry", "dropped_frame",
           "PX4_LEVEL_NAMES", "px4_level_matrix", "px4_mag_level_matrix", "px4_board_label", "carried_frames"]
