"""ArduPilot MAGFit's fits, re-implemented to compare compasscal with on the same samples.

Source: github ArduPilot/WebTools ``MAGFit/magfit.js`` at commit 04aa88d3941e3091acb125213a2a02f03ca95efe
(functions ``calculate_bins``, ``get_weights``, ``fit``, ``apply_params``, ``evaluate_fit``). What it does:

* weights: the expected body-frame field direction is put in the nearest of 80 Fibonacci-lattice cells; a sample's
  weight is (samples / occupied cells) / (samples in its cell) -- the same cells as ``compasscal.flight.fit``;
* three weighted *linear* least-squares fits of ``expected`` from the raw field (no robust loss, no lag, attitude
  interpolated by slerp to the compass times), each without and with a motor term ``MOT * value`` (battery current):
  offsets: ``raw + OFS (+ MOT s)``; offsets and scale: ``SCALE raw + c (+ MOT s)``, OFS = c / SCALE; offsets and
  iron: ``M raw + c (+ MOT s)`` with M symmetric (DIA, ODI), OFS = M^-1 c, SCALE = mean(DIA), DIA and ODI divided
  by SCALE;
* a fit is invalid when an offset is outside +-1500 mGauss, a diagonal or the scale outside 0.8-1.2 or an
  off-diagonal outside +-0.2 (``offsets_range``, ``diagonals_range``, ``off_diagonals_range``, ``scale_range``);
* its error measure: sqrt(sum w |corrected - expected|^2 / n).

Here every fit is made on all time blocks but one and scored on the one held back, exactly as compasscal's models
are, against the same expected field; the best valid MAGFit fit (chosen on the held-back residual, which favours
MAGFit) is what compasscal is compared with. Differences on purpose, for a like-for-like comparison: the expected
field is compasscal's per-sample geomagnetic model (MAGFit: one field at the EKF origin), and the current is
interpolated to each compass's own times (MAGFit interpolates it to compass 0's times for every compass).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..units import convert_field
from .fit import N_BLOCKS, FlightSamples, _blocks, coverage_weights, huber_rms
from .linear import features, moments, restriction, solve_moments, theta_matrix, unpack

OFFSETS_RANGE_MGAUSS = 1500.0
DIAGONALS_RANGE = (0.8, 1.2)
OFF_DIAGONALS_RANGE = (-0.2, 0.2)
SCALE_RANGE = (0.8, 1.2)
FITS = (("offsets", False), ("offsets", True), ("scale", False), ("scale", True), ("iron", False), ("iron", True))


@dataclass(frozen=True)
class MagfitScore:
    fit: str
    with_motor: bool
    valid: bool
    heldout_rms: float          # MAGFit's measure on held-back blocks (plain weighted RMS), samples' units
    heldout_huber: float        # the same residuals under compasscal's Huber measure (same delta)
    insample_rms: float


def _valid(theta: np.ndarray, structure: str, with_motor: bool, units: str) -> bool:
    W, o, _ = unpack(theta, structure, with_motor)
    ofs_mg = convert_field(-o, units, "mgauss")     # ArduPilot adds its offsets: OFS = -o
    if np.any(np.abs(ofs_mg) >= OFFSETS_RANGE_MGAUSS):
        return False
    scale = float(np.mean(np.diag(W)))
    if not SCALE_RANGE[0] < scale < SCALE_RANGE[1]:
        return False
    if structure == "iron":
        M = W / scale
        diag = np.diag(M)
        off = M[[0, 0, 1], [1, 2, 2]]
        if np.any((diag <= DIAGONALS_RANGE[0]) | (diag >= DIAGONALS_RANGE[1])):
            return False
        if np.any((off <= OFF_DIAGONALS_RANGE[0]) | (off >= OFF_DIAGONALS_RANGE[1])):
            return False
    return True


def magfit_scores(samples: FlightSamples, delta: float, lag_s: float = 0.0) -> list[MagfitScore]:
    """Every MAGFit fit, fitted on all but one time block and scored on the one held back (no lag: MAGFit has
    none; ``lag_s`` only to test the effect)."""
    b = samples.expected_body(lag_s)
    w, _ = coverage_weights(b)
    blocks = _blocks(b.shape[0])
    edges = np.searchsorted(blocks, np.arange(N_BLOCKS + 1))
    out = []
    for structure, motor in FITS:
        if motor and samples.signal is None:
            continue
        phi = features(samples.raw, samples.signal if motor else None)
        m = phi.shape[1]
        T, t0 = restriction(structure, m)
        G, H, _, _ = moments(phi, b, w, blocks, N_BLOCKS)
        r = np.empty(b.shape[0])
        valid = True
        for k in range(N_BLOCKS):
            theta = solve_moments(G.sum(0) - G[k], H.sum(0) - H[k], T, t0)
            valid &= _valid(theta, structure, motor, samples.units)
            sl = slice(edges[k], edges[k + 1])
            r[sl] = np.linalg.norm(phi[sl] @ theta_matrix(theta, T, t0, m) - b[sl], axis=1)
        theta = solve_moments(G.sum(0), H.sum(0), T, t0)
        valid &= _valid(theta, structure, motor, samples.units)
        r_in = np.linalg.norm(phi @ theta_matrix(theta, T, t0, m) - b, axis=1)
        out.append(MagfitScore(structure, motor, bool(valid), float(np.sqrt(np.sum(w * r * r) / w.sum())),
                               huber_rms(r, w, delta), float(np.sqrt(np.sum(w * r_in ** 2) / w.sum()))))
    return out


def best_valid(scores: list[MagfitScore]) -> MagfitScore | None:
    valid = [s for s in scores if s.valid]
    return min(valid, key=lambda s: s.heldout_rms) if valid else None
