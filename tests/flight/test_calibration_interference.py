"""The optional "interference" key of the calibration file: round trip, validation, backward compatibility."""

from __future__ import annotations

import json

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.core.errors import CalibrationFileError, InputError


def _base(**kw) -> Calibration:
    return Calibration(offset=np.array([1.0, 2.0, 3.0]), matrix=np.eye(3), field_strength=50.0, units="uT",
                       model="flight-offsets", **kw)


def test_round_trip_and_apply(tmp_path):
    term = {"signal": "current", "coefficients": [0.1, -0.2, 0.05], "units": "uT per A"}
    cal = _base(interference=term)
    path = tmp_path / "cal.json"
    cal.save(path)
    data = json.loads(path.read_text())
    assert data["interference"] == term
    loaded = Calibration.load(path)
    assert loaded.interference == term
    assert "interference" not in loaded.metadata
    raw = np.array([[10.0, 20.0, 30.0]])
    assert np.allclose(loaded.apply(raw, np.array([10.0])), raw - [1, 2, 3] - 10 * np.array(term["coefficients"]))
    with pytest.raises(InputError, match="current_a column"):
        loaded.apply(raw)


def test_files_without_the_key_load_as_before(tmp_path):
    path = tmp_path / "old.json"
    _base().save(path)
    data = json.loads(path.read_text())
    assert "interference" not in data
    cal = Calibration.load(path)
    assert cal.interference is None
    assert np.allclose(cal.apply(np.array([[1.0, 2.0, 3.0]])), 0.0)


@pytest.mark.parametrize("bad", [{"signal": "voltage", "coefficients": [0, 0, 0], "units": "uT per V"},
                                 {"signal": "current", "coefficients": [0, 0], "units": "uT per A"},
                                 {"signal": "current", "coefficients": [0, None, 0], "units": "uT per A"},
                                 {"signal": "throttle", "coefficients": [0, 0, 0]}, "current"])
def test_bad_interference_refused(tmp_path, bad):
    data = _base().to_dict()
    data["interference"] = bad
    with pytest.raises(CalibrationFileError, match="interference"):
        Calibration.from_dict(data)
