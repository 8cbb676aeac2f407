"""``compasscal export`` and ``compasscal extract`` from the command line."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from compasscal.calibration import Calibration
from compasscal.errors import CompassCalError
from compasscal.io import read_csv
from exporthelpers_for_tests import S_UT, make_cal, rotation

LOGS = Path(__file__).parent.parent / "io" / "data"


def cli(argv):
    """Run extract/export the way compasscal.cli.main does (register, parse, func; errors -> exit code)."""
    from compasscal.cli import export, extract

    parser = argparse.ArgumentParser(prog="compasscal")
    sub = parser.add_subparsers(dest="command")
    export.register(sub)
    extract.register(sub)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except CompassCalError as err:
        print(f"compasscal {args.command}: error: {err}")
        return err.exit_code


@pytest.mark.parametrize("fmt", ["ardupilot", "px4", "c", "json"])
def test_export_formats(tmp_path, fmt):
    cal_path = tmp_path / "cal.json"
    make_cal().save(cal_path)
    out = tmp_path / f"out.{fmt}"
    assert cli(["export", str(cal_path), "--format", fmt, "-o", str(out)]) == 0
    text = out.read_text()
    if fmt == "json":
        back = Calibration.load(out)
        np.testing.assert_array_equal(back.matrix, S_UT)
        np.testing.assert_array_equal(back.offset, [12.0, -30.0, 5.0])
    elif fmt == "c":
        assert "static inline void compasscal_apply(const float raw[3], float out[3])" in text
    else:
        assert ("COMPASS_OFS_X" if fmt == "ardupilot" else "CAL_MAG0_XOFF") in text


def test_export_errors_are_one_line_and_leave_no_file(tmp_path, capsys):
    cal_path = tmp_path / "counts.json"
    make_cal(units="counts", strength=545.0).save(cal_path)
    out = tmp_path / "x.param"
    assert cli(["export", str(cal_path), "--format", "ardupilot", "-o", str(out)]) == 2
    msg = capsys.readouterr().out.strip()
    assert "\n" not in msg and "--counts-per-gauss" in msg
    assert not out.exists() and not list(tmp_path.glob(".x.param*"))
    assert cli(["export", str(cal_path), "--format", "ardupilot", "--counts-per-gauss", "1090", "-o",
                str(out)]) == 0
    assert cli(["export", str(tmp_path / "missing.json"), "--format", "px4", "-o", str(out)]) == 2


def test_export_rotation_warns_on_stderr(tmp_path):
    cal_path = tmp_path / "rot.json"
    make_cal(matrix=rotation([0, 0, 1], 2.0) @ S_UT, frame="accelerometer").save(cal_path)
    with pytest.warns(UserWarning, match="2.000 deg rotation"):
        assert cli(["export", str(cal_path), "--format", "px4", "-o", str(tmp_path / "r.params")]) == 0


def test_extract_ulog(tmp_path):
    out = tmp_path / "table.csv"
    with pytest.warns(UserWarning):
        assert cli(["extract", str(LOGS / "px4_sample.ulg"), "-o", str(out)]) == 0
    header = out.read_text().splitlines()[0]
    assert header == "t,mx,my,mz,ax,ay,az,gx,gy,gz"
    rec = read_csv(out, units="gauss")
    assert len(rec) > 5000 and rec.has_accel and rec.has_gyro
    meta = json.loads(Path(f"{out}.meta.json").read_text())
    assert meta["units"] == "gauss" and meta["metadata"]["onboard_calibration"]["autopilot"] == "px4"


def test_extract_dataflash_gps_in_sidecar(tmp_path):
    out = tmp_path / "ap.csv"
    assert cli(["extract", str(LOGS / "ardupilot_plane_test.BIN"), "--instance", "1", "-o", str(out)]) == 0
    meta = json.loads(Path(f"{out}.meta.json").read_text())
    assert meta["units"] == "mgauss" and meta["metadata"]["instance"] == 1
    assert meta["gps"]["lat_deg"] == pytest.approx(-35.3626277)
    assert meta["gps"]["time_utc"].startswith("2017-10-29T01:47:10")
    assert len(read_csv(out, units="mgauss")) == 8


def test_extract_bad_log_exit_code(tmp_path, capsys):
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35\x01" + b"\x00" * 40)
    out = tmp_path / "t.csv"
    assert cli(["extract", str(bad), "-o", str(out)]) == 2
    assert "bad.ulg" in capsys.readouterr().out and not out.exists()


def test_through_main_when_every_subcommand_exists(tmp_path):
    import compasscal.cli.main as main_mod
    from compasscal.cli.parser import build_parser

    assert build_parser() is not None
    cal_path = tmp_path / "cal.json"
    make_cal().save(cal_path)
    assert main_mod.main(["export", str(cal_path), "--format", "ardupilot", "-o", str(tmp_path / "a.param")]) == 0
