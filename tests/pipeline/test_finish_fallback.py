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
    # the sphere and axis fits leave out +-5 % soft iron, and at the default 2.5 deg their model misfit
    # (judge.misfit_heading_deg: 2.5-2.8 deg stated, 4.4-6.3 realised) refuses them, so nothing would be left; the
    # full fit refused when finished bounds the iron they leave out (judge.late_refusal: 11.6 deg for seed 0's
    # sphere, 4.8 for seed 1's axis), hence the 20-deg limit
    rec, _, _ = magcal_shots(seed, n=40, gain=0.0)
    limit = {"max_heading_error_deg": 20.0}
    first = run.run_calibration(rec, **limit).calibration
    assert first.model == "full"
    monkeypatch.setattr(refusal, "check_stated", _refusing("full", refusal.check_stated))
    got = run.run_calibration(rec, **limit).calibration
    assert got.model != "full"
    by_name = run.run_calibration(rec, model=str(got.model), **limit).calibration
    np.testing.assert_allclose(got.offset, by_name.offset, rtol=1e-12)
    np.testing.assert_allclose(got.matrix, by_name.matrix, rtol=1e-12)
    # by name the full fit on the same samples is usable at this limit (no bound): auto's prediction carries the
    # bound of the full fit it refused, by name's does not
    pred = got.quality.prediction
    assert pred.extra["level_from_unresolved_iron"] > 0.0
    assert pred.level >= by_name.quality.prediction.level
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


@pytest.mark.parametrize("seed", [0, 1])
def test_a_late_refused_full_fit_bounds_the_fallback(seed):
    # a 25-deg tilt (field coverage 25-29 %), +-2 % soft iron, the limit just under
    # what the full fit states: full is refused by its completed prediction; the sphere or axis it falls back to
    # must carry the iron the full fit says they leave out (judge.late_refusal), or be refused too. Without it a
    # sphere stated 0.67 deg for 1.57 realised (2.3x; reviewer). Realised: the worst level error against truth.
    from compasscal.data.recording import Recording
    from compasscal.quality.figures import judged_heading_error_deg
    from compasscal.simulation.sensor import simulate
    from test_prediction_sparse import worst_level_error_deg
    sim = simulate(600, soft_iron=0.02, nonorthogonality_deg=0.0, seed=seed, motion="tilt", max_tilt_deg=25.0)
    r = sim.recording
    rec = Recording(mag=r.mag, units=r.units, t_s=r.t_s, source=r.source)
    full = run.run_calibration(rec, max_heading_error_deg=10.0).calibration
    assert full.model == "full"
    p = full.quality.prediction
    limit = 0.97 * judged_heading_error_deg({"level": p.level, "tilt30": p.tilt30})
    try:
        got = run.run_calibration(rec, max_heading_error_deg=limit).calibration
    except FitRefused as exc:   # nothing left: the full fit's own reason (measured: both seeds, once bounded)
        assert str(exc).startswith("the data determine the full calibration too poorly")
        return
    stated = got.quality.prediction
    assert worst_level_error_deg(got, sim, 50.0, 60.0) <= 2.0 * stated.level
