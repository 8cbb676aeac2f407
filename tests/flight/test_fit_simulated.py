"""The in-flight fit on simulated flights with a fixed seed: truth recovered within the noise-derived uncertainty."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.core.errors import FitRefused
from compasscal.flight.fit import fit_flight, prepare_samples

from flight_helpers import simulate_flight, simulated_fit


def _level_heading(field_body, attitude):
    e = attitude.as_euler("ZYX")
    level = Rotation.from_euler("ZYX", np.column_stack([np.zeros(len(e)), e[:, 1], e[:, 2]])).apply(field_body)
    return np.degrees(np.arctan2(-level[:, 1], level[:, 0]))


def _heading_rms_deg(truth, fit) -> float:
    """RMS over the flight of the level heading error of the fit applied to the noise-free readings."""
    clean = truth.readings(truth.true_field_body_ut, truth.current_a)
    err = _level_heading(fit.apply(clean, truth.current_a), truth.true_attitude) \
        - _level_heading(truth.true_field_body_ut, truth.true_attitude)
    return float(np.sqrt(np.mean(((err + 180) % 360 - 180) ** 2)))


@pytest.mark.parametrize("seed", [3, 11])
def test_truth_within_covariance(seed):
    log, truth, fit = simulated_fit(seed)
    assert fit.structure == "rotation" and fit.with_signal and fit.signal_name == "current"
    # offsets within 4 standard deviations of the fit's own (jackknife) covariance, per axis
    std = np.sqrt(np.diag(fit.covariance)[:3])
    assert np.all(np.abs(fit.offset - truth.offset_ut) <= 4 * std), (fit.offset - truth.offset_ut, std)
    assert np.all(np.abs(fit.coefficients - truth.coefficients_ut_per_a) <= 4 * fit.coefficient_std + 1e-3)
    # W to 0.2 % (an error that size moves the heading by < 0.12 deg); its stated std is of that size too
    assert np.abs(fit.W - truth.W).max() <= 2e-3
    assert np.sqrt(np.diag(fit.covariance)[3:]).max() <= 2e-3
    # the mounting rotation is found (2-4 deg), the targets are met
    assert abs(fit.rotation_deg - truth.mount_rotation_deg) < 0.5
    assert np.linalg.norm(fit.offset - truth.offset_ut) <= 0.6
    rel = np.linalg.norm(fit.coefficients - truth.coefficients_ut_per_a) / np.linalg.norm(truth.coefficients_ut_per_a)
    assert rel <= 0.05


#: the first eight benchmark-scenario seeds (3, 5 and 6 shared with the tests here, their fits cached)
PREDICTION_SEEDS = tuple(range(8))


def test_heading_error_within_target_and_prediction():
    ratio2 = []
    for seed in PREDICTION_SEEDS:
        log, truth, fit = simulated_fit(seed)
        rms = _heading_rms_deg(truth, fit)
        assert rms <= 0.35, (seed, rms)          # the heading target, every seed
        ratio2.append((rms / fit.predicted_heading_error_deg) ** 2)
    # the prediction is the expected RMS heading error: E[rms^2 / predicted^2] = 1 on an honest one. Per seed the
    # ratio^2 spreads with sd 0.61 (seeds 0-15 without 10 and 14, measured), so the mean over 8 seeds lies within
    # 1 +- 3 * 0.61 / sqrt(8) = [0.35, 1.65]; measured 1.14 (per-seed ratios 0.50-1.44) with the leverage-corrected
    # jackknife (``uncertainty.block_jackknife``), 1.06 (0.48-1.42) with the plain one. A prediction 2x too large
    # (mean ratio^2 / 4) or too small (4x) leaves the band, checked on these same seeds
    lo, hi = 1 - 3 * 0.61 / np.sqrt(len(ratio2)), 1 + 3 * 0.61 / np.sqrt(len(ratio2))
    mean = float(np.mean(ratio2))
    assert lo <= mean <= hi, (mean, ratio2)
    assert mean / 4 < lo and mean * 4 > hi


def test_prediction_holds_where_the_wander_is_left_out():
    # without a wander in the logged yaw the nuisance is left out (``wander_kept``), and with it the knots that took
    # up the lag's error: an error of the lag found turns the expected field by lag error x yaw rate, whose mean
    # (the flight turns one way, ~3.6 deg/s) the mounting rotation about z takes in. Left out of the prediction
    # (the lag's jackknife error, or where the lag is unresolved the derivative match's estimate and error) the
    # mean ratio^2 on seeds 0-7 was 1.94 (seed 3, true lag 4.3 ms unresolved and fitted at 0: 5.2), and 1.15 with
    # each seed fitted at its true lag (measured); with it 1.44 (per seed 0.57-3.16) with the leverage-corrected
    # jackknife, 1.30 with the plain one (per seed 0.48-2.92, sd 0.73). The band as above
    ratio2 = []
    for seed in PREDICTION_SEEDS:
        log, truth, fit = simulated_fit(seed, yaw_wander_deg=0.0)
        assert fit.reference_yaw["used"] is False
        ratio2.append((_heading_rms_deg(truth, fit) / fit.predicted_heading_error_deg) ** 2)
    half = 3 * 0.61 / np.sqrt(len(ratio2))
    assert 1 - half <= float(np.mean(ratio2)) <= 1 + half, ratio2


@pytest.mark.parametrize("seed", [10, 14])
def test_heading_target_on_the_yaw_wander_seeds(seed):
    # of seeds 0-15 these carry the largest mean error of the logged yaw over the flight (+0.66 / -0.66 deg). The
    # yaw-wander fit was left out there: its held-back blocks, scored against the logged yaw, lost to the fit without
    # it, which takes that mean in as a rotation about z that every block shares (0.70 / 0.71 deg RMS heading, mean
    # bias +0.60 / -0.63, predicted 0.34 / 0.33). Scored with the mean yaw error its training blocks found, the
    # wander fit is kept (all 16 seeds; worst 0.043 deg) and the prediction holds per seed (within 1 + 3 * 0.61 of
    # rms^2 / predicted^2, the per-seed sd above)
    log, truth, fit = simulated_fit(seed)
    assert fit.reference_yaw.get("used", True), fit.notes
    rms = _heading_rms_deg(truth, fit)
    assert rms <= 0.35, (seed, rms, fit.predicted_heading_error_deg)
    assert (rms / fit.predicted_heading_error_deg) ** 2 <= 1 + 3 * 0.61, (rms, fit.predicted_heading_error_deg)


@pytest.mark.parametrize("seed", range(4))
def test_wander_left_out_where_the_logged_yaw_does_not_wander(seed):
    # without a wander in the logged yaw the nuisance lowers the held-back residual by nothing (with / without
    # 0.9999-1.0009 on seeds 0-7): it is not kept (``wander_kept``), and the note says why
    log, truth, fit = simulated_fit(seed, yaw_wander_deg=0.0)
    assert fit.reference_yaw["used"] is False
    assert any("wander is not modelled" in n for n in fit.notes), fit.notes
    assert _heading_rms_deg(truth, fit) <= 0.35


def test_leaving_the_wander_out_lowers_the_heading_error_without_wander(monkeypatch):
    # the truth: with no wander in the logged yaw, the nuisance only adds variance (its knots take up what turns
    # within a knot interval would tell the calibration). Kept regardless (the rule before ``wander_kept``: unless
    # more than 1 % worse) the heading RMS on seeds 0-3 was 0.027 / 0.015 / 0.049 / 0.032 deg, left out 0.013 /
    # 0.008 / 0.013 / 0.024 (measured); per seed the spread is about the predicted ~0.01 deg, so the means over
    # four seeds (0.031 vs 0.015) differ by several times their standard error
    import compasscal.flight.fit as flight_fit
    flights = [simulate_flight(seed=s, yaw_wander_deg=0.0) for s in range(4)]
    left_out = [_heading_rms_deg(truth, fit_flight(prepare_samples(log, 0))) for log, truth in flights]
    monkeypatch.setattr(flight_fit, "wander_kept", lambda with_wander, without: True)
    kept = [_heading_rms_deg(truth, fit_flight(prepare_samples(log, 0))) for log, truth in flights]
    assert np.mean(left_out) < 0.75 * np.mean(kept), (left_out, kept)


def test_models_compared_on_held_back_blocks():
    _, _, fit = simulated_fit(3)
    names = {(sc.structure, sc.with_signal) for sc in fit.scores}
    assert names == {(st, ws) for st in ("offsets", "scale", "iron", "rotation") for ws in (False, True)}
    by = {(sc.structure, sc.with_signal): sc.heldout_rms for sc in fit.scores}
    # the true model (rotation + current) predicts held-back blocks best; without the current term much worse
    assert by[("rotation", True)] == min(by.values())
    assert by[("rotation", False)] > 3 * by[("rotation", True)]


def test_hover_collinear_current_refused_when_required_and_dropped_otherwise():
    log, _ = simulate_flight(seed=2, duration_s=300.0, hover_only=True)
    samples = prepare_samples(log, 0)
    with pytest.raises(FitRefused, match=r"collinear.*fly with varying throttle"):
        fit_flight(samples, with_signal=True)
    fit = fit_flight(samples)
    assert not fit.with_signal
    assert any("collinear" in n for n in fit.notes)
    # a level hover cannot tell iron from offsets: those models are reported undetermined
    assert not any(sc.determined for sc in fit.scores if sc.structure in ("iron", "rotation"))


def test_no_turns_refused():
    log, _ = simulate_flight(seed=2, duration_s=120.0, hover_only=True, hover_yaw_turns=False)
    with pytest.raises(FitRefused, match="barely turned.*yaw turns"):
        fit_flight(prepare_samples(log, 0))


@functools.lru_cache(maxsize=None)
def _agile_fit(seed):
    log, truth = simulate_flight(seed=seed, duration_s=300.0, lag_s=0.04, agility=6.0)
    samples = prepare_samples(log, 0)
    return samples, fit_flight(samples)


def test_lag_estimated_on_agile_flight():
    _, fit = _agile_fit(4)
    assert fit.lag["estimated"] and fit.lag["determined"]


def test_lag_accurate_on_agile_flight():
    # issue 20: against a lag-free calibration (which absorbs part of the lag) the derivative match found 35.7 ms
    # here for a true 40 (seeds 4, 0, 1, 2: 35.7, 35.6, 33.6, 32.4 ms, 3.3-5.8 SE low); refitted at the lag it finds
    # and the residual chooser's interpolation artefact corrected (flight/lag.py), 40.3 ms (seeds 0-15: mean error
    # -0.03 SE, rms 0.87 SE). Tolerances from the fit and the flight instead of a fixed 10 ms: the error within 3 of
    # the fit's own jackknife standard errors, and its heading cost at this flight's turn rates within the 0.1 deg
    # the benchmark flights' lag test below allows (a third of the 0.35 deg heading target)
    from compasscal.flight.lag import lag_heading_error_deg

    samples, fit = _agile_fit(4)
    assert abs(fit.lag_s - 0.04) <= 3 * fit.lag["std_s"], (fit.lag_s, fit.lag["std_s"])
    assert lag_heading_error_deg(samples, fit.lag_s - 0.04) <= 0.1, fit.lag_s


@pytest.mark.parametrize("seed", [3, 6, 11])
def test_lag_on_the_benchmark_flights_against_the_truth(seed):
    # the benchmark's own scenario (true lag 0-50 ms; issue 20: the estimate was 0 ms on every one), the seeds
    # test_flight_meaning's lag test leaves out: small lags left unresolved (3: 4 ms, 11: 6 ms) and the worst
    # estimate (6: 14 ms for 27). The lag error costs at most 0.1 deg of heading at the flight's turn rates (under a
    # third of the 0.35 deg heading target; seeds 0-7 measured 0.007-0.077 deg), and a lag whose heading cost
    # exceeds that is resolved, not returned as 0
    from compasscal.flight.lag import lag_heading_error_deg

    log, truth, fit = simulated_fit(seed)
    samples = prepare_samples(log, 0)
    assert lag_heading_error_deg(samples, fit.lag_s - truth.lag_s) <= 0.1, (fit.lag_s, truth.lag_s)
    if lag_heading_error_deg(samples, truth.lag_s) > 0.1:
        assert fit.lag["estimated"] and fit.lag_s > 0.5 * truth.lag_s


def test_disturbed_segment_left_out():
    log, truth = simulate_flight(seed=6, duration_s=300.0)
    mag = log.mags[0]
    t = mag.t_s
    hit = (t > 100) & (t < 110)
    mag.field[hit] += np.array([30.0, -20.0, 10.0])   # a magnet near the compass for 10 s
    fit = fit_flight(prepare_samples(log, 0))
    assert any("disturbed" in n for n in fit.notes)
    assert np.linalg.norm(fit.offset - truth.offset_ut) <= 0.6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_huber_weights_protect_against_clustered_bursts(seed, monkeypatch):
    """1 % of a 300-s flight's readings hit in 0.4-s bursts of 15 uT rms, all inside one 20-s stretch (each burst
    shorter than the disturbed-segment filter's 2-s median, so it stays in): the Huber weights, on whatever the
    residual's kurtosis (a rule switching them off there, reverted, missed exactly this case: the jackknife
    error of the kurtosis grows with a tail clustered in time), keep the offsets within 4 of the fit's own
    standard deviations per axis, and their error under half that of the same fit with plain least squares
    (HUBER_K beyond every residual). Measured: Huber 0.45 / 0.64 / 0.02 uT, plain 1.15 / 1.99 / 0.78."""
    from compasscal.flight import scoring

    log, truth = simulate_flight(seed=seed, duration_s=300.0)
    mag = log.mags[0]
    n = mag.t_s.size
    rng = np.random.default_rng(100 + seed)
    rate = (n - 1) / (mag.t_s[-1] - mag.t_s[0])
    width = max(1, int(0.4 * rate))
    start = rng.integers(0, n - int(20 * rate))
    for a in start + rng.choice(int(20 * rate) - width, max(1, (n // 100) // width), replace=False):
        mag.field[a:a + width] += rng.normal(0.0, 15.0 / np.sqrt(3), (width, 3))
    huber = fit_flight(prepare_samples(log, 0))
    monkeypatch.setattr(scoring, "HUBER_K", 1e9)   # a threshold no residual reaches: every weight 1
    plain = fit_flight(prepare_samples(log, 0))
    err = huber.offset - truth.offset_ut
    std = np.sqrt(np.diag(huber.covariance)[:3])
    assert np.all(np.abs(err) <= 4 * std), (err, std)
    assert np.linalg.norm(err) < 0.5 * np.linalg.norm(plain.offset - truth.offset_ut)


def test_the_choice_is_on_the_plain_held_back_residual():
    # where the Huber and the plain held-back residual rank two models apart, the plain one (MAGFit's measure,
    # which the benchmark scores every method by) decides; a richer model must still beat the simpler by 1 %
    from compasscal.flight.choice import SIMPLER_WITHIN, ModelScore, choose

    simple = ModelScore("offsets", False, 17.4, 15.0, True, heldout_plain=19.2)
    rich = ModelScore("scale", False, 17.3, 14.9, True, heldout_plain=19.9)
    assert choose([simple, rich]) is simple
    better = ModelScore("scale", False, 17.5, 14.9, True, heldout_plain=19.2 / (1 + 2 * SIMPLER_WITHIN))
    assert choose([simple, better]) is better
    close = ModelScore("scale", False, 10.0, 9.0, True, heldout_plain=19.2 / (1 + 0.5 * SIMPLER_WITHIN))
    assert choose([simple, close]) is simple


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lag_within_its_standard_error_on_more_agile_flights(seed):
    # the other seeds the bias was measured on (35.6, 33.6, 32.4 ms, 4.2-5.8 SE low); now 40.1, 38.0, 36.8 ms with SE
    # 1.2-1.3 ms: the truth within 3 of the fit's own standard errors (seeds 0-15: 15 of 16 within 2)
    _, fit = _agile_fit(seed)
    assert fit.lag["method"] == "derivative"
    assert abs(fit.lag_s - 0.04) <= 3 * fit.lag["std_s"], (fit.lag_s, fit.lag["std_s"])


def test_the_refit_and_the_chooser_remove_the_bias(monkeypatch):
    # each part is needed: without the refit at the lag found the derivative match keeps the lag-free calibration's
    # bias (35.7 ms), and without the interpolation noise added back the chooser takes the residual search's
    # candidate (31.8 ms: lags halfway between two attitude samples leave the smaller residual)
    from compasscal.flight import lag as flight_lag

    samples, fit = _agile_fit(4)
    se = fit.lag["std_s"]
    assert abs(fit.lag["candidates_s"]["derivative"] - 0.04) <= 3 * se
    assert fit.lag["candidates_s"]["residual"] < 0.04 - 3 * se
    with monkeypatch.context() as m:
        m.setattr(flight_lag, "LAG_REFITS", 0)
        once = fit_flight(samples)
    assert once.lag["candidates_s"]["derivative"] < 0.04 - 2 * se, once.lag
    monkeypatch.setattr(flight_lag, "white_noise_variance", lambda t, v: 0.0)
    uncorrected = fit_flight(samples)
    assert uncorrected.lag["method"] == "residual" and uncorrected.lag_s < 0.04 - 3 * se, uncorrected.lag


def test_the_refits_window_finds_what_the_whole_grid_does(monkeypatch):
    # the refits search +-LAG_REFIT_HALF_WIDTH grid steps about the lag found (a quarter of the cost), at the whole
    # grid's instants: where no minimum falls on the window's edge, the same lag and standard error as refits over
    # the whole grid (the same squares at the same lags)
    from compasscal.flight import lag as flight_lag

    samples, fit = _agile_fit(4)
    monkeypatch.setattr(flight_lag, "LAG_REFIT_HALF_WIDTH", flight_lag.LAG_GRID_S.size)
    whole = fit_flight(samples)
    assert whole.lag_s == pytest.approx(fit.lag_s, abs=1e-12)
    assert whole.lag["std_s"] == pytest.approx(fit.lag["std_s"], abs=1e-12)
