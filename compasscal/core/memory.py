"""Giving freed memory back to the system.

glibc keeps the heap memory a process frees for its next allocations: after a large read or a fit, the resident
size stays at its high-water mark. ``release_memory`` returns the free pages (``malloc_trim``), which keeps a long
batch's workers flat and a large CSV's fit from running on top of the reader's leftovers. It costs microseconds,
and unlike ``MALLOC_TRIM_THRESHOLD_`` it leaves glibc's dynamic mmap threshold (the fast path for numpy's arrays)
on. Elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os


@functools.lru_cache(maxsize=1)
def _malloc_trim():
    name = ctypes.util.find_library("c")
    try:
        return getattr(ctypes.CDLL(name), "malloc_trim", None) if name else None
    except OSError:
        return None


def resident_mib() -> float | None:
    """This process's resident size in MiB (Linux ``/proc/self/statm``), None where that cannot be read."""
    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (OSError, ValueError, IndexError):
        return None


def release_memory(above_mib: float | None = None) -> bool:
    """Return the memory this process has freed to the system (glibc ``malloc_trim(0)``; elsewhere nothing).
    With ``above_mib``, only when the resident size exceeds it: the pages given back must be faulted in again by
    the next large allocation (~10 % of a flight fit when done after every one), so a long batch trims only when
    it has grown. True when it trimmed."""
    trim = _malloc_trim()
    if trim is None:
        return False
    if above_mib is not None:
        rss = resident_mib()
        if rss is None or rss <= above_mib:
            return False
    trim(0)
    return True


__all__ = ["release_memory", "resident_mib"]
