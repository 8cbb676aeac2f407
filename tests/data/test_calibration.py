import json

import numpy as np
import pytest

from compasscal.data.calibration import FORMAT, Calibration
from compasscal.core.errors import CalibrationFileError


def make_cal():
    return Calibration(offset=[1.0, -2.0, 3.0], matrix=[[1.1, 0.02, 0.0], [0.02, 0.95, 0.01], [0.0, 0.01, 1.0]],
                       field_strength=50.0, units="uT", model="full", quality={"field_scatter_pct": 0.5},
                       covariance=np.eye(12) * 1e-4)


def test_apply_is_W_times_raw_minus_offset_and_keeps_nan():
    cal = make_cal()
    raw = np.array([[10.0, 20.0, 30.0], [np.nan, 1.0, 2.0]])
    out = cal.apply(raw)
    np.testing.assert_allclose(out[0], cal.matrix @ (raw[0] - cal.offset), rtol=1e-15)
    assert np.all(np.isnan(out[1]))
    np.testing.assert_allclose(cal.invert(out[:1]), raw[:1], rtol=1e-12)


def test_roundtrip_keeps_stable_keys(tmp_path):
    cal = make_cal()
    path = tmp_path / "cal.json"
    cal.save(path)
    data = json.loads(path.read_text())
    for key in ("format", "offset", "matrix", "field_strength", "units", "model", "quality"):
        assert key in data
    assert data["format"] == FORMAT
    back = Calibration.load(path)
    np.testing.assert_array_equal(back.offset, cal.offset)
    np.testing.assert_array_equal(back.matrix, cal.matrix)
    np.testing.assert_array_equal(back.covariance, cal.covariance)
    assert back.quality.field_scatter_pct == 0.5
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(format="magcal/2"), "format"),
    (lambda d: d.pop("matrix"), "missing key"),
    (lambda d: d.update(offset=[1, 2]), "3 numbers"),
    (lambda d: d.update(matrix=[[-1, 0, 0], [0, 1, 0], [0, 0, 1]]), "determinant"),
    (lambda d: d.update(units="furlongs"), "units"),
    (lambda d: d.update(offset=["a", 1, 2]), "numbers"),
    (lambda d: d.update(field_strength=-1), "positive"),
    (lambda d: d.update(matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 1e-12]]), "near-singular"),
    (lambda d: d.update(covariance=[[1, 2], [3, 4]]), "12 rows"),
    (lambda d: d.update(quality="bad"), "quality"),
    (lambda d: d.update(warnings=5), "warnings"),
    (lambda d: d.update(frame="body"), "frame"),
    (lambda d: d.update(covariance=[[float("nan")] * 12] * 12), "finite"),
    (lambda d: d.update(field_strength=True), "must be a number"),
    (lambda d: d.update(field_strength="50"), "must be a number"),
    (lambda d: d.update(field_strength=1e6), "not an Earth field"),
    (lambda d: d.update(matrix=[[1e300, 0, 0], [0, 1e300, 0], [0, 0, 1e300]]), "overflows"),
    (lambda d: d.update(model=""), "model"),
])
def test_other_formats_and_broken_files_are_refused(tmp_path, mutate, message):
    data = make_cal().to_dict()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationFileError, match=message):
        Calibration.load(path)


def test_not_json_refused(tmp_path):
    path = tmp_path / "x.json"
    path.write_bytes(b"\x00\x01garbage")
    with pytest.raises(CalibrationFileError, match="not a JSON"):
        Calibration.load(path)
    with pytest.raises(CalibrationFileError, match="no such"):
        Calibration.load(tmp_path / "missing.json")
    with pytest.raises(CalibrationFileError, match="directory"):
        Calibration.load(tmp_path)


def test_created_is_stamped_once_so_the_file_and_stdout_agree(monkeypatch):
    # the CLI writes the file, then prints --json: two serialisations a second apart must be the same document
    import datetime as dt

    import compasscal.data.calibration as calibration

    times = iter([dt.datetime(2026, 5, 1, 12, 0, 0, tzinfo=dt.timezone.utc),
                  dt.datetime(2026, 5, 1, 12, 0, 1, tzinfo=dt.timezone.utc)])

    class Clock(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return next(times)

    monkeypatch.setattr(calibration._dt, "datetime", Clock)
    cal = calibration.Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT",
                                  model="sphere")
    assert cal.to_json() == cal.to_json()
    assert cal.to_dict()["created"] == "2026-05-01T12:00:00+00:00"
