"""What the recording measures that the calibration will not remove (issue 20, item 2), against simulated truth:
the residual's structure (a disturbance or a distortion the model lacks) and the residuals' correlation in time."""

import math
from dataclasses import replace

import numpy as np
import pytest

from _support.pipeline_helpers import worst_level_heading_error_deg
from compasscal import run_calibration
from compasscal.geometry.heading import heading_from_rotation
from compasscal.pipeline import prediction
from compasscal.simulation.sensor import simulate

N, DURATION_S, NOISE = 3000, 120.0, 0.3


def structure_tolerance_deg(pred, field_strength: float = 50.0) -> float:
    """3 sigma of the structure estimate where there is none: each window mean of the radial residual keeps
    noise^2 / c (c samples per window), subtracted; what is left scatters by noise^2 / c * sqrt(2 / windows)."""
    c = N / DURATION_S
    windows = pred.residual_structure["windows"]
    var = (NOISE / field_strength) ** 2 / c * math.sqrt(2.0 / windows)
    return math.degrees(math.sqrt(3.0 * var)) / math.cos(math.radians(pred.dip_deg))


def realised_deg(sim, cal, mag) -> float:
    """RMS over 1-s windows of the calibration's heading error against the true field's, its mean removed (as
    benchmarks/real/scoring.py scores a recording)."""
    h = heading_from_rotation(cal.apply(mag), sim.R_body_to_ned).heading_deg
    ref = heading_from_rotation(sim.field_body, sim.R_body_to_ned).heading_deg
    err = (h - ref + 180.0) % 360.0 - 180.0
    err -= np.degrees(np.angle(np.mean(np.exp(1j * np.radians(err)))))
    window = np.floor(sim.recording.t_s / 1.0).astype(int)
    means = np.bincount(window, weights=err) / np.bincount(window)
    return float(np.sqrt(np.mean(means ** 2)))


def disturbed(sim, amplitude_ut: float) -> np.ndarray:
    """The magnetometer with a field disturbance that wanders in every direction over seconds (a vehicle's
    currents, iron passing by), as the sensor sees it: through its distortion."""
    t = sim.recording.t_s
    d_ned = amplitude_ut * np.column_stack([np.sin(2 * np.pi * t / 7.0), np.sin(2 * np.pi * t / 11.0 + 1.0),
                                            np.sin(2 * np.pi * t / 13.0 + 2.0)])
    d_body = np.einsum("nji,nj->ni", sim.R_body_to_ned, d_ned)
    return sim.recording.mag + d_body @ sim.truth.distortion.T


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_model_that_describes_the_data_leaves_no_structure(seed):
    sim = simulate(N, motion="sphere", noise_std=NOISE, duration_s=DURATION_S, seed=seed)
    pred = run_calibration(sim.recording, model="full").calibration.quality.prediction
    assert pred.from_residual_structure is not None
    assert pred.from_residual_structure <= structure_tolerance_deg(pred)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_distortion_the_model_lacks_raises_the_structure_to_cover_it(seed):
    # 8 % scale differences: the sphere model cannot represent them; what they cost is the true heading error
    scales = np.diag([1.08, 0.95, 1.02])
    sim = simulate(N, motion="sphere", noise_std=NOISE, duration_s=DURATION_S, distortion=scales, seed=seed)
    cal = run_calibration(sim.recording, model="sphere", max_heading_error_deg=90.0).calibration
    pred = cal.quality.prediction
    assert pred.from_residual_structure > 5 * structure_tolerance_deg(pred)
    # the structure alone covers the realised error to the target's factor 2 (realised <= 2x predicted)
    realised = realised_deg(sim, cal, sim.recording.mag)
    assert realised <= 2.0 * pred.from_residual_structure
    assert pred.from_residual_structure <= 2.0 * worst_level_heading_error_deg(cal, scales, sim.truth.offset)


@pytest.mark.parametrize("seed", [4, 5])
def test_a_wandering_disturbance_raises_the_structure_to_cover_it(seed):
    sim = simulate(N, motion="sphere", noise_std=NOISE, duration_s=DURATION_S, seed=seed)
    mag = disturbed(sim, amplitude_ut=2.0)
    cal = run_calibration(replace(sim.recording, mag=mag), model="full", max_heading_error_deg=90.0).calibration
    pred = cal.quality.prediction
    realised = realised_deg(sim, cal, mag)
    assert pred.from_residual_structure > 5 * structure_tolerance_deg(pred)
    assert realised <= 2.0 * pred.from_residual_structure
    assert realised <= 2.0 * pred.worst
    # without it the same recording shows none
    clean = run_calibration(sim.recording, model="full").calibration.quality.prediction
    assert clean.from_residual_structure <= structure_tolerance_deg(clean)


def test_white_residuals_carry_every_sample():
    rng = np.random.default_rng(0)
    n = 20000
    W, o, F = np.eye(3), np.zeros(3), 50.0
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    mag = u * (F + rng.normal(scale=0.3, size=(n, 1)))
    meat = prediction.score_meat(mag, o, W, F)
    factor = prediction.correlation_factor(np.eye(12)[:3], meat)
    # the block/sample ratio of a white residual scatters by sqrt(2 / blocks) about 1
    assert np.all(factor <= 1.0 + 4.0 * math.sqrt(2.0 / meat[2]))


def held_readings(n: int, repeat: int, seed: int, field_strength: float) -> np.ndarray:
    """n readings of a unit-matrix, zero-offset sensor in random directions, each held for ``repeat`` samples."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.normal(size=(n // repeat, 3)), repeat, axis=0)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u * (field_strength + np.repeat(rng.normal(scale=0.3, size=(n // repeat, 1)), repeat, axis=0))


@pytest.mark.parametrize("repeat", [5, 10])
def test_residuals_repeated_over_samples_count_once(repeat):
    # each reading held for ``repeat`` samples: the samples carry n / repeat readings' worth of information
    W, o, F = np.eye(3), np.zeros(3), 50.0
    mag = held_readings(20000, repeat, 1, F)
    meat = prediction.score_meat(mag, o, W, F, block=repeat * 4)
    factor = prediction.correlation_factor(np.eye(12)[:3], meat)
    tol = 4.0 * math.sqrt(2.0 / meat[2])
    assert np.all(np.abs(factor / repeat - 1.0) <= tol)


@pytest.mark.parametrize("repeat", [1, 5])
def test_a_long_recordings_sample_measures_the_correlation_of_all_its_rows(repeat):
    # a long recording judged on its representative sample (pipeline.represent): the correlation is summed over the
    # sample's runs of consecutive rows, at the block of all the rows; each reading held ``repeat`` samples leaves
    # n / repeat readings' worth, as on every row, and the runs' seams add no correlation of their own
    from compasscal.data.recording import Recording
    from compasscal.estimators.base import FitResult
    from compasscal.pipeline import represent

    n = 200_000
    W, o, F = np.eye(3), np.zeros(3), 50.0
    rec = Recording(mag=held_readings(n, repeat, 2, F), units="uT")
    fit = FitResult("offsets", o, W, F, n_params=3, n_samples=n, covariance=np.eye(12))
    rows = represent.representative_rows(n)
    _, meat = prediction.measured_parts(rec, fit, True, None, rec.select(rows))
    assert meat is not None and meat[2] == sum(-(-(r.stop - r.start) // prediction.newey_west_block(n))
                                               for r in represent.runs(len(rows)))
    factor = prediction.correlation_factor(np.eye(12)[:3], meat)
    tol = 4.0 * math.sqrt(2.0 / meat[2])
    assert np.all(np.abs(factor / repeat - 1.0) <= tol) if repeat > 1 else np.all(factor <= 1.0 + tol)


def test_the_correlation_widens_the_predicted_part_and_is_stated():
    # white noise plus a slow one that wanders over ~2 s: the lag-1 autocorrelation sees little of the slow part
    # (judge.judge's inflation stays small), the residuals' blocks see more, and the parameter part widens
    sim = simulate(N, motion="sphere", noise_std=NOISE, duration_s=DURATION_S, seed=7)
    rng = np.random.default_rng(7)
    kernel = np.ones(50) / math.sqrt(50)   # 2 s at 25 Hz; per-axis std 0.5 x NOISE
    slow = np.column_stack([np.convolve(rng.normal(scale=0.5 * NOISE, size=N + 49), kernel, "valid")
                            for _ in range(3)])
    cal = run_calibration(replace(sim.recording, mag=sim.recording.mag + slow), model="full").calibration
    pred = cal.quality.prediction
    assert pred.level_from_correlation > 0 and pred.level_correlation_inflation > cal.quality.covariance_inflation
    assert pred.level >= math.hypot(pred.level_from_parameters, pred.level_from_correlation) - 1e-9
