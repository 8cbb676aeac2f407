"""A calibration file is validated once, at load: every bad value is a CalibrationFileError naming its key."""

import json

import numpy as np
import pytest

from compasscal.data.calibration import Calibration
from compasscal.cli.main import main
from compasscal.core.errors import CalibrationFileError, FitRefused
from _support.pipeline_helpers import simulated_calibration


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    rec, cal = simulated_calibration(tmp_path_factory.mktemp("calfile"), seed=5)
    return rec, cal, cal.read_text()


def with_text(tmp_path, text, name="bad.json"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def replace_value(text: str, key_json: str, value_json: str) -> str:
    """Swap the value of one key in the file's text (so integers of any length reach the parser as written)."""
    data = json.loads(text)
    data[key_json] = "__X__"
    return json.dumps(data).replace('"__X__"', value_json)


@pytest.mark.parametrize("key,value,named", [
    ("field_strength", "9" * 5000, "field_strength"),            # past Python's int-string limit
    ("field_strength", "9" * 400, "field_strength"),             # an int no float can hold
    ("offset", "[" + "7" * 400 + ", 0, 0]", "offset[0]"),
    ("matrix", "[[1,0,0],[0,1,0],[0,0," + "1" * 5000 + "]]", "matrix[2][2]"),
    ("covariance", "[[" + "3" * 400 + "]]", "covariance[0][0]"),
    ("quality", '{"predicted_heading_error_deg": {"level": ' + "1" * 400 + "}}",
     "quality.predicted_heading_error_deg.level"),
    ("quality", '{"dip_deg": ' + "8" * 400 + "}", "quality.dip_deg"),
    ("quality", '{"dip_deg": 120}', "quality.dip_deg"),
    ("quality", '{"field_coverage_pct": -3}', "quality.field_coverage_pct"),
    ("quality", '{"predicted_heading_error_deg": [0.1, 0.2]}', "quality.predicted_heading_error_deg"),
    ("quality", '{"missing_attitudes": "nose down"}', "quality.missing_attitudes"),
    ("quality", '{"x": ' + "[" * 2000 + "]" * 2000 + "}", "nested too deeply"),
    ("offset", "[NaN, 0, 0]", "offset[0]"),
    ("dip_deg", "Infinity", "dip_deg"),
    ("input_axes", '"frd"', "input_axes"),
    ("input_axes", '["frd", "frd"]', "input_axes"),
    ("input_axes", '{"mag": "frd"}', "input_axes"),
    ("input_axes", '{"mag": 1, "accel": "frd"}', "input_axes.mag"),
    ("model", '["full"]', "model"),
    ("source", "12", "source"),
])
def test_bad_value_refused_naming_the_key(good, tmp_path, key, value, named):
    path = with_text(tmp_path, replace_value(good[2], key, value))
    with pytest.raises(CalibrationFileError, match=named.replace("[", r"\[").replace("]", r"\]")):
        Calibration.load(path)


def test_whole_document_nested_too_deeply(tmp_path):
    path = with_text(tmp_path, "[" * 100000 + "]" * 100000)
    with pytest.raises(CalibrationFileError, match="nested too deeply|not a compasscal"):
        Calibration.load(path)


def test_utf8_bom_accepted(good, tmp_path):
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + good[2].encode())
    assert np.allclose(Calibration.load(path).offset, Calibration.load(good[1]).offset)


def test_long_but_valid_integer_figures_still_load(good, tmp_path):
    path = with_text(tmp_path, replace_value(good[2], "n_samples", "600"))
    assert Calibration.load(path).metadata["n_samples"] == 600


@pytest.mark.parametrize("argv", [["apply", "{cal}", "{rec}", "-o", "{out}"],
                                  ["heading", "{rec}", "--cal", "{cal}", "-o", "{out}"],
                                  ["export", "{cal}", "--format", "ardupilot", "-o", "{out}"],
                                  ["export", "{cal}", "--format", "c", "-o", "{out}"]])
@pytest.mark.parametrize("key,value", [("quality", '{"predicted_heading_error_deg": {"level": ' + "1" * 400 + "}}"),
                                       ("dip_deg", "9" * 5000), ("input_axes", '"frd"')])
def test_commands_refuse_in_one_line(good, tmp_path, capsys, argv, key, value):
    cal = with_text(tmp_path, replace_value(good[2], key, value))
    out = tmp_path / "out"
    fill = {"cal": str(cal), "rec": str(good[0]), "out": str(out)}
    capsys.readouterr()
    assert main([a.format(**fill) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and not out.exists()


@pytest.mark.parametrize("units,offset", [("counts", 1.01 * 2.0 ** 32), ("uT", 1001.0 * 50.0)])
def test_a_writer_refuses_the_offset_load_refuses(tmp_path, units, offset):
    """calibrate (flight, vehicle, live) write through to_json, which runs load's offset rule first: a fit whose
    offset is beyond any 32-bit ADC code (counts) or 1000 fields (physical units) is refused, not written as a file
    apply would call damaged; just inside the bound the file is written and loads again."""
    def cal(size):
        return Calibration(offset=[size, 0.0, 0.0], matrix=np.eye(3), field_strength=50.0, units=units,
                           model="full", quality={})
    with pytest.raises(FitRefused, match="no calibration written"):
        cal(offset).to_json()
    inside = tmp_path / "inside.json"
    inside.write_text(cal(offset / 1.02).to_json(), encoding="utf-8")
    assert Calibration.load(inside).offset[0] == pytest.approx(offset / 1.02)
