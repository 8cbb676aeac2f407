"""A wandering yaw error of the logged attitude, estimated with the calibration.

The logged yaw comes from an EKF; its error wanders over tens of seconds (about a degree). A yaw error delta of the
reference turns the expected body field by delta about the vertical: to first order the expected field becomes
``b + delta(t) u`` with ``u = R_body_to_ned^T (e_down x f_ned)``. With delta(t) piecewise linear between knots
``YAW_KNOT_S`` apart and a Gaussian prior (``YAW_PRIOR_DEG`` per knot), the model stays linear: calibration
parameters theta and knot values beta solve one regularised least-squares system, whose calibration part is no
longer pulled by the wander where the heading changes within a knot interval (a yaw turn). What remains is what
level flight cannot tell: the mean yaw error, which a mounting rotation about the body's z axis mimics when
level (banked and pitched flight tells them apart: on simulated flights the fit recovers it to 0.04 deg).

The system's sums are kept per time block, so that the fits leaving blocks out (held-back residual, jackknife)
are sums of blocks and one small solve each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.arrays import row_norms
from .linear import Stacked, block_edges, restriction, theta_matrix

YAW_KNOT_S = 10.0
YAW_PRIOR_DEG = 2.0
IRLS_ITERATIONS = 3


@dataclass
class _Sums:
    G: np.ndarray        # (K, m, m)
    H: np.ndarray        # (K, m, 3)
    S: np.ndarray        # (K, J, 3m): sum w B_j vec(phi u^T)
    d: np.ndarray        # (K, J) diagonal of the beta block
    off: np.ndarray      # (K, J) first off-diagonal
    rb: np.ndarray       # (K, J)


class YawProblem:
    """phi Theta - delta(t) u = b, delta piecewise linear in t, with the blocks' sums."""

    def __init__(self, phi, b, u, t, structure: str, blocks: np.ndarray, n_blocks: int) -> None:
        self.phi, self.b, self.u = phi, b, u
        self.m = phi.shape[1]
        self.T, self.t0 = restriction(structure, self.m)
        x = (t - t[0]) / YAW_KNOT_S
        self.j0 = np.floor(x).astype(np.int64)
        self.a = x - self.j0
        self.J = int(self.j0.max()) + 2
        self.blocks, self.K = blocks, n_blocks
        self.y = b - phi @ theta_matrix(np.zeros(self.T.shape[1]), self.T, self.t0, self.m)
        self.uu = np.einsum("ij,ij->i", u, u)
        self.uy = np.einsum("ij,ij->i", u, self.y)
        self._stacked = Stacked(phi, self.y)
        # phi^T is the stacked rows' first m (C-contiguous already: no second copy of phi)
        self._phiT, self._uT = self._stacked.rows[:self.m], np.ascontiguousarray(u.T)
        # each sample adds to row (block, knot) with weight 1 - a at its knot j0 and a at j0 + 1
        rows0 = self.blocks * self.J + self.j0
        self._segments = [self._segments_of(rows0), self._segments_of(rows0 + 1)]
        self._edges = block_edges(blocks, n_blocks)
        self._buffer: np.ndarray | None = None

    @staticmethod
    def _segments_of(rows: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """(order putting the samples in row order or None when they are, each row's first sample in that order,
        the rows)."""
        order = None if np.all(rows[1:] >= rows[:-1]) else np.argsort(rows, kind="stable")
        r = rows if order is None else rows[order]
        starts = np.flatnonzero(np.r_[True, r[1:] != r[:-1]])
        return order, starts, r[starts]

    def _binned(self, Y: np.ndarray, knot: int) -> np.ndarray:
        """The sums of the columns of Y (k, n) per (block, knot) row (k, K*J): at each sample's own knot
        (``knot`` 0) or the next (1). The samples of one row are contiguous in time, so these are sums of
        contiguous runs (np.add.reduceat; issue 23: a sparse binning product needed the (n, k) array transposed)."""
        order, starts, rows = self._segments[knot]
        out = np.zeros((Y.shape[0], self.K * self.J))
        out[:, rows] = np.add.reduceat(Y if order is None else Y[:, order], starts, axis=1)
        return out

    def sums(self, w: np.ndarray) -> _Sums:
        m, K, J = self.m, self.K, self.J
        G, H, _, _ = self._stacked.moments(w, self._edges)
        # per knot weight c (w (1 - a) at j0, w a at j0 + 1): c vec(phi u^T) in Theta's column-stacked layout
        # (entry i*m + l = c u_i phi_l), c u.y, and the beta block: c (1 - a) |u|^2 and c a |u|^2
        binned = []
        if self._buffer is None:                # reused by every call: a fresh 50 MB (1-hour flight) each time costs
            self._buffer = np.empty((3 * m + 3, w.size))    # its page faults
        for knot, c in enumerate((w * (1 - self.a), w * self.a)):
            Y = self._buffer[:3 * m + 3 - knot]
            cu = c * self._uT
            for i in range(3):
                np.multiply(cu[i], self._phiT, out=Y[i * m:(i + 1) * m])
            np.multiply(c, self.uy, out=Y[3 * m])
            cuu = c * self.uu
            np.multiply(cuu, self.a if knot else 1 - self.a, out=Y[3 * m + 1])
            if not knot:
                np.multiply(cuu, self.a, out=Y[3 * m + 2])      # (1 - a) a, booked at the first knot
            binned.append(self._binned(Y, knot))
        both = binned[0][:3 * m + 1] + binned[1][:3 * m + 1]
        d = binned[0][3 * m + 1] + binned[1][3 * m + 1]
        S = both[:3 * m].T.reshape(K, J, 3 * m)
        return _Sums(G, H, S, d.reshape(K, J), binned[0][3 * m + 2].reshape(K, J), -both[3 * m].reshape(K, J))

    def solve(self, sums: _Sums, keep: np.ndarray, sigma2: float) -> tuple[np.ndarray, np.ndarray]:
        """(theta, beta) from the blocks in ``keep`` (bool (K,)); ``sigma2``: residual variance per axis."""
        G, H = sums.G[keep].sum(0), sums.H[keep].sum(0)
        S = sums.S[keep].sum(0)
        N_full = np.kron(np.eye(3), G)
        N_tt = self.T.T @ N_full @ self.T
        N_tb = -self.T.T @ S.T
        off = sums.off[keep].sum(0)[:self.J - 1]
        # the prior in the objective's units: sum w |r|^2 + (sigma_axis^2 / sigma_yaw^2) |beta|^2
        N_bb = np.diag(sums.d[keep].sum(0) + sigma2 / np.radians(YAW_PRIOR_DEG) ** 2) + np.diag(off, 1) \
            + np.diag(off, -1)
        N = np.block([[N_tt, N_tb], [N_tb.T, N_bb]])
        rhs = np.concatenate([self.T.T @ H.T.reshape(-1), sums.rb[keep].sum(0)])
        x = np.linalg.solve(N, rhs)
        p = self.T.shape[1]
        return x[:p], x[p:]

    def residual(self, theta: np.ndarray, beta: np.ndarray | None, rows: slice = slice(None)) -> np.ndarray:
        """The residual of ``rows`` (all by default)."""
        res = self.phi[rows] @ theta_matrix(theta, self.T, self.t0, self.m) - self.b[rows]
        if beta is not None:
            res -= self.wander(beta, rows)
        return res

    def wander(self, beta: np.ndarray, rows: slice = slice(None)) -> np.ndarray:
        """delta(t) u of ``rows``: the expected field's first-order change by the yaw wander ``beta``."""
        j0, a = self.j0[rows], self.a[rows]
        delta = beta[j0] * (1 - a) + beta[np.minimum(j0 + 1, self.J - 1)] * a
        return delta[:, None] * self.u[rows]


def fit_with_yaw(problem: YawProblem, w_cov: np.ndarray, w_start: np.ndarray, theta_start: np.ndarray,
                 huber_delta: float, cv_blocks: np.ndarray, n_cv: int):
    """IRLS of the calibration with the yaw nuisance; returns (theta, beta, weights, residual, held-back residual
    norms per sample (each CV block predicted by the fit on the others, with the reference as logged turned by
    the mean yaw error that fit found), jackknife
    covariance of theta over the problem's blocks). ``cv_blocks`` must be unions of the problem's blocks."""
    w, theta = w_start, theta_start
    every = np.ones(problem.K, dtype=bool)
    res0 = problem.residual(theta, None)
    for _ in range(IRLS_ITERATIONS):
        sigma2 = float(np.sum(w * np.sum(res0 ** 2, 1)) / (3 * np.sum(w)))
        sums = problem.sums(w)
        theta, beta = problem.solve(sums, every, sigma2)
        res0 = problem.residual(theta, None)          # the next iteration's residual without the wander
        res = res0 - problem.wander(beta)
        w = w_cov * np.minimum(1.0, huber_delta / np.maximum(row_norms(res), 1e-300))
    block_of_cv = np.array([cv_blocks[np.searchsorted(problem.blocks, k)] for k in range(problem.K)])
    r_held = np.empty(problem.phi.shape[0])
    edges = block_edges(cv_blocks, n_cv)          # the CV blocks are contiguous in time
    for k in range(n_cv):
        keep = block_of_cv != k
        th, be = problem.solve(sums, keep, sigma2)
        test = slice(edges[k], edges[k + 1])
        # the held-back block against the logged yaw turned by the mean yaw error the others found (the knots
        # their samples touch; the held-back block's own knots are at the prior): the fit without the wander takes
        # that mean in as a rotation, which every block shares, and was scored with it (issue 20, seeds 10 and 14)
        known = np.zeros(problem.J, dtype=bool)
        known[problem.j0[keep[problem.blocks]]] = True
        r_held[test] = row_norms(problem.residual(th, None, test) - float(np.mean(be[known])) * problem.u[test])
    thetas = np.array([problem.solve(sums, np.arange(problem.K) != k, sigma2)[0] for k in range(problem.K)])
    dev = thetas - thetas.mean(axis=0)
    jack = (problem.K - 1) / problem.K * dev.T @ dev
    return theta, beta, w, res, r_held, jack
