"""A table ``compasscal extract`` wrote is read back with its sidecar (``compasscal.io.sidecar``): ``calibrate`` takes
the log's unit from it (was raw counts) and ``heading`` the log's GPS fix (was magnetic heading only).

Known values from the source log, dronekit's ArduCopter log 171: MAG in mGauss, GPS fix -35.3623714, 149.1658533 on
2015-11-21 (Canberra): the table's calibration and heading are those of the log itself.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _support.shared_data import shared_data

from compasscal.cli.main import main
from compasscal.data.calibration import Calibration
from compasscal.io import read_recording, write_table
from compasscal.io.sidecar import EXTRACT_COLUMNS, UNITS_FROM_SIDECAR

#: the log is calibrated by its own autopilot and barely turned on the bench: its fit is judged loosely here (the
#: test is of what is carried through, not of the fit)
LOOSE = ["--max-heading-error", "30", "--no-report"]


@pytest.fixture(scope="module")
def extracted(tmp_path_factory):
    """The log and its table, extracted with the sidecar beside it."""
    log = shared_data("logs/dronekit_la_log171.bin")
    table = tmp_path_factory.mktemp("extract") / "dk.csv"
    assert main(["extract", str(log), "-o", str(table)]) == 0
    assert (table.parent / "dk.csv.meta.json").is_file()
    return log, table


def test_the_table_reads_in_the_logs_unit_with_its_gps_fix(extracted):
    log, table = extracted
    rec = read_recording(table)
    assert rec.units == "mgauss" and rec.metadata["units_source"] == UNITS_FROM_SIDECAR
    assert (rec.gps.lat_deg, rec.gps.lon_deg) == (-35.3623714, 149.1658533)
    assert str(rec.gps.date) == "2015-11-21"
    original = read_recording(log)
    np.testing.assert_allclose(rec.mag, original.mag, rtol=1e-8)   # the table's 9 digits


def test_calibrate_on_the_table_is_in_the_logs_unit(extracted, tmp_path, capsys):
    log, table = extracted
    from_log, from_table = tmp_path / "log.json", tmp_path / "table.json"
    assert main(["calibrate", str(log), "-o", str(from_log), *LOOSE]) == 0
    capsys.readouterr()
    assert main(["calibrate", str(table), "-o", str(from_table), *LOOSE]) == 0
    assert "the log's unit mgauss and GPS fix -35.36237, 149.16585 from dk.csv.meta.json" in capsys.readouterr().err
    a, b = Calibration.load(from_log), Calibration.load(from_table)
    assert a.units == b.units == "mgauss"
    # the same readings to the table's 9 digits: the same fit to well inside the field's 2 % scatter
    assert b.field_strength == pytest.approx(a.field_strength, rel=1e-4)


def test_heading_on_the_table_takes_the_logs_site(extracted, tmp_path, capsys):
    log, table = extracted
    cal = tmp_path / "cal.json"
    assert main(["calibrate", str(log), "-o", str(cal), *LOOSE]) == 0
    docs = []
    for source in (log, table):
        capsys.readouterr()
        assert main(["heading", "--cal", str(cal), str(source), "--json"]) == 0
        docs.append(json.loads(capsys.readouterr().out))
    on_log, on_table = docs
    assert on_table["declination_deg"] is not None and on_table["model"] == on_log["model"]
    assert on_table["declination_deg"] == pytest.approx(on_log["declination_deg"], abs=1e-9)
    assert on_table["inclination_deg"] == pytest.approx(on_log["inclination_deg"], abs=1e-9)
    assert on_table["field_units"] == "mgauss" and on_table["expected_field"] == pytest.approx(
        on_log["expected_field"], rel=1e-9)


def _table(path, rows: int = 5):
    k = np.arange(rows, dtype=float)
    cols = {name: np.full(rows, np.nan) for name in EXTRACT_COLUMNS}
    cols.update(t=0.1 * k, mx=300 + k, my=-100 + k, mz=-800 + k)
    write_table(path, cols)
    return path


def _sidecar(table, **fields):
    data = {"samples": 5, "units": "mgauss", "columns": list(EXTRACT_COLUMNS),
            "gps": {"lat_deg": 47.4, "lon_deg": 8.5, "alt_km": 0.4, "time_utc": "2025-06-01T10:00:00"}, **fields}
    (table.parent / f"{table.name}.meta.json").write_text(json.dumps(data))


def test_an_option_or_a_stale_sidecar_wins_over_it(tmp_path):
    table = _table(tmp_path / "t.csv")
    _sidecar(table)
    assert read_recording(table).units == "mgauss"
    # --units is the user's word: kept, the disagreement said
    with pytest.warns(UserWarning, match="read in uT \\(--units\\); its sidecar t.csv.meta.json says"):
        assert read_recording(table, units="uT").units == "uT"
    # a sidecar of another number of rows is not this table's: neither its unit nor its fix is used
    _sidecar(table, samples=6)
    with pytest.warns(UserWarning, match="describes 6 samples, the table holds 5: not this table's"):
        rec = read_recording(table)
    assert rec.units == "counts" and rec.gps is None and rec.metadata["units_source"] == "default"
    # a log whose unit was counts gives none: the table stays as read (counts, 'no unit given' said downstream)
    _sidecar(table, units="counts")
    rec = read_recording(table)
    assert rec.metadata["units_source"] == "default" and rec.gps.lat_deg == 47.4
