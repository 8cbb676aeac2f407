"""``heading --tilt auto`` on a table with accelerometer columns does not take its quaternion columns as the tilt
(reviewer rev4: a table's qw..qz name no frame; a ROS-convention FLU->ENU quaternion read as FRD->NED flipped every
pitch, 37.9 deg RMS where the accelerometer gave 25.6): the accelerometer's tilt, as without the columns, and a
warning naming --tilt attitude."""

from __future__ import annotations

import csv

import pytest

from compasscal.cli.main import main


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_tables_quaternion_is_not_the_default_tilt_beside_an_accelerometer(tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    assert main(["simulate", "--scenario", "tilt", "--seed", "3", "-o", str(rec), "-q"]) == 0
    assert main(["calibrate", str(rec), "-o", str(tmp_path / "cal.json"), "-q"]) == 0
    rows = _rows(rec)
    assert "ax" in rows[0]
    with open(tmp_path / "q.csv", "w", newline="") as f:    # a level attitude: wrong for this tilted recording
        w = csv.DictWriter(f, fieldnames=[*rows[0], "qw", "qx", "qy", "qz"])
        w.writeheader()
        for r in rows:
            w.writerow({**r, "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0})
    capsys.readouterr()
    common = ["--cal", str(tmp_path / "cal.json"), "--lat", "45", "--lon", "10", "--date", "2026-01-01"]
    assert main(["heading", str(rec), *common, "-o", str(tmp_path / "h0.csv"), "-q"]) == 0
    with pytest.warns(UserWarning, match="frame is not recorded.*--tilt attitude"):
        assert main(["heading", str(tmp_path / "q.csv"), *common, "-o", str(tmp_path / "h1.csv")]) == 0
    h0, h1 = _rows(tmp_path / "h0.csv"), _rows(tmp_path / "h1.csv")
    assert [r["heading_mag_deg"] for r in h0] == [r["heading_mag_deg"] for r in h1]
    # asked for, the columns are the tilt (a level attitude on a tilted recording: other headings)
    assert main(["heading", str(tmp_path / "q.csv"), *common, "--tilt", "attitude", "-o", str(tmp_path / "h2.csv"),
                 "-q"]) == 0
    h2 = _rows(tmp_path / "h2.csv")
    assert [r["heading_mag_deg"] for r in h2] != [r["heading_mag_deg"] for r in h0]


def test_explicit_accel_tilt_is_not_judged_against_a_tables_quaternion(tmp_path):
    """--tilt accel on a table with qw..qz: the columns are no yardstick for its cost either (final reader finalB: an
    FLU->ENU quaternion flagged 100 % of samples and stated 143 deg): the same table and summary as without them."""
    rec = tmp_path / "rec.csv"
    assert main(["simulate", "--scenario", "tilt", "--seed", "3", "-o", str(rec), "-q"]) == 0
    assert main(["calibrate", str(rec), "-o", str(tmp_path / "cal.json"), "-q"]) == 0
    rows = _rows(rec)
    with open(tmp_path / "q.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*rows[0], "qw", "qx", "qy", "qz"])
        w.writeheader()
        for r in rows:
            w.writerow({**r, "qw": 0.0, "qx": 1.0, "qy": 0.0, "qz": 0.0})   # upside down: every sample "off"
    common = ["--cal", str(tmp_path / "cal.json"), "--lat", "45", "--lon", "10", "--date", "2026-01-01",
              "--tilt", "accel", "-q"]
    assert main(["heading", str(rec), *common, "-o", str(tmp_path / "h0.csv")]) == 0
    assert main(["heading", str(tmp_path / "q.csv"), *common, "-o", str(tmp_path / "h1.csv")]) == 0
    assert _rows(tmp_path / "h0.csv") == _rows(tmp_path / "h1.csv")
