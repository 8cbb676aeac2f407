"""Which vehicle a log came from, read from the log's header: ArduPilot board serial (the MCU unique id the
firmware prints at boot) or SYSID_THISMAV, PX4 ``sys_uuid``, the MAVLink system id of a tlog; else the folder.

SYSID_THISMAV defaults to 1 on every ArduPilot vehicle, so on its own it does not tell two vehicles apart: it is
qualified with the folder name (``<folder>/sysid<N>``). Every reader stops at the first identifying message, so
identifying a log costs a small part of reading it.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import warnings
from pathlib import Path

from ..io import quiet_library
from ..io.ulog import readable_ulog_bytes

#: ArduPilot's boot message with the MCU's unique id, e.g. "CubeOrange 00340032 3436510A 31383838"
_BOARD_UID = re.compile(r"^(?P<board>\S+)\s+(?P<uid>(?:[0-9A-F]{8}\s*){3})$")
#: messages read at most while looking for the identity in a DataFlash log (they come first in the log)
_MAX_HEADER_MESSAGES = 20_000


@contextlib.contextmanager
def _silent():
    """The parsing library's prints and warnings, dropped: identity is best effort, the fit speaks for the log."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with quiet_library("identity", "pymavlink"):
            yield


def vehicle_of(path: str | os.PathLike, folder: str | None = None) -> tuple[str, str]:
    """(vehicle id, where it came from: "board serial" | "sys_uuid" | "SYSID_THISMAV" | "mavlink sysid" |
    "folder"). ``folder`` names the log's folder when ``path`` is a temporary copy (default: ``path``'s folder).
    Never raises: a log whose header cannot be read is named by its folder."""
    p = Path(path)
    folder = folder or p.parent.name or "."
    try:
        suffix = p.suffix.lower()
        found = None
        if suffix == ".ulg":
            found = _ulog(p)
        elif suffix == ".bin":
            found = _dataflash(p, folder)
        elif suffix == ".tlog":
            found = _tlog(p, folder)
        if found:
            return found
    except Exception:  # noqa: BLE001 - a damaged header leaves the folder name; the fit reports the damage
        pass
    return folder, "folder"


def _ulog(p: Path) -> tuple[str, str] | None:
    from pyulog import ULog

    # a damaged definitions section would hang pyulog: it is refused first
    readable, _ = readable_ulog_bytes(p.read_bytes(), p.name)
    with _silent(), contextlib.redirect_stdout(io.StringIO()):  # pyulog prints to stdout
        info = ULog(io.BytesIO(readable), message_name_filter_list=[]).msg_info_dict  # header, info, parameters
    uuid = info.get("sys_uuid")
    return (f"px4:{uuid}", "sys_uuid") if uuid else None


def _dataflash(p: Path, folder: str) -> tuple[str, str] | None:
    from pymavlink import DFReader

    with _silent():  # pymavlink prints "bad header" per damaged byte; the fit reports the damage once
        log = DFReader.DFReader_binary(str(p), zero_time_base=False)
        return _dataflash_identity(log, folder)


def _dataflash_identity(log, folder: str) -> tuple[str, str] | None:
    sysid = None
    for _ in range(_MAX_HEADER_MESSAGES):
        msg = log.recv_match(type=["MSG", "PARM"])
        if msg is None:
            break
        if msg.get_type() == "MSG":
            m = _BOARD_UID.match(str(msg.Message).strip())
            if m:
                return f"{m['board']}:{''.join(m['uid'].split())}", "board serial"
        elif str(msg.Name) == "SYSID_THISMAV" and sysid is None:
            sysid = int(msg.Value)
    return (f"{folder}/sysid{sysid}", "SYSID_THISMAV") if sysid is not None else None


def _tlog(p: Path, folder: str) -> tuple[str, str] | None:
    from pymavlink import mavutil

    with _silent():
        conn = mavutil.mavlink_connection(str(p), robust_parsing=True)
        return _tlog_identity(conn, folder)


def _tlog_identity(conn, folder: str) -> tuple[str, str] | None:
    from pymavlink import mavutil

    try:
        for _ in range(_MAX_HEADER_MESSAGES):
            msg = conn.recv_match(type="HEARTBEAT")
            if msg is None:
                return None
            if msg.type != mavutil.mavlink.MAV_TYPE_GCS:  # the autopilot's heartbeat, not the ground station's
                return f"{folder}/sysid{msg.get_srcSystem()}", "mavlink sysid"
    finally:
        conn.close()
    return None
