"""The neutral log: what any reader found in a log, before a command picks what it needs.

Every format reader (``compasscal.io.ulog``, ``dataflash``, ``tlog``, ``rosbag``, ``csv``) returns a ``Log``; the
``Recording`` of ``calibrate`` / ``vehicle`` / ``live`` (one magnetometer with its IMU, ``Log.recording``) and the
flight samples of ``compasscal.flight`` (every magnetometer with the attitude) are projections of it, so each format
is read in one place and carries the same identity (firmware, 0-based instance, device id) to every command.

Conventions: times are seconds on the log's own clock (boot time for autopilot logs); the attitude is
``R_body_to_ned`` (body FRD to NED); a magnetometer stream is raw (the onboard calibration undone, ``onboard``
says with which parameters) unless ``residual_mode`` (the onboard calibration is still applied and a fit is a
correction on top of it).
"""

from __future__ import annotations

import enum
import warnings
from dataclasses import dataclass, field as _field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.errors import LogFormatError
from ..data.recording import GpsFix, Recording

if TYPE_CHECKING:  # scipy.spatial costs ~0.5 s of start-up: imported where an attitude is built
    from scipy.spatial.transform import Rotation

    from ..geometry.quaternions import QuaternionRotations


class LogFormat(str, enum.Enum):
    """The formats compasscal reads (the value is what ``metadata["format"]`` and provenance record)."""

    ULOG = "ulog"
    DATAFLASH = "dataflash"
    TLOG = "tlog"
    #: ROS 1 or ROS 2 bag (one reader, rosbags' AnyReader)
    ROSBAG = "rosbag"
    CSV = "csv"
    SIMULATION = "simulation"

    def __str__(self) -> str:
        return self.value


class Firmware(str, enum.Enum):
    """The autopilot that wrote a log (its parameter names and conventions)."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Series:
    """One signal on the log's clock: ``t_s`` (n,), ``values`` (n,) or (n, k)."""

    t_s: np.ndarray
    values: np.ndarray
    source: str = ""


@dataclass(frozen=True)
class CompassIdentity:
    """Which compass a stream is: the firmware, the 0-based instance as the log numbers it, the device id.

    ArduPilot: instance = the MAG ``I`` field (priority order), device id = COMPASS_PRIOn_ID (4.1 and later) else
    COMPASS_DEV_ID / DEV_ID2 / DEV_ID3; PX4: instance = uORB multi_id, device id = ``sensor_mag.device_id``."""

    firmware: Firmware | None
    instance: int
    device_id: int | None = None


@dataclass(frozen=True)
class MagStream:
    """One magnetometer: ``field`` (n, 3) in ``units`` at ``t_s``; raw unless ``residual_mode``."""

    instance: int
    t_s: np.ndarray
    field: np.ndarray
    units: str
    residual_mode: bool
    topic: str
    #: the onboard calibration the readings had ("autopilot", "parameters", "applied", "undone", ...)
    onboard: dict[str, Any] = _field(default_factory=dict)
    device_id: int | None = None
    #: "frd" (body axes) or "sensor" (PX4 raw sensor_mag: the driver's fixed rotation only) or "flu" (ROS)
    axes: str = "frd"
    #: resolution of the logged values in mGauss (DataFlash: int16 mGauss), None when unknown
    quantisation_mgauss: float | None = None
    #: what reading this stream noticed (undone with logged offsets, calibrated onboard, ...)
    notes: tuple[str, ...] = ()

    @property
    def rate_hz(self) -> float:
        if self.t_s.size < 2:
            return 0.0
        return float((self.t_s.size - 1) / max(self.t_s[-1] - self.t_s[0], 1e-9))


@dataclass(frozen=True)
class Attitude:
    """The logged attitude: ``R_body_to_ned`` at ``t_s``, and where it came from (message or topic)."""

    t_s: np.ndarray
    R_body_to_ned: Rotation | QuaternionRotations    # a CSV's: quaternion arrays (scipy's API, no scipy.spatial)
    source: str


@dataclass(frozen=True)
class Imu:
    """Accelerometer (specific force, m/s^2) and gyro (rad/s), each on its own clock."""

    accel: Series | None = None
    gyro: Series | None = None


@dataclass(frozen=True)
class Log:
    """Everything a reader found (see the module docstring). ``streams`` lists every magnetometer stream in the
    reader's order of preference (for one instance: raw first, then the calibrated topics)."""

    source: str
    format: LogFormat
    streams: tuple[MagStream, ...]
    firmware: Firmware | None = None
    attitude: Attitude | None = None
    #: by frame: "body" (FRD) and, for PX4 raw topics, "sensor"
    imu: dict[str, Imu] = _field(default_factory=dict)
    #: the first good fix (for the field model of a one-compass calibration)
    gps: GpsFix | None = None
    #: values (n, 3): lat_deg, lon_deg, alt_km (above the ellipsoid, or MSL where the log has no other)
    position: Series | None = None
    utc_at_zero: np.datetime64 | None = None
    current_a: Series | None = None
    throttle: Series | None = None
    #: values (n, 2): course_deg, speed_m_s
    ground_course: Series | None = None
    parameters: dict[str, float] = _field(default_factory=dict)
    #: where the file ends mid-message ({"offset", "size", ...}), None when it ends on a message boundary
    truncation: dict[str, Any] | None = None
    #: notes shown to the user when a command reads the log
    notes: tuple[str, ...] = ()
    #: notes kept with the data but not shown (facts of the format, e.g. altitude reference)
    info: tuple[str, ...] = ()
    #: format-specific facts carried into ``Recording.metadata`` (versions, board rotation, topics, ...)
    metadata: dict[str, Any] = _field(default_factory=dict)

    # ------------------------------------------------------------------------------------------ magnetometers
    @property
    def instances(self) -> list[int]:
        return sorted({s.instance for s in self.streams})

    def streams_of(self, instance: int) -> list[MagStream]:
        return [s for s in self.streams if s.instance == instance]

    def stream(self, instance: int | None = None) -> MagStream:
        """The preferred stream of ``instance`` (default 0); LogFormatError naming the instances there are."""
        want = 0 if instance is None else int(instance)
        found = self.streams_of(want)
        if not found:
            raise LogFormatError(f"{_name(self.source)}: no magnetometer instance {want} (the log has "
                                 f"{', '.join(map(str, self.instances)) or 'none'})")
        return found[0]

    def identity(self, instance: int | None = None) -> CompassIdentity:
        s = self.stream(instance)
        return CompassIdentity(self.firmware, s.instance, s.device_id)

    # ------------------------------------------------------------------------------------------ projections
    def recording(self, instance: int | None = None, *, stream: MagStream | None = None,
                  warn: bool = True) -> Recording:
        """One magnetometer with the IMU resampled onto its samples, as ``calibrate`` reads it: the preferred stream
        of ``instance``, or ``stream`` (one of ``streams``, e.g. the onboard-calibrated one of a compass logged both
        ways; ``instance`` is then not used). The notes of the log and of the stream are shown as warnings
        (``warn``) and kept in ``metadata["notes"]``."""
        from .support import resample

        if stream is not None and not any(s is stream for s in self.streams):
            raise ValueError(f"{stream.topic} (instance {stream.instance}) is not a stream of {_name(self.source)}")
        s = self.stream(instance) if stream is None else stream
        t = s.t_s
        accel, gyro = self._imu_at(t, s.axes, resample)
        notes = list(s.notes) + list(self.notes)
        if warn:
            for note in notes:
                warnings.warn(note, stacklevel=3)
        metadata: dict[str, Any] = {
            "format": str(self.format), "autopilot": None if self.firmware is None else str(self.firmware),
            "instance": s.instance, "device_id": s.device_id, "topic": s.topic,
            "t0_us": int(round(float(t[0]) * 1e6)) if t.size else 0, "axes": s.axes,
            "truncated": self.truncation is not None,
            "truncated_at_byte": None if self.truncation is None else self.truncation.get("offset"),
            "onboard_calibration": s.onboard, "residual_mode": s.residual_mode,
            "notes": notes + list(self.info), **self.metadata}
        if s.quantisation_mgauss is not None:
            metadata["quantisation_mgauss"] = s.quantisation_mgauss
        return Recording(mag=s.field, units=s.units, t_s=t - t[0] if t.size else t, accel_mps2=accel,
                         gyro_rad_s=gyro, gps=self.gps, source=self.source, metadata=metadata)

    def _imu_at(self, t: np.ndarray, axes: str, resample):
        """Accel and gyro at ``t``: from the IMU in the magnetometer's frame first, the other frame for what it
        lacks (PX4: raw sensor_mag with raw sensor_accel/gyro, calibrated data with sensor_combined)."""
        order = ["sensor", "body"] if axes == "sensor" else ["body", "sensor"]
        out = []
        for part in ("accel", "gyro"):
            value = None
            for frame in order:
                series = getattr(self.imu.get(frame, Imu()), part)
                if series is not None and series.t_s.size >= 2:
                    value = resample(series.t_s, series.values, t)
                    break
            out.append(None if value is None or np.all(np.isnan(value)) else value)
        return out[0], out[1]


def _name(source: str) -> str:
    from pathlib import Path

    return Path(source).name or source


def sorted_unique(t: np.ndarray, *arrays: np.ndarray):
    """Rows sorted by time (stable), a repeated time stamp kept once (its first row). Rows already in strictly
    increasing time (every log read so far) are returned as given, without the sort's copies (issue 23)."""
    t = np.asarray(t)
    if t.size and np.all(t[1:] > t[:-1]):
        return (t,) + tuple(arrays)
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = np.concatenate(([True], np.diff(t) > 0)) if t.size else np.zeros(0, dtype=bool)
    return (t[keep],) + tuple(a[order][keep] for a in arrays)


def series(t, values, source: str) -> Series | None:
    """A Series of the finite rows of ``values`` at ``t``, sorted, None with fewer than two."""
    t = np.asarray(t, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if t.size < 2:
        return None
    ok = np.isfinite(t) & np.all(np.isfinite(values.reshape(t.size, -1)), axis=1)
    if np.count_nonzero(ok) < 2:
        return None
    t, values = sorted_unique(t[ok], values[ok])
    return Series(t, values, source)


__all__ = ["LogFormat", "Firmware", "Series", "CompassIdentity", "MagStream", "Attitude", "Imu", "Log",
           "sorted_unique", "series"]
