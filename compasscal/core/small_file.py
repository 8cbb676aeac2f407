"""Reading a small input file (a calibration, a vehicle plan) with one clear message for each way it can fail."""

from __future__ import annotations

import os

from .errors import CompassCalError


def read_small_file(path: str | os.PathLike, max_bytes: int, noun: str,
                    error: type[CompassCalError]) -> bytes:
    """The bytes of ``path``, at most ``max_bytes`` of them; ``error`` (naming the file as a ``noun``, e.g.
    "calibration file") when it does not exist, is a directory, or is larger (then it is not what it claims)."""
    try:
        with open(path, "rb") as handle:
            data = handle.read(max_bytes + 1)
    except FileNotFoundError:
        raise error(f"{path}: no such {noun}") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, not a {noun}") from None
    if len(data) > max_bytes:
        size = f"{max_bytes >> 20} MB" if max_bytes >= 1 << 20 else f"{max_bytes >> 10} kB"
        raise error(f"{path}: over {size}, not a {noun}")
    return data
