"""Calibration files validated as data (compasscal.data.calibration_file, issue 22): one line naming the key, exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compasscal.data.calibration import Calibration, Model
from compasscal.data.calibration_file import KNOWN_MODELS, MAX_SENSOR_ROTATION_DEG, rotation_part_deg
from compasscal.cli.main import main
from compasscal.core.errors import CalibrationFileError


def make_cal(**changes) -> dict:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(12, 12))
    cal = Calibration(offset=[1.0, -2.0, 3.0], matrix=[[1.02, 0.01, 0.0], [0.01, 0.98, 0.02], [0.0, 0.02, 1.0]],
                      field_strength=50.0, units="uT", model="full", quality={}, covariance=a @ a.T * 1e-4)
    data = cal.to_dict()
    data.update(changes)
    return data


def write(tmp_path, data_or_text, name="cal.json"):
    path = tmp_path / name
    path.write_text(data_or_text if isinstance(data_or_text, str) else json.dumps(data_or_text), encoding="utf-8")
    return path


def test_a_good_file_loads(tmp_path):
    cal = Calibration.load(write(tmp_path, make_cal()))
    assert cal.model == "full" and cal.covariance.shape == (12, 12)


@pytest.mark.parametrize("key,value,named", [
    ("offset", ["1", "2", "3"], "offset[0] = '1' is a string"),
    ("offset", [1.0, True, 3.0], "offset[1] = True is a boolean"),
    ("matrix", [[1, 0, 0], [0, 1, 0], [0, 0, "1"]], "matrix[2][2] = '1' is a string"),
    ("field_strength", "50", "field_strength = '50' is a string"),
    ("field_strength", False, "field_strength = False is a boolean"),
    ("model", "zz", "model 'zz' is not one compasscal writes"),
    ("matrix", [[0.9, -0.2, 0.0], [0.2, 0.9, 0.0], [0.0, 0.0, 1.0]], "turns the readings by 13 deg"),
])
def test_values_refused_by_key(tmp_path, key, value, named):
    with pytest.raises(CalibrationFileError, match=named.replace("[", r"\[").replace("]", r"\]")):
        Calibration.load(write(tmp_path, make_cal(**{key: value})))


def test_negative_and_asymmetric_covariance(tmp_path):
    cov = np.array(make_cal()["covariance"])
    negative = cov.copy()
    negative[4, 4] = -1e-3
    with pytest.raises(CalibrationFileError, match=r"covariance\[4\]\[4\] = -0.001 is a negative variance"):
        Calibration.load(write(tmp_path, make_cal(covariance=negative.tolist())))
    indefinite = cov.copy()
    indefinite[0, 1] = indefinite[1, 0] = 10 * np.sqrt(cov[0, 0] * cov[1, 1])  # |correlation| 10 > 1
    with pytest.raises(CalibrationFileError, match="not positive semi-definite"):
        Calibration.load(write(tmp_path, make_cal(covariance=indefinite.tolist())))
    asymmetric = cov.copy()
    asymmetric[0, 1] += 0.5 * abs(cov).max()
    with pytest.raises(CalibrationFileError, match="not symmetric"):
        Calibration.load(write(tmp_path, make_cal(covariance=asymmetric.tolist())))


def test_duplicate_keys_refused(tmp_path):
    text = json.dumps(make_cal())
    doubled = text[:-1] + ', "offset": [9, 9, 9]}'
    with pytest.raises(CalibrationFileError, match="the key 'offset' appears twice"):
        Calibration.load(write(tmp_path, doubled))
    nested = text.replace('"quality": {}', '"quality": {"dip_deg": 60, "dip_deg": 61}')
    with pytest.raises(CalibrationFileError, match="the key 'dip_deg' appears twice"):
        Calibration.load(write(tmp_path, nested))


def test_accelerometer_frame_may_rotate_and_a_rounded_symmetric_w_passes(tmp_path):
    c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
    rotated = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    Calibration.load(write(tmp_path, make_cal(matrix=rotated, frame="accelerometer", model="full-accel")))
    rounded = np.round(np.array(make_cal()["matrix"]) + [[0, 1e-4, 0], [0, 0, 0], [0, 0, 0]], 4)  # hand-edited
    assert rotation_part_deg(rounded) < MAX_SENSOR_ROTATION_DEG
    Calibration.load(write(tmp_path, make_cal(matrix=rounded.tolist())))


def test_known_models_are_what_the_writers_write():
    from compasscal.estimators import MODEL_NAMES
    from compasscal.flight.linear import STRUCTURES
    from compasscal.vehicle import METHODS

    # auto's "keep the input as it is" (pipeline.run) is written too: every verb must read the file calibrate wrote
    written = (set(MODEL_NAMES) | {Model.IDENTITY} | {f"flight-{s}" for s in STRUCTURES}
               | {f"vehicle-{m}" for m in METHODS} | {"truth"})
    assert set(KNOWN_MODELS) == written


@pytest.mark.parametrize("command", ["export", "heading"])
def test_cli_one_line_exit_2(tmp_path, capsys, command):
    cal = write(tmp_path, make_cal(model="zz"))
    rec = tmp_path / "rec.csv"
    assert main(["simulate", "-n", "50", "-o", str(rec)]) == 0
    capsys.readouterr()
    argv = (["export", str(cal), "--format", "json", "-o", str(tmp_path / "out.json")] if command == "export"
            else ["heading", str(rec), "--cal", str(cal)])
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model 'zz'" in err[0], err
