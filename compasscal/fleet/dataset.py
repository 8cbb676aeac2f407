"""The fleet's results: a Parquet dataset under ``<out>/results/`` (one file per batch part) and the calibration
JSON of every ok row under ``<out>/calibrations/<sha256>-<instance>-<job>-<options>.json`` (``calibration_path``).

Parts are written to a hidden temporary name and renamed into place, so a reader (or a crashed batch) never sees a
half-written part: Parquet readers skip names starting with "." or "_". Every part has the same schema
(``schema()``); a re-run with ``--force`` appends new rows, and ``latest`` keeps the newest row per log, job and
compass instance.
"""

from __future__ import annotations

import os
import re
import uuid
from pathlib import Path
from typing import Any, Iterable

from ..core.atomic import write_text_atomic
from ..core.errors import InputError

RESULTS = "results"
CALIBRATIONS = "calibrations"

_STR = ("source", "sha256", "vehicle", "vehicle_source", "log_time", "run_at", "job", "options", "status", "message", "model",
        "units", "interference_signal", "residual_kind", "verdict")
_FLOAT = ("duration_s", "task_s", "lat_deg", "lon_deg", "field_strength",
          *(f"offset_{a}" for a in "xyz"), *(f"offset_std_{a}" for a in "xyz"),
          *(f"m{i}{j}" for i in range(3) for j in range(3)),
          *(f"interference_{a}" for a in "xyz"), *(f"interference_std_{a}" for a in "xyz"),
          "predicted_heading_error_deg", "residual_mgauss", "compass_disagreement_deg")
_INT = ("instance", "size_bytes", "mtime_ns")
#: columns every row has (a part whose rows lack them was not written here)
_KEYS = ("source", "job")
#: every column, in this order
COLUMNS = _STR[:3] + ("vehicle_source", "instance") + tuple(c for c in _STR[3:] if c != "vehicle_source") + _FLOAT \
    + ("size_bytes", "mtime_ns")


def schema():
    """The pyarrow schema of every part: ``COLUMNS`` as strings, float64 and int64."""
    import pyarrow as pa

    types = {**{c: pa.string() for c in _STR}, **{c: pa.float64() for c in _FLOAT}, **{c: pa.int64() for c in _INT}}
    return pa.schema([(c, types[c]) for c in COLUMNS])


def calibration_path(out: str | os.PathLike, sha256: str, instance: Any, job: str | None = None,
                     options: str | None = None) -> Path:
    """Where an ok row's calibration file is written: ``<out>/calibrations/<sha256>-<instance>-<job>-<options>.json``,
    one per log, compass, job and options fingerprint, so a re-run with other options (or the other job) writes a
    file of its own and the earlier row's stays as it was. A ``--force`` re-run with the same options replaces its
    file: the new row supersedes the older one (``latest``), and the older row names the new file. Without ``job``
    and ``options``: the name datasets written before they were part of it used, ``<sha256>-<instance>.json``
    (``row_calibration_path`` reads those)."""
    stem = f"{sha256}-{'x' if instance is None else int(instance)}"
    if job is not None and options is not None:
        stem += f"-{_safe(job)}-{_safe(options)}"
    return Path(out) / CALIBRATIONS / f"{stem}.json"


def _own_path(out: str | os.PathLike, row: dict[str, Any]) -> Path:
    """The file a row is written to (``calibration_path`` of its sha256, instance, job and options)."""
    return calibration_path(out, row["sha256"], row.get("instance"), row.get("job"), row.get("options"))


#: what tells two rows of one log and compass apart (``run_at`` is per task, to the microsecond)
_ROW_ID = ("run_at", "job", "options", "status")
#: the columns ``row_calibration_path`` reads to find which row a legacy file belongs to
_LEGACY_COLUMNS = ("sha256", "instance", *_ROW_ID)


def row_calibration_path(out: str | os.PathLike, row: dict[str, Any],
                         rows: list[dict[str, Any]] | None = None) -> Path:
    """The calibration file of a dataset row: ``calibration_path`` of its sha256, instance, job and options.

    A dataset written before job and options were part of the name has one ``<sha256>-<instance>.json`` per log and
    compass, overwritten by every later ok row of it: where a row's file under the new name is missing, that file
    is the row's only if it is the newest (``run_at``) ok row of its log and compass without one (``rows``: the
    dataset's every row, ``read_rows``, not ``latest``'s; read from ``out`` when not given). An older row's calibration is gone: InputError naming the row
    and ``--force`` to recompute it, rather than the newer row's file. A row with no file under either name gets
    the new name (a row that is not ok has none)."""
    own = _own_path(out, row)
    if row.get("job") is not None and row.get("options") is not None and own.exists():
        return own
    legacy = calibration_path(out, row["sha256"], row.get("instance"))
    if not legacy.exists():
        return own
    rows = read_rows(out, _LEGACY_COLUMNS) if rows is None else rows
    # the rows that wrote the legacy file, each overwriting the one before: ok, of this log and compass, and with
    # no file under the new name (written before it)
    writers = [r for r in rows if r["sha256"] == row["sha256"] and r.get("instance") == row.get("instance")
               and r.get("status") == "ok" and (r.get("job") is None or r.get("options") is None
                                                or not _own_path(out, r).exists())]
    newest = max(writers, key=lambda r: r.get("run_at") or "", default=None)
    if newest is not None and all(newest.get(k) == row.get(k) for k in _ROW_ID):
        return legacy
    what = (f"the {row.get('job') or 'fleet'} row of log {row['sha256'][:12]}... compass "
            f"{'x' if row.get('instance') is None else row.get('instance')} run at {row.get('run_at') or '?'}")
    if row.get("status") != "ok":
        raise InputError(f"{what} has no calibration (status {row.get('status')}: only ok rows have one)")
    later = f" by the row run at {newest.get('run_at')}" if newest is not None else ""
    raise InputError(f"{what}: its calibration file {legacy.name} was overwritten{later} (datasets written before "
                     "files were named by job and options kept one per log and compass); recompute it: "
                     "`compasscal fleet <the log> --out <this dataset> --force` calibrates it again as a new row "
                     "with a file of its own")


def _safe(part: str) -> str:
    """A job name or fingerprint as a file-name part (they are [a-z0-9-]; anything else would be a new folder)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", str(part))


def write_part(out: str | os.PathLike, rows: list[dict[str, Any]]) -> Path | None:
    """Append ``rows`` as one new part of the dataset (and their calibration files); None when there are none."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return None
    out = Path(out)
    (out / RESULTS).mkdir(parents=True, exist_ok=True)
    for row in rows:
        text = row.get("calibration_json")
        if text:
            path = _own_path(out, row)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(path, text)
    table = pa.Table.from_pylist([{c: r.get(c) for c in COLUMNS} for r in rows], schema=schema())
    name = f"part-{uuid.uuid4().hex}.parquet"
    tmp = out / RESULTS / f".{name}.tmp"
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, out / RESULTS / name)  # the calibration files exist before the rows that name them
    finally:
        tmp.unlink(missing_ok=True)
    return out / RESULTS / name


def read_rows(out: str | os.PathLike, columns: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """Every row of the dataset (all parts), [] when there is none yet. A part that is not Parquet of the
    dataset's schema (truncated by a full disk, copied in by hand) is InputError naming it: skipping it would drop
    its vehicles from the page without a word, and a batch would calibrate its logs again."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(out) / RESULTS
    parts = sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []
    if not parts:
        return []
    wanted = list(columns) if columns else None
    read = None if wanted is None else wanted + [c for c in _KEYS if c not in wanted]
    try:
        table = pq.read_table([str(p) for p in parts], columns=read, schema=schema())
    except (pa.ArrowException, ValueError):
        table = None  # one part (at least) is bad: find it, to name it
    if table is not None and not any(table.column(c).null_count for c in _KEYS):
        return (table if wanted is None else table.select(wanted)).to_pylist()
    for part in parts:
        try:
            names = pq.read_schema(str(part)).names
            missing = [c for c in _KEYS if c not in names]
            if missing:
                raise ValueError(f"no column {missing[0]!r}: not written by compasscal fleet")
            if any(pq.read_table(str(part), columns=list(_KEYS)).column(c).null_count for c in _KEYS):
                raise ValueError("rows without a source or job: not written by compasscal fleet")
        except (pa.ArrowException, ValueError) as err:
            reason = _first_sentence(str(err)) or type(err).__name__
            raise InputError(f"{part}: not a readable part of the fleet dataset ({reason}); move it out of "
                             f"{folder} (its logs are calibrated again by the next batch) and run again") from None
    raise InputError(f"{folder}: the parts cannot be read together (their schemas differ); move the parts not "
                     "written by this version of compasscal out of the folder and run again")


def _first_sentence(text: str) -> str:
    """pyarrow's message without the path it repeats: "Parquet magic bytes not found in footer"."""
    text = re.sub(r"^Could not open Parquet input source '[^']*':\s*", "", " ".join(text.split()))
    return text.split(". ")[0][:160]


def part_rows(parts: Iterable[str | os.PathLike], columns: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """The rows of the given parts only (e.g. those a batch has just written)."""
    import pyarrow.parquet as pq

    parts = [str(p) for p in parts]
    if not parts:
        return []
    return pq.read_table(parts, columns=list(columns) if columns else None, schema=schema()).to_pylist()


def done_keys(out: str | os.PathLike) -> set[tuple[str, str, str]]:
    """(sha256, job, options fingerprint) of every log the dataset has a result for (what a resumed batch skips):
    a row made with other options is no result of these (``FleetOptions.fingerprint``), and neither is a row
    without a fingerprint (a task that never finished: its worker died; or a part written before the column)."""
    return {(r["sha256"], r["job"], r["options"]) for r in read_rows(out, ("sha256", "job", "options"))
            if r["sha256"] and r["options"]}


def known_hashes(out: str | os.PathLike) -> dict[tuple[str, int | None, int | None], str]:
    """(source, size, mtime) -> sha256 of every log the dataset has read: a file unchanged since then is not read
    again to be hashed (a new day's batch hashes the new logs only)."""
    return {(r["source"], r["size_bytes"], r["mtime_ns"]): r["sha256"]
            for r in read_rows(out, ("source", "size_bytes", "mtime_ns", "sha256"))
            if r["sha256"] and r["size_bytes"] is not None}


def latest(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The newest row per (sha256, job, instance): what a re-run with --force superseded is dropped, and so is the
    error row of a file that could not be read once a later run has read it."""
    best: dict[tuple, dict[str, Any]] = {}
    for r in rows:
        key = (r["sha256"] or r["source"], r["job"], r["instance"])  # an unreadable log has no sha256
        if key not in best or (r["run_at"] or "") >= (best[key]["run_at"] or ""):
            best[key] = r
    # an unreadable log's row is superseded once a later run could read (and hash) the file
    read_at: dict[str, str] = {}
    for r in best.values():
        if r["sha256"]:
            read_at[r["source"]] = max(read_at.get(r["source"], ""), r["run_at"] or "")
    return [r for r in best.values() if r["sha256"] or read_at.get(r["source"], "") < (r["run_at"] or "")]
