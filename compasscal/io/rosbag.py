"""ROS 1 / ROS 2 bag reader (via rosbags' AnyReader): sensor_msgs/MagneticField, sensor_msgs/Imu, NavSatFix.

Conventions (ROS REPs): ``MagneticField.magnetic_field`` is in tesla (converted to uT here);
``Imu.linear_acceleration`` in m/s^2 is specific force -- it reads +9.81 up when at rest (REP-145) -- and
``angular_velocity`` rad/s. Body axes are FLU (x forward, y left, z up; REP-103), not compasscal's FRD. The reader
does **not** remap axes: it records ``metadata["axes"] = "flu"`` and warns, and the user maps them with
``--axes flu`` (the CLI's remapping applies to magnetometer and, unless --accel-axes says otherwise, IMU).

Time is the message header stamp (falling back to the bag's receive time when the stamp is zero).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.errors import LogFormatError
from ..data.recording import GpsFix, Recording
from .log import Imu, Log, LogFormat, MagStream, Series
from .support import library_error, resample

#: a bag file's first bytes (format detection, ``compasscal.io.detect_format``, and ``_require_kind_named``)
ROSBAG1_MAGIC = b"#ROSBAG V2.0"
SQLITE_MAGIC = b"SQLite format 3\x00"
MCAP_MAGIC = b"\x89MCAP0\r\n"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
IMU_TYPE = "sensor_msgs/msg/Imu"
FIX_TYPE = "sensor_msgs/msg/NavSatFix"


def _bag_path(path: Path) -> Path:
    """What AnyReader opens: a ROS 2 bag is its directory; a lone .db3 / .mcap inside one means the directory."""
    if path.is_file() and path.suffix.lower() in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return path


def _bag_kinds() -> tuple[tuple[bytes, str, str], ...]:
    """(first bytes, the suffix the bag library opens that kind of file by, its name): rosbags' AnyReader takes a
    ``.bag`` as ROS 1 and any other name as ROS 2, whose storage it picks by ``.db3`` / ``.mcap``."""
    return ((ROSBAG1_MAGIC, ".bag", "a ROS 1 bag"), (SQLITE_MAGIC, ".db3", "a ROS 2 bag's SQLite storage"),
            (MCAP_MAGIC, ".mcap", "a ROS 2 bag's MCAP storage"))


def _require_kind_named(path: Path) -> None:
    """LogFormatError (one line, naming the format and the fix) for a bag file whose content is of one kind and
    whose name the library opens as another (a ROS 2 .db3 named .bag was a UnicodeDecodeError, a ROS 1 bag named
    .db3 'file is not a database'). A bag folder (``_bag_path``) is opened by its metadata.yaml, not judged here."""
    if not path.is_file() or _bag_path(path) != path:
        return
    with open(path, "rb") as handle:
        head = handle.read(16)
    for magic, suffix, kind in _bag_kinds():
        # the library compares suffixes as written: X.BAG is not a .bag to it
        if head.startswith(magic) and path.suffix != suffix:
            named = f"named {path.suffix}" if path.suffix else "named without an extension"
            raise LogFormatError(f"{path.name}: {kind} by its content (it starts with {magic!r}), but {named}, "
                                 f"{_opened_as(path.suffix)}: rename it {path.stem}{suffix}")


def _opened_as(suffix: str) -> str:
    """What the bag library makes of a file named ``suffix`` (``_bag_kinds``)."""
    opened = {".bag": "a ROS 1 bag", ".db3": "a ROS 2 bag's SQLite storage", ".mcap": "a ROS 2 bag's MCAP storage"}
    if suffix in opened:
        return f"which the bag reader opens as {opened[suffix]}"
    return "which the bag reader opens as none (it knows a bag file by .bag, .db3 or .mcap only)"


def _stamp_s(msg, bag_ns: int) -> float:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is not None:
        sec = getattr(stamp, "sec", getattr(stamp, "secs", 0))
        nsec = getattr(stamp, "nanosec", getattr(stamp, "nsecs", 0))
        if sec or nsec:
            return float(sec) + float(nsec) * 1e-9
    return bag_ns * 1e-9


def read_rosbag(path: str | os.PathLike, *, instance: int | None = None) -> Recording:
    """Read a ROS 1 or ROS 2 bag into a Recording in uT, axes FLU (see module docstring).

    ``instance``: index of the MagneticField topic in name order (default 0, the first).
    """
    log = read_rosbag_log(path)
    want = 0 if instance is None else int(instance)
    if want not in log.instances:
        topics = log.metadata["topics"]
        raise LogFormatError(f"{Path(path).name}: no magnetometer instance {want}; the bag's MagneticField topics "
                             f"are {', '.join(topics)} (instances 0..{len(topics) - 1})")
    rec = log.recording(want)
    return replace(rec, metadata={**rec.metadata, "topic": log.metadata["topics"][want],
                                  "t0_s": float(log.stream(want).t_s[0])})


def read_rosbag_log(path: str | os.PathLike) -> Log:
    """Every MagneticField topic of a bag (instance = index in name order), the first Imu topic and the first
    NavSatFix fix, as the neutral ``Log``."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    name = path.name
    _require_kind_named(path)
    try:
        reader = AnyReader([_bag_path(path)], default_typestore=get_typestore(Stores.LATEST))
        reader.open()
    except Exception as exc:  # rosbags raises its own ReaderError, but also sqlite/yaml/KeyError on garbage
        raise library_error(path, "a ROS bag", exc) from None
    try:
        conns = list(reader.connections)
        mag_topics = sorted({c.topic for c in conns if c.msgtype == MAG_TYPE})
        if not mag_topics:
            found = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in conns})) or "no topics"
            raise LogFormatError(f"{name}: bag has no {MAG_TYPE} topic (found: {found})")
        imu_topics = sorted({c.topic for c in conns if c.msgtype == IMU_TYPE})
        fix_topics = sorted({c.topic for c in conns if c.msgtype == FIX_TYPE})
        selected = [c for c in conns if c.topic in mag_topics
                    or (imu_topics and c.topic == imu_topics[0]) or (fix_topics and c.topic == fix_topics[0])]
        mags, imu, gps = _read_messages(reader, selected, path, name)
    finally:
        try:
            reader.close()
        except Exception:
            pass
    streams = []
    for inst, topic in enumerate(mag_topics):
        if not mags.get(topic):
            continue
        t_v = np.asarray(mags[topic], dtype=np.float64)
        order = np.argsort(t_v[:, 0], kind="stable")
        streams.append(MagStream(inst, t_v[order, 0], t_v[order, 1:] * 1e6, "uT", False, topic,  # tesla -> uT
                                 axes="flu"))
    if not streams:
        raise LogFormatError(f"{name}: topic {mag_topics[0]} ({MAG_TYPE}) has no messages")
    imus = {}
    if len(imu) >= 2:
        a = np.asarray(imu, dtype=np.float64)
        imus["body"] = Imu(Series(a[:, 0], a[:, 1:4], imu_topics[0]), Series(a[:, 0], a[:, 4:7], imu_topics[0]))
    # the command line maps FLU by default and drops this note; in Python the caller maps them (remap)
    note = (f"{name}: ROS data are in FLU body axes (REP-103); compasscal expects FRD -- pass --axes flu "
            "(command line) or remap(recording, mag_axes='flu') (Python) to map them")
    return Log(source=str(path), format=LogFormat.ROSBAG, streams=tuple(streams), imu=imus, gps=gps,
               notes=(note,), metadata={"imu_topic": imu_topics[0] if imu_topics else None, "topics": mag_topics})


def _read_messages(reader, selected, path, name: str):
    """The one pass over the bag: magnetometer rows by topic, IMU rows, the first fix."""
    mags: dict[str, list] = {}
    imu: list[tuple] = []
    gps = None
    try:
        for conn, bag_ns, raw in reader.messages(connections=selected):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == MAG_TYPE:
                f = msg.magnetic_field
                mags.setdefault(conn.topic, []).append((_stamp_s(msg, bag_ns), f.x, f.y, f.z))
            elif conn.msgtype == IMU_TYPE:
                a, w = msg.linear_acceleration, msg.angular_velocity
                imu.append((_stamp_s(msg, bag_ns), a.x, a.y, a.z, w.x, w.y, w.z))
            elif gps is None and int(msg.status.status) >= 0 and np.isfinite(msg.latitude):
                # NavSatFix.altitude is above the WGS84 ellipsoid (sensor_msgs/NavSatFix.msg)
                gps = GpsFix(lat_deg=float(msg.latitude), lon_deg=float(msg.longitude),
                             alt_km=float(msg.altitude) * 1e-3,
                             time=np.datetime64(int(round(_stamp_s(msg, bag_ns) * 1e6)), "us"))
    except LogFormatError:
        raise
    except Exception as exc:
        n_mag = sum(len(v) for v in mags.values())
        if not n_mag:
            raise library_error(path, "a ROS bag", exc) from None
        warnings.warn(f"{name}: bag damaged after {n_mag} magnetometer messages ({exc.__class__.__name__}); "
                      "using those", stacklevel=4)
    return mags, imu, gps
