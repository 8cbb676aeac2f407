"""compasscal simulate / calibrate / apply end to end: exit codes, one-line errors, atomic outputs."""

import json

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.io import read_csv


@pytest.fixture
def sim_csv(tmp_path):
    path = tmp_path / "sim.csv"
    assert main(["simulate", "--motion", "sphere", "-n", "1500", "--seed", "2", "-o", str(path)]) == 0
    return path


def test_simulate_writes_data_and_truth(sim_csv):
    truth = json.loads(sim_csv.with_name("sim.truth.json").read_text())
    assert truth["format"] == "compasscal-truth/1" and len(truth["offset"]) == 3
    rec = read_csv(sim_csv)
    assert len(rec) == 1500 and rec.units == "uT" and rec.has_accel and rec.has_gyro


def test_calibrate_then_apply(sim_csv, tmp_path, capsys):
    cal_path = tmp_path / "cal.json"
    assert main(["calibrate", str(sim_csv), "-o", str(cal_path)]) == 0
    out = capsys.readouterr().out
    assert "predicted heading error" in out and "field-strength scatter" in out
    cal = Calibration.load(cal_path)
    truth = json.loads(sim_csv.with_name("sim.truth.json").read_text())
    assert np.all(np.abs(cal.offset - truth["offset"]) < 0.2)
    applied = tmp_path / "out.csv"
    assert main(["apply", str(cal_path), str(sim_csv), "-o", str(applied)]) == 0
    rec = read_csv(applied, units="uT")
    radius = np.linalg.norm(rec.mag, axis=1)
    assert abs(np.mean(radius) - cal.field_strength) < 0.05 * cal.field_strength


def test_paper_scenario_minmax(tmp_path, capsys):
    path = tmp_path / "paper.csv"
    assert main(["simulate", "--scenario", "paper", "-o", str(path)]) == 0
    assert main(["calibrate", str(path), "--model", "minmax", "-o", str(tmp_path / "c.json")]) == 0
    cal = Calibration.load(tmp_path / "c.json")
    assert cal.units == "counts" and cal.model == "minmax"


def test_apply_keeps_nan_rows(tmp_path):
    cal = Calibration(offset=[1, 2, 3], matrix=np.eye(3), field_strength=50, units="uT", model="sphere",
                      quality={})
    cal.save(tmp_path / "c.json")
    (tmp_path / "r.csv").write_text("mx,my,mz\n51,2,3\n,5,6\n1,52,3\n")
    assert main(["apply", str(tmp_path / "c.json"), str(tmp_path / "r.csv"), "-o", str(tmp_path / "o.csv")]) == 0
    lines = (tmp_path / "o.csv").read_text().splitlines()
    assert lines == ["mx,my,mz", "50,0,0", ",,", "0,50,0"]


def test_apply_refuses_readings_in_other_units(tmp_path, capsys):
    cal = Calibration(offset=[0, 0, 0], matrix=np.eye(3), field_strength=50, units="uT", model="sphere", quality={})
    cal.save(tmp_path / "c.json")
    (tmp_path / "r.csv").write_text("mx,my,mz\n5000,0,0\n0,5000,0\n")  # nT read as uT
    out = tmp_path / "o.csv"
    assert main(["apply", str(tmp_path / "c.json"), str(tmp_path / "r.csv"), "--units", "uT", "-o", str(out)]) == 2
    assert "100 times the expected" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("content, code, message", [
    ("mx,my,mz\n1,2,x\n", 2, "is not a number"),
    ("", 2, "empty"),
    ("a,b,c\n1,2,3\n", 2, "no magnetometer columns"),
    # readable, but too few samples for any model: a refusal (exit 3), not an input error
    ("mx,my,mz\n1,2,3\n2,3,4\n", 3, "usable samples"),
])
def test_bad_input_is_one_line_and_exit_2_and_no_output(tmp_path, capsys, content, code, message):
    src = tmp_path / "bad.csv"
    src.write_text(content)
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(src), "-o", str(out)]) == code
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob(".*tmp"))


def test_refusal_exit_3_and_no_output(tmp_path, capsys):
    src = tmp_path / "turn.csv"
    assert main(["simulate", "--motion", "turn", "-o", str(src)]) == 0
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(src), "-o", str(out)]) == 3
    assert "yaw-only" in capsys.readouterr().err
    assert not out.exists()


def test_calibrate_needs_an_input(capsys):
    assert main(["calibrate"]) == 2
    assert "--example" in capsys.readouterr().err


@pytest.mark.parametrize("target", ["missing-dir/cal.json", "."])
def test_unwritable_output_is_one_line_exit_2(sim_csv, tmp_path, capsys, target):
    assert main(["calibrate", str(sim_csv), "-o", str(tmp_path / target)]) == 2
    err = capsys.readouterr().err.strip()
    assert "error:" in err and "\n" not in err and "Traceback" not in err
    assert not list(tmp_path.rglob("*.tmp"))


def test_apply_converts_a_recording_whose_unit_is_known(tmp_path):
    cal = Calibration(offset=[0, 0, 0], matrix=np.eye(3), field_strength=0.5, units="gauss", model="sphere",
                      quality={})
    cal.save(tmp_path / "c.json")
    (tmp_path / "r.csv").write_text("mx_uT,my_uT,mz_uT\n50,0,0\n")
    assert main(["apply", str(tmp_path / "c.json"), str(tmp_path / "r.csv"), "-o", str(tmp_path / "o.csv")]) == 0
    assert (tmp_path / "o.csv").read_text().splitlines()[1] == "0.5,0,0"


def test_apply_refuses_an_axis_mapping_other_than_the_calibrations(sim_csv, tmp_path, capsys):
    cal_path = tmp_path / "cal.json"
    assert main(["calibrate", str(sim_csv), "--axes", "flu", "-o", str(cal_path)]) == 0
    assert Calibration.load(cal_path).metadata["input_axes"] == {"mag": "flu", "accel": "flu"}
    capsys.readouterr()
    # read without the mapping, the offset lands on the wrong axes in every sample: refused in one line (M1)
    assert main(["apply", str(cal_path), str(sim_csv), "-o", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert "pass --axes flu --accel-axes flu" in err and "\n" not in err
    assert not (tmp_path / "o.csv").exists()
    assert main(["apply", str(cal_path), str(sim_csv), "--axes", "flu", "-o", str(tmp_path / "o.csv")]) == 0
    assert "--axes" not in capsys.readouterr().err
