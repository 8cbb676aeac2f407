"""compasscal.core.memory: freed heap given back to the system, only above a ceiling when one is given."""

from __future__ import annotations

import ctypes
import ctypes.util
import resource

import numpy as np
import pytest

from compasscal.core.memory import release_memory, resident_mib


def test_release_memory_returns_freed_heap_to_the_system():
    if not ctypes.util.find_library("c") or not hasattr(ctypes.CDLL(ctypes.util.find_library("c")), "malloc_trim"):
        release_memory()  # not glibc: nothing to call, and nothing raised
        return

    def rss_kib() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * (resource.getpagesize() // 1024)

    # 96-kB arrays (below glibc's smallest mmap threshold, 128 kB: they come from the heap), all but the last
    # freed: the last one pins the heap's top, so glibc cannot shrink the heap by itself
    blocks = [np.ones(12_000) for _ in range(3_000)]   # 288 MB
    keep = blocks[-1]
    del blocks
    before = rss_kib()
    assert release_memory(above_mib=1e9) is False  # below the ceiling: nothing is trimmed
    assert rss_kib() > before - 50_000
    assert release_memory(above_mib=0.0) is True
    assert rss_kib() < before - 100_000, "malloc_trim gave back less than 100 MB of the 288 MB freed"
    assert keep.sum() == 12_000
    assert resident_mib() == pytest.approx(rss_kib() / 1024, rel=0.05)
