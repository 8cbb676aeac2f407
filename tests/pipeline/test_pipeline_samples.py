"""The sample-count gates and the small-sample factor (pipeline.samples): what a model needs is its parameters plus
the residual dof to estimate the noise, and a fit on few samples states the uncertainty of that estimate."""

import math

import numpy as np
import pytest
from scipy import stats

from compasscal import estimators
from compasscal.core.errors import FitRefused
from compasscal.core.limits import RESIDUAL_DOF_MIN
from compasscal.data.recording import Recording
from compasscal.io import read_recording
from compasscal.pipeline import MIN_COVERAGE, run_calibration, samples
from compasscal.quality import figures as quality
from _support.shared_data import shared_data

F_UT, DIP_DEG, NOISE_UT = 50.0, 60.0, 0.3
#: a symmetric soft iron (a sensor-frame fit can represent it) and a hard iron, as a small board has
W_TRUE = np.array([[1.04, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])
O_TRUE = np.array([12.0, -7.0, 20.0])
COVERED = samples.ONE_SIGMA_QUANTILE * 2 - 1   # 68.27 %: what a 1-sigma figure claims


def static_shots(n: int, seed: int, cap_deg: float = 180.0) -> np.ndarray:
    """``n`` raw readings of the field in random directions (within ``cap_deg`` of +z), isotropic noise."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if cap_deg < 180.0:   # directions within the cap around +z: bad geometry
        z = rng.uniform(math.cos(math.radians(cap_deg)), 1.0, n)
        phi = rng.uniform(0, 2 * math.pi, n)
        r = np.sqrt(1 - z * z)
        u = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    b = F_UT * u
    return np.linalg.solve(W_TRUE, b.T).T + O_TRUE + rng.normal(scale=NOISE_UT, size=(n, 3))


def level_heading_error(offset, matrix, yaw_rad: float) -> float:
    """Realised heading error (rad, not linearised) of a calibration at a level attitude of ``yaw_rad``."""
    dip = math.radians(DIP_DEG)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    b_body = F_UT * np.array([math.cos(dip) * c, -math.cos(dip) * s, math.sin(dip)])   # Rz(yaw)^T b_ned
    cal = matrix @ (np.linalg.solve(W_TRUE, b_body) + O_TRUE - offset)
    e = math.atan2(-cal[1], cal[0]) - math.atan2(-b_body[1], b_body[0])
    return (e + math.pi) % (2 * math.pi) - math.pi


def predicted_level_std(matrix, covariance, field_strength, yaw_index: int) -> float:
    """The 1-sigma heading error (rad) the covariance states at level yaw ``yaw_index`` x 5 deg (the grid of
    ``quality.heading_error_gradient``, whose worst is the predicted heading error)."""
    g = quality.heading_error_gradient(matrix, field_strength, DIP_DEG, 0.0)[yaw_index]
    return math.sqrt(float(g @ covariance @ g))


def binomial_tolerance(trials: int) -> float:
    """3 standard deviations of a share of ``trials`` independent trials at the claimed 68.27 % (false alarm ~0.3 %)."""
    return 3.0 * math.sqrt(COVERED * (1 - COVERED) / trials)


def test_residual_dof_min_is_the_first_that_keeps_the_noise_estimate_inside_twice():
    # the smallest nu whose 95 % upper bound on sigma / sigma_hat, over the t widening, is within 2x (target (c))
    def ratio(nu):
        return math.sqrt(nu / stats.chi2.ppf(0.05, nu)) / stats.t.ppf(samples.ONE_SIGMA_QUANTILE, nu)

    derived = next(nu for nu in range(1, 100) if ratio(nu) <= 2.0)
    assert derived == RESIDUAL_DOF_MIN
    assert ratio(derived - 1) > 2.0


def test_min_samples_are_the_parameters_plus_the_residual_dof():
    for name in ("sphere", "axis", "full", "full-accel"):
        assert samples.MIN_SAMPLES[name] == estimators.get(name).N_PARAMS + RESIDUAL_DOF_MIN
    assert samples.MIN_SAMPLES["full"] == 14   # 60 % of 24 static shots (magcal_fixture_ab)


def test_confidence_factor_is_the_student_t_one_sigma_quantile():
    for nu in (1, 2, 5, 14, 300):
        assert samples.confidence_factor(nu) == pytest.approx(stats.t.ppf(samples.ONE_SIGMA_QUANTILE, nu), rel=1e-9)
    assert samples.confidence_factor(5) == pytest.approx(1.1105, abs=1e-4)
    assert 1.0 < samples.confidence_factor(1e6) < 1.0 + 1e-5
    assert samples.confidence_factor(0) == math.inf


def test_confidence_factor_series_matches_the_t_quantile_from_where_it_is_used():
    # the series replaces scipy.special's import (issue 23): from T_SERIES_MIN_DOF on it must be the quantile to
    # the last digits any figure prints, on both sides of the switch and far out
    # the reference is the t CDF inverted to float precision; 1e-10: scipy 1.15's stdtrit / t.ppf (Python 3.10's
    # lock), which the factor uses below the switch, are themselves ~5e-12 off near 100 dof (the series 5e-14)
    from scipy import optimize, special
    lo = samples.T_SERIES_MIN_DOF
    for nu in (lo - 1, lo, lo + 1, 137.5, 1e3, 24_000, 1e6, 1e9):
        exact = optimize.brentq(lambda t: special.stdtr(nu, t) - samples.ONE_SIGMA_QUANTILE, 0.9, 1.2,
                                xtol=1e-16, rtol=1e-15)
        assert samples.confidence_factor(nu) == pytest.approx(exact, rel=1e-10)


def test_few_sample_fit_realised_error_within_its_widened_bound_at_the_stated_confidence():
    # n = p + k: the estimator's covariance (sigma_hat on 5 dof) widened by the t factor covers the realised,
    # non-linearised heading error at the claimed 68.27 %; unwidened it would cover P(|t_5| <= 1) = 63.7 %
    n, trials = samples.MIN_SAMPLES["full"], 1200
    full = estimators.get("full")
    widen = samples.confidence_factor(n - full.N_PARAMS)
    inside = inside_raw = 0
    for seed in range(trials):
        fit = full.fit(static_shots(n, seed))
        k = seed % 72
        e = level_heading_error(fit.offset, fit.matrix, math.radians(5.0 * k))
        std = predicted_level_std(fit.matrix, fit.covariance, fit.field_strength, k)
        inside += abs(e) <= widen * std
        inside_raw += abs(e) <= std
    tol = binomial_tolerance(trials)
    assert abs(inside / trials - COVERED) < tol, (inside / trials, inside_raw / trials)
    expected_raw = 2 * stats.t.cdf(1.0, n - full.N_PARAMS) - 1
    assert abs(inside_raw / trials - expected_raw) < tol, inside_raw / trials


def test_pipeline_states_a_few_sample_fit_at_least_as_uncertain_as_it_is():
    # end to end: the Calibration's covariance (t factor and the residual-correlation inflation, which on 14
    # samples can only widen) covers the realised error at least as often as claimed; every seed accepted (a
    # refusal of the imprecise ones would select the trials)
    n, trials = samples.MIN_SAMPLES["full"], 300
    inside = 0
    for seed in range(trials):
        rec = Recording(mag=static_shots(n, 10_000 + seed), units="uT")
        cal = run_calibration(rec, model="full", max_heading_error_deg=90.0).calibration
        assert cal.quality["residual_dof"] == n - estimators.get("full").N_PARAMS
        assert cal.quality["small_sample_factor"] == pytest.approx(samples.confidence_factor(5))
        k = seed % 72
        e = level_heading_error(cal.offset, cal.matrix, math.radians(5.0 * k))
        inside += abs(e) <= predicted_level_std(cal.matrix, cal.covariance, cal.field_strength, k)
    assert inside / trials > COVERED - binomial_tolerance(trials), inside / trials


def test_auto_calibrates_fourteen_well_spread_shots_and_a_thousand_barely_widen():
    cal = run_calibration(Recording(mag=static_shots(14, 1), units="uT")).calibration
    assert cal.model in ("sphere", "axis", "full")
    big = run_calibration(Recording(mag=static_shots(1000, 1), units="uT"), model="full").calibration
    assert 1.0 < big.quality["small_sample_factor"] < 1.001


@pytest.mark.parametrize("model,n", [("full", 13), ("axis", 10), ("sphere", 8), ("auto", 8)])
def test_below_the_minimum_refuses_with_one_line_naming_it_and_the_fix(model, n):
    name = "sphere" if model == "auto" else model
    with pytest.raises(FitRefused) as exc:
        run_calibration(Recording(mag=static_shots(n, 2), units="uT"), model=model)
    msg = str(exc.value)
    assert "\n" not in msg
    p = estimators.get(name).N_PARAMS
    assert msg.startswith(f"only {n} usable samples; the {name} model needs at least {p + RESIDUAL_DOF_MIN} "
                          f"({p} parameters and {RESIDUAL_DOF_MIN} more samples to estimate the noise): record longer")


def test_coverage_gate_at_the_resolution_of_few_samples():
    spread = quality.coverage(static_shots(14, 3) - O_TRUE)
    assert spread.field_fraction <= 0.14                 # the fine grid: at most 14 of 100 cells
    assert samples.gate_coverage(spread, 14) > 0.5       # 14 cells: well-spread shots cover most
    many = quality.coverage(static_shots(500, 3) - O_TRUE)
    assert samples.gate_coverage(many, 500) == many.field_fraction   # 100 or more samples: unchanged
    # bad geometry still refuses. 14 cells resolve ~30 deg: 14 shots within 30 deg of one axis (7 % of the sphere)
    # are below the full model's coverage threshold at that resolution; within 40 deg (12 %, counted 29 %) the
    # fit's own predicted error (>100 deg, measured) refuses every model
    for seed in (4, 5, 6):
        capped = static_shots(14, seed, cap_deg=30.0)
        assert samples.gate_coverage(quality.coverage(capped - O_TRUE), 14) < MIN_COVERAGE["full"]
        for cap in (30.0, 40.0):
            with pytest.raises(FitRefused, match="no model is supported|coverage too poor"):
                run_calibration(Recording(mag=static_shots(14, seed, cap_deg=cap), units="uT"))


def test_a_few_sample_refusal_does_not_name_every_direction_missing():
    spread = quality.coverage(static_shots(14, 3) - O_TRUE)
    assert len(spread.missing_field_regions) >= 4          # the fine grid: most regions' cells are empty
    assert samples.named_missing(spread) == []
    many = quality.coverage(static_shots(500, 3, cap_deg=60.0) - O_TRUE)
    assert samples.named_missing(many) == many.missing_field_regions != []
    with pytest.raises(FitRefused) as exc:   # 14 shots over the sphere, a heading error limit they cannot meet
        run_calibration(Recording(mag=static_shots(14, 3), units="uT"), model="full", max_heading_error_deg=0.01)
    assert "too poorly" in str(exc.value) and "missing" not in str(exc.value)


def test_the_report_says_when_few_samples_widened_the_uncertainties():
    from compasscal.report.summary import format_calibration

    few = run_calibration(Recording(mag=static_shots(14, 1), units="uT"), model="full").calibration
    assert "few samples" in format_calibration(few) and "5 residual degrees of freedom" in format_calibration(few)
    many = run_calibration(Recording(mag=static_shots(1000, 1), units="uT"), model="full").calibration
    assert "few samples" not in format_calibration(many)


def radial_misfit(cal, mag: np.ndarray) -> np.ndarray:
    """|W (m - o)| - F of each reading: the radial residual the fit minimises and its noise estimate is made of."""
    return np.linalg.norm((mag - cal.offset) @ cal.matrix.T, axis=1) - cal.field_strength


def test_the_tuning_fixture_of_fourteen_static_shots_is_calibrated_and_states_its_held_back_noise():
    # magcal_fixture_ab (tuning set): 24 static shots of a cave-survey instrument, the first 60 % fitted as
    # bench_real does. AN4246's 50-sample floor refused it although a plain ellipsoid calibrates it; now auto fits
    # it on 14 - p residual dof, and the noise it estimates on them is what the 10 held-back shots show, within
    # target (c)'s 2x (measured 1.0x for the full model)
    rec = read_recording(shared_data("real/magcal_fixture_ab.csv"))
    rows = np.arange(len(rec)) < round(0.6 * len(rec))
    fit, held = rec.select(rows), rec.select(~rows)
    cal = run_calibration(fit).calibration
    assert cal.model in ("sphere", "axis", "full")   # full-accel: 14 quasi-static shots, below MIN_STATIC_SAMPLES
    dof = len(fit) - estimators.get(cal.model).N_PARAMS
    assert cal.quality["residual_dof"] == dof >= RESIDUAL_DOF_MIN
    assert cal.quality["small_sample_factor"] == pytest.approx(samples.confidence_factor(dof))
    sigma_hat = math.sqrt(float(np.sum(radial_misfit(cal, fit.mag) ** 2)) / dof)
    held_rms = math.sqrt(float(np.mean(radial_misfit(cal, held.mag) ** 2)))
    assert held_rms <= 2.0 * sigma_hat, (held_rms, sigma_hat)


@pytest.mark.parametrize("n", [10, 16])
def test_a_finished_live_session_on_fewer_than_twenty_samples_gives_calibrates_verdict(n):
    # live refits from the fewest samples any model fits (9), as calibrate does; before, between that and the
    # min/max model's 20 it never ran the pipeline, and a finished source was "refused: None"
    from compasscal.live import LiveOptions, LiveSession
    from compasscal.live.lines import Samples

    class Finished:
        kind, finished, units_source, units = "test", True, "option", "uT"

        def start(self):
            pass

        def stop(self):
            pass

    mag = static_shots(n, 7)
    nan = np.full((n, 3), np.nan)
    session = LiveSession(lambda sink: Finished(), LiveOptions())
    session.ingest(Samples(mag, nan, nan.copy(), "uT"))
    view = session.refit()
    try:
        expected = run_calibration(Recording(mag=mag, units="uT")).calibration
    except FitRefused as exc:
        # the same refusal (its turn-only hint names the source: the live session's, the recording's)
        hint = "; for a vehicle that cannot be tipped over"
        assert view.state == "refused" and view.reason.split(hint)[0] == str(exc).split(hint)[0]
        return
    assert view.state == "good", view.verdict
    assert view.run.calibration.model == expected.model
