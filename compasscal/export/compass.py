"""Which compass a calibration belongs to: its firmware, the log's 0-based instance, the sensor's device id, and
the parameter slot each firmware numbers it by.

The calibration file's ``provenance`` key (``compasscal.data.provenance``) records ``autopilot``, ``instance`` (0-based,
as the log numbers its compasses), ``device_id`` and, for PX4, ``calibration_slot`` (the CAL_MAGn whose CAL_MAGn_ID
matched the device). Older flight calibrations carry only ``flight.instance`` and ``flight.format``; those are
read too. Numbering: ArduPilot's parameter slots are 1-based (log instance 0 = compass 1 = COMPASS_OFS_*, log
instance 1 = compass 2 = COMPASS_OFS2_*); PX4's CAL_MAGn slots are 0-based and matched to a sensor by CAL_MAGn_ID
(Utilities.cpp FindCurrentCalibrationIndex), so the device id is written with the slot.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..data.calibration import Calibration
from ..core.errors import ExportError
from ..data.provenance import read_provenance

#: the log format a flight fit was made from -> the firmware that wrote it (tlog and csv name no firmware)
_FLIGHT_FORMATS = {"dataflash": "ardupilot", "bin": "ardupilot", "ulog": "px4", "ulg": "px4"}

#: AP_HAL::Device / PX4 device::Device ``DeviceStructure``: bus_type (3 bits), bus (5), address (8), devtype (8)
_BUS_TYPES = {1: "I2C", 2: "SPI", 3: "DroneCAN/UAVCAN", 4: "SITL", 5: "MSP/serial", 6: "serial"}


@dataclass(frozen=True)
class CompassIdentity:
    """The compass a calibration was made of (fields None when not recorded)."""

    autopilot: str | None          # "ardupilot" | "px4" | None
    instance: int | None           # 0-based, as the log numbers its compasses
    device_id: int | None          # the sensor's device id (COMPASS_DEV_IDn / CAL_MAGn_ID)
    px4_slot: int | None = None    # the CAL_MAGn slot whose CAL_MAGn_ID matched, when the log records it

    def slot(self, fmt: str) -> int | None:
        """The parameter slot in ``fmt``'s numbering: ArduPilot 1-based compass, PX4 0-based CAL_MAGn."""
        if fmt != self.autopilot or self.instance is None and self.px4_slot is None:
            return None
        if fmt == "ardupilot":
            return None if self.instance is None else self.instance + 1
        return self.px4_slot if self.px4_slot is not None else self.instance

    def describe(self) -> str:
        """'log instance 1 (0-based), device id 97539 (I2C bus 1, address 0x1e, type 0x01)'."""
        parts = []
        if self.instance is not None:
            parts.append(f"log instance {self.instance} (0-based)")
        if self.device_id is not None:
            parts.append(f"device id {self.device_id} ({describe_device_id(self.device_id)})")
        return ", ".join(parts) or "compass not recorded"


def describe_device_id(device_id: int) -> str:
    """The bus, address and driver type packed into a device id."""
    d = int(device_id) & 0xFFFFFFFF
    bus_type, bus, address, devtype = d & 0x7, (d >> 3) & 0x1F, (d >> 8) & 0xFF, (d >> 16) & 0xFF
    return f"{_BUS_TYPES.get(bus_type, f'bus type {bus_type}')} bus {bus}, address 0x{address:02x}, type 0x{devtype:02x}"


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
                               _int_or_none(prov.get("device_id")), _int_or_none(prov.get("calibration_slot")))
    flight = cal.metadata.get("flight") if isinstance(cal.metadata, dict) else None
    if isinstance(flight, dict):
        fmt = str(flight.get("format") or "").lower()
        return CompassIdentity(_FLIGHT_FORMATS.get(fmt), _int_or_none(flight.get("instance")),
                               _int_or_none(flight.get("device_id")))
    return CompassIdentity(None, None, None)


def recorded_instance(cal: Calibration, fmt: str) -> int | None:
    """The compass the calibration was recorded from, in ``fmt``'s numbering (None when unknown or not a log of
    that autopilot): ArduPilot 1-based compass number, PX4 the CAL_MAGn slot."""
    if fmt not in ("ardupilot", "px4"):
        return None
    return compass_identity(cal).slot(fmt)


def onboard_device_id(cal: Calibration, fmt: str, slot: int) -> int | None:
    """The device id the logged vehicle had in parameter slot ``slot`` (COMPASS_DEV_IDn / CAL_MAGn_ID)."""
    params = (read_provenance(cal.metadata) or {}).get("onboard_parameters") or {}
    name = f"COMPASS_DEV_ID{'' if slot == 1 else slot}" if fmt == "ardupilot" else f"CAL_MAG{slot}_ID"
    return _int_or_none(params.get(name))


def check_distinct_compasses(cals: list[Calibration], slots: list[int], fmt: str) -> None:
    """Refuse a multi-compass export whose slots repeat or whose device ids conflict (one sensor in two slots)."""
    if len(set(slots)) != len(slots):
        raise ExportError(f"two calibrations are for the same compass ({fmt} slots {slots}); give one per compass")
    seen: dict[int, int] = {}
    for k, cal in enumerate(cals):
        dev = compass_identity(cal).device_id
        if dev is None:
            continue
        if dev in seen:
            raise ExportError(f"calibrations {seen[dev] + 1} and {k + 1} are of the same sensor (device id {dev}, "
                              f"{describe_device_id(dev)}) but for slots {slots[seen[dev]]} and {slots[k]}: export "
                              "one calibration per physical compass")
        seen[dev] = k
    signals = {str(c.interference["signal"]) for c in cals if c.interference is not None}
    if len(signals) > 1:
        shared = "COMPASS_MOTCT" if fmt == "ardupilot" else "CAL_MAG_COMP_TYP"
        raise ExportError(f"the calibrations' motor compensation uses different signals ({', '.join(sorted(signals))}) "
                          f"but {fmt} has one {shared} for every compass: refit them with the same signal")
