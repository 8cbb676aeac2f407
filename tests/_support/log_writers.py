"""Small valid logs written by the tests: a minimal ULog writer, a minimal DataFlash writer, a ROS 2 bag.

ULog layout (PX4 docs, dev_log/ulog_file_format.md; what pyulog parses): 16-byte header (magic, version, uint64
timestamp), then messages ``uint16 size, uint8 type, payload``: 'F' format, 'I' info, 'P' parameter, 'A' subscribe,
'D' data. DataFlash layout (pymavlink DFReader_binary): messages ``0xA3 0x95 type payload``; type 128 'FMT'
(format "BBnNZ") defines each message's struct format.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

# ---------------------------------------------------------------------------------------------- ULog
_ULOG_TYPES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H", "int16_t": "h",
               "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d", "bool": "?", "char": "c"}


class ULogWriter:
    def __init__(self) -> None:
        self.buf = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))
        self.formats: dict[str, list[tuple[str, str]]] = {}
        self.msg_ids: dict[tuple[str, int], int] = {}

    def _msg(self, kind: str, payload: bytes) -> None:
        self.buf += struct.pack("<HB", len(payload), ord(kind)) + payload

    def info(self, key: str, value: str) -> None:
        k = f"char[{len(value)}] {key}".encode()
        self._msg("I", bytes([len(k)]) + k + value.encode())

    def param(self, name: str, value: float | int) -> None:
        if isinstance(value, int):
            k, v = f"int32_t {name}".encode(), struct.pack("<i", value)
        else:
            k, v = f"float {name}".encode(), struct.pack("<f", value)
        self._msg("P", bytes([len(k)]) + k + v)

    def format(self, name: str, fields: list[tuple[str, str]]) -> None:
        """fields: (type, name) with type like 'float' or 'float[3]'; the first must be uint64_t timestamp."""
        self.formats[name] = fields
        self._msg("F", f"{name}:{''.join(f'{t} {n};' for t, n in fields)}".encode())

    def subscribe(self, name: str, multi_id: int = 0) -> int:
        msg_id = len(self.msg_ids)
        self.msg_ids[(name, multi_id)] = msg_id
        self._msg("A", struct.pack("<BH", multi_id, msg_id) + name.encode())
        return msg_id

    def data(self, name: str, multi_id: int, values: dict) -> None:
        payload = bytearray(struct.pack("<H", self.msg_ids[(name, multi_id)]))
        for ftype, fname in self.formats[name]:
            base, _, count = ftype.partition("[")
            code = _ULOG_TYPES[base]
            if count:
                n = int(count[:-1])
                payload += struct.pack(f"<{n}{code}", *values[fname])
            else:
                payload += struct.pack(f"<{code}", values[fname])
        self._msg("D", bytes(payload))

    def save(self, path) -> Path:
        Path(path).write_bytes(bytes(self.buf))
        return Path(path)


SENSOR_MAG = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("uint32_t", "device_id"),
              ("float", "x"), ("float", "y"), ("float", "z"), ("float", "temperature"), ("uint32_t", "error_count"),
              ("bool", "is_external")]
SENSOR_ACCEL = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("uint32_t", "device_id"),
                ("float", "x"), ("float", "y"), ("float", "z"), ("float", "temperature"),
                ("uint32_t", "error_count")]
SENSOR_GYRO = SENSOR_ACCEL
VEHICLE_GPS = [("uint64_t", "timestamp"), ("uint64_t", "time_utc_usec"), ("int32_t", "lat"), ("int32_t", "lon"),
               ("int32_t", "alt"), ("int32_t", "alt_ellipsoid"), ("uint8_t", "fix_type")]
SENSOR_GPS_NEW = [("uint64_t", "timestamp"), ("uint64_t", "time_utc_usec"), ("double", "latitude_deg"),
                  ("double", "longitude_deg"), ("double", "altitude_msl_m"), ("double", "altitude_ellipsoid_m"),
                  ("uint8_t", "fix_type")]


def write_modern_ulog(path, mag_by_instance: dict[int, np.ndarray], *, mag_dt_us=10_000, accel=True, gps="old",
                      device_ids=(0x30001, 0x30002), params=None, is_external=False) -> Path:
    """A PX4 v1.11+ style ULog: raw sensor_mag instances, sensor_accel/gyro at 2x rate, a GPS fix, CAL_MAG params
    (``params``: more parameters, name -> int or float; ``is_external``: sensor_mag.is_external of every sample)."""
    w = ULogWriter()
    w.info("sys_name", "PX4")
    w.info("ver_sw", "0123456789abcdef")
    w.param("CAL_MAG0_ID", int(device_ids[0]))
    w.param("CAL_MAG0_XOFF", 0.125)
    w.param("CAL_MAG0_YOFF", -0.25)
    w.param("CAL_MAG0_ZOFF", 0.0625)
    w.param("CAL_MAG1_ID", int(device_ids[1]))
    w.param("SENS_BOARD_ROT", 0)
    for name, value in (params or {}).items():
        w.param(name, value)
    w.format("sensor_mag", SENSOR_MAG)
    if accel:
        w.format("sensor_accel", SENSOR_ACCEL)
        w.format("sensor_gyro", SENSOR_GYRO)
    if gps == "old":
        w.format("vehicle_gps_position", VEHICLE_GPS)
    elif gps == "new":
        w.format("sensor_gps", SENSOR_GPS_NEW)
    for inst in mag_by_instance:
        w.subscribe("sensor_mag", inst)
    if accel:
        w.subscribe("sensor_accel")
        w.subscribe("sensor_gyro")
    if gps:
        w.subscribe("vehicle_gps_position" if gps == "old" else "sensor_gps")
    t0 = 1_000_000
    n = max(len(v) for v in mag_by_instance.values())
    for k in range(n):
        t = t0 + k * mag_dt_us
        if accel:
            for j in (0, 1):
                ta = t + j * mag_dt_us // 2 - 2000
                phase = ta * 1e-6
                w.data("sensor_accel", 0, {"timestamp": ta + 50, "timestamp_sample": ta, "device_id": 1,
                                            "x": phase, "y": 2 * phase, "z": -9.8, "temperature": 20.0,
                                            "error_count": 0})
                w.data("sensor_gyro", 0, {"timestamp": ta + 50, "timestamp_sample": ta, "device_id": 2,
                                           "x": 0.0, "y": 0.0, "z": phase, "temperature": 20.0, "error_count": 0})
        for inst, values in mag_by_instance.items():
            if k < len(values):
                x, y, z = (float(v) for v in values[k])
                w.data("sensor_mag", inst, {"timestamp": t + 100, "timestamp_sample": t,
                                             "device_id": int(device_ids[inst]), "x": x, "y": y, "z": z,
                                             "temperature": 20.0, "error_count": 0, "is_external": is_external})
        if gps and k in (1, 2):
            fix = 0 if k == 1 else 3  # first message without a fix: the reader must skip it
            if gps == "old":
                w.data("vehicle_gps_position", 0, {"timestamp": t, "time_utc_usec": 1_700_000_000_000_000,
                                                   "lat": 473977418, "lon": 85455938, "alt": 488_000,
                                                   "alt_ellipsoid": 535_500, "fix_type": fix})
            else:
                w.data("sensor_gps", 0, {"timestamp": t, "time_utc_usec": 1_700_000_000_000_000,
                                         "latitude_deg": 47.3977418, "longitude_deg": 8.5455938,
                                         "altitude_msl_m": 488.0, "altitude_ellipsoid_m": 535.5, "fix_type": fix})
    return w.save(path)


# ---------------------------------------------------------------------------------------------- DataFlash
_HEAD = b"\xa3\x95"
#: DataFlash format characters used here -> struct codes (pymavlink DFReader FORMAT_TO_STRUCT)
_DF_STRUCT = {"Q": "Q", "B": "B", "h": "h", "I": "I", "f": "f", "N": "16s", "n": "4s", "Z": "64s", "H": "H",
              "i": "i", "L": "i", "e": "i", "c": "h"}


class DataFlashWriter:
    def __init__(self) -> None:
        self.buf = bytearray()
        self.defs: dict[str, tuple[int, str, list[str]]] = {}
        self._define(128, "FMT", "BBnNZ", ["Type", "Length", "Name", "Format", "Columns"])

    def _define(self, type_id: int, name: str, fmt: str, columns: list[str]) -> None:
        length = 3 + struct.calcsize("<" + "".join(_DF_STRUCT[c] for c in fmt))
        self.defs[name] = (type_id, fmt, columns)
        self.buf += _HEAD + bytes([128]) + struct.pack("<BB4s16s64s", type_id, length, name.encode(), fmt.encode(),
                                                      ",".join(columns).encode())

    def define(self, name: str, fmt: str, columns: list[str]) -> None:
        self._define(129 + len(self.defs) - 1, name, fmt, columns)

    def write(self, name: str, *values) -> None:
        type_id, fmt, _ = self.defs[name]
        packed = []
        for code, v in zip(fmt, values):
            if code in "NnZ":
                v = v.encode()
            elif code == "L":
                v = int(round(v * 1e7))
            elif code in "ec":
                v = int(round(v * 100))
            packed.append(v)
        self.buf += _HEAD + bytes([type_id]) + struct.pack("<" + "".join(_DF_STRUCT[c] for c in fmt), *packed)

    def save(self, path) -> Path:
        Path(path).write_bytes(bytes(self.buf))
        return Path(path)


def write_dataflash(path, raw_by_instance: dict[int, np.ndarray], params: dict[str, float], *, mot=(0, 0, 0),
                    gps=True, accel=None, current=None) -> tuple[Path, dict[int, np.ndarray]]:
    """A new-style DataFlash log (MAG with instance field I) whose MagX.. are what ArduPilot would log.

    The logged field is computed with AP_Compass_Backend::correct_field from ``raw_by_instance`` (body-frame raw
    readings, mGauss) and the COMPASS_* ``params``, then truncated to int16 as Write_Compass_instance does.
    ``accel``: a constant IMU specific force (m/s^2) in place of the default slow x ramp; ``current``: BAT.Curr (A)
    at each MAG sample's time (one per sample of the longest instance). Returns the path and the logged (int16)
    fields per instance.
    """
    w = DataFlashWriter()
    w.define("PARM", "QNf", ["TimeUS", "Name", "Value"])
    w.define("MAG", "QBhhhhhhhhhBI", ["TimeUS", "I", "MagX", "MagY", "MagZ", "OfsX", "OfsY", "OfsZ", "MOfsX",
                                       "MOfsY", "MOfsZ", "Health", "S"])
    w.define("IMU", "QBffffff", ["TimeUS", "I", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"])
    w.define("GPS", "QBBIHBcLLe", ["TimeUS", "I", "Status", "GMS", "GWk", "NSats", "HDop", "Lat", "Lng", "Alt"])
    w.define("BAT", "QBff", ["TimeUS", "Inst", "Volt", "Curr"])
    for name, value in params.items():
        w.write("PARM", 1000, name, float(value))
    logged_all: dict[int, np.ndarray] = {}
    n = max(len(v) for v in raw_by_instance.values())
    for inst, raw in raw_by_instance.items():
        sfx = "" if inst == 0 else str(inst + 1)
        ofs = np.array([params.get(f"COMPASS_OFS{sfx}_{a}", 0.0) for a in "XYZ"])
        dia = np.array([params.get(f"COMPASS_DIA{sfx}_{a}", 1.0) for a in "XYZ"])
        odi = np.array([params.get(f"COMPASS_ODI{sfx}_{a}", 0.0) for a in "XYZ"])
        scale = params.get(f"COMPASS_SCALE{sfx}", 0.0)
        mat = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
        field = raw + ofs
        if 0.85 <= scale <= 1.4:
            field = field * scale
        field = field @ mat.T + np.asarray(mot, dtype=float)
        logged_all[inst] = np.trunc(field)  # (int16_t) cast truncates toward zero
    for k in range(n):
        t = 2_000_000 + k * 20_000
        for j in range(4):
            ti = t - 10_000 + j * 5_000
            w.write("IMU", ti, 0, 0.0, 0.0, 0.1, *((ti * 1e-6, 0.0, -9.8) if accel is None else accel))
        if current is not None and k < len(current):
            w.write("BAT", t, 0, 12.0, float(current[k]))
        if gps and k == 1:
            w.write("GPS", t, 0, 3, 6448000, 1973, 11, 0.77, -35.3626277, 149.1653034, 588.82)
        for inst, logged in logged_all.items():
            if k < len(logged):
                sfx = "" if inst == 0 else str(inst + 1)
                ofs = [int(params.get(f"COMPASS_OFS{sfx}_{a}", 0.0)) for a in "XYZ"]
                w.write("MAG", t, inst, *[int(v) for v in logged[k]], *ofs, *[int(m) for m in mot], 1, t)
    return w.save(path), logged_all


# ---------------------------------------------------------------------------------------------- ROS 2 bag
def write_ros2_bag(path, mag_tesla: np.ndarray, *, dt=0.01, imu=True, extra_mag_topics=0, with_mag=True) -> Path:
    """A ROS 2 (sqlite3) bag with sensor_msgs/MagneticField on /imu/mag and sensor_msgs/Imu on /imu/data."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    MF, Imu = ts.types["sensor_msgs/msg/MagneticField"], ts.types["sensor_msgs/msg/Imu"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    V3, Q = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Quaternion"]
    Str = ts.types["std_msgs/msg/String"]
    cov = np.zeros(9, dtype=np.float64)
    with Writer(path, version=8) as w:
        mag_conns = []
        if with_mag:
            mag_conns.append(w.add_connection("/imu/mag", MF.__msgtype__, typestore=ts))
            for i in range(extra_mag_topics):
                mag_conns.append(w.add_connection(f"/mag{i + 2}/field", MF.__msgtype__, typestore=ts))
        imu_conn = w.add_connection("/imu/data", Imu.__msgtype__, typestore=ts) if imu else None
        str_conn = w.add_connection("/status", Str.__msgtype__, typestore=ts)
        for k, m in enumerate(np.asarray(mag_tesla, dtype=float)):
            t = 1700000000.0 + k * dt
            sec = int(t)
            stamp = Time(sec=sec, nanosec=int(round((t - sec) * 1e9)))
            header = Header(stamp=stamp, frame_id="imu_link")
            for c, conn in enumerate(mag_conns):
                msg = MF(header=header, magnetic_field=V3(x=m[0] * (c + 1), y=m[1], z=m[2]),
                         magnetic_field_covariance=cov)
                w.write(conn, int(t * 1e9), ts.serialize_cdr(msg, MF.__msgtype__))
            if imu_conn is not None:
                msg = Imu(header=header, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=cov,
                          angular_velocity=V3(x=0.0, y=0.0, z=0.5), angular_velocity_covariance=cov,
                          linear_acceleration=V3(x=0.1 * k, y=0.0, z=9.81), linear_acceleration_covariance=cov)
                w.write(imu_conn, int(t * 1e9), ts.serialize_cdr(msg, Imu.__msgtype__))
            w.write(str_conn, int(t * 1e9), ts.serialize_cdr(Str(data="ok"), Str.__msgtype__))
    return Path(path)
