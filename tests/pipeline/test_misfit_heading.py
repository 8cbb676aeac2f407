"""A simpler model's misfit as heading (``judge.misfit_heading_deg``, issue 20): a horizontal ellipticity +-e turns the
heading by up to e at any attitude but reaches the radial residual only through the field's horizontal share h^2, so
the term is sqrt(2) excess / (F rms(h^2)); and the excess is unbiased for the noise each fit's residual keeps."""

import math

import numpy as np
import pytest

from compasscal import run_calibration
from compasscal.data.recording import Recording
from compasscal.pipeline import judge
from compasscal.simulation.sensor import simulate

from test_prediction_sparse import worst_level_error_deg

NOISE, N, F = 0.3, 600, 50.0


def test_the_noise_each_fit_keeps_is_not_counted_as_misfit():
    # residual mean squares at their expectation under white noise and no misfit: sigma^2 (1 - p / n)
    s2, n = 0.09, 600
    q = {"radial_rms": math.sqrt(s2 * (1 - 4 / n)), "n_residuals": n, "horizontal_share_sq_rms": 0.3}
    ref = {"radial_rms": math.sqrt(s2 * (1 - 10 / n))}
    assert judge.misfit_heading_deg(q, ref, 4, 10, F) == pytest.approx(0.0, abs=1e-6)
    # a misfit m on top of it is returned as the ellipticity that leaves it: m = F e rms(h^2) / sqrt(2)
    e, share = 0.01, 0.3
    m = F * e * share / math.sqrt(2.0)
    q["radial_rms"] = math.sqrt(s2 * (1 - 4 / n) + m * m)
    assert judge.misfit_heading_deg(q, ref, 4, 10, F) == pytest.approx(math.degrees(e), rel=1e-9)


@pytest.mark.parametrize("tilt", [20.0, 30.0])
@pytest.mark.parametrize("seed", range(4))
def test_a_sphere_fit_states_the_horizontal_ellipticity_it_leaves_out(tilt, seed):
    # only a horizontal ellipticity +-1 % (scales 1.01 : 0.99 : 1): its worst level heading error is e = 0.57 deg,
    # and near level at 60 deg dip the field's horizontal share is small: the old term (sqrt(2) excess / F) stated
    # rms(h^2) of it (0.42-0.57 deg now, 0.14-0.20 before)
    e = 0.01
    sim = simulate(N, motion="tilt", max_tilt_deg=tilt, distortion=np.diag([1 + e, 1 - e, 1.0]), noise_std=NOISE,
                   seed=seed)
    r = sim.recording
    # (the term, not the limit: no accelerometer: the dip is judged at the assumed span's upper end, 75 deg, where seed 1's iron bound refuses it at 2.5)
    cal = run_calibration(Recording(mag=r.mag, units=r.units, t_s=r.t_s, source=r.source), model="sphere",
                          max_heading_error_deg=5.0).calibration
    pred = cal.quality.prediction
    share = judge.horizontal_share_sq_rms(cal.apply(r.mag))
    assert share < 0.5   # the old term was less than half of this one
    # what the term must state on these attitudes: the truth's residual pattern F e h^2 cos(2 theta), less what a
    # sphere absorbs of it (its centre and radius), read as the term reads it. (Its RMS is 0.85-1.01 of the
    # F e rms(h^2) / sqrt(2) the term assumes: the yaws a tilted recording visits are not spread evenly)
    b = (r.mag - sim.truth.offset) / np.array([1 + e, 1 - e, 1.0])
    u = b / np.linalg.norm(b, axis=1)[:, None]
    pattern = F * e * (1 - u[:, 2] ** 2) * np.cos(2 * np.arctan2(u[:, 1], u[:, 0]))
    X = np.column_stack([np.ones(len(u)), u])
    m = float(np.sqrt(np.mean((pattern - X @ np.linalg.lstsq(X, pattern, rcond=None)[0]) ** 2)))
    expected = math.degrees(math.sqrt(2.0) * m / (F * share))
    assert expected == pytest.approx(math.degrees(e), rel=0.2)
    # the excess's relative noise: its mean square's cross term 2 m eps, std 2 m sigma / sqrt(n), over m^2, halved
    rel = NOISE / (m * math.sqrt(N))
    assert pred.from_model_misfit == pytest.approx(expected, rel=3.0 * rel)
    assert worst_level_error_deg(cal, sim, F, 60.0) <= 2.0 * pred.level
