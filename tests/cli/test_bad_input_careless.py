"""A careless user's mistakes on real files that passed silently or with an unreadable message (badinput, round of
2026-12-24): --columns naming the accelerometer (gyro) as the magnetometer (accelerometer), a calibration whose
offset no magnetometer can read, and an unknown --model worded with the enum's repr. One line, exit 2, nothing
written; the legitimate neighbours still work."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.cli.main import main
from compasscal.core.errors import CalibrationFileError
from compasscal.data.calibration import Calibration
from _support.cli_errors import one_line
from _support.pipeline_helpers import simulated_calibration
from _support.shared_data import shared_data


#: the simulated recording's magnetometer columns (its header: t,mx_uT,my_uT,mz_uT,ax,ay,az,gx,gy,gz,yaw_deg)
MAG = "mx_uT,my_uT,mz_uT"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return simulated_calibration(tmp_path_factory.mktemp("careless"), seed=5)


def _argv(command, rec, cal, out, columns):
    return {"calibrate": ["calibrate", str(rec)], "apply": ["apply", str(cal), str(rec)],
            "heading": ["heading", str(rec), "--cal", str(cal)], "extract": ["extract", str(rec)]}[command] + \
        ["--columns", columns, "-o", str(out)]


@pytest.mark.parametrize("columns,words", [
    ("ax,ay,az", ["accelerometer's columns (ax,ay,az) as the magnetometer's", f"--columns {MAG}"]),
    (f"ax,ay,az,{MAG}", ["accelerometer's columns (ax,ay,az) as the magnetometer's", f"--columns {MAG},ax,ay,az"]),
    ("gx,gy,gz", ["gyro's columns (gx,gy,gz) as the magnetometer's", f"--columns {MAG}"]),
    (f"{MAG},gx,gy,gz", ["gyro's columns (gx,gy,gz) as the accelerometer's", f"--columns {MAG},ax,ay,az"]),
])
@pytest.mark.parametrize("command", ["calibrate", "apply", "heading", "extract"])
def test_columns_of_another_sensor_are_refused(files, command, columns, words, capsys, tmp_path):
    """The simulated recording's accelerometer (gyro) named as the magnetometer (accelerometer) was read as that
    sensor, exit 0 (the real case, magcal_fixture_ab of the tuning set, is the next test)."""
    rec, cal = files
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(_argv(command, rec, cal, out, columns)) == 2
    one_line(capsys, *words)
    assert not out.exists()


def test_the_real_case_accelerometer_as_magnetometer(capsys, tmp_path):
    rec = shared_data("real/magcal_fixture_ab.csv")
    out = tmp_path / "cal.json"
    capsys.readouterr()
    assert main(["calibrate", str(rec), "--columns", "ax,ay,az", "-o", str(out)]) == 2
    one_line(capsys, "accelerometer's columns", "--columns mx,my,mz")
    assert not out.exists()
    assert main(["calibrate", str(rec), "--columns", "mx,my,mz,ax,ay,az", "--units", "uT", "-o", str(out), "-q"]) == 0


def test_misnamed_magnetometer_columns_may_still_be_named(files, tmp_path):
    """A header whose only triple is named like an accelerometer's: --columns is how its magnetometer is read."""
    rec, cal = files
    data = np.genfromtxt(rec, delimiter=",", names=True)
    misnamed = tmp_path / "misnamed.csv"
    np.savetxt(misnamed, np.column_stack([data["t"], data["mx_uT"], data["my_uT"], data["mz_uT"]]),
               delimiter=",", header="t,ax,ay,az", comments="", fmt="%.10g")
    out = tmp_path / "applied.csv"
    assert main(["apply", str(cal), str(misnamed), "--columns", "ax,ay,az", "--units", "uT", "-o", str(out)]) == 0
    assert out.exists()


def test_a_second_magnetometer_named_fx_fy_fz_may_be_chosen(files, capsys, tmp_path):
    """A header t,mx,my,mz,fx,fy,fz with no accelerometer (fx,fy,fz a second, filtered magnetometer): --columns
    fx,fy,fz exited 2 "the accelerometer's columns", since some loggers call the specific force fx,fy,fz. That name
    is no evidence against the user's word; fx,fy,fz are read, and their calibration is the recording's own (its
    offset within 1 % of the field of the one fitted on mx,my,mz, which hold the same readings)."""
    rec, _ = files
    data = np.genfromtxt(rec, delimiter=",", names=True)
    mag = np.column_stack([data["mx_uT"], data["my_uT"], data["mz_uT"]])
    two = tmp_path / "twomag.csv"
    np.savetxt(two, np.column_stack([data["t"], mag, mag]), delimiter=",", header="t,mx,my,mz,fx,fy,fz",
               comments="", fmt="%.10g")
    cals = [tmp_path / "f.json", tmp_path / "m.json"]
    for columns, cal in zip(("fx,fy,fz", "mx,my,mz"), cals):
        assert main(["calibrate", str(two), "--columns", columns, "--units", "uT", "-o", str(cal), "-q"]) == 0
    f_cal, m_cal = (Calibration.load(c) for c in cals)
    assert np.allclose(f_cal.offset, m_cal.offset, atol=0.01 * m_cal.field_strength)


def _edited(cal_path, tmp_path, **changes):
    doc = json.loads(cal_path.read_text())
    doc.update(changes)
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(doc))
    return path, doc


@pytest.mark.parametrize("command", ["apply", "heading", "export"])
def test_an_offset_no_magnetometer_can_read_is_refused_at_load(files, command, capsys, tmp_path):
    """An offset of 1e300: apply blamed the recording ("no row has a magnetometer reading that is a number") and
    export wrote it to PX4 with a warning, exit 0."""
    rec, cal = files
    edited, doc = _edited(cal, tmp_path, offset=[1e300, 0.0, 0.0])
    out = tmp_path / "out"
    argv = {"apply": ["apply", str(edited), str(rec)], "heading": ["heading", str(rec), "--cal", str(edited)],
            "export": ["export", str(edited), "--format", "px4"]}[command]
    capsys.readouterr()
    assert main(argv + ["-o", str(out)]) == 2
    one_line(capsys, "offset 1e+300", "times the field", "recalibrate")
    assert not out.exists()


@pytest.mark.parametrize("fields", [2.0, 30.0, 999.0])
def test_large_real_offsets_still_load(files, fields, tmp_path):
    """In physical units: the BROAD tuning trials' hard iron is 1-2 fields, and a sensor near saturation of the
    widest range (+-16 gauss, datasheets) ~30: under the limit (1000 fields) they load; beyond it, refused."""
    _, cal = files
    loaded = Calibration.load(cal)
    radius = loaded.field_strength / np.linalg.det(loaded.matrix) ** (1 / 3)
    edited, _ = _edited(cal, tmp_path, offset=[fields * radius, 0.0, 0.0])
    assert Calibration.load(edited).offset[0] == pytest.approx(fields * radius)
    edited, _ = _edited(cal, tmp_path, offset=[1001.0 * radius, 0.0, 0.0])
    with pytest.raises(CalibrationFileError, match="times the field"):
        Calibration.load(edited)


def _offset_binary_adc(path, mid_scale, radius):
    """An offset-binary ADC's raw counts (zero field at mid-scale) with a small field: a random sphere, 3 % scale
    error, 0.3 % noise, and an accelerometer (reviewer3's gen.py)."""
    rng = np.random.default_rng(1)
    n = 2000
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    rot = Rotation.from_quat(q)
    north = np.array([np.cos(np.radians(60)), 0.0, np.sin(np.radians(60))])
    mag = mid_scale + radius * rot.inv().apply(north) * [1.0, 1.05, 0.97] + rng.normal(0, radius * 0.003, (n, 3))
    acc = rot.inv().apply([0.0, 0.0, -9.81]) + rng.normal(0, 0.02, (n, 3))
    np.savetxt(path, np.column_stack([np.arange(n) * 0.02, mag, acc]), delimiter=",", header="t,mx,my,mz,ax,ay,az",
               comments="", fmt="%.6f")


@pytest.mark.parametrize("mid_scale,radius", [(2.0 ** 23, 3000.0), (2.0 ** 15, 25.0)])
def test_a_calibration_of_offset_binary_counts_is_applied(mid_scale, radius, capsys, tmp_path):
    """24- and 16-bit offset-binary ADCs: calibrate wrote an offset of 2800 (1300) fields, exit 0, which apply then
    refused as "damaged or hand-edited: recalibrate", a loop. In counts the bound is the 32-bit code, not fields:
    apply reads the file calibrate wrote, and the offset found is the mid-scale (within 1 % of the radius)."""
    rec, cal, out = tmp_path / "adc.csv", tmp_path / "cal.json", tmp_path / "applied.csv"
    _offset_binary_adc(rec, mid_scale, radius)
    assert main(["calibrate", str(rec), "--units", "counts", "-o", str(cal), "-q"]) == 0
    assert np.allclose(Calibration.load(cal).offset, mid_scale, atol=0.01 * radius)
    assert main(["apply", str(cal), str(rec), "-o", str(out)]) == 0
    assert out.exists()


def test_a_counts_offset_beyond_any_adc_code_is_refused(files, tmp_path):
    _, cal = files
    edited, _ = _edited(cal, tmp_path, units="counts", offset=[2.0 ** 32 * 1.01, 0.0, 0.0])
    with pytest.raises(CalibrationFileError, match="beyond any ADC code of up to 32 bits"):
        Calibration.load(edited)
    edited, _ = _edited(cal, tmp_path, units="counts", offset=[2.0 ** 31, 0.0, 0.0])
    assert Calibration.load(edited).offset[0] == 2.0 ** 31


@pytest.mark.parametrize("command", ["calibrate", "live"])
def test_an_unknown_model_is_named_in_plain_words(files, command, capsys):
    rec, _ = files
    argv = ["calibrate", str(rec)] if command == "calibrate" else ["live", "--source", "stdin", "--no-browser"]
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv + ["--model", "magic"])
    assert stop.value.code == 2
    line = one_line(capsys, "invalid choice: 'magic'", "'full-accel'")
    assert "<Model" not in line


def test_a_matrix_whose_determinant_overflows_is_named_not_a_traceback(files, capsys, tmp_path):
    """The offset check computes the sphere's radius from det(W): an overflowing det (1e308 entries) is left to the
    determinant's own message, no warning, no ZeroDivisionError."""
    rec, cal = files
    edited, _ = _edited(cal, tmp_path, matrix=[[1e308, 0, 0], [0, 1e308, 0], [0, 0, 1e308]])
    capsys.readouterr()
    assert main(["apply", str(edited), str(rec), "-o", str(tmp_path / "out.csv")]) == 2
    one_line(capsys, "determinant overflows")
