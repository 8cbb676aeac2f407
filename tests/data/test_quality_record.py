"""The typed figures of a calibration: the file keeps its keys, old files load, unknown keys survive."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from compasscal.data.calibration import Calibration, CalibrationQuality, Frame, Model, PredictedHeadingError
from compasscal.core.errors import CalibrationFileError

DATA = Path(__file__).resolve().parent / "fixtures"
#: files written by compasscal before the figures were typed (an auto full-accel fit, a magnetometer-only full fit)
OLD_FILES = ("compasscal1_auto_v0.json", "compasscal1_full_v0.json")


def _key_paths(value, prefix=""):
    """Every key of a JSON document, nested ones as ``outer.inner`` (list items as ``outer[]``)."""
    if isinstance(value, dict):
        out = set()
        for k, v in value.items():
            out |= {prefix + k} | _key_paths(v, prefix + k + ".")
        return out
    if isinstance(value, list):
        return set().union(*(_key_paths(v, prefix[:-1] + "[].") for v in value)) if value else set()
    return set()


@pytest.mark.parametrize("name", OLD_FILES)
def test_a_file_of_the_previous_version_loads_and_writes_the_same_figures(name, tmp_path):
    old = json.loads((DATA / name).read_text())
    cal = Calibration.load(DATA / name)
    assert isinstance(cal.quality, CalibrationQuality) and cal.quality.extra == {}  # every key of it is known
    new = json.loads(cal.to_json())
    pred = new["quality"]["predicted_heading_error_deg"]
    assert "level" in pred and "tilt30" in pred
    # the same keys, nulls included (e.g. "mag_lag_s": null): the compasscal/1 format is as it was
    assert _key_paths(new["quality"]) == _key_paths(old["quality"])
    assert new["quality"] == old["quality"]
    assert _key_paths(new) == _key_paths(old)
    again = tmp_path / name
    cal.save(again)
    assert json.loads(again.read_text())["quality"] == old["quality"]
    for key in ("offset", "matrix", "field_strength", "units", "model", "frame", "covariance", "warnings"):
        assert new[key] == old[key]


def test_attributes_are_typed_values():
    cal = Calibration.load(DATA / OLD_FILES[0])
    q = cal.quality
    assert cal.model == Model.FULL_ACCEL == "full-accel" and cal.frame is Frame.ACCELEROMETER
    assert isinstance(q.n_samples, int) and isinstance(q.field_scatter_pct, float)
    assert isinstance(q.missing_field_directions, tuple)
    assert isinstance(q.predicted_heading_error_deg, PredictedHeadingError)
    assert q.prediction.level is not None and q.prediction.level <= q.prediction.worst
    # the file's keys still reach the same values
    assert q["field_scatter_pct"] == q.field_scatter_pct == q.get("field_scatter_pct")
    assert q["predicted_heading_error_deg"]["tilt30"] == q.prediction.tilt30


def test_unknown_keys_of_other_versions_are_kept(tmp_path):
    data = json.loads((DATA / OLD_FILES[1]).read_text())
    data["quality"]["figure_of_a_later_version"] = {"deg": 1.5}
    data["quality"]["predicted_heading_error_deg"]["from_a_new_part"] = 0.25
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(data))
    cal = Calibration.load(path)
    assert cal.quality.extra == {"figure_of_a_later_version": {"deg": 1.5}}
    assert cal.quality.prediction.extra == {"from_a_new_part": 0.25}
    assert "figure_of_a_later_version" in cal.quality and cal.quality["figure_of_a_later_version"]["deg"] == 1.5
    again = json.loads(cal.to_json())["quality"]
    assert again["figure_of_a_later_version"] == {"deg": 1.5}
    assert again["predicted_heading_error_deg"]["from_a_new_part"] == 0.25


@pytest.mark.parametrize("key, value, words", [
    ("n_samples", "many", "whole number"), ("n_samples", 12.5, "whole number"),
    ("missing_attitudes", "level", "list"), ("model_requested", 3, "text"),
    ("symmetric_part_positive_definite", 1, "true or false"), ("field_scatter_pct", True, "number"),
])
def test_a_figure_of_the_wrong_kind_is_refused_by_name(tmp_path, key, value, words):
    data = json.loads((DATA / OLD_FILES[1]).read_text())
    data["quality"][key] = value
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(data))
    with pytest.raises(CalibrationFileError, match=rf"quality\.{key}.*{words}"):
        Calibration.load(path)


def test_a_dict_built_in_code_becomes_the_record_and_a_stated_none_is_written_as_null():
    q = CalibrationQuality.from_dict({"field_scatter_pct": np.float64(0.5), "n_samples": np.int64(10),
                                      "offset_std": np.array([0.1, 0.2, 0.3]), "mag_lag_s": None,
                                      "predicted_heading_error_deg": {"level": None, "tilt30": 1.0}})
    assert type(q.field_scatter_pct) is float and type(q.n_samples) is int
    np.testing.assert_array_equal(q.offset_std, [0.1, 0.2, 0.3])
    out = q.to_dict()
    # the producer stated mag_lag_s (as None): the file says null, as it did before the figures were typed;
    # a figure nobody stated (e.g. dip_deg) is not written
    assert "mag_lag_s" in out and out["mag_lag_s"] is None and "dip_deg" not in out
    assert out["predicted_heading_error_deg"] == {"level": None, "tilt30": 1.0}
    assert CalibrationQuality().to_dict() == {} and "mag_lag_s" not in q  # `in`: the figure has a value
    assert out["offset_std"] == [0.1, 0.2, 0.3]
    assert CalibrationQuality.from_dict(out) == q
    assert q.replace(field_scatter_pct=1.0).field_scatter_pct == 1.0 and q.field_scatter_pct == 0.5


def test_non_finite_figures_are_written_as_null():
    q = CalibrationQuality(noise_std=math.inf, condition_number=float("nan"))
    assert q.to_dict() == {"noise_std": None, "condition_number": None}


def test_frames_and_models_are_their_strings_in_json():
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="sphere",
                      frame="sensor")
    assert cal.model is Model.SPHERE and cal.frame is Frame.SENSOR and cal.frame == "sensor"
    doc = json.loads(cal.to_json())
    assert doc["model"] == "sphere" and doc["frame"] == "sensor"
    vehicle = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT",
                          model="vehicle-paper")
    assert vehicle.model == "vehicle-paper" and not isinstance(vehicle.model, Model)


@pytest.mark.parametrize("name, seed, model", [("compasscal1_auto_v0.json", 3, "auto"),
                                               ("compasscal1_full_v0.json", 4, "full")])
def test_a_calibration_made_now_writes_every_figure_the_previous_version_wrote(name, seed, model):
    """The fixtures' own inputs (their ``source``) calibrated again: every quality key they have is written now,
    the ones that are null included. (The prediction's parts are compared by their own tests: the assumed term
    moved under ``assumed`` when the prediction was split, issue 20.)"""
    from compasscal.pipeline import run_calibration
    from compasscal.simulation import simulate

    old = json.loads((DATA / name).read_text())
    assert old["source"] == f"simulate(motion=sphere, seed={seed})"
    rec = simulate(n=old["quality"]["n_input_samples"], motion="sphere", seed=seed).recording
    new = json.loads(run_calibration(rec, model=model).calibration.to_json())
    assert new["model"] == old["model"]
    assert set(old["quality"]) - set(new["quality"]) == set()
    assert set(old) - set(new) == set()


def test_the_guard_sees_a_key_read_from_package_code_and_not_one_from_here():
    from _support.quality_keys import PACKAGE, key_reads_in_package

    q = CalibrationQuality(field_scatter_pct=0.5)
    in_package = compile("q.get('field_scatter_pct'), q['field_scatter_pct'], 'noise_std' in q",
                         str(PACKAGE / "report" / "summary.py"), "eval")  # as if a line of the package read it
    with key_reads_in_package() as found:
        assert q.get("field_scatter_pct") == q["field_scatter_pct"] == 0.5 and "noise_std" not in q  # a user's
        assert found == []
        assert eval(in_package, {"q": q}) == (0.5, 0.5, False)
    assert found == [f"compasscal/report/summary.py:1 (CalibrationQuality by key {key!r})"
                     for key in ("field_scatter_pct", "field_scatter_pct", "noise_std")]


def test_calibrate_report_export_summary_and_the_pages_read_the_record_by_attribute(tmp_path, capsys):
    """Every reader of a calibration's figures, on one calibration: none reads it by the file's key (the autouse
    guard of tests/conftest.py checks every other test the same way)."""
    from types import SimpleNamespace

    from _support.quality_keys import key_reads_in_package
    from compasscal.cli.main import main
    from compasscal.fleet.tasks import calibration_columns
    from compasscal.live.refit import accepted_verdict
    from compasscal.quality.verdict import coverage_sentence, heading_verdict
    from compasscal.report.summary import format_calibration

    out = tmp_path / "cal.json"
    with key_reads_in_package() as found:
        assert main(["calibrate", "--example", "-o", str(out), "--report", str(tmp_path / "report")]) == 0
        cal = Calibration.load(out)
        for fmt, name in (("ardupilot", "c.param"), ("px4", "c.params"), ("c", "c.h")):  # the example is in counts
            assert main(["export", str(out), "--format", fmt, "--counts-per-gauss", "1090", "-o",
                         str(tmp_path / name)]) == 0
        assert main(["export", str(out), "--format", "matlab", "-o", str(tmp_path / "c.m")]) == 0
        text = format_calibration(cal)
        seen = SimpleNamespace(missing_attitudes=[], missing_field_regions=[])
        verdict = accepted_verdict(cal.quality, 5.0, seen)
        columns = calibration_columns(cal)
        sentence = heading_verdict(cal.quality, 5.0).sentence() + coverage_sentence(cal.quality)
    capsys.readouterr()
    assert found == []
    # the readers did read the figures
    assert f"{cal.quality.field_scatter_pct:.3g} % of F" in text
    assert verdict.startswith(("good: save", "accepted: save")) and "predicted heading error" in sentence
    # the fleet column is what --max-heading-error judges: the worst of level and 30 deg tilt (no lag part here)
    assert columns["predicted_heading_error_deg"] == max(cal.quality.prediction.level, cal.quality.prediction.tilt30)
