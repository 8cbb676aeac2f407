"""Which compass a calibration belongs to: its firmware, the log's 0-based instance, the sensor's device id, and
the parameter slot each firmware numbers it by.

The calibration file's ``provenance`` key (``compasscal.data.provenance``) records ``autopilot``, ``instance`` (0-based,
as the log numbers its compasses), ``device_id``, for ArduPilot ``parameter_slot`` (the 0-based state slot whose
COMPASS_* parameters are that compass's) and, for PX4, ``calibration_slot`` (the CAL_MAGn whose CAL_MAGn_ID matched
the device). Older flight calibrations carry only ``flight.instance`` and ``flight.format``; those are read too.
PX4's CAL_MAGn slots are 0-based and matched to a sensor by CAL_MAGn_ID (Utilities.cpp FindCurrentCalibrationIndex),
so the device id is written with the slot.

ArduPilot numbers its parameter slots from 1 (compass 1 = COMPASS_OFS_*, 2 = COMPASS_OFS2_*, 3 = COMPASS_OFS3_*)
and they are *state* slots, which since the compass priorities (COMPASS_PRIOn_ID, ArduPilot 4.1 logs) are not the
order MAG messages log them in. From libraries/AP_Compass (AP_Compass.h, AP_Compass.cpp, AP_Compass_Logging.cpp, earlier
AP_Logger/LogFile.cpp)::

    RestrictIDTypeArray<mag_state, COMPASS_MAX_INSTANCES+1, StateIndex> _state;
    AP_GROUPINFO("OFS",  1, Compass, _state._priv_instance[0].offset, 0),     // OFS2: [1], OFS3: [2]
    AP_GROUPINFO("MOT",  7, Compass, _state._priv_instance[0].motor_compensation, 0),
    AP_GROUPINFO("ORIENT", 8, ...), ("EXTERNAL", 9, ...), ("DEV_ID", 15, ...), ("DIA", 24, ...), ("ODI", 25, ...),
    AP_GROUPINFO("SCALE", 40, Compass, _state._priv_instance[0].scale_factor, 0),   // all of them _state[k]
    AP_GROUPINFO("PRIO1_ID", 36, Compass, _priority_did_stored_list._priv_instance[0], 0),   // Priority-indexed
    AP_GROUPINFO("USE",  4, Compass, _use_for_yaw._priv_instance[0], 1),      // Priority-indexed too (not written)

    void Compass::Write_Compass_instance(const uint64_t time_us, const uint8_t mag_instance)
        const Vector3f &mag_field = get_field(mag_instance);   ...   instance : mag_instance,
    const Vector3f &get_field(uint8_t i) const { return _get_state(Priority(i)).field; }
    const Vector3f &get_offsets(uint8_t i) const { return _get_state(Priority(i)).offset; }
    const struct mag_state& _get_state(Priority priority) const { return _state[_get_state_id(priority)]; }
    Compass::StateIndex Compass::_get_state_id(Compass::Priority priority) const
        for (StateIndex i(0); i<COMPASS_MAX_INSTANCES; i++)
            if (_priority_did_list[priority] == _state[i].detected_dev_id) return i;

    void AP_Compass_Backend::correct_field(Vector3f &mag, uint8_t i)
        Compass::mag_state &state = _compass._state[Compass::StateIndex(i)];   // OFS, DIA, ODI, SCALE, MOT of slot i
        if (_compass.have_scale_factor(i)) mag *= state.scale_factor;           // (that check reads Priority(i))

So MAG instance I (the MAG / MAG2 / MAG3 messages, or MAG with field I) logs *priority* I+1, the compass whose
device id is COMPASS_PRIO{I+1}_ID, and that compass's OFS/DIA/ODI/SCALE/MOT/ORIENT/EXTERN are those of the state
slot k whose COMPASS_DEV_ID{k} is that id: ``parameter_slot`` (the DataFlash and tlog readers find it,
``compasscal.io.dataflash.parameter_slot``). The export writes that slot, compass ``parameter_slot + 1``; files
without it (older ones) fall back to the log instance + 1, the same slot when the priorities are not reordered.
SCALE is written as 1, so the priority-indexed have_scale_factor check cannot change what it does to this
compass; another compass whose check reads this one's SCALE can change (``export.onboard.scale_side_effects``).
"""

from __future__ import annotations

import os

from dataclasses import dataclass

from ..data.calibration import Calibration
from ..core.errors import ExportError
from ..data.provenance import FINGERPRINT, ardupilot_parameter_slot, read_provenance

#: the log format a flight fit was made from -> the firmware that wrote it (tlog and csv name no firmware)
_FLIGHT_FORMATS = {"dataflash": "ardupilot", "bin": "ardupilot", "ulog": "px4", "ulg": "px4"}

#: the bus_type field (3 bits) of a device id, by firmware; both pack ``DeviceStructure`` alike: bus_type (3 bits),
#: bus (5), address (8), devtype (8), but number the bus types their own way past SPI (3):
#: ArduPilot libraries/AP_HAL/Device.h ``enum BusType``: BUS_TYPE_UNKNOWN 0, I2C 1, SPI 2, UAVCAN 3 (DroneCAN),
#: SITL 4, MSP 5, SERIAL 6, WSPI 7; PX4 src/lib/drivers/device/Device.hpp ``enum DeviceBusType``:
#: DeviceBusType_UNKNOWN 0, I2C 1, SPI 2, UAVCAN 3, SIMULATION 4, SERIAL 5, MAVLINK 6 (get_device_bus_string's names)
BUS_TYPES = {
    "ardupilot": {0: "UNKNOWN", 1: "I2C", 2: "SPI", 3: "DroneCAN/UAVCAN", 4: "SITL", 5: "MSP", 6: "SERIAL",
                  7: "WSPI"},
    "px4": {0: "UNKNOWN", 1: "I2C", 2: "SPI", 3: "UAVCAN", 4: "SIMULATION", 5: "SERIAL", 6: "MAVLINK"},
}


@dataclass(frozen=True)
class CompassIdentity:
    """The compass a calibration was made of (fields None when not recorded)."""

    autopilot: str | None          # "ardupilot" | "px4" | None
    instance: int | None           # 0-based, as the log numbers its compasses
    device_id: int | None          # the sensor's device id (COMPASS_DEV_IDn / CAL_MAGn_ID)
    px4_slot: int | None = None    # the CAL_MAGn slot whose CAL_MAGn_ID matched, when the log records it
    ardupilot_slot: int | None = None   # ArduPilot's 0-based state slot (``parameter_slot``; else the instance)

    def slot(self, fmt: str) -> int | None:
        """The parameter slot in ``fmt``'s numbering: ArduPilot 1-based compass (its state slot + 1, see the module
        docstring), PX4 0-based CAL_MAGn."""
        if fmt != self.autopilot:
            return None
        if fmt == "ardupilot":
            state = self.ardupilot_slot if self.ardupilot_slot is not None else self.instance
            return None if state is None else state + 1
        return self.px4_slot if self.px4_slot is not None else self.instance

    def describe(self, fmt: str | None = None) -> str:
        """'log instance 1 (0-based), device id 97539 (I2C bus 1, address 0x1e, type 0x01)', the bus type named as
        ``fmt`` (the file being written; default the compass's own firmware) names it; an ArduPilot compass whose
        state slot is not its log instance says so (reordered COMPASS_PRIOn_ID)."""
        parts = []
        if self.instance is not None:
            parts.append(f"log instance {self.instance} (0-based)")
            state = self.ardupilot_slot
            if self.autopilot == "ardupilot" and state is not None and state != self.instance:
                parts[-1] += (f", priority {self.instance + 1} (COMPASS_PRIO{self.instance + 1}_ID) in state slot "
                              f"{state + 1} (COMPASS_DEV_ID{_sfx(state + 1)})")
        if self.device_id is not None:
            parts.append(f"device id {self.device_id} ({describe_device_id(self.device_id, fmt or self.autopilot)})")
        return ", ".join(parts) or "compass not recorded"


def _sfx(compass: int) -> str:
    """ArduPilot's parameter suffix of 1-based compass ``compass``: "", "2", "3"."""
    return "" if compass == 1 else str(compass)


def bus_type_name(bus_type: int, autopilot: str | None) -> str:
    """``autopilot``'s name of bus type ``bus_type`` (``BUS_TYPES``); for a compass of no known firmware the name
    both give (UNKNOWN, I2C, SPI, DroneCAN/UAVCAN), else both names ("bus type 5 (ArduPilot MSP, PX4 SERIAL)")."""
    table = BUS_TYPES.get(autopilot or "")
    if table is not None:
        return table.get(bus_type, f"bus type {bus_type}")
    if bus_type <= 3:
        return BUS_TYPES["ardupilot"][bus_type]
    known = [f"{'ArduPilot' if fw == 'ardupilot' else 'PX4'} {t[bus_type]}" for fw, t in BUS_TYPES.items()
             if bus_type in t]
    return f"bus type {bus_type} ({', '.join(known)})"


def describe_device_id(device_id: int, autopilot: str | None = None) -> str:
    """The bus, address and driver type packed into a device id, the bus type named as ``autopilot`` names it."""
    d = int(device_id) & 0xFFFFFFFF
    bus_type, bus, address, devtype = d & 0x7, (d >> 3) & 0x1F, (d >> 8) & 0xFF, (d >> 16) & 0xFF
    return f"{bus_type_name(bus_type, autopilot)} bus {bus}, address 0x{address:02x}, type 0x{devtype:02x}"


def _int_or_none(value) -> int | None:
    try:
        return None if value is None else int(value)
    except (TypeError, ValueError):
        return None


def compass_identity(cal: Calibration) -> CompassIdentity:
    """The compass ``cal`` was made of, from its provenance or (older flight files) its flight metadata."""
    prov = read_provenance(cal.metadata)
    if prov is not None and (prov.get("autopilot") or prov.get("instance") is not None):
        return CompassIdentity(prov.get("autopilot"), _int_or_none(prov.get("instance")),
                               _int_or_none(prov.get("device_id")), _int_or_none(prov.get("calibration_slot")),
                               ardupilot_parameter_slot(prov) if prov.get("autopilot") == "ardupilot" else None)
    flight = cal.metadata.get("flight") if isinstance(cal.metadata, dict) else None
    if isinstance(flight, dict):
        fmt = str(flight.get("format") or "").lower()
        return CompassIdentity(_FLIGHT_FORMATS.get(fmt), _int_or_none(flight.get("instance")),
                               _int_or_none(flight.get("device_id")))
    return CompassIdentity(None, None, None)


def recorded_instance(cal: Calibration, fmt: str) -> int | None:
    """The compass the calibration was recorded from, in ``fmt``'s numbering (None when unknown or not a log of
    that autopilot): ArduPilot 1-based compass number of its state slot (``parameter_slot`` + 1, else the log
    instance + 1), PX4 the CAL_MAGn slot."""
    if fmt not in ("ardupilot", "px4"):
        return None
    return compass_identity(cal).slot(fmt)


def _slot_id_name(fmt: str, slot: int) -> str:
    return f"COMPASS_DEV_ID{_sfx(slot)}" if fmt == "ardupilot" else f"CAL_MAG{slot}_ID"


def _logged_slot_ids(cal: Calibration) -> dict:
    """The log's slot device ids as the file records them: ``onboard_parameters`` (this compass's) and, for
    ArduPilot, ``scale_parameters`` (every compass's COMPASS_DEV_IDn)."""
    prov = read_provenance(cal.metadata) or {}
    return {**(prov.get("scale_parameters") or {}), **(prov.get("onboard_parameters") or {})}


def onboard_device_id(cal: Calibration, fmt: str, slot: int) -> int | None:
    """The device id the logged vehicle had in parameter slot ``slot`` (COMPASS_DEV_IDn / CAL_MAGn_ID); None where
    the file does not record it or it is 0 (no sensor in that slot)."""
    return _int_or_none(_logged_slot_ids(cal).get(_slot_id_name(fmt, slot))) or None


def slot_of_device(cal: Calibration, fmt: str, device_id: int) -> int | None:
    """The parameter slot (``fmt``'s numbering) whose logged device id is ``device_id``; None when none is recorded."""
    slots = (1, 2, 3) if fmt == "ardupilot" else (0, 1, 2, 3)
    return next((k for k in slots if onboard_device_id(cal, fmt, k) == device_id), None)


def recorded_source(cal: Calibration) -> str | None:
    """The recording a calibration was fitted to, as its file records it (flight: the log; calibrate: the input),
    resolved (a relative path against the current folder, where export usually runs beside the fit, and links
    followed: one log named once relatively and once absolutely is one recording); None when not recorded."""
    meta = cal.metadata if isinstance(cal.metadata, dict) else {}
    flight = meta.get("flight")
    source = flight.get("source") if isinstance(flight, dict) else meta.get("source")
    return os.path.realpath(source) if isinstance(source, str) and source else None


def recorded_fingerprint(cal: Calibration) -> tuple[int, str] | None:
    """(size, SHA-256) of the recording's bytes as the calibration file records them
    (``compasscal.data.provenance.recording_fingerprint``); None in files written before it was recorded."""
    fp = (read_provenance(cal.metadata) or {}).get(FINGERPRINT)
    return None if not isinstance(fp, dict) else (int(fp["size_bytes"]), str(fp["sha256"]))


def _different_recordings(a: Calibration, b: Calibration) -> str | None:
    """Why ``a`` and ``b`` were fitted to different recordings (the paths, shown), None when they may be one: by the
    recordings' fingerprints where both files hold one (a log copied to two paths is one recording, two logs written
    to one path are two), else by the resolved paths."""
    fa, fb = recorded_fingerprint(a), recorded_fingerprint(b)
    sa, sb = recorded_source(a), recorded_source(b)
    shown = [os.path.relpath(p) if p and p.startswith(os.getcwd() + os.sep) else p for p in (sa, sb)]
    if fa is not None and fb is not None:
        if fa == fb:
            return None
        if sa == sb:
            return f"both {shown[0]}, but its contents differ between the two fits: two recordings at one path"
        return f"{shown[0]}, {shown[1]}: their contents differ"
    if sa is None or sb is None or sa == sb:
        return None
    return f"{shown[0]}, {shown[1]}"


def check_distinct_compasses(cals: list[Calibration], slots: list[int], fmt: str) -> None:
    """Refuse a multi-compass export whose slots repeat, whose device ids conflict (one sensor in two slots), or whose
    calibrations come from different recordings (one parameter file is one vehicle's: two logs may be two vehicles),
    told by the recordings' fingerprints (``_different_recordings``)."""
    for j, k in ((j, k) for k in range(len(cals)) for j in range(k)):
        why = _different_recordings(cals[j], cals[k])
        if why is not None:
            raise ExportError(f"calibrations {j + 1} and {k + 1} come from different recordings ({why}): one parameter "
                              "file is one vehicle's; export each recording's calibrations on their own, or fit "
                              "every compass from one log (flight --instance all)")
    if len(set(slots)) != len(slots):
        raise ExportError(f"two calibrations are for the same compass ({fmt} slots {slots}); give one per compass")
    seen: dict[int, int] = {}
    for k, cal in enumerate(cals):
        dev = compass_identity(cal).device_id
        if dev is None:
            continue
        if dev in seen:
            raise ExportError(f"calibrations {seen[dev] + 1} and {k + 1} are of the same sensor (device id {dev}, "
                              f"{describe_device_id(dev, fmt)}) but for slots {slots[seen[dev]]} and {slots[k]}: "
                              "export one calibration per physical compass")
        seen[dev] = k
    signals = {str(c.interference["signal"]) for c in cals if c.interference is not None}
    if len(signals) > 1:
        shared = "COMPASS_MOTCT" if fmt == "ardupilot" else "CAL_MAG_COMP_TYP"
        raise ExportError(f"the calibrations' motor compensation uses different signals ({', '.join(sorted(signals))}) "
                          f"but {fmt} has one {shared} for every compass: refit them with the same signal")
