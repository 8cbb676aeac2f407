"""The device's predicted heading error, part by part, against compasscal's on the same readings, and the dip
scatter's stated limitation (per reading, as compasscal's).

The parameter part is sigma^2 (J^T W J)^-1 carried to heading, as compasscal's: sigma^2 the variance of one
reading's residual, widened for the residuals' correlation in time by (1 + rho) / (1 - rho) (``judge`` /
``parameter_inflation``). The device used the kept samples' sum w r^2 / (n - 9), the variance of one reading only
where a sample's residual is the mean of its readings' independent noise: a misfit its readings share does not
average out, so it counted once per reading. On BROAD 09 (tuning), whose rest holds 6,649 of 13,428 readings in one
sample, that was 46x the noise variance: 1.95 deg (at the default 60-deg dip) where compasscal states 0.78 on the
same readings. Now the device splits the per-reading variance into white noise (the noise floor, or the samples'
own estimate where lower) and structure, and takes rho from the split (cc_residual_checks); the dip is the
measured one where an accelerometer gives it, as compasscal's.

"The same readings": compasscal sees what the device sees, the raw readings in time order. A gyro makes compasscal
compensate the magnetometer's lag by resampling, which the device cannot; the comparison drops the gyro so that
both fit the readings as recorded."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from _support.shared_data import shared_data, skip_or_fail
from compasscal.io import read_recording
from compasscal.pipeline import run_calibration
from compasscal.pipeline.assumed_dip import DIP_SPAN_DEG, MAX_GIVEN_DIP_DEG
from compasscal.pipeline.consistency import MODEL_MISFIT_LIMIT_RAD
from compasscal.quality.figures import predicted_heading_error_deg
from compasscal.simulation import simulate
from test_runtime_disturbance import _python_on, _stepped
from test_runtime_fit import _dip_scatter_bound_deg, run_stream, variance_scale

#: the dip both state an unmeasured, ungiven dip at (runtime: CC_ASSUMED_DIP_DEG, compasscal_rt.h)
ASSUMED_DIP_DEG = DIP_SPAN_DEG[1]
#: calinit's options after F and uT_per_unit, the defaults but for the refusal threshold (a comparison of figures
#: the fit's acceptance aside, as compasscal's with max_heading_error_deg=1e3) and the dip (NAN: not given)
UNJUDGED = f"10 1e3 {np.degrees(0.1):.9g} nan 900 9.80665"

#: the histogram noise floor is within one bin, 2^(1/4), of compasscal's (test_runtime_disturbance.py)
BIN_RATIO = 2.0 ** 0.25


def _python_parts(rec, **kwargs):
    """(compasscal's predicted heading error, its quality figures, its field strength) for the full model; where the
    dip is not measured both state their figures at the dip given, else at the assumed span's upper end (75 deg)"""
    cal = run_calibration(rec, model="full", **kwargs).calibration
    pred = cal.quality["predicted_heading_error_deg"].to_dict()
    return pred, cal.quality, cal.field_strength


def test_parameter_part_as_compasscals_in_a_steady_field(runner):
    """Simulated full spheres, white noise: both figures estimate the same noise variance, the device's from its 300
    kept samples' means (sum w r^2 / (n - 9): relative std of sigma 1 / sqrt(2 (n - 9))), compasscal's from the
    readings (1 / sqrt(2 (N - 9))) and widened by its sampled lag-1 autocorrelation (std 1 / sqrt(N), which
    sqrt((1 + rho) / (1 - rho)) turns into as much of the figure). Each seed within 4 of those standard deviations
    together; the mean over seeds within 4 of theirs / sqrt(seeds)."""
    ratios, tol = [], 0.0
    for seed in range(5):
        sim = simulate(2000, motion="sphere", noise_std=0.3, seed=seed)
        res = run_stream(runner, sim.recording.mag)
        assert res["state"] == "good", res["status"]
        n, seen = res["count"], res["seen"]
        rec = dataclasses.replace(sim.recording, mag=sim.recording.mag[:seen], accel_mps2=None, gyro_rad_s=None,
                                  reference_heading_deg=None,
                                  t_s=None if sim.recording.t_s is None else sim.recording.t_s[:seen])
        pred, _, _ = _python_parts(rec, field_strength=50.0)
        std = 1 / math.sqrt(2 * (n - 9)) + 1 / math.sqrt(2 * (seen - 9)) + 1 / math.sqrt(seen)
        tol = 4 * std
        for key, own in (("level", "heading_error_from_parameters_deg"),
                         ("tilt30", "heading_error_tilt30_from_parameters_deg")):
            ratio = res[own] / pred[f"{key}_from_parameters"]
            assert abs(ratio - 1) <= tol, (seed, key, ratio, tol)
            ratios.append(ratio)
        # no accelerometer, no dip given: both at the assumed span's upper end
        assert res["prediction_dip_deg"] == pytest.approx(pred["dip_deg"]) == ASSUMED_DIP_DEG
        assert res["prediction_dip_source"] == pred["dip_source"] == "assumed"
    assert abs(np.mean(ratios) - 1) <= tol / math.sqrt(5), (ratios, tol)


def test_parameter_part_split_into_noise_and_structure_as_compasscals(runner):
    """The steady-field test above never reaches the split (white noise only: the floor over-estimates on a moving
    sphere, so white = the kept samples' own estimate and the scale is 1). A 4-uT step of the field half way through
    collection (test_runtime_disturbance.py) gives the readings a shared misfit: the device's scale
    (variance_scale: white noise v, structure e, lag-1 rho = e / (v + e)) then exceeds BIN_RATIO^2, more than the
    noise floor's own error (one histogram bin on sigma) could give a steady field, and its parameter part lies in
    the bounds of the tuning recordings' test below: at most compasscal's and at least compasscal's / sqrt(ratio x
    inflation), each side widened by the floor's bin. Measured, seeds 0-2: scale 2.06-2.40, 0.63-0.71 of
    compasscal's (whose correlation widening, 8.4-9.6, comes from the residuals' order in time)."""
    for seed in range(3):
        mag, recording = _stepped(seed, 4.0)
        res = run_stream(runner, mag, extra=UNJUDGED)   # at 75 deg the 4-uT step is refused (3.5 deg): not here
        assert res["state"] == "good", res["status"]
        assert variance_scale(res, 50.0) > BIN_RATIO ** 2, variance_scale(res, 50.0)
        # compasscal's figures at the device's dip (no accelerometer, no dip given: both at the assumed span's upper
        # end, 75 deg), its acceptance aside
        cal = _python_on(recording, mag, res["seen"], max_heading_error_deg=1e3).calibration
        q = cal.quality
        pred = predicted_heading_error_deg(cal.matrix, cal.covariance, cal.field_strength, res["prediction_dip_deg"])
        pred = {f"{k}_from_parameters": pred[k] for k in ("level", "tilt30")}
        low = 1.0 / (BIN_RATIO * math.sqrt(max(q.model_check["residual_to_noise_variance_ratio"], 1.0)
                                           * q["covariance_inflation"]))
        for key, own in (("level", "heading_error_from_parameters_deg"),
                         ("tilt30", "heading_error_tilt30_from_parameters_deg")):
            ratio = res[own] / pred[f"{key}_from_parameters"]
            assert low <= ratio <= BIN_RATIO, (seed, key, ratio, low)


@pytest.mark.parametrize("short", ["broad_03_undisturbed_slow_rotation_C",
                                   "broad_09_undisturbed_fast_rotation_with_breaks_B",
                                   "broad_31_disturbed_stationary_magnet_D"])
def test_parameter_part_as_compasscals_on_tuning_recordings(runner, short):
    """The tuning BROAD trials compasscal's full fit accepts (benchmarks/real/manifest.toml), every reading offered
    before the fit. The device's per-reading variance lies between the white noise it shares with compasscal's and
    compasscal's whole per-reading variance (its kept samples average away the structure that varies among a
    sample's readings, never add to it), and its rho lies below compasscal's where the structure persists from one
    reading to the next: its figure is at most compasscal's and at least compasscal's / sqrt(ratio x inflation)
    (ratio: compasscal's residual-to-noise variance ratio, inflation its correlation widening), each side widened
    by the noise floor's histogram bin (BIN_RATIO). Measured: 0.92-0.97 of compasscal's (1.95 / 0.78 = 2.5 before,
    at the default dip; 2.8 at the measured one)."""
    rec = read_recording(shared_data(f"real/broad/{short}.csv"), units="uT")
    rec = dataclasses.replace(rec, gyro_rad_s=None)
    pred, q, F = _python_parts(rec)
    check = q.model_check
    res = run_stream(runner, rec.mag, rec.accel_mps2, field_strength=F, uT_per_unit=1.0,
                     extra=f"10 2.5 {np.degrees(0.1):.9g} 60 {len(rec)} 9.80665")
    assert res["seen"] == len(rec)
    low = 1.0 / (BIN_RATIO * math.sqrt(max(check["residual_to_noise_variance_ratio"], 1.0)
                                       * q["covariance_inflation"]))
    for key, own in (("level", "heading_error_from_parameters_deg"),
                     ("tilt30", "heading_error_tilt30_from_parameters_deg")):
        ratio = res[own] / pred[f"{key}_from_parameters"]
        assert low <= ratio <= BIN_RATIO, (key, ratio, low)
    # the dip both predictions use: the median of the readings at rest (the device's gate |a| within 5 % of g,
    # compasscal's 2 % of the recording's g): within 1 deg (measured: 0.0-0.1)
    assert abs(res["prediction_dip_deg"] - pred["dip_deg"]) <= 1.0, (res["prediction_dip_deg"], pred)


def _rest_then_sphere(seed: int, accel_sign: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2000 readings at rest in one attitude (the sphere's first, with its noise), then the 2000-reading sphere."""
    sim = simulate(2000, motion="sphere", noise_std=0.3, seed=seed, dip_deg=60.0)
    rng = np.random.default_rng(seed + 100)
    rest_mag = sim.recording.mag[0] + rng.normal(scale=0.3, size=(2000, 3))
    rest_accel = np.tile(sim.recording.accel_mps2[0], (2000, 1))
    mag = np.concatenate([rest_mag, sim.recording.mag])
    accel = np.concatenate([rest_accel, sim.recording.accel_mps2]) * accel_sign
    return mag, accel


def _robust_std_deg(x: np.ndarray) -> float:
    """1.4826 x the median absolute deviation from the median (compasscal.pipeline.consistency.robust_std)"""
    return 1.4826 * float(np.median(np.abs(x - np.median(x))))


def test_dip_scatter_per_reading_misses_a_wrong_mounting_behind_a_long_rest(runner):
    """STATED LIMITATION (shared with compasscal): the dip scatter is a robust std over the readings at rest, as
    compasscal's check_model over its quasi-static samples, so it tolerates up to half of them being anything. An
    accelerometer with a flipped y axis makes the dip change with attitude and is refused `mounting` on a sphere
    (test_runtime_fit.py); rested first for half the stream in one attitude it is ACCEPTED: the rest's sample, half
    the readings, sets the median and its own dip's distance from it, ~0, the median absolute deviation. This test
    pins that behaviour so that a change of it is seen. Counting attitudes instead (one weight per coverage cell)
    caught this case but refused correct mountings on real recordings (BROAD 30 and 31, a magnet at rest; 09,
    fast rotation), where attitudes passed through in motion counted as much as a long rest.
    The figure is compasscal's: the same robust std computed here per reading from the true field and the flipped
    gravity, the rest's readings gated as the device's (|a| within 5 % of g: all are here), agrees within what the
    spacing explains; a correct mounting with the same rest passes within what the noise and the spacing explain."""
    extra = "10 2.5 5 60 4000 9.80665"
    flip = np.array([1.0, -1.0, 1.0])
    for seed in (0, 1):
        mag, accel = _rest_then_sphere(seed, flip)
        bad = run_stream(runner, mag, accel, extra=extra)
        assert bad["weights"].max() >= 0.5 * bad["seen"], bad["weights"].max()   # the rest: half the readings
        assert bad["state"] == "good", bad["status"]                              # the limitation
        sim = simulate(2000, motion="sphere", noise_std=0.3, seed=seed, dip_deg=60.0)   # _rest_then_sphere's
        field = np.concatenate([np.tile(sim.field_body[0], (2000, 1)), sim.field_body])
        grav = np.concatenate([np.tile(sim.recording.accel_mps2[0], (2000, 1)), sim.recording.accel_mps2]) * flip
        seen = bad["seen"]
        sin_dip = -np.einsum("ij,ij->i", field, grav) / (np.linalg.norm(field, axis=1) * np.linalg.norm(grav, axis=1))
        per_reading = _robust_std_deg(np.degrees(np.arcsin(np.clip(sin_dip[:seen], -1, 1))))
        bound = _dip_scatter_bound_deg(bad, 0.3, 0.0)
        assert per_reading < np.degrees(MODEL_MISFIT_LIMIT_RAD), per_reading
        assert abs(bad["dip_std_deg"] - per_reading) < bound, (bad["dip_std_deg"], per_reading, bound)
        mag, accel = _rest_then_sphere(seed, np.ones(3))
        good = run_stream(runner, mag, accel, extra=extra)
        assert good["state"] == "good", good["status"]
        assert 0 <= good["dip_std_deg"] < _dip_scatter_bound_deg(good, 0.3, 0.0), good["dip_std_deg"]


def test_the_site_dip_given_is_what_both_state_an_unmeasured_dip_at(runner):
    """config.dip_deg is compasscal's --dip-deg: a magnetometer-only sphere (simulated at a dip of 45 deg) given
    -45 deg is stated and judged at 45 by both (the sign, the hemisphere, aside), the parameter part as compasscal's
    within the tolerance of the steady-field test; not given (NAN), at the span's upper end; an accelerometer's
    measured dip wins over a given one. A dip beyond +-84.3 deg is a bad configuration, as compasscal refuses it."""
    sim = simulate(2000, motion="sphere", noise_std=0.3, seed=0, dip_deg=45.0)
    given = f"10 2.5 {np.degrees(0.1):.9g} -45 900 9.80665"
    res = run_stream(runner, sim.recording.mag, extra=given)
    assert res["state"] == "good", res["status"]
    assert (res["prediction_dip_source"], res["prediction_dip_deg"]) == ("given", 45.0)
    assert " dip_deg=45.0 dip=given " in res["status"]
    seen = res["seen"]
    rec = dataclasses.replace(sim.recording, mag=sim.recording.mag[:seen], accel_mps2=None, gyro_rad_s=None,
                              reference_heading_deg=None, t_s=sim.recording.t_s[:seen])
    pred, _, _ = _python_parts(rec, field_strength=50.0, dip_deg=-45.0)
    assert (pred["dip_source"], pred["dip_deg"]) == ("given", 45.0)
    n = res["count"]
    tol = 4 * (1 / math.sqrt(2 * (n - 9)) + 1 / math.sqrt(2 * (seen - 9)) + 1 / math.sqrt(seen))
    for key, own in (("level", "heading_error_from_parameters_deg"),
                     ("tilt30", "heading_error_tilt30_from_parameters_deg")):
        assert abs(res[own] / pred[f"{key}_from_parameters"] - 1) <= tol, (key, res[own], pred)
    assumed = run_stream(runner, sim.recording.mag)
    assert (assumed["prediction_dip_source"], assumed["prediction_dip_deg"]) == ("assumed", ASSUMED_DIP_DEG)
    assert " dip=assumed " in assumed["status"]
    # heading sees F cos(dip): the parameter part at 75 against 45, the same fit
    ratio = assumed["heading_error_from_parameters_deg"] / res["heading_error_from_parameters_deg"]
    cos_ratio = math.cos(math.radians(45.0)) / math.cos(math.radians(ASSUMED_DIP_DEG))
    assert 0.8 * cos_ratio < ratio < 1.2 * cos_ratio, (ratio, cos_ratio)
    measured = run_stream(runner, sim.recording.mag, sim.recording.accel_mps2, extra=given.replace("-45", "10"))
    assert measured["prediction_dip_source"] == "measured" and abs(measured["prediction_dip_deg"] - 45.0) < 1.0
    # beyond MAX_GIVEN_DIP_DEG (84.3: heading undefined near a magnetic pole) as compasscal refuses it; the status
    # line states the value given and dip=bad, not the assumed 75 nothing was stated at, and the range accepted
    # (|dip| <= 84.26, not a dip's +-90)
    for bad, said in (("91", "91.0"), ("-90.5", "-90.5"), ("inf", "inf"), ("90", "90.0"), ("-85", "-85.0")):
        refused = run_stream(runner, sim.recording.mag[:200], extra=given.replace("-45", bad))
        assert (refused["state"], refused["reason"]) == ("refused", "bad_config"), (bad, refused["status"])
        stated = f" dip_deg={said} dip=bad max_abs_dip_deg={MAX_GIVEN_DIP_DEG:.2f} "
        assert stated in refused["status"], refused["status"]
    inside = run_stream(runner, sim.recording.mag[:200], extra=given.replace("-45", "84"))
    assert inside["reason"] != "bad_config" and " dip_deg=84.0 dip=given " in inside["status"], inside["status"]


def test_the_runtime_refuses_the_dip_compasscal_refuses():
    """CC_MAX_GIVEN_DIP_DEG (compasscal_rt.h) is compasscal's MAX_GIVEN_DIP_DEG, to float32."""
    from cc_harness import RUNTIME

    header = (RUNTIME / "src" / "compasscal_rt.h").read_text()
    value = float(header.split("#define CC_MAX_GIVEN_DIP_DEG", 1)[1].split()[0].rstrip("f"))
    assert np.float32(value) == np.float32(MAX_GIVEN_DIP_DEG)


def test_a_fast_math_build_is_refused_by_the_compiler(tmp_path):
    """Under -ffast-math an unmeasured dip (NAN) was stated "given": the sources refuse to build there instead."""
    import shutil
    import subprocess

    from cc_harness import CFLAGS, RUNTIME

    gcc = shutil.which("gcc")
    if gcc is None:
        skip_or_fail("gcc not installed (.ci/run installs it)")
    for flag in ("-ffast-math", "-ffinite-math-only"):
        res = subprocess.run([gcc, *CFLAGS, flag, f"-I{RUNTIME / 'src'}", "-c", str(RUNTIME / "src" / "cc_calib.c"),
                              "-o", str(tmp_path / "cc_calib.o")], capture_output=True, text=True)
        assert res.returncode != 0 and "without -ffast-math" in res.stderr, (flag, res.stderr)
