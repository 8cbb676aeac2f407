"""The simulator's recordings agree with the truth it writes and with physics."""

import json

import numpy as np
import pytest

from compasscal.quality import figures as quality
from compasscal.core.errors import InputError
from compasscal.simulation import (PAPER_DIP_DEG, PAPER_OFFSET_COUNTS, PAPER_SCALE_COUNTS, body_rate, field_ned, scenario,
                                   simulate, tilt_per_axis_deg)
from compasscal.cli.main import main
from compasscal.io.csv import read_csv
from compasscal.geometry.rotations import R_body_to_ned_from_euler
from compasscal.core.units import STANDARD_GRAVITY_MPS2


def test_noise_free_readings_are_the_error_model_exactly():
    sim = simulate(500, motion="sphere", noise_std=0.0, accel_noise_mps2=0.0, seed=1)
    t = sim.truth
    np.testing.assert_allclose(sim.recording.mag, sim.field_body @ t.distortion.T + t.offset, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(t.calibration().apply(sim.recording.mag), axis=1), t.field_strength,
                               rtol=1e-12)
    # specific force: f = R^T (0, 0, -g), i.e. (0, 0, -g) when level
    expected = np.einsum("nji,j->ni", sim.R_body_to_ned, [0.0, 0.0, -STANDARD_GRAVITY_MPS2])
    np.testing.assert_allclose(sim.recording.accel_mps2, expected, atol=1e-12)
    # the dip: angle between the body field and gravity
    down = -sim.recording.accel_mps2 / STANDARD_GRAVITY_MPS2
    sin_dip = np.einsum("ij,ij->i", sim.field_body, down) / t.field_strength
    np.testing.assert_allclose(np.degrees(np.arcsin(sin_dip)), t.dip_deg, atol=1e-9)


def test_gyro_is_the_body_rate_of_the_attitude():
    n, rate_dps = 2000, 30.0
    yaw = np.radians(rate_dps) * np.arange(n) / 100.0
    R = R_body_to_ned_from_euler(yaw, np.zeros(n), np.zeros(n))
    w = body_rate(R, 0.01)
    # central differences of R give sin(w dt) / dt: relative error (w dt)^2 / 6 = 4.6e-6 here
    omega = np.radians(rate_dps)
    np.testing.assert_allclose(w[1:-1], np.tile([0.0, 0.0, omega], (n - 2, 1)), atol=omega * (omega * 0.01) ** 2 / 5)
    sim = simulate(3000, motion="turn", turn_deg=720.0, wobble_deg=0.0, gyro_noise_rad_s=0.0, seed=2)
    total_turn = np.degrees(np.sum(sim.recording.gyro_rad_s[:, 2]) * np.mean(np.diff(sim.recording.t_s)))
    assert abs(total_turn - 720.0) < 1.0


def test_paper_scenario_is_the_papers_compass():
    sim = scenario("paper", seed=0)
    t = sim.truth
    assert sim.recording.units == "counts"
    np.testing.assert_array_equal(t.offset, PAPER_OFFSET_COUNTS)
    np.testing.assert_array_equal(np.diag(t.distortion), PAPER_SCALE_COUNTS)
    assert t.dip_deg == PAPER_DIP_DEG and abs(PAPER_DIP_DEG - 59.5167) < 1e-4
    high, low = sim.recording.mag.max(axis=0), sim.recording.mag.min(axis=0)
    # the full rotation reaches every axis' extremes to within the noise and the sampling of the path
    np.testing.assert_allclose((high + low) / 2, PAPER_OFFSET_COUNTS, atol=6.0)
    np.testing.assert_allclose((high - low) / 2, PAPER_SCALE_COUNTS, rtol=0.02)


def test_truth_json_round_trip():
    truth = simulate(100, seed=3).truth
    data = json.loads(json.dumps(truth.to_dict()))
    np.testing.assert_allclose(np.asarray(data["matrix"]) @ np.asarray(data["distortion"]), np.eye(3), atol=1e-12)
    assert data["format"] == "compasscal-truth/1" and data["seed"] == 3


@pytest.mark.parametrize("motion, min_field_coverage, max_tilt", [("sphere", 0.95, 180.0), ("tilt", 0.2, 30.0),
                                                                  ("turn", 0.0, 5.0)])
def test_motions_cover_what_they_claim(motion, min_field_coverage, max_tilt):
    sim = simulate(2000, motion=motion, max_tilt_deg=20.0, wobble_deg=3.0, seed=4)
    cov = quality.coverage(sim.field_body, sim.recording.accel_mps2)
    assert cov.field_fraction >= min_field_coverage
    assert cov.max_tilt_deg <= max_tilt


def _tilt_from_level_deg(sim) -> np.ndarray:
    """The angle between the body z axis and down (cos = cos pitch cos roll)."""
    return np.degrees(np.arccos(np.clip(sim.R_body_to_ned[:, 2, 2], -1.0, 1.0)))


@pytest.mark.parametrize("tilt_deg", [6.0, 20.0, 70.0])
def test_per_axis_limit_of_a_tilt_from_level(tilt_deg):
    """motion tilt limits pitch and roll each (its max_tilt_deg: 20 peaks 28 deg from level); tilt_per_axis_deg
    gives the per-axis limit whose tilt from level peaks exactly at the tilt asked for."""
    assert _tilt_from_level_deg(simulate(4000, motion="tilt", max_tilt_deg=20.0, seed=2)).max() > 27.5
    reached = _tilt_from_level_deg(simulate(4000, motion="tilt", max_tilt_deg=tilt_per_axis_deg(tilt_deg), seed=2))
    # the Lissajous path comes within 0.1 deg of its corners in 4000 samples
    assert tilt_deg - 0.1 < reached.max() <= tilt_deg + 1e-9
    assert np.cos(np.radians(tilt_deg)) == pytest.approx(np.cos(np.radians(tilt_per_axis_deg(tilt_deg))) ** 2)


def test_cli_max_tilt_is_the_tilt_from_level(tmp_path):
    """simulate --motion tilt --max-tilt 20: the accelerometer's tilt from level peaks at 20 deg (its 0.02 m/s^2
    noise in 9.81 is 0.12 deg), not the 28 deg of pitch and roll each within 20."""
    out = tmp_path / "tilt.csv"
    assert main(["simulate", "--motion", "tilt", "--max-tilt", "20", "-n", "4000", "-o", str(out)]) == 0
    a = read_csv(out).accel_mps2
    seen_deg = np.degrees(np.arccos(np.clip(-a[:, 2] / np.linalg.norm(a, axis=1), -1.0, 1.0)))
    assert seen_deg.max() == pytest.approx(20.0, abs=0.5)
    assert main(["simulate", "--motion", "tilt", "--max-tilt", "95", "-o", str(out)]) == 2   # beyond level+90


def test_field_direction_follows_dip_and_declination():
    b = field_ned(50.0, 60.0, -8.65)
    assert b[2] > 0 and np.degrees(np.arctan2(b[1], b[0])) == pytest.approx(-8.65)


def test_bad_parameters_refused():
    with pytest.raises(InputError):
        simulate(0)
    with pytest.raises(InputError, match="dip"):
        simulate(10, dip_deg=float("nan"))
    with pytest.raises(InputError, match="scenario"):
        scenario("moon")
