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
from ..core.errors import FitRefused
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

    #: samples per pass of ``sums`` at least (whole runs of one (block, knot) row each): the (3 m + 3, chunk)
    #: products stay in cache between being made and being summed (issue 23: the whole flight's, 50 MB at 1 hour,
    #: went to memory and back twice per call)
    CHUNK = 8192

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
        self._chunks = [self._chunks_of(starts, phi.shape[0]) for _, starts, _ in self._segments]
        self._edges = block_edges(blocks, n_blocks)
        widest = max((hi - lo for chunks in self._chunks for lo, hi, _, _ in chunks), default=0)
        self._buffer = np.empty((3 * self.m + 3, widest))

    @staticmethod
    def _segments_of(rows: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """(order putting the samples in row order or None when they are, each row's first sample in that order,
        the rows)."""
        order = None if np.all(rows[1:] >= rows[:-1]) else np.argsort(rows, kind="stable")
        r = rows if order is None else rows[order]
        starts = np.flatnonzero(np.r_[True, r[1:] != r[:-1]])
        return order, starts, r[starts]

    @classmethod
    def _chunks_of(cls, starts: np.ndarray, n: int) -> list[tuple[int, int, int, int]]:
        """(first sample, end, first run, end) of each pass of ``sums``: whole runs of at least CHUNK samples
        (or what is left), so that each run is summed within one pass, as one ``np.add.reduceat`` of all samples
        sums it (the same additions in the same order: the same sums to the bit)."""
        bounds = np.append(starts, n)
        out, run = [], 0
        while run < starts.size:
            end = int(np.searchsorted(bounds, bounds[run] + cls.CHUNK, side="left"))
            end = min(max(end, run + 1), starts.size)
            out.append((int(bounds[run]), int(bounds[end]), run, end))
            run = end
        return out

    def _binned(self, w: np.ndarray, knot: int) -> np.ndarray:
        """The sums per (block, knot) row (K*J columns) of the products below at each sample's own knot (``knot``
        0, weight c = w (1 - a)) or the next (1, c = w a): c vec(phi u^T) in Theta's column-stacked layout (entry
        i*m + l = c u_i phi_l), c u.y, and the beta block: c (1 - a) |u|^2 at its own knot or c a |u|^2 at the
        next, and c a |u|^2 booked at the first knot ((1 - a) a, the off-diagonal). The samples of one row are
        contiguous in time, so these are sums of contiguous runs (np.add.reduceat; issue 23: a sparse binning
        product needed the (n, k) array transposed), made a few runs at a time (``_chunks_of``)."""
        m = self.m
        order, starts, rows = self._segments[knot]
        k = 3 * m + 3 - knot
        out = np.zeros((k, self.K * self.J))
        for lo, hi, r0, r1 in self._chunks[knot]:
            at = slice(lo, hi) if order is None else order[lo:hi]
            a = self.a[at]
            c = w[at] * a if knot else w[at] * (1 - a)
            Y = self._buffer[:k, :hi - lo]
            cu = c * self._uT[:, at]
            phiT = self._phiT[:, at]
            for i in range(3):
                np.multiply(cu[i], phiT, out=Y[i * m:(i + 1) * m])
            np.multiply(c, self.uy[at], out=Y[3 * m])
            cuu = c * self.uu[at]
            np.multiply(cuu, a if knot else 1 - a, out=Y[3 * m + 1])
            if not knot:
                np.multiply(cuu, a, out=Y[3 * m + 2])
            out[:, rows[r0:r1]] = np.add.reduceat(Y, starts[r0:r1] - lo, axis=1)
        return out

    def sums(self, w: np.ndarray) -> _Sums:
        m, K, J = self.m, self.K, self.J
        G, H, _, _ = self._stacked.moments(w, self._edges)
        binned = [self._binned(w, knot) for knot in (0, 1)]
        both = binned[0][:3 * m + 1] + binned[1][:3 * m + 1]
        d = binned[0][3 * m + 1] + binned[1][3 * m + 1]
        S = both[:3 * m].T.reshape(K, J, 3 * m)
        return _Sums(G, H, S, d.reshape(K, J), binned[0][3 * m + 2].reshape(K, J), -both[3 * m].reshape(K, J))

    def solve(self, sums: _Sums, keep: np.ndarray, sigma2: float) -> tuple[np.ndarray, np.ndarray]:
        """(theta, beta) from the blocks in ``keep`` (bool (K,)); ``sigma2``: residual variance per axis. The
        system [[N_tt, N_tb], [N_tb^T, N_bb]] has a tridiagonal beta block N_bb (each sample touches two
        neighbouring knots): beta is eliminated by a banded solve and theta solved from the Schur complement,
        instead of a dense solve of all J + p unknowns (a 1-hour flight: 375 of them, 18 solves a fit, ~0.15 s;
        issue 23). The same solution to rounding (tests/flight/test_flight_scoring.py)."""
        return self.solve_many(sums, [keep], sigma2)[0]

    def solve_many(self, sums: _Sums, keeps: list[np.ndarray], sigma2: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """``solve`` of each of ``keeps``, their tridiagonal eliminations done together (``solve_tridiagonals``:
        the fits leaving a block out, 15 a 1-hour flight, in one pass over the knots; the same figures to the
        bit as one at a time)."""
        systems, banded = [], np.zeros((len(keeps), 3, self.J))
        for k, keep in enumerate(keeps):
            G, H = sums.G[keep].sum(0), sums.H[keep].sum(0)
            S = sums.S[keep].sum(0)
            N_full = np.kron(np.eye(3), G)
            N_tt = self.T.T @ N_full @ self.T
            N_tb = -self.T.T @ S.T
            off = sums.off[keep].sum(0)[:self.J - 1]
            # the prior in the objective's units: sum w |r|^2 + (sigma_axis^2 / sigma_yaw^2) |beta|^2
            banded[k, 0, 1:], banded[k, 2, :-1] = off, off
            banded[k, 1] = sums.d[keep].sum(0) + sigma2 / np.radians(YAW_PRIOR_DEG) ** 2
            systems.append((N_tt, N_tb, H, np.column_stack([N_tb.T, sums.rb[keep].sum(0)])))
        p = self.T.shape[1]
        Xs = solve_tridiagonals(banded, np.stack([rhs for *_, rhs in systems]))   # N_bb^-1 [N_bt | r_b]
        out = []
        for (N_tt, N_tb, H, _), X in zip(systems, Xs):
            theta = np.linalg.solve(N_tt - N_tb @ X[:, :p], self.T.T @ H.T.reshape(-1) - N_tb @ X[:, p])
            out.append((theta, X[:, p] - X[:, :p] @ theta))
        return out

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


def solve_tridiagonal(banded: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """X with A X = rhs (J, k), A tridiagonal in ``scipy.linalg.solve_banded``'s (1, 1) layout (rows: the
    superdiagonal from column 1, the diagonal, the subdiagonal to column J - 2). Elimination without pivoting, as
    LAPACK's gbsv does when no row swap is needed. That is stable because the beta block is symmetric positive
    definite (a Gram matrix of the hat functions, sum w h h^T, plus a positive prior on the diagonal): every pivot
    is positive and no element grows. It is not diagonally dominant in general (a knot whose samples sit far from
    it, a near 1 before it and near 0 after, has a small diagonal against its neighbours' couplings). A pivot that is
    not positive (a knot without samples and a zero residual, so no prior either) is refused (``WanderUndetermined``), not
    turned into inf / NaN. Without scipy.linalg (~0.3 s of start-up, issue 23); the same solution to rounding, on
    dominant and non-dominant systems (tests/flight/test_flight_scoring.py)."""
    return solve_tridiagonals(banded[None], np.asarray(rhs)[None])[0]


class WanderUndetermined(FitRefused):
    """The yaw wander's system has a zero pivot: ``fit.fit_flight`` then fits without the wander (a nuisance kept
    only where it lowers the held-back residual, which an undetermined one cannot); the message is one line naming
    the cause and, for a caller that does not catch it, the command-line fix."""


def _singular(knot: int) -> WanderUndetermined:
    return WanderUndetermined(f"the logged yaw's wander is not determined at its knot {knot} "
                              f"({knot * YAW_KNOT_S:.0f} s into the flight): no samples there and a zero residual "
                              "(noise-free readings?), so its prior is zero too; leave the gap out with "
                              "--start/--end")


def solve_tridiagonals(banded: np.ndarray, rhs: np.ndarray) -> list[np.ndarray]:
    """``solve_tridiagonal`` of B systems at once: ``banded`` (B, 3, J), ``rhs`` (B, J, k). Each knot's step is one
    operation on all B systems' rows (the elimination's Python loop runs once, not B times), the same arithmetic
    on each element as one system alone."""
    B, _, n = banded.shape
    pivots, factors = np.empty((n, B)), np.empty((max(n - 1, 0), B))
    for b in range(B):                              # the LU factors: scalars, in plain floats
        upper, diag, lower = banded[b, 0, 1:].tolist(), banded[b, 1].tolist(), banded[b, 2, :-1].tolist()
        piv, fac = [diag[0]] + [0.0] * (n - 1), [0.0] * max(n - 1, 0)
        for j in range(n - 1):
            if not piv[j] > 0:
                raise _singular(j)
            fac[j] = lower[j] / piv[j]
            piv[j + 1] = diag[j + 1] - fac[j] * upper[j]
        if not piv[n - 1] > 0:
            raise _singular(n - 1)
        pivots[:, b], factors[:, b] = piv, fac
    up = np.ascontiguousarray(banded[:, 0, 1:].T)[:, :, None]       # (J - 1, B, 1)
    fc, pv = factors[:, :, None], pivots[:, :, None]
    x = np.ascontiguousarray(np.asarray(rhs, dtype=np.float64).transpose(1, 0, 2))   # (J, B, k), a copy
    for j in range(n - 1):
        x[j + 1] -= fc[j] * x[j]
    x[n - 1] /= pv[n - 1]
    for j in range(n - 2, -1, -1):
        x[j] = (x[j] - up[j] * x[j + 1]) / pv[j]
    # each system's (J, k) in Fortran order, as LAPACK returned it (and one system's solve, from the column-stacked
    # right-hand side): the products that follow then sum in the same order, to the bit
    return [np.asfortranarray(x[:, b]) for b in range(B)]


def fit_with_yaw(problem: YawProblem, w_cov: np.ndarray, w_start: np.ndarray, theta_start: np.ndarray,
                 huber_delta: float, cv_blocks: np.ndarray, n_cv: int):
    """IRLS of the calibration with the yaw nuisance; returns (theta, beta, weights, residual, held-back residual
    norms per sample (each CV block predicted by the fit on the others, with the reference as logged turned by
    the mean yaw error that fit found), the fits of theta leaving each of the problem's blocks out (K, p), for
    ``uncertainty.block_jackknife``). ``cv_blocks`` must be unions of the problem's blocks."""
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
    # every fit leaving blocks out (the held-back CV blocks, then the jackknife's), solved together
    left_out = problem.solve_many(sums, [block_of_cv != k for k in range(n_cv)] +
                                  [np.arange(problem.K) != k for k in range(problem.K)], sigma2)
    for k in range(n_cv):
        keep = block_of_cv != k
        th, be = left_out[k]
        test = slice(edges[k], edges[k + 1])
        # the held-back block against the logged yaw turned by the mean yaw error the others found (the knots
        # their samples touch; the held-back block's own knots are at the prior): the fit without the wander takes
        # that mean in as a rotation, which every block shares, and was scored with it (issue 20, seeds 10 and 14)
        known = np.zeros(problem.J, dtype=bool)
        known[problem.j0[keep[problem.blocks]]] = True
        r_held[test] = row_norms(problem.residual(th, None, test) - float(np.mean(be[known])) * problem.u[test])
    return theta, beta, w, res, r_held, np.array([th for th, _ in left_out[n_cv:]])
