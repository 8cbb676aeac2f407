"""Calibration.heading: tilt-compensated magnetic and true heading of raw arrays, against known truth."""

import numpy as np
import pytest

import compasscal
from compasscal.core.errors import InputError
from compasscal.geomag import field
from compasscal.geometry.attitude import wrap180
from compasscal.simulation import simulate


def _turn(seed=0, declination_deg=0.0):
    return simulate(3000, motion="tilt", seed=seed, declination_deg=declination_deg)


def test_heading_errors_have_the_spread_the_noise_and_the_calibration_state():
    """With the true calibration, the per-sample error is the magnetometer noise across the horizontal field plus
    the accelerometer noise through the tilt: RMS within 30 % of that sum. With the fitted one, the RMS grows by
    no more than the calibration's predicted error (RSS, 3 sigma)."""
    sim = _turn(seed=3)
    r, t = sim.recording, sim.truth
    true_cal = t.calibration()
    h = true_cal.heading(r.mag, r.accel_mps2)
    err = wrap180(h.heading_mag_deg - r.reference_heading_deg)[~h.unreliable]
    horizontal = t.field_strength * np.cos(np.radians(t.dip_deg))
    # noise across the horizontal field (one axis of it), and a tilt error of accel_noise / g rad times tan(dip)
    mag_part = np.degrees(t.noise_std / horizontal)
    tilt_part = np.degrees(0.02 / 9.80665) * np.tan(np.radians(t.dip_deg))
    expected = float(np.hypot(mag_part, tilt_part))
    rms = float(np.sqrt(np.mean(err ** 2)))
    assert 0.7 * expected < rms < 1.3 * expected
    fitted = compasscal.calibrate(r)
    hf = fitted.heading(r.mag, r.accel_mps2)
    err_f = wrap180(hf.heading_mag_deg - r.reference_heading_deg)[~hf.unreliable]
    pred = fitted.quality.prediction.worst
    assert pred is not None
    assert float(np.sqrt(np.mean(err_f ** 2))) < float(np.hypot(1.3 * expected, 3 * pred))


def test_true_heading_adds_the_declination_given_or_from_the_field_model():
    sim = _turn(seed=4, declination_deg=10.0)
    r = sim.recording
    cal = sim.truth.calibration()
    given = cal.heading(r.mag, r.accel_mps2, declination_deg=10.0)
    assert given.declination_deg == 10.0
    err = wrap180(given.heading_mag_deg - (r.reference_heading_deg - 10.0))[~given.unreliable]
    assert float(np.sqrt(np.mean(err ** 2))) < 2.0
    np.testing.assert_allclose(wrap180(given.heading_true_deg - r.reference_heading_deg)[~given.unreliable], 0.0,
                               atol=5.0)
    site = cal.heading(r.mag, r.accel_mps2, lat_deg=47.4, lon_deg=8.5, date="2026-05-01")
    expected = float(field(47.4, 8.5, 0.0, "2026-05-01").declination_deg)
    assert site.declination_deg == pytest.approx(expected)
    np.testing.assert_allclose(wrap180(site.heading_true_deg - site.heading_mag_deg), expected, atol=1e-9)


def test_without_an_accelerometer_the_sensor_is_taken_as_level():
    sim = simulate(500, motion="turn", seed=5, wobble_deg=0.0)
    h = sim.truth.calibration().heading(sim.recording.mag)
    assert h.level_assumed and np.all(h.pitch_deg == 0) and h.heading_true_deg is None
    err = wrap180(h.heading_mag_deg - sim.recording.reference_heading_deg)
    assert float(np.sqrt(np.mean(err ** 2))) < 2.0


@pytest.mark.parametrize("kwargs, words", [
    ({"declination_deg": 1.0, "lat_deg": 1.0}, "not both"),
    ({"lat_deg": 1.0, "lon_deg": 2.0}, "date missing"),
])
def test_an_incomplete_site_is_named(kwargs, words):
    cal = simulate(50, seed=1).truth.calibration()
    with pytest.raises(InputError, match=words):
        cal.heading(np.ones((3, 3)), **kwargs)


def test_readings_of_the_wrong_shape_are_named():
    cal = simulate(50, seed=1).truth.calibration()
    with pytest.raises(InputError, match=r"mag must be \(N, 3\)"):
        cal.heading(np.ones(3))
    with pytest.raises(InputError, match="accel must have the shape of mag"):
        cal.heading(np.ones((4, 3)), np.ones((3, 3)))
