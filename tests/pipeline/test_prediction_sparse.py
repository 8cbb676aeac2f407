"""A simpler model's prediction on sparse data includes what the iron it leaves out may cost (issue 20): the richer
fit on the same samples and its covariance bound it (``judge.add_unresolved_iron``). Against simulated truth: the
paper's compass (scales 0.935 : 1 : 1) and a milder symmetric soft iron (+-2 %), short arcs (the first 50-100
samples of a 2000-sample rotation: 9-25 % coverage) and full spheres."""

import math

import numpy as np
import pytest

from compasscal import run_calibration
from compasscal.geometry.heading import tilt_compensated_heading
from compasscal.geometry.rotations import R_body_to_ned_from_euler
from compasscal.core.errors import FitRefused
from compasscal.pipeline import judge
from compasscal.quality import figures as quality
from compasscal.simulation.sensor import PAPER_DIP_DEG, field_ned, scenario, simulate

SEEDS = range(4)
PREFIXES = (50, 60, 70, 80, 100, 130)


def _simulation(kind: str, seed: int):
    if kind == "paper":
        return scenario("paper", seed=seed), 1.0, PAPER_DIP_DEG
    # symmetric soft iron, no non-orthogonality: the rotation a magnetometer-only fit cannot see is the assumed
    # term, stated apart, not the predicted one this judges
    return simulate(2000, motion="sphere", soft_iron=0.02, nonorthogonality_deg=0.0, seed=seed), 50.0, 60.0


def worst_level_error_deg(cal, sim, F: float, dip: float) -> float:
    """Worst heading error over 360 deg of level yaw, noise-free, its circular mean removed (a constant heading
    offset is the declination's or the mounting's, as benchmarks/real/scoring.py and the issue's figures score)."""
    yaw = np.radians(np.arange(360.0))
    zero = np.zeros_like(yaw)
    b = np.einsum("nji,j->ni", R_body_to_ned_from_euler(yaw, zero, zero), field_ned(F, dip))
    c = cal.apply(b @ sim.truth.distortion.T + sim.truth.offset)
    err = np.radians(tilt_compensated_heading(c, zero, zero).heading_deg - tilt_compensated_heading(b, zero, zero).heading_deg)
    err = np.angle(np.exp(1j * err) / np.mean(np.exp(1j * err)))
    return float(np.degrees(np.max(np.abs(err))))


def test_heading_difference_is_exact_for_a_known_scale_error():
    # heading atan2(-h_y, h_x) against atan2(-h_y, k h_x): the largest difference over yaw is atan((k-1)/(2 sqrt k))
    k, F = 1.08, 50.0
    diff = quality.heading_difference((np.zeros(3), np.eye(3), F), (np.zeros(3), np.diag([k, 1.0, 1.0])), 60.0, 0.0,
                                      n_yaw=3600)
    assert np.max(np.abs(diff)) == pytest.approx(math.atan((k - 1) / (2 * math.sqrt(k))), rel=1e-4)
    same = quality.heading_difference((np.ones(3), np.diag([1.0, 1.1, 0.9]), F), (np.ones(3), np.diag([1.0, 1.1, 0.9])),
                                      60.0, 30.0)
    assert np.max(np.abs(same)) < 1e-12


def test_the_sparse_paper_compass_of_the_issue_is_refused_not_accepted_6x_too_small():
    # the first 60 rows (12 % coverage): before, auto accepted a sphere predicting 0.95 deg for 11.7 deg worst realised
    with pytest.raises(FitRefused, match="iron the sphere model leaves out"):
        run_calibration(scenario("paper", seed=0).recording.select(slice(0, 60)))


def test_accepted_sparse_fits_state_at_least_half_of_what_they_realise():
    """Over the short arcs and full spheres of both compasses (2 x 4 seeds x 7 lengths): every accepted fit's
    worst level heading error against the truth is <= 2x its predicted level figure in >= 80 % of them and never
    above 5x (issue 20's target (c)); before, 23 of 166 such fits were above 5x (up to 22x, all sphere fits)."""
    ratios, refused = [], 0
    for kind in ("paper", "mild"):
        for seed in SEEDS:
            sim, F, dip = _simulation(kind, seed)
            for n in PREFIXES + (2000,):
                try:
                    cal = run_calibration(sim.recording.select(slice(0, n))).calibration
                except FitRefused:
                    refused += 1
                    continue
                realised = worst_level_error_deg(cal, sim, F, dip)
                ratios.append(realised / cal.quality.prediction.level)
    ratios = np.array(ratios)
    assert ratios.size >= 20, f"only {ratios.size} fits accepted ({refused} refused): nothing judged"
    assert np.mean(ratios <= 2.0) >= 0.8, np.sort(ratios)
    assert np.max(ratios) <= 5.0, np.sort(ratios)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_refusal_where_the_sphere_is_truly_good(seed):
    """A sensor with no soft iron, full sphere: the sphere is accepted, by name and by auto; the full fit determines
    the iron there, so the sphere carries no unresolved-iron part, and what it states covers what it realises."""
    sim = simulate(1000, motion="sphere", soft_iron=0.0, nonorthogonality_deg=0.0, seed=seed)
    sphere = run_calibration(sim.recording, model="sphere").calibration
    assert "level_from_unresolved_iron" not in sphere.quality.prediction.extra
    assert worst_level_error_deg(sphere, sim, 50.0, 60.0) <= 2.0 * sphere.quality.prediction.level
    auto = run_calibration(sim.recording).calibration
    assert auto.quality.prediction.level < 2.5



def _sparse_fits(n: int = 60, seed: int = 0):
    from compasscal.estimators import axis, full
    rec = scenario("paper", seed=seed).recording.select(slice(0, n))
    fits = {"axis": axis.fit(rec.mag), "full": full.fit(rec.mag)}
    return fits, {k: judge.judge(f, rec, 2.5) for k, f in fits.items()}


def test_hausman_variance_a_fit_against_itself_has_no_unresolved_iron():
    # the difference of a fit and itself is exactly zero, with zero variance: Var(ref - fit) = Var(ref) - Var(fit).
    # Counting the reference's whole variance instead stated its 1-sigma again on top of the parameter part
    fits, _ = _sparse_fits()
    part = judge.unresolved_iron_deg(fits["full"], fits["full"], PAPER_DIP_DEG)
    assert part["level"] < 1e-6 and part["tilt30"] < 1e-6


def test_the_iron_bound_applies_at_any_coverage():
    # the 60-sample arc (17 % coverage): the full fit there is sound but refused for its precision, and the axis fit's
    # prediction takes the bound. It no longer depends on the coverage (it applied below 50 % only: at 14 static
    # shots over 57-64 % the model misfit alone stated half what a sphere realises, test_few_shot_prediction.py)
    fits, verdicts = _sparse_fits()
    assert judge.sound(verdicts["full"]) and verdicts["full"].problems
    judge.add_unresolved_iron(fits, verdicts, 2.5, {})
    pred = verdicts["axis"].quality["predicted_heading_error_deg"]
    assert "level_from_unresolved_iron" in pred
    assert pred["level"] >= pred["level_from_parameters"]
