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

