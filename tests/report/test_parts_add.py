"""The printed parts of the predicted heading error add, in quadrature, to the printed figure at the attitude it is
stated at; the misfit measures that do not enter it (only the largest does, once) are printed apart (referee L1).
A flight log's refusal names ``compasscal flight`` whatever its coverage (referee L3).

Known truth: the figure is the quadrature sum of its parts by construction (``prediction._at_dip``, ``pipeline.run``),
so what a reader adds from the print must be the print within the rounding of the numbers printed
(``_support.printed_parts``); broad_02 was the referee's case (parts adding to 1.81 for a printed 1.6)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from _support.printed_parts import assert_adds_up, parts
from _support.shared_data import shared_data

from compasscal.cli.main import main
from compasscal.core.errors import FitRefused
from compasscal.data.recording import Recording
from compasscal.pipeline import prediction, refusal
from compasscal.pipeline.judge import Verdict
from compasscal.pipeline.run import run_calibration
from compasscal.quality import figures as quality
from compasscal.report.calibration_report import _quality_html
from compasscal.report.summary import format_calibration
from compasscal.simulation import simulate

FIGURE = re.compile(r"predicted heading error\s+(\S+) deg level, (\S+) deg at 30 deg tilt")
REFUSED = re.compile(r"predicted heading error (\S+) deg \(at (level|30 deg tilt), adding in quadrature: ")


def _row(text: str, label: str) -> str | None:
    return next((line for line in text.splitlines() if line.startswith(f"  {label} ")), None)


def _check_summary(text: str) -> str:
    """The summary's parts add to its level and its 30-deg-tilt figure; the 'of which' row."""
    level, tilt30 = FIGURE.search(text).groups()
    row = _row(text, "of which")
    assert "level / 30 deg tilt, adding in quadrature: " in row, row
    at_level, at_tilt = parts(row, 2)
    assert_adds_up(at_level, level)
    assert_adds_up(at_tilt, tilt30)
    return row


def _check_refusal(message: str, pred: dict | None = None) -> None:
    """The refusal's parts add to the figure it judged (the lag's part, not judged, left out)."""
    stated, at = REFUSED.search(message).groups()
    assert_adds_up(parts(message, 1)[0], stated)
    if pred is not None:   # at the attitude the judged figure is the worst at
        key = "level" if at == "level" else "tilt30"
        assert pred[key] == max(pred["level"], pred["tilt30"])


@pytest.fixture(scope="module")
def sphere_on_soft_iron():
    """A sphere fit of a simulated sensor with soft iron: the misfit is measured twice (a richer model's and the
    residual's structure), and only the larger enters."""
    rec = simulate(600, motion="sphere", seed=3, dip_deg=67.0).recording
    return rec, run_calibration(rec, model="sphere", max_heading_error_deg=90.0).calibration


def test_simulated_parts_add_to_the_figure_and_the_other_misfit_is_apart(sphere_on_soft_iron):
    _, cal = sphere_on_soft_iron
    pred = cal.quality.prediction.to_dict()
    measures = prediction.misfit_measures(pred, "level")
    assert set(measures) >= {"from_model_misfit", "from_residual_structure"}   # the case: two measures
    text = format_calibration(cal)
    row = _check_summary(text)
    largest = max(measures, key=measures.get)
    other = "model misfit" if largest == "from_residual_structure" else "residual structure"
    assert other not in row
    alternatives = _row(text, "alternatives")
    assert f"{other} {min(measures.values()):.2f} deg, not added" in alternatives, alternatives
    # the report page's table says the same
    page = _quality_html(cal)
    assert "predicted heading error, of which" in page and "predicted heading error, alternatives" in page


def test_simulated_refusal_names_the_parts_of_the_figure_it_judges(sphere_on_soft_iron):
    rec, cal = sphere_on_soft_iron
    pred = cal.quality.prediction.to_dict()
    judged = quality.judged_heading_error_deg(pred)
    # between the judge's early figure (parameters and model misfit) and the whole: refused by the whole figure
    with pytest.raises(FitRefused, match="too poorly: predicted heading error") as why:
        run_calibration(rec, model="sphere", max_heading_error_deg=0.98 * judged)
    message = str(why.value)
    _check_refusal(message, pred)
    assert "alternatives, the largest counted: " in message
    assert "compasscal flight" not in message   # not a flight log


def test_broad_02_parts_add_to_the_printed_figure(tmp_path, capsys):
    path = shared_data("real/broad_02_undisturbed_slow_rotation_B.csv")
    assert main(["calibrate", str(path), "--axes", "flu", "--units", "uT", "-o", str(tmp_path / "c.json")]) == 0
    text = capsys.readouterr().out
    row = _check_summary(text)
    # the referee's case: five parts printed as "of which" added to 1.81 for the 1.6 printed
    assert "model misfit" not in row and "model misfit" in _row(text, "alternatives")


def test_a_flight_log_refusal_names_compasscal_flight_and_parts_that_add(tmp_path, capsys):
    path = shared_data("logs/dronekit_la_log171.bin")
    assert main(["calibrate", str(path), "-o", str(tmp_path / "x.json")]) == 3
    err = capsys.readouterr().err
    _check_refusal(err)
    assert f"compasscal flight {path} -o cal.json" in err and not (tmp_path / "x.json").exists()


def _recording(autopilot: str | None) -> Recording:
    return Recording(mag=np.ones((10, 3)), units="uT", metadata={"autopilot": autopilot} if autopilot else {})


@pytest.mark.parametrize("autopilot", [None, "ardupilot"])
def test_the_flight_hint_goes_by_the_inputs_kind_not_its_coverage(autopilot):
    pred = {"level": 3.0, "tilt30": 4.0, "level_from_parameters": 3.0, "tilt30_from_parameters": 4.0}
    with pytest.raises(FitRefused) as why:
        refusal.check_stated(pred, 2.5, "full")
    _check_refusal(str(why.value), pred)
    message = str(refusal.for_input(why.value, _recording(autopilot)))
    assert ("compasscal flight" in message) == bool(autopilot) and message.startswith(str(why.value))
    # a refusal for no model at full coverage: the flight hint for a flight log, no turn-only hint for either
    cov = quality.Coverage(field_fraction=0.9, field_counts=np.zeros(100), missing_field_regions=[],
                           gravity_fraction=None, missing_attitudes=[], max_tilt_deg=None)
    for model, verdicts in (("auto", {}), ("full", {"full": Verdict(["too few samples (test)"], {})})):
        message = str(refusal.no_model(model, ["full"], verdicts, cov, _recording(autopilot)))
        assert ("compasscal flight" in message) == bool(autopilot) and "turn-only" not in message, message


@pytest.mark.parametrize("autopilot", [None, "px4"])
def test_a_flight_log_too_short_for_a_hand_held_fit_names_compasscal_flight(autopilot):
    """The too-few-samples refusal goes by the input's kind too (refusal.require_samples): a flight log's names
    ``compasscal flight`` (the closing note's leftover: every other refusal of one did), a CSV's does not."""
    rec = Recording(mag=np.random.default_rng(0).normal(size=(6, 3)) * 20 + [0, 0, 40], units="uT",
                    metadata={"autopilot": autopilot} if autopilot else {}, source="log.ulg")
    with pytest.raises(FitRefused, match="only 6 usable samples") as why:
        run_calibration(rec)
    assert ("compasscal flight log.ulg -o cal.json" in str(why.value)) == bool(autopilot), str(why.value)
