"""Static shots with an uncalibrated accelerometer (issue 20: magcal_fixture_ab's instrument): the dip is measured
from every shot once they are all quasi-static (``data.shots``), and that measures it better than the few shots whose
|a| happened to lie near g, which are those where the accelerometer's offset is across gravity and so tilts its
direction most."""

import numpy as np
from scipy.spatial.transform import Rotation

from compasscal import run_calibration
from compasscal.core.units import STANDARD_GRAVITY_MPS2 as G
from compasscal.data.preprocess import STATIC_ACCEL_TOLERANCE, quasi_static_mask, recording_gravity
from compasscal.data.recording import Recording
from compasscal.estimators import full
from compasscal.pipeline.judge import judge

F, DIP, NOISE = 50.0, 67.0, 0.005   # uT, deg, relative white noise per magnetometer axis
#: accelerometer zero-g offset (g; |offset| 0.055, as magcal_fixture_ab's 0.052), axis scales, white noise (g)
OFFSET_G, SCALE, NOISE_G = np.array([0.03, -0.035, 0.03]), np.array([1.015, 0.99, 1.005]), 0.002
SEEDS = 100


def _shots(seed: int, n: int = 24) -> tuple[Recording, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=rng).as_matrix()   # R_body_to_ned per shot
    d = np.radians(DIP)
    b_body = np.einsum("nji,j->ni", R, F * np.array([np.cos(d), 0.0, np.sin(d)]))
    down = R[:, 2, :]
    mag = b_body @ np.diag([1.03, 0.98, 1.0]) + [20.0, -15.0, 30.0] + NOISE * F * rng.normal(size=(n, 3))
    accel = G * (SCALE * -down + OFFSET_G + NOISE_G * rng.normal(size=(n, 3)))
    return Recording(mag=mag, units="uT", t_s=np.arange(n, dtype=float), accel_mps2=accel), down


def _dip_error(rec: Recording, static: np.ndarray) -> float:
    return judge(full.fit(rec.mag), rec, 1e9, static).quality["dip_deg_measured"] - DIP


def _bound_deg(rec: Recording, down: np.ndarray) -> float:
    """How far the median shot's dip can be off: each shot's by at most the angle between its accelerometer
    direction and the true down, plus the magnetometer's own error (4 sigma of its relative noise)."""
    norm = np.linalg.norm(rec.accel_mps2, axis=1)
    cos = np.sum(-rec.accel_mps2 * down, axis=1) / norm
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1))).max() + 4 * np.degrees(NOISE))


def test_the_dip_from_every_shot_is_nearer_the_truth_than_from_those_with_g_sized_accel():
    # over SEEDS seeds the RMS dip error (measured 0.61 deg with every shot, 1.11 with the magnitude rule's 6-14)
    # is compared; an RMS over 100 seeds is uncertain by ~7 % (1 / sqrt(2 x 100)), far less than the gap
    new, old, worst = [], [], []
    for seed in range(SEEDS):
        rec, down = _shots(seed)
        static = quasi_static_mask(rec)
        assert static.all()
        norm, g = np.linalg.norm(rec.accel_mps2, axis=1), recording_gravity(rec)
        magnitude = np.abs(norm - g) <= STATIC_ACCEL_TOLERANCE * g
        new.append(_dip_error(rec, static))
        old.append(_dip_error(rec, magnitude))
        worst.append(_bound_deg(rec, down))
    new, old = np.array(new), np.array(old)
    assert np.all(np.abs(new) <= np.array(worst)), np.abs(new).max()
    rms_new, rms_old = np.sqrt(np.mean(new ** 2)), np.sqrt(np.mean(old ** 2))
    assert rms_new < (1 - 3 * 0.07) * rms_old, (rms_new, rms_old)


def test_calibrate_measures_the_dip_on_every_shot():
    for seed in range(3):
        rec, down = _shots(seed)
        result = run_calibration(rec)
        assert any(f"only {len(rec)} quasi-static accelerometer samples" in note for note in result.notes)
        assert abs(result.calibration.quality["dip_deg_measured"] - DIP) <= _bound_deg(rec, down)
