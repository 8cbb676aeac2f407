"""The local cluster compasscal starts: its workers run the numerics as fast as a plain process would."""

from __future__ import annotations

import os

from compasscal.fleet import open_client


def _malloc_trim() -> str | None:
    return os.environ.get("MALLOC_TRIM_THRESHOLD_")


def _threads() -> str | None:
    return os.environ.get("OMP_NUM_THREADS")


def _config() -> dict:
    import dask

    from compasscal.fleet.runner import WORKER_CONFIG

    return {k: dask.config.get(k) for k in WORKER_CONFIG}


def test_workers_run_without_dasks_malloc_trim_threshold_and_profiler():
    # Dask's nannies set MALLOC_TRIM_THRESHOLD_, which switches off glibc's dynamic mmap threshold: the flight fit
    # then ran ~35 % slower in a worker than in this process. The thread limits Dask sets stay (one per worker).
    client = open_client(workers=1, processes=True)
    try:
        client.wait_for_workers(1)
        assert list(client.run(_malloc_trim).values()) == [None]
        assert list(client.run(_threads).values()) == ["1"]
        # no profiler and short diagnostic logs: nothing in the worker grows with the batch
        from compasscal.fleet.runner import WORKER_CONFIG
        assert list(client.run(_config).values()) == [WORKER_CONFIG]
    finally:
        client.close()
        client.cluster.close()


def test_release_memory_returns_freed_heap_to_the_system():
    import ctypes.util
    import resource

    import numpy as np

    from compasscal.fleet.tasks import release_memory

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
    release_memory()
    assert rss_kib() < before - 100_000, "malloc_trim gave back less than 100 MB of the 288 MB freed"
    assert keep.sum() == 12_000
