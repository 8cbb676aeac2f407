"""The note auto writes where it falls back to the sphere or axis model because the full fit was refused
(``judge.fallback_note``): what the data do not determine and how much of it the prediction carries, each branch
against simulated truth (mag-only recordings with symmetric soft iron, no non-orthogonality: the rotation a
magnetometer-only fit cannot see is the assumed term, stated apart)."""

import math

import pytest

from compasscal import run_calibration
from compasscal.core.errors import FitRefused
from compasscal.data.recording import Recording
from compasscal.simulation.sensor import simulate

from test_prediction_sparse import worst_level_error_deg


def _auto(n: int, seed: int, soft_iron: float, limit_deg: float = 2.5, **motion):
    sim = simulate(n, soft_iron=soft_iron, nonorthogonality_deg=0.0, seed=seed, **motion)
    r = sim.recording
    cal = run_calibration(Recording(mag=r.mag, units=r.units, t_s=r.t_s, source=r.source),
                          max_heading_error_deg=limit_deg).calibration
    notes = [w for w in cal.warnings if w.startswith("fell back")]
    assert len(notes) == 1, cal.warnings
    return cal, notes[0], worst_level_error_deg(cal, sim, 50.0, 60.0)


@pytest.mark.parametrize("model, seed, soft_iron, unseen", [("sphere", 2, 0.02, "soft iron and scale factors"),
                                                            ("axis", 4, 0.01, "soft iron (axis coupling)")])
def test_bounded_by_the_richer_fit(model, seed, soft_iron, unseen):
    # a 20-deg tilt (coverage 23-24 %, the full fit refused for it): the full fit bounds what the fallback leaves
    # out, and the bound is what the prediction carries: larger than the misfit, and what the misfit alone misses
    # (since judge.misfit_heading_deg divides by rms(h^2) the misfit alone under-states 1.6x / 1.8x, 4.5x / 4.8x before)
    # (the axis case's seed is one where auto falls back to axis: seed 1 did until the fit's strength-free widening
    # and the misfit's rms(h^2), since when its axis states 2.67 deg and is refused)
    # (no accelerometer: the dip is judged at the assumed span's upper end, 75 deg, where the bound refuses every model
    # at 2.5 deg: sphere 3.71; the limit raised to see the bound the site's 60 deg realises)
    cal, note, realised = _auto(600, seed, soft_iron, limit_deg=4.0, motion="tilt", max_tilt_deg=20.0)
    pred = cal.quality.prediction
    assert cal.model == model
    assert f"do not determine the {unseen}; the predicted heading error includes what they may cost as far as the " \
           "full fit on the same samples bounds them" in note
    assert realised <= 2.0 * pred.level
    without = math.hypot(pred.level_from_parameters, pred.from_model_misfit or 0.0)
    assert pred.extra["level_from_unresolved_iron"] > pred.from_model_misfit
    assert realised > without


def test_the_bound_applies_over_the_whole_sphere_too():
    # 30 samples over the whole sphere, the full fit refused for its precision: the gate coverage (at the resolution
    # of 30 samples) is above 50 %, where the bound did not apply and the sphere was handed out with its misfit
    # alone, a lower bound; the bound applies at any coverage now (test_few_shot_prediction.py), and refuses it
    sim = simulate(30, soft_iron=0.02, nonorthogonality_deg=0.0, seed=2, motion="sphere", noise_std=1.5)
    r = sim.recording
    with pytest.raises(FitRefused, match="these data bound the iron the sphere model leaves out too poorly"):
        run_calibration(Recording(mag=r.mag, units=r.units, t_s=r.t_s, source=r.source))


def test_nothing_carried_where_no_richer_fit_measures_it():
    # a 6-deg tilt with 2 uT noise: the full fit is near-singular (not sound: neither a misfit reference nor an iron
    # bound), so the prediction carries nothing of the iron; the note and the prediction's "leaves out" say so, and
    # the truth shows why: the sphere realises more than it states
    # (no accelerometer: the dip is judged at the assumed span's upper end, 75 deg: the limit that 4.0 was at 60, x cos 60 / cos 75)
    cal, note, realised = _auto(1000, 3, 0.02, 7.7, motion="tilt", max_tilt_deg=6.0, noise_std=2.0)  # 3.44 at 60
    pred = cal.quality.prediction
    assert cal.model == "sphere" and pred.from_model_misfit is None
    assert "near-singular" in cal.quality["candidates"]["full"]["refused"][0]
    assert "their effect is not in the predicted heading error" in note
    assert any("soft iron and scale factors the sphere model leaves out" in u for u in pred.unpredicted)
    assert realised > pred.level
