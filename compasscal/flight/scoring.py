"""Coverage weights, the robust fit and the held-back scores of the in-flight fit (``fit``): the per-sample passes
over a flight, each written to touch every sample as few times as it can (issue 23: a 1-hour 100 Hz log).

Coverage: 80 cells of the expected-field direction on the sphere (a Fibonacci lattice, as MAGFit), each cell
weighing the same. The robust fit: iteratively reweighted least squares with a Huber weight on each sample's 3-D
residual norm. The held-back score: 5 contiguous time blocks, each predicted by the fit on the others."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.arrays import median
from .linear import Stacked, block_edges, restriction, solve_moments, theta_matrix

N_CELLS = 80                   # coverage cells on the sphere (the Fibonacci lattice MAGFit uses too)
N_BLOCKS = 5                   # held-back time blocks
HUBER_K = 2.0                  # Huber threshold in robust standard deviations of the 3-D residual norm
IRLS_ITERATIONS = 6


def time_blocks(n: int) -> np.ndarray:
    """The held-back block (0 .. N_BLOCKS - 1) of each of n samples in time order: N_BLOCKS contiguous blocks."""
    return np.minimum((np.arange(n) * N_BLOCKS) // n, N_BLOCKS - 1)


# ------------------------------------------------------------------------------------------ coverage weights
def _cells() -> np.ndarray:
    k = np.arange(N_CELLS) + 0.5
    phi = np.arccos(1 - 2 * k / N_CELLS)
    theta = np.pi * (1 + np.sqrt(5)) * k
    return np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])


_CELLS = _cells()
_CELLS_T = np.ascontiguousarray(_CELLS.T)
_CELL_CHUNK = 4096


def coverage_cells(directions: np.ndarray) -> np.ndarray:
    """Index of the nearest of the 80 cells for each (unnormalised) direction: on the unit sphere the nearest cell
    has the largest dot product, found by one small product per chunk (the n x 80 comparison stays in cache; the
    k-d tree this replaces cost 0.2 s per call on a 1-hour flight, issue 23, and finds the same cells but where two
    are equidistant to rounding, a set of measure zero)."""
    unit = directions / np.sqrt(np.einsum("ij,ij->i", directions, directions))[:, None]
    out = np.empty(unit.shape[0], dtype=np.intp)
    for lo in range(0, unit.shape[0], _CELL_CHUNK):
        np.argmax(unit[lo:lo + _CELL_CHUNK] @ _CELLS_T, axis=1, out=out[lo:lo + _CELL_CHUNK])
    return out


def coverage_weights(directions: np.ndarray) -> tuple[np.ndarray, float]:
    """Weights with mean 1 that give every occupied cell the same total, and the share of cells occupied."""
    cell = coverage_cells(directions)
    counts = np.bincount(cell, minlength=N_CELLS)
    occupied = np.count_nonzero(counts)
    return (cell.size / occupied) / counts[cell], occupied / N_CELLS


# ------------------------------------------------------------------------------------------ robust fit
@dataclass
class Problem:
    """Features, targets and weights of one compass, split in held-back time blocks."""

    phi: np.ndarray               # (n, m)
    b: np.ndarray                 # (n, 3) expected body field
    w_cov: np.ndarray             # coverage weights, mean 1
    blocks: np.ndarray
    _stacked: Stacked | None = field(default=None, repr=False)
    _fold_order: np.ndarray | None = field(default=None, repr=False)
    _fold_edges: np.ndarray | None = field(default=None, repr=False)
    _fold_stacked: Stacked | None = field(default=None, repr=False)

    @property
    def m(self) -> int:
        return self.phi.shape[1]

    @property
    def stacked(self) -> Stacked:
        """phi and b stacked (``linear.Stacked``), made on first use."""
        if self._stacked is None:
            self._stacked = Stacked(self.phi, self.b)
        return self._stacked

    def residual_norms(self, Theta: np.ndarray) -> np.ndarray:
        return self.stacked.residual_norms([Theta])[0]

    def fold_moments(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each held-back fold's training moments (G (N_BLOCKS, m, m), H (N_BLOCKS, m, 3)) with per-sample
        factors ``h`` (the robust weights over the coverage weights) times the coverage weights of that fold's
        training blocks alone (``coverage_weights`` of the samples it is fitted on, as a fit of those samples
        would weigh them), not of the whole flight: a cell's weight must not depend on the held-back block's
        samples. One product per (block, cell) run of the samples sorted by both; a fold's moments are the
        sums of its blocks' runs, each scaled by 1 / (its cell's count in the fold's training blocks) (the
        common factor of coverage_weights does not move a fit)."""
        if self._fold_order is None:
            cell = coverage_cells(self.b)
            group = self.blocks * N_CELLS + cell
            self._fold_order = np.argsort(group, kind="stable")
            self._fold_edges = np.searchsorted(group[self._fold_order], np.arange(N_BLOCKS * N_CELLS + 1))
            self._fold_stacked = Stacked(self.phi[self._fold_order], self.b[self._fold_order])
        assert self._fold_stacked is not None and self._fold_edges is not None
        G, H, _, _ = self._fold_stacked.moments(h[self._fold_order], self._fold_edges)
        m = self.m
        G, H = G.reshape(N_BLOCKS, N_CELLS, m, m), H.reshape(N_BLOCKS, N_CELLS, m, 3)
        counts = np.diff(self._fold_edges).reshape(N_BLOCKS, N_CELLS)
        train = counts.sum(0)[None, :] - counts                      # (fold, cell) samples in its training blocks
        scale = np.where(train > 0, 1.0 / np.maximum(train, 1), 0.0)[:, None, :] * (
            1.0 - np.eye(N_BLOCKS))[:, :, None]                      # (fold, block, cell)
        return np.einsum("kbc,bcij->kij", scale, G), np.einsum("kbc,bcij->kij", scale, H)


def _huber_delta(r: np.ndarray) -> float:
    """HUBER_K robust standard deviations of a 3-D residual, from its norms (isotropic Gaussian: the median of
    |r| is 1.538 sigma and |r| is about sqrt(3) sigma)."""
    return float(HUBER_K * np.sqrt(3.0) * median(r) / 1.538) + 1e-300


def robust_fit(prob: Problem, structure: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IRLS with a Huber weight on each sample's 3-D residual norm; (theta, Theta, final weights)."""
    T, t0 = restriction(structure, prob.m)
    w = prob.w_cov
    whole = np.array([0, prob.phi.shape[0]])
    theta = None
    for _ in range(IRLS_ITERATIONS + 1):
        G, H, _, _ = prob.stacked.moments(w, whole)
        new = solve_moments(G[0], H[0], T, t0)
        if theta is not None and np.allclose(new, theta, rtol=1e-9, atol=1e-12):
            theta = new
            break
        theta = new
        r = prob.residual_norms(theta_matrix(theta, T, t0, prob.m))
        w = prob.w_cov * np.minimum(1.0, _huber_delta(r) / np.maximum(r, 1e-300))
    assert theta is not None  # at least one pass ran
    return theta, theta_matrix(theta, T, t0, prob.m), w


def huber_rms(r: np.ndarray, w: np.ndarray, delta: float) -> float:
    """sqrt(sum w rho(r) / sum w) with Huber's rho: r^2 below delta, 2 delta r - delta^2 above -- the RMS of a
    residual whose disturbed samples count linearly, not quadratically."""
    rho = np.where(r <= delta, r * r, 2 * delta * r - delta * delta)
    return float(np.sqrt(np.sum(w * rho) / np.sum(w)))


def heldout_scores(prob: Problem, models: list[tuple[str, int]], w: np.ndarray, delta: float) -> list[dict[str, Any]]:
    """Held-back and in-sample residuals (coverage-weighted; Huber ``delta`` and plain RMS) of each model
    (structure, number of leading features of ``prob.phi`` it uses). Each time block is predicted by the fit on
    the others, weighted as a fit of those others alone would weigh them: the robust factors of the full fit
    (``w`` / ``prob.w_cov``) times the training blocks' own coverage weights (``Problem.fold_moments``).
    "heldout_pooled": the plain held-back RMS of fits weighted by ``w`` itself (the whole flight's coverage
    weights), as the yaw nuisance's held-back fits are (``reference.fit_with_yaw``), for comparing with those.
    One pass of moments serves every model (a model of fewer features uses the leading blocks of G and H) and
    one product per chunk their residuals."""
    edges = block_edges(prob.blocks, N_BLOCKS)
    G, H, _, _ = prob.stacked.moments(w, edges)
    Gs, Hs = G.sum(0), H.sum(0)
    Gf, Hf = prob.fold_moments(w / prob.w_cov)
    restrictions = [restriction(structure, m) for structure, m in models]
    r = np.empty((2, len(models), prob.phi.shape[0]))
    for k in range(N_BLOCKS):
        for i, (Gt, Ht) in enumerate([(Gf[k], Hf[k]), (Gs - G[k], Hs - H[k])]):
            Thetas = [theta_matrix(solve_moments(Gt[:m, :m], Ht[:m], T, t0), T, t0, m)
                      for (_, m), (T, t0) in zip(models, restrictions)]
            r[i, :, edges[k]:edges[k + 1]] = prob.stacked.residual_norms(Thetas, int(edges[k]), int(edges[k + 1]))
    r, r_pooled = r
    thetas = [solve_moments(Gs[:m, :m], Hs[:m], T, t0) for (_, m), (T, t0) in zip(models, restrictions)]
    Thetas = [theta_matrix(th, T, t0, m) for th, (_, m), (T, t0) in zip(thetas, models, restrictions)]
    r_in = prob.stacked.residual_norms(Thetas)
    wc = prob.w_cov
    return [{"heldout": huber_rms(r[i], wc, delta),
             "heldout_plain": float(np.sqrt(np.sum(wc * r[i] * r[i]) / wc.sum())),
             "heldout_pooled": float(np.sqrt(np.sum(wc * r_pooled[i] ** 2) / wc.sum())),
             "insample": huber_rms(r_in[i], wc, delta), "theta": thetas[i], "Theta": Thetas[i]}
            for i in range(len(models))]


def running_median_above(x: np.ndarray, size: int, threshold: float) -> np.ndarray:
    """Whether the running median of ``x`` over an odd ``size`` of samples (centred; the ends repeat the first and
    the last sample, as ``scipy.ndimage.median_filter(x, size, mode="nearest")`` pads them) exceeds ``threshold``:
    the median of 2h + 1 values is above it exactly when at least h + 1 of them are, so a running count of the
    samples above it decides, without sorting any window (and without scipy.ndimage, ~0.06 s of every flight's
    start-up: issue 23)."""
    if size % 2 != 1 or size < 1:
        raise ValueError(f"the running median needs an odd window, not {size}")
    h = size // 2
    above = np.asarray(x) > threshold
    if above.size == 0:
        return above
    padded = np.concatenate([np.repeat(above[:1], h), above, np.repeat(above[-1:], h)]).astype(np.int64)
    count = np.concatenate([[0], np.cumsum(padded)])
    return count[size:] - count[:-size] >= h + 1


def weighted_rms(res: np.ndarray, w: np.ndarray) -> float:
    return float(np.sqrt(np.sum(w * np.sum(res ** 2, axis=1)) / np.sum(w)))


__all__ = ["N_CELLS", "N_BLOCKS", "HUBER_K", "IRLS_ITERATIONS", "Problem", "time_blocks", "coverage_cells",
           "coverage_weights", "robust_fit", "huber_rms", "heldout_scores", "running_median_above",
           "weighted_rms"]
