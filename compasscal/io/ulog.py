"""PX4 ULog reader (via pyulog): magnetometer, accelerometer, gyro, first GPS fix and CAL_MAGn_* parameters.

What PX4 logs, by version (checked in PX4-Autopilot's source):

* v1.11 and later: ``sensor_mag`` (one multi-instance per sensor) is published by
  ``src/lib/drivers/magnetometer/PX4Magnetometer.cpp`` ``update()``: the driver's fixed chip-to-board rotation
  (``rotate_3f(_rotation, ...)``) and range scale to gauss are applied, **no calibration**. The calibration is
  applied later by ``src/lib/sensor_calibration/Magnetometer.hpp`` ``Correct()``:
  ``_rotation * (_scale * ((data + _power * _power_compensation) - _offset))`` (CAL_MAGn_ROT / SENS_BOARD_ROT
  rotation to the body frame) and published as ``vehicle_magnetometer.magnetometer_ga`` (calibrated, body frame).
  Such ``sensor_mag`` messages have ``timestamp_sample`` and no ``x_raw``. The power compensation (CAL_MAGn_*COMP
  times the battery current in kA or the throttle, CAL_MAG_COMP_TYP) is part of that ``Correct()``, applied by
  ``src/modules/sensors/vehicle_magnetometer/VehicleMagnetometer.cpp`` ``Run()`` to each ``sensor_mag`` report it
  reads: the logged ``sensor_mag`` is before it, so there is nothing to undo (``compasscal.export.motor`` says what
  export then writes for CAL_MAGn_*COMP), while ``vehicle_magnetometer`` carries it.
* before v1.11: the drivers applied the CAL_MAGn offsets and scales themselves
  (e.g. ``src/drivers/hmc5883/hmc5883.cpp``: ``((xraw_f * _range_scale) - _scale.x_offset) * _scale.x_scale``
  after ``rotate_3f``), so ``sensor_mag`` is already calibrated; the ``sensors`` module then rotated it by the
  board / external-mag rotation into ``sensor_combined.magnetometer_ga`` (``Sensors::mag_poll``).

So: ``sensor_mag`` without ``x_raw`` is read as raw; anything else is returned as logged, flagged
``metadata["onboard_calibration"]["applied"] = True`` with a warning -- the rotation needed to undo it is not fully
recoverable from the log (board rotation plus SENS_BOARD_*_OFF levelling), so we do not guess.

The PX4/pyulog sample ``px4_sample.ulg`` (PX4 fd483321, 2016, AUAV-X21) is of the second kind: it has neither
``sensor_mag`` nor ``vehicle_magnetometer``, only ``sensor_combined.magnetometer_ga`` (about 0.48 G, repeated at
the sensor_combined rate; deduplicated here by magnetometer timestamp) and CAL_MAG0_XOFF.. offsets.

Units: gauss for every PX4 magnetometer topic; accelerometer m/s^2 (specific force, FRD), gyro rad/s.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from scipy.spatial.transform import Rotation

from ..core.errors import LogFormatError
from ..core.firmware import PX4_LEVEL_NAMES, ROTATION_TOL_DEG
from ..core.px4_release import px4_levels_external
from ..data.preprocess import DISTINCT_IN_TIME
from ..data.recording import GpsFix, Recording
from .log import Attitude, Firmware, Imu, Log, LogFormat, MagStream, Series, series, sorted_unique
from .ulog_framing import _truncation, check_definitions, readable_ulog_bytes, ulog_truncation  # noqa: F401
from .support import cut_at, library_error, resample, truncated_hint, truncation_note

#: topics read; everything else is skipped by pyulog's filter (much faster on big logs)
_TOPICS = ["sensor_mag", "vehicle_magnetometer", "sensor_combined", "sensor_accel", "sensor_gyro",
           "vehicle_gps_position", "sensor_gps", "vehicle_attitude", "vehicle_global_position", "battery_status",
           "actuator_controls_0", "actuator_motors"]
#: ULog marks an invalid *_timestamp_relative with INT32_MAX (uORB sensor_combined.msg RELATIVE_TIMESTAMP_INVALID)
_RELATIVE_INVALID = 2147483647


#: repeats of one magnetometer sample in sensor_combined carry time stamps (timestamp + relative) this close
_REPEAT_JITTER_US = 20


def read_ulog(path: str | os.PathLike, *, instance: int | None = None) -> Recording:
    """Read a PX4 ULog into a Recording in gauss. ``instance`` selects the magnetometer multi_id (default 0)."""
    return read_ulog_log(path).recording(instance)


def read_ulog_log(path: str | os.PathLike) -> Log:
    """Everything compasscal uses from a PX4 ULog, as the neutral ``Log`` (one parse)."""
    from pyulog import ULog

    name = Path(path).name
    data = Path(path).read_bytes()
    readable, erased = readable_ulog_bytes(data, name)
    said = io.StringIO()
    try:
        # pyulog prints its diagnostics to stdout, which holds our output: they are kept and shown as one warning
        with warnings.catch_warnings(), contextlib.redirect_stdout(said):
            warnings.simplefilter("ignore")
            ulog = ULog(io.BytesIO(readable), message_name_filter_list=_TOPICS, disable_str_exceptions=True)
    except Exception as exc:  # pyulog raises anything from struct.error to IndexError on damaged files
        raise library_error(path, "a PX4 ULog", exc) from None
    notes: list[str] = []
    corrupt = bool(getattr(ulog, "file_corruption", False)) or erased > 0
    if corrupt:
        notes.append(f"{name}: the ULog is corrupt (damaged bytes skipped"
                     f"{f', {erased} of them erased or zeroed' if erased else ''}); using the messages that could "
                     "be read")
    elif said.getvalue().strip():
        notes.append(f"{name}: pyulog: {said.getvalue().strip().splitlines()[0][:160]}")
    topics: dict[str, dict[int, dict]] = {}
    for d in ulog.data_list:
        topics.setdefault(d.name, {})[d.multi_id] = d.data
    params = dict(ulog.initial_parameters)
    streams = _mag_streams(topics, params, ulog.changed_parameters, name)
    cut = _truncation(data)
    if not streams:
        found = _all_topics(readable)
        raise LogFormatError(f"{name}: ULog has no magnetometer topic: it needs sensor_mag (raw), "
                             "vehicle_magnetometer or, in PX4 of 2016-2018 (before vehicle_magnetometer, which "
                             "v1.9 logs), sensor_combined (magnetometer_ga, instance 0 only) (found: "
                             f"{', '.join(found) or 'no topics'})" + truncated_hint(cut))
    gps = _gps(topics, notes, name)
    info: list[str] = []
    position, utc0, ground = _position(topics, info, name)
    if cut is not None:
        notes.append(truncation_note(name, "ULog", cut_at(cut, "message"), streams[0].t_s, streams[0].topic))
    current, throttle = _current_throttle(topics)
    metadata = {"corrupt": corrupt, "sys_name": _text(ulog.msg_info_dict.get("sys_name")),
                "ver_sw": _text(ulog.msg_info_dict.get("ver_sw")), "ver_hw": _text(ulog.msg_info_dict.get("ver_hw")),
                # the release (0xAABBCCTT): whether PX4 levelled an external magnetometer (core.px4_release)
                "ver_sw_release": _release(ulog.msg_info_dict.get("ver_sw_release")),
                # the rotation PX4 applies to raw sensor_accel (and internal magnetometers): exporters compose with it
                "board_rotation": params.get("SENS_BOARD_ROT"),
                # ... and the levelling PX4 applies on its left to every magnetometer (core.firmware.px4_level_matrix)
                "board_level_deg": _board_level_deg(params),
                # one row per sensor sample (repeats removed by time stamp): an unchanged reading is a real one
                DISTINCT_IN_TIME: True}
    notes.extend(_level_note(metadata, params, name))
    return Log(source=str(path), format=LogFormat.ULOG, streams=streams, firmware=Firmware.PX4,
               attitude=_attitude(topics), imu=_imu(topics), gps=gps, position=position, utc_at_zero=utc0,
               current_a=current, throttle=throttle, ground_course=ground, parameters=params, truncation=cut,
               notes=tuple(notes), info=tuple(info), metadata=metadata)


def _board_level_deg(params: dict) -> list[float] | None:
    """SENS_BOARD_X_OFF, _Y_OFF, _Z_OFF (deg) as logged, 0 (PX4's default) for one not logged; None where none is."""
    if not any(n in params for n in PX4_LEVEL_NAMES):
        return None
    return [float(params.get(n, 0.0)) for n in PX4_LEVEL_NAMES]


def _release(value: Any) -> int | str | None:
    """ver_sw_release as logged: an integer (uint32), else its text (damaged: ``core.px4_release`` names it)."""
    return value if value is None or (isinstance(value, int) and not isinstance(value, bool)) else _text(value)


def _level_note(metadata: dict, params: dict, name: str) -> list[str]:
    """The note where the log's PX4 version does not tell whether it levelled an external magnetometer, the board
    has levelling offsets and a slot in use may be external (CAL_MAGn_ROT not -1: PX4 keeps an internal one's at -1)
    (``core.px4_release.px4_levels_external``; the current rule is applied)."""
    level = metadata.get("board_level_deg") or ()
    slots = [n for n in range(4) if params.get(f"CAL_MAG{n}_ID")]
    if not any(abs(v) >= ROTATION_TOL_DEG for v in level) or (
            slots and all(params.get(f"CAL_MAG{n}_ROT") == -1 for n in slots)):
        return []
    _, note = px4_levels_external(metadata)
    return [f"{name}: {note} ({'/'.join(f'{v:g}' for v in level)} deg)"] if note else []


def _text(value: Any) -> str | None:
    """An info string as text: a damaged byte makes pyulog return bytes (or a number) instead of str."""
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, (bytes, bytearray)):
        return bytes(value).decode("utf-8", errors="replace")
    return str(value)


# ---------------------------------------------------------------------------------------------- magnetometer
def _vec(data: dict, names) -> np.ndarray | None:
    if all(n in data for n in names):
        return np.column_stack([np.asarray(data[n], dtype=np.float64) for n in names])
    return None


def _t_us(d: dict) -> np.ndarray:
    return np.asarray(d.get("timestamp_sample", d["timestamp"]), dtype=np.int64)


_GA = tuple(f"magnetometer_ga[{i}]" for i in range(3))


def _mag_streams(topics, params: dict, changed, name: str) -> tuple[MagStream, ...]:
    """Every magnetometer stream, in order of preference: raw sensor_mag, vehicle_magnetometer (calibrated),
    sensor_mag as older PX4 logged it (calibrated by the driver), sensor_combined.magnetometer_ga (PX4 of 2016-2018: PX4 PR #4917 gave sensor_combined its
    magnetometer_timestamp_relative; vehicle_magnetometer replaced it before v1.9)."""
    raw: list[MagStream] = []
    calibrated: list[MagStream] = []
    for inst, d in sorted(topics.get("sensor_mag", {}).items()):
        values = _vec(d, ("x", "y", "z"))
        if values is None or not values.shape[0]:
            continue
        applied = "x_raw" in d or "timestamp_sample" not in d
        dev = int(d["device_id"][0]) if "device_id" in d else None
        stream = _stream(inst, _t_us(d), values, "sensor_mag", applied, dev, params, changed, name,
                         _is_external(d))
        (calibrated if applied else raw).append(stream)
    vehicle, combined = [], []
    # one numbering for the tool: sensor_mag's multi_id (the sensors CAL_MAGn calibrate). vehicle_magnetometer's
    # multi_id is its own (SENS_MAG_MODE 1 publishes only the selected sensor, as instance 0): it is numbered as the
    # sensor_mag of the same device id where both record one
    by_device = {int(d["device_id"][0]): inst for inst, d in topics.get("sensor_mag", {}).items()
                 if "device_id" in d and len(d["device_id"]) and int(d["device_id"][0])}
    for inst, d in sorted(topics.get("vehicle_magnetometer", {}).items()):
        values = _vec(d, _GA)
        if values is not None and values.shape[0]:
            dev = int(d["device_id"][0]) if "device_id" in d else None
            vehicle.append(_stream(by_device.get(dev, inst) if dev else inst, _t_us(d), values,
                                   "vehicle_magnetometer", True, dev, params, changed, name))
    d = topics.get("sensor_combined", {}).get(0)
    values = None if d is None else _vec(d, _GA)
    if values is not None and values.shape[0]:
        t = np.asarray(d["timestamp"], dtype=np.int64)
        rel = d.get("magnetometer_timestamp_relative")
        if rel is not None:
            rel = np.asarray(rel, dtype=np.int64)
            ok = rel != _RELATIVE_INVALID
            t, values = t[ok] + rel[ok], values[ok]
        # sensor_combined repeats the last magnetometer sample at the IMU rate: a repeat has the same
        # timestamp + magnetometer_timestamp_relative (within a few microseconds of jitter); a reading that
        # did not change but has a new time stamp is a new sample, and is kept
        order = np.argsort(t, kind="stable")
        t, values = t[order], values[order]
        fresh = np.concatenate(([True], np.diff(t) > _REPEAT_JITTER_US))
        combined.append(_stream(0, t[fresh], values[fresh], "sensor_combined", True, None, params, changed, name))
    return tuple(raw + vehicle + calibrated + combined)


def _is_external(d: dict) -> bool | None:
    """``sensor_mag.is_external`` (PX4 1.11-1.13 drivers set it; VehicleMagnetometer passes it to the calibration,
    ``_calibration[i].set_device_id(report.device_id, report.is_external)``, which then treats the sensor as external
    or internal), None when the log has no such field or it changes during the log."""
    flags = d.get("is_external")
    if flags is None or not len(flags):
        return None
    values = np.unique(np.asarray(flags, dtype=bool))
    return bool(values[0]) if values.size == 1 else None


def _stream(inst: int, t_us: np.ndarray, values: np.ndarray, topic: str, applied: bool, dev: int | None,
            params: dict, changed, name: str, is_external: bool | None = None) -> MagStream:
    # sort and drop exact duplicates (sensor_combined repeats the last magnetometer sample at the IMU rate)
    t_us, first = np.unique(t_us, return_index=True)
    notes: tuple[str, ...] = ()
    if applied:
        notes = (f"{name}: {topic} already has PX4's onboard calibration (CAL_MAG offsets/scales) applied; a "
                 "calibration fitted to it is a residual correction on top of the stored one, not a replacement "
                 "for the CAL_MAGn_* parameters",)
    onboard = _onboard_calibration(params, dev, applied, changed)
    onboard["topic"] = topic   # which stage of PX4's chain the readings are (export.px4_compose)
    if is_external is not None:
        onboard["is_external"] = is_external
    return MagStream(inst, t_us * 1e-6, values[first], "gauss", applied, topic, onboard, device_id=dev,
                     axes="sensor" if topic == "sensor_mag" and not applied else "frd", notes=notes)


def _all_topics(data: bytes) -> list[str]:
    """Every logged topic name, for the error message (a second, unfiltered parse: only on the error path)."""
    from pyulog import ULog
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            return sorted({d.name for d in ULog(io.BytesIO(data), disable_str_exceptions=True).data_list})
    except Exception:
        return []


# ---------------------------------------------------------------------------------------------- IMU, attitude
def _imu(topics) -> dict[str, Imu]:
    """Raw ``sensor_accel``/``sensor_gyro`` (the frame of raw sensor_mag for internal sensors) and
    ``sensor_combined`` (body frame, calibrated)."""
    out: dict[str, Imu] = {}
    d = topics.get("sensor_combined", {}).get(0)
    if d is not None:
        t = np.asarray(d["timestamp"], dtype=np.int64)
        acc = _vec(d, ("accelerometer_m_s2[0]", "accelerometer_m_s2[1]", "accelerometer_m_s2[2]"))
        gyr = (_vec(d, ("gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"))
               if "gyro_rad[0]" in d else _vec(d, ("gyro_rad_s[0]", "gyro_rad_s[1]", "gyro_rad_s[2]")))
        accel = gyro = None
        if acc is not None:
            rel = np.asarray(d.get("accelerometer_timestamp_relative", np.zeros_like(t)), dtype=np.int64)
            ok = rel != _RELATIVE_INVALID
            accel = Series((t[ok] + rel[ok]) * 1e-6, acc[ok], "sensor_combined")
        if gyr is not None:
            gyro = Series(t * 1e-6, gyr, "sensor_combined")
        out["body"] = Imu(accel, gyro)
    raw = []
    for topic in ("sensor_accel", "sensor_gyro"):
        d = topics.get(topic, {}).get(0)
        v = None if d is None else _vec(d, ("x", "y", "z"))
        raw.append(None if v is None else Series(_t_us(d) * 1e-6, v, topic))
    out["sensor"] = Imu(*raw)
    return out


def _attitude(topics) -> Attitude | None:
    d = topics.get("vehicle_attitude", {}).get(0)
    if d is None:
        return None
    q_fields = _vec(d, tuple(f"q[{i}]" for i in range(4)))
    if q_fields is None:
        return None
    t, q = sorted_unique(_t_us(d) * 1e-6, q_fields)
    ok = np.linalg.norm(q, axis=1) > 0.5
    if np.count_nonzero(ok) < 2:
        return None
    return Attitude(t[ok], Rotation.from_quat(q[ok], scalar_first=True), "vehicle_attitude")


def _current_throttle(topics) -> tuple[Series | None, Series | None]:
    """battery_status.current_a (A; -1 = not measured) and actuator_controls_0 control[3] or the mean of
    actuator_motors (0-1)."""
    current = throttle = None
    bat = topics.get("battery_status", {}).get(0)
    if bat is not None and "current_a" in bat:
        c = np.asarray(bat["current_a"], dtype=np.float64)
        ok = c >= 0
        current = series(_t_us(bat)[ok] * 1e-6, c[ok], "battery_status.current_a")
    ctl = topics.get("actuator_controls_0", {}).get(0)
    mot = topics.get("actuator_motors", {}).get(0)
    if ctl is not None and "control[3]" in ctl:
        throttle = series(_t_us(ctl) * 1e-6, ctl["control[3]"], "actuator_controls_0.control[3]")
    elif mot is not None:
        m = np.column_stack([np.asarray(mot[k], dtype=np.float64) for k in mot if k.startswith("control[")])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a row of NaN (no motor output) stays NaN
            mean = np.nanmean(np.where(np.isfinite(m), m, np.nan), axis=1)
        throttle = series(_t_us(mot) * 1e-6, mean, "actuator_motors (mean)")
    return current, throttle


# ---------------------------------------------------------------------------------------------- GPS
def _gps(topics, notes: list[str], name: str) -> GpsFix | None:
    """First 3-D fix of vehicle_gps_position / sensor_gps.

    Field names differ by version (uORB msg/SensorGps.msg): up to v1.13 ``lat``/``lon`` int32 1e-7 deg and
    ``alt``/``alt_ellipsoid`` int32 mm; from v1.14 ``latitude_deg``/``longitude_deg`` float64 deg and
    ``altitude_msl_m``/``altitude_ellipsoid_m`` float64 m. ``time_utc_usec`` is UTC microseconds since 1970
    (0 when the receiver has no time).
    """
    for topic in ("vehicle_gps_position", "sensor_gps"):
        if topic not in topics:
            continue
        d = topics[topic][min(topics[topic])]
        n = len(d["timestamp"])
        if n == 0:
            continue
        fix = np.asarray(d.get("fix_type", np.full(n, 3)), dtype=np.int64)
        if "latitude_deg" in d:
            lat = np.asarray(d["latitude_deg"], dtype=np.float64)
            lon = np.asarray(d["longitude_deg"], dtype=np.float64)
            alt_ell = np.asarray(d["altitude_ellipsoid_m"], dtype=np.float64) if "altitude_ellipsoid_m" in d else None
            alt_msl = np.asarray(d.get("altitude_msl_m", np.zeros(n)), dtype=np.float64)
        elif "lat" in d:
            lat = np.asarray(d["lat"], dtype=np.float64) * 1e-7
            lon = np.asarray(d["lon"], dtype=np.float64) * 1e-7
            alt_ell = np.asarray(d["alt_ellipsoid"], dtype=np.float64) * 1e-3 if "alt_ellipsoid" in d else None
            alt_msl = np.asarray(d.get("alt", np.zeros(n)), dtype=np.float64) * 1e-3
        else:
            continue
        ok = (fix >= 3) & np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0)) & (np.abs(lat) <= 90)
        if not np.any(ok):
            continue
        i = int(np.argmax(ok))
        if alt_ell is not None and alt_ell[i] != 0:
            alt_m = float(alt_ell[i])
        else:
            alt_m = float(alt_msl[i])
            notes.append(f"{name}: GPS gives no ellipsoid height; using the MSL altitude (geoid offset < 0.11 km)")
        t_utc = int(d["time_utc_usec"][i]) if "time_utc_usec" in d else 0
        when = np.datetime64(t_utc, "us") if t_utc > 0 else None
        return GpsFix(lat_deg=float(lat[i]), lon_deg=float(lon[i]), alt_km=alt_m * 1e-3, time=when)
    return None


def _position(topics, info: list[str], name: str):
    """(position series, UTC at boot time 0, ground course) for an in-flight fit: vehicle_global_position, else
    the receiver's fixes; UTC from ``time_utc_usec``; course from the receiver's velocity."""
    position = ground = utc0 = None
    gp = topics.get("vehicle_global_position", {}).get(0)
    if gp is not None and "lat" in gp:
        alt = gp.get("alt_ellipsoid", gp["alt"])
        position = series(_t_us(gp) * 1e-6, np.column_stack([gp["lat"], gp["lon"], np.asarray(alt) * 1e-3]),
                          "vehicle_global_position")
    for topic in ("vehicle_gps_position", "sensor_gps"):
        g = topics.get(topic, {}).get(0)
        if g is None:
            continue
        t = _t_us(g) * 1e-6
        fix = np.asarray(g.get("fix_type", np.full(t.size, 3)))
        if "latitude_deg" in g:
            lat, lon = np.asarray(g["latitude_deg"]), np.asarray(g["longitude_deg"])
            alt = np.asarray(g.get("altitude_ellipsoid_m", g.get("altitude_msl_m")), dtype=np.float64)
        else:
            lat, lon = np.asarray(g["lat"]) * 1e-7, np.asarray(g["lon"]) * 1e-7
            alt = np.asarray(g.get("alt_ellipsoid", g["alt"]), dtype=np.float64) * 1e-3
        ok = (fix >= 3) & ((lat != 0) | (lon != 0))
        n_ok = int(np.count_nonzero(ok))
        if position is None and n_ok >= 1:
            rows = [0, 0] if n_ok == 1 else slice(None)   # one fix: held for a second
            position = series(np.r_[t[ok], t[ok][-1] + 1.0] if n_ok == 1 else t[ok],
                              np.column_stack([lat[ok], lon[ok], alt[ok] * 1e-3])[rows], topic)
        utc = np.asarray(g.get("time_utc_usec", np.zeros(t.size)), dtype=np.float64)
        good = np.nonzero(utc > 0)[0]
        if utc0 is None and good.size:
            i = int(good[0])
            utc0 = np.datetime64(int(utc[i] - t[i] * 1e6), "us")
        if ground is None and "vel_n_m_s" in g:
            vn, ve = np.asarray(g["vel_n_m_s"]), np.asarray(g["vel_e_m_s"])
            ground = series(t, np.column_stack([np.degrees(np.arctan2(ve, vn)) % 360, np.hypot(vn, ve)]), topic)
    if position is not None and position.source == "vehicle_global_position":
        info.append(f"{name}: position from vehicle_global_position")
    return position, utc0, ground


# ---------------------------------------------------------------------------------------------- parameters
def _onboard_calibration(params: dict, device_id: int | None, applied: bool, changed) -> dict:
    """The CAL_MAGn_* parameters stored in the log, and which slot belongs to the magnetometer read.

    PX4 finds a sensor's slot by matching CAL_MAGn_ID to the device id (sensor_calibration/Utilities.cpp
    ``FindCurrentCalibrationIndex``), not by uORB instance.
    """
    cal = {k: (float(v) if isinstance(v, float) else int(v)) for k, v in params.items() if k.startswith("CAL_MAG")}
    index = None
    if device_id is not None:
        for n in range(4):
            if cal.get(f"CAL_MAG{n}_ID") == device_id and device_id != 0:
                index = n
                break
    elif applied:
        # a calibrated stream without a device id (vehicle_magnetometer before 1.10, sensor_combined) is the voted
        # magnetometer: the sensor of the one slot in use (CAL_MAGn_ID set, CAL_MAGn_EN not 0: the voter skips a
        # disabled one, voted_sensors_update.cpp), where exactly one is
        used = [n for n in range(4) if cal.get(f"CAL_MAG{n}_ID") and cal.get(f"CAL_MAG{n}_EN", 1) != 0]
        index = used[0] if len(used) == 1 else None
    # pyulog lists every parameter message after the header as changed, also one repeating the value in effect
    # (px4_sample.ulg: MPC_Z_VEL_MAX_DN 1.0 twice, as its initial value): only a new value is a change
    now = dict(params)
    changed_cal: set[str] = set()
    for _, name, value in changed:
        if str(name).startswith(("CAL_MAG", "SENS_BOARD_")) and value != now.get(name):
            changed_cal.add(str(name))
        now[name] = value
    # what else may act on a calibrated stream, as logged (absent: the firmware has no such parameter): the
    # thermal compensation's offset and the bias estimator's (VehicleMagnetometer.cpp Run: Correct(...) -
    # _calibration_estimator_bias), which no CAL_MAGn_* records (export.px4_compose refuses where one is on)
    other = {k: int(params[k]) for k in _OTHER_CORRECTIONS if k in params}
    return {"autopilot": "px4", "units": "gauss", "parameters": cal, "index": index, "applied": bool(applied),
            "changed_during_log": sorted(changed_cal), "other_corrections": other}


#: PX4 parameters that switch on a correction of the calibrated magnetometer beyond CAL_MAGn_*: the magnetometer
#: thermal compensation, the magnetometer bias estimator (mag_bias_estimator)
_OTHER_CORRECTIONS = ("TC_M_ENABLE", "MBE_ENABLE")


def ulog_identity(path: str | os.PathLike) -> str | None:
    """The vehicle's ``sys_uuid`` from a ULog's header (info messages only: no data is parsed), or None."""
    from pyulog import ULog

    p = Path(path)
    # a damaged definitions section would hang pyulog: it is refused first
    readable, _ = readable_ulog_bytes(p.read_bytes(), p.name)
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):  # pyulog prints to stdout
        warnings.simplefilter("ignore")
        info = ULog(io.BytesIO(readable), message_name_filter_list=[]).msg_info_dict  # header, info, parameters
    uuid = info.get("sys_uuid")
    return _text(uuid) if uuid else None
