"""A stated unit that contradicts the readings (badinput3): --accel-units g on m/s^2 and the reverse, --units far
larger than the readings' own. One line naming the unit that fits, exit 2, nothing written; the right unit still
writes what it did."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.core.units import STANDARD_GRAVITY_MPS2
from _support.cli_errors import one_line
from _support.pipeline_helpers import simulated_calibration

HEADER = "t,mx_uT,my_uT,mz_uT,ax,ay,az,gx,gy,gz,yaw_deg"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A simulated recording (accelerometer in m/s^2, field in uT), its calibration, and the same recording with the
    accelerometer in g."""
    folder = tmp_path_factory.mktemp("units")
    rec, cal = simulated_calibration(folder, seed=11)
    data = np.loadtxt(rec, delimiter=",", skiprows=1)
    assert open(rec).readline().strip() == HEADER
    data[:, 4:7] /= STANDARD_GRAVITY_MPS2
    in_g = folder / "rec_g.csv"
    np.savetxt(in_g, data, delimiter=",", header=HEADER, comments="", fmt="%.10g")
    data[:, 4:7] *= 1000.0
    in_mg = folder / "rec_mg.csv"
    np.savetxt(in_mg, data, delimiter=",", header=HEADER, comments="", fmt="%.10g")
    return rec, cal, in_g, in_mg


@pytest.mark.parametrize("which,stated,fits", [("mps2", "g", "--accel-units mps2"), ("g", "mps2", "--accel-units g"),
                                               ("mg", "g", "neither g nor m/s^2")])
@pytest.mark.parametrize("command", ["calibrate", "apply", "heading", "extract"])
def test_wrong_accel_unit_is_refused_naming_the_one_that_fits(files, which, stated, fits, command, capsys, tmp_path):
    rec, cal, in_g, in_mg = files
    path = str({"mps2": rec, "g": in_g, "mg": in_mg}[which])
    out = tmp_path / "out"
    argv = {"calibrate": ["calibrate", path], "apply": ["apply", str(cal), path],
            "heading": ["heading", path, "--cal", str(cal)], "extract": ["extract", path]}[command]
    capsys.readouterr()
    assert main(argv + ["--accel-units", stated, "-o", str(out)]) == 2
    one_line(capsys, f"--accel-units {stated}", "median magnitude", fits)
    assert not out.exists()


@pytest.mark.parametrize("which,stated", [("mps2", "mps2"), ("g", "g"), ("mps2", "auto"), ("g", "auto")])
def test_the_right_accel_unit_writes_m_per_s2(files, which, stated, tmp_path, capsys):
    rec, cal, in_g, _ = files
    out = tmp_path / "applied.csv"
    assert main(["apply", str(cal), str(rec if which == "mps2" else in_g), "--accel-units", stated,
                 "-o", str(out)]) == 0
    written = np.loadtxt(out, delimiter=",", skiprows=1)
    a = np.linalg.norm(written[:, 4:7], axis=1)
    # the simulated accelerometer reads gravity plus 0.02 m/s^2 noise per axis (simulation.sensor)
    assert abs(np.median(a) - STANDARD_GRAVITY_MPS2) < 0.05


@pytest.mark.parametrize("command", ["apply", "heading"])
def test_a_field_unit_that_makes_every_reading_near_zero_is_refused(files, command, capsys, tmp_path):
    """uT readings stated as nT are 1000x smaller: they calibrate to -W o, and a simulated hard iron is as large as
    the field, so the magnitude check alone passed them (exit 0, a constant heading written). Refused naming the
    unit they are in (data.unit_factor: a sphere 1000x too small), before the near-zero check, which names none."""
    rec, cal, _, _ = files
    out = tmp_path / "out.csv"
    argv = {"apply": ["apply", str(cal), str(rec)], "heading": ["heading", str(rec), "--cal", str(cal)]}[command]
    capsys.readouterr()
    assert main(argv + ["--units", "nT", "-o", str(out)]) == 2
    one_line(capsys, "not in nT", "pass --units uT")
    assert not out.exists()
    assert main(argv + ["--units", "uT", "-o", str(out)]) == 0
    assert out.exists()


def test_near_zero_check_is_no_ratio_check(files):
    """The near-zero refusal is of readings whose calibrated magnitude the ratio check accepts (the case it adds)."""
    from compasscal.data.calibration import MAGNITUDE_RATIO_RANGE, Calibration
    from compasscal.core.errors import InputError

    cal = Calibration.load(files[1])
    ratio = np.linalg.norm(cal.apply(np.zeros((1, 3)))) / cal.field_strength
    assert MAGNITUDE_RATIO_RANGE[0] <= ratio <= MAGNITUDE_RATIO_RANGE[1]
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="near zero"):
        cal.check_magnitude(cal.apply(rng.normal(scale=0.05, size=(200, 3))))
