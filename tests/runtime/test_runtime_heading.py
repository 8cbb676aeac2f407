"""cc_heading_from_accel / cc_heading_from_pitch_roll against compasscal.geometry.heading, and the true heading with its
uncertainty terms.

Tolerance from float32 rounding (u = 2^-24). Pitch and roll come from atan2f/sqrtf of float32 specific force: each
of those is within a few ulp, so the angles are within 8 u rad (plus the degree conversion). The level-frame
components are sums of three products of |b| with sines/cosines (each within 2 ulp), so |error| <= 12 u |b| plus the
effect of the angle errors (<= 8 u |b| per angle, two angles). The heading psi = atan2(-Hy, Hx) moves by at most
|dH| / H, H the horizontal field, so tol_heading = (12 + 16) u |b| / H rad plus 4 ulp of atan2 and of the wrap
(8 u * 360 deg). Samples flagged unreliable on either side (gimbal, weak field) are compared on flags only."""

from __future__ import annotations

import numpy as np

from cc_harness import U32, floats, fmt, f32
from compasscal.geometry.heading import heading_from_accel, tilt_compensated_heading
from compasscal.geometry.attitude import tilt_from_pitch_roll_deg
from compasscal.simulation import simulate


def _wrap180(d):
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def _compare(out, field_body, py):
    b = np.linalg.norm(field_body, axis=1)
    H = np.hypot(py.field_level[:, 0], py.field_level[:, 1])
    ok = ~py.unreliable & (H > 0.1 * b)
    tol = np.degrees(28 * U32 * b[ok] / H[ok]) + 8 * U32 * 360
    assert np.all(np.abs(_wrap180(out[ok, 0] - py.heading_deg[ok])) <= tol)
    assert np.all(np.abs(out[ok, 1] - py.pitch_deg[ok]) <= np.degrees(8 * U32) + 4 * U32 * 90)
    assert np.all(np.abs(_wrap180(out[ok, 2] - py.roll_deg[ok])) <= np.degrees(8 * U32) + 4 * U32 * 180)
    assert np.all(np.abs(out[:, 6:9] - py.field_level) <= 48 * U32 * b[:, None])
    assert np.all((out[:, 0] >= 0) & (out[:, 0] < 360))
    return ok


def test_heading_from_accel_matches_python(runner):
    sim = simulate(2000, motion="random", seed=3)
    field_body = f32(sim.field_body)
    accel = f32(sim.recording.accel_mps2)
    out = floats(runner.run([f"head {fmt(b)} {fmt(a)}" for b, a in zip(field_body, accel)]))
    py = heading_from_accel(field_body, accel)
    ok = _compare(out, field_body, py)
    assert ok.mean() > 0.9
    flags = out[:, 9].astype(int)
    gimbal = (flags & 1) != 0
    weak = (flags & 2) != 0
    # flags agree except where the sample sits within rounding of a threshold (none in practice)
    assert np.mean(gimbal == py.gimbal) > 0.999
    assert np.mean((gimbal | weak) == py.unreliable) > 0.999
    # measured dip (the mounting / disturbance indicator) and the heading error term per tilt
    from compasscal.geometry.heading import measured_dip_deg
    assert np.all(np.abs(out[:, 3] - measured_dip_deg(field_body, accel)) <= np.degrees(32 * U32) + 90 * 8 * U32)
    assert np.allclose(out[:, 4], tilt_from_pitch_roll_deg(py.pitch_deg, py.roll_deg), atol=0.01)


def test_heading_from_pitch_roll_and_edge_cases(runner):
    rng = np.random.default_rng(7)
    b = f32(rng.normal(size=(500, 3)) * 30)
    pitch = f32(rng.uniform(-89, 89, 500))
    roll = f32(rng.uniform(-180, 180, 500))
    out = floats(runner.run([f"headpr {fmt(v)} {fmt([p, r])}" for v, p, r in zip(b, pitch, roll)]))
    _compare(out, b, tilt_compensated_heading(b, pitch, roll))
    # level, due north / east / south / west (FRD: east is -y in the level frame's heading sense)
    edge = floats(runner.run(["headpr 20 0 40 0 0", "headpr 0 -20 40 0 0", "headpr -20 0 40 0 0",
                              "headpr 0 20 40 0 0", "headpr 0 0 40 0 0", "headpr 20 0 40 89.5 0",
                              "head 20 0 40 0 0 0", "headpr nan 0 40 0 0"]))
    assert np.allclose(edge[:4, 0], [0, 90, 180, 270], atol=1e-4)
    assert [int(f) for f in edge[4:, 9]] == [2, 1, 4, 8 | 2]


def test_true_heading_and_uncertainty_as_heading_table(runner):
    """True heading = magnetic + declination wrapped; uncertainty = hypot(calibration term at the tilt,
    declination uncertainty) with the calibration term interpolated in tilt as compasscal.heading.table does."""
    from compasscal.data.calibration import Calibration
    from compasscal.heading.tilt_source import predicted_calibration_error
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full",
                      quality={"predicted_heading_error_deg": {"level": 0.4, "tilt30": 0.9}})
    tilts = np.array([0.0, 10.0, 29.0, 45.0])
    lines = ["cal 0 0 0 1 0 0 0 1 0 0 0 1 0 0 0 0 50 0.4 0.9"]
    # headpr with roll only: tilt = |roll|
    lines += [f"headpr 20 0 40 0 {t:.9g}" for t in tilts]
    lines += ["true 350 15.5 0.4 0.3", "true 10 -20 -1 0.5"]
    out = runner.run(lines)
    cal_err = floats(out[:4])[:, 5]
    assert np.allclose(cal_err, predicted_calibration_error(cal, tilts), atol=1e-5)
    true1, unc1 = map(float, out[4].split())
    true2, unc2 = map(float, out[5].split())
    assert abs(true1 - 5.5) < 1e-4 and abs(unc1 - 0.5) < 1e-6
    assert abs(true2 - 350.0) < 1e-4 and abs(unc2 - 0.5) < 1e-6   # a missing calibration term counts as 0


def test_sincos_matches_numpy_and_gives_nan_for_nan_and_inf(runner, rng):
    """cc_sincos (the calibrator's angles, no libm): for |x| < 2^13 pi/2 the three-part reduction is exact and the
    Taylor remainders are below 2e-9 on |r| <= pi/4, so the error is float32 rounding over about eight operations:
    8 x 2^-23 of values within 1. NaN and +-inf give NaN (the quadrant's int conversion of a NaN was undefined)."""
    x = np.concatenate([rng.uniform(-1e4, 1e4, 500), rng.uniform(-7.0, 7.0, 500), [0.0, -0.0, np.pi / 4]])
    x = x.astype(np.float32)
    out = np.array([[float(v) for v in line.split()] for line in runner.run([f"sincos {v:.9g}" for v in x])])
    xd = x.astype(float)
    tol = 8 * 2.0 ** -23
    assert np.max(np.abs(out[:, 0] - np.sin(xd))) < tol and np.max(np.abs(out[:, 1] - np.cos(xd))) < tol
    for bad in runner.run(["sincos nan", "sincos inf", "sincos -inf"]):
        assert all(np.isnan(float(v)) for v in bad.split()), bad
