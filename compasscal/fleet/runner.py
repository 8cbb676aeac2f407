"""``run_fleet``: a batch of logs on a Dask cluster, results appended to the fleet dataset.

The client hashes nothing itself: SHA-256 and calibration both run on the workers, which read the logs by path (a
log whose size and modification time match a row of the dataset keeps that row's SHA-256 and is not read again).
On a real cluster the logs must therefore be on storage every worker sees under the same path (a shared file
system); the dataset and the calibration files are written by the client only. Rows come back as the tasks finish
and are written in parts of ``part_size`` rows, so a crash loses at most one part and a re-run resumes.
"""

from __future__ import annotations

import importlib.util
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ..errors import InputError
from .dataset import done_keys, known_hashes, write_part
from .tasks import FleetOptions, calibrate_log, discover, failure_row, file_stamp, one_line, try_sha256

#: rows per Parquet part: small enough that a crash loses little, large enough that parts stay few
PART_ROWS = 200


@dataclass
class Progress:
    """Where a batch is: logs done (ok), failed (refused or error), remaining, and the rate so far."""

    total: int
    done: int = 0
    failed: int = 0
    started: float = field(default_factory=time.perf_counter)

    @property
    def remaining(self) -> int:
        return self.total - self.done - self.failed

    @property
    def logs_per_min(self) -> float:
        elapsed = time.perf_counter() - self.started
        return 60.0 * (self.done + self.failed) / elapsed if elapsed > 0 else 0.0


@dataclass
class FleetRun:
    """What a batch did: logs found, skipped (already in the dataset), run; rows written; parts; the dashboard."""

    found: int
    skipped: int
    run: int
    rows: int
    ok: int
    failed_logs: int
    parts: list[str]
    seconds: float
    dashboard: str | None = None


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
    environ = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
               if k != "MALLOC_TRIM_THRESHOLD_"}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes,
                               dashboard_address=":0")  # any free port: never collide with a running cluster
    return Client(cluster)


def run_fleet(inputs: list[str], out: str, options: FleetOptions, *, client, force: bool = False,
              part_rows: int = PART_ROWS, progress: Callable[[Progress], None] | None = None) -> FleetRun:
    """Calibrate every log ``inputs`` name (folders, globs, files) on ``client``'s cluster and append the rows to
    the dataset under ``out``. Logs whose (sha256, job) the dataset has are skipped unless ``force``."""
    from distributed import as_completed

    start = time.perf_counter()
    paths = sorted({p for spec in inputs for p in discover(spec)})
    # a file unchanged since the dataset read it keeps its sha256; only the others are read to be hashed
    known = known_hashes(out)
    keys = {p: (p, *file_stamp(p)) for p in paths}
    hashed = {p: (known[keys[p]], None) for p in paths if keys[p] in known}
    fresh = [p for p in paths if p not in hashed]
    hashed.update(zip(fresh, client.gather(client.map(try_sha256, fresh, pure=False))))
    unreadable = [failure_row(p, None, options.job, why) for p, (sha, why) in hashed.items() if sha is None]
    hashes = {p: sha for p, (sha, _) in sorted(hashed.items()) if sha is not None}
    have = set() if force else done_keys(out)
    todo = [p for p in hashes if (hashes[p], options.job) not in have]
    # one task per log; identical files (same sha256) are calibrated once
    unique = list({hashes[p]: p for p in todo}.items())
    state = Progress(total=len(unique) + len(unreadable), failed=len(unreadable))
    futures = {client.submit(calibrate_log, path, sha, options, pure=False): (path, sha) for sha, path in unique}
    parts: list[str] = []
    buffer: list[dict[str, Any]] = list(unreadable)  # retried by the next run: they have no sha256 to skip by
    n_rows = n_ok = 0
    try:
        for future in as_completed(futures):
            path, sha = futures[future]
            try:
                rows = future.result()
            except Exception as err:  # noqa: BLE001 - a worker that died on this log (KilledWorker, ...) is its row
                rows = [failure_row(path, sha, options.job, one_line(err))]
            future.release()
            ok = any(r["status"] == "ok" for r in rows)
            state.done += ok
            state.failed += not ok
            n_ok += sum(r["status"] == "ok" for r in rows)
            buffer.extend(rows)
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
    return FleetRun(found=len(paths), skipped=len(hashes) - len(todo), run=len(unique), rows=n_rows, ok=n_ok,
                    failed_logs=state.failed, parts=parts, seconds=time.perf_counter() - start,
                    dashboard=dashboard_of(client))
