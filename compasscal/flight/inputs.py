"""The flight view of a log: every magnetometer with the attitude, position, UTC time, current and throttle.

``read_flight(path)`` reads the log through ``compasscal.io.read_log`` (one reader per format, see compasscal.io)
and projects it: per instance the stream an in-flight fit should use -- raw where the log allows the onboard
calibration to be undone, else "residual mode" (the onboard calibration stays applied and the fit is a correction
on top of it, stated in ``notes``) -- sorted by time with repeated time stamps dropped.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from ..core.errors import FitRefused
from ..core.firmware import PX4_ATTITUDE_FRAME
from ..io import read_log, recording_signal, resample
from ..io.log import Firmware, Log, MagStream, Series, sorted_unique
from .lag_firmware import firmware_mag_delay_s

if TYPE_CHECKING:  # a CSV's attitude is a geometry.quaternions.QuaternionRotations (scipy's API without scipy)
    from scipy.spatial.transform import Rotation

    from ..geometry.quaternions import QuaternionRotations

__all__ = ["FlightLog", "MagStream", "Series", "read_flight", "flight_view", "flight_provenance", "signal_at",
           "recording_signal",
           "MIN_RAW_RATE_HZ"]

#: a raw sensor_mag stream slower than this is too sparse to fit (PX4 often logs it at 1 Hz): vehicle_magnetometer
MIN_RAW_RATE_HZ = 5.0
#: where each format keeps the attitude (for the refusal of a log without one)
_ATTITUDE_SOURCES = {"dataflash": "XKQ, NKQ, AHR2, ATT", "ulog": "vehicle_attitude",
                     "tlog": "ATTITUDE_QUATERNION, ATTITUDE",
                     "rosbag": "none: a bag's sensor_msgs/Imu orientation is not read", "csv": "qw,qx,qy,qz or roll,pitch,yaw columns"}


@dataclass(frozen=True)
class FlightLog:
    """What a flight log holds for an in-flight calibration (all times: seconds on the log's clock)."""

    source: str
    format: str
    mags: dict[int, MagStream]
    attitude_t_s: np.ndarray
    attitude: Rotation | QuaternionRotations  # R_body_to_ned at attitude_t_s (body FRD, NED)
    attitude_source: str
    position: Series | None = None          # values (n, 3): lat_deg, lon_deg, alt_km (above the ellipsoid)
    utc_at_zero: np.datetime64 | None = None
    current_a: Series | None = None
    throttle: Series | None = None
    ground_course: Series | None = None     # values (n, 2): course_deg, speed_m_s (EKF-yaw bias check)
    notes: tuple[str, ...] = ()
    firmware: Firmware | None = None
    #: the reader's format-specific facts (e.g. PX4's SENS_BOARD_ROT as ``board_rotation``)
    metadata: dict = field(default_factory=dict)
    #: the magnetometer delay the firmware applies when it fuses the compass (s), and its source
    #: (``lag.firmware_mag_delay_s`` on the log's parameters)
    firmware_mag_delay: tuple[float, str] = (0.0, "firmware unknown")

    def signal(self, name: str) -> Series | None:
        return {"current": self.current_a, "throttle": self.throttle}[name]


def read_flight(path: str | os.PathLike, *, units: str | None = None) -> FlightLog:
    """Read a flight log (format from its content); ``units`` is for a CSV's magnetometer columns only."""
    return flight_view(read_log(path, units=units, flight=True))


def flight_view(log: Log) -> FlightLog:
    """The flight projection of a neutral log (FitRefused when it has no attitude)."""
    from pathlib import Path

    name = Path(log.source).name
    att = log.attitude
    if att is None or att.t_s.size < 2:
        raise FitRefused(f"{name}: no attitude in the log (looked for "
                         f"{_ATTITUDE_SOURCES.get(str(log.format), 'an attitude')}); an in-flight calibration "
                         "needs the logged attitude")
    notes: list[str] = []
    mags: dict[int, MagStream] = {}
    for inst in log.instances:
        stream = _flight_stream(log.streams_of(inst), name, notes)
        if stream is not None:
            t, f = sorted_unique(stream.t_s, stream.field)
            mags[inst] = replace(stream, t_s=t, field=f)
            notes.extend(stream.notes)
    if not mags:
        raise FitRefused(f"{name}: the log's magnetometer streams have fewer than two samples each")
    notes.extend(log.notes)
    notes.extend(log.info)
    return FlightLog(log.source, str(log.format), mags, att.t_s, att.R_body_to_ned, att.source, log.position,
                     log.utc_at_zero, log.current_a, log.throttle, log.ground_course, tuple(dict.fromkeys(notes)),
                     log.firmware, dict(log.metadata), firmware_mag_delay_s(
                         None if log.firmware is None else str(log.firmware), log.parameters))


def _flight_stream(streams: list[MagStream], name: str, notes: list[str]) -> MagStream | None:
    """The first stream a fit can use. PX4's raw sensor_mag (sensor axes) logged slower than MIN_RAW_RATE_HZ is
    passed over (PX4 logs it at 1 Hz by default): the calibrated topic that follows is used, and the fit is then a
    residual correction."""
    usable = [s for s in streams if s.t_s.size >= 2]
    for i, s in enumerate(usable):
        if not s.residual_mode and s.axes == "sensor" and s.rate_hz < MIN_RAW_RATE_HZ:
            if i + 1 < len(usable):
                notes.append(f"{name}: {s.topic} instance {s.instance} is logged at {s.rate_hz:.1f} Hz only; "
                             f"using {usable[i + 1].topic} (calibrated onboard: the fit is a residual correction)")
                continue
            # nothing else logs this sensor: its sparse samples, said so (not "no instance", which it is not)
            notes.append(f"{name}: {s.topic} instance {s.instance} is logged at {s.rate_hz:.1f} Hz only "
                         f"({s.t_s.size} samples) and no calibrated topic logs that sensor: log it faster")
        return s
    return None


def flight_provenance(log: FlightLog, instance: int) -> dict:
    """The provenance (``compasscal.data.provenance``) of a calibration fitted to compass ``instance`` of ``log``: the
    format, firmware, instance, device id, the stream's axes and onboard calibration, the site."""
    from ..data.provenance import provenance_from_metadata

    s = log.mags[instance]
    meta = {**log.metadata, "format": log.format, "autopilot": None if log.firmware is None else str(log.firmware),
            "instance": instance, "device_id": s.device_id, "axes": s.axes, "onboard_calibration": s.onboard}
    out = provenance_from_metadata(meta, log.source, {"mag": "frd", "accel": "frd"})
    out["onboard_calibration_applied"] = bool(s.residual_mode)
    if out.get("autopilot") == "px4":   # a fitted rotation maps into the attitude's body axes (core.firmware)
        out["rotation_frame"] = PX4_ATTITUDE_FRAME
    if log.position is not None and log.utc_at_zero is not None:
        lat, lon, alt_km = (float(v) for v in log.position.values[0])
        when = log.utc_at_zero + np.timedelta64(int(round(float(log.position.t_s[0]) * 1e3)), "ms")
        out["site"] = {"lat_deg": lat, "lon_deg": lon, "alt_km": alt_km, "date": str(when.astype("datetime64[D]"))}
    return out


def signal_at(log: FlightLog, name: str, t_s: np.ndarray, *, max_gap_s: float = 2.0) -> np.ndarray | None:
    """The current (A) or throttle (0-1) interpolated to ``t_s``; NaN farther than ``max_gap_s`` from a sample."""
    s = log.signal(name)
    if s is None:
        return None
    return resample(s.t_s, s.values, t_s, max_gap_s=max_gap_s)[:, 0]

