import numpy as np

from compasscal.estimators import crlb
from compasscal.simulation import simulate


def test_schur_complement_equals_normalised_residual_information():
    for motion in ("sphere", "tilt"):
        sim = simulate(500, motion=motion, noise_std=0.3, seed=1)
        a = crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, sim.field_body, 0.3)["fisher"]
        b = crlb.fisher_schur(sim.truth.offset, sim.truth.matrix, sim.field_body, 0.3)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(a).max())


def test_full_sphere_bound_is_three_sigma_over_root_n():
    sim = simulate(1000, motion="sphere", noise_std=0.3, seed=0)
    bd = crlb.hard_iron_crlb(sim, "mag")["offset_rmse_bound"]
    assert abs(bd / (3 * 0.3 / np.sqrt(1000)) - 1) < 0.1


def test_scaling_with_noise_and_samples():
    sim = simulate(400, motion="sphere", noise_std=0.3, seed=0)
    a = crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, sim.field_body, 0.3)["offset_rmse_bound"]
    b = crlb.fisher_mag_only(sim.truth.offset, sim.truth.matrix, np.tile(sim.field_body, (4, 1)), 0.6)
    np.testing.assert_allclose(b["offset_rmse_bound"], a, rtol=1e-9)


def test_tilt_limited_magnetometer_only_is_ill_posed_and_the_accelerometer_fixes_it():
    sim = simulate(1000, motion="tilt", max_tilt_deg=20, noise_std=0.3, seed=0)
    mag = crlb.hard_iron_crlb(sim, "mag")
    joint = crlb.hard_iron_crlb(sim, "joint")
    assert mag["fisher_condition"] > 1e6
    assert 0.1 < joint["offset_rmse_bound"] < 0.35  # estimation notes: 0.21 uT
    assert joint["offset_rmse_bound"] < mag["offset_rmse_bound"] / 3


def test_joint_bound_below_mag_only_on_full_sphere():
    sim = simulate(1000, motion="sphere", noise_std=0.3, seed=0)
    assert crlb.hard_iron_crlb(sim, "joint")["offset_rmse_bound"] < crlb.hard_iron_crlb(sim, "mag")["offset_rmse_bound"]
