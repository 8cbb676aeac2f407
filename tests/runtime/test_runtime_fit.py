"""The on-device calibrator (cc_cal_*): the same optimum as compasscal's full fit on the same buffer, hard-iron
accuracy against the Cramer-Rao bound and against ArduPilot's CompassCalibrator, refusals and the state machine.

Float32 tolerance of the fit (u = 2^-24). Both sides minimise the same weighted normalised residual over the same
float32 buffer, so they differ only by where float32 arithmetic lets the C iteration stop. At the float64 optimum
the gradient is zero; the C side evaluates it as a sum over N samples of w_i J_ij r_i, each r_i computed with an
absolute error <= 16 u (|W y| ~ 1 after conditioning) and the sum adding <= N u relative error, so its gradient
error is bounded by dg_j = u sum_i w_i |J_ij| (N |r_i| + 16). A stationary point of the float32 gradient lies
within |dp| <= |H^-1| dg of the float64 one (H = J^T W J), plus the stop rule (step <= 1e-6 |p|) and the rounding
of p itself (8 u |p|). In data units the offset moves by s |dp| (s the conditioning scale). The test computes this
bound from compasscal's own Jacobian at its solution."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from cc_harness import U32, floats, fmt
from compasscal.estimators import crlb
from compasscal.quality import figures as quality
from compasscal.core.errors import FitRefused
from compasscal.estimators import _geometric as G
from compasscal.estimators import full
from compasscal.pipeline import run_calibration
from compasscal.pipeline.assumed_dip import DIP_SPAN_DEG
from compasscal.simulation import simulate
from benchmarks.peers import ardupilot as ap


def run_stream(runner, mag, accel=None, field_strength=50.0, uT_per_unit=1.0, extra="", finish=True):
    mag = np.asarray(mag, dtype=np.float32)
    lines = [f"calinit {field_strength:.9g} {uT_per_unit:.9g} {extra}".strip()]
    if accel is None:
        lines += [f"s {fmt(m)}" for m in mag]
    else:
        lines += [f"s {fmt(m)} {fmt(a)}" for m, a in zip(mag, np.asarray(accel, dtype=np.float32))]
    if not finish:
        return {"status": runner.run(lines + ["status"])[-1]}
    out = runner.run(lines + ["finish", "status", "within", "buffer"])
    head = out[0].split()
    values = np.array([float(x) for x in out[1].split()])
    spacing = out.pop(2).split()
    within = [float(x) for x in out.pop(3).split()]
    bw = floats(out[3:-1]) if len(out) > 4 else np.zeros((0, 4))
    return {"state": head[1], "reason": head[2], "count": int(head[3]), "seen": int(head[4]),
            "offset": values[:3], "matrix": values[3:12].reshape(3, 3), "fitness_rms": values[12],
            "fitness_pct": values[13], "coverage_pct": values[14], "heading_error_deg": values[15],
            "dip_std_deg": values[16], "dip_mean_deg": values[17], "offset_std": values[18:21],
            "heading_error_tilt30_deg": values[21], "residual_to_noise_ratio": values[22],
            "noise_floor": values[23], "beyond_noise_heading_deg": values[24], "structure_heading_deg": values[25],
            "heading_error_from_parameters_deg": values[26], "heading_error_tilt30_from_parameters_deg": values[27],
            "prediction_dip_deg": values[28],
            "prediction_dip_source": ("assumed", "given", "measured")[int(values[29])],
            "spacing": float(spacing[1]), "accel_seen": int(spacing[3]), "accel_at_gravity": int(spacing[4]),
            "status": out[2], "buffer": bw[:, :3].astype(np.float32).astype(np.float64), "weights": bw[:, 3],
            "down": bw[:, 4:7] if bw.shape[1] >= 7 else np.zeros((0, 3)),
            # the within-sample sums (compasscal_rt.h): reference, sum a s s^T (upper triangle), sum a s d^T,
            # sum a d d^T, merges, and the scatter they give (per reading, less the noise)
            "within_ref": np.float32(within[:3]).astype(np.float64), "within_ss": np.array(within[3:24]),
            "within_sd": np.array(within[24:42]).reshape(6, 3), "within_dd": np.array(within[42:48]),
            "within_merges": int(within[48]), "within_structure": within[49]}


def variance_scale(res: dict, F: float) -> float:
    """What the device multiplies its fit's sigma^2 = sum w r^2 / (n - 9) by (cc_residual_checks), from what it
    printed: white noise v = min(noise floor^2, sum w rho^2 / (n - 9)) (rho = |b| / F - 1 of the kept samples),
    structure e = (sum w rho^2 - (n - 9) v) / readings, lag-1 rho = e / (v + e) (at most 0.95) and the scale
    (v + e) (1 + rho) / (1 - rho) (n - 9) / sum w rho^2; 1 without a noise floor."""
    if not res["noise_floor"] > 0:
        return 1.0
    b = (res["buffer"] - res["offset"]) @ res["matrix"].T
    w = res["weights"]
    wr2 = float(w @ (np.linalg.norm(b, axis=1) / F - 1.0) ** 2)
    dof = len(w) - 9
    white = min((res["noise_floor"] / F) ** 2, wr2 / dof)
    excess = max(wr2 - dof * white, 0.0) / w.sum()
    lag1 = min(excess / (white + excess), 0.95)
    return (white + excess) * (1 + lag1) / (1 - lag1) * dof / wr2


def float32_offset_bound(buf, w, fit) -> np.ndarray:
    c, s = G.condition(buf)
    x = (buf - c) / s
    p = np.concatenate([(fit.offset - c) / s, G.vec_from_sym(fit.matrix * s / fit.field_strength)])
    r, JT = full._resjac(p, np.ascontiguousarray(x.T), None)
    H = (JT * w) @ JT.T
    n = buf.shape[0]
    dg = U32 * (np.abs(JT) * w) @ (n * np.abs(r) + 16.0)
    dp = np.abs(np.linalg.inv(H)) @ dg + (1e-6 + 8 * U32) * np.linalg.norm(p)
    return s * dp[:3]


def condition_of_normal_matrix(buf, w, fit) -> float:
    c, s = G.condition(buf)
    p = np.concatenate([(fit.offset - c) / s, G.vec_from_sym(fit.matrix * s / fit.field_strength)])
    _, JT = full._resjac(p, np.ascontiguousarray(((buf - c) / s).T), None)
    return float(np.linalg.cond((JT * w) @ JT.T))


def test_same_optimum_as_python_full_fit_on_the_same_buffer(runner):
    for seed in range(3):
        sim = simulate(1500, motion="sphere", noise_std=0.3, seed=seed)
        res = run_stream(runner, sim.recording.mag)
        assert res["state"] == "good"
        py = full.fit(res["buffer"], field_strength=50.0, weights=res["weights"])
        bound = float32_offset_bound(res["buffer"], res["weights"], py)
        assert np.all(np.abs(res["offset"] - py.offset) <= bound), (res["offset"] - py.offset, bound)
        assert np.max(np.abs(res["matrix"] - py.matrix)) <= 1e-4 * np.max(np.abs(py.matrix))
        assert bound.max() < 0.05 * res["offset_std"].min()   # float32 costs < 5 % of the statistical error
        # the uncertainty figures compasscal reports: offset std and predicted heading error (level, 30 deg tilt)
        # from sigma^2 (J^T W J)^-1, sigma^2 the per-reading variance widened for correlation (``variance_scale``
        # times the buffer fit's per-sample one). Float32: J^T W J sums N terms (relative error <= (N + 16) u), its
        # inverse multiplies that by cond(H); the heading error is the square root of a quadratic form in it; the
        # scale's sums add N u each (as the gradient's)
        rel = condition_of_normal_matrix(res["buffer"], res["weights"], py) * (300 + 16) * U32 + 1e-5
        cov = py.covariance * variance_scale(res, 50.0)
        assert np.allclose(res["offset_std"], np.sqrt(np.diag(cov)[:3]), rtol=rel)
        # no accelerometer, no dip given: stated at compasscal's assumed span's upper end, as compasscal states it
        assert (res["prediction_dip_source"], res["prediction_dip_deg"]) == ("assumed", DIP_SPAN_DEG[1])
        pred = quality.predicted_heading_error_deg(py.matrix, cov, 50.0, DIP_SPAN_DEG[1])
        assert abs(res["heading_error_from_parameters_deg"] / pred["level"] - 1) <= rel
        assert abs(res["heading_error_tilt30_from_parameters_deg"] / pred["tilt30"] - 1) <= rel
        # coverage: the same 100 cells as compasscal.quality.figures, on the buffer calibrated with the device's result
        calibrated = (res["buffer"] - res["offset"]) @ res["matrix"].T
        assert res["coverage_pct"] == pytest.approx(100 * quality.coverage(calibrated).field_fraction, abs=1.0)
        # every offered reading is in the buffer, as a sample or averaged into one
        assert res["weights"].sum() == res["seen"]
        # the buffer filled: it holds 300 samples, or made room for new directions by widening its spacing
        assert res["count"] == 300 or res["spacing"] > 1.2 * 2 * 50.0 * np.sin(np.radians(6.3) / 2)


def test_hard_iron_rmse_near_the_cramer_rao_bound_and_better_than_ardupilot(runner):
    """K simulated full spheres (2000 samples, 0.3 uT noise): the RMSE over seeds against the bound of the readings
    the device was offered (the fit starts once the buffer is full and 900 were offered, so the rest of the stream
    is not seen). Target 1.2x the bound; the RMSE of K seeds scatters: its ratio stays below
    sqrt(chi2.ppf(0.999, 3K) / 3K) with probability 0.999, which the limit includes. ArduPilot's re-implementation
    (benchmarks/peers/ardupilot.py) runs on the same streams."""
    K = 30
    err_c, err_ap, bound2 = [], [], []
    for seed in range(K):
        sim = simulate(2000, motion="sphere", noise_std=0.3, seed=seed)
        res = run_stream(runner, sim.recording.mag)
        assert res["state"] == "good"
        seen = res["seen"]
        bound2.append(crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, sim.field_body[:seen],
                                           0.3)["offset_rmse_bound"] ** 2)
        err_c.append(np.sum((res["offset"] - sim.truth.offset) ** 2))
        strict, _ = ap.calibrate(sim.recording.mag)
        assert strict.offset is not None
        err_ap.append(np.sum((strict.offset - sim.truth.offset) ** 2))
    ratio = np.sqrt(np.mean(err_c) / np.mean(bound2))
    assert ratio <= 1.2 * np.sqrt(stats.chi2.ppf(0.999, 3 * K) / (3 * K)), ratio
    assert np.sqrt(np.mean(err_c)) < np.sqrt(np.mean(err_ap)), (np.mean(err_c), np.mean(err_ap))


@pytest.mark.parametrize("motion,tilt", [("turn", 20), ("tilt", 5), ("tilt", 10), ("tilt", 20), ("tilt", 30),
                                         ("tilt", 45), ("tilt", 90), ("sphere", 20)])
def test_accepts_and_refuses_as_python_does(runner, motion, tilt):
    """From a yaw-only turn through tilt-limited motion to a full sphere: the device accepts exactly what
    compasscal's full fit accepts; where compasscal refuses for poor coverage (or a heading error the data cannot
    bound), the device refuses with a reason."""
    sim = simulate(2000, motion=motion, max_tilt_deg=tilt, noise_std=0.3, seed=0)
    try:
        run_calibration(sim.recording, model="full", field_strength=50.0)
        python_accepts = True
    except FitRefused:
        python_accepts = False
    res = run_stream(runner, sim.recording.mag, sim.recording.accel_mps2)
    assert (res["state"] == "good") == python_accepts, (res["state"], res["reason"])
    if not python_accepts:
        assert res["reason"] in ("poor_coverage", "ill_conditioned", "heading_error")
        assert "state=refused" in res["status"] and f"reason={res['reason']}" in res["status"]


def _dip_scatter_bound_deg(res, noise_std, accel_noise, F=50.0, g=9.80665):
    """The dip scatter of a correct mounting: the magnetometer noise (noise / F rad) and the accelerometer noise
    (accel_noise / g rad) of a one-reading sample, and the averaging within the spacing angle theta: a kept sample of
    n readings spread over the cap (radius theta, per-axis spread theta / 2) whose gravity directions differ by
    rotations about the field has a dip error of std theta / 2 * sqrt(n - 1) / n <= theta / 4 (n = 2)."""
    theta = np.degrees(2 * np.arcsin(res["spacing"] / (2 * F)))
    return float(np.hypot(np.hypot(np.degrees(noise_std / F), np.degrees(accel_noise / g)), theta / 4))


@pytest.mark.parametrize("n,accel_noise,seed,fit_after", [(2000, 0.0, 5, 900), (12000, 0.0, 0, 12000),
                                                          (6000, 0.5, 0, 6000), (2000, 0.5, 0, 900)])
def test_full_sphere_with_accelerometer_passes_the_mounting_check(runner, n, accel_noise, seed, fit_after):
    """A correct mounting passes, also after the spacing widened (12000 readings) and with 0.5 m/s^2 of accel
    noise (6000 readings: refused `mounting` when a sample's gravity averaged fewer readings than its field); the
    scatter stays within what the noise and the spacing explain. A flipped accel axis is refused."""
    sim = simulate(n, motion="sphere", noise_std=0.3, seed=seed, dip_deg=60.0)
    accel = sim.recording.accel_mps2 + np.random.default_rng(seed).normal(scale=accel_noise, size=(n, 3))
    extra = f"5 2.5 5 60 {fit_after} 9.80665"
    res = run_stream(runner, sim.recording.mag, accel, extra=extra)
    assert res["state"] == "good", res
    bound = _dip_scatter_bound_deg(res, 0.3, accel_noise)
    assert abs(res["dip_mean_deg"] - 60.0) < 1.0 and 0 <= res["dip_std_deg"] < bound, (res["dip_std_deg"], bound)
    # an accelerometer with a flipped axis: the dip now changes with attitude and the mounting is refused
    bad = run_stream(runner, sim.recording.mag, accel * np.array([1.0, -1.0, 1.0]), extra=extra)
    assert bad["state"] == "refused" and bad["reason"] == "mounting"


def test_zero_accel_between_slow_accel_readings_is_not_a_unit_error(runner):
    """Firmware that passes a zeroed accel struct when no new accel sample arrived (accel at 1/20 of the mag rate):
    the zeros are not readings, so the units check sees only the real ones and the mounting check runs (fit after
    all 2000 readings: the check needs 100 at rest, compasscal's MIN_DIP_SAMPLES)."""
    sim = simulate(2000, motion="sphere", noise_std=0.3, seed=1, dip_deg=60.0)
    accel = np.zeros_like(sim.recording.accel_mps2)
    accel[::20] = sim.recording.accel_mps2[::20]
    defaults = f"10 3.0 {np.degrees(0.1):.9g} 60 2000 9.80665"
    res = run_stream(runner, sim.recording.mag, accel, extra=defaults)
    assert res["state"] == "good", res
    # every 20th of the readings offered before the fit, and all of them at gravity
    assert res["accel_seen"] == res["accel_at_gravity"] == -(-res["seen"] // 20) == 100
    assert abs(res["dip_mean_deg"] - 60.0) < 1.0 and res["dip_std_deg"] >= 0.0
    # a real unit error is still caught: the same stream in g declared as m/s^2
    wrong = run_stream(runner, sim.recording.mag, accel / 9.80665, extra=defaults)
    assert (wrong["state"], wrong["reason"]) == ("refused", "accel_units")


def test_state_machine(runner):
    sim = simulate(2000, motion="sphere", noise_std=0.3, seed=6)
    few = run_stream(runner, sim.recording.mag[:40], finish=True)
    assert (few["state"], few["reason"]) == ("refused", "too_few_samples")
    collecting = run_stream(runner, sim.recording.mag[:200], finish=False)
    assert "state=collecting" in collecting["status"] and "seen=200" in collecting["status"]
    # wrong units: a stream in mGauss declared as uT is an implausible 500 uT field
    wrong = run_stream(runner, sim.recording.mag * 10.0, field_strength=500.0, uT_per_unit=1.0)
    assert (wrong["state"], wrong["reason"]) == ("refused", "implausible_field")
    right = run_stream(runner, sim.recording.mag * 10.0, field_strength=500.0, uT_per_unit=0.1)
    assert right["state"] == "good"
    # no field strength: refused at once, before any reading is taken
    for bad in (0.0, -50.0, float("nan")):
        res = run_stream(runner, sim.recording.mag[:400], field_strength=bad)
        assert (res["state"], res["reason"], res["count"]) == ("refused", "bad_config", 0)


def test_residual_figure_is_per_reading_as_compasscal_measures_it(runner):
    """fitness_pct is compasscal's relative_field_scatter: the RMS radial residual per reading. Three spikes (a
    reading 50 % off, each a kept sample of one reading) among 3000 readings of 0.3 uT noise: per reading they add
    3 x 25^2 / 3000 uT^2; counted once per kept sample (the figure before), 3 x 25^2 / 300, 10x that. Truth: the
    device's own calibration applied to every reading it was offered. Its estimate sum w r^2 + (sum w - count)
    noise_floor^2 differs from that by the noise floor's histogram bin (<= 1.19^2 - 1 of sigma^2), the chi-square
    spread of the readings' scatter about their sample means (4 sqrt(2 / (N - count)) sigma^2), and the curvature of
    a cap of chord radius s (readings spread over it sit up to s^2 / 2F farther out than their mean): mean squares."""
    sim = simulate(3000, motion="sphere", noise_std=0.3, seed=2)
    mag, o, F = sim.recording.mag.copy(), sim.truth.offset, sim.truth.field_strength
    for i in (10, 40, 70):   # early: each becomes a kept sample of its own
        mag[i] = o + 1.5 * (mag[i] - o)
    res = run_stream(runner, mag, extra=f"10 2.5 {np.degrees(0.1):.9g} 60 3000 9.80665")
    assert res["state"] == "good", res
    b = (mag[:res["seen"]].astype(np.float32).astype(np.float64) - res["offset"]) @ res["matrix"].T
    per_reading_ms = float(np.mean((np.linalg.norm(b, axis=1) - F) ** 2))
    sigma2 = res["noise_floor"] ** 2
    tol = (1.19 ** 2 - 1) * sigma2 + 4 * np.sqrt(2 / (res["seen"] - res["count"])) * sigma2 \
        + (res["spacing"] ** 2 / (2 * F)) ** 2
    device_ms = (res["fitness_pct"] / 100 * F) ** 2
    assert abs(device_ms - per_reading_ms) <= tol, (device_ms, per_reading_ms, tol)
    # the spikes are in it, once per reading: their share alone, 3 x 25^2 / 3000, is most of it
    assert per_reading_ms > 3 * (0.5 * F) ** 2 / 3000
