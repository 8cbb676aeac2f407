"""cc_apply against Calibration.apply: calibrated = W (raw - o - c s), float32 on the C side.

Tolerance from float32 rounding (u = 2^-24): the C side holds o, W, c rounded to float32 (relative error u each)
and computes d_j = raw_j - o_j - c_j s (two subtractions and a product: |error| <= 3 u (|raw_j| + |o_j| + |c_j s|)
with the constants' own rounding), then out_i = sum_j W_ij d_j (a product and two additions per term, plus W_ij's
rounding: 4 u |W_ij d_j| more). Together |out_i - exact_i| <= 8 u sum_j |W_ij| (|raw_j| + |o_j| + |c_j s|); the
test uses that bound (8 is the count of roundings on the longest path, rounded up)."""

from __future__ import annotations

import numpy as np

from compasscal.data.calibration import Calibration
from cc_harness import U32, floats, fmt, f32


def _cal_line(cal: Calibration, signal_code: int = 0, F: float | None = None, pred=(-1.0, -1.0)) -> str:
    c = np.zeros(3) if cal.interference is None else np.asarray(cal.interference["coefficients"], dtype=float)
    return (f"cal {fmt(cal.offset)} {fmt(cal.matrix)} {fmt(c)} {signal_code} "
            f"{fmt([F or cal.field_strength])} {fmt(pred)}")


def _bound(cal: Calibration, raw: np.ndarray, signal: np.ndarray) -> np.ndarray:
    c = np.zeros(3) if cal.interference is None else np.asarray(cal.interference["coefficients"], dtype=float)
    d = np.abs(raw) + np.abs(cal.offset) + np.abs(signal[:, None] * c)
    return 8 * U32 * d @ np.abs(cal.matrix).T


def _random_cal(rng, interference: dict | None) -> Calibration:
    a = rng.uniform(-0.1, 0.1, (3, 3))
    return Calibration(offset=rng.uniform(-80, 80, 3), matrix=np.eye(3) + a, field_strength=50.0, units="uT",
                       model="full", interference=interference)


def test_apply_matches_python_within_float32_rounding(runner, rng):
    for interference in (None, {"signal": "current", "coefficients": [0.8, -0.3, 1.9], "units": "uT/A"}):
        cal = _random_cal(rng, interference)
        raw = f32(rng.uniform(-150, 150, (500, 3)))
        signal = f32(rng.uniform(0, 30, 500)) if interference else np.zeros(500)
        lines = [_cal_line(cal, 1 if interference else 0)] + [f"apply {fmt(r)} {fmt([s])}"
                                                               for r, s in zip(raw, signal)]
        out = floats(runner.run(lines))
        expected = cal.apply(raw, signal if interference else None)
        err = np.abs(out - expected)
        assert np.all(err <= _bound(cal, raw, signal)), float(np.max(err / _bound(cal, raw, signal)))
        if interference:  # the term matters: without it the answer would be far off
            assert np.max(np.abs(out - cal.apply(raw - signal[:, None] * 0.0, np.zeros(500)))) > 1.0


def test_signal_is_ignored_without_interference_term(runner, rng):
    cal = _random_cal(rng, None)
    lines = [_cal_line(cal, 0), "apply 10 20 30 0", "apply 10 20 30 55"]
    out = floats(runner.run(lines))
    assert np.array_equal(out[0], out[1])
