"""The joint fit's polish on all rows with its check pass on a random sample of chunks (issue 23,
``estimators._joint_polish``): against the plain fit converged on every row, and its error bound against the errors
it realises over many samples of chunks."""

import numpy as np
import pytest

from compasscal.estimators import _joint_polish as jp
from compasscal.estimators import full_accel
from compasscal.simulation import simulate

N = 20000


def _data(motion, seed=3):
    sim = simulate(N, motion=motion, max_tilt_deg=20, noise_std=0.3, misalignment_deg=1.5, seed=seed)
    acc = sim.recording.accel_mps2.copy()
    acc[::7] = np.nan  # some rows without gravity
    return sim.recording.mag, acc


def _fast(mag, acc, weights=None):
    # every 10th row for the subsample (~3 sd from the all-row optimum), 80 chunks of 250 rows for the passes
    return full_accel.fit(mag, accel=acc, weights=weights, subsample_above=4000, subsample=2000)


def _params(r):
    return np.concatenate([r.offset, r.matrix.ravel()])


@pytest.mark.parametrize("motion", ["sphere", "tilt"])
def test_the_sampled_check_lands_on_the_all_data_optimum(monkeypatch, motion):
    mag, acc = _data(motion)
    w = np.random.default_rng(0).uniform(0.5, 2.0, N)
    for weights in (None, w):
        plain = full_accel.fit(mag, accel=acc, weights=weights, subsample_above=10 ** 9)
        monkeypatch.setattr(full_accel, "CHUNK", 250)
        fast = _fast(mag, acc, weights)
        monkeypatch.setattr(full_accel, "CHUNK", 8192)
        check = fast.info["polish_check"]
        assert fast.info["mode"] == "subsample+polish" and fast.converged and not fast.warnings
        assert check["chunks"] == 80 and check["rms_error_sd"] <= jp.POLISH_CHECK_RMS_SD
        if motion == "sphere":   # the sample bounds the step (tilt-limited: its 0.04-sd step is bounded to 0.02 sd
            assert check["chunks_read"] < 80 and check["rms_error_sd"] > 0  # by 16 chunks, 0.009 by 64: all read)
        sd = np.sqrt(np.diag(plain.covariance))
        assert np.max(np.abs(_params(fast) - _params(plain)) / sd) < 0.02   # test_full_accel's tolerance
        assert abs(fast.dip_deg - plain.dip_deg) < 0.02 * plain.info["dip_std_deg"]
        assert np.abs((fast.covariance - plain.covariance) / np.outer(sd, sd)).max() < 1e-2


def test_the_bound_covers_the_errors_the_samples_leave(monkeypatch):
    """Over 24 samples of chunks (seeds), the squared Mahalanobis distance between the sampled check's result and the
    full check's (every chunk read) averages no more than its stated bound's mean square would have it: the design
    variance of the expansion estimate is the error's, so the mean ratio is ~1 (chi^2 over 24 draws of ~13 dof: a
    mean ratio above 2 would be far outside it)."""
    mag, acc = _data("tilt")
    monkeypatch.setattr(full_accel, "CHUNK", 250)
    monkeypatch.setattr(jp, "POLISH_CHECK_CHUNKS", 10 ** 6)          # the check reads every chunk
    full = _fast(mag, acc)
    monkeypatch.setattr(jp, "POLISH_CHECK_CHUNKS", 16)
    monkeypatch.setattr(jp, "POLISH_CHECK_RMS_SD", 1.0)              # take the first sample's step, whatever it is
    Hinv = full.covariance[:12, :12]
    realised, stated = [], []
    for seed in range(24):
        monkeypatch.setattr(jp, "POLISH_CHECK_SEED", seed)
        fast = _fast(mag, acc)
        assert fast.info["polish_check"]["chunks_read"] == 16
        e = _params(fast) - _params(full)
        realised.append(e @ np.linalg.pinv(Hinv, rcond=1e-9, hermitian=True) @ e)
        stated.append(fast.info["polish_check"]["rms_error_sd"] ** 2)
    # the 12 output parameters of the 13 (dip left out): their share of the stated error is at most all of it
    assert np.mean(realised) < 2.0 * np.mean(stated)
    assert np.mean(realised) > 0.05 * np.mean(stated)   # and not vacuous: the errors are of the stated size


def test_where_the_sample_cannot_bound_the_step_every_chunk_is_read(monkeypatch):
    mag, acc = _data("sphere")
    monkeypatch.setattr(full_accel, "CHUNK", 250)
    monkeypatch.setattr(jp, "POLISH_CHECK_CHUNKS", 10 ** 6)          # no sample: the full check pass as before
    ref = _fast(mag, acc)
    monkeypatch.setattr(jp, "POLISH_CHECK_CHUNKS", 16)
    monkeypatch.setattr(jp, "POLISH_CHECK_RMS_SD", 0.0)              # no sample can bound it
    fast = _fast(mag, acc)
    assert fast.info["polish_check"] == {"chunks_read": 80, "chunks": 80, "rms_error_sd": 0.0}
    sd = np.sqrt(np.diag(ref.covariance))
    # the same check pass, its J^T J summed chunk by chunk (rounding apart)
    assert np.max(np.abs(_params(fast) - _params(ref)) / sd) < 1e-9


class _JumpProblem:
    """A least-squares problem of 13 parameters in K chunks, quadratic except that every chunk's cost rises by
    ``jump`` anywhere but at the start point: the gradient (and so the sampled check's step and its error estimate)
    sees nothing, only the cost where the step lands does."""

    def __init__(self, K=40, rows=30, jump=1000.0, seed=1):
        rng = np.random.default_rng(seed)
        self.A = rng.normal(size=(K, rows, 13))
        self.y = self.A @ rng.normal(size=13) + 1e-3 * rng.normal(size=(K, rows))
        self.p0 = np.zeros(13)
        self.jump = jump

    def chunk_count(self):
        return len(self.A)

    def chunk_normal(self, part):
        return part[1]

    def evaluate(self, p, state=None, normal=True, parts=None, only=None):
        H, g, cost = (np.zeros((13, 13)) if normal else None), np.zeros(13), 0.0
        moved = not np.array_equal(p, self.p0)
        for j in (range(len(self.A)) if only is None else only):
            r = self.A[j] @ p - self.y[j]
            g_j, H_j, c_j = self.A[j].T @ r, self.A[j].T @ self.A[j], float(r @ r) + self.jump * moved
            g += g_j
            cost += c_j
            if normal:
                H += H_j
            if parts is not None:
                parts[j] = (g_j, H_j, c_j)
        return H, g, cost


def test_a_sampled_check_whose_landing_cost_fails_the_decrease_test_is_not_taken():
    prob = _JumpProblem()
    dof = 40 * 30 - 13
    start_cost = prob.evaluate(prob.p0)[2]
    # the jump alone (40 x 1000) exceeds three quarters of the step's predicted decrease (~|y|^2)
    assert 40 * prob.jump > 0.75 * start_cost
    p, H, g, cost, it, lam, converged, read = jp.polish(prob, prob.p0.copy(), dof, max_iter=5)
    assert read["chunks_read"] == read["chunks"] == 40   # the full pass judged the step, not the 16-chunk sample
    assert cost <= start_cost                             # never a cost above the start handed out as the optimum
    # without the jump the sample's check is taken as before (16 chunks), at the least-squares optimum
    quad = _JumpProblem(jump=0.0)
    p, H, g, cost, it, lam, converged, read = jp.polish(quad, quad.p0.copy(), dof, max_iter=5)
    assert read["chunks_read"] == jp.POLISH_CHECK_CHUNKS and converged
    A, y = quad.A.reshape(-1, 13), quad.y.ravel()
    np.testing.assert_allclose(p, np.linalg.lstsq(A, y, rcond=None)[0], rtol=0, atol=1e-9)
