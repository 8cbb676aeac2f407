"""The one Levenberg-Marquardt loop, the numeric Jacobian and the 2-D fits, on problems with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.geometry import solvers


def _exp_problem(rng, sigma=0.01):
    t = np.linspace(0, 4, 200)
    truth = np.array([2.0, -0.7])
    y = truth[0] * np.exp(truth[1] * t) + sigma * rng.normal(size=t.size)

    def residual(p):
        e = p[0] * np.exp(p[1] * t) - y
        J = np.column_stack([np.exp(p[1] * t), p[0] * t * np.exp(p[1] * t)])
        return e / sigma, J / sigma
    return residual, truth


def test_gauss_newton_finds_the_least_squares_answer_with_its_covariance(rng):
    residual, truth = _exp_problem(rng)
    p, Hinv, chi2, it, converged = solvers.gauss_newton(residual, np.array([1.0, -0.1]))
    assert converged and it < 50
    std = np.sqrt(np.diag(Hinv))
    assert np.all(np.abs(p - truth) < 5 * std)  # within 5 sigma of the truth (the noise, not a tuned tolerance)
    assert chi2 == pytest.approx(1.0, abs=5 * np.sqrt(2 / 198))


def test_levenberg_marquardt_blind_start_and_give_up(rng):
    residual, _ = _exp_problem(rng)
    p_best = solvers.gauss_newton(residual, np.array([1.0, -0.1]))[0]

    def evaluate(p, _):
        e, J = residual(p)
        return J.T @ J, J.T @ e, float(e @ e), None

    lm = solvers.levenberg_marquardt(evaluate, p_best, dof=198, blind_start=True)
    assert lm.iterations == 0 and lm.converged
    np.testing.assert_allclose(lm.p, p_best, rtol=1e-6)

    def nowhere(p, _):  # a cost that no step lowers: the loop must stop, converged at a numerical minimum
        return np.eye(2), np.ones(2), 1.0 + float(p @ p) * 0 + (0.0 if np.all(p == 0) else 1.0), None

    stuck = solvers.levenberg_marquardt(nowhere, np.zeros(2), dof=1, stat_tol=0.0, blind_tol=0.0)
    assert stuck.lam > solvers.MAX_DAMPING and stuck.converged


def test_numeric_jacobian_matches_analytic():
    f = lambda x: np.array([x[0] ** 2 * x[1], np.sin(x[1]), x[0] * 0])  # noqa: E731
    x = np.array([1.3, 0.4])
    J = solvers.numeric_jacobian(f, x, solvers.relative_steps(x, 1e-6))
    np.testing.assert_allclose(J, [[2 * 1.3 * 0.4, 1.3 ** 2], [0, np.cos(0.4)], [0, 0]], atol=1e-8)
    assert np.all(solvers.numeric_jacobian(f, x, np.array([0.0, 1e-6]))[:, 0] == 0)


def test_circle_and_ellipse_fits_exact_on_noise_free_points():
    a = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    xy = np.column_stack([3 + 2 * np.cos(a), -1 + 2 * np.sin(a)])
    c, r, cov = solvers.circle_fit(xy)
    np.testing.assert_allclose(c, [3, -1], atol=1e-10)
    assert r == pytest.approx(2.0, abs=1e-10)
    A_true = np.array([[0.6, 0.1], [0.1, 0.4]])
    pts = np.column_stack([np.cos(a), np.sin(a)]) @ np.linalg.inv(A_true).T + [5.0, 2.0]
    c, A, cov5, rms = solvers.ellipse_fit_2d(pts)
    np.testing.assert_allclose(c, [5, 2], atol=1e-8)
    np.testing.assert_allclose(A, A_true, atol=1e-8)
    assert rms < 1e-8


def test_circle_fit_of_an_arc_of_known_radius_refines_the_centre_only():
    # half circles, noise 0.01 of a unit radius: the centre's scatter over 400 draws matches the stated covariance
    # (the mean of 400 squared normalised errors per axis: chi2(800) / 800 within 0.79-1.23 at 0.1 % each side)
    rng = np.random.default_rng(7)
    a = np.linspace(0.2, 0.2 + np.pi, 120)
    z, var = [], []
    for _ in range(400):
        xy = np.column_stack([1.5 + np.cos(a), -0.5 + np.sin(a)]) + rng.normal(scale=0.01, size=(a.size, 2))
        c, r, cov = solvers.circle_fit(xy, radius=1.0)
        assert r == 1.0 and np.all(cov[2] == 0) and np.all(cov[:, 2] == 0)
        z.append(c - [1.5, -0.5])
        var.append(np.diag(cov)[:2])
    ratio = float(np.mean(np.square(z) / np.array(var)))
    assert 0.79 < ratio < 1.23, ratio
    # free radius: the same points' fit is the plain one (unchanged for its other users)
    c0, r0, cov0 = solvers.circle_fit(xy)
    assert cov0[2, 2] > 0 and abs(r0 - 1.0) < 0.01


def test_safe_inverse_of_a_singular_matrix_is_a_pseudo_inverse():
    inv, cond = solvers.safe_inverse(np.diag([1.0, 0.0]))
    assert cond == float("inf")
    np.testing.assert_allclose(inv, np.diag([1.0, 0.0]))


def test_points_on_a_line_define_no_circle_or_ellipse():
    # a circle through collinear points has a radius of millions and a residual of rounding error: refused, not fitted
    from compasscal.core.errors import FitRefused
    from compasscal.geometry.solvers import circle_fit, ellipse_fit_2d

    t = np.linspace(0.0, 1.0, 100)
    line = np.column_stack([t, 2 * t + 1])
    for fit in (circle_fit, ellipse_fit_2d):
        with pytest.raises(FitRefused, match="lies on a line"):
            fit(line)
        with pytest.raises(FitRefused, match="at least 5"):
            fit(line[:4])
    # a short arc is still a curve: fitted, its centre poorly known (the covariance says so), not refused
    arc = np.column_stack([np.cos(0.3 * t), np.sin(0.3 * t)])
    centre, radius, cov = circle_fit(arc)
    assert radius == pytest.approx(1.0, rel=1e-6) and np.all(np.abs(centre) < 1e-6)
