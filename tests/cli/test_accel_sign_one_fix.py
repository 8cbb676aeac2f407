"""The two accelerometer-sign checks name one fix: a table extracted with a wrong ``--accel-sign gravity`` (BROAD
trial 24 logs specific force), calibrated as it stands and read at its site, mirrors the dip; the dip check said
"pass --accel-sign gravity", which the calibration's recorded sign refused with "pass --accel-sign specific-force",
which the dip check refused again: a loop whose way out ("recalibrate") was only in brackets. Both now say to
change the sign here and recalibrate with it, and doing so is accepted."""

from __future__ import annotations

import warnings

import pytest
from _support.shared_data import shared_data

from compasscal.cli.main import main

SITE = ["--lat", "52.51", "--lon", "13.32", "--date", "2021-06-01"]   # Berlin, IGRF inclination +68 deg


@pytest.fixture(scope="module")
def mirrored(tmp_path_factory):
    """The table extracted with --accel-sign gravity (wrongly) and its calibration as the table stands."""
    b24 = shared_data("real/broad/broad_24_disturbed_tapping_A.csv")
    out = tmp_path_factory.mktemp("sign")
    table, cal = out / "t.csv", out / "t.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["extract", str(b24), "--axes", "flu", "--units", "uT", "--accel-sign", "gravity", "-q",
                     "-o", str(table)]) == 0
        assert main(["calibrate", str(table), "-q", "-o", str(cal)]) == 0
    return table, cal, out


def _error(argv, capsys) -> str:
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(argv) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if ": error: " in line]
    assert len(errors) == 1, errors
    return errors[0]


def test_both_sign_checks_name_the_same_fix_and_it_is_accepted(mirrored, capsys):
    table, cal, out = mirrored
    heading = ["heading", "--cal", str(cal), str(table), *SITE, "-o", str(out / "h.csv")]
    by_dip = _error(heading, capsys)
    assert "opposite sign of the site's model inclination" in by_dip
    assert "pass --accel-sign gravity here and recalibrate with it" in by_dip
    # the sign alone, changed here, is refused by the calibration's recorded sign: its message names the same fix
    by_record = _error(heading + ["--accel-sign", "gravity"], capsys)
    assert "pass --accel-sign specific-force" in by_record
    assert "where these readings need --accel-sign gravity" in by_record and "recalibrate with it" in by_record
    # the fix both name: recalibrate with --accel-sign gravity and pass it here
    fixed = out / "fixed.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["calibrate", str(table), "--accel-sign", "gravity", "-q", "-o", str(fixed)]) == 0
        assert main(["heading", "--cal", str(fixed), str(table), "--accel-sign", "gravity", *SITE, "-q",
                     "-o", str(out / "h.csv")]) == 0
