"""The heading of a whole recording (``compasscal.heading.table``): tilt source, site and date, true heading, flags."""

from __future__ import annotations
import dataclasses
import numpy as np
import pytest
from compasscal.data.calibration import Calibration
from compasscal.core.errors import InputError
from compasscal.heading.table import compute_heading
from compasscal.geometry.heading import wrap180
from compasscal.data.recording import GpsFix, Recording
from compasscal.simulation import field_ned, simulate
from compasscal.geometry.rotations import R_body_to_ned_from_euler

def _noise_free(motion="tilt", n=800, **kw):
    sim = simulate(n, motion=motion, noise_std=0.0, accel_noise_mps2=0.0, gyro_noise_rad_s=0.0, seed=2, **kw)
    return sim, sim.truth.calibration()


def _identity_cal(units="uT", strength=50.0):
    return Calibration(offset=[0, 0, 0], matrix=np.eye(3), field_strength=strength, units=units, model="sphere",
                       quality={})


def test_compute_heading_magnetic_only_matches_reference():
    sim, cal = _noise_free(max_tilt_deg=40.0)
    table = compute_heading(sim.recording, cal)
    assert table.heading_true_deg is None and table.declination_deg is None
    assert np.abs(wrap180(table.heading_mag_deg - sim.recording.reference_heading_deg)).max() < 1e-8
    np.testing.assert_allclose(table.field_ratio, 1.0, atol=1e-12)
    np.testing.assert_allclose(table.dip_error_deg, 0.0, atol=1e-8)   # against the recording's median dip
    assert not table.disturbed.any() and not table.unreliable.any()
    assert table.warnings == ()
    assert "median measured dip" in table.reference_dip_source
    cols = table.columns()
    assert list(cols) == ["t", "heading_mag_deg", "pitch_deg", "roll_deg", "field_ratio", "dip_error_deg",
                          "disturbed", "unreliable"]


def test_compute_heading_true_with_model_and_uncertainty():
    from compasscal.geomag import field
    lat, lon, date = 42.34, -71.09, "2026-05-01"
    geo = field(lat, lon, 0.0, date)
    F_uT, dip, D = float(geo.total_nT) / 1000.0, float(geo.inclination_deg), float(geo.declination_deg)
    sim, cal = _noise_free(field_strength=F_uT, dip_deg=dip, declination_deg=D)
    cal = dataclasses.replace(cal, quality={"predicted_heading_error_deg": {"level": 0.3, "tilt30": 0.6}})
    table = compute_heading(sim.recording, cal, lat_deg=lat, lon_deg=lon, date=date)
    assert table.declination_deg == pytest.approx(D)
    assert table.inclination_deg == pytest.approx(dip)
    assert np.abs(wrap180(table.heading_true_deg - sim.recording.reference_heading_deg)).max() < 1e-8
    assert np.abs(wrap180(table.heading_mag_deg - (sim.recording.reference_heading_deg - D))).max() < 1e-8
    np.testing.assert_allclose(table.field_ratio, 1.0, atol=1e-12)
    np.testing.assert_allclose(table.dip_error_deg, 0.0, atol=1e-8)
    assert not table.disturbed.any()
    # uncertainty: RSS of the calibration's prediction (interpolated in tilt) and the model's declination sigma
    dec_unc = float(geo.declination_uncertainty_deg)
    assert table.declination_uncertainty_deg == pytest.approx(dec_unc)
    unc = table.heading_true_uncertainty_deg
    assert np.all(unc >= np.hypot(0.3, dec_unc) - 1e-12) and np.all(unc <= np.hypot(0.6, dec_unc) + 1e-12)
    assert table.heading_true_uncertainty_summary_deg == pytest.approx(
        np.hypot(table.calibration_heading_error_deg, dec_unc))
    text = "\n".join(table.summary_lines())
    assert "declination" in text and "true-heading uncertainty" in text
    assert "heading_true_deg" in table.columns() and "heading_true_uncertainty_deg" in table.columns()


def test_compute_heading_location_from_gps_and_disturbance_flags():
    from compasscal.geomag import field
    lat, lon = -33.9, 151.2
    geo = field(lat, lon, 0.05, "2027-02-01")
    sim, cal = _noise_free(field_strength=float(geo.total_nT) / 1000.0, dip_deg=float(geo.inclination_deg),
                           declination_deg=float(geo.declination_deg))
    rec = sim.recording
    mag = rec.mag.copy()
    mag[100:150] += np.array([0.0, 0.0, 6.0])       # a magnet nearby: field strength and dip change
    rec = dataclasses.replace(rec, mag=mag, gps=GpsFix(lat, lon, 0.05, np.datetime64("2027-02-01T10:00")))
    table = compute_heading(rec, cal)
    assert table.heading_true_deg is not None
    assert table.declination_deg == pytest.approx(float(geo.declination_deg))
    assert table.disturbed[100:150].all()
    assert not table.disturbed[:100].any() and not table.disturbed[150:].any()
    assert table.disturbed_fraction == pytest.approx(50 / len(rec))


def test_compute_heading_without_accelerometer_assumes_level():
    sim = simulate(400, motion="turn", noise_std=0.0, wobble_deg=0.0, with_accel=False, with_gyro=False, seed=4)
    table = compute_heading(sim.recording, sim.truth.calibration())
    assert table.level_assumed
    assert any("assumed level" in n for n in table.notes)
    assert np.abs(wrap180(table.heading_mag_deg - sim.recording.reference_heading_deg)).max() < 1e-8
    np.testing.assert_array_equal(table.pitch_deg, 0.0)
    assert np.all(np.isnan(table.dip_error_deg))


def test_compute_heading_counts_and_unit_conversion():
    sim, cal = _noise_free()
    # calibration in counts: the expected field is the calibration's own field strength
    rec_counts = dataclasses.replace(sim.recording, units="counts")
    cal_counts = dataclasses.replace(cal, units="counts")
    table = compute_heading(rec_counts, cal_counts, lat_deg=45.0, lon_deg=10.0, date="2026-01-01")
    assert table.expected_field == cal.field_strength and "calibration" in table.expected_field_source
    assert table.heading_true_deg is not None
    # recording in nT, calibration in uT: converted
    rec_nT = dataclasses.replace(sim.recording, mag=sim.recording.mag * 1000.0, units="nT")
    table = compute_heading(rec_nT, cal)
    assert np.abs(wrap180(table.heading_mag_deg - sim.recording.reference_heading_deg)).max() < 1e-8
    # counts against physical units cannot be converted
    from compasscal.core.errors import InputError
    with pytest.raises(InputError, match="counts"):
        compute_heading(rec_counts, cal)


def test_compute_heading_date_outside_model_raises_field_model_error():
    from compasscal.core.errors import FieldModelError
    sim, cal = _noise_free(n=50)
    with pytest.raises(FieldModelError):   # a model named for a date outside it; "auto" takes IGRF-14 there
        compute_heading(sim.recording, cal, lat_deg=45.0, lon_deg=10.0, date="2019-01-01", model="wmm2025")
    with pytest.raises(FieldModelError):   # before IGRF-14's 1900: no model
        compute_heading(sim.recording, cal, lat_deg=45.0, lon_deg=10.0, date="1890-01-01")


def test_compute_heading_noisy_simulation_is_close():
    sim = simulate(2000, motion="tilt", noise_std=0.1, seed=9)
    table = compute_heading(sim.recording, sim.truth.calibration())
    err = wrap180(table.heading_mag_deg - sim.recording.reference_heading_deg)
    assert np.sqrt(np.mean(err ** 2)) < 0.5


def test_unit_mismatch_is_refused_not_flagged_as_disturbance():
    sim = simulate(200, motion="sphere", distortion=np.eye(3), offset=[0, 0, 0], seed=3)
    rec = Recording(mag=sim.recording.mag * 100, units="uT", accel_mps2=sim.recording.accel_mps2)
    with pytest.raises(InputError, match="times the expected.*--units"):
        compute_heading(rec, _identity_cal())


def test_heading_column_never_reads_360():
    b = np.array([[50.0 * np.cos(1e-9), 50.0 * np.sin(1e-9), 0.0]])  # heading 359.99999999994 deg
    rec = Recording(mag=np.repeat(b, 3, axis=0), units="uT")
    cols = compute_heading(rec, _identity_cal()).columns()
    assert np.all((cols["heading_mag_deg"] >= 0) & (cols["heading_mag_deg"] < 360))
    assert np.all(cols["heading_mag_deg"] == 0.0)


def test_location_without_date_uses_today_and_says_so():
    sim = simulate(200, motion="sphere", distortion=np.eye(3), offset=[0, 0, 0], seed=4)
    table = compute_heading(sim.recording, _identity_cal(), lat_deg=47.4, lon_deg=8.5)
    assert table.heading_true_deg is not None
    assert any("evaluated for today" in w for w in table.warnings)


def test_mean_tilt_frame_for_a_vehicle_whose_accelerations_fake_tilt():
    yaw = np.radians(np.linspace(0, 720, 400))
    R = R_body_to_ned_from_euler(yaw, np.full_like(yaw, np.radians(2.0)), np.full_like(yaw, np.radians(-1.0)))
    b = np.einsum("nji,j->ni", R, field_ned(50.0, 60.0))
    f = np.einsum("nji,j->ni", R, [0.0, 0.0, -9.80665])
    f[100:, 1] += 3.0  # circling: centripetal acceleration in body y, except while standing at the start
    rec = Recording(mag=b, units="uT", accel_mps2=f)
    per_sample = compute_heading(rec, _identity_cal())
    mean = compute_heading(rec, _identity_cal(), tilt="mean")
    truth = np.degrees(yaw) % 360
    assert np.abs(wrap180(mean.heading_mag_deg - truth)).max() < 1e-6
    assert np.abs(wrap180(per_sample.heading_mag_deg - truth)).max() > 5
    assert any("--tilt mean" in w for w in per_sample.warnings)


def test_mean_tilt_frame_refused_for_a_sensor_that_really_tilts():
    sim = simulate(1000, motion="tilt", max_tilt_deg=20.0, seed=5)
    from compasscal.core.errors import FitRefused
    with pytest.raises(FitRefused, match="--tilt accel"):
        compute_heading(sim.recording, sim.truth.calibration(), tilt="mean")


def test_accelerometer_scale_error_does_not_make_every_sample_unreliable():
    sim = simulate(500, motion="sphere", distortion=np.eye(3), offset=[0, 0, 0], seed=6)
    rec = sim.recording
    scaled = Recording(mag=rec.mag, units="uT", accel_mps2=rec.accel_mps2 * 1.07, gyro_rad_s=rec.gyro_rad_s)
    table = compute_heading(scaled, _identity_cal())
    assert np.mean(table.unreliable) < 0.05
