"""Confident nonsense (issue 13): data the model does not describe are refused whatever the covariance says;
a residual far beyond the noise is warned about; real recordings stay accepted."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal import read_recording, run_calibration
from compasscal.data.axes import remap
from compasscal.cli.main import main
from compasscal.core.errors import FitRefused
from compasscal.io import write_table
from compasscal.pipeline.consistency import (MODEL_MISFIT_LIMIT_RAD, RESIDUAL_IN_PREDICTION_RATIO, check_model,
                                             chi2_upper_quantile, misfit_warning, noise_floor, robust_std)
from compasscal.data.recording import Recording
from compasscal.simulation import scenario
from tests._support.shared_data import shared_data

NOISE_UT = 0.3


@pytest.fixture(scope="module")
def sphere():
    return scenario("sphere", n=3000, seed=11)  # 50 uT, 0.3 uT noise, with accel, gyro and time


def test_uniform_noise_in_a_cube_is_refused_whatever_the_covariance(sphere):
    # the case: +-60 uT uniform noise, many samples (the parameter covariance alone shrinks with N)
    rng = np.random.default_rng(5)
    n = 20000
    cube = Recording(mag=rng.uniform(-60.0, 60.0, (n, 3)), units="uT", t_s=np.arange(n) * 0.01)
    for model in ("auto", "sphere", "full"):
        with pytest.raises(FitRefused, match="does not describe the data.*scatters by 2[0-9]"):
            run_calibration(cube, model=model)


def test_field_directions_unrelated_to_the_attitude_are_refused(sphere):
    # constant magnitude (a perfect sphere for any magnetometer-only fit), directions unrelated to the accelerometer
    rng = np.random.default_rng(6)
    rec = sphere.recording
    d = rng.normal(size=(len(rec), 3))
    mag = 50.0 * d / np.linalg.norm(d, axis=1, keepdims=True) + [20.0, -10.0, 5.0]
    nonsense = replace(rec, mag=mag, gyro_rad_s=None, t_s=None)
    for model in ("auto", "sphere", "full"):
        with pytest.raises(FitRefused, match="angle between the calibrated field and gravity wanders"):
            run_calibration(nonsense, model=model)


def test_a_good_recording_passes_and_its_figures_follow_the_noise(sphere):
    run = run_calibration(sphere.recording)
    check = run.calibration.quality["model_check"]
    F = run.calibration.field_strength
    # radial residual of isotropic noise: its RMS is the per-axis noise (sampling error ~ 1/sqrt(2N), use 5 sigma)
    assert check["relative_field_scatter"] == pytest.approx(NOISE_UT / F, rel=5 / np.sqrt(2 * len(sphere.recording)))
    # the differences bound the noise from above (motion between samples only adds to them)
    assert check["noise_floor"] >= NOISE_UT * (1 - 5 / np.sqrt(len(sphere.recording)))
    assert not check["residual_beyond_noise"]
    # the dip angle's spread: the field direction noise sigma/F (rad) and the fit's residual, no more than twice
    assert check["dip_scatter_rad"] < 2 * NOISE_UT / F + 0.005
    assert not any("does not describe" in w for w in run.calibration.warnings)


def test_noise_floor_and_robust_std_estimate_white_noise(rng):
    n = 20000
    slow = np.column_stack([np.sin(np.arange(n) * 1e-3)] * 3) * 40.0  # motion: 0.04 uT per sample at most
    assert noise_floor(slow + rng.normal(0.0, 2.0, (n, 3))) == pytest.approx(2.0, rel=0.05)
    y = rng.normal(0.0, 1.0, n)
    y[: n // 5] += 50.0  # 20 % far out: the plain std follows them (~20), the MAD stays near the Gaussian part
    assert np.std(y) > 15 and robust_std(y) < 1.5


def test_a_residual_far_beyond_the_noise_enters_the_prediction():
    # a field change the model cannot represent (the field is not uniform where the sensor moves): 4 % of |m| with
    # a 200-sample period, far beyond the noise (more than RESIDUAL_IN_PREDICTION_RATIO x its variance) but within
    # the refusal limit; with many samples the parameters alone predict a third of a degree
    sim = scenario("sphere", n=20000, seed=11)
    rec = sim.recording
    wobble = 1.0 + 0.04 * np.sin(2 * np.pi * np.arange(len(rec)) / 200.0)
    centre = sim.truth.offset
    wobbly = replace(rec, mag=centre + (rec.mag - centre) * wobble[:, None])
    run = run_calibration(wobbly, max_heading_error_deg=5.0)
    q = run.calibration.quality
    check = q["model_check"]
    assert check["residual_beyond_noise"] and check["relative_field_scatter"] < MODEL_MISFIT_LIMIT_RAD
    assert check["residual_to_noise_variance_ratio"] > RESIDUAL_IN_PREDICTION_RATIO
    # the excess over the noise: 4 % / sqrt(2) radial RMS -> sqrt(2) x that = 4 % rad = 2.3 deg
    assert check["misfit_heading_deg"] == pytest.approx(np.degrees(0.04), rel=0.1)
    pred = q["predicted_heading_error_deg"]
    assert pred["from_residual_beyond_noise"] == check["misfit_heading_deg"] <= pred["level"]
    with pytest.raises(FitRefused, match="residual beyond the noise"):
        run_calibration(wobbly, max_heading_error_deg=1.0)


def test_dynamic_samples_that_pass_the_static_mask_do_not_trip_the_dip_check(sphere):
    # 30 % of the quasi-static samples carry an acceleration the magnitude test cannot see (the specific force
    # turned by 15 deg): more than DYNAMIC_SHARE, below the MAD's breakdown point of one half
    rec = sphere.recording
    rng = np.random.default_rng(8)
    hit = rng.random(len(rec)) < 0.3
    axes = rng.normal(size=(int(hit.sum()), 3))
    turn = Rotation.from_rotvec(np.radians(15.0) * axes / np.linalg.norm(axes, axis=1, keepdims=True))
    accel = rec.accel_mps2.copy()
    accel[hit] = turn.apply(accel[hit])
    run = run_calibration(replace(rec, accel_mps2=accel), model="full")
    dip = run.calibration.quality["model_check"]["dip_scatter_rad"]
    assert dip < MODEL_MISFIT_LIMIT_RAD / 3
    static = run.static_mask
    plain = np.std(np.arcsin(np.clip(np.einsum("ij,ij->i", run.fit.calibrated(run.recording.mag[static]),
                                                -run.recording.accel_mps2[static]) /
                                      (np.linalg.norm(run.fit.calibrated(run.recording.mag[static]), axis=1) *
                                       np.linalg.norm(run.recording.accel_mps2[static], axis=1)), -1, 1)))
    assert plain > 2 * dip  # the plain std would see the accelerations


def test_check_model_needs_no_accelerometer_and_survives_empty_input():
    out = check_model(np.zeros((0, 3)), np.zeros(0), 50.0, 1.0, None)
    assert out == {"model_misfit_limit_rad": MODEL_MISFIT_LIMIT_RAD}
    assert misfit_warning(out, 1.0) is None


def test_cli_refuses_the_cube_with_exit_3(tmp_path, capsys):
    rng = np.random.default_rng(9)
    mag = rng.uniform(-60.0, 60.0, (5000, 3))
    path = tmp_path / "cube.csv"
    write_table(path, {"t": np.arange(5000) * 0.01, "mx": mag[:, 0], "my": mag[:, 1], "mz": mag[:, 2]})
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(path), "--units", "uT", "-o", str(out)]) == 3
    assert "does not describe the data" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("name,axes,units", [("broad_02_undisturbed_slow_rotation_B.csv", "flu", "uT"),
                                             ("ckexplorer_acc_mag_log.csv", None, None),
                                             ("tomisuarez_qmc5883l_filtered_raw.csv", None, None)])
def test_real_full_sphere_recordings_stay_well_inside_the_limits(name, axes, units):
    rec = read_recording(shared_data(f"real/{name}"), units=units)
    rec = remap(rec, axes) if axes else rec
    # the consistency figures, not the limit (tomisuarez, no accelerometer: the dip is judged at the assumed span's upper end, 75 deg: 3.53 deg, refused at 2.5)
    check = run_calibration(rec, max_heading_error_deg=5.0).calibration.quality["model_check"]
    # measured 1.3-2.8 % and 0.9-1.9 deg (benchmarks/results_modelcheck.md): a third of the limit or less
    assert check["relative_field_scatter"] < MODEL_MISFIT_LIMIT_RAD / 3
    assert check.get("dip_scatter_rad", 0.0) < MODEL_MISFIT_LIMIT_RAD / 3


@pytest.mark.parametrize("dof", [1.0, 1.7, 2.0, 5.0, 33.3, 1000.0, 12345.6, 1e5, 1e6, 1e7])
@pytest.mark.parametrize("alpha", [1e-3, 1e-2, 1e-6])
def test_chi2_upper_quantile_is_scipys(dof, alpha):
    from scipy.stats import chi2
    assert chi2_upper_quantile(alpha, dof) == pytest.approx(chi2.isf(alpha, dof), rel=1e-11)


@pytest.mark.parametrize("shape, axis", [((1001,), 0), ((1000,), 0), ((500, 3), 0), ((3, 777), 1), ((2,), 0)])
def test_robust_std_is_the_mad_of_np_median(rng, shape, axis):
    x = rng.normal(size=shape)
    centre = np.expand_dims(np.median(x, axis=axis), axis)
    assert np.array_equal(robust_std(x, axis), 1.4826 * np.median(np.abs(x - centre), axis=axis))
    x[(0,) * x.ndim] = np.nan  # NaN propagates into its figure, as np.median's does
    assert np.isnan(robust_std(x, axis)).any()


def test_calibrate_imports_neither_scipy_stats_nor_scipy_spatial():
    # start-up of a calibrate run (issue 23): numpy only; scipy.stats alone cost ~1 s before a row was read
    import subprocess
    import sys
    code = ("import sys, compasscal.cli.calibrate, compasscal.pipeline.run, compasscal.io; "
            "print(sorted(m for m in sys.modules if m.startswith(('scipy.stats', 'scipy.spatial'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
