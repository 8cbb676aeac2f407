"""A cave-survey instrument's few static shots (issue 20, judging miss (b) magcal_fixture_bh: 24 shots, 14 fitted):
each model's predicted heading error against simulated truth. The instrument as the fixtures measure it: +-3 %
symmetric soft iron (their fitted 24-shot eigenvalues 0.974-1.033), hard iron 1.5x the field, 0.9 % white noise per
axis (magcal_fixture_bh's 14-shot full-fit residual, 0.46 of F = 50.6), an accelerometer with a 0.05 g zero-g offset,
well-spread random attitudes, at 60 deg dip (the fixtures measure 67).

Simulated at each fixture's own attitudes and fitted iron (200 seeds, white noise): the full fit's prediction is
its worst 1-sigma (bh-like: RMS stated 2.78 deg for a true 2.38 x the 1.11 Student-t widening on 5 dof, ab-like 1.41
for 1.24), while a sphere carrying its radial misfit alone stated 2.17 for 4.92 (bh-like; realised > 2x predicted on
71 % of seeds): the richer-fit iron bound (``judge.add_unresolved_iron``) had been gated off above 50 % coverage,
which these shots exceed (ab 64 %, bh 57 %)."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal import run_calibration
from compasscal.core.units import STANDARD_GRAVITY_MPS2 as G
from compasscal.data.recording import Recording
from compasscal.simulation.sensor import field_ned

from test_prediction_fewshots import DIP, F, realised_deg

SHOTS, FITTED = 24, 14
SEEDS = 100
NOISE = 0.009 * F
ACCEL_OFFSET_G, ACCEL_NOISE_G = 0.05, 0.003
#: the fixtures' fitted soft iron (symmetric, eigenvalues) and hard iron (x F)
SOFT_IRON_EIG, HARD_IRON_F = (0.975, 0.995, 1.03), 1.5


def _instrument(seed: int):
    """(R_body_to_ned of the SHOTS shots, distortion D, hard iron o): well-spread random attitudes, the soft iron's
    axes in a random frame, the hard iron in a random direction."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(SHOTS, random_state=rng).as_matrix()
    Q = Rotation.random(random_state=rng).as_matrix()
    D = Q @ np.diag(SOFT_IRON_EIG) @ Q.T
    o = rng.normal(size=3)
    return R, D, HARD_IRON_F * F * o / np.linalg.norm(o)


def _shots(R: np.ndarray, D: np.ndarray, o: np.ndarray, rng) -> Recording:
    """The first FITTED of the shots: magnetometer and accelerometer, fresh noise from ``rng``."""
    b = np.einsum("nji,j->ni", R, field_ned(F, DIP))
    mag = b @ D.T + o + NOISE * rng.normal(size=b.shape)
    offset = rng.normal(size=3)
    accel = G * (-R[:, 2, :] + ACCEL_OFFSET_G * offset / np.linalg.norm(offset)
                 + ACCEL_NOISE_G * rng.normal(size=b.shape))
    return Recording(mag=mag[:FITTED], units="uT", t_s=np.arange(FITTED, dtype=float), accel_mps2=accel[:FITTED])


def _predicted(cal) -> float:
    p = cal.quality.prediction
    return max(p.level, p.tilt30)


def _worst(verdict) -> float:
    p = verdict.quality["predicted_heading_error_deg"]
    return max(p["level"], p["tilt30"])


def test_a_fallback_from_few_shots_carries_the_iron_the_full_fit_bounds():
    # where the full fit on the shots is refused for its precision (auto then falls back to the sphere or axis fit),
    # the simpler fit's prediction with its misfit alone (judge.add_model_misfit) against the same with the richer
    # fit's bound (judge.add_unresolved_iron, which applied below 50 % gate coverage only: these shots cover more):
    # issue 20's target (c), realised <= 2x predicted on >= 80 %, never above 5x, holds with the bound only
    from compasscal import estimators
    from compasscal.pipeline import judge

    limit, static = judge.MAX_HEADING_ERROR_DEG, np.ones(FITTED, dtype=bool)
    alone, bounded = [], []
    for seed in range(SEEDS):
        R, D, o = _instrument(seed)
        rec = _shots(R, D, o, np.random.default_rng(1000 + seed))
        fits = {m: estimators.get(m).fit(rec.mag) for m in ("sphere", "axis", "full")}
        verdicts = {m: judge.judge(f, rec, limit, static) for m, f in fits.items()}
        if not (judge.sound(verdicts["full"]) and verdicts["full"].problems):
            continue
        judge.add_model_misfit(fits, verdicts, limit, {})
        stated = {m: _worst(verdicts[m]) for m in ("sphere", "axis")}
        judge.add_unresolved_iron(fits, verdicts, limit, {})
        for m in ("sphere", "axis"):
            realised = realised_deg(fits[m], D, o)
            alone.append(realised / stated[m])
            bounded.append(realised / _worst(verdicts[m]))
    alone, bounded = np.array(alone), np.array(bounded)
    assert bounded.size >= 40, f"the full fit refused on only {bounded.size // 2} of {SEEDS} seeds: nothing judged"
    assert np.mean(bounded <= 2.0) >= 0.8 and bounded.max() <= 5.0, np.sort(bounded)
    # measured on these seeds (42 with the full fit refused): with the bound 0.99 within 2x, up to 3.4x (median
    # 0.7x: the bound is conservative by the reference's own variance, judge.unresolved_iron_deg); the misfit alone
    # 0.58, up to 5.4x (the sphere's median 2.2x): a prediction this test would catch stating half what it realises
    assert np.mean(alone <= 2.0) < 0.8, np.sort(alone)


@pytest.mark.parametrize("instrument", [7, 8, 9])
def test_the_full_fits_few_shot_prediction_is_not_optimistic(instrument):
    # one instrument, fixed attitudes, fresh noise per seed: the true worst 1-sigma heading error is the RMS over
    # seeds of the realised error per attitude, worst over attitudes (uncertain by 1 / sqrt(2 seeds): 7 %); the
    # prediction's RMS over seeds is that times the Student-t widening on 5 residual dof (samples.confidence_factor,
    # 1.11), its own noise ~3 % (its noise estimate on 5 dof: relative variance 2 / 5 per seed). Measured: 1.00,
    # 1.24, 1.05 of it (the full fit's 2.52 deg on magcal_fixture_bh is no over-statement to correct).
    # Optimism (the side a user pays for: a heading trusted beyond what it is) is held to the Monte-Carlo noise of
    # these seeds, one-sided, 3 standard deviations of the ratio by the stricter of two estimates: the analytic one
    # above (0.077) and a bootstrap of the seeds (both RMSs recomputed per resample; measured 0.073, 0.097, 0.083:
    # it also sees the prediction's spread beyond its noise estimate, 0.32-0.37 of its mean per seed for the 0.32 of
    # 5 dof, and the worst attitude's). The smaller of the two sets the floor, so neither estimate's width can excuse
    # an optimism the other would catch: floors 0.78 / 0.77 / 0.77, a prediction 25 % short fails. Over-prediction costs refusals, not trust: it is held apart to issue 20's factor of 2 (measured
    # ratios 1.00, 1.24, 1.05: instrument 8 over-predicts by 2.4 bootstrap sd, well inside it; a two-sided noise
    # band held that harmless over-statement within 0.05 of failing)
    from compasscal.pipeline.samples import confidence_factor
    from test_prediction_fewshots import GRID, _heading

    seeds = 100
    R, D, o = _instrument(instrument)
    W_true = np.linalg.inv(D)
    errors, predicted = [], []
    for seed in range(seeds):
        cal = run_calibration(_shots(R, D, o, np.random.default_rng(seed)), model="full",
                              max_heading_error_deg=1e3).calibration
        predicted.append(_predicted(cal))
        per_attitude = []
        for yaw, Rg in GRID:
            m = np.einsum("nji,j->ni", Rg, field_ned(F, DIP)) @ D.T + o
            e = np.degrees(_heading(cal.apply(m), yaw, Rg) - _heading((m - o) @ W_true.T, yaw, Rg))
            per_attitude.append((e + 180.0) % 360.0 - 180.0)
        errors.append(np.concatenate(per_attitude))
    sq_errors, sq_predicted = np.square(errors), np.square(predicted)

    def ratio_of(idx: np.ndarray) -> float:
        true_worst = float(np.sqrt(np.mean(sq_errors[idx], axis=0)).max())
        return float(np.sqrt(np.mean(sq_predicted[idx]))) / (confidence_factor(FITTED - 9) * true_worst)

    ratio = ratio_of(np.arange(seeds))
    resample = np.random.default_rng(0)
    boot = np.array([ratio_of(resample.integers(0, seeds, seeds)) for _ in range(1000)])
    analytic_sd = math.hypot(1.0 / math.sqrt(2.0 * seeds), math.sqrt(2.0 / 5.0 / seeds) / 2.0)
    floor = 1.0 - 3.0 * min(analytic_sd, float(np.std(boot)))
    assert ratio >= floor, ("optimistic", ratio, floor)
    assert ratio <= 2.0, ("over-predicts beyond issue 20's 2x", ratio)


def test_the_dip_from_the_fewest_still_shots_keeps_the_prediction():
    # judge.MIN_DIP_STATIC_SAMPLES (set on the judging row magcal_fixture_bh): the dip measured from that few of the
    # shots, each tilted by the accelerometer's offset, moves the worst predicted heading error by its 1 / cos(dip)
    # only; against the same at the true dip: measured 5-95 % 0.94-1.07x at 60 deg (0.92-1.11x at 67), where the
    # assumed span's upper end (75 deg) states 1.93x (1.51x). The median within 4 of its standard errors (~0.005: a
    # ratio's scatter 0.04 over the seeds), and not optimistic by 10 % beyond the 5 % tail (binomial band, 3 sigma)
    from compasscal.estimators import full
    from compasscal.pipeline.judge import MIN_DIP_STATIC_SAMPLES, judge
    from compasscal.quality import figures as quality

    def worst(fit, dip):
        p = quality.predicted_heading_error_deg(fit.matrix, fit.covariance, fit.field_strength, dip)
        return max(p["level"], p["tilt30"])

    static = np.zeros(FITTED, dtype=bool)
    static[:MIN_DIP_STATIC_SAMPLES] = True
    ratios = []
    for seed in range(SEEDS):
        R, D, o = _instrument(seed)
        rec = _shots(R, D, o, np.random.default_rng(5000 + seed))
        fit = full.fit(rec.mag)
        dip = judge(fit, rec, 1e9, static).quality["dip_deg_measured"]
        ratios.append(worst(fit, dip) / worst(fit, DIP))
    ratios = np.array(ratios)
    assert abs(np.median(ratios) - 1.0) < 0.02, np.median(ratios)
    assert np.mean(ratios < 0.9) <= 0.05 + 3.0 * math.sqrt(0.05 * 0.95 / SEEDS), np.sort(ratios)[:10]
