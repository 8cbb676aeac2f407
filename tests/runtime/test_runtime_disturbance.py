"""A field that changes during collection (a magnet brought near, iron moved, a current switched on): the device
sees it as compasscal's pipeline does, by what the fit leaves beyond the sensor's noise, and refuses
(``field_not_steady``) when what that costs, added to the parameters' predicted heading error, exceeds the limit.

The rules are compasscal's (``pipeline.prediction.structure_misfit_deg``, ``pipeline.consistency.noise_floor`` and
``RESIDUAL_IN_PREDICTION_RATIO``, ``core.limits.MAX_HEADING_ERROR_DEG``), on the device's averaged samples in place
of compasscal's 1-s windows (runtime/src/cc_noise.c, cc_residual_checks). Tolerances:

* noise floor: the median of |second difference| lies in the right histogram bin (exact counts), interpolated
  within it, so it is within one bin's ratio 2^(1/4) (19 %) of the median of the same differences; the same
  readings calibrated with the device's result give compasscal's noise_floor.
* the figures from the buffer: recomputed here in float64 from the buffer the device prints (float32 values
  round-tripped exactly) and its own noise floor; float32 sums of n = 300 terms of size ~|rho| <= 0.1 and the
  subtraction m2 - m1^2 lose at most ~(n + 16) u of the larger term: 1e-3 relative plus 1e-7 absolute is ample.
* a steady field leaves a structure whose estimate is noise: each term (rho_i - c)^2 has mean nu / w_i and
  variance 2 (nu / w_i)^2, so the estimate's standard deviation is sqrt(2 sum omega_i^2 (nu / w_i)^2); it stays
  below 4 of those (and the centre's own dof only lowers it).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from _support.shared_data import shared_data
from cc_harness import U32
from compasscal.core.errors import FitRefused
from compasscal.core.limits import MAX_HEADING_ERROR_DEG
from compasscal.data.calibration import Calibration
from compasscal.io import read_recording
from compasscal.pipeline import run_calibration
from compasscal.pipeline.consistency import noise_floor
from compasscal.quality import figures as quality
from compasscal.simulation import simulate
from test_runtime_fit import run_stream

BIN_RATIO = 2.0 ** 0.25
DIRECTION = np.array([1.0, -0.5, 0.3]) / math.sqrt(1.34)


def _device_cal(res: dict, F: float, units: str = "uT") -> Calibration:
    return Calibration(offset=res["offset"], matrix=res["matrix"], field_strength=F, units=units, model="full")


SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))   # cc_sym: the order of s = sym(z d^T) and of sum a d d^T


def sums_as_matrices(ss_upper: np.ndarray, dd_sym: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sum a s s^T from its upper triangle (row by row) and sum a d d^T from cc_sym's order, as full matrices."""
    ss = np.zeros((6, 6))
    ss[np.triu_indices(6)] = ss_upper
    ss = ss + np.triu(ss, 1).T
    dd = np.zeros((3, 3))
    for k, (r, l) in enumerate(SYM):
        dd[r, l] = dd[l, r] = dd_sym[k]
    return ss, dd


def within_sum(res: dict, F: float) -> float:
    """sum a (y^T M d)^2 / F^4 from the device's printed sums (cc_noise.c, cc_within_sum), in float64: M = W^T W,
    y = z - q, q = o - within_ref, expanded over sum a s s^T, sum a s d^T, sum a d d^T."""
    M = res["matrix"].T @ res["matrix"] / F ** 2
    c = np.array([M[r, l] for r, l in SYM])
    g = M @ (res["offset"] - res["within_ref"])
    ss, dd = sums_as_matrices(res["within_ss"], res["within_dd"])
    return float(c @ ss @ c - 2.0 * c @ res["within_sd"] @ g + g @ dd @ g)


def _figures_from_buffer(res: dict, F: float, dip_deg: float = 60.0) -> tuple[float, float, float]:
    """(structure as heading deg, its noise-only standard deviation as structure, ratio) from the printed buffer and
    within-sample sums. The spread: the kept samples' terms (rho_i - c)^2 have mean nu / w_i and variance
    2 (nu / w_i)^2; each merge's a (y^T M d)^2 / F^4 mean nu and variance 2 nu^2, over the readings."""
    b = (res["buffer"] - res["offset"]) @ res["matrix"].T
    w = res["weights"]
    rho = np.linalg.norm(b, axis=1) / F - 1.0
    nu = (res["noise_floor"] / F) ** 2
    cell = quality.cell_index(b)
    per_cell = np.bincount(cell, weights=w)
    omega = w / (per_cell[cell] * np.count_nonzero(per_cell))
    # each merge adds one reading's white noise: the floor, or the samples' own w rho^2 / (n - 9) where lower
    white = min(nu, float(w @ rho ** 2) / (len(w) - 9))
    within = (within_sum(res, F) - white * res["within_merges"]) / w.sum()
    assert res["within_structure"] == pytest.approx(within, rel=1e-3, abs=1e-3 * nu)
    structure = max(omega @ rho ** 2 - (omega @ rho) ** 2 - omega @ (nu / w) + max(within, 0.0), 0.0)
    spread = math.sqrt(2.0 * np.sum((omega * nu / w) ** 2) + 2.0 * res["within_merges"] * (white / w.sum()) ** 2)
    ratio = 1.0 + (w @ rho ** 2 / nu - (len(w) - 9)) / w.sum()
    cos_dip = max(math.cos(math.radians(dip_deg)), 0.1)
    return math.degrees(math.sqrt(structure)) / cos_dip, spread, ratio


def _stepped(seed: int, step_uT: float) -> tuple[np.ndarray, object]:
    sim = simulate(1200, motion="sphere", noise_std=0.3, seed=seed)
    mag = sim.recording.mag.copy()
    mag[600:] += step_uT * DIRECTION     # half way through the readings the device collects (900)
    return mag, sim.recording


def _python_on(recording, mag: np.ndarray, seen: int, **options):
    """compasscal's full fit of exactly the readings the device was offered before its fit."""
    rec = dataclasses.replace(recording, mag=mag[:seen], accel_mps2=None, gyro_rad_s=None, reference_heading_deg=None,
                              t_s=None if recording.t_s is None else recording.t_s[:seen])
    return run_calibration(rec, model="full", field_strength=50.0, **options)


def test_steady_field_noise_floor_structure_and_ratio(runner):
    for seed in range(3):
        mag, recording = _stepped(seed, 0.0)
        res = run_stream(runner, mag)
        assert res["state"] == "good", res["reason"]
        seen = res["seen"]
        # the histogram's noise floor against compasscal's of the same readings, calibrated as the device does
        py_noise = noise_floor(_device_cal(res, 50.0).apply(mag[:seen]))
        assert abs(res["noise_floor"] / py_noise - 1.0) <= BIN_RATIO - 1.0, (res["noise_floor"], py_noise)
        structure_deg, spread, ratio = _figures_from_buffer(res, 50.0)
        assert res["structure_heading_deg"] == pytest.approx(structure_deg, rel=1e-3, abs=1e-7)
        assert res["residual_to_noise_ratio"] == pytest.approx(ratio, rel=1e-3)
        # noise only: the structure estimate within 4 of its standard deviations of 0
        assert math.radians(res["structure_heading_deg"] * 0.5) ** 2 <= 4 * spread + 10 * U32
        assert res["residual_to_noise_ratio"] < 20.0   # compasscal's RESIDUAL_IN_PREDICTION_RATIO
        # the merges' scatter, less one reading's white noise each, within 4 standard deviations of 0: the merges'
        # chi-square (sqrt(2 m) white / n) and the white estimate's own error times m / n (the samples'
        # sum w rho^2 / (n - 9): relative sd sqrt(2 / (n - 9)); the floor, where lower: its bin, 2^(1/2) - 1 in
        # variance). With the floor subtracted (0.44 uT where the noise is 0.3: motion adds to second differences)
        # it came out 7-13 sd below 0 and cut the between-sample structure.
        b = (res["buffer"] - res["offset"]) @ res["matrix"].T
        wr2 = float(res["weights"] @ (np.linalg.norm(b, axis=1) / 50.0 - 1.0) ** 2)
        nu, dof = (res["noise_floor"] / 50.0) ** 2, res["count"] - 9
        white, rel = (wr2 / dof, math.sqrt(2.0 / dof)) if wr2 / dof < nu else (nu, BIN_RATIO ** 2 - 1.0)
        m, n = res["within_merges"], float(np.sum(res["weights"]))
        sd = math.sqrt(2.0 * m + (rel * m) ** 2) * white / n
        assert abs(res["within_structure"]) <= 4.0 * sd, (res["within_structure"], sd, white, nu)
        # the prediction carries it in quadrature with the parameters' part
        assert res["heading_error_deg"] == pytest.approx(math.hypot(res["heading_error_from_parameters_deg"],
                                                                    res["structure_heading_deg"]), rel=1e-5)
        _python_on(recording, mag, seen)   # compasscal accepts the same readings too (raises if not)


def test_step_in_the_field_is_seen_and_refused_as_compasscal_refuses_it(runner):
    """A step of the field by 0-8 uT (up to 16 % of F) half way through collection: the structure grows with it;
    at 8 uT the device refuses and compasscal refuses the same readings. The device sees at most what compasscal
    sees of it: a sample averaging readings from before and after the step sits between the two fields. At 8 uT the
    parameter part alone refuses (``heading_error``, 3.0 deg): a misfit shared by half the readings is a residual
    correlated in time (rho = 0.95, the cap), which widens the covariance 39x, as compasscal widens its own
    (compasscal's parameter part 1.6 deg there, refused for its structure); up to 4 uT the parameters pass."""
    figures = []
    for step in (0.0, 2.0, 4.0, 8.0):
        mag, recording = _stepped(0, step)
        res = run_stream(runner, mag)
        figures.append(res["structure_heading_deg"])
        try:
            py_pred = _python_on(recording, mag, res["seen"]).calibration.quality["predicted_heading_error_deg"]
            py_structure, py_refused = py_pred["from_residual_structure"], False
        except FitRefused as refusal:
            py_structure, py_refused = math.inf, True
            # no accelerometer: both judge at the assumed dip span's upper end (75 deg), where compasscal may
            # refuse for its parameter part before its structure
            assert "residual structure" in str(refusal) or "the data determine it too poorly" in str(refusal)
        assert res["structure_heading_deg"] <= py_structure, step
        if step < 8.0:
            assert res["heading_error_from_parameters_deg"] <= MAX_HEADING_ERROR_DEG
        if step == 8.0:
            assert py_refused
            # the judgement's order (cc_calib.c: heading error before field_not_steady) and a parameter part over
            # the limit on its own give this one reason, deterministically for this seed
            assert res["heading_error_from_parameters_deg"] > MAX_HEADING_ERROR_DEG, res
            assert (res["state"], res["reason"]) == ("refused", "heading_error"), res
            assert f"reason={res['reason']}" in res["status"] and "noise_ratio=" in res["status"]
        if step == 0.0:
            assert res["state"] == "good" and not py_refused
    assert figures == sorted(figures) and figures[-1] > 10 * max(figures[0], 0.05), figures


@pytest.mark.parametrize("name", ["ckexplorer_acc_mag_log.csv", "broad/broad_03_undisturbed_slow_rotation_C.csv"])
def test_real_recording_noise_floor_and_acceptance_as_compasscal(runner, name):
    """Tuning recordings (benchmarks/real/manifest.toml): the device's noise floor is compasscal's of the same
    readings with the device's calibration, and both accept the readings the device was offered, the device
    with the structure in its prediction."""
    rec = read_recording(shared_data(f"real/{name}"), units="uT" if "broad" in name else None)
    py_all = run_calibration(rec, model="full").calibration
    F = py_all.field_strength
    res = run_stream(runner, rec.mag, rec.accel_mps2 if rec.has_accel else None, field_strength=F,
                     uT_per_unit=1.0 if py_all.units == "uT" else 0.0)
    assert res["state"] == "good", res["status"]
    seen = res["seen"]
    py_noise = noise_floor(_device_cal(res, F, py_all.units).apply(rec.mag[:seen]))
    assert abs(res["noise_floor"] / py_noise - 1.0) <= BIN_RATIO - 1.0, (res["noise_floor"], py_noise)
    assert res["structure_heading_deg"] > 0.0 and res["heading_error_deg"] <= MAX_HEADING_ERROR_DEG
    sub = dataclasses.replace(rec, **{k: None if getattr(rec, k) is None else getattr(rec, k)[:seen]
                                      for k in ("mag", "t_s", "accel_mps2", "gyro_rad_s", "reference_heading_deg")})
    run_calibration(sub, model="full", field_strength=F)   # raises FitRefused if compasscal refused them
