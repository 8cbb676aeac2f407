"""Conventions users trip on (issue 12 item 5): --model full is magnetometer-only, --axes takes a signed spec as
its own word, --accel-sign gravity negates the accelerometer only, and the dip-sign check names it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from compasscal.data.axes import as_specific_force
from compasscal.data.calibration import Calibration
from compasscal.heading.conventions import check_conventions
from compasscal.cli.common import join_signed_axes
from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.io import read_csv, write_table
from compasscal.simulation import simulate


@pytest.fixture
def sim_csv(tmp_path):
    path = tmp_path / "sim.csv"
    assert main(["simulate", "--motion", "sphere", "-n", "1500", "--seed", "3", "-o", str(path)]) == 0
    return path


def test_model_full_is_the_magnetometer_only_fit_even_with_an_accelerometer(sim_csv, tmp_path):
    out = tmp_path / "full.json"
    assert main(["calibrate", str(sim_csv), "--model", "full", "-o", str(out)]) == 0
    cal = Calibration.load(out)
    assert cal.model == "full" and cal.frame == "sensor" and cal.quality["model_requested"] == "full"
    joint = tmp_path / "joint.json"
    assert main(["calibrate", str(sim_csv), "--model", "full-accel", "-o", str(joint)]) == 0
    assert Calibration.load(joint).frame == "accelerometer"


def test_model_help_says_what_full_means(capsys):
    with pytest.raises(SystemExit):
        main(["calibrate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "full: always the magnetometer-only symmetric fit" in text and "full-accel: the joint fit" in text


@pytest.mark.parametrize("form", [["--axes", "-y,x,z"], ["--axes=-y,x,z"]])
def test_signed_axes_spec_as_its_own_word_or_joined(sim_csv, tmp_path, form):
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(sim_csv), *form, "--accel-axes", "frd", "-o", str(out)]) == 0
    assert Calibration.load(out).metadata["input_axes"] == {"mag": "-y,x,z", "accel": "frd"}


def test_join_signed_axes_only_joins_axis_specs():
    assert join_signed_axes(["calibrate", "a.csv", "--axes", "-x,-y,z", "--accel-axes", "-y,x,z"]) == [
        "calibrate", "a.csv", "--axes=-x,-y,z", "--accel-axes=-y,x,z"]
    # an option after --axes stays an option (argparse then reports the missing value)
    assert join_signed_axes(["--axes", "-o", "x"]) == ["--axes", "-o", "x"]
    assert join_signed_axes(["--axes", "flu"]) == ["--axes", "flu"]


def test_accel_sign_gravity_negates_the_accelerometer_only(sim_csv, tmp_path):
    rec = read_csv(sim_csv)
    flipped = tmp_path / "gravity.csv"
    cols = {"mx": rec.mag[:, 0], "my": rec.mag[:, 1], "mz": rec.mag[:, 2], "ax": -rec.accel_mps2[:, 0],
            "ay": -rec.accel_mps2[:, 1], "az": -rec.accel_mps2[:, 2], "gx": rec.gyro_rad_s[:, 0],
            "gy": rec.gyro_rad_s[:, 1], "gz": rec.gyro_rad_s[:, 2], "t": rec.t_s}
    write_table(flipped, cols)
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["calibrate", str(sim_csv), "--units", "uT", "--accel-units", "mps2", "-o", str(a)]) == 0
    assert main(["calibrate", str(flipped), "--units", "uT", "--accel-units", "mps2", "--accel-sign", "gravity",
                 "-o", str(b)]) == 0
    ca, cb = Calibration.load(a), Calibration.load(b)
    assert ca.model == cb.model and np.allclose(ca.matrix, cb.matrix, atol=1e-6)
    back = as_specific_force(read_csv(flipped, units="uT", accel_units="mps2"), "gravity")
    assert np.allclose(back.accel_mps2, rec.accel_mps2) and np.allclose(back.gyro_rad_s, rec.gyro_rad_s)
    with pytest.raises(InputError, match="specific-force"):
        as_specific_force(rec, "up")


def test_dip_sign_mismatch_names_accel_sign():
    sim = simulate(1500, motion="tilt", noise_std=0.0, accel_noise_mps2=0.0, gyro_noise_rad_s=0.0,
                   offset=np.zeros(3), distortion=np.eye(3), dip_deg=65.0, seed=8)
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="truth",
                      frame="accelerometer")
    gravity = dataclasses.replace(sim.recording, accel_mps2=-sim.recording.accel_mps2)
    with pytest.raises(InputError, match="opposite sign.*--accel-sign"):   # the site known: refused (H1)
        check_conventions(gravity, cal, expected_inclination_deg=65.0)
    assert any("--accel-sign gravity" in w for w in check_conventions(gravity))
