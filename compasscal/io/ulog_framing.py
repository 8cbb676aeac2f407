"""The byte framing of a PX4 ULog: where a damaged, erased or truncated file stops being readable.

pyulog reads damaged files in ways that hang (a corrupt definitions header stepped over byte by byte, backwards at
the end of the file) or crawl (megabytes of erased flash, one byte at a time); these walks find those places
without parsing the messages, so that ``compasscal.io.ulog`` hands pyulog only what it can read.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from ..core.errors import LogFormatError

#: ULog message types (ULog file format spec: definitions and data section); the framing walk stops at others
_ULOG_TYPES = frozenset(b"BFIMPQARDLCSO")
_ULOG_HEADER_LEN = 16  # magic (7), version (1), timestamp (8)
#: message types pyulog's definitions loop handles; 'A', 'L', 'C' start the data section
_DEFINITION_TYPES = frozenset(b"BFIMPQ")
_DATA_START_TYPES = frozenset(b"ALC")
#: pyulog's own test for a corrupt header (ULog._check_packet_corruption)
_CORRUPT_SIZE = 10000
#: message types pyulog's data loop handles; any other type with size 0 or > 10000 (or type 0) is corrupt there
_DATA_TYPES = frozenset(b"IMPQARDLCOS")
#: a run of erased (0xFF) or zeroed bytes this long is cut out before pyulog reads the file (see without_erased_runs)
_ERASED_RUN = re.compile(rb"\x00{16,}|\xff{16,}")


def check_definitions(data: bytes, name: str, cut: int = 0) -> None:
    """Refuse a definitions section that pyulog would never finish reading, naming the byte.

    pyulog's ``_read_file_definitions`` steps over a corrupt header (unknown type, size 0 or > 10000) by reading the
    message and seeking back all but one byte; when such a header's message runs past the end of the file (a log
    ending in erased flash, 0xFF, which is what SD cards and flash chips hold after the last write) the read is
    short and the seek goes backwards: it loops forever. This walks the same steps, without reading, until the data
    section starts. ``cut``: the erased bytes already cut out of ``data`` (the byte named then counts without
    them)."""
    n = len(data)
    pos = _ULOG_HEADER_LEN
    while pos + 3 <= n:
        size = data[pos] | (data[pos + 1] << 8)
        kind = data[pos + 2]
        if kind in _DATA_START_TYPES:
            return
        if kind in _DEFINITION_TYPES:
            pos += 3 + size
            continue
        if kind == 0 or size == 0 or size > _CORRUPT_SIZE:  # corrupt: pyulog advances by one byte
            if pos + 3 + size > n:
                where = f" (counted without the {cut} erased or zeroed bytes cut out)" if cut else ""
                raise LogFormatError(f"{name}: corrupt ULog at byte {pos}{where}: the definitions section runs into "
                                     f"damaged bytes (0x{data[pos]:02X} 0x{data[pos + 1]:02X} 0x{kind:02X}...: "
                                     "erased flash or a cut write) and no data follows; the log holds no "
                                     "readable data")
            pos += 1
        else:  # an unknown but well-formed message: skipped
            pos += 3 + size


def ulog_truncation(path: str | os.PathLike) -> dict[str, int] | None:
    """Where a ULog ends mid-message: ``{"offset": byte where the incomplete message starts, "size": file size,
    "missing": bytes it lacks}``, or None when the file ends on a message boundary (a file cut exactly between two
    messages cannot be told from a complete one: ULog has no end marker).

    pyulog stops silently at a message whose declared size runs past the end of the file ("file is most likely
    cut"); this walks the message framing (3-byte header: uint16 size, uint8 type) to find it. A walk that meets an
    unknown message type stops without a verdict -- that is corruption, which pyulog reports itself."""
    return _truncation(Path(path).read_bytes())


def without_erased_runs(data: bytes) -> tuple[bytes, int]:
    """The log with every run of 0x00 / 0xFF bytes that breaks the message framing cut out, and how many bytes
    were cut.

    pyulog steps through a corrupt region one byte at a time (read a header, see it is corrupt, seek back): a few
    microseconds per byte, so a few MB of erased flash or zeroed sectors take minutes. Inside such a run every
    offset is a corrupt header (type 0, or size 0xFFFF of type 0xFF), so pyulog would skip it byte by byte and
    resume exactly where the run ends; cutting the run (all but its last two bytes, whose headers reach past it)
    gives pyulog the same messages at once. Runs inside well-framed messages (zero-filled payloads) are kept: only
    a run where the framing walk meets a corrupt header is cut."""
    n = len(data)
    pos = _ULOG_HEADER_LEN
    pieces, start, cut = [], 0, 0
    while pos + 3 <= n:
        size = data[pos] | (data[pos + 1] << 8)
        kind = data[pos + 2]
        if kind in _DATA_TYPES or kind in _DEFINITION_TYPES:
            pos += 3 + size
        elif kind == 0 or size == 0 or size > _CORRUPT_SIZE:
            run = _ERASED_RUN.match(data, pos)
            if run and run.end() - 2 > pos:
                pieces.append(data[start:pos])
                cut += run.end() - 2 - pos
                start = pos = run.end() - 2
            else:
                pos += 1
        else:
            pos += 3 + size
    if not cut:
        return data, 0
    pieces.append(data[start:])
    return b"".join(pieces), cut


def _truncation(data: bytes) -> dict[str, int] | None:
    n = len(data)
    pos = _ULOG_HEADER_LEN
    if n < pos:
        return {"offset": 0, "size": n, "missing": pos - n}
    while pos < n:
        if pos + 2 > n:   # one byte of the header: the message's size is unknown
            return {"offset": pos, "size": n, "missing": pos + 3 - n}
        if pos + 3 > n:
            return {"offset": pos, "size": n, "missing": pos + 3 + (data[pos] | (data[pos + 1] << 8)) - n}
        size = data[pos] | (data[pos + 1] << 8)
        if data[pos + 2] not in _ULOG_TYPES:
            return None
        end = pos + 3 + size
        if end > n:
            return {"offset": pos, "size": n, "missing": end - n}
        pos = end
    return None


def readable_ulog_bytes(data: bytes, name: str) -> tuple[bytes, int]:
    """The bytes of a ULog (``data``, the file ``name``) that pyulog can read without hanging, and how many erased
    or zeroed bytes were cut out; LogFormatError (naming the byte) for a definitions section pyulog would never
    finish."""
    check_definitions(data, name)
    readable, erased = without_erased_runs(data)
    if erased:  # cutting a run can join a damaged header to a shorter tail: what pyulog reads is checked too
        check_definitions(readable, name, cut=erased)
    return readable, erased
