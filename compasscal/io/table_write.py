"""Writing a table: named float columns as CSV, atomically, with the fingerprint of the bytes written."""

from __future__ import annotations

import io
import os
import re
from typing import Any

import numpy as np


def write_table(path: str | os.PathLike, columns: dict[str, np.ndarray], *, precision: int = 9,
                sidecar_follows: bool = False) -> dict[str, Any]:
    """Write named 1-D columns as CSV atomically; NaN is written as an empty cell. Returns ``{"size_bytes",
    "sha256"}`` of the bytes written (``compasscal extract`` records them in the table's sidecar).

    ``precision`` significant digits, except for columns of large values (e.g. Unix times), which keep
    ``LARGE_VALUE_DIGITS`` so that 1.7e9 s still resolves 10 us.

    A sidecar ``compasscal extract`` left beside an earlier table at ``path`` describes a table that is gone: it is
    removed once this one is in place, and said so unless ``sidecar_follows`` (extract, writing the new one next).
    """
    from ..core.atomic import atomic_open
    from .sidecar import LineEndDigest, drop_stale_sidecar, warn_dropped_sidecar

    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], dtype=np.float64) for k in names]) if names else np.empty((0, 0))
    with np.errstate(invalid="ignore"):
        peak = np.nanmax(np.abs(data), axis=0, initial=0.0) if data.size else np.zeros(len(names))
    fmt = [f"%.{LARGE_VALUE_DIGITS if p >= LARGE_VALUE else precision}g" for p in peak]
    digest = LineEndDigest()   # as the sidecar's reader counts the table (table_fingerprint)
    with atomic_open(path, "w", encoding="utf-8", newline="") as handle:
        for block in [None, *range(0, data.shape[0], 65536)]:
            if block is None:
                text = ",".join(names) + "\n"
            else:
                buffer = io.StringIO()
                np.savetxt(buffer, data[block:block + 65536], fmt=fmt, delimiter=",")
                text = _NAN_CELL.sub("", buffer.getvalue())
            digest.update(text.encode("utf-8"))
            handle.write(text)
    if sidecar_follows:
        drop_stale_sidecar(path)
    else:
        warn_dropped_sidecar(path)
    return digest.fingerprint()


#: columns whose values reach this are written with LARGE_VALUE_DIGITS significant digits
LARGE_VALUE = 1e5
LARGE_VALUE_DIGITS = 15
_NAN_CELL = re.compile(r"(?<![\w.])-?nan(?![\w])")
