"""Isolated static shots with an uncalibrated accelerometer (issue 20: magcal_fixture_ab, a cave-survey instrument's
24 shots): every still shot is quasi-static once the accelerometer's own sphere is fitted, a moving one is not, and
nothing changes for a recording with a gyro or a continuous log (``data.shots``)."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.core.units import STANDARD_GRAVITY_MPS2 as G
from compasscal.data.preprocess import (ACCEL_SCALE_TOLERANCE, STATIC_ACCEL_TOLERANCE, quasi_static_mask,
                                        recording_gravity)
from compasscal.data.recording import Recording
from compasscal.data.shots import SHOT_ACCEL_OFFSET_MAX, accel_sphere, is_shots
from compasscal.io import read_recording
from _support.shared_data import shared_data

#: the simulated instrument's accelerometer: zero-g offset (g) and axis scales, as large as magcal_fixture_ab's
#: (offset 0.052 g) and within a MEMS part's datasheet; white noise of an averaged shot (g per axis)
OFFSET_G, SCALE, NOISE_G = np.array([0.03, -0.035, 0.03]), np.array([1.015, 0.99, 1.005]), 0.002


def shots(seed: int, n: int = 24, offset_g=OFFSET_G, period_s: float | None = 1.0, gyro: bool = False):
    """``n`` still shots at independent random attitudes; returns the recording and the true down directions."""
    rng = np.random.default_rng(seed)
    down = Rotation.random(n, random_state=rng).as_matrix()[:, 2, :]   # NED down in body axes, one per shot
    accel = G * (SCALE * -down + offset_g + NOISE_G * rng.normal(size=(n, 3)))
    t = None if period_s is None else period_s * np.arange(n, dtype=float)
    return Recording(mag=rng.normal(size=(n, 3)), units="uT", t_s=t, accel_mps2=accel,
                     gyro_rad_s=np.zeros((n, 3)) if gyro else None), down


def magnitude_rule(rec: Recording) -> np.ndarray:
    """The quasi-static test every recording that is not shots gets: |a| within the tolerance of its own g (rate
    below the gyro limit, where a gyro is, here zero)."""
    norm = np.linalg.norm(rec.accel_mps2, axis=1)
    g = recording_gravity(rec)
    return np.abs(norm - g) <= STATIC_ACCEL_TOLERANCE * g


@pytest.mark.parametrize("seed", range(10))
def test_every_still_shot_of_an_uncalibrated_accelerometer_is_quasi_static(seed):
    rec, _ = shots(seed)
    assert is_shots(rec, np.ones(len(rec), dtype=bool))
    assert quasi_static_mask(rec).all()
    # what the magnitude rule alone kept: the offset moves |a| by up to |OFFSET_G| = 5.5 % with attitude
    assert magnitude_rule(rec).sum() < len(rec)


def test_the_accelerometer_sphere_recovers_a_known_offset_and_scale():
    # a common scale k and an offset: the sphere is exact; its centre's error per axis is about the radial noise
    # over sqrt(n / 3) for directions over the sphere, so within 5 of those on every seed
    n, k = 24, 1.02
    tol = 5 * NOISE_G * math.sqrt(3 / n)
    for seed in range(20):
        rng = np.random.default_rng(seed)
        down = Rotation.random(n, random_state=rng).as_matrix()[:, 2, :]
        centre, radius = accel_sphere(k * -down + OFFSET_G + NOISE_G * rng.normal(size=(n, 3)))
        assert np.all(np.abs(centre - OFFSET_G) <= tol), (seed, centre)
        assert abs(radius - k) <= tol, (seed, radius)


@pytest.mark.parametrize("seed", range(10))
def test_a_shot_taken_while_moving_is_not_quasi_static(seed):
    # three shots with 3x the tolerance of acceleration along gravity (the sensor jerked as the button was pressed)
    rec, down = shots(seed)
    accel = rec.accel_mps2.copy()
    moving = np.array([3, 11, 17])
    accel[moving] += np.array([-1.0, 1.0, -1.0])[:, None] * 3 * STATIC_ACCEL_TOLERANCE * G * down[moving]
    mask = quasi_static_mask(dataclasses.replace(rec, accel_mps2=accel))
    assert not mask[moving].any()
    assert mask[np.setdiff1d(np.arange(len(rec)), moving)].all()


def test_with_a_gyro_or_at_a_logger_rate_the_magnitude_rule_is_unchanged():
    for rec in (shots(0, gyro=True)[0], shots(0, period_s=0.02)[0]):
        assert not is_shots(rec, np.ones(len(rec), dtype=bool))
        assert np.array_equal(quasi_static_mask(rec), magnitude_rule(rec))


def test_a_continuous_log_without_time_or_gyro_keeps_the_magnitude_rule():
    # ckexplorer-like: no time stamps, no gyro, the attitude turning smoothly (1 deg a row, well under SHOT_STEP_DEG)
    n = 400
    angle = np.radians(np.arange(n) * 1.0)
    down = np.column_stack([np.sin(angle), 0.3 * np.sin(0.37 * angle), np.cos(angle)])
    down /= np.linalg.norm(down, axis=1)[:, None]
    rng = np.random.default_rng(1)
    accel = G * (SCALE * -down + OFFSET_G + NOISE_G * rng.normal(size=(n, 3)))
    rec = Recording(mag=rng.normal(size=(n, 3)), units="uT", accel_mps2=accel)
    assert not is_shots(rec, np.ones(n, dtype=bool))
    assert np.array_equal(quasi_static_mask(rec), magnitude_rule(rec))


def test_a_sphere_that_is_no_accelerometer_calibration_is_not_trusted():
    # an offset of 3x SHOT_ACCEL_OFFSET_MAX, or accelerations read in the wrong unit (a scale beyond
    # ACCEL_SCALE_TOLERANCE): the magnitude rule decides
    far, _ = shots(2, offset_g=np.array([3 * SHOT_ACCEL_OFFSET_MAX, 0.0, 0.0]))
    scaled, _ = shots(2)
    scaled = dataclasses.replace(scaled, accel_mps2=scaled.accel_mps2 * (1 + 2 * ACCEL_SCALE_TOLERANCE))
    for rec in (far, scaled):
        assert is_shots(rec, np.ones(len(rec), dtype=bool))
        assert np.array_equal(quasi_static_mask(rec), magnitude_rule(rec))


def test_the_tuning_fixture_s_shots_are_all_quasi_static():
    # magcal_fixture_ab (tuning set): |a| spans 0.96-1.05 g over 24 still shots, so the magnitude rule kept 8; about
    # the accelerometer's own sphere it scatters by 0.27 %, far inside STATIC_ACCEL_TOLERANCE. bench_real scores the
    # held-back 10 (the last 40 %) by the dip's scatter over their quasi-static samples
    rec = read_recording(shared_data("real/magcal_fixture_ab.csv"))
    every = np.ones(len(rec), dtype=bool)
    assert is_shots(rec, every)
    centre, radius = accel_sphere(rec.accel_mps2)
    residual = np.linalg.norm(rec.accel_mps2 - centre, axis=1) / radius - 1
    assert np.max(np.abs(residual)) < STATIC_ACCEL_TOLERANCE / 2
    assert magnitude_rule(rec).sum() == 8
    assert quasi_static_mask(rec).all()
    held = rec.select(np.arange(len(rec)) >= round(0.6 * len(rec)))
    assert quasi_static_mask(held).all()
