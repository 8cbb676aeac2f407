"""``run_fleet``: a batch of logs on a Dask cluster, results appended to the fleet dataset.

The client reads no log: one task per log, on a worker, reads it once (a URL's log is copied to the worker first),
hashes it and calibrates it (``tasks.process_log``). A log whose size and modification time match a row of the
dataset keeps that row's SHA-256, and is skipped without a task when the dataset has its result. On a real cluster
the logs must therefore be on storage every worker sees under the same path (a shared file system) or at URLs
fsspec reads (an object store); the dataset and the calibration files are written by the client only. Rows come back as the tasks finish
and are written in parts of ``part_size`` rows, so a crash loses at most one part and a re-run resumes.
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ..core.errors import InputError
from .dataset import done_keys, known_hashes, write_part
from .tasks import FleetOptions, failure_row, list_logs, one_line, process_log

#: rows per Parquet part: small enough that a crash loses little, large enough that parts stay few
PART_ROWS = 200

#: the configuration of the workers of a local cluster. Dask's statistical profiler samples every thread each
#: 10 ms and keeps 1000 s of call trees; the system monitor keeps an hour of 2-Hz samples; the low-level logs keep
#: 1000 transitions: all of it grows with the batch (+50 MiB per worker over 1000 logs), none of it is used here.
WORKER_CONFIG = {"distributed.worker.profile.enabled": False,
                 "distributed.admin.system-monitor.log-length": 120,
                 "distributed.admin.low-level-log-length": 100}


@dataclass
class Progress:
    """Where a batch is: logs done (ok), failed (refused or error), remaining, and the rate so far.

    :ivar total: logs the batch runs (those not skipped)
    :ivar done: logs finished with an ok row (or found in the dataset by their task)
    :ivar failed: logs refused or failed on every compass
    :ivar started: ``time.perf_counter()`` at the start
    """

    total: int
    done: int = 0
    failed: int = 0
    started: float = field(default_factory=time.perf_counter)

    @property
    def remaining(self) -> int:
        """Logs not finished yet."""
        return self.total - self.done - self.failed

    @property
    def logs_per_min(self) -> float:
        """Logs finished (ok or not) per minute since the start."""
        elapsed = time.perf_counter() - self.started
        return 60.0 * (self.done + self.failed) / elapsed if elapsed > 0 else 0.0


@dataclass
class FleetRun:
    """What a batch did: logs found, skipped (already in the dataset), run; rows written; parts; the dashboard.

    :ivar found: logs the inputs name
    :ivar skipped: logs whose result the dataset already had
    :ivar run: logs calibrated now (their rows written, ok or not)
    :ivar rows: rows written
    :ivar ok: ok rows written
    :ivar failed_logs: logs refused or failed on every compass
    :ivar parts: the Parquet parts written
    :ivar seconds: wall time of the batch
    :ivar dashboard: the Dask dashboard's address, None without one
    :ivar duplicates: logs identical (same sha256) to another of the batch, not calibrated twice
    """

    found: int
    skipped: int
    run: int
    rows: int
    ok: int
    failed_logs: int
    parts: list[str]
    seconds: float
    dashboard: str | None = None
    duplicates: int = 0                       # logs identical (same sha256) to another of the batch: not repeated


def dashboard_of(client) -> str | None:
    """The Dask dashboard's address, or None when there is none."""
    # distributed serves the dashboard only with bokeh installed; without it the link would lead nowhere
    if importlib.util.find_spec("bokeh") is None:
        return None
    return getattr(client, "dashboard_link", None)


def open_client(*, scheduler: str | None = None, workers: int = 2, processes: bool = True):
    """A dask.distributed Client: to the scheduler at ``scheduler``, else to a new LocalCluster of ``workers``
    single-threaded workers (the fits are numpy/scipy: one thread each avoids oversubscribing the cores)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as err:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {one_line(err)}; start one with "
                             "'dask scheduler' (and 'dask worker ADDRESS'), or leave out --scheduler") from None
    if workers < 1:
        raise InputError(f"--workers must be at least 1, not {workers}")
    # Dask's nannies set MALLOC_TRIM_THRESHOLD_ for their workers; setting it at all switches off glibc's dynamic
    # mmap threshold, so every large numpy array is mapped and faulted in afresh: the flight fit ran 35 % slower in
    # a worker than in a plain process (0.55 vs 0.41 s per 10-min log). The nanny reads this once, when it starts.
    # Memory stays flat instead through tasks.release_memory (malloc_trim after every task) and WORKER_CONFIG.
    environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
               if k != "MALLOC_TRIM_THRESHOLD_"}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ, **WORKER_CONFIG}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes,
                               dashboard_address=":0")  # any free port: never collide with a running cluster
    return Client(cluster)


def run_fleet(inputs: list[str], out: str, options: FleetOptions, *, client, force: bool = False,
              part_rows: int = PART_ROWS, progress: Callable[[Progress], None] | None = None) -> FleetRun:
    """Calibrate every log ``inputs`` name (folders, globs, files) on ``client``'s cluster and append the rows to
    the dataset under ``out``. Logs whose (sha256, job, options fingerprint) the dataset has are skipped unless
    ``force``: a re-run with other options calibrates again."""
    from distributed import as_completed

    start = time.perf_counter()
    listed: dict[str, tuple[int | None, int | None]] = {}
    for spec in inputs:
        listed.update(list_logs(spec))
    paths = sorted(listed)
    have = set() if force else done_keys(out)
    # a file unchanged since the dataset read it keeps its sha256; if the dataset has its result, no task at all
    known = known_hashes(out)
    sha_of = {p: known.get((p, *listed[p])) for p in paths}
    skipped = {p for p in paths if sha_of[p] and (sha_of[p], options.job, options.fingerprint) in have}
    todo, queued = [], set()
    for p in (p for p in paths if p not in skipped):
        if sha_of[p] in queued:
            continue  # identical files (same sha256) are calibrated once
        if sha_of[p]:
            queued.add(sha_of[p])
        todo.append(p)
    done = frozenset(have)
    # every task needs the set (a new file's sha256 is learnt on the worker): sent to each worker once
    done_ref = client.scatter([done], broadcast=True)[0] if done else done
    state = Progress(total=len(todo))
    futures = {client.submit(process_log, p, sha_of[p], options, done_ref, pure=False): p for p in todo}
    parts: list[str] = []
    buffer: list[dict[str, Any]] = []
    written: set[str] = set()
    n_rows = n_ok = n_run = duplicates = 0
    n_skipped = len(skipped)
    try:
        for future in as_completed(futures):
            path = futures[future]
            try:
                sha, rows = future.result()
            except Exception as err:  # noqa: BLE001 - a worker that died on this log (KilledWorker, ...) is its row
                sha, rows = sha_of[path], [failure_row(path, sha_of[path], options.job, one_line(err))]
            future.release()
            failed = False
            if not rows:                      # changed stamp, same content: the dataset has it
                n_skipped += 1
            elif sha is not None and sha in written:
                duplicates += 1               # a copy of a log this batch already calibrated
            else:
                if sha is not None:
                    written.add(sha)
                n_run += 1
                n_ok += sum(r["status"] == "ok" for r in rows)
                failed = not any(r["status"] == "ok" for r in rows)
                buffer.extend(rows)
            state.failed += failed
            state.done += not failed
            if len(buffer) >= part_rows:
                parts.append(str(write_part(out, buffer)))
                n_rows += len(buffer)
                buffer = []
            if progress:
                progress(state)
    finally:
        # an interrupted batch keeps what finished: the re-run resumes after it
        if buffer:
            parts.append(str(write_part(out, buffer)))
            n_rows += len(buffer)
    return FleetRun(found=len(paths), skipped=n_skipped, run=n_run, rows=n_rows, ok=n_ok,
                    failed_logs=state.failed, parts=parts, seconds=time.perf_counter() - start,
                    dashboard=dashboard_of(client), duplicates=duplicates)
