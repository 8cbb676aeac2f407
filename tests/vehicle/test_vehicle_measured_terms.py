"""Turn-only's measured terms on a simulated drive (``simulation.driving``, known truth): the vehicle's tilt that does
not average out over the circles and the car's field changing between circles (``vehicle.measured_terms``).

The realised error is the town drive's level heading error with the calibration fitted on the standing samples and
the circles (the true attitude levels it); the car's soft iron is off, so that no assumed term (the isotropic z
scale) is wrong and the predicted part alone must match."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from compasscal.quality import figures as quality
from compasscal.simulation.driving import DRIVE_SITE, simulate_drive
from compasscal.vehicle import methods, steps
from compasscal.vehicle.prediction import vehicle_prediction

SITE = methods.Site(DRIVE_SITE["lat"], DRIVE_SITE["lon"], DRIVE_SITE["alt_km"], DRIVE_SITE["date"])
SEEDS = 12
#: the mean square of SEEDS draws of a normal error: chi2 with SEEDS degrees of freedom, 0.1 % each side
LO, HI = math.sqrt(chi2.ppf(0.001, SEEDS) / SEEDS), math.sqrt(chi2.ppf(0.999, SEEDS) / SEEDS)


def _level_var(r: methods.MethodResult, names=None) -> float:
    """Mean over yaw of the level heading variance (rad^2) of the predicted part, or of the named terms only."""
    g = quality.heading_error_gradient(r.matrix, r.field_strength, r.dip_deg, 0.0)
    if names is None:
        cov = r.covariance - sum(np.outer(t["delta"], t["delta"]) for t in r.terms.values() if t["kind"] == "assumed")
    else:
        cov = sum((np.outer(t["delta"], t["delta"]) for k, t in r.terms.items() if k.startswith(names)),
                  np.zeros((12, 12)))
    return float(np.mean(np.einsum("ni,ij,nj->n", g, cov, g)))


def _drives(**kw):
    for seed in range(SEEDS):
        d = simulate_drive(seed=seed, car_soft_iron=0.0, **kw)
        r = methods.turn_only(steps.prepare("turn", d.select("standing", "circles")), SITE)
        yield d, r


def _level_errors(d, r) -> np.ndarray:
    """The calibration's level heading error (rad) at 72 headings, noise-free (``level_heading_errors_rad``): the
    town drive adds the readings' own noise, 0.28 deg here, and its grades times the Z offset."""
    return d.level_heading_errors_rad(r.offset, r.matrix)


#: the model exact but for the noise: no slope, body roll or pitch, gyro bias
EXACT = {"lot_slope_deg": 0.0, "roll_deg_per_mps2": 0.0, "pitch_deg_per_mps2": 0.0, "gyro_bias_rad_s": 0.0}


@pytest.mark.parametrize("kw", [EXACT, {}, {"lot_slope_deg": 0.0, "roll_deg_per_mps2": 0.0},
                                {"lot_slope_deg": 5.0, "roll_deg_per_mps2": 1.0}, {"mount_deg": (5.0, 30.0, 10.0)},
                                {"circles": 1, "both_directions": False}, {"both_directions": False}],
                         ids=["model-exact", "default", "flat-stiff", "slope-roll", "tilted-mount", "one-circle",
                              "one-way"])
def test_turn_only_level_prediction_is_not_below_the_level_error(kw):
    # the yaw-RMS level error over the seeds against the predicted part (yaw-mean 1-sigma). Measured over 10 seeds
    # (bench_vehicle's prediction table), realised / predicted: model-exact 0.47, default 0.33, flat-stiff 0.50,
    # slope-roll 0.48, tilted mount 0.30, one circle 0.86, one way (two circles) 1.00 (before vehicle.turn_lot's
    # lot slope and heading-coverage term: 0.48, 0.31, 0.54, 0.33, 0.29, 1.04, 1.37; a fit on heading-balanced
    # samples with the slope but without that term left one way at 2.45; before the gyro axis's floor went to the
    # assumed terms, the pieces' tilts came from the gyro weighted by the yaw turned, the piece tilts left the
    # residuals and a noise-sized spread stopped counting as a field change: 0.05, 0.14, 0.12, 0.21, 0.13, 0.67).
    # Since the steady-rate rule (turn_roll) and before the circles' spread was taken within a direction with the
    # pieces' shared errors in its noise: 0.54, 0.39, 0.37, 0.26, 0.25, 0.49, 0.54; after: 0.81, 0.61, 0.59, 0.49,
    # 0.31, 1.02, 0.79 (the tilted mount's is its parameters and lot-slope terms, not between circles).
    # The ramps into the circles, the sloped lot and the gyro bias leave structure that the fit averages out but the
    # residuals and the circles' spread still show: over-predicted there, never below the error
    real, pred = [], []
    for d, r in _drives(**kw):
        assert r.quality["gravity_info"].get("level_frame_source") == "gyro rotation axis"
        real.append(np.mean(_level_errors(d, r) ** 2))
        pred.append(_level_var(r))
    ratio = math.sqrt(np.mean(real) / np.mean(pred))
    assert ratio < HI, (ratio, HI)


def test_a_drive_without_a_field_change_mostly_shows_none_between_circles(monkeypatch):
    # the centres' spread is the noise's (the model exact): at BETWEEN_CIRCLES_LEVEL a term in that share of the
    # drives, binomial over the seeds (0.1 % above); before, the spread less the noise clipped at zero counted in all.
    # And not less than the noise's: the test statistic (the centres' sum of squares about their mean over what the
    # noise gives it, scaled to its Satterthwaite chi-square) summed over the seeds is chi-square with the summed
    # degrees of freedom, bounded below at 0.1 % (measured 28.6 on 30.4 degrees of freedom); with 12 seeds a flag
    # count has no lower bound (P(none) = 0.95^12 = 0.54), a spread too small (centres pulled together, a noise
    # floor stated too large) would pass the count alone
    from scipy.stats import binom

    from compasscal.vehicle import measured_terms, turn_only
    from compasscal.vehicle.measured_terms import BETWEEN_CIRCLES_LEVEL
    noise_spread, between = measured_terms._noise_spread, turn_only.between_circles
    statistic, dof, last = [], [], []

    def spread_and_noise(*args, **kw):
        out = between(*args, **kw)
        floor, d = last[-1]   # this drive's, from the call above
        X = out["centres"] - out["centres"].mean(axis=0)
        statistic.append(float(np.sum(X ** 2)) * d / (2.0 * floor * (len(X) - 1)))
        dof.append(d)
        return out

    def keep(*args):
        last.append(noise_spread(*args))
        return last[-1]

    monkeypatch.setattr(measured_terms, "_noise_spread", keep)
    monkeypatch.setattr(turn_only, "between_circles", spread_and_noise)
    seen = sum(float(np.abs(r.terms["between_circles_1"]["delta"]).max()) > 0 for _, r in _drives(**EXACT))
    assert seen <= binom.ppf(0.999, SEEDS, BETWEEN_CIRCLES_LEVEL), seen
    assert len(statistic) == SEEDS and sum(statistic) >= chi2.ppf(0.001, sum(dof)), (sum(statistic), sum(dof))


@pytest.mark.parametrize("kw", [{"circle_field_change_uT": 1.0}, {"circle_field_change_uT": 2.0, "circles": 3}],
                         ids=["field-change", "field-change-3"])
def test_turn_only_predicted_part_matches_the_town_error_when_the_field_changes(kw):
    # the town drive gets a change of its own, which the level figure is about: the town's error (its readings'
    # noise, 0.28 deg, small beside it) against the predicted part
    real, pred = [], []
    for d, r in _drives(**kw):
        assert r.quality["gravity_info"].get("level_frame_source") == "gyro rotation axis"
        real.append(np.mean(np.radians(d.heading_errors_deg(r.offset, r.matrix, "town")) ** 2))
        pred.append(_level_var(r))
    ratio = math.sqrt(np.mean(real) / np.mean(pred))
    assert LO < ratio < HI, (ratio, LO, HI)


def test_between_circles_measures_the_cars_field_change():
    # a horizontal change of sd s per axis, drawn per circle: the centres' spread sqrt(trace) is sqrt(2) s; four
    # circles a seed give 3 degrees of freedom per axis, 72 over the seeds (0.1 % each side)
    s_uT = 1.0
    got, sizes = [], []
    for d, r in _drives(circle_field_change_uT=s_uT):
        H = float(np.hypot(*d.field_ned_uT[:2]))
        t = r.terms["between_circles_1"]
        got.append(t["size"] ** 2)
        sizes.append(math.sqrt(2.0) * s_uT / H)
        assert "4 full circles" in t["term"]
        assert vehicle_prediction(r)["level_from_between_circles"] > 0
    dof = 6 * SEEDS
    ratio = math.sqrt(np.mean(got) / np.mean(np.square(sizes)))
    assert math.sqrt(chi2.ppf(0.001, dof) / dof) < ratio < math.sqrt(chi2.ppf(0.999, dof) / dof), ratio
    # without a change the term is what the residual tilt and noise leave: well under the changed one
    quiet = [_level_var(r, "between") for _, r in _drives()]
    changed = [_level_var(r, "between") for _, r in _drives(circle_field_change_uT=s_uT)]
    assert math.sqrt(np.mean(quiet)) < 0.3 * math.sqrt(np.mean(changed))


@pytest.mark.parametrize("kw", [{"circles": 1, "both_directions": False}])
def test_one_circle_takes_the_halves_and_still_matches_without_a_change(kw):
    # fewer than two full circles: the centre of each half circle (the turn's ellipse fixing shape and radius);
    # the level error against the predicted part (20 seeds: 1.00)
    real, pred = [], []
    for d, r in _drives(**kw):
        assert "half circles" in r.terms["between_circles_1"]["term"]
        real.append(np.mean(_level_errors(d, r) ** 2))
        pred.append(_level_var(r))
    ratio = math.sqrt(np.mean(real) / np.mean(pred))
    assert LO < ratio < HI, (ratio, LO, HI)


def test_the_circle_field_change_option_keeps_the_default_drive():
    a, b = simulate_drive(seed=2), simulate_drive(seed=2, circle_field_change_uT=0.0)
    assert np.array_equal(a.recording.mag, b.recording.mag)
    c = simulate_drive(seed=2, circle_field_change_uT=1.0)
    moved = np.linalg.norm(c.recording.mag - a.recording.mag, axis=1)
    assert (moved[a.parts["town"]] > 0).all() and np.ptp(moved[a.parts["circles"]]) > 0


def _laps_reference(h, period):
    """The definition, sample by sample: a new circle once the heading is ``period`` from the last start."""
    lap, start, k = np.zeros(len(h), dtype=int), h[0], 0
    for i, x in enumerate(h):
        if abs(x - start) >= period:
            k, start = k + 1, x
        lap[i] = k
    return lap


def test_laps_follow_the_definition():
    from compasscal.vehicle.measured_terms import _laps
    rng = np.random.default_rng(3)
    # circles right, then left, with a wobbling rate (short and long circles, windows doubling past them)
    h = np.concatenate([np.cumsum(rng.uniform(-0.01, 0.05, 3000)), 150.0 - np.cumsum(rng.uniform(0.0, 0.3, 700))])
    for period in (2 * math.pi, math.pi):
        np.testing.assert_array_equal(_laps(h, period), _laps_reference(h, period))
    assert _laps(h, 2 * math.pi).max() >= 20
    np.testing.assert_array_equal(_laps(np.zeros(5)), np.zeros(5, dtype=int))


def test_the_noise_floor_counts_what_the_pieces_share():
    # known truth for the between-circles test: 4 circles, 2 each way, no change of the field; each circle's own
    # noise, a gyro-bias error moving the two directions opposite ways and each direction's own axis error, as
    # ``_pieces`` states them. The spread within a direction flags a change at BETWEEN_CIRCLES_LEVEL; the plain test
    # (own noise only, across the directions) flags it in most drives, as on the simulated drives before
    from scipy.stats import binom

    from compasscal.vehicle.measured_terms import BETWEEN_CIRCLES_LEVEL, _chi2_upper, _noise_spread
    rng = np.random.default_rng(11)
    n_draws, own, bias, axis = 4000, 0.008 ** 2, 0.03 ** 2, 0.015 ** 2
    dirs = np.array([1, 1, -1, -1])
    shared = bias * np.outer(dirs, dirs) + axis * (np.outer(dirs == 1, dirs == 1) + np.outer(dirs == -1, dirs == -1))
    L = np.linalg.cholesky(np.diag(np.full(4, own)) + shared)
    flagged = {"within": 0, "across": 0, "plain": 0}
    for _ in range(n_draws):
        c = L @ rng.normal(size=(4, 2))
        for name, groups in (("within", dirs), ("across", np.zeros(4, dtype=int))):
            X = c.copy()
            for g in np.unique(groups):
                X[groups == g] -= X[groups == g].mean(axis=0)
            floor, dof = _noise_spread(np.full(4, own), shared, groups)
            dof_c = 4 - np.unique(groups).size
            flagged[name] += float(np.sum(X ** 2)) > _chi2_upper(dof) * floor * dof_c * 2.0 / dof
        flagged["plain"] += float(np.sum((c - c.mean(axis=0)) ** 2)) > _chi2_upper(6) * own
    lo, hi = binom.ppf([0.001, 0.999], n_draws, BETWEEN_CIRCLES_LEVEL)
    assert lo <= flagged["within"] <= hi, flagged
    # across the directions the Satterthwaite match is approximate (a dominant shared error: few effective degrees
    # of freedom): within a factor 1.5 of the level
    assert BETWEEN_CIRCLES_LEVEL / 1.5 * n_draws < flagged["across"] < 1.5 * BETWEEN_CIRCLES_LEVEL * n_draws, flagged
    assert flagged["plain"] > 0.5 * n_draws, flagged


@pytest.mark.parametrize("kw,before", [({}, 2.21), ({"lot_slope_deg": 0.0, "roll_deg_per_mps2": 0.0}, 2.31),
                                       ({"lot_slope_deg": 5.0, "roll_deg_per_mps2": 1.0}, 3.45)],
                         ids=["default", "flat-stiff", "slope-roll"])
def test_circles_both_ways_without_a_field_change_count_less_than_before_the_shared_floor(kw, before):
    # circles both ways, each direction's readings moved by its own measured axis (turn_roll): the difference between
    # the directions is mostly that axis's error, not the car's field. The term's RMS against the realised level
    # error over these 12 seeds, with the noise floor counting what the pieces share: 1.65 / 1.75 / 3.0 (default,
    # flat-stiff, slope-roll); with their own noise only (before): 2.21 / 2.31 / 3.45. Still over-stated (the safe
    # side, stated in ``between_circles``): taken within a direction it was 1.0-1.1 but blind to a change at the
    # switch of direction (the next test). The bound: the figures before the floor
    bc, real = [], []
    for d, r in _drives(**kw):
        bc.append(_level_var(r, "between"))
        real.append(np.mean(_level_errors(d, r) ** 2))
    assert math.sqrt(np.mean(bc) / np.mean(real)) < before, (math.sqrt(np.mean(bc)), math.sqrt(np.mean(real)))


def test_a_field_step_at_the_switch_of_direction_is_predicted():
    # the car's field steps by 1.5 uT at the stop between the right and the left circles (a door, a fan): realised
    # 1.44-1.53 deg on seeds 0-5; taken within a direction the term had predicted 0.63-0.70 (realised 2.2-2.4x it).
    # The predicted level error must not be under the realised by more than the band of 6 seeds (chi2, 0.1 %)
    lo = math.sqrt(chi2.ppf(0.001, 6) / 6)
    pred, real = [], []
    for seed in range(6):
        d = simulate_drive(seed=seed, car_soft_iron=0.0, switch_field_step_uT=1.5)
        r = methods.turn_only(steps.prepare("turn", d.select("standing", "circles")), SITE)
        pred.append(vehicle_prediction(r)["level"] ** 2)
        real.append(np.mean(np.degrees(_level_errors(d, r)) ** 2))
    assert math.sqrt(np.mean(real) / np.mean(pred)) < 1.0 / lo, (np.sqrt(pred), np.sqrt(real))


def test_the_switch_step_option_keeps_the_default_drive():
    a, b = simulate_drive(seed=2), simulate_drive(seed=2, switch_field_step_uT=1.0)
    moved = np.linalg.norm(b.recording.mag - a.recording.mag, axis=1)
    np.testing.assert_allclose(moved[a.parts["town"] | a.parts["standing"]], 0.0)
    assert np.isclose(moved.max(), 1.0) and 0 < (moved > 0).mean() < 1
