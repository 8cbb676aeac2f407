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


@functools.lru_cache(maxsize=1)
def _malloc_trim():
    name = ctypes.util.find_library("c")
    try:
        return getattr(ctypes.CDLL(name), "malloc_trim", None) if name else None
    except OSError:
        return None


def release_memory() -> None:
    """Return the memory this process has freed to the system (glibc ``malloc_trim(0)``; elsewhere nothing)."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


__all__ = ["release_memory"]
