"""The identity check's gate (issue 20, ``pipeline.identity.identity_check`` with ``choice.identity_gate``): the
held-back heading criterion decides between the fit and the input as logged only where the model choice's gate
(``choice.decidable``) is open for those two; where it is closed the field scatter decides, as without a gyro. On an
input that is the truth: at 2.5 Hz (3 gyro steps per pair) the gate closes and the input is kept wherever the fit
does not lower the field scatter; at 67 Hz it stays open and the criterion decides; and on the BROAD tuning trial
the heading threshold was set on, it stays open."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from _support.pipeline_helpers import worst_level_heading_error_deg
from compasscal import estimators
from compasscal.pipeline import choice, run_calibration
from compasscal.pipeline.choice import CHOICE_MAX_FLOOR_SHARE, CHOICE_MIN_PAIR_STEPS
from compasscal.pipeline.identity import IDENTITY_HEADING_MIN_GAIN, IDENTITY_MIN_GAIN, identity_check
from compasscal.simulation import simulate
from test_pipeline_choice import _tuning_case


def _already_calibrated(n: int, motion: str, seed: int):
    """An input that is the truth (no hard or soft iron), bench_peers' motion and noise, over 120 s."""
    return simulate(n, motion=motion, max_tilt_deg=20.0, noise_std=0.3, field_strength=50.0, dip_deg=60.0,
                    distortion=np.eye(3), offset=np.zeros(3), seed=seed)


def _checks(rec, gate):
    """The identity check of a sphere fit on ``rec`` with the real criterion, gated by ``gate``."""
    made = choice.Choice("sphere", {})
    def refit(rows):
        return estimators.get("sphere").fit(rec.mag[rows])
    return identity_check(rec, refit, choice.heading_cost(made, rec), gate(made, rec))


def test_where_the_gate_is_closed_the_field_scatter_decides_with_the_same_figures():
    # 67 Hz: 67 gyro steps per pair, the integration's floor a third of the criterion: the real gate is open
    rec = _already_calibrated(8000, "sphere", 0).recording
    opened = _checks(rec, choice.identity_gate)
    gate = opened["heading_gate"]
    assert gate["open"] and gate["pair_steps"] >= 10 * CHOICE_MIN_PAIR_STEPS, gate
    assert gate["floor_share"] < CHOICE_MAX_FLOOR_SHARE
    assert opened["criterion"] == "held-back heading" and opened["threshold"] == IDENTITY_HEADING_MIN_GAIN
    assert gate["heading_cost_deg"] == {"fit": opened["heading_cost_fit_deg"],
                                        "as logged": opened["heading_cost_identity_deg"]}
    # the same recording and fit with the gate closed: the rule before the criterion decides, on the same figures
    closed = _checks(rec, lambda made, r: (lambda costs, fit: {"open": False, "why": "closed for the test"}))
    assert closed["criterion"] == "field scatter" and closed["threshold"] == IDENTITY_MIN_GAIN
    assert closed["keep_input"] == (not closed["gain"] > IDENTITY_MIN_GAIN)
    assert "heading_gain" not in closed and closed["heading_gate"]["why"] == "closed for the test"
    assert closed["heading_gate"]["heading_cost_deg"] == gate["heading_cost_deg"]
    assert closed["scatter_fit_pct"] == opened["scatter_fit_pct"]


@pytest.mark.parametrize("motion", ["sphere", "tilt"])
def test_at_2_5_hz_the_gate_closes_and_an_input_that_is_the_truth_is_kept_on_the_field_scatter(motion):
    # simulate(300, duration_s=120): 3 gyro steps per 1 s pair. Ungated, the criterion put the fit within a few % of
    # the input (a tie: the input is the truth) and handed out the fit on every seed (IDENTITY_HEADING_MIN_GAIN < 0)
    changed = []
    for seed in range(5):
        sim = _already_calibrated(300, motion, seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal = run_calibration(sim.recording, field_strength=50.0).calibration
        check = cal.quality["identity_check"]
        gate = check["heading_gate"]
        assert not gate["open"] and gate["pair_steps"] == 3 < CHOICE_MIN_PAIR_STEPS, gate
        assert "cannot decide" in gate["why"] and check["criterion"] == "field scatter"
        assert check["keep_input"] == (not check["gain"] > IDENTITY_MIN_GAIN) == (cal.model == "identity")
        worst = worst_level_heading_error_deg(cal, sim.truth.distortion, sim.truth.offset)
        if check["keep_input"]:
            costs = gate["heading_cost_deg"]
            ungated_keeps = not 1.0 - costs["fit"] / costs["as logged"] > IDENTITY_HEADING_MIN_GAIN
            changed.append(not ungated_keeps)   # the gate changed the answer
            assert worst < 1e-9   # the input returned as it stands is the truth
            assert gate["why"] in cal.warnings[0] and "returned unchanged" in cal.warnings[0]
        else:
            # a fit of the truth: within 3 of its own 1-sigma, which its covariance takes from the 0.3 uT noise
            assert worst < 3 * cal.quality["predicted_heading_error_deg"]["level"]
    assert any(changed), "no seed where the closed gate kept an input the ungated criterion would have replaced"


def test_the_gate_stays_open_on_the_tuning_trial_the_heading_threshold_was_set_on(monkeypatch):
    # broad_01 (tuning set, 70 Hz): the maker's calibration kept on the heading criterion (IDENTITY_HEADING_MIN_GAIN
    # was set between it and broad_31); the identity check's gate is open there with the choice's. The check apart
    # from the acceptance: the input kept states 2.83 deg from its own misfit, above the default --max-heading-error
    # (core.limits), and is refused on it
    from compasscal.pipeline import refusal
    monkeypatch.setattr(refusal, "check_stated", lambda *args: None)
    case, _ = _tuning_case("broad_01_undisturbed_slow_rotation_A")
    check = run_calibration(case.fit).calibration.quality["identity_check"]
    gate = check["heading_gate"]
    assert gate["open"] and check["criterion"] == "held-back heading", check
    assert gate["pair_steps"] >= 10 * CHOICE_MIN_PAIR_STEPS and gate["floor_share"] < CHOICE_MAX_FLOOR_SHARE / 2
