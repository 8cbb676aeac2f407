"""The live refit: one calibration of the stream so far, judged as ``calibrate`` judges it, in a worker process.

``fit_view`` is what a refit computes (``run_calibration`` with calibrate's options, and a sphere preview for the
picture while the pipeline refuses); ``run_in_worker`` runs it in the one worker process every session of this
process shares, so that a fit does not hold the interpreter the source and the page run in. ``LiveSession`` in
``session`` decides when to refit and words the state.
"""

from __future__ import annotations

from ..core.compat import StrEnum
import multiprocessing
import os
import signal
import threading
import warnings
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.errors import CompassCalError, InputError
from ..core.memory import release_memory
from ..data.calibration import Calibration
from ..data.preprocess import quasi_static_mask
from ..data.quality_record import CalibrationQuality
from ..data.recording import Recording
from ..estimators import sphere
from ..pipeline import MIN_SAMPLES, run_calibration
from ..quality import figures as quality
from ..quality.verdict import coverage_sentence, heading_verdict


class LiveState(StrEnum):
    """The session's state (``GET /api/state``'s ``state``; a StrEnum: it is its text in JSON and comparisons)."""

    COLLECTING = "collecting"
    GOOD = "good"
    REFUSED = "refused"


@dataclass
class Accepted:
    """What a view keeps of a run the pipeline accepted: its calibration and coverage. Not the run's cleaned
    samples and candidate fits: the worker would pickle them back on every refit (a stream of 200,000 samples is
    16 MB, and its candidates more) for a page that shows none of them."""

    calibration: Calibration
    coverage: quality.Coverage | None


@dataclass
class FitView:
    """What the page shows of the newest refit."""

    state: LiveState = LiveState.COLLECTING
    verdict: str = "keep turning: not fitted yet"   # until the first refit, samples or not
    reason: str = ""
    run: Accepted | None = None
    preview_offset: np.ndarray | None = None
    preview_radius: float | None = None
    coverage: quality.Coverage | None = None
    n_fitted: int = 0
    n_static: int = 0
    seconds: float = 0.0
    refits: int = 0
    at: float = 0.0
    notes: list[str] = field(default_factory=list)
    #: the refusal is of the input as read (an InputError: a mirrored dip against --dip-deg, a gyro against the
    #: field, --axes / --accel-sign), which no further turning mends
    input_refused: bool = False


def accepted_verdict(quality_: CalibrationQuality | Mapping[str, Any], limit_deg: float,
                     coverage: quality.Coverage | None) -> str:
    """The verdict text of an accepted fit (``compasscal.quality.verdict``, the rule calibrate's report states): "good:
    save" only when the whole predicted heading error is within the limit and no orientation is missing; otherwise
    "accepted: save, or keep turning" with the limit, the judged part and what is missing."""
    hv = heading_verdict(quality_, limit_deg)
    missing = list(coverage.missing_attitudes or coverage.missing_field_regions) if coverage is not None else []
    if hv.within_limit and not missing:
        return f"good: save ({hv.sentence()})"
    more = f"; keep turning: {', '.join(missing)} missing" if missing else ""
    return f"accepted: save, or keep turning to improve it ({hv.sentence()}; {coverage_sentence(quality_)}){more}"


# ---------------------------------------------------------------------------------------------------- the refit
def fit_view(rec: Recording, model: str, field_strength: float | None, use_accel: bool,
             max_heading_error_deg: float, dip_deg: float | None = None) -> FitView:
    """The pipeline's verdict on ``rec`` (``run_calibration`` with calibrate's options), a sphere preview for the
    picture while it refuses (never saved), and the coverage cells. Picklable in and out (runs in a worker)."""
    view = FitView(n_fitted=len(rec))
    if len(rec) >= min(MIN_SAMPLES.values()):   # the fewest any model fits: below it the session says "too few"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                run = run_calibration(rec, model=model, field_strength=field_strength, use_accel=use_accel,
                                      max_heading_error_deg=max_heading_error_deg, dip_deg=dip_deg)
            view.run = Accepted(run.calibration, run.coverage)
        except CompassCalError as err:
            view.reason, view.input_refused = str(err), isinstance(err, InputError)
    static = quasi_static_mask(rec) if rec.has_accel and use_accel else np.zeros(len(rec), bool)
    view.n_static = int(static.sum())
    if view.run is not None:
        view.coverage = view.run.coverage
        return view
    if len(rec) < 10:
        return view
    try:
        fit = sphere.fit(rec.mag)
    except Exception:  # a degenerate cloud (all samples alike): nothing to show yet
        return view
    if np.all(np.isfinite(fit.offset)) and np.isfinite(fit.field_strength) and fit.field_strength > 0:
        view.preview_offset, view.preview_radius = fit.offset, float(fit.field_strength)
        accel = rec.accel_mps2[static] if static.any() and rec.accel_mps2 is not None else None
        view.coverage = quality.coverage(rec.mag - fit.offset, accel)
    return view


# ---------------------------------------------------------------------------------------------------- the worker
class Stopped(Exception):
    """The session stopped while a refit was running."""


_POOL: ProcessPoolExecutor | None = None
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_POOL_LOCK = threading.Lock()


def _worker_pool() -> ProcessPoolExecutor:
    """One worker process for every session of this process, started on first use (spawned: this process has
    threads, which fork does not copy safely)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_ignore_sigint)
            # the refit's small matrix products gain little from BLAS threads, and on a small machine their
            # spinning takes the cores the source and the page need: the worker (started by this first task, and
            # inheriting the environment then) runs single-threaded BLAS
            saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
            os.environ.update({k: "1" for k in _BLAS_THREADS})
            try:
                _POOL.submit(int).result()
            finally:
                for key, value in saved.items():
                    if value is None:
                        os.environ.pop(key, None)
                    else:
                        os.environ[key] = value
        return _POOL


def _fit_view_trimmed(*args) -> FitView:
    """``fit_view`` in the worker, which then returns the memory the fit freed: a refit of a long stream allocates
    hundreds of MB, and glibc keeps the high-water mark between refits otherwise."""
    try:
        return fit_view(*args)
    finally:
        release_memory()


def run_in_worker(args: tuple, stop: threading.Event) -> FitView:
    """``fit_view(*args)`` in the worker process; Stopped as soon as ``stop`` is set (the fit is not waited for)."""
    global _POOL
    future = _worker_pool().submit(_fit_view_trimmed, *args)
    while True:
        try:
            return future.result(timeout=0.1)
        except FutureTimeout:
            if stop.is_set():
                future.cancel()
                raise Stopped from None
        except BrokenProcessPool:  # the worker died (killed, out of memory): start a new one next time
            with _POOL_LOCK:
                _POOL = None
            raise


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the main process stops the worker, not the signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def stop_worker() -> None:
    """Stop the refit worker without waiting for a fit in progress (at the end of the command)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            # the worker holds no state worth a clean exit, and its interpreter takes ~1 s to tear down
            # numpy/scipy: terminate it (concurrent.futures has no public call for that)
            workers = list(getattr(_POOL, "_processes", {}).values())
            manager = getattr(_POOL, "_executor_manager_thread", None)
            _POOL.shutdown(wait=False, cancel_futures=True)
            for worker in workers:
                worker.terminate()
            # the pool's manager thread closes its wake-up pipe when it sees the workers gone; Python 3.11's exit
            # hook writes to that pipe unlocked, a race that printed an OSError traceback on Ctrl-C during a refit:
            # wait for the thread here, so that the hook finds the pipe closed
            if manager is not None:
                manager.join(timeout=2.0)
            _POOL = None
