import numpy as np

from compasscal.data.preprocess import STATIC_ACCEL_TOLERANCE, clean, quasi_static_mask
from compasscal.data.recording import Recording


def test_nan_saturated_and_repeated_rows_are_dropped_and_counted(rng):
    mag = rng.normal(size=(1000, 3)) * 30
    mag[5] = [np.nan, 1, 2]
    mag[6] = [np.inf, 1, 2]
    mag[100:120, 0] = 4912.0  # a clipped axis: a plateau at the maximum
    mag[200:215] = mag[199]  # stuck sensor
    out = clean(Recording(mag=mag, units="uT"))
    assert out.dropped == {"nan_or_inf": 2, "saturated": 20, "repeated": 15}
    assert len(out.recording) == 1000 - 37
    assert np.all(np.isfinite(out.recording.mag))
    assert any("stuck" in note for note in out.notes)
    assert any("saturated" in note for note in out.notes)


def test_int16_full_scale_is_saturated():
    mag = np.array([[1.0, 2.0, 3.0], [32767.0, 2.0, 1.0], [4.0, 5.0, 6.0], [7.0, -32768.0, 1.0]])
    assert clean(Recording(mag=mag, units="counts")).dropped["saturated"] == 2


def test_quasi_static_uses_accel_magnitude_and_gyro(rng):
    n = 100
    accel = np.tile([0.0, 0.0, -9.81], (n, 1))
    accel[:10, 2] *= 1 + 3 * STATIC_ACCEL_TOLERANCE  # accelerating
    gyro = np.zeros((n, 3))
    gyro[10:20, 0] = 10.0  # spinning fast
    rec = Recording(mag=rng.normal(size=(n, 3)), units="uT", accel_mps2=accel, gyro_rad_s=gyro)
    mask = quasi_static_mask(rec)
    assert not mask[:20].any() and mask[20:].all()
    assert not quasi_static_mask(Recording(mag=np.ones((3, 3)), units="uT")).any()


def test_quantised_static_recording_is_not_saturated(rng):
    # whole counts around a static reading: the extremes repeat a few times, like their neighbours
    mag = np.round(rng.normal(size=(200, 3)) * 1.5 + [100.0, -50.0, 400.0])
    assert "saturated" not in clean(Recording(mag=mag, units="counts")).dropped


def test_whole_numbers_in_nT_are_not_16_bit_codes(rng):
    mag = np.round(rng.normal(size=(500, 3)) * 30000 + [40000.0, 0.0, 0.0])
    assert "saturated" not in clean(Recording(mag=mag, units="nT")).dropped


def test_gravity_reference_comes_from_still_samples_on_a_turning_vehicle(rng):
    n = 1000
    accel = np.tile([0.0, 0.0, -9.81], (n, 1))
    gyro = np.zeros((n, 3))
    turning = np.arange(n) >= 300  # 70 % of the time circling: 3 m/s^2 centripetal
    accel[turning, 1] = 3.0
    gyro[turning, 2] = 0.3
    rec = Recording(mag=rng.normal(size=(n, 3)), units="uT", accel_mps2=accel, gyro_rad_s=gyro)
    mask = quasi_static_mask(rec)
    assert mask[:300].all() and not mask[300:].any()
