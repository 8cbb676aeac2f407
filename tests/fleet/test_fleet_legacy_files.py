"""Datasets written before the calibration files were named by job and options (rows with job and options columns,
one ``<sha256>-<instance>.json`` per log and compass, overwritten by every later ok row of it): the file is the
newest ok row's, and an older row is told its calibration is gone (and how to have it again), never handed the
newer row's file (review of misc: every row of such a dataset named a file that did not exist)."""

from __future__ import annotations

import pytest

pytest.importorskip("pyarrow")

from compasscal.core.errors import InputError  # noqa: E402
from compasscal.fleet import latest, read_rows, write_part  # noqa: E402
from compasscal.fleet.dataset import CALIBRATIONS, calibration_path, row_calibration_path  # noqa: E402

SHA = "ab" * 32
BASE = {"source": "logs/a.ulg", "sha256": SHA, "instance": 0}


def _legacy_dataset(out, rows, newest_text):
    """The old layout: the rows as parts, and one legacy file per log and compass holding what its newest ok row
    wrote (``newest_text``: the old scheme's last write won)."""
    for row in rows:
        write_part(out, [row])              # no calibration_json: no file under the new name
    path = out / CALIBRATIONS / f"{SHA}-0.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(newest_text)
    return path


def _by_run(out):
    return {r["run_at"]: r for r in read_rows(out)}


def test_the_legacy_file_is_the_newest_ok_rows_and_an_older_row_is_told_to_recompute(tmp_path):
    out = tmp_path / "fleet"
    older = {**BASE, "job": "flight", "options": "f00dbeef", "status": "ok", "run_at": "2026-01-01T00:00:00"}
    newer = {**BASE, "job": "flight", "options": "0ddba11", "status": "ok", "run_at": "2026-01-02T00:00:00"}
    # a later refused run wrote no file: the file is still the newer ok row's, and the refused row has none
    refused = {**BASE, "job": "flight", "options": "0ddba11", "status": "refused", "run_at": "2026-01-03T00:00:00"}
    legacy = _legacy_dataset(out, [older, newer, refused], '{"format": "newer"}')
    rows = _by_run(out)
    assert not calibration_path(out, SHA, 0, "flight", "0ddba11").exists()
    assert row_calibration_path(out, rows[newer["run_at"]]) == legacy
    with pytest.raises(InputError, match=r"overwritten by the row run at 2026-01-02T00:00:00.*--force"):
        row_calibration_path(out, rows[older["run_at"]])
    with pytest.raises(InputError, match="has no calibration"):
        row_calibration_path(out, rows[refused["run_at"]])
    # the rows given (one read for many rows) decide the same
    every = read_rows(out)
    assert row_calibration_path(out, rows[newer["run_at"]], every) == legacy


def test_another_job_on_the_same_log_overwrote_it_too(tmp_path):
    """``latest`` keeps a row per job: both are shown, and only the newer one's file is there."""
    out = tmp_path / "fleet"
    flight = {**BASE, "job": "flight", "options": "f00dbeef", "status": "ok", "run_at": "2026-01-01T00:00:00"}
    calibrate = {**BASE, "job": "calibrate", "options": "c0ffee", "status": "ok", "run_at": "2026-01-02T00:00:00"}
    legacy = _legacy_dataset(out, [flight, calibrate], '{"format": "calibrate"}')
    shown = {r["job"]: r for r in latest(read_rows(out))}
    assert row_calibration_path(out, shown["calibrate"]) == legacy
    with pytest.raises(InputError, match="flight row .* overwritten"):
        row_calibration_path(out, shown["flight"])


def test_a_row_written_since_has_its_own_file_and_the_legacy_one_stays_its_owners(tmp_path):
    """A new run into an old dataset writes under the new name; it takes nothing from, and gives nothing to, the
    rows before it."""
    out = tmp_path / "fleet"
    older = {**BASE, "job": "flight", "options": "f00dbeef", "status": "ok", "run_at": "2026-01-01T00:00:00"}
    newer = {**BASE, "job": "flight", "options": "0ddba11", "status": "ok", "run_at": "2026-01-02T00:00:00"}
    legacy = _legacy_dataset(out, [older, newer], '{"format": "newer"}')
    now = {**BASE, "job": "flight", "options": "f00dbeef", "status": "ok", "run_at": "2026-02-01T00:00:00"}
    write_part(out, [{**now, "calibration_json": '{"format": "now"}'}])
    rows = _by_run(out)
    assert row_calibration_path(out, rows[now["run_at"]]).read_text() == '{"format": "now"}'
    assert row_calibration_path(out, rows[newer["run_at"]]) == legacy
    # the older row's options are the new run's: its new-name file is the new run's (a --force re-run with the same
    # options supersedes the older row, as in a dataset written since), not the overwritten legacy one
    assert row_calibration_path(out, rows[older["run_at"]]).read_text() == '{"format": "now"}'


def test_rows_without_job_and_options_read_the_legacy_name_by_the_same_rule(tmp_path):
    out = tmp_path / "fleet"
    older = {**BASE, "job": "calibrate", "options": None, "status": "ok", "run_at": "2025-06-01T00:00:00"}
    newer = {**BASE, "job": "calibrate", "options": None, "status": "ok", "run_at": "2025-07-01T00:00:00"}
    legacy = _legacy_dataset(out, [older, newer], '{"format": "newer"}')
    rows = _by_run(out)
    assert row_calibration_path(out, rows[newer["run_at"]]) == legacy
    with pytest.raises(InputError, match="--force"):
        row_calibration_path(out, rows[older["run_at"]])
