"""What one worker does for one log: identify it, calibrate it with the existing workflows, and return plain rows.

A task never raises: a log that cannot be read or calibrated becomes a row with ``status`` "refused" (the data do
not support a calibration: ``FitRefused``) or "error" (anything else, with a one-line ``Type: message``), so one bad
log never stops the batch. Rows are plain dicts of str / float / int / None (cheap to send back to the client); an
ok row carries its calibration's JSON under ``calibration_json`` for the client to write beside the dataset.
"""

from __future__ import annotations

import datetime as _dt
from ..core.compat import StrEnum
import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..data.axes import ACCEL_SIGNS, parse_axes, to_body
from ..data.calibration import Calibration, finite_or_none
from ..data.input_record import SignalRange, axes_used, with_input_record
from ..core.errors import CompassCalError, FitRefused, InputError
from ..flight import run_flight
from ..io import read_recording
from ..io.csv_columns import column_names
from ..core.memory import release_memory, resident_mib
from ..pipeline import MAX_HEADING_ERROR_DEG, run_calibration
from ..pipeline.assumed_dip import check_given_dip
from ..quality.figures import judged_heading_error_deg
from ..core.units import convert_field
from .identity import vehicle_of
from .storage import find, folder_of, local_file, stamp


class TaskStatus(StrEnum):
    """A row's ``status`` (a StrEnum: it is its text in the dataset and in comparisons)."""

    OK = "ok"
    #: the data do not support a calibration (FitRefused)
    REFUSED = "refused"
    #: anything else, with a one-line ``Type: message``
    ERROR = "error"

#: the log formats a fleet batch picks up (compared case-insensitively)
LOG_SUFFIXES = (".bin", ".ulg", ".tlog", ".csv")
JOBS = ("calibrate", "flight")
_HASH_CHUNK = 1 << 20


#: FleetOptions' calibrate-only fields and their defaults (refused with the flight job, which would ignore them)
_CALIBRATE_ONLY = {"dip_deg": None, "use_accel": True, "field_strength": None, "columns": None, "accel_units": "auto",
                   "gyro_units": "rad/s", "accel_sign": "specific-force"}
#: how the CLI spells a field whose option is not its name
_OPTION = {"use_accel": "--no-accel"}


@dataclass(frozen=True)
class FleetOptions:
    """The input options of ``calibrate`` / ``flight`` that apply to every log of a batch.

    :ivar job: "flight" (``run_flight``, the in-flight fit) or "calibrate" (``run_calibration``)
    :ivar units: magnetometer unit of CSV logs (None: from the header)
    :ivar date: a date or decimal year for logs without GPS time
    :ivar axes: calibrate: magnetometer axes to body FRD (as ``--axes``)
    :ivar accel_axes: calibrate: the IMU's axes to body FRD
    :ivar model: calibrate: the model; flight: the structure ("auto" chooses)
    :ivar max_heading_error_deg: calibrate and flight: refuse a fit whose predicted heading error exceeds this
    :ivar dip_deg: calibrate: the site's dip (deg) where a log does not measure one (calibrate's --dip-deg), the
        same for every log of the batch; None: not given
    :ivar use_accel: calibrate: False ignores the accelerometer (calibrate's --no-accel)
    :ivar field_strength: calibrate: |calibrated field| in the log's units (--field-strength); None: fitted
    :ivar columns: calibrate: a CSV's column names (--columns)
    :ivar accel_units: calibrate: a CSV's accelerometer unit (--accel-units)
    :ivar gyro_units: calibrate: a CSV's gyro unit (--gyro-units)
    :ivar accel_sign: calibrate: what the accelerometer logs (--accel-sign)
    :ivar instance: flight: a compass index or "all"; calibrate: an index (the first when "all")
    :ivar signal: flight: the interference signal ("auto", "current", "throttle"; None: no interference term)
    :ivar field_model: flight: the geomagnetic model ("auto", "wmm2025", "wmmhr2025", "igrf14")
    :ivar signal_range: calibrate: adds the range of the signal an autopilot log's onboard motor compensation acts
        on to each calibration's provenance, as calibrate does (the CLI passes ``cli.common.add_signal_range``:
        export, which measures it, is a layer above; None: left out, and export then says the fate it assumes).
        How a result is recorded, not an option of the fit: not in ``fingerprint``
    """

    job: str = "flight"
    units: str | None = None
    date: Any = None                        # a date or decimal year for logs without GPS time
    axes: str | None = None                 # calibrate: magnetometer axes to body FRD
    accel_axes: str | None = None
    model: str = "auto"                     # calibrate: the model; flight: the structure
    max_heading_error_deg: float = MAX_HEADING_ERROR_DEG  # calibrate: refuse a fit predicted worse than this
    dip_deg: float | None = None            # calibrate: the site's dip where a log does not measure it
    use_accel: bool = True                  # calibrate: as calibrate's --no-accel (negated), and the rest alike
    field_strength: float | None = None
    columns: str | None = None
    accel_units: str = "auto"
    gyro_units: str = "rad/s"
    accel_sign: str = "specific-force"
    instance: str = "all"                   # flight: an index or "all"; calibrate: an index (default the first)
    signal: str | None = "auto"             # flight: interference signal
    field_model: str = "auto"
    signal_range: SignalRange | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.job not in JOBS:
            raise InputError(f"unknown job {self.job!r}; use one of: {', '.join(JOBS)}")
        inst = str(self.instance).strip().lower()
        if inst != "all" and not inst.isdigit():
            raise InputError(f"--instance must be a number or 'all', not {self.instance!r}")
        check_given_dip(self.dip_deg)   # once for the batch, not once per log
        given = [_OPTION.get(name, f"--{name.replace('_', '-')}") for name, default in _CALIBRATE_ONLY.items()
                 if getattr(self, name) != default]
        if given and self.job != "calibrate":   # they would be ignored on every log
            raise InputError(f"{', '.join(given)}: calibrate options (--job calibrate); the flight job reads each "
                             "log's sensors as logged and takes the field from the field model at its position: "
                             "drop them, or give --job calibrate")
        if self.job == "calibrate":
            self._check_calibrate()
        if self.job == "calibrate" and inst == "all":
            object.__setattr__(self, "instance", "0")  # calibrate fits one magnetometer per run: the first

    def _check_calibrate(self) -> None:
        """The calibrate options that would fail on every log, said once before the cluster starts (the checks
        calibrate makes on its one file): otherwise each log is an error row of the same reason."""
        for option, spec in (("--axes", self.axes), ("--accel-axes", self.accel_axes)):
            if spec is not None:
                try:
                    parse_axes(spec)
                except InputError as err:
                    raise InputError(f"{option}: {err}") from None
        if self.columns is not None:
            column_names(self.columns)
        if self.accel_sign not in ACCEL_SIGNS:
            raise InputError(f"--accel-sign {self.accel_sign!r}: use one of {', '.join(ACCEL_SIGNS)}")
        if self.model == "full-accel" and not self.use_accel:
            raise InputError("--model full-accel needs the accelerometer, which --no-accel switches off: drop one")

    @property
    def fingerprint(self) -> str:
        """A short digest of every option that shapes a log's result (all fields but ``job``, a key of its own):
        the dataset's ``options`` column, so a re-run with other options (--dip-deg, --no-accel, ...) calibrates
        again instead of keeping the old result as done."""
        fields = {k: (v if v is None or isinstance(v, (bool, int, float, str)) else str(v))
                  for k, v in sorted(asdict(self).items()) if k not in ("job", "signal_range")}
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:12]



def list_logs(spec: str) -> dict[str, tuple[int | None, int | None]]:
    """The logs a batch covers, with their (size, mtime ns): every .bin/.ulg/.tlog/.csv below a folder
    (recursively), the files a glob matches (``**`` recurses), or one file; a local path or an fsspec URL.
    Sorted, so a batch's order and parts are reproducible."""
    found = find(str(spec), LOG_SUFFIXES)
    if not found:
        raise InputError(f"{spec}: no logs ({'/'.join(LOG_SUFFIXES)}) found")
    return found


def discover(spec: str | os.PathLike) -> list[str]:
    """The paths (or URLs) of the logs ``spec`` covers (see ``list_logs``)."""
    return list(list_logs(str(spec)))


def sha256_file(path: str) -> str:
    """The file's SHA-256 (hex), read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_HASH_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def file_stamp(path: str) -> tuple[int | None, int | None]:
    """(size in bytes, modification time in ns), or (None, None) when the file cannot be stat'ed."""
    return stamp(path)


def failure_row(path: str, sha256: str | None, job: str, message: str) -> dict[str, Any]:
    """The row of a log that never reached its task's own error handling (unreadable, or its worker died). It has
    no ``options`` fingerprint: no result was made with them, so the next run retries the log (``done_keys``)."""
    return {"source": str(path), "sha256": sha256, "job": job, "options": None, "status": TaskStatus.ERROR,
            "message": message,
            "vehicle": folder_of(str(path)), "vehicle_source": "folder",
            "run_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")}


def one_line(err: BaseException) -> str:
    """An exception as one line: the message for compasscal's own errors, ``Type: message`` for any other."""
    text = " ".join(str(err).split()) or "(no message)"
    return text if isinstance(err, CompassCalError) else f"{type(err).__name__}: {text}"


def _iso(t: Any) -> str | None:
    if t is None:
        return None
    try:
        return str(np.datetime_as_string(np.datetime64(t, "s"), unit="s")) + "Z"
    except (TypeError, ValueError):
        return None


def calibration_columns(cal: Calibration) -> dict[str, Any]:
    """The dataset's columns of one calibration (offsets, matrix, field, their sigmas, interference, quality)."""
    q = cal.quality
    row: dict[str, Any] = {"model": str(cal.model), "units": cal.units,
                           "field_strength": finite_or_none(cal.field_strength)}
    std = cal.offset_std
    for i, axis in enumerate("xyz"):
        row[f"offset_{axis}"] = finite_or_none(cal.offset[i])
        row[f"offset_std_{axis}"] = None if std is None else finite_or_none(std[i])
    for i in range(3):
        for j in range(3):
            row[f"m{i}{j}"] = finite_or_none(cal.matrix[i, j])
    inter = cal.interference or {}
    coef = inter.get("coefficients") or [None] * 3
    coef_std = [None] * 3 if q.interference_std is None else q.interference_std.tolist()
    row["interference_signal"] = inter.get("signal")
    for i, axis in enumerate("xyz"):
        row[f"interference_{axis}"] = finite_or_none(coef[i])
        row[f"interference_std_{axis}"] = finite_or_none(coef_std[i])
    # what --max-heading-error judges (calibrate, flight): the worst of level and 30 deg tilt, less the lag part no
    # calibration removes (``quality.judged_heading_error_deg``); the level figure alone understated a tilted one
    row["predicted_heading_error_deg"] = finite_or_none(judged_heading_error_deg(q.prediction))
    held = q.heldout_residual_mgauss
    if held is None and q.radial_rms is not None and cal.units not in ("counts",):
        # calibrate holds nothing back: its radial residual stands in (the column says which)
        try:
            held = convert_field(q.radial_rms, cal.units, "mgauss")
        except CompassCalError:
            held = None
    row["residual_mgauss"] = finite_or_none(held)
    row["residual_kind"] = "held-back" if q.heldout_residual_mgauss is not None else "radial (in-sample)"
    # a verdict the calibration states about itself beyond accepted (a flight that barely turned: offsets not
    # checked by rotation, ``flight.still.STILL_VERDICT``), as the calibration file records it
    verdict = q.extra.get("verdict")
    row["verdict"] = str(verdict) if verdict else None
    return row


def _calibrate_rows(path: str, opts: FleetOptions) -> list[dict[str, Any]]:
    # read and mapped as calibrate reads them (cli.common.load_input / to_body_axes)
    rec = read_recording(path, units=opts.units, instance=int(opts.instance), columns=opts.columns,
                         accel_units=opts.accel_units, gyro_units=opts.gyro_units)
    rec = to_body(rec, opts.axes, opts.accel_axes, opts.accel_sign)
    run = run_calibration(rec, model=opts.model, max_heading_error_deg=opts.max_heading_error_deg,
                          dip_deg=opts.dip_deg, use_accel=opts.use_accel, field_strength=opts.field_strength)
    # the mapping and provenance as calibrate records them, with the range of the signal an onboard motor
    # compensation acts on where the CLI handed the function that measures it (``FleetOptions.signal_range``)
    cal = with_input_record(run.calibration, rec, axes_used(opts.axes, opts.accel_axes), path, opts.signal_range)
    t = rec.t_s
    gps = rec.gps
    row = {"instance": int(opts.instance), "status": TaskStatus.OK, "message": "", "log_time": _iso(gps and gps.time),
           "duration_s": finite_or_none(t[-1] - t[0]) if t is not None and t.size else None,
           "lat_deg": finite_or_none(gps.lat_deg) if gps else None, "lon_deg": finite_or_none(gps.lon_deg) if gps else None,
           "compass_disagreement_deg": None, **calibration_columns(cal), "calibration_json": cal.to_json()}
    return [row]


def _flight_rows(path: str, opts: FleetOptions) -> list[dict[str, Any]]:
    inst = "all" if str(opts.instance).lower() == "all" else int(opts.instance)
    result = run_flight(path, instances=inst, signal=opts.signal, structure=opts.model, date=opts.date,
                        field_model=opts.field_model, units=opts.units,
                        max_heading_error_deg=opts.max_heading_error_deg)
    log = result.log
    log_time = _iso(log.utc_at_zero)
    lat = lon = None
    if log.position is not None and log.position.values.size:
        lat, lon = (finite_or_none(v) for v in np.nanmedian(log.position.values[:, :2], axis=0))
    # the worst angle between this compass's calibrated field and another's (median over the flight)
    worst: dict[int, float] = {}
    for pair in result.inter_compass:
        for k in pair["compasses"]:
            worst[k] = max(worst.get(k, 0.0), pair["median_deg"])
    rows = []
    for k, r in sorted(result.compasses.items()):
        rows.append({"instance": k, "status": TaskStatus.OK, "message": "; ".join(r.fit.notes)[:500],
                     "log_time": log_time,
                     "duration_s": finite_or_none(r.samples.t_s[-1] - r.samples.t_s[0]), "lat_deg": lat, "lon_deg": lon,
                     "compass_disagreement_deg": finite_or_none(worst.get(k)), **calibration_columns(r.calibration),
                     "calibration_json": r.calibration.to_json()})
    for k, why in sorted(result.refused.items()):
        rows.append({"instance": k, "status": TaskStatus.REFUSED, "message": " ".join(why.split()),
                     "log_time": log_time})
    return rows


def calibrate_log(path: str, sha256: str, opts: FleetOptions, *, source: str | None = None) -> list[dict[str, Any]]:
    """The rows of one log (one per compass instance; one "refused"/"error" row when the log fails as a whole).
    ``source`` is what the rows name (a URL) when ``path`` is its local copy."""
    start = time.perf_counter()
    source = source or str(path)
    base: dict[str, Any] = {"source": source, "sha256": sha256, "job": opts.job, "options": opts.fingerprint,
            "run_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="microseconds")}
    vehicle, vehicle_source = vehicle_of(path, folder=folder_of(source))
    size, mtime = stamp(source)
    base.update(vehicle=vehicle, vehicle_source=vehicle_source, size_bytes=size, mtime_ns=mtime)
    try:
        rows = (_calibrate_rows if opts.job == "calibrate" else _flight_rows)(path, opts)
    except FitRefused as err:
        rows = [{"status": TaskStatus.REFUSED, "message": one_line(err)}]
    except Exception as err:  # noqa: BLE001 - any failure of one log is that log's row, never the batch's end
        rows = [{"status": TaskStatus.ERROR, "message": one_line(err)}]
    elapsed = time.perf_counter() - start
    for row in rows:
        row.update(base, task_s=elapsed / len(rows))
        row.setdefault("instance", None if opts.instance == "all" else int(opts.instance))
        if source != str(path):  # messages and calibration files name the URL, not the temporary copy
            for key in ("message", "calibration_json"):
                if row.get(key):
                    row[key] = row[key].replace(str(path), source)
    return rows


def process_log(path: str, sha256: str | None, opts: FleetOptions,
                done: frozenset[tuple[str, str, str]] = frozenset()) -> tuple[str | None, list[dict[str, Any]]]:
    """One log on a worker, reading it once: copy a URL's log here, hash it (unless ``sha256`` is known from the
    dataset), and calibrate it unless (sha256, job, options fingerprint) is in ``done``. (sha256, rows); rows are [] for a log already
    in the dataset, one error row (sha256 None, so the next run retries it) for a log that cannot be read."""
    try:
        with local_file(path) as local:
            sha256 = sha256 or sha256_file(local)
            if (sha256, opts.job, opts.fingerprint) in done:
                return sha256, []
            return sha256, calibrate_log(local, sha256, opts, source=path)
    except (OSError, CompassCalError) as err:
        return None, [failure_row(path, None, opts.job, one_line(err))]
    finally:
        _keep_memory_flat()


#: a worker gives its freed memory back (malloc_trim) once it holds this much more than after its first task:
#: glibc keeps each task's high-water mark (+50 MiB over 240 flight fits, then level), and trimming after every
#: task would cost the next one ~10 % in page faults
MEMORY_SLACK_MIB = 32.0
_baseline_mib: list[float] = []


def _keep_memory_flat() -> None:
    if not _baseline_mib:
        rss = resident_mib()
        if rss is not None:
            _baseline_mib.append(rss)
        return
    release_memory(above_mib=_baseline_mib[0] + MEMORY_SLACK_MIB)
