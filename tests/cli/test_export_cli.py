"""``compasscal export`` and ``compasscal extract`` from the command line."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.core.errors import CompassCalError
from compasscal.io import read_csv
from _support.export_helpers import S_UT, make_cal, rotation
from _support.shared_data import shared_data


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


def test_export_rotation_loss_is_a_refusal(tmp_path, capsys):
    cal_path = tmp_path / "rot.json"
    make_cal(matrix=rotation([0, 0, 1], 3.0) @ S_UT, frame="accelerometer").save(cal_path)
    out = tmp_path / "r.params"
    # 3 deg about the vertical costs 3 deg of heading: over the default 2.5 deg (calibrate's limit)
    assert cli(["export", str(cal_path), "--format", "px4", "-o", str(out)]) == 3
    err = capsys.readouterr().out  # this helper prints errors on stdout; main prints them on stderr
    assert "costs up to 3.000 deg of heading" in err and "CAL_MAG0_ROT = 100" in err and not out.exists()
    with pytest.warns(UserWarning, match="3.000 deg unexpressed"):
        assert cli(["export", str(cal_path), "--format", "px4", "--allow-rotation-loss", "-o", str(out)]) == 0
    assert cli(["export", str(cal_path), "--format", "px4", "--max-heading-error", "3.5", "-o", str(out)]) == 0
    assert cli(["export", str(cal_path), "--format", "px4", "--rotation", "custom", "-o", str(out)]) == 0
    assert "CAL_MAG0_YAW\t3\t9" in out.read_text()


def test_extract_ulog(tmp_path):
    out = tmp_path / "table.csv"
    with pytest.warns(UserWarning):
        assert cli(["extract", str(shared_data("logs/px4_sample.ulg")), "-o", str(out)]) == 0
    header = out.read_text().splitlines()[0]
    assert header == "t,mx,my,mz,ax,ay,az,gx,gy,gz"
    rec = read_csv(out, units="gauss")
    assert len(rec) > 5000 and rec.has_accel and rec.has_gyro
    meta = json.loads(Path(f"{out}.meta.json").read_text())
    assert meta["units"] == "gauss" and meta["metadata"]["onboard_calibration"]["autopilot"] == "px4"


def test_extract_dataflash_gps_in_sidecar(tmp_path):
    out = tmp_path / "ap.csv"
    assert cli(["extract", str(shared_data("logs/ardupilot_plane_test.BIN")), "--instance", "1", "-o", str(out)]) == 0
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


def test_export_json_and_stdout(tmp_path, capsys):
    from compasscal.geometry.orientations import orientation_matrix

    cal_path = tmp_path / "r.json"
    make_cal(matrix=orientation_matrix(0, 0, 90) @ S_UT, frame="accelerometer").save(cal_path)
    out = tmp_path / "r.param"
    assert cli(["export", str(cal_path), "--format", "ardupilot", "--json", "-o", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)  # exactly one JSON document on stdout
    (compass,) = doc["compasses"]
    assert compass["parameters"]["COMPASS_ORIENT"] == 2 and compass["orientation"]["nearest"] == "2 ROTATION_YAW_90"
    assert compass["orientation"]["heading_cost_deg"] == 0.0 and doc["warnings"] == []
    assert cli(["export", str(cal_path), "--format", "px4", "-o", "-"]) == 0
    printed = capsys.readouterr().out
    assert "CAL_MAG0_ROT\t2\t6" in printed and not (tmp_path / "-").exists()
    assert cli(["export", str(cal_path), "--format", "px4", "--json", "-o", "-"]) == 2


def test_calibrate_json_is_the_calibration_and_records_provenance(tmp_path, capsys):
    from compasscal.cli.main import main
    path = tmp_path / "sim.csv"
    assert main(["simulate", "--motion", "sphere", "-n", "1500", "--seed", "2", "-o", str(path)]) == 0
    capsys.readouterr()
    assert main(["calibrate", str(path), "--units", "uT", "--json"]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)  # the only thing on stdout
    cal = Calibration.from_dict(data)
    assert "model " in captured.err and cal.frame == "accelerometer"
    assert data["provenance"]["source_format"] == "csv" and data["provenance"]["axes"] == {"mag": "frd",
                                                                                           "accel": "frd"}
    assert main(["calibrate", str(path), "--units", "uT", "-o", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "compasscal/1"


def test_flu_input_is_mapped_to_frd_by_default(monkeypatch, capsys):
    import compasscal.io as io
    from compasscal.cli.common import add_input_options, load_input
    from compasscal.data.recording import Recording

    mag = np.array([[10.0, 20.0, 30.0]] * 3)
    fake = Recording(mag=mag, units="uT", metadata={"format": "rosbag", "axes": "flu"})
    monkeypatch.setattr(io, "read_recording", lambda *a, **k: fake)
    parser = argparse.ArgumentParser()
    add_input_options(parser)
    args = parser.parse_args([])
    rec = load_input(args, "bag")
    np.testing.assert_allclose(rec.mag[0], [10.0, -20.0, -30.0])  # FLU -> FRD
    assert args.mag_axes == "flu" and "mapped to FRD" in capsys.readouterr().err
    args = parser.parse_args(["--axes", "frd"])  # --axes overrides
    np.testing.assert_allclose(load_input(args, "bag").mag[0], [10.0, 20.0, 30.0])


def test_heading_json_is_one_document(tmp_path, capsys):
    from compasscal.cli.main import main
    from compasscal.simulation import simulate

    sim = simulate(600, motion="tilt", field_strength=48.0, dip_deg=63.0, declination_deg=2.5, seed=8)
    cal_path, rec_path = tmp_path / "cal.json", tmp_path / "rec.csv"
    sim.truth.calibration().save(cal_path)
    assert main(["simulate", "--motion", "tilt", "-n", "600", "--seed", "8", "-o", str(rec_path)]) == 0
    capsys.readouterr()
    assert main(["heading", str(rec_path), "--cal", str(cal_path), "--units", "uT", "--lat", "47.4", "--lon",
                 "8.5", "--date", "2026-06-15", "--json", "-o", str(tmp_path / "h.csv")]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["samples"] == 600 and doc["model"] == "wmm2025" and doc["output"] == str(tmp_path / "h.csv")
    assert isinstance(doc["declination_deg"], float) and 0.0 <= doc["disturbed_fraction"] <= 1.0
    assert "wrote" in captured.err


def test_quiet_and_verbose(tmp_path, capsys):
    from compasscal.cli.main import main

    cal_path = tmp_path / "rot.json"
    make_cal(matrix=rotation([0, 0, 1], 0.5) @ S_UT, frame="accelerometer").save(cal_path)
    out = tmp_path / "r.params"
    assert main(["export", str(cal_path), "--format", "px4", "-q", "-o", str(out)]) == 0
    assert capsys.readouterr().err == "" and out.exists()   # the 0.5 deg rotation loss is not shown
    assert main(["export", str(tmp_path / "none.json"), "--format", "px4", "-q", "-o", str(out)]) == 2
    assert "no such calibration file" in capsys.readouterr().err  # a failure still is
    rec = tmp_path / "sim.csv"
    assert main(["simulate", "-n", "400", "-o", str(rec)]) == 0
    assert main(["calibrate", str(rec), "--units", "uT", "-v", "-o", str(tmp_path / "c.json")]) == 0
    assert "fitting: 100%" in capsys.readouterr().err   # progress although stderr is not a terminal
    with pytest.raises(SystemExit):
        main(["export", str(cal_path), "--format", "px4", "-q", "-v", "-o", str(out)])
