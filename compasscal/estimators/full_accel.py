"""Joint magnetometer + accelerometer fit: offset + full 3x3 W (rotation into the accelerometer frame) + dip.

Model (conditioned data ``x = (m - c) / s``, field strength 1 in those units): per sample an unknown attitude
``A_i`` (columns: north, east, down in the body frame) gives the body field ``b_i = A_i (cos d, 0, sin d)`` and
gravity ``g_i = A_i e_3``; the magnetometer reads ``x_i = D b_i + o + e_i`` (``e ~ N(0, sigma_m^2 I)``) and the
accelerometer direction ``ghat_i = -f_i / |f_i| = g_i + n_i`` (tangential noise ``sigma_g``). The estimator is the
full maximum-likelihood fit with a latent attitude per sample (3 nuisance parameters per quasi-static sample):

    min over (o, D, d, A_1..A_N) of  sum |x_i - D b_i - o|^2 / sigma_m^2 + |ghat_i - g_i|^2 / sigma_g^2

solved by variable projection: for fixed (o, D, d) every attitude is refined by its own vectorised 3x3 Gauss-Newton
step, and the 13x13 reduced normal equations (Schur complement of the per-sample attitude blocks) are accumulated
chunk by chunk and drive a Levenberg-Marquardt step of the global parameters. Unlike a two-residual fit
(``|b| = F`` and ``b.g = F sin d`` with per-sample whitening weights), this has no weight-derivative pitfall and no
sigma^2 bias along gravity from the normalisation; its Fisher information is exactly the one of
``compasscal.estimators.crlb.fisher_joint``. Rows with NaN accel (not quasi-static) keep only the magnetometer residual
(their attitude has one free rotation about b, regularised by a tiny damping).

Start: the ``full`` (or, when that is ill-conditioned, the ``sphere``) magnetometer-only fit, then the rotation
that makes ``b.ghat`` constant (linearised, iterated), then the joint fit. ``sigma_g`` is estimated from the spread
of |accel| (robust MAD), ``sigma_m`` from the magnetometer-only residual. W = D^-1 maps raw-minus-offset into the
accelerometer frame (``frame="accelerometer"``). Scale rule as in ``full``: with field_strength given
``|W (m - o)| = F``; else det W = 1 and field_strength is the fitted radius. Parameters: 13 (offset 3, W 9, dip 1).

Cost: every per-sample quantity is computed on whole chunks of samples (``CHUNK``) with closed-form 3x3 algebra
(cross products, a 3x3 Cholesky), so one pass costs O(N) and a few arrays of ``CHUNK`` floats. Up to
``SUBSAMPLE_ABOVE`` samples the LM keeps every attitude between iterations (warm start). Above it the whole fit
(start included) runs on ~``SUBSAMPLE`` rows evenly spaced in time; ``sigma_m`` is the start fit's residual std
re-evaluated on all rows; then Gauss-Newton polishes on all rows: one pass for the reduced normal equations, then
gradient-only passes, each computing the attitudes afresh per chunk (closed form + one Gauss-Newton step, never
stored: memory stays flat), until the remaining step is below 0.1 standard deviation (taken without another pass).
The first of them reads a random sample of chunks where the step it gives is then known to 0.01 standard deviation
(``_joint_polish``: the bound from the sample's own spread; else more chunks, up to all). The result is the all-data
optimum to ~1e-2 of its standard deviation (tests/estimators/test_full_accel.py).
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..data.calibration import Model
from ..core.arrays import median, row_norms
from ..core.errors import InputError
from ..geometry import solvers
from ..geometry.attitude import down_from_specific_force
from ..geometry.rotations import matrix_from_rotation_vector, polar_rotation_deg, rodrigues_coefficients
from ..core.limits import MAX_JACOBIAN_CONDITION, MAX_JACOBIAN_CONDITION_JOINT
from . import _geometric as G
from . import full, sphere
from ._joint_polish import levenberg_marquardt_reduced as _levenberg_marquardt, polish as _polish
from .base import FitResult, Frame

NAME = Model.FULL_ACCEL
N_PARAMS = 13
NEEDS_ACCEL = True

_EPS_LATENT = 1e-10  # relative to the scale of the latent block


def gravity_directions(accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit 'down' vectors -f/|f| (N, 3) and the mask of rows that have one (finite, non-zero accel)."""
    return down_from_specific_force(accel)


def accel_direction_noise(accel: np.ndarray, ok: np.ndarray) -> float:
    """Accelerometer direction noise (rad) from the robust spread of |f| (isotropic noise: same per axis)."""
    # robust_relative_spread's figure to the bit, 1e6 rows in ~1/3 the CPU: the norms of every row, then the rows
    # ``ok`` picks (each row's norm as before: no (N, 3) copy), and core.arrays' medians (np.median's, faster)
    norms = row_norms(accel)[ok]
    med = median(norms) if norms.size else float("nan")
    spread = 1.4826 * median(np.abs(norms - med)) / med if med > 0 else float("nan")
    return float(np.clip(spread, 1e-5, 0.2)) if np.isfinite(spread) else 1e-3


#: rows per chunk of the per-sample work (~100 arrays of this length stay in cache)
CHUNK = 8192
#: above SUBSAMPLE_ABOVE samples the fit first converges on ~SUBSAMPLE rows evenly spaced in time, then polishes
#: on all rows (Gauss-Newton passes on the reduced normal equations, statistical stopping): the answer is the
#: all-data optimum, the cost ~2-3 passes over the data
SUBSAMPLE = 16384
SUBSAMPLE_ABOVE = 4 * SUBSAMPLE
#: Gauss-Newton steps of every attitude per pass: from the closed-form (TRIAD) attitude of a fresh pass, and from
#: the previous iteration's attitudes (warm start). One step from TRIAD leaves the reduced gradient within ~1e-3
#: standard deviations of the fully converged one (the Schur elimination absorbs the attitudes' first-order error).
REFINE_FRESH = 1
REFINE_WARM = 2


def _cross(a, b):
    """Row-wise cross product of (3, k) arrays (or 3-tuples of rows), written into one array: no np.stack copy."""
    out = np.empty((3,) + np.shape(a[0]))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        np.multiply(a[j], b[k], out=out[i])
        out[i] -= a[k] * b[j]
    return out


def _unit(v):
    return v / np.maximum(np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), 1e-300)


def _rotate(k, *vs):
    """Rotate the columns of every (3, n) array in vs by the per-sample rotation vector k (3, n) (Rodrigues)."""
    a, b = rodrigues_coefficients(k[0] * k[0] + k[1] * k[1] + k[2] * k[2])
    out = []
    for v in vs:
        kv = _cross(k, v)
        out.append(v + a * kv + b * _cross(k, kv))
    return out


def _triad(b, ghat, ok, dip):
    """Closed-form attitudes (north, down columns, each (3, k)) from body field directions b and gravity ghat.

    Quasi-static rows: down = ghat, east = down x b (TRIAD, gravity primary); rows without gravity: any attitude
    with A b_ned = b_hat."""
    bh = _unit(b)
    east = _cross(ghat, bh)
    ne = np.sqrt(east[0] * east[0] + east[1] * east[1] + east[2] * east[2])
    bad = np.flatnonzero(~ok | (ne < 1e-6))   # their own attitudes, made on their columns only (the same figures)
    if bad.size:
        bh_bad = bh[:, bad]
        h = np.where(np.abs(bh_bad[0]) < 0.9, np.array([[1.0], [0.0], [0.0]]), np.array([[0.0], [1.0], [0.0]]))
        east = east / np.where(ne > 0, ne, 1.0)
        east[:, bad] = _unit(_cross(bh_bad, h))
    else:
        east = east / ne
    down = _unit(ghat - (ghat[0] * east[0] + ghat[1] * east[1] + ghat[2] * east[2]) * east)
    if bad.size:
        down[:, bad] = np.sin(dip) * bh_bad + np.cos(dip) * _cross(bh_bad, east[:, bad])
    return _cross(east, down), down


class _Problem:
    """The latent-attitude ML problem in normalised units, data stored transposed ((3, N), contiguous rows).

    Attitudes are kept as their north and down columns (east = down x north is never needed). A pass over the data
    refines every attitude by a few vectorised 3x3 Gauss-Newton steps for fixed global parameters, then accumulates
    the 13x13 reduced normal equations (Schur complement of the per-sample attitude blocks, through a closed-form
    3x3 Cholesky) chunk by chunk. ``state=None``: the attitudes are computed afresh per chunk (closed form, then
    refined) and never stored, so the memory stays flat; else they are read from and written to ``state``."""

    def __init__(self, x, ghat, ok, sig_m, sig_g, w, xT=None):
        self.xT = np.ascontiguousarray(x.T) if xT is None else xT
        self.gT = np.ascontiguousarray(ghat.T)
        self.ok = np.ascontiguousarray(ok)
        self.okf = ok.astype(np.float64)
        self.sig_m, self.sig_g = float(sig_m), float(sig_g)
        self.w = w
        self.sw = None if w is None else np.sqrt(w)
        self.n = self.xT.shape[1]

    def chunk_count(self) -> int:
        """The chunks a pass reads (``CHUNK`` rows each, the last one shorter)."""
        return -(-self.n // CHUNK)

    @staticmethod
    def unpack(p):
        return p[:3], p[3:12].reshape(3, 3), p[12]

    def initial_state(self, p):
        o, D, d = self.unpack(p)
        W = np.linalg.inv(D)
        nr = np.empty((3, self.n))
        dn = np.empty((3, self.n))
        for sl in G.chunks(self.n, CHUNK):
            nr[:, sl], dn[:, sl] = _triad(W @ (self.xT[:, sl] - o[:, None]), self.gT[:, sl], self.ok[sl], d)
        return nr, dn

    def _blocks(self, o, D, cd, sd, eps, x, gh, gf, nr, dn):
        """Residuals, latent Jacobian (3 columns of (3, k)), Cholesky factor of the latent block, J_phi^T r."""
        b = cd * nr + sd * dn
        im = 1.0 / self.sig_m
        rm = (x - D @ b - o[:, None]) * im
        Di = D * im
        Jm = np.empty((3, 3, b.shape[1]))  # -D (b x e_j) / sig_m, column j
        for j, (u, v) in enumerate(((2, 1), (0, 2), (1, 0))):
            np.multiply(Di[:, u:u + 1], b[v], out=Jm[j])
            Jm[j] -= Di[:, v:v + 1] * b[u]
        g = dn
        gf2 = gf * gf

        def dot(u, v):
            return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

        m00 = dot(Jm[0], Jm[0]) + gf2 * (1 - g[0] * g[0]) + eps
        m11 = dot(Jm[1], Jm[1]) + gf2 * (1 - g[1] * g[1]) + eps
        m22 = dot(Jm[2], Jm[2]) + gf2 * (1 - g[2] * g[2]) + eps
        m01 = dot(Jm[0], Jm[1]) - gf2 * g[0] * g[1]
        m02 = dot(Jm[0], Jm[2]) - gf2 * g[0] * g[2]
        m12 = dot(Jm[1], Jm[2]) - gf2 * g[1] * g[2]
        # J_phi^T r: magnetometer part + gravity part gf^2 (g x ghat)
        gxh = _cross(g, gh)
        rphi = gf2 * gxh
        for j in range(3):
            rphi[j] += dot(Jm[j], rm)
        l00 = np.sqrt(m00)
        l10 = m01 / l00
        l20 = m02 / l00
        l11 = np.sqrt(np.maximum(m11 - l10 * l10, eps * 1e-6))
        l21 = (m12 - l20 * l10) / l11
        l22 = np.sqrt(np.maximum(m22 - l20 * l20 - l21 * l21, eps * 1e-6))
        L = (l00, l10, l20, l11, l21, l22)
        rg = (gh - g) * gf
        return b, rm, rg, Jm, L, rphi

    @staticmethod
    def _lsolve(L, v):
        """L^-1 v for the per-sample lower-triangular factors; v (3, ...) with samples on the last axis."""
        l00, l10, l20, l11, l21, l22 = L
        y0 = v[0] / l00
        y1 = (v[1] - l10 * y0) / l11
        y2 = (v[2] - l20 * y0 - l21 * y1) / l22
        return y0, y1, y2

    @staticmethod
    def _ltsolve(L, y):
        l00, l10, l20, l11, l21, l22 = L
        z2 = y[2] / l22
        z1 = (y[1] - l21 * z2) / l11
        z0 = (y[0] - l10 * z1 - l20 * z2) / l00
        return z0, z1, z2  # a tuple of rows: every caller indexes it (no np.stack copy)

    def evaluate(self, p, state=None, n_refine=None, normal=True, parts=None, only=None):
        """One pass: refine the attitudes, then the reduced J^T J (13x13, None unless ``normal``), the reduced J^T r
        and the cost at them. ``parts`` (a dict): each chunk's own (J^T r, the sums of its J^T J or None, cost) by chunk
        number, their sums the pass's (``chunk_normal`` makes a chunk's J^T J); ``only``: the chunk numbers to pass
        over (the rest left out)."""
        o, D, d = self.unpack(p)
        cd, sd = float(np.cos(d)), float(np.sin(d))
        W = np.linalg.inv(D) if state is None else None
        eps = _EPS_LATENT * (float(np.sum(D * D)) / self.sig_m ** 2 + 1.0 / self.sig_g ** 2)
        if n_refine is None:
            n_refine = REFINE_FRESH if state is None else REFINE_WARM
        H = np.zeros((13, 13)) if normal else None
        G7 = np.zeros((7, 7))  # Gram of (1, b, D db/dd) (``_add_direct_normal``)
        gvec = np.zeros(13)
        cost = 0.0
        im = 1.0 / self.sig_m
        slices = list(G.chunks(self.n, CHUNK))
        for j in (range(len(slices)) if only is None else only):
            sl = slices[j]
            x, gh = self.xT[:, sl], self.gT[:, sl]
            gf = self.okf[sl] / self.sig_g
            if state is None:
                nr, dn = _triad(W @ (x - o[:, None]), gh, self.ok[sl], d)
            else:
                nr, dn = state[0][:, sl], state[1][:, sl]
            for _ in range(n_refine):
                _, _, _, _, L, rphi = self._blocks(o, D, cd, sd, eps, x, gh, gf, nr, dn)
                phi = self._ltsolve(L, self._lsolve(L, rphi))  # Gauss-Newton: A <- R(M^-1 J^T r) A
                nr, dn = _rotate(phi, nr, dn)
            b, rm, rg, Jm, L, rphi = self._blocks(o, D, cd, sd, eps, x, gh, gf, nr, dn)
            if state is not None:
                state[0][:, sl], state[1][:, sl] = nr, dn
            w = None if self.w is None else self.w[sl]
            c_ = np.einsum("ij,ij->j", rm, rm) + np.einsum("ij,ij->j", rg, rg)
            cost_c = float(c_.sum() if w is None else c_ @ w)
            cost += cost_c
            Ddb = D @ (cd * dn - sd * nr)
            # reduced gradient Jt^T (r - J_phi M^-1 J_phi^T r): the attitudes' own Gauss-Newton step eliminated
            phi = self._ltsolve(L, self._lsolve(L, rphi))
            v = rm - (Jm[0] * phi[0] + Jm[1] * phi[1] + Jm[2] * phi[2])
            if w is not None:
                v = v * w
            g_c = np.zeros(13)      # 0 - a, then added: the pass's sum to the bit as if subtracted in place
            g_c[:3] -= im * v.sum(axis=1)
            g_c[3:12] -= im * (v @ b.T).ravel()
            g_c[12] -= im * float(np.einsum("ij,ij->", Ddb, v))
            gvec += g_c
            H_c = None
            if normal:
                sw = None if w is None else self.sw[sl]
                if parts is None:
                    _reduced_normal(H, G7, b, Ddb, Jm, L, sw, self._lsolve)
                else:   # the chunk's own sums, added: finished (``chunk_normal``) only where one is asked for
                    H_c = (np.zeros((13, 13)), np.zeros((7, 7)))
                    _reduced_normal(H_c[0], H_c[1], b, Ddb, Jm, L, sw, self._lsolve)
                    H += H_c[0]
                    G7 += H_c[1]
            if parts is not None:
                parts[j] = (g_c, H_c, cost_c)
        if normal:
            _add_direct_normal(H, G7, im)
        return H, gvec, cost

    def chunk_normal(self, part) -> np.ndarray:
        """A chunk's own reduced J^T J from the sums ``evaluate`` keeps in ``parts`` (theirs add up to the pass's)."""
        H_c = part[1][0].copy()
        _add_direct_normal(H_c, part[1][1], 1.0 / self.sig_m)
        return H_c


def _reduced_normal(H, G7, b, Ddb, Jm, L, sw, lsolve):
    """One chunk's part of the reduced J^T J: the Gram of (1, b, D db/dd) into ``G7`` (``_add_direct_normal`` makes
    Jt^T Jt of it: the global parameters' Jacobian is -e_r, -b, -D db/dd per residual row r, over sig_m), and
    -Z Z^T into ``H``, Z = Jt^T J_phi L^-T (13, 3 latent, k) built from L^-1 J_phi^T (3 lsolves, not 13)."""
    k = b.shape[1]
    M = np.empty((7, k))
    M[0], M[1:4], M[4:7] = 1.0, b, Ddb
    Ms = M if sw is None else M * sw
    G7 += Ms @ Ms.T
    y = lsolve(L, Jm if sw is None else Jm * sw)   # y[l][r] = (L^-1 J_phi[r, :])_l (3 residual rows, k)
    Z = np.empty((13, k))                          # row l of Z^T, unscaled (1 / sig_m^2: _add_direct_normal)
    for y_l in y:
        Z[0:3] = y_l
        np.multiply(y_l[:, None, :], b[None, :, :], out=Z[3:12].reshape(3, 3, k))
        Z[12] = np.einsum("rk,rk->k", Ddb, y_l)
        H -= Z @ Z.T


def _add_direct_normal(H, G7, im):
    """H <- (H + Jt^T Jt) / sig_m^2 from the Gram ``G7`` of (1, b, D db/dd) over the samples (``_reduced_normal``)."""
    for r in range(3):
        idx = [r, 3 + 3 * r, 4 + 3 * r, 5 + 3 * r]
        H[np.ix_(idx, idx)] += G7[0:4, 0:4]
        H[idx, 12] += G7[0:4, 4 + r]
        H[12, idx] += G7[0:4, 4 + r]
    H[12, 12] += np.trace(G7[4:7, 4:7])
    H *= im * im


def align_rotation(b: np.ndarray, ghat: np.ndarray, iters: int = 8) -> tuple[np.ndarray, float]:
    """Rotation Q and sin(dip) that make (Q b).ghat constant (least squares, linearised and iterated)."""
    Q = np.eye(3)
    t = float(np.mean(np.einsum("ij,ij->i", b, ghat)))
    for _ in range(iters):
        bq = b @ Q.T
        X = np.concatenate([np.cross(bq, ghat), -np.ones((b.shape[0], 1))], 1)
        y = -np.einsum("ij,ij->i", bq, ghat)
        sol = np.linalg.lstsq(X, y, rcond=1e-10)[0]
        Q = matrix_from_rotation_vector(sol[:3]) @ Q
        t = float(sol[3])
        if np.max(np.abs(sol[:3])) < 1e-12:
            break
    return Q, t


def _start(mag, weights, c, s, ghat, ok):
    """Magnetometer-only start (full, or sphere when that is ill-conditioned) and the rotation into the accelerometer
    frame, as normalised global parameters (o, D = W^-1, dip), with sigma_m (normalised) and the start fit."""
    start = full.fit(mag, weights=weights)
    if start.info["jacobian_condition"] > MAX_JACOBIAN_CONDITION or start.info.get("min_eigenvalue", 1) <= 0:
        sph = sphere.fit(mag, weights=weights)
        if not (start.info.get("min_eigenvalue", 1) > 0) or np.linalg.norm(sph.offset - start.offset) > \
                0.2 * sph.field_strength:
            start = sph
    x = (mag - c) / s
    o_n = (start.offset - c) / s
    W_n = start.matrix * s / start.field_strength
    sig_m = max(start.info.get("noise_std", 0.0) / s, 1e-9)
    b_s = (x - o_n) @ W_n.T
    Q, tdip = align_rotation(b_s[ok], ghat[ok])
    W_n = Q @ W_n
    # tdip < 0: magnetometer handedness opposite to the accelerometer's expectation: keep det > 0, dip < 0
    dip0 = float(np.arcsin(np.clip(tdip / np.mean(np.linalg.norm(b_s[ok], axis=1)), -0.999, 0.999)))
    return np.concatenate([o_n, np.linalg.inv(W_n).ravel(), [dip0]]), sig_m, start


def _start_noise(start: FitResult, xT: np.ndarray, c, s, weights) -> float:
    """The start fit's noise estimate (first-order distance of the samples from its ellipsoid, dof-corrected, as in
    ``full``/``sphere``) re-evaluated on all samples (normalised, transposed (3, N)), in chunks: a subsample's fit then
    weights the joint problem exactly as a fit on all data would."""
    Wn = start.matrix * s / start.field_strength
    on = (start.offset - c) / s
    ss = 0.0
    for sl in G.chunks(xT.shape[1], CHUNK):
        bb = Wn @ (xT[:, sl] - on[:, None])
        nb = np.sqrt(bb[0] * bb[0] + bb[1] * bb[1] + bb[2] * bb[2])
        a = Wn.T @ (bb / nb)
        r2 = (nb - 1.0) ** 2 / (a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
        ss += float(r2.sum() if weights is None else r2 @ weights[sl])
    n_used = xT.shape[1] if weights is None else int(np.count_nonzero(weights))
    return float(s * np.sqrt(ss / max(n_used - start.n_params, 1)))


def _dof(weights, ok):
    used = np.ones(ok.shape[0], dtype=bool) if weights is None else weights > 0
    return max(2 * int(np.count_nonzero(used & ok)) + int(np.count_nonzero(used & ~ok)) - N_PARAMS, 1)


def fit(mag, *, accel=None, field_strength=None, weights=None, progress: Callable[[float], None] | None = None,
        max_iter: int = 50, sigma_accel_dir: float | None = None,
        subsample_above: int | None = None, subsample: int | None = None) -> FitResult:
    """Joint fit (see the module docstring). ``subsample_above``: sample count above which the fit converges on an
    evenly strided subsample of ~``subsample`` rows first and then polishes on all data (defaults
    ``SUBSAMPLE_ABOVE``, ``SUBSAMPLE``; the result is the all-data optimum either way, to a small fraction of its
    standard deviation)."""

    d = G.conditioned(mag, weights)
    mag, weights, t0 = d.mag, d.weights, d.t0
    if accel is None:
        raise InputError("full-accel needs accelerometer samples (specific force) beside the magnetometer")
    accel = np.asarray(accel, dtype=np.float64)
    if accel.shape != mag.shape:
        raise InputError(f"accel must have the shape of mag {mag.shape}, got {accel.shape}")
    n = mag.shape[0]
    warnings: list[str] = []
    ghat, ok = gravity_directions(accel)
    n_static = int(ok.sum())
    if n_static < 10:
        raise InputError(f"full-accel needs quasi-static accelerometer samples; only {n_static} rows have one")
    sig_g = sigma_accel_dir if sigma_accel_dir is not None else accel_direction_noise(accel, ok)
    c, s, x = d.c, d.s, d.x
    subsample_above = SUBSAMPLE_ABOVE if subsample_above is None else subsample_above
    stride = max(1, n // (SUBSAMPLE if subsample is None else subsample)) if n > subsample_above else 1
    if stride > 1 and int(ok[::stride].sum()) < 10:
        stride = 1

    def fresh_or_warm(prob):
        def evaluate(p, st):
            if st is None:
                st = prob.initial_state(p)
            else:
                st = (st[0].copy(), st[1].copy())
            H, g, cost = prob.evaluate(p, st)
            return H, g, cost, st
        return evaluate

    mode = "all"
    if stride == 1:
        p, sig_m, start = _start(mag, weights, c, s, ghat, ok)
        prob = _Problem(x, ghat, ok, sig_m, sig_g, weights)
        p, H, gvec, cost, it, lam, converged = _levenberg_marquardt(
            fresh_or_warm(prob), p, _dof(weights, ok), max_iter=max_iter, progress=progress)
    else:
        # converge on rows evenly spaced in time, then polish on all rows: passes with fresh attitudes per chunk
        # (nothing per sample is stored), Gauss-Newton from a point already within a few standard deviations
        mode = "subsample+polish"
        ss = slice(None, None, stride)
        w_s = None if weights is None else weights[ss]
        p, sig_m, start = _start(mag[ss], w_s, c, s, ghat[ss], ok[ss])
        xT = np.ascontiguousarray(x.T)
        sig_m = max(_start_noise(start, xT, c, s, weights) / s, 1e-9)
        sub = _Problem(x[ss], ghat[ss], ok[ss], sig_m, sig_g, w_s)
        p, _, _, _, it_s, _, _ = _levenberg_marquardt(fresh_or_warm(sub), p, _dof(w_s, ok[ss]),
                                                           max_iter=max_iter)
        if progress is not None:
            progress(0.5)
        prob = _Problem(x, ghat, ok, sig_m, sig_g, weights, xT=xT)

        p, H, gvec, cost, it_p, lam, converged, read = _polish(prob, p, _dof(weights, ok), max_iter=max_iter)
        it = it_s + it_p

    # --- results in data units
    dof = _dof(weights, ok)
    chi2 = cost / dof
    Hinv, hcond = solvers.safe_inverse(H)

    def to_output(q):
        Wn = np.linalg.inv(q[3:12].reshape(3, 3))
        if field_strength is not None:
            return c + s * q[:3], field_strength * Wn / s
        det = np.linalg.det(Wn)
        return c + s * q[:3], Wn / np.cbrt(abs(det))  # keeps det's sign: a mirrored W is flipped below

    o, W = to_output(p)
    Wn = np.linalg.inv(p[3:12].reshape(3, 3))
    det_n = float(np.linalg.det(Wn))
    F = float(field_strength) if field_strength is not None else float(s / np.cbrt(abs(det_n)))
    dip = float(np.degrees(p[12]))
    info: dict = {}
    if np.linalg.det(W) < 0:
        # |W(m-o)| and b.g = F sin(dip) are invariant under (W, dip) -> (-W, -dip)
        W, dip = -W, -dip
        info["sign_flipped"] = True
        warnings.append("the magnetometer appears mirrored against the accelerometer (det W < 0): returned -W and "
                        "the negated dip; check the axis mapping")
    cov = G.output_covariance(to_output, p, chi2 * Hinv, flipped=info.get("sign_flipped", False))
    rot_deg = polar_rotation_deg(W)
    info.update({"jacobian_condition": float(np.sqrt(hcond)), "iterations": it, "lambda": lam,
                 "final_cost": cost, "chi2_per_dof": chi2, "noise_std": float(sig_m * s),
                 "accel_direction_noise_rad": sig_g, "n_static": n_static, "start_model": start.model,
                 "rotation_deg": rot_deg, "dip_std_deg": float(np.degrees(np.sqrt(chi2 * Hinv[12, 12]))),
                 "mode": mode, "subsample_stride": stride, "time_s": time.perf_counter() - t0})
    if mode != "all":
        info["polish_check"] = read   # the chunks the polish's check pass read (of all) and the error it leaves
    G.diagnose(W, info, warnings, converged=converged, iterations=it, symmetric_expected=False,
               jacobian_limit=MAX_JACOBIAN_CONDITION_JOINT, solver="joint fit")
    if progress is not None:
        progress(1.0)
    return FitResult(model=NAME, offset=o, matrix=W, field_strength=F, n_params=N_PARAMS, n_samples=n,
                     frame=Frame.ACCELEROMETER, covariance=cov, converged=converged, iterations=it, dip_deg=dip,
                     warnings=warnings, info=info)


