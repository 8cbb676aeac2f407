"""The linear calibration model of the in-flight fit, solved from weighted moments.

With features ``phi = (raw_x, raw_y, raw_z, -1[, -s])`` the calibrated field is ``phi @ Theta`` where column i of
Theta holds row i of W, k_i = (W o)_i and q_i = (W c)_i. Every structure of W is a linear restriction
``vec(Theta) = T theta + t0``: general (rotation), symmetric (iron), a I (scale), I (offsets). The weighted least-
squares objective then depends on the data only through the moments ``G = sum w phi phi^T`` (m x m),
``H = sum w phi b^T`` (m x 3) and ``sum w |b|^2`` -- per time block, so that the fit on all blocks but one and the
residual on the one held back are small matrix algebra: one pass over the samples serves every model and fold.
"""

from __future__ import annotations

import numpy as np

STRUCTURES = ("offsets", "scale", "iron", "rotation")
_SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))   # ArduPilot's DIA_X..Z, ODI_X (xy), ODI_Y (xz), ODI_Z (yz)


def features(raw: np.ndarray, s: np.ndarray | None) -> np.ndarray:
    cols = [raw, -np.ones((raw.shape[0], 1))]
    if s is not None:
        cols.append(-s.reshape(-1, 1))
    return np.hstack(cols)


def restriction(structure: str, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, t0) with vec(Theta) = T theta + t0; vec stacks the columns of Theta (axis i: entries i*m .. i*m+m-1).

    theta = (W part, k_x, k_y, k_z[, q_x, q_y, q_z]); the W part is nothing (offsets), a (scale), the six
    entries of a symmetric W in _SYM order (iron), or W row-major (rotation)."""
    n_w = {"offsets": 0, "scale": 1, "iron": 6, "rotation": 9}[structure]
    n_extra = 3 * (m - 3)
    T = np.zeros((3 * m, n_w + n_extra))
    t0 = np.zeros(3 * m)
    if structure == "offsets":
        for i in range(3):
            t0[i * m + i] = 1.0
    elif structure == "scale":
        for i in range(3):
            T[i * m + i, 0] = 1.0
    elif structure == "iron":
        for col, (i, j) in enumerate(_SYM):
            T[i * m + j, col] = 1.0
            T[j * m + i, col] = 1.0
    else:
        for i in range(3):
            for j in range(3):
                T[i * m + j, 3 * i + j] = 1.0
    for e in range(m - 3):            # k (e = 0) and q (e = 1)
        for i in range(3):
            T[i * m + 3 + e, n_w + 3 * e + i] = 1.0
    return T, t0


class Stacked:
    """Features and target of one problem stacked as rows, ``(phi | b)^T`` (m + 3, n), contiguous: the weighted
    moments of every block are one product each (G, H and sum w |b|^2 together), and the residuals of several
    models one product per chunk -- for every IRLS iteration and every candidate model without re-stacking
    (issue 23: moments, residual norms and np.linalg.norm were a third of a 1-hour flight's fit)."""

    CHUNK = 16384                 # samples per product in ``residual_norms`` (the (3 k, chunk) block stays in cache)
    #: samples per piece of the transposed copy: the pieces stay in cache (1-hour flight, 15 x 360,000: 27 -> 12 ms
    #: CPU a copy, the same values; issue 23)
    COPY_CHUNK = 4096

    def __init__(self, phi: np.ndarray, b: np.ndarray) -> None:
        self.m = phi.shape[1]
        self.rows = np.empty((self.m + 3, phi.shape[0]))
        for lo in range(0, phi.shape[0], self.COPY_CHUNK):   # the transposes a few thousand rows at a time
            hi = lo + self.COPY_CHUNK
            self.rows[:self.m, lo:hi] = phi[lo:hi].T
            self.rows[self.m:, lo:hi] = b[lo:hi].T

    def moments(self, w: np.ndarray, edges: np.ndarray):
        """Per-block (G (K, m, m), H (K, m, 3), bb (K,), wsum (K,)) of the blocks ``edges[k]:edges[k + 1]``. The
        moments of the first m' features are the leading blocks of G and H."""
        m, K = self.m, edges.size - 1
        G, H, bb, ws = np.zeros((K, m, m)), np.zeros((K, m, 3)), np.zeros(K), np.zeros(K)
        for k in range(K):
            x, wk = self.rows[:, edges[k]:edges[k + 1]], w[edges[k]:edges[k + 1]]
            S = (x * wk) @ x.T
            G[k], H[k], bb[k], ws[k] = S[:m, :m], S[:m, m:], np.trace(S[m:, m:]), float(np.sum(wk))
        return G, H, bb, ws

    def residual_norms(self, Thetas: list[np.ndarray], start: int = 0, stop: int | None = None) -> np.ndarray:
        """|phi Theta - b| of samples start:stop for each Theta (m_i, 3) of the first m_i <= m features: (k, rows)."""
        k, stop = len(Thetas), self.rows.shape[1] if stop is None else stop
        M = np.zeros((3 * k, self.m + 3))
        for i, Theta in enumerate(Thetas):
            M[3 * i:3 * i + 3, :Theta.shape[0]] = Theta.T
            M[3 * i:3 * i + 3, self.m:] = -np.eye(3)
        out = np.empty((k, stop - start))
        for lo in range(start, stop, self.CHUNK):
            hi = min(lo + self.CHUNK, stop)
            r = M @ self.rows[:, lo:hi]
            r *= r
            r3 = r.reshape(k, 3, -1)
            o = out[:, lo - start:hi - start]
            np.add(r3[:, 0], r3[:, 1], out=o)
            o += r3[:, 2]
        return np.sqrt(out, out=out)


def block_edges(blocks: np.ndarray, n_blocks: int) -> np.ndarray:
    """Start of each of the contiguous ``blocks`` (0..n_blocks-1, non-decreasing) and the end."""
    return np.searchsorted(blocks, np.arange(n_blocks + 1))


def moments(phi: np.ndarray, b: np.ndarray, w: np.ndarray, blocks: np.ndarray, n_blocks: int):
    """Per-block (G (K, m, m), H (K, m, 3), bb (K,), wsum (K,)) (one-off: ``Stacked`` where the same phi and b
    serve several weights or models)."""
    m = phi.shape[1]
    G = np.zeros((n_blocks, m, m))
    H = np.zeros((n_blocks, m, 3))
    bb = np.zeros(n_blocks)
    ws = np.zeros(n_blocks)
    # blocks are contiguous in time: slice rather than mask
    edges = block_edges(blocks, n_blocks)
    for k in range(n_blocks):
        sl = slice(edges[k], edges[k + 1])
        pw = phi[sl] * w[sl, None]
        G[k] = pw.T @ phi[sl]
        H[k] = pw.T @ b[sl]
        bb[k] = float(np.sum(w[sl] * np.einsum("ij,ij->i", b[sl], b[sl])))
        ws[k] = float(np.sum(w[sl]))
    return G, H, bb, ws


def solve_moments(G: np.ndarray, H: np.ndarray, T: np.ndarray, t0: np.ndarray) -> np.ndarray:
    """theta minimising sum w |phi Theta - b|^2 given the summed moments."""
    return _solve_normal(_normal(G, T, t0), H, T)


def _normal(G: np.ndarray, T: np.ndarray, t0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, N_full t0) of ``solve_moments``: what depends on G only (the lag search's 81 steps share them)."""
    N_full = np.kron(np.eye(3), G)
    return T.T @ N_full @ T, N_full @ t0


def _solve_normal(normal: tuple[np.ndarray, np.ndarray], H: np.ndarray, T: np.ndarray) -> np.ndarray:
    N, Nt0 = normal
    rhs = T.T @ (H.T.reshape(-1) - Nt0)             # column i of H (axis i) is block i of vec(Theta)
    try:
        return np.linalg.solve(N, rhs)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(N, rhs, rcond=None)[0]


def theta_matrix(theta: np.ndarray, T: np.ndarray, t0: np.ndarray, m: int) -> np.ndarray:
    """Theta (m, 3) from theta."""
    return (T @ theta + t0).reshape(3, m).T


def sum_squares(Theta: np.ndarray, G: np.ndarray, H: np.ndarray, bb: float) -> float:
    """sum w |phi Theta - b|^2 from the moments."""
    return float(np.trace(Theta.T @ G @ Theta) - 2 * np.trace(Theta.T @ H) + bb)


def normal_matrix(G: np.ndarray, T: np.ndarray) -> np.ndarray:
    return T.T @ np.kron(np.eye(3), G) @ T


def unpack(theta: np.ndarray, structure: str, with_signal: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(W, o, c) from theta: the calibration is W (raw - o - c s)."""
    if structure == "offsets":
        W, rest = np.eye(3), theta
    elif structure == "scale":
        W, rest = theta[0] * np.eye(3), theta[1:]
    elif structure == "iron":
        W = np.zeros((3, 3))
        for value, (i, j) in zip(theta[:6], _SYM):
            W[i, j] = W[j, i] = value
        rest = theta[6:]
    else:
        W, rest = theta[:9].reshape(3, 3), theta[9:]
    W_inv = np.linalg.inv(W)
    q = rest[3:6] if with_signal else np.zeros(3)
    return W, W_inv @ rest[:3], W_inv @ q


def rows_jacobian(phi: np.ndarray, T: np.ndarray) -> np.ndarray:
    """d(calibrated)/d(theta) at each row: (n, 3, p)."""
    m = phi.shape[1]
    Tm = T.reshape(3, m, -1)                         # axis i, feature j, parameter
    return np.einsum("nj,ijp->nip", phi, Tm)


def least_squares_rms(phi: np.ndarray, b: np.ndarray, w: np.ndarray, structure: str) -> float:
    """Weighted RMS residual of the least-squares fit of ``structure`` (one pass of moments)."""
    one = np.zeros(phi.shape[0], dtype=np.int64)
    G, H, bb, ws = moments(phi, b, w, one, 1)
    return rms_from_moments(G[0], H[0], float(bb[0]), float(ws[0]), structure)


def rms_from_moments(G: np.ndarray, H: np.ndarray, bb: float, ws: float, structure: str) -> float:
    """``least_squares_rms`` from the summed moments (G (m, m), H (m, 3), sum w |b|^2, sum w)."""
    T, t0 = restriction(structure, G.shape[0])
    theta = solve_moments(G, H, T, t0)
    return float(np.sqrt(max(sum_squares(theta_matrix(theta, T, t0, G.shape[0]), G, H, bb), 0) / ws))


def least_squares_rms_along(phi: np.ndarray, b0: np.ndarray, db: np.ndarray, w: np.ndarray, structure: str,
                            steps: np.ndarray) -> np.ndarray:
    """``least_squares_rms(phi, b0 + step * db, w, structure)`` for every step, from one pass of moments: G does
    not depend on the step, H and sum w |b|^2 are linear and quadratic in it (the lag search's 81 grid points
    cost one pass instead of 81)."""
    one = np.zeros(phi.shape[0], dtype=np.int64)
    G, H0, bb0, ws = moments(phi, b0, w, one, 1)
    _, Hd, dd, _ = moments(phi, db, w, one, 1)
    cross = float(np.sum(w * np.einsum("ij,ij->i", b0, db)))
    return _rms_along(G[0], H0[0], Hd[0], float(bb0[0]), cross, float(dd[0]), float(ws[0]), structure, steps)


def least_squares_rms_along_leaving_out(phi: np.ndarray, b0: np.ndarray, db: np.ndarray, w: np.ndarray,
                                        structure: str, steps: np.ndarray, blocks: np.ndarray,
                                        n_blocks: int) -> np.ndarray:
    """``least_squares_rms_along`` with each of the contiguous ``blocks`` (0..n_blocks-1) left out in turn
    (a delete-one-block jackknife's costs): (n_blocks, steps), from one pass of per-block moments."""
    G, H0, bb0, ws = moments(phi, b0, w, blocks, n_blocks)
    _, Hd, dd, _ = moments(phi, db, w, blocks, n_blocks)
    cross = np.bincount(blocks, weights=w * np.einsum("ij,ij->i", b0, db), minlength=n_blocks)
    return np.array([_rms_along(G.sum(0) - G[k], H0.sum(0) - H0[k], Hd.sum(0) - Hd[k], float(bb0.sum() - bb0[k]),
                                float(cross.sum() - cross[k]), float(dd.sum() - dd[k]), float(ws.sum() - ws[k]),
                                structure, steps) for k in range(n_blocks)])


def _rms_along(G: np.ndarray, H0: np.ndarray, Hd: np.ndarray, bb0: float, cross: float, dd: float, ws: float,
               structure: str, steps: np.ndarray) -> np.ndarray:
    """The weighted RMS residual at each step from the summed moments of b0 (H0, bb0), of db (Hd, dd) and their
    cross term sum w b0.db."""
    m = G.shape[0]
    T, t0 = restriction(structure, m)
    out = np.empty(len(steps))
    normal = _normal(G, T, t0)                      # the same for every step: made once (issue 23)
    for i, step in enumerate(steps):
        H = H0 + step * Hd
        bb = bb0 + 2 * step * cross + step * step * dd
        theta = _solve_normal(normal, H, T)
        out[i] = np.sqrt(max(sum_squares(theta_matrix(theta, T, t0, m), G, H, bb), 0) / ws)
    return out

