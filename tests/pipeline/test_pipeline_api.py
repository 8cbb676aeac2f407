"""compasscal.calibrate from numpy arrays, against known truth (simulated recordings, fixed seeds)."""

import math

import numpy as np
import pytest

import compasscal
from compasscal import Calibration, InputError, Model
from compasscal.pipeline import recording_from_arrays, run_calibration
from compasscal.simulation import simulate

NOISE_UT = 0.3  # simulate's default magnetometer noise, per axis


def test_the_offset_is_within_its_stated_uncertainty_and_that_is_honest():
    """Over 6 seeds, each offset component lies within 4.5 sigma of the truth (about 1 in 150 000 by chance), and
    the normalised errors have the spread the stated covariance claims: mean z^2 over 18 components within the
    99.9 % interval of chi^2(18) / 18."""
    z = []
    for seed in range(6):
        sim = simulate(1500, motion="sphere", seed=100 + seed)
        r = sim.recording
        cal = compasscal.calibrate(r.mag, r.accel_mps2, r.gyro_rad_s, t=r.t_s, units="uT")
        # full-accel, or full with the gyro-measured rotation where the held-back heading criterion finds the two
        # equal (issue 20: ties keep fewer parameters); either states its offset's uncertainty
        assert isinstance(cal, Calibration) and cal.model in (Model.FULL_ACCEL, Model.FULL)
        assert cal.offset_std is not None
        z.extend((cal.offset - sim.truth.offset) / cal.offset_std)
    z = np.asarray(z)
    assert np.all(np.abs(z) < 4.5), z
    assert 0.29 < float(np.mean(z ** 2)) < 2.33, z


def test_a_sphere_fit_states_the_uncertainty_the_noise_implies():
    """Offset-only data (no soft iron) over the whole sphere: each offset component has the variance
    sigma^2 * 3 / N (a radial residual sees 1/3 of each axis on average); the fit states it within 10 %."""
    n = 1500
    sim = simulate(n, motion="sphere", seed=200, distortion=np.eye(3), with_accel=False)
    cal = compasscal.calibrate(sim.recording.mag, model="sphere")
    expected = NOISE_UT * math.sqrt(3.0 / n)
    np.testing.assert_allclose(cal.offset_std, expected, rtol=0.10)
    assert np.all(np.abs(cal.offset - sim.truth.offset) < 4.5 * cal.offset_std)


def test_arrays_and_the_recording_give_the_same_calibration():
    sim = simulate(1200, motion="sphere", seed=7)
    r = sim.recording
    from_arrays = compasscal.calibrate(r.mag, r.accel_mps2, r.gyro_rad_s, t=r.t_s)
    from_recording = compasscal.calibrate(r)
    np.testing.assert_array_equal(from_arrays.offset, from_recording.offset)
    np.testing.assert_array_equal(from_arrays.matrix, from_recording.matrix)
    assert from_arrays.quality.field_scatter_pct == from_recording.quality.field_scatter_pct


def test_units_of_the_arrays_are_converted_where_they_must_be():
    """Gauss readings and an accelerometer in g and a gyro in deg/s give the calibration of the uT / m/s^2 / rad/s
    arrays, scaled: the offset in gauss is the uT offset / 100."""
    sim = simulate(1200, motion="sphere", seed=8)
    r = sim.recording
    si = compasscal.calibrate(r.mag, r.accel_mps2, r.gyro_rad_s, t=r.t_s)
    other = compasscal.calibrate(r.mag / 100.0, r.accel_mps2 / 9.80665, np.degrees(r.gyro_rad_s), t=r.t_s,
                                 units="gauss", accel_units="g", gyro_units="deg/s")
    assert other.units == "gauss"
    np.testing.assert_allclose(other.offset * 100.0, si.offset, rtol=1e-6, atol=1e-6)


def test_the_model_and_the_threshold_are_passed_through():
    sim = simulate(1200, motion="sphere", seed=9, with_accel=False)
    cal = compasscal.calibrate(sim.recording.mag, model=Model.FULL, max_heading_error_deg=5.0)
    assert cal.model == "full" and cal.quality.model_requested == "full"
    run = run_calibration(sim.recording, model="full", max_heading_error_deg=5.0)
    np.testing.assert_array_equal(run.calibration.offset, cal.offset)


@pytest.mark.parametrize("kwargs, words", [
    ({"mag": np.zeros((10, 2))}, r"mag must be an \(N, 3\) array"),
    ({"mag": np.zeros((10, 3)), "accel": np.zeros((9, 3))}, "accel has 9 rows, mag has 10"),
    ({"mag": np.zeros((10, 3)), "t": np.zeros(4)}, "t must hold one time"),
    ({"mag": np.zeros((10, 3)), "accel_units": "ft/s2"}, "unknown accel_units"),
    ({"mag": np.zeros((10, 3)), "units": "furlongs"}, "unknown field unit"),
    ({"mag": [["a", "b", "c"]]}, "array of numbers"),
])
def test_bad_arrays_are_named(kwargs, words):
    with pytest.raises(InputError, match=words):
        compasscal.calibrate(**kwargs)


def test_a_recording_with_arrays_beside_it_is_refused():
    sim = simulate(100, seed=1)
    with pytest.raises(InputError, match="do not pass accel, units"):
        compasscal.calibrate(sim.recording, accel=sim.recording.accel_mps2, units="uT")


@pytest.mark.parametrize("stated, scale, fits", [("g", 1.0, "mps2"), ("mps2", 1 / 9.80665, "g")])
def test_a_stated_accel_unit_the_readings_contradict_is_refused_as_the_cli_does(stated, scale, fits):
    """accel_units="g" on m/s^2 arrays (and the reverse) raises InputError with the CSV reader's one line naming the
    unit that fits (the old API scaled by the stated unit: a recording 9.8x off); "auto" tells it. The API's line
    names its keyword (accel_units="mps2"), the CLI's its flag: the same text otherwise."""
    from compasscal.io.csv import accel_scale
    r = simulate(300, motion="sphere", seed=4).recording
    accel = r.accel_mps2 * scale
    with pytest.raises(InputError) as err:
        recording_from_arrays(r.mag, accel, accel_units=stated)
    text = str(err.value)
    assert "\n" not in text and f'accel_units="{stated}", but' in text and f'pass accel_units="{fits}"' in text
    assert "--accel-units" not in text
    with pytest.raises(InputError) as cli_err:
        accel_scale(accel, stated, "arrays")
    cli = str(cli_err.value)
    assert f"pass --accel-units {fits}" in cli
    assert cli.replace(f"--accel-units {stated}", f'accel_units="{stated}"').replace(
        f"--accel-units {fits}", f'accel_units="{fits}"') == text
    auto = recording_from_arrays(r.mag, accel, accel_units="auto")
    np.testing.assert_allclose(auto.accel_mps2, r.accel_mps2, rtol=1e-12)
