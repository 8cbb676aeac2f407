"""The in-flight fit's predicted heading error, split in its parts (``FlightFit.prediction_parts``), and the iron
model's prediction at the simulated flight's ~19 % attitude coverage (the coverage of dronekit_la_log171 compass 0,
whose refusal rests on that model's prediction) against the truth."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.flight.fit import fit_flight, prepare_samples
from compasscal.flight.workflow import FlightRefused, check_heading_error

from flight_helpers import simulate_flight, simulated_fit


def test_the_parts_add_in_quadrature_to_the_prediction():
    _, _, fit = simulated_fit(3)
    parts = fit.prediction_parts
    assert {"formula", "jackknife"} <= set(parts) and all(np.isfinite(v) and v >= 0 for v in parts.values())
    assert np.isclose(np.sqrt(sum(v * v for v in parts.values())), fit.predicted_heading_error_deg, rtol=1e-9)


def test_the_lag_part_is_counted_where_the_wander_is_left_out():
    # without a wander in the logged yaw the nuisance is left out, and the measured lag's error is counted
    _, _, fit = simulated_fit(3, yaw_wander_deg=0.0)
    assert fit.reference_yaw["used"] is False and "lag" in fit.prediction_parts
    assert np.isclose(np.sqrt(sum(v * v for v in fit.prediction_parts.values())), fit.predicted_heading_error_deg,
                      rtol=1e-9)


def test_the_refusal_names_the_parts():
    _, _, fit = simulated_fit(3)
    with pytest.raises(FlightRefused) as err:
        check_heading_error(fit, 0, 0.0)
    assert err.value.reason["prediction_parts_deg"] == fit.prediction_parts


@functools.lru_cache(maxsize=None)
def _iron_fit(seed: int):
    # no mounting rotation: the iron model (symmetric W) is then the true model class
    log, truth = simulate_flight(seed=seed, mount_deg=0.0)
    samples = prepare_samples(log, 0, signal="current")
    return samples, truth, fit_flight(samples, structure="iron", with_signal=True)


def _level_heading_rms_deg(samples, truth, fit) -> float:
    """RMS over 36 level headings at the flight's mean current (what the prediction is of): the fitted calibration
    applied to noise-free readings, against the true heading."""
    psi = np.radians(np.arange(0, 360, 10))
    b = Rotation.from_rotvec(np.outer(psi, [0, 0, 1])).inv().apply(np.tile(truth.field_ned_ut, (psi.size, 1)))
    s = np.full(psi.size, float(np.mean(samples.signal)))
    cal = fit.apply(truth.readings(b, s), s)
    d = (np.degrees(np.arctan2(cal[:, 1], cal[:, 0]) - np.arctan2(b[:, 1], b[:, 0])) + 180) % 360 - 180
    return float(np.sqrt(np.mean(d ** 2)))


def test_the_iron_prediction_at_a_fifth_of_the_attitudes_holds():
    # the simulated flight occupies 19 % of the 80 coverage cells. Measured on seeds 0-15 (1 deg yaw wander):
    # mean (realised / predicted)^2 0.85, per-seed sd 0.68, every seed within 2x (largest ratio 1.62); with 3 deg
    # of wander 0.86 (1.0 deg roll/pitch noise: 1.01), with the wander nuisance switched off (residual correlation
    # n/n_eff 82-132, dronekit compass 0: 175) 0.58: conservative, not low. The mean over 8 seeds within
    # 1 +- 3 * 0.68 / sqrt(8); a prediction 2x too small (mean ratio^2 x 4) leaves the band. Seeds 0-7 here: 0.72
    # with the plain block jackknife, 0.79 (ratios 0.45-1.60) leverage-corrected (``uncertainty.block_jackknife``)
    ratio2 = []
    for seed in range(8):
        samples, truth, fit = _iron_fit(seed)
        assert fit.structure == "iron" and 0.15 <= fit.coverage <= 0.25
        r = _level_heading_rms_deg(samples, truth, fit) / fit.predicted_heading_error_deg
        assert r <= 2.0, (seed, r)
        ratio2.append(r * r)
    half = 3 * 0.68 / np.sqrt(len(ratio2))
    mean = float(np.mean(ratio2))
    assert 1 - half <= mean <= 1 + half, ratio2
    assert mean * 4 > 1 + half
