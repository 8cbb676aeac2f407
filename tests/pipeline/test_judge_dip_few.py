"""The dip is measured from a few quasi-static samples where there are too few for gravity to enter a fit
(issue 20: an assumed dip is never counted where the recording measures it): magcal-style still shots with an
accelerometer."""

import numpy as np

from compasscal.core.limits import DEFAULT_DIP_DEG
from compasscal.pipeline import assumed_dip
from compasscal.data.recording import Recording
from compasscal.estimators import full
from compasscal.pipeline.judge import MIN_DIP_STATIC_SAMPLES, MIN_STATIC_SAMPLES, judge
from scipy.spatial.transform import Rotation

F, DIP, NOISE = 50.0, 67.0, 0.007   # uT, deg, relative white noise per axis


def _shots(seed: int, n: int = 14):
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=rng).as_matrix()   # R_body_to_ned per shot
    d = np.radians(DIP)
    b_ned = F * np.array([np.cos(d), 0.0, np.sin(d)])
    b_body = np.einsum("nji,j->ni", R, b_ned)          # R^T b_ned
    down_body = np.einsum("nji,j->ni", R, [0.0, 0.0, 1.0])
    mag = b_body @ np.diag([1.03, 0.98, 1.0]) + [20.0, -15.0, 30.0] + NOISE * F * rng.normal(size=(n, 3))
    accel = -9.80665 * down_body + 0.02 * rng.normal(size=(n, 3))
    return Recording(mag=mag, units="uT", t_s=np.arange(n, dtype=float), accel_mps2=accel)


def test_a_few_still_shots_measure_the_dip():
    # 14 shots, 6 of them quasi-static (fewer than MIN_STATIC_SAMPLES, so no gravity fit): the dip is their median,
    # within 4 sigma of the truth (one shot's dip error ~ NOISE rad = 0.4 deg; the median of 6 ~ 1.25 x that / sqrt 6)
    assert MIN_DIP_STATIC_SAMPLES <= 6 < MIN_STATIC_SAMPLES
    tol = 4 * 1.25 * np.degrees(NOISE) / np.sqrt(6)
    for seed in range(5):
        rec = _shots(seed)
        static = np.zeros(len(rec), dtype=bool)
        static[:6] = True
        q = judge(full.fit(rec.mag), rec, 1e9, static).quality
        assert abs(q["dip_deg_measured"] - DIP) < tol, (seed, q["dip_deg_measured"])
        assert q["predicted_heading_error_deg"]["dip_deg_assumed"] == q["dip_deg_measured"] != DEFAULT_DIP_DEG
        assert q["predicted_heading_error_deg"]["dip_measured"] is True


def test_too_few_still_shots_leave_the_dip_assumed():
    rec = _shots(0)
    static = np.zeros(len(rec), dtype=bool)
    static[:MIN_DIP_STATIC_SAMPLES - 1] = True
    q = judge(full.fit(rec.mag), rec, 1e9, static).quality
    assert "dip_deg_measured" not in q
    # not measured: stated at the assumed span's upper end (pipeline.assumed_dip), and said to be so
    pred = q["predicted_heading_error_deg"]
    assert pred["dip_deg_assumed"] == assumed_dip.DIP_SPAN_DEG[1] > DEFAULT_DIP_DEG and pred["dip_measured"] is False
