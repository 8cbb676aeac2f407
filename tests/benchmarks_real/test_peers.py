"""The benchmark's peers (benchmarks/peers/) against simulated truth, tolerances from the noise.

Hard-iron error of a good ellipsoid fit on full-sphere data: ~3 sigma / sqrt(N) per component (the Cramér–Rao bound,
estimation notes); an algebraic fit adds a bias of order sigma^2 / R. The tolerances are 6x the bound (a 1-in-1e8
miss for a Gaussian error) plus that bias.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from compasscal.flight.linear import unpack  # noqa: E402
from peers.ellipse2d import horizontal_calibration  # noqa: E402
from peers.ellipsoid import fit_ellipsoid_algebraic  # noqa: E402
from peers.fang import fit_fang  # noqa: E402
from compasscal.export.form import ARDUPILOT_LIMITS, PX4_LIMITS  # noqa: E402
from peers.magfit import OFFSETS_RANGE_MGAUSS, magfit_choice, magfit_fits  # noqa: E402
from compasscal.data.recording import Recording  # noqa: E402

SIGMA, N, R = 0.3, 4000, 45.0
D = np.array([[1.08, 0.04, 0.02], [0.04, 0.95, -0.03], [0.02, -0.03, 1.01]]) * R
O = np.array([12.0, -30.0, 7.0])
TOL = 6 * 3 * SIGMA / np.sqrt(N) + SIGMA ** 2 / R


def sphere_points(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(N, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u @ D.T + O + rng.normal(scale=SIGMA, size=(N, 3))


@pytest.mark.parametrize("fit", [fit_ellipsoid_algebraic, fit_fang])
def test_ellipsoid_peers_recover_the_hard_iron_and_the_shape(fit):
    m = sphere_points(3)
    cal = fit(m, "uT")
    assert np.all(np.abs(cal.offset - O) < TOL), (cal.offset - O, TOL)
    # the shape: W D is a rotation times a scale, so |W D u| is constant to the noise over the radius
    rng = np.random.default_rng(4)
    u = rng.normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    radius = np.linalg.norm(u @ (cal.matrix @ D).T, axis=1)
    assert np.std(radius) / np.mean(radius) < 10 * SIGMA / (R * np.sqrt(N)) * np.sqrt(10)


def test_fang_refuses_what_is_not_an_ellipsoid():
    rng = np.random.default_rng(5)
    with pytest.raises(ValueError):
        fit_fang(rng.normal(size=(200, 3)) * [50, 50, 0.0] + [0, 0, 1.0], "uT")


def test_two_d_ellipse_recovers_the_horizontal_offset_of_a_level_turn():
    """A level turn through 720 deg, 5 % horizontal soft iron: the horizontal centre within 6x its bound
    (2 sigma / sqrt(N) for a circle), and the calibrated horizontal field a circle of radius H."""
    rng = np.random.default_rng(6)
    psi = np.linspace(0, 4 * np.pi, N)
    H, Z = 20.0, 44.0
    b = np.column_stack([H * np.cos(psi), -H * np.sin(psi), np.full(N, Z)])
    A = np.array([[1.05, 0.02, 0.0], [0.02, 0.97, 0.0], [0.0, 0.0, 1.0]])
    m = b @ A.T + O + rng.normal(scale=SIGMA, size=(N, 3))
    rec = Recording(mag=m, units="uT")
    cal, info = horizontal_calibration(rec, H, Z, 0.0, 0.0)
    tol = 6 * 2 * SIGMA / np.sqrt(N) * 1.05
    assert np.all(np.abs(cal.offset[:2] - O[:2]) < tol), (cal.offset[:2] - O[:2], tol)
    h = np.hypot(*cal.apply(m)[:, :2].T)
    assert abs(np.mean(h) - H) < 6 * SIGMA / np.sqrt(N) + SIGMA ** 2 / H and np.std(h) < 2 * SIGMA


def test_magfit_offsets_fit_recovers_the_truth_and_checks_its_ranges():
    """expected = raw + OFS: the offsets fit returns o (compasscal's convention raw = b + o) within 6 sigma/sqrt(N)
    (weights below 1 raise the variance a little: x1.5), and a 2000 mGauss offset is invalid by MAGFit's ranges."""
    rng = np.random.default_rng(8)
    u = rng.normal(size=(N, 3))
    b = R * u / np.linalg.norm(u, axis=1, keepdims=True)
    raw = b + O + rng.normal(scale=SIGMA, size=(N, 3))
    fits = {f.name: f for f in magfit_fits(raw, b, None, "uT")}
    assert set(fits) == {"offsets", "scale", "iron"}
    _, o, _ = unpack(fits["offsets"].theta, "offsets", False)
    assert np.all(np.abs(o - O) < 1.5 * 6 * SIGMA / np.sqrt(N)) and fits["offsets"].valid
    far = b + np.array([OFFSETS_RANGE_MGAUSS / 10 * 1.4, 0.0, 0.0])   # 2100 mGauss = 210 uT
    assert not {f.name: f for f in magfit_fits(far, b, None, "uT")}["offsets"].valid


def test_magfit_choice_ranks_by_the_held_back_residual_among_valid_fits():
    """raw = b / 1.1 + o + noise: MAGFit's fits chosen by the inner held-back criterion. The scale (or iron) fit
    explains it, its held-back score is the noise's, 1.1 sqrt(3) sigma (within 10 %: ~4000 samples), and the offsets
    fit leaves the 10 % scale error (~4 uT) in its score; the chosen fit is the one fitted on all the samples. A
    scale of 1.3 is outside MAGFit's ranges: only the offsets fit is valid, and it is chosen."""
    rng = np.random.default_rng(9)
    u = rng.normal(size=(N, 3))
    b = R * u / np.linalg.norm(u, axis=1, keepdims=True)
    raw = b / 1.1 + O + rng.normal(scale=SIGMA, size=(N, 3))
    pick, scores = magfit_choice(raw, b, None, "uT")
    noise = 1.1 * np.sqrt(3) * SIGMA
    assert pick is not None and pick.fit in ("scale", "iron") and abs(scores[pick.name] / noise - 1) < 0.1
    assert scores["offsets"] > 5 * noise
    whole = {f.name: f for f in magfit_fits(raw, b, None, "uT")}
    assert np.array_equal(pick.theta, whole[pick.name].theta)
    pick13, scores13 = magfit_choice(b / 1.3 + O + rng.normal(scale=SIGMA, size=(N, 3)), b, None, "uT")
    assert pick13 is not None and pick13.name == "offsets" and min(scores13.values()) < scores13["offsets"]


def test_magfit_fits_judged_by_the_firmwares_limits_beside_its_own_ranges():
    """The benchmark's one rule is the firmware's (what compasscal's export is held to): a scale of 1.3 is outside
    MAGFit's 0.8-1.2 but inside the 0.85-1.4 ArduPilot applies COMPASS_SCALE in, so it is valid by the firmware and
    chosen over the offsets fit; at 1.5 ArduPilot would not apply it (invalid), PX4 takes it. A 1600 mGauss offset is
    outside MAGFit's 1500 and inside COMPASS_OFFS_MAX 1800; 2100 is outside both (PX4 only warns)."""
    rng = np.random.default_rng(10)
    u = rng.normal(size=(N, 3))
    b = R * u / np.linalg.norm(u, axis=1, keepdims=True)
    noise = rng.normal(scale=SIGMA, size=(N, 3))

    def fits(raw, limits):
        return {f.name: f for f in magfit_fits(raw, b, None, "uT", limits)}
    at13 = fits(b / 1.3 + O + noise, ARDUPILOT_LIMITS)["scale"]
    assert not at13.valid and at13.fw_valid
    pick, _ = magfit_choice(b / 1.3 + O + noise, b, None, "uT", ARDUPILOT_LIMITS)
    assert pick is not None and pick.fit in ("scale", "iron")
    assert not fits(b / 1.5 + O + noise, ARDUPILOT_LIMITS)["scale"].fw_valid
    assert fits(b / 1.5 + O + noise, PX4_LIMITS)["scale"].fw_valid
    for mgauss, ardupilot in ((1600.0, True), (2100.0, False)):
        off = fits(b + np.array([mgauss / 10, 0.0, 0.0]) + noise, ARDUPILOT_LIMITS)["offsets"]
        assert not off.valid and off.fw_valid is ardupilot
        assert fits(b + np.array([mgauss / 10, 0.0, 0.0]) + noise, PX4_LIMITS)["offsets"].fw_valid


def test_px4_rule_refuses_a_raw_field_its_calibrator_rejects():
    """PX4's check_calibration_result errors on a sphere radius outside 0.2-0.7 gauss: MAGFit's px4_sample 'scale'
    fit (W 0.0139 I, raw readings of radius 45 uT x 72 = 32 gauss implied) is not valid by the firmware's rule, nor
    one implying 0.75 gauss (b / 0.6); 0.64 gauss (b / 0.7) is; the offsets fit (W = I) implies the field itself."""
    rng = np.random.default_rng(11)
    u = rng.normal(size=(N, 3))
    b = R * u / np.linalg.norm(u, axis=1, keepdims=True)
    noise = rng.normal(scale=SIGMA, size=(N, 3))
    for gain, ok in ((72.0, False), (1 / 0.6, False), (1 / 0.7, True)):
        f = {x.name: x for x in magfit_fits(b * gain + O + noise, b, None, "uT", PX4_LIMITS)}
        assert f["scale"].fw_valid is ok and f["offsets"].fw_valid
