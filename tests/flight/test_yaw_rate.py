"""The yaw rate behind a lag's heading cost (``lag.yaw_rate_rms``): numpy quaternion algebra in place of scipy's
rotation products (issue 23), checked against a turn of known rate and against scipy's algebra."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.flight.lag import lag_heading_error_deg, yaw_rate_rms
from compasscal.geometry.slerp import AttitudeSlerp


def _samples(t, rotations):
    return SimpleNamespace(attitude=AttitudeSlerp(t, rotations))


def test_a_steady_banked_turn_gives_its_rate_and_the_lag_its_cost():
    t = np.arange(0.0, 60.0, 0.01)
    rate_deg_s = 15.0
    # yaw about the vertical at a steady rate, banked 20 deg and pitched 5 deg throughout: R_{i+1} R_i^-1 is the
    # step about the down axis exactly
    att = Rotation.from_euler("ZYX", np.column_stack([rate_deg_s * t, np.full(t.size, 5.0), np.full(t.size, 20.0)]),
                              degrees=True)
    s = _samples(t, att)
    assert np.degrees(yaw_rate_rms(s)) == pytest.approx(rate_deg_s, rel=1e-9)
    assert lag_heading_error_deg(s, 0.04) == pytest.approx(rate_deg_s * 0.04, rel=1e-9)
    assert lag_heading_error_deg(s, -0.04) == lag_heading_error_deg(s, 0.04)


def test_equals_scipys_rotation_algebra_on_a_rough_track():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.02, 5000))
    # steps from below as_rotvec's 1e-3 rad series to tenths of a radian, some quaternions of the other sign
    rotvec = np.cumsum(rng.normal(0.0, 1.0, (t.size, 3)) * rng.choice([1e-5, 1e-3, 0.2], (t.size, 1)), axis=0)
    q = Rotation.from_rotvec(rotvec).as_quat()
    q[::7] *= -1
    att = Rotation.from_quat(q)
    R = AttitudeSlerp(t, att)(t)
    d = (R[1:] * R[:-1].inv()).as_rotvec()
    expected = np.sqrt(np.mean((d[:, 2] / np.diff(t)) ** 2))
    assert yaw_rate_rms(_samples(t, att)) == pytest.approx(expected, rel=1e-12)


def test_too_few_attitudes_or_no_lag_give_nan():
    t = np.array([0.0, 1.0])
    assert np.isnan(yaw_rate_rms(_samples(t, Rotation.identity(2))))
    t3 = np.array([0.0, 1.0, 2.0])
    assert np.isnan(lag_heading_error_deg(_samples(t3, Rotation.identity(3)), float("nan")))


def test_the_step_written_out_is_the_quaternion_product_to_the_bit():
    """``yaw_rate_rms`` forms only the step's w, z and vector norm (issue 23): the same figure to the bit as the
    full Hamilton product, its sign flip and np.linalg.norm that it replaces."""
    from compasscal.geometry.slerp import quaternion_product
    rng = np.random.default_rng(5)
    for scale in (1e-4, 0.05, 1.0):
        t = np.cumsum(rng.uniform(0.005, 0.02, 4000))
        q = np.cumsum(rng.normal(0.0, scale, (t.size, 4)), axis=0) + [1.0, 0.0, 0.0, 0.0]
        q[::7] *= -1
        s = _samples(t, Rotation.from_quat(q, scalar_first=True))
        p = s.attitude.quat
        step = quaternion_product(p[1:], p[:-1] * np.array([1.0, -1.0, -1.0, -1.0]))
        step *= np.where(step[:, :1] < 0, -1.0, 1.0)
        angle = 2.0 * np.arctan2(np.linalg.norm(step[:, 1:], axis=1), step[:, 0])
        a2 = angle * angle
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.where(angle <= 1e-3, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, angle / np.sin(angle / 2.0))
        assert yaw_rate_rms(s) == float(np.sqrt(np.mean((k * step[:, 3] / np.diff(t)) ** 2)))
