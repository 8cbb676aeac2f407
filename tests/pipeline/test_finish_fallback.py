"""auto falls back to the next usable model where the chosen one's completed prediction (the parts ``_finish``
measures) refuses it, and hands out what that model asked for by name gives (issue 20: 14 magcal shots, auto
refused everything where ``--model sphere`` was accepted)."""

import numpy as np
import pytest

from compasscal.core.errors import FitRefused
from compasscal.pipeline import refusal, run
from test_prediction_fewshots import magcal_shots


def _refusing(name: str, real):
    def check(pred, limit, model):
        if model == name:
            raise FitRefused(f"the data determine the {model} calibration too poorly (test)")
        return real(pred, limit, model)
    return check


@pytest.mark.parametrize("seed", [0, 1])
def test_a_model_refused_when_finished_gives_way_to_the_next(monkeypatch, seed):
    # at a 4-deg limit: the sphere and axis fits leave out +-5 % soft iron, and at the default 2.5 deg their model
    # misfit (judge.misfit_heading_deg: 2.5-2.8 deg stated, 4.4-6.3 realised) refuses them, so nothing would be left
    rec, _, _ = magcal_shots(seed, n=40, gain=0.0)
    limit = {"max_heading_error_deg": 4.0}
    first = run.run_calibration(rec, **limit).calibration
    assert first.model == "full"
    monkeypatch.setattr(refusal, "check_stated", _refusing("full", refusal.check_stated))
    got = run.run_calibration(rec, **limit).calibration
    assert got.model != "full"
    by_name = run.run_calibration(rec, model=str(got.model), **limit).calibration
    np.testing.assert_allclose(got.offset, by_name.offset, rtol=1e-12)
    np.testing.assert_allclose(got.matrix, by_name.matrix, rtol=1e-12)
    assert got.quality.predicted_heading_error_deg["level"] == pytest.approx(
        by_name.quality.predicted_heading_error_deg["level"], rel=1e-9)
    assert any("full model not used" in w and "(test)" in w for w in got.warnings)


def test_nothing_left_refuses_with_the_first_reason(monkeypatch):
    rec, _, _ = magcal_shots(0, n=40, gain=0.0)
    def refuse_all(pred, limit, model):
        raise FitRefused(f"{model} refused (test)")
    monkeypatch.setattr(refusal, "check_stated", refuse_all)
    with pytest.raises(FitRefused, match=r"^full refused \(test\)"):
        run.run_calibration(rec)
    with pytest.raises(FitRefused, match=r"full refused \(test\)"):
        run.run_calibration(rec, model="full")
