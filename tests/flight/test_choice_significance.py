"""The model choice keeps a parameter group the held-back residual took only where the noise can tell it from zero
(``choice.pruned``: its Wald chi^2 on the fit's own covariance)."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.flight.choice import ADDED_TERMS_P, ModelScore, added_terms, chi2_sf, pruned


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 6])
def test_chi2_survival_matches_scipy(dof):
    from scipy.stats import chi2
    for x in (0.0, 0.3, 2.0, 5.19, 11.3, 40.0):
        assert chi2_sf(x, dof) == pytest.approx(chi2.sf(x, dof), rel=1e-10, abs=1e-15)


def test_added_terms_measure_each_group_against_its_simpler_model():
    # iron with W = 1.02 I exactly: the step over scale is zero; the interference term 3 sigma on each axis
    theta = np.array([1.02, 1.02, 1.02, 0, 0, 0, 5.0, -3.0, 2.0, 0.3, -0.3, 0.3])
    cov = np.eye(12) * 0.01
    terms = added_terms(theta, cov, "iron", True)
    assert terms["iron"] == (pytest.approx(0.0, abs=1e-12), 5)
    assert terms["interference"] == (pytest.approx(27.0), 3)
    # one off-diagonal 0.02 at sigma 0.1: chi^2 0.04; a rotation's antisymmetric part, W_xy - W_yx 0.3 at
    # sigma sqrt(2) * 0.1
    theta[3] = 0.02
    assert added_terms(theta, cov, "iron", False) == {"iron": (pytest.approx(0.04), 5)}
    rot = np.concatenate([np.eye(3).ravel(), [0.0, 0.0, 0.0]])
    rot[1] = 0.3
    assert added_terms(rot, np.eye(12) * 0.01, "rotation", False)["rotation"] == (pytest.approx(4.5), 3)
    assert added_terms(np.array([1.1, 0, 0, 0]), np.eye(4) * 0.0025, "scale", False)["scale"] == \
        (pytest.approx(4.0), 1)
    assert "iron" not in added_terms(theta, cov, "iron", True, structural=False)


def _scores():
    return [ModelScore("offsets", False, 1, 1, True, heldout_plain=27.4),
            ModelScore("offsets", True, 1, 1, True, heldout_plain=27.1),
            ModelScore("scale", False, 1, 1, True, heldout_plain=27.5)]


def test_a_weak_term_is_dropped_and_a_strong_one_kept():
    # dronekit_la_log171 compass 0 as measured: 5.19 on 3 dof (p 0.16) is not told from zero
    notes: list[str] = []
    sc = _scores()
    assert pruned(sc[1], sc, {"interference": (5.19, 3)}, (True, True), "gauss", notes) is sc[0]
    assert "chi^2 5.19 on 3 dof" in notes[0] and "offsets chosen" in notes[0]
    # at the threshold's own chi^2 (p just below ADDED_TERMS_P) it stays
    x = next(x for x in np.arange(0, 30, 0.01) if chi2_sf(x, 3) < ADDED_TERMS_P)
    assert pruned(sc[1], sc, {"interference": (x, 3)}, (True, True), "gauss", []) is sc[1]
    # asked for (--signal given): not the choice's to drop
    assert pruned(sc[1], sc, {"interference": (0.5, 3)}, (True, False), "gauss", []) is sc[1]


def test_the_least_significant_group_goes_first_and_only_to_a_candidate():
    sc = _scores() + [ModelScore("scale", True, 1, 1, True, heldout_plain=27.0)]
    terms = {"scale": (2.0, 1), "interference": (1.0, 3)}     # p 0.16 and 0.80: the interference term first
    assert pruned(sc[3], sc, terms, (True, True), "gauss", []) is sc[2]
    sc[2].firmware = "the firmware cannot take it"             # the model without it is no candidate: the scale
    assert pruned(sc[3], sc, terms, (True, True), "gauss", []) is sc[1]
