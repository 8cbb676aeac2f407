"""A live calibration: samples in, a background refit with the pipeline ``calibrate`` uses, a thinned buffer drawn.

"good" means exactly what ``compasscal calibrate`` would accept on the samples received so far: the refit (``refit``)
calls ``run_calibration`` on the consecutive stream (``stream``: every sample in arrival order with the source's
time stamps and, for a replay, its file's metadata; the newest ``stream.STREAM_KEEP`` of a longer stream) with the
same model, thresholds and ``--max-heading-error``, so that its verdict and stated error are calibrate's on those
samples; saving writes that calibration with ``Calibration.save`` (atomic), and nothing is saved while the state is
not good. The thinned buffer (``buffer``) is the picture: samples spread over the sphere for the 3-D view.

States: ``collecting`` (the pipeline refuses, and more orientations can fix it: the verdict names what is missing),
``good`` (it accepts: save; the verdict reads "good: save" only when the whole predicted heading error is within
``--max-heading-error`` and no orientation is missing, else "accepted: save, or keep turning" naming the limit, the
part it judged and what is missing, as ``compasscal.quality.verdict`` words it for every page), ``refused`` (it
refuses for a reason turning cannot fix -- a field strength impossible for Earth, i.e. wrong ``--units`` -- or the
source has ended with the pipeline still refusing).
"""

from __future__ import annotations

import threading
import time
import warnings
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.errors import FitRefused, InputError
from ..core.limits import EARTH_FIELD_UT
from ..core.memory import release_memory
from ..core.units import unit_to_ut
from ..data.axes import ACCEL_SIGN_KEY, accel_sign_factor, in_body, parse_axes, to_body
from ..data.calibration import Calibration, CalibrationQuality
from ..data.input_record import SignalRange, axes_used, with_input_record
from ..data.provenance import TEXT_STREAM_FORMAT
from ..data.recording import Recording
from ..geometry.ellipsoid import raw_field_radius
from ..pipeline import MAX_HEADING_ERROR_DEG, MIN_SAMPLES, MIN_STATIC_SAMPLES
from .buffer import DEFAULT_CAPACITY, ThinnedBuffer
from .lines import Samples
from .refit import FitView, LiveState, Stopped, accepted_verdict, fit_view, run_in_worker
from .stream import Stream

__all__ = ["EXPORT_SUFFIX", "FitView", "LiveOptions", "LiveSession", "LiveState", "REFIT_INTERVAL_S"]

#: the background refit runs at most this often (and only when samples arrived), and no sooner after one ends than
#: that refit took (a refit of a long stream takes seconds: the worker then fits at most half the time)
REFIT_INTERVAL_S = 0.3
#: newest raw samples kept for the page (the dot that follows the sensor, the trail behind it)
RECENT_KEEP = 256
#: the input rate is measured over this window
RATE_WINDOW_S = 2.0
#: export file name beside the -o path, per format
EXPORT_SUFFIX = {"ardupilot": ".param", "px4": ".params", "c": ".h"}
#: sources whose readings are text lines (``data.provenance.TEXT_STREAM_FORMAT``); MAVLink's are the autopilot's
TEXT_KINDS = ("serial", "udp", "stdin")


@dataclass
class LiveOptions:
    """The calibration options, as ``calibrate`` takes them, and where to save."""

    model: str = "auto"
    field_strength: float | None = None
    use_accel: bool = True
    max_heading_error_deg: float = MAX_HEADING_ERROR_DEG
    #: the site's dip (deg) where the stream does not measure one (calibrate's --dip-deg); None: not given
    dip_deg: float | None = None
    mag_axes: str | None = None
    accel_axes: str | None = None
    #: what the accelerometer logs (calibrate's --accel-sign): "gravity" negates it on arrival, as calibrate on reading
    accel_sign: str = "specific-force"
    output: str | None = None
    capacity: int = DEFAULT_CAPACITY
    #: writes a calibration as ardupilot / px4 / c to a path and returns its warnings (the CLI passes
    #: ``compasscal.export.export_calibration``: exporters sit in a layer above this one)
    exporter: Callable[[Calibration, str, str], list[str]] | None = None
    #: adds the range of the signal a replayed autopilot log's onboard motor compensation acts on to the saved
    #: provenance, as calibrate does (the CLI passes ``cli.common.add_signal_range``, a layer above; None: left out)
    signal_range: SignalRange | None = None
    #: refit in a worker process (see LiveSession.refit); False: in a thread of this process
    refit_worker: bool = True


class LiveSession:
    """Thread-safe: sources call ``ingest`` from their threads, the server reads ``state``/``points``."""

    def __init__(self, source_factory, options: LiveOptions | None = None) -> None:
        self.options = options or LiveOptions()
        self._mag_axes = parse_axes(self.options.mag_axes)
        self._accel_axes = parse_axes(self.options.accel_axes if self.options.accel_axes else self.options.mag_axes)
        # the gyro follows the accelerometer's axes, not its sign (``data.axes.as_specific_force``)
        self._accel_sign = accel_sign_factor(self.options.accel_sign)
        self.buffer = ThinnedBuffer(self.options.capacity)
        self.stream = Stream()
        self.source = source_factory(self.ingest)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._refit_thread = threading.Thread(target=self._refit_loop, name="compasscal-live-refit", daemon=True)
        self._fit_version = -1
        self._generation = 0
        self.worker_note = ""
        self.view = FitView()
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.received = 0
        self.recent = np.full((RECENT_KEEP, 3), np.nan)
        self._arrivals: deque[tuple[float, int]] = deque()
        self.started = time.monotonic()

    # ------------------------------------------------------------------------------------------------ lifecycle
    def start(self) -> "LiveSession":
        self._refit_thread.start()
        self.source.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.source.stop()
        if self._refit_thread.is_alive():
            self._refit_thread.join(2.0)

    def reset(self) -> None:
        """Forget every sample and fit (the source keeps running)."""
        with self._lock:
            self.buffer.clear()
            self.stream.clear()
            self.source.parser.restart_time_order()   # the rows kept from now on are compared with each other only
            self.view = FitView()
            self._fit_version = -1
            self._generation += 1
            self._reset_counters()

    # ------------------------------------------------------------------------------------------------ input
    def ingest(self, batch: Samples) -> None:
        """Take a batch from the source: map its axes to body FRD, append it to the stream the refit calibrates and
        offer it to the thinned buffer the page draws; the accelerometer as specific force (--accel-sign)."""
        accel = self._accel_sign * in_body(batch.accel_mps2, self._accel_axes)
        batch = Samples(in_body(batch.mag, self._mag_axes), accel, in_body(batch.gyro_rad_s, self._accel_axes),
                        batch.units, batch.t_s)
        now = time.monotonic()
        with self._lock:
            self.stream.append(batch)
            centre, radius = self._sphere_estimate()
            self.buffer.offer(batch, centre, radius)
            k = len(batch)
            self.received += k
            self.recent = np.vstack([self.recent, batch.mag[-RECENT_KEEP:]])[-RECENT_KEEP:]
            self._arrivals.append((now, k))
            while self._arrivals and self._arrivals[0][0] < now - RATE_WINDOW_S:
                self._arrivals.popleft()

    def _sphere_estimate(self) -> tuple[np.ndarray | None, float | None]:
        """Centre and radius of the raw cloud: the latest fit's, else half the extent of the kept samples."""
        v = self.view
        if v.run is not None:
            cal = v.run.calibration
            return cal.offset, raw_field_radius(cal.matrix, cal.field_strength)
        if v.preview_offset is not None:
            return v.preview_offset, v.preview_radius
        if self.buffer.n < 2:
            return None, None
        kept = self.buffer.mag[:self.buffer.n]
        low, high = kept.min(axis=0), kept.max(axis=0)
        return (low + high) / 2.0, float(np.mean(high - low) / 2.0)

    @property
    def input_rate_hz(self) -> float:
        now = time.monotonic()
        with self._lock:
            while self._arrivals and self._arrivals[0][0] < now - RATE_WINDOW_S:
                self._arrivals.popleft()
            if not self._arrivals:
                return 0.0
            span = min(max(now - self.started, 0.25), RATE_WINDOW_S)
            return sum(k for _, k in self._arrivals) / span

    # ------------------------------------------------------------------------------------------------ refit
    def _refit_loop(self) -> None:
        while not self._stop.wait(max(REFIT_INTERVAL_S, self.view.seconds)):
            if self.stream.version != self._fit_version or (self.source.finished
                                                            and self.view.state == LiveState.COLLECTING):
                try:
                    self.refit()
                except Stopped:
                    return
                except Exception as err:  # never let a bug in one refit stop the live view
                    self.view.reason = f"internal error in the refit: {err.__class__.__name__}: {err}"

    def recording(self, fitted: bool = True) -> Recording:
        """The stream as a Recording: the samples received (the newest STREAM_KEEP), consecutive, in arrival order,
        with the source's time stamps and metadata: what calibrate reads from the same samples (what the refit
        calibrates; ``fitted``: marked as the samples the refit is fitting)."""
        with self._lock:
            mag, accel, gyro, t_s = self.stream.snapshot()
            if fitted:
                self._fit_version = self.stream.version
        seconds = getattr(self.source, "seconds", None)   # text lines: their time column read as a file's is
        t_s = t_s if seconds is None else seconds(t_s)
        has_accel = np.isfinite(accel).all(axis=1).any()
        has_gyro = np.isfinite(gyro).all(axis=1).any()
        # negated on arrival, recorded as calibrate's reading records it: the convention check then advises undoing it
        signed = {ACCEL_SIGN_KEY: self.options.accel_sign} if self._accel_sign < 0 and has_accel else {}
        return Recording(mag=mag, units=self.source.units, t_s=t_s, accel_mps2=accel if has_accel else None,
                         gyro_rad_s=gyro if has_gyro else None, source=f"compasscal live ({self.source.kind})",
                         metadata={**getattr(self.source, "metadata", {}),
                                   "units_source": self.source.units_source, **signed})

    def refit(self) -> FitView:
        """Calibrate the stream now, as ``calibrate`` would; update and return the view.

        The numbers are computed in a worker process (``options.refit_worker``): a fit holds the interpreter for
        tens of milliseconds at a time, which would delay the source and the page updates in this one.
        """
        t0 = time.perf_counter()
        rec = self.recording()
        o = self.options
        args = (rec, o.model, o.field_strength, o.use_accel, o.max_heading_error_deg, o.dip_deg)
        generation = self._generation
        view = None
        if o.refit_worker:
            try:
                view = run_in_worker(args, self._stop)
            except RuntimeError as err:
                # e.g. a script without an ``if __name__ == "__main__":`` guard cannot spawn: refit here instead
                o.refit_worker = False
                self.worker_note = f"refits run in this process (no worker process: {str(err).split('.')[0]})"
        if view is None:
            view = fit_view(*args)
        view.refits, view.at = self.view.refits + 1, time.monotonic()
        self._judge(rec, view)
        # the snapshot of the stream (up to 16 MB) and its pickled copy, given back to the system: glibc otherwise
        # keeps them from refit to refit
        del rec, args
        release_memory()
        view.seconds = time.perf_counter() - t0
        with self._lock:
            if generation == self._generation:  # not from before a reset
                self.view = view
        return view

    def _judge(self, rec: Recording, view: FitView) -> None:
        if view.run is not None:
            view.state, view.verdict = LiveState.GOOD, accepted_verdict(view.run.calibration.quality,
                                                                self.options.max_heading_error_deg, view.coverage)
            return
        if view.input_refused:   # calibrate's one-line refusal of the input as read: turning cannot mend it
            view.state, view.verdict = LiveState.REFUSED, f"refused: {view.reason}"
            return
        n = len(rec)
        smallest = MIN_SAMPLES["sphere"] if self.options.model == "auto" else MIN_SAMPLES.get(self.options.model, 0)
        if n < smallest:
            view.state = LiveState.REFUSED if self.source.finished else LiveState.COLLECTING
            view.verdict = f"keep turning: {n} of the {smallest} well-spread samples needed so far"
            view.reason = view.reason or f"too few samples ({n}, need {smallest})"
            return
        scale = unit_to_ut(rec.units)
        if view.preview_radius is not None and scale is not None:
            radius_ut = view.preview_radius * scale
            if not EARTH_FIELD_UT[0] <= radius_ut <= EARTH_FIELD_UT[1]:
                view.state = LiveState.REFUSED
                view.verdict = (f"refused: the field strength is {radius_ut:.3g} uT, impossible for Earth "
                                f"({EARTH_FIELD_UT[0]:g}-{EARTH_FIELD_UT[1]:g} uT): check --units")
                return
        missing = []
        if view.coverage is not None:
            missing = view.coverage.missing_attitudes or view.coverage.missing_field_regions
        if self.source.finished:
            view.state = LiveState.REFUSED
            view.verdict = f"refused: {view.reason}"
        else:
            view.state = LiveState.COLLECTING
            view.verdict = f"keep turning: {', '.join(missing)} missing" if missing else \
                f"keep turning: {view.reason}"
        if rec.has_accel and self.options.use_accel and view.n_static < MIN_STATIC_SAMPLES:
            view.notes.append("hold the sensor still for a moment in each orientation: the accelerometer needs "
                              f"{MIN_STATIC_SAMPLES} quasi-static samples for the mag-to-body rotation")

    # ------------------------------------------------------------------------------------------------ output
    def calibration(self) -> Calibration:
        """The calibration ``calibrate`` would write now; FitRefused with the reason while the state is not good."""
        v = self.view
        if v.state != LiveState.GOOD or v.run is None:
            raise FitRefused(f"not saved: the calibration is not good yet ({v.verdict}"
                             + (f"; {v.reason}" if v.reason and v.reason not in v.verdict else "") + ")")
        # the mapping and provenance as calibrate records them: of the replayed file read as calibrate reads it
        # (its path names the log, its fingerprint and sidecar; mapped and signed, as ingest takes each batch), else
        # of the stream the refit calibrated
        mag_axes, accel_axes = self.options.mag_axes, self.options.accel_axes
        replayed = getattr(self.source, "recording", None)
        if not isinstance(replayed, Recording):
            stream = self.recording(fitted=False)
            # its format named, not "other" (which no reader gives): a text stream's lines are taken as a CSV's
            # columns are, so apply/heading still check a CSV of that sensor against the --axes recorded
            stream.metadata.setdefault("format", TEXT_STREAM_FORMAT if self.source.kind in TEXT_KINDS else self.source.kind)
            return with_input_record(v.run.calibration, stream, axes_used(mag_axes, accel_axes))
        rec = to_body(replayed, mag_axes, accel_axes, self.options.accel_sign)
        return with_input_record(v.run.calibration, rec, axes_used(mag_axes, accel_axes), str(replayed.source),
                                 self.options.signal_range)

    def save(self, path: str | None = None) -> str:
        """Write the calibration (compasscal/1) atomically to ``path`` (default: the -o path)."""
        cal = self.calibration()
        target = path or self.options.output
        if not target:
            raise InputError("no output file: start compasscal live with -o FILE to save the calibration")
        cal.save(target)
        return str(target)

    def export(self, fmt: str) -> tuple[str, list[str]]:
        """Write the calibration as ``fmt`` (ardupilot, px4, c) beside the -o path; return the path and warnings."""
        if self.options.exporter is None:
            raise InputError("export is not available in this session (no exporter given)")
        if fmt not in EXPORT_SUFFIX:
            raise InputError(f"unknown export format {fmt!r}; use one of {', '.join(EXPORT_SUFFIX)}")
        if not self.options.output:
            raise InputError("no output file: start compasscal live with -o FILE; exports are written beside it")
        cal = self.calibration()
        path = str(Path(self.options.output).with_suffix(EXPORT_SUFFIX[fmt]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            notes = self.options.exporter(cal, fmt, path)
        return path, notes

    # ------------------------------------------------------------------------------------------------ views
    def state(self) -> dict:
        """The contract of ``GET /api/state``: state, samples, coverage_pct, model, predicted_heading_error_deg,
        missing, warnings, and what the page shows besides (fit, source, rates)."""
        v = self.view
        src = self.source
        run = v.run
        cal = run.calibration if run is not None else None
        q = cal.quality if cal is not None else CalibrationQuality()
        pred = q.prediction
        worst = [v for v in (pred.level, pred.tilt30) if v is not None]
        cov = v.coverage
        missing = (cov.missing_attitudes or cov.missing_field_regions) if cov is not None else []
        fit = None
        if cal is not None:
            fit = {"preview": False, "offset": cal.offset.tolist(), "matrix": cal.matrix.tolist(),
                   "field_strength": cal.field_strength, "units": cal.units, "frame": cal.frame,
                   "field_scatter_pct": q.field_scatter_pct, "condition_number": q.condition_number,
                   "predicted_heading_error_deg": {"level": pred.level, "tilt30": pred.tilt30},
                   "offset_std": None if cal.offset_std is None else cal.offset_std.tolist()}
        elif v.preview_offset is not None:
            fit = {"preview": True, "model": "sphere", "offset": v.preview_offset.tolist(),
                   "field_strength": v.preview_radius, "units": src.units}
        warnings_out = list(cal.warnings) if cal is not None else []
        warnings_out += v.notes + src.parser.notes + src.notes + ([self.worker_note] if self.worker_note else [])
        if src.parser.malformed:
            warnings_out.append(f"{src.parser.malformed} malformed line(s) ignored; last: "
                                f"{src.parser.malformed_examples[-1]!r}")
        if src.silent:
            warnings_out.append(f"source {src.kind}: no data for {time.monotonic() - src.last_data:.1f} s "
                                "(disconnected or silent; it is picked up again when data return)")
        if self.stream.received > self.stream.n:
            warnings_out.append(f"the refit calibrates the newest {self.stream.n} of the {self.stream.received} "
                                "samples received (calibrate's verdict on those samples)")
        if src.units_source == "default":
            warnings_out.append("no unit given or found in the header: readings taken as raw counts (pass --units)")
        return {
            "state": v.state, "verdict": v.verdict, "reason": v.reason,
            "samples": self.received, "samples_kept": self.buffer.n, "samples_fitted": v.n_fitted,
            "coverage_pct": None if cov is None else 100.0 * cov.field_fraction,
            "attitude_coverage_pct": None if cov is None or cov.gravity_fraction is None
            else 100.0 * cov.gravity_fraction,
            "missing": list(missing), "model": cal.model if cal is not None else None,
            "predicted_heading_error_deg": max(worst) if worst else None,
            "max_heading_error_deg": self.options.max_heading_error_deg,
            "fit": fit, "warnings": warnings_out,
            "source": {"kind": src.kind, "status": src.status, "connected": src.connected, "silent": src.silent,
                       "finished": src.finished, "lines": src.parser.lines, "malformed_lines": src.parser.malformed,
                       "malformed_examples": list(src.parser.malformed_examples), "units": src.units},
            "input_rate_hz": self.input_rate_hz,
            "refit": {"count": v.refits, "seconds": v.seconds,
                      "age_s": None if not v.at else time.monotonic() - v.at},
            "output": self.options.output, "can_save": v.state == LiveState.GOOD and bool(self.options.output),
        }

    def display(self, recent: int = 0, kept: bool = False) -> dict:
        """Points for the 3-D view in display units (the fitted sphere has radius 1): the ``recent`` newest raw
        samples and, with ``kept``, every kept sample, each raw (centred) and calibrated; the cell counts."""
        v = self.view
        with self._lock:
            rec_raw = self.recent[-recent:] if recent else np.empty((0, 3))
            kept_raw = self.buffer.mag[:self.buffer.n].copy() if kept else None
            version = self.buffer.version
        out: dict = {"seq": self.received, "version": version}
        if v.run is not None:
            cal = v.run.calibration
            centre, scale = cal.offset, cal.matrix / cal.field_strength
            radius = raw_field_radius(cal.matrix, cal.field_strength)
        elif v.preview_offset is not None:
            assert v.preview_radius is not None  # set with the preview offset
            centre, radius = v.preview_offset, v.preview_radius
            scale = np.eye(3) / radius
        else:
            estimate, estimated_radius = self._sphere_estimate()
            centre, radius = ((np.zeros(3), 1.0) if estimate is None or not estimated_radius
                              else (estimate, estimated_radius))
            scale = np.eye(3) / radius

        def both(raw: np.ndarray) -> dict:
            ok = raw[np.isfinite(raw).all(axis=1)]
            return {"raw": np.round((ok - centre) / radius, 4).tolist(),
                    "cal": np.round((ok - centre) @ scale.T, 4).tolist()}

        out["recent"] = both(rec_raw)
        if kept_raw is not None:
            out["kept"] = both(kept_raw)
        if v.coverage is not None:
            out["cells"] = v.coverage.field_counts.tolist()
        return out
