"""ArduPilot MAGFit's fits, re-implemented as a benchmark baseline for in-flight calibration (``bench_flight.py``).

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

MAGFit's own ranges are narrower than what a vehicle accepts. The benchmark judges every method by one rule, the
firmware's (``firmware_valid``: the limits compasscal's own export checks, ``compasscal.export.form``
ARDUPILOT_LIMITS / PX4_LIMITS, on the parameters as MAGFit writes them); MAGFit's own verdict (``valid``) is kept
beside it.

``magfit_fits`` fits every one of them on the samples it is given against the expected field it is given (the
benchmark gives the same training blocks and the same expected field -- lag 0, or the one measured lag -- to every
method, and scores all of them the same way). Differences on purpose, for a like-for-like comparison: the expected
field is compasscal's per-sample geomagnetic model (MAGFit: one field at the EKF origin), and the current is
interpolated to each compass's own times (MAGFit interpolates it to compass 0's times for every compass).

``magfit_choice`` picks one of them by compasscal's own inner criterion (the plain coverage-weighted residual on
``flight.scoring.time_blocks`` held back in turn, as ``compasscal.flight.fit`` scores its models), so that a
benchmark fold can choose MAGFit's fit on its training blocks alone, as it chooses compasscal's. MAGFit itself
leaves the choice to its user (it plots every valid fit and preselects the first valid one without motor term).
Fit set checked against magfit.js @04aa88d (``load``: "No motor comp" and "Battery 1 current" only, no throttle;
``fit``: offsets, offsets and scale, offsets and iron for each).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from compasscal.flight.scoring import N_BLOCKS, coverage_weights, time_blocks
from compasscal.flight.linear import features, moments, restriction, solve_moments, theta_matrix, unpack
from compasscal.core.firmware import px4_lacks
from compasscal.export.px4_compose import px4_diagonal_form, px4_odiag_loss
from compasscal.export.rotation import calibration_dip_deg
from compasscal.flight.inputs import flight_provenance
from compasscal.flight.workflow import to_calibration
from compasscal.core.limits import DEFAULT_DIP_DEG, MAX_HEADING_ERROR_DEG
from compasscal.core.units import convert_field
from compasscal.export.form import AutopilotLimits, autopilot_refusal
from compasscal.io.dataflash_correction import SCALE_RANGE as FIRMWARE_SCALE_RANGE

OFFSETS_RANGE_MGAUSS = 1500.0
DIAGONALS_RANGE = (0.8, 1.2)
OFF_DIAGONALS_RANGE = (-0.2, 0.2)
SCALE_RANGE = (0.8, 1.2)
FITS = (("offsets", False), ("offsets", True), ("scale", False), ("scale", True), ("iron", False), ("iron", True))


@dataclass(frozen=True)
class MagfitFit:
    """One MAGFit fit: ``corrected = phi(raw, s) Theta``; ``valid`` by MAGFit's parameter ranges, ``fw_valid`` by the
    firmware's limits (``firmware_valid``; None when no limits were given)."""

    fit: str
    with_motor: bool
    valid: bool
    theta: np.ndarray
    T: np.ndarray
    t0: np.ndarray
    m: int
    fw_valid: bool | None = None
    #: what the firmware applies to the corrected field, where it cannot take the fit exactly (``odiag_loss``)
    error: np.ndarray | None = None

    @property
    def name(self) -> str:
        return self.fit + (" + MOT" if self.with_motor else "")

    def apply(self, raw: np.ndarray, signal: np.ndarray | None) -> np.ndarray:
        phi = features(raw, signal if self.with_motor else None)
        out = phi @ theta_matrix(self.theta, self.T, self.t0, self.m)
        return out if self.error is None else out @ self.error.T


def is_valid(theta: np.ndarray, structure: str, with_motor: bool, units: str) -> bool:
    """MAGFit's validity ranges on the fitted parameters (ArduPilot adds its offsets: OFS = -o)."""
    W, o, _ = unpack(theta, structure, with_motor)
    if np.any(np.abs(convert_field(-o, units, "mgauss")) >= OFFSETS_RANGE_MGAUSS):
        return False
    scale = float(np.mean(np.diag(W)))
    if not SCALE_RANGE[0] < scale < SCALE_RANGE[1]:
        return False
    if structure == "iron":
        M = W / scale
        diag, off = np.diag(M), M[[0, 0, 1], [1, 2, 2]]
        if np.any((diag <= DIAGONALS_RANGE[0]) | (diag >= DIAGONALS_RANGE[1])):
            return False
        if np.any((off <= OFF_DIAGONALS_RANGE[0]) | (off >= OFF_DIAGONALS_RANGE[1])):
            return False
    return True


def firmware_valid(theta: np.ndarray, structure: str, with_motor: bool, units: str, limits: AutopilotLimits,
                   field_strength: float) -> bool:
    """Whether the vehicle takes this fit as MAGFit writes it, by the rule compasscal's export applies to its own
    calibrations (``export.form.autopilot_refusal``: diagonal, off-diagonal, the raw field's radius PX4's calibrator
    accepts, an offset the autopilot refuses); ``field_strength``: |corrected| the fit was made to, in ``units``.
    ArduPilot: MAGFit writes COMPASS_SCALE = the mean diagonal (scale and iron fits) and DIA / ODI = W / SCALE; the
    firmware applies COMPASS_SCALE only inside 0.85-1.4 (``io.dataflash_correction.SCALE_RANGE``,
    have_scale_factor), so outside it the vehicle applies another calibration: not valid. PX4 takes W itself."""
    W, o, _ = unpack(theta, structure, with_motor)
    M = W
    if limits.label == "ArduPilot" and structure != "offsets":
        scale = float(np.mean(np.diag(W)))
        if not FIRMWARE_SCALE_RANGE[0] <= scale <= FIRMWARE_SCALE_RANGE[1]:
            return False
        M = W / scale
    strength = float(convert_field(field_strength, units, limits.unit))
    return autopilot_refusal(M, convert_field(-o, units, limits.unit), strength, limits) is None


#: ``odiag_loss(W)``: (E, heading cost deg) where the log's firmware applies ``E`` times the fit's corrected field
#: (a PX4 residual whose firmware has no CAL_MAGn_*ODIAG, ``compasscal.export.px4_compose.px4_odiag_loss``), None
#: where it takes the fit as it is
OdiagLoss = Callable[[np.ndarray], "tuple[np.ndarray, float] | None"]


def magfit_fits(raw: np.ndarray, expected: np.ndarray, signal: np.ndarray | None, units: str,
                limits: AutopilotLimits | None = None, odiag_loss: OdiagLoss | None = None,
                max_heading_error_deg: float = MAX_HEADING_ERROR_DEG) -> list[MagfitFit]:
    """Every MAGFit fit of ``expected`` (n, 3) from ``raw`` (n, 3) (and the motor signal, when given), with
    MAGFit's coverage weights of these samples; ``limits``: also judged by the firmware's (``fw_valid``).
    ``odiag_loss``: the fit applied as that firmware applies it (``MagfitFit.error``), not valid where what it drops
    costs more than ``max_heading_error_deg`` (the drop alone: MAGFit states no predicted error, where compasscal's
    export adds its own in quadrature, a stricter rule for compasscal)."""
    w, _ = coverage_weights(expected)
    one = np.zeros(raw.shape[0], dtype=np.int64)
    strength = float(np.mean(np.linalg.norm(expected, axis=1)))   # the field every fit is made to
    out = []
    for structure, motor in FITS:
        if motor and signal is None:
            continue
        phi = features(raw, signal if motor else None)
        m = phi.shape[1]
        T, t0 = restriction(structure, m)
        G, H, _, _ = moments(phi, expected, w, one, 1)
        theta = solve_moments(G[0], H[0], T, t0)
        fw = None if limits is None else firmware_valid(theta, structure, motor, units, limits, strength)
        lost = None if odiag_loss is None else odiag_loss(unpack(theta, structure, motor)[0])
        if lost is not None and fw is not None:
            fw = fw and lost[1] <= max_heading_error_deg
        out.append(MagfitFit(structure, motor, is_valid(theta, structure, motor, units), theta, T, t0, m, fw,
                             None if lost is None else lost[0]))
    return out


def px4_untakeable(onboard: dict | None) -> frozenset[str]:
    """MAGFit's fits whose parameters a PX4 firmware lacks, as the parameters its log records (``onboard``: the
    compass stream's) show (``core.firmware.px4_lacks``): the motor term where it has no CAL_MAGn_*COMP (PX4 before
    1.11) or its parameters do not tell where it adds it (``export.px4_compose.px4_diagonal_form`` "unsure"). The
    rule ``compasscal.export.px4_compose`` holds compasscal's residual-mode models to, the same for MAGFit's; the
    off-diagonals a firmware without ODIAG cannot take are judged per fit by their heading cost (``magfit_fits``'
    ``odiag_loss``)."""
    onboard = onboard or {}
    params, slot = onboard.get("parameters") or {}, onboard.get("index")
    if onboard.get("autopilot") != "px4" or not (px4_lacks(params, slot, "COMP")
                                                 or px4_diagonal_form(params, slot) == "unsure"):
        return frozenset()
    return frozenset(f"{fit} + MOT" for fit in ("offsets", "scale", "iron"))


def applied(out: np.ndarray, w: np.ndarray, odiag_loss) -> np.ndarray:
    """A fit's corrected field ``out`` (of the fit's matrix ``w``) as the firmware applies it: ``E`` times it where the
    log's firmware cannot take the fit exactly (``odiag_loss``, ``OdiagLoss``), else as fitted."""
    lost = None if odiag_loss is None else odiag_loss(w)
    return out if lost is None else out @ lost[0].T


def residual_loss(samples, log, instance: int, whole):
    """``bench_flight.heldout``'s ``odiag_loss`` for a residual-mode compass of a PX4 log: W -> what its firmware
    applies (``export.px4_compose.px4_odiag_loss`` at the dip export costs it at: the whole flight's (``whole``)
    calibration's, else the model field's mean), None where the firmware takes every fit as it is; None for other
    compasses."""
    if not samples.residual_mode:
        return None
    prov = flight_provenance(log, instance)
    dip = calibration_dip_deg(to_calibration(whole, samples, log, instance)) if whole is not None else None
    dip = DEFAULT_DIP_DEG if dip is None else dip     # as export: ``px4_compose.px4_composed``
    if px4_odiag_loss(np.eye(3), prov, dip) is None:
        return None
    return lambda w: px4_odiag_loss(w, prov, dip)


def magfit_choice(raw: np.ndarray, expected: np.ndarray, signal: np.ndarray | None, units: str,
                  limits: AutopilotLimits | None = None, untakeable: frozenset[str] = frozenset(),
                  odiag_loss: OdiagLoss | None = None) -> tuple[MagfitFit | None, dict[str, float]]:
    """MAGFit's fit of these samples chosen as compasscal's ``fit_flight`` chooses its model, on these samples
    alone: each of N_BLOCKS contiguous time blocks predicted by MAGFit's fits of the others, every fit scored by the
    plain RMS of its held-back residual weighted by the coverage weights of all these samples; the fit with the
    lowest score among those valid (MAGFit's ranges; with ``limits``, the firmware's, and not one of
    ``untakeable``, fits whose parameters the log's firmware lacks, nor one that firmware cannot take as fitted at a
    cost above what the export allows, ``odiag_loss``) when fitted on all of them. The fits are ranked as fitted, as
    compasscal's ``fit_flight`` ranks its models (it knows no firmware), and returned as that firmware applies them
    (``odiag_loss``), as compasscal's per-fold fit is scored.
    (chosen fit or None when none is valid, {fit name: score}). No simpler-within rule: MAGFit's own pick is the
    lowest residual."""
    n = raw.shape[0]
    block = time_blocks(n)
    r: dict[str, np.ndarray] = {}
    for k in range(N_BLOCKS):
        test, train = block == k, block != k
        s_test = None if signal is None else signal[test]
        for mf in magfit_fits(raw[train], expected[train], None if signal is None else signal[train], units):
            r.setdefault(mf.name, np.full(n, np.nan))[test] = np.linalg.norm(
                mf.apply(raw[test], s_test) - expected[test], axis=1)
    w, _ = coverage_weights(expected)
    scores = {name: float(np.sqrt(np.sum(w * x * x) / np.sum(w))) for name, x in r.items()}
    valid = [mf for mf in magfit_fits(raw, expected, signal, units, limits, odiag_loss)
             if (mf.valid if limits is None else mf.fw_valid) and np.isfinite(scores[mf.name])
             and mf.name not in untakeable]
    return (min(valid, key=lambda mf: scores[mf.name]) if valid else None), scores
