"""A few static shots (issue 20: magcal_fixture's 14 fitting shots): the predicted heading error of a full ellipsoid
against simulated truth, with white residuals and with residuals correlated from shot to shot, and the AR(1)
sandwich (``judge.parameter_inflation``) that widens it for correlation."""

import math

import numpy as np
import pytest

from compasscal.estimators import full
from compasscal.estimators.crlb import symmetric_equivalent
from compasscal.geometry.rotations import R_body_to_ned_from_euler, rot_z
from compasscal.pipeline import prediction
from compasscal.pipeline.judge import judge
from compasscal.pipeline.samples import ONE_SIGMA_QUANTILE
from compasscal.quality import figures as quality
from compasscal.data.recording import Recording
from compasscal.simulation.sensor import field_ned

F, DIP, SHOTS, SEEDS, NOISE = 50.0, 60.0, 14, 200, 0.005 * 50.0
#: the gain drift's size, in units of the white noise: large enough that the residuals' lag-1 figure is measured
#: (on 5 residual dof it scatters by ~0.25)
GAIN = 3.0


def _grid():
    """The attitudes the prediction's worst is over (``quality.heading_error_gradient``): 72 yaws level and at
    30 deg tilt in 8 directions."""
    yaw, rows = np.radians(np.arange(72) * 5.0), []
    for tilt in (0.0, quality.PREDICTION_TILT_DEG):
        a = np.arange(8 if tilt else 1) * 2 * np.pi / 8
        Y, P = np.meshgrid(yaw, np.radians(tilt) * np.cos(a), indexing="ij")
        _, Rr = np.meshgrid(yaw, np.radians(tilt) * np.sin(a), indexing="ij")
        rows.append((Y.ravel(), R_body_to_ned_from_euler(Y.ravel(), P.ravel(), Rr.ravel())))
    return rows


GRID = _grid()


def _heading(b, yaw, R):
    h = np.einsum("nij,nj->ni", np.einsum("nji,njk->nik", rot_z(yaw), R), b)
    return np.arctan2(-h[:, 1], h[:, 0])


def realised_deg(fit, D, offset) -> float:
    """Worst heading error over the prediction's attitudes, noise-free, against the true calibration's symmetric
    part (the rotation a magnetometer-only fit cannot see is assumed apart, not predicted)."""
    ref = symmetric_equivalent(np.linalg.inv(D))
    worst = 0.0
    for yaw, R in GRID:
        m = np.einsum("nji,j->ni", R, field_ned(F, DIP)) @ D.T + offset
        e = np.degrees(_heading(fit.calibrated(m), yaw, R) - _heading((m - offset) @ ref.T, yaw, R))
        worst = max(worst, float(np.max(np.abs((e + 180.0) % 360.0 - 180.0))))
    return worst


def nominal(fit, q, rng, draws: int = 400) -> float:
    """The probability that the worst realised error is within the worst predicted 1-sigma figure if the
    prediction's covariance had the true shape and its scale were estimated on the residual dof (the worst of many
    attitudes is not a 68 % figure): parameter errors drawn from it, the noise estimate drawn from chi^2_dof, its
    Student-t widening as ``judge`` applies it."""
    G = np.concatenate([quality.heading_error_gradient(fit.matrix, F, DIP, t)
                        for t in (0.0, quality.PREDICTION_TILT_DEG)])
    C = fit.covariance
    sigma = np.sqrt(np.clip(np.einsum("ni,ij,nj->n", G, C, G), 0, None)).max()
    w, V = np.linalg.eigh(C)
    d = (rng.normal(size=(draws, 12)) * np.sqrt(np.clip(w, 0, None))) @ V.T
    worst = np.max(np.abs(d @ G.T), axis=1) / sigma
    dof = q["residual_dof"]
    scale = np.sqrt(rng.chisquare(dof, draws) / dof) * q["small_sample_factor"]
    return float(np.mean(worst <= scale))


def shots(seed: int, rho: float, drift: str = "gain", n: int = SHOTS):
    """``n`` static shots at independent random attitudes, symmetric soft iron +-5 %, 50 uT hard iron, 0.5 %
    white noise per axis; with ``rho``, a drift from shot to shot, AR(1) with lag-1 ``rho``: ``gain``, GAIN times
    the noise, of the field's strength (a sensor's temperature, the Earth's field varying), which the radial
    residual shows as its lag-1 correlation; ``offset``, the same noise per axis correlated instead of white (an
    offset drifting), which it shows only along the field's direction."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.05, 0.05, (3, 3))
    D = np.eye(3) + (a + a.T) / 2
    v = rng.normal(size=(n, 3))
    b = F * v / np.linalg.norm(v, axis=1, keepdims=True)
    o = rng.normal(size=3)
    o *= 50.0 / np.linalg.norm(o)
    g = rng.normal(size=(n, 3))
    for i in range(1, n):
        g[i] = rho * g[i - 1] + math.sqrt(1.0 - rho ** 2) * g[i]
    white = NOISE * rng.normal(size=(n, 3))
    if rho and drift == "gain":
        b = b * (1.0 + (GAIN * NOISE / F) * g[:, :1])
    elif rho:
        white = NOISE * g
    return Recording(mag=b @ D.T + o + white, units="uT", t_s=np.arange(n, dtype=float)), D, o, rng


def coverage(rho: float, drift: str = "gain", n: int = SHOTS) -> tuple[float, float, float]:
    """(share of seeds whose worst realised error is within the prediction's parameter part, the nominal share,
    the median covariance inflation) of full fits on ``shots``."""
    hit, nom, infl = [], [], []
    for seed in range(SEEDS):
        rec, D, o, rng = shots(seed, rho, drift, n)
        fit = full.fit(rec.mag)
        q = judge(fit, rec, 1e9).quality
        # at the true dip, as for a recording that measures it (without an accelerometer judge states the span's
        # upper end, which covers more: test_prediction_dip.py); judge widened fit.covariance in place
        pred = quality.predicted_heading_error_deg(fit.matrix, fit.covariance, fit.field_strength, DIP)
        stated = max(pred["level"], pred["tilt30"])
        hit.append(realised_deg(fit, D, o) <= stated)
        nom.append(nominal(fit, q, rng))
        infl.append(q["covariance_inflation"])
    return float(np.mean(hit)), float(np.mean(nom)), float(np.median(infl))


def band(nom: float) -> float:
    """The binomial band over the seeds: 3 sigma of a share of SEEDS Bernoulli trials at the nominal level."""
    return 3.0 * math.sqrt(nom * (1.0 - nom) / SEEDS)


@pytest.mark.parametrize("drift, rho, n", [("gain", 0.0, SHOTS), ("offset", 0.9, 50)])
def test_random_shots_are_predicted_at_their_nominal_coverage(drift, rho, n):
    # white (measured: 0.52 for a nominal 0.45); an offset drift from shot to shot, which the radial residual
    # shows along each shot's field direction only (its plain lag-1 figure ~0 at unrelated attitudes): with the
    # radial model alone 0.02 for 0.126 on 50 shots, 0.07 with the per-axis one (``prediction.vector_lag1``). On
    # 14 shots neither measures it (0.25 for 0.45): a limit of 13 residual products, not tested here.
    hit, nom, _ = coverage(rho, drift, n)
    assert abs(hit - nom) <= band(nom), (hit, nom, band(nom))


def test_a_gain_drift_over_few_shots_is_not_predicted_optimistically():
    # a gain drift's correlation from shot to shot carries into the field's strength, whose regressor persists,
    # not into the heading's, which do not persist between unrelated attitudes: the sandwich widens less than
    # the mean's (1 + rho) / (1 - rho) (coverage 0.57 for a nominal 0.45; the mean's factor on every parameter:
    # 0.62), and must not fall below the nominal level
    hit, nom, infl = coverage(0.9, "gain", SHOTS)
    assert hit >= nom - band(nom), (hit, nom)


def test_the_ar1_sandwich_is_the_variance_factor_of_a_mean_for_constant_regressors():
    # a constant regressor series: x' S x / x' x = (1 / n) sum_ij rho^|i-j|, in closed form (the sandwich itself:
    # every constant regressor is the field strength's, which the restriction to what it does not absorb removes)
    n, rho = 500, 0.7
    mag = np.tile([[60.0, 0.0, 0.0]], (n, 1))
    meat = prediction.ar1_meat(mag, np.zeros(3), np.eye(3), rho, free_strength=False)
    a = np.zeros((1, 12))
    a[0, 0] = 1.0
    exact = (1 + rho) / (1 - rho) - 2 * rho * (1 - rho ** n) / (n * (1 - rho) ** 2)
    assert prediction.ar1_factor(a, meat)[0] == pytest.approx(exact, rel=1e-9)
    assert prediction.ar1_meat(mag, np.zeros(3), np.eye(3), -0.2) is None
    # restricted (the default), the strength absorbs the whole series: no factor of its own
    assert prediction.ar1_factor(a, prediction.ar1_meat(mag, np.zeros(3), np.eye(3), rho))[0] == 1.0


def test_slowly_turning_samples_keep_the_factor_of_a_mean():
    # a hand-held recording at tens of Hz: consecutive samples share their regressors, and the sandwich gives the
    # lag-1 figure (1 + rho) / (1 - rho) back (within what the slow turn decorrelates over the AR(1) memory)
    t = np.linspace(0.0, 2 * np.pi, 6000)
    mag = 50.0 * np.stack([np.cos(t) * np.cos(3 * t), np.sin(t) * np.cos(3 * t), np.sin(3 * t)], 1)
    rho = 0.5
    meat = prediction.ar1_meat(mag, np.zeros(3), np.eye(3), rho)
    a = np.random.default_rng(0).normal(size=(20, 12))
    assert np.allclose(prediction.ar1_factor(a, meat), (1 + rho) / (1 - rho), rtol=1e-2)


def test_the_per_axis_lag1_is_the_residual_lag1_where_directions_persist():
    # c_i = u_i . u_i+1 = 1: n sum r r' / sum r^2 (n / (n - 1) of the plain figure's sum over n - 1 products)
    rng = np.random.default_rng(1)
    r = rng.normal(size=400)
    r[1:] += 0.8 * r[:-1]
    u = np.tile([[0.0, 0.0, 1.0]], (400, 1))
    c = r - r.mean()
    expected = 400 * np.dot(c[:-1], c[1:]) / (np.dot(c, c) * 399)
    assert prediction.vector_lag1(r, u) == pytest.approx(expected, rel=1e-12)


def test_the_ar1_meat_is_the_dense_sandwich_meat():
    # J' S J with S_ij = rho^|i-j| (times u_i . u_j for the per-axis model) written out densely, against the O(n)
    # sum of one causal pass and its transpose (rho = 0.3 crosses the 478-row blocks of _ar1_causal's rescaling)
    rng = np.random.default_rng(4)
    n = 700
    t = np.linspace(0.0, 6.0, n)
    mag = 50 * np.stack([np.cos(t) * np.cos(0.4 * t), np.sin(t) * np.cos(0.4 * t), np.sin(0.4 * t)], 1)
    mag += rng.normal(0.0, 0.3, (n, 3))
    offset, W = np.array([3.0, 1.0, -2.0]), np.eye(3) + 0.01 * rng.normal(size=(3, 3))
    J, u = prediction.radial_regressors(mag, offset, W)
    lags = np.abs(np.subtract.outer(np.arange(n), np.arange(n)))
    for rho in (0.3, 0.999):
        for vector in (False, True):
            S = rho ** lags * (u @ u.T if vector else 1.0)
            M_rho, M_one = prediction.ar1_meat(mag, offset, W, rho, vector, free_strength=False)
            np.testing.assert_allclose(M_rho, J.T @ S @ J, rtol=0, atol=1e-12 * np.abs(J.T @ S @ J).max())
            np.testing.assert_allclose(M_one, J.T @ J, rtol=1e-12)


# ------------------------------------------------------------------------ magcal-style shots (issue 20: ab and bh)
#: the fixtures' groups of shots: a rotation axis of the sensor, the shots about it, the cosine of the field's angle
#: to it (magcal_fixture_ab's 24: 4 and 4 rolls about two axes, two rings of 8 about a third)
MAGCAL_GROUPS = (((0.0, 0.0, 1.0), 4, -0.70), ((1.0, 0.0, 0.0), 4, 0.22), ((0.0, 1.0, 0.0), 8, -0.14),
                 ((0.0, 1.0, 0.0), 8, -0.46))


def magcal_directions(n: int, rng) -> np.ndarray:
    """``n`` field directions in the sensor, in the order a magcal-style session takes them: rolls or rings of
    shots about MAGCAL_GROUPS' axes (then rings of 8 about random axes), a few degrees of jitter each."""
    out, k = [], 0
    while sum(len(d) for d in out) < n:
        axis, m, c = MAGCAL_GROUPS[k] if k < len(MAGCAL_GROUPS) else (rng.normal(size=3), 8, rng.uniform(-.6, .6))
        axis = np.asarray(axis) / np.linalg.norm(axis)
        p = np.cross(axis, [0.3, 0.5, 0.8])
        p /= np.linalg.norm(p)
        c = float(np.clip(c + rng.normal(0.0, 0.05), -0.95, 0.95))
        phase = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(m) / m + np.radians(3.0) * rng.normal(size=m)
        ring = np.cos(phase)[:, None] * p + np.sin(phase)[:, None] * np.cross(axis, p)
        out.append(c * axis + math.sqrt(1.0 - c * c) * ring)
        k += 1
    return np.concatenate(out)[:n]


def magcal_shots(seed: int, n: int = SHOTS, rho: float = 0.9, gain: float = GAIN):
    """``shots`` at magcal-style attitudes: 0.7 % white noise and a gain drift from shot to shot (AR(1), lag-1
    ``rho``, ``gain`` times the noise), symmetric soft iron +-5 %, 75 uT hard iron (the fixtures' 1.5 x F)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.05, 0.05, (3, 3))
    D = np.eye(3) + (a + a.T) / 2
    o = rng.normal(size=3)
    o *= 75.0 / np.linalg.norm(o)
    sigma = 0.007 * F
    drift = rng.normal(size=n)
    for i in range(1, n):
        drift[i] = rho * drift[i - 1] + math.sqrt(1.0 - rho ** 2) * drift[i]
    b = F * magcal_directions(n, rng) * (1.0 + gain * sigma / F * drift[:, None])
    mag = b @ D.T + o + sigma * rng.normal(size=(n, 3))
    return Recording(mag=mag, units="uT", t_s=np.arange(n, dtype=float)), D, o


def test_the_strength_free_direction_is_the_influence_of_the_heading_error():
    # a fit's covariance with the scale of W fixed (det W = 1, the strength fitted): C = T C_free T'; restricted to
    # what the strength does not absorb, C g is C_free g exactly, C_free = (J'J)^-1 on the radial regressors
    rng = np.random.default_rng(3)
    mag = 50.0 * magcal_directions(14, rng) @ np.diag([1.02, 0.97, 1.0]) + [30.0, -40.0, 55.0]
    fit = full.fit(mag)
    J, _ = prediction.radial_regressors(mag, fit.offset, fit.matrix)
    # the 9 free parameters (offset, symmetric W) and the map to (offset, W row-major)
    E = np.zeros((12, 9))
    E[:3, :3] = np.eye(3)
    for col, (i, j) in enumerate([(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]):
        E[3 + 3 * i + j, 3 + col] = E[3 + 3 * j + i, 3 + col] = 1.0
    C_free = E @ np.linalg.inv(E.T @ J.T @ J @ E) @ E.T
    k = np.concatenate([np.zeros(3), fit.matrix.ravel()])
    n = np.concatenate([np.zeros(3), np.linalg.inv(fit.matrix).T.ravel()]) / 3.0   # d log cbrt(det W)
    T = np.eye(12) - np.outer(k, n)
    g = quality.heading_error_gradient(fit.matrix, fit.field_strength, DIP, quality.PREDICTION_TILT_DEG)
    a = g @ (T @ C_free @ T.T)
    assert np.abs(a - g @ C_free).max() > 1e-3 * np.abs(g @ C_free).max()   # the fixed scale moves it
    P = prediction.strength_free(J.T @ J, fit.matrix)
    np.testing.assert_allclose(a @ P.T, g @ C_free, atol=1e-9 * np.abs(g @ C_free).max())


def test_a_gain_drift_over_magcal_shots_is_predicted_at_the_nominal_level():
    # 14 shots taken as magcal's fixtures take them, a gain drift from shot to shot: where the residuals' lag-1
    # reads as high as the fixtures' (ab 0.60, bh 0.56; here > 0.4: 106 of the 600 seeds), the AR(1) sandwich on
    # the fit's covariance counted the fitted strength's own correlation as the heading's (median widening 1.23,
    # up to 2x): the worst predicted attitude held its realised error within 1 sigma on 0.84 of those seeds, above
    # the binomial band of the nominal 0.683 (+-0.14). Restricted to what the strength does not absorb (no
    # widening left on these 14 shots): 0.79, within it (all 600 seeds: 0.73 -> 0.72)
    hits, seeds = [], 0
    for seed in range(600):
        rec, D, o = magcal_shots(seed)
        fit = full.fit(rec.mag)
        q = judge(fit, rec, 1e9).quality
        if q["residual_lag1_autocorrelation"] <= 0.4:
            continue
        seeds += 1
        G = np.concatenate([quality.heading_error_gradient(fit.matrix, F, DIP, t)
                            for t in (0.0, quality.PREDICTION_TILT_DEG)])
        sd = np.sqrt(np.einsum("ni,ij,nj->n", G, fit.covariance, G))
        W = np.linalg.inv(D)
        d = np.concatenate([fit.offset - o, (fit.matrix * np.cbrt(np.linalg.det(W) / np.linalg.det(fit.matrix))
                                             - W).ravel()])
        worst = int(np.argmax(sd))
        hits.append(abs(G[worst] @ d) <= sd[worst])
    nominal = 2 * ONE_SIGMA_QUANTILE - 1
    assert seeds >= 40
    assert abs(np.mean(hits) - nominal) <= 3.0 * math.sqrt(nominal * (1 - nominal) / seeds), (np.mean(hits), seeds)
