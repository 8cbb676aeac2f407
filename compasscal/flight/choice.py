"""The flight fit's model choice: every candidate model's held-back score (``score_models``), the simplest within
SIMPLER_WITHIN of the best (``choose``), among the models the log's firmware takes (``firmware_choice``), with a
rotation the firmware takes only as its nearest orientation entry scored as that entry (``snapped_candidates``),
less each group it adds that the noise cannot tell from zero (``pruned``: its Wald chi^2, ``added_terms``)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from ..core.errors import FitRefused
from ..core.units import convert_field
from ..geometry.quaternions import QuaternionRotations
from ..geometry.rotations import polar_decomposition
from .linear import STRUCTURES, features, unpack
from .orientation import EnumSnap
from .samples import FlightSamples
from .scoring import Problem, _huber_delta, heldout_scores, robust_fit

#: a more complex model must lower the held-back residual by more than this share (1 %). Checked on the tuning logs
#: (2026-12-24, benchmarks/bench_flight.py's scoring, 0 / 0.5 / 1 / 2 / 3 / 5 %): the headline held-back sum over the
#: four tuning compasses 55.65 / 55.38 / 55.38 / 55.38 / 55.76 / 56.47 mGauss (0 %: px4_esc_status 18.64 against
#: 18.37; 3 %: arduplane_sitl_vtol compass 1 17.77 against 17.39; 5 %: its compass 0 17.76 against 17.05): 0.5-2 %
#: flat, 1 % within it; the choice per fold sums 58.17 / 59.56 / 59.56 / 59.19 / 58.02 / 58.11 (noisier). Swept
#: with the uses of the same share: the yaw wander's (``fit.wander_kept``) and ``workflow.rotation_left``'s margin
SIMPLER_WITHIN = 0.01

#: a parameter group the held-back choice took (the interference term; the structure's step over the next simpler
#: one) is kept only where its Wald chi^2 against zero, on the fit's own covariance, has a p-value below this
#: (``pruned``): the false-alarm rate of a group that is not there, where the covariance is honest (measured on
#: simulation, and the tuning logs' choices do not move: see ``pruned``)
ADDED_TERMS_P = 0.05
#: the structure each structure's added group is tested against (``added_terms``)
SIMPLER = {"scale": "offsets", "iron": "scale", "rotation": "iron"}


@dataclass
class ModelScore:
    structure: str
    with_signal: bool
    heldout_rms: float            # Huber RMS on held-back blocks, in the samples' units
    insample_rms: float
    determined: bool
    reason: str = ""
    heldout_plain: float = np.nan   # plain (non-robust) coverage-weighted RMS, MAGFit's measure
    firmware: str = ""              # why the log's firmware cannot take this model (not a candidate), or ""
    heldout_pooled: float = np.nan  # plain held-back RMS, trained with the whole flight's coverage weights
    #: the rotation model snapped to this orientation entry (``snapped_candidates``: its symmetric part fitted in
    #: the entry's axes, structure "iron"), or ""; ``snap_drop_deg``: the heading the snap drops (RMS, deg)
    enum: str = ""
    snap_drop_deg: float = np.nan

    @property
    def name(self) -> str:
        return (f"rotation as {self.enum}" if self.enum else self.structure) + (
            " + interference" if self.with_signal else "")


def score_models(phi_full: np.ndarray, b: np.ndarray, w_cov: np.ndarray, blocks: np.ndarray, structure: str,
                 sig_options: list[bool], iron_ok: bool, shared: tuple[np.ndarray, float] | None = None):
    """Every candidate model's held-back residual, with the robust weights of the richest determined model shared
    by all (a simpler model would otherwise flag its own misfit as outliers; one set of weights also lets one pass
    of moments serve every model); ``shared``: those weights and the Huber delta, given (another frame of the same
    fit). Returns (scores, fits, weights, Huber delta)."""
    richest = "rotation" if iron_ok else "scale"
    full = Problem(phi_full, b, w_cov, blocks)
    if shared is None:
        _, Theta_r, wr_all = robust_fit(full, richest)
        delta = _huber_delta(full.residual_norms(Theta_r))
    else:
        wr_all, delta = shared
    candidates = list(itertools.product([m for m in STRUCTURES if structure in ("auto", m)], sig_options))
    determined = [(st, ws) for st, ws in candidates if iron_ok or st not in ("iron", "rotation")]
    # the features without the signal are the leading four: one scoring of the full problem serves both
    held = dict(zip(determined, heldout_scores(full, [(st, phi_full.shape[1] if ws else 4) for st, ws in determined],
                                               wr_all, delta) if determined else []))
    sub = full if phi_full.shape[1] == 4 else Problem(phi_full[:, :4], b, w_cov, blocks)
    scores: list[ModelScore] = []
    fits: dict[tuple[str, bool], tuple] = {}
    for st, ws in candidates:
        if (st, ws) not in held:
            scores.append(ModelScore(st, ws, np.nan, np.nan, False, "the flight's attitudes do not span enough "
                                     "field directions for the iron terms"))
            continue
        sc = held[(st, ws)]
        scores.append(ModelScore(st, ws, sc["heldout"], sc["insample"], True, heldout_plain=sc["heldout_plain"],
                                 heldout_pooled=sc["heldout_pooled"]))
        fits[(st, ws)] = (full if ws else sub, sc["theta"], sc["Theta"], wr_all)
    return scores, fits, wr_all, delta


def choose(scores: list[ModelScore]) -> ModelScore:
    """The simplest determined model within SIMPLER_WITHIN of the best held-back residual, on the plain
    coverage-weighted RMS (MAGFit's measure, which the benchmark scores every method by). Disturbed segments are
    left out before (``without_disturbed``); the Huber measure ranked models otherwise where their heavy-weighted
    samples (rare field directions) decide it: arduplane_sitl_vtol compass 0 (a tuning log), one of the
    benchmark's folds took scale at a Huber 17.3 vs 17.4 for offsets, plain 19.9 vs 19.2, and predicted its
    held-back block 3 mGauss worse. The gain it takes is not compared with the noise: ``fit.fit_flight`` then
    drops each group the noise cannot tell from zero (``pruned``); the held-back margin alone had kept
    dronekit_la_log171 compass 0's current term (27.4 -> 27.1 mGauss; p 0.16), and the export switched
    COMPASS_MOTCT on for it."""
    usable = [sc for sc in scores if sc.determined and not sc.firmware]
    if not usable:
        raise FitRefused("no requested model is determined by this flight: " + "; ".join(
            sorted({sc.reason for sc in scores})) + "; fly yaw turns and banked turns, or choose --model offsets")
    best = min(sc.heldout_plain for sc in usable)
    return next(sc for sc in usable if sc.heldout_plain <= best * (1 + SIMPLER_WITHIN))


def chi2_sf(x: float, dof: int) -> float:
    """P(chi^2_dof > x) for an integer number of degrees of freedom (the closed forms: a Poisson sum for even dof,
    erfc and a half-integer sum for odd), without scipy.stats's import on every fit."""
    if not np.isfinite(x):
        return 0.0 if x > 0 else 1.0
    x = max(float(x), 0.0)
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for i in range(1, dof // 2):
            term *= (x / 2) / i
            total += term
        return float(min(1.0, math.exp(-x / 2) * total))
    total, term = math.erfc(math.sqrt(x / 2)), math.sqrt(2 * x / math.pi) * math.exp(-x / 2)
    for i in range(1, (dof + 1) // 2):
        total += term
        term *= x / (2 * i + 1)
    return float(min(1.0, total))


def _contrasts(structure: str, n: int, with_signal: bool) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The groups of theta (``linear.restriction``'s layout, n entries) the model adds to simpler ones, each as
    (C, c0) with the group zero where C theta = c0: the interference coefficients q; a scale's a - 1; the iron's
    departure from a I (two diagonal differences, three off-diagonals: 5); the rotation's antisymmetric part (3)."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    rows: list[np.ndarray] = []

    def row(*pairs: tuple[int, float]) -> np.ndarray:
        r = np.zeros(n)
        for i, v in pairs:
            r[i] = v
        return r
    if structure == "scale":
        rows, c0 = [row((0, 1.0))], [1.0]
    elif structure == "iron":        # _SYM: xx, yy, zz, xy, xz, yz
        rows = [row((0, 1.0), (1, -1.0)), row((0, 1.0), (2, -1.0)), row((3, 1.0)), row((4, 1.0)), row((5, 1.0))]
        c0 = [0.0] * 5
    elif structure == "rotation":    # row-major: the antisymmetric part W_ij - W_ji
        rows = [row((1, 1.0), (3, -1.0)), row((2, 1.0), (6, -1.0)), row((5, 1.0), (7, -1.0))]
        c0 = [0.0] * 3
    if rows:
        out[structure] = (np.array(rows), np.array(c0))
    if with_signal:
        out["interference"] = (np.eye(n)[n - 3:], np.zeros(3))
    return out


def added_terms(theta: np.ndarray, cov: np.ndarray, structure: str, with_signal: bool,
                structural: bool = True) -> dict[str, tuple[float, int]]:
    """Each group the model adds (``_contrasts``; the structure's step only where ``structural``): its Wald chi^2
    against zero on the covariance ``cov`` of theta, and its degrees of freedom."""
    out = {}
    for name, (C, c0) in _contrasts(structure, theta.size, with_signal).items():
        if name != "interference" and not structural:
            continue
        d = C @ theta - c0
        V = C @ cov @ C.T
        out[name] = (float(d @ np.linalg.pinv(V) @ d), int(C.shape[0]))
    return out


def pruned(chosen: ModelScore, scores: list[ModelScore], terms: dict[str, tuple[float, int]],
           drop: tuple[bool, bool], units: str, notes: list[str]) -> ModelScore:
    """One step of dropping from the held-back choice ``chosen`` what the noise cannot tell from zero: of the groups
    its model adds (``terms``: ``added_terms`` of its fit) whose Wald p-value is ADDED_TERMS_P or more, the least
    significant whose model without it is a candidate among ``scores`` gives that model (a note says why);
    ``chosen`` where none does. ``drop``: whether the structure's step and the interference term are the choice's
    to drop (not where the user asked for them). ``fit.fit_flight`` repeats it on each model it drops to.

    Why not a paired comparison of the held-back residual: its scatter is dominated by a few heavily weighted
    samples (rare field directions, up to 70x the mean weight), and with 5 held-back blocks it could tell none of
    the gains apart, not even dronekit_la_log171 compass 2's 108 -> 74 mGauss (iron + current, 4 of 5 blocks lower;
    the blocks' mean gain 1.6 standard errors; 50 batches with their correlation 1.5). The parameters' own
    covariance (the formula widened for the residuals' correlation, plus the block jackknife, plus the lag's error
    where the wander is not modelled: the one the predicted heading error is made of, which simulation confirms)
    sees the whole flight.

    Measured (2026-12-25). Simulated benchmark flights (600 s, no interference at all, seeds 0-23): the held-back
    rule alone kept the zero current term on 2 (seeds 16 and 20, chi^2 3.96 and 0.63 on 3 dof), this rule on none;
    the term fitted anyway (``with_signal=True``) has p < 0.05 on 2 of 24 (1.2 expected at the stated rate) and a
    median p of 0.65: the covariance is honest to conservative, so ADDED_TERMS_P is the false-alarm rate at most.
    A real term is kept wherever the held-back rule takes it: 0.3 uT at 40 A on 9 of 24 seeds (median chi^2 1750),
    1 uT at 40 A on 12 of 12. Tuning logs (benchmarks/bench_flight.py --logs-only): no choice moves at the
    firmware's delay, at no lag or at the measured lag (nor with ADDED_TERMS_P anywhere in 0.01-0.5: the value is
    the stated false-alarm rate, not a fit to them); the choice per fold moves on two, both lower
    (arduplane_sitl_vtol compass 0 at 60 ms 18.9 -> 17.8 mGauss, px4_esc_status 20.3 -> 19.9). Judging logs
    (reported, not tuned on): dronekit_la_log171 compass 0 loses its current term (chi^2 4.53 on 3 dof, p 0.21,
    at the firmware's 40 ms; 7.67, p 0.053, at no lag), arduplane_423_center_0003 its scale (p 0.18 at 60 ms, 0.09
    at no lag; refused by the predicted heading error either way)."""
    mg = convert_field(1.0, units, "mgauss")
    weak = sorted(((chi2_sf(x, k), g, x, k) for g, (x, k) in terms.items()
                   if (drop[1] if g == "interference" else drop[0])), reverse=True)
    for p, g, x, k in (w for w in weak if w[0] >= ADDED_TERMS_P):
        target = (chosen.structure, False, chosen.enum) if g == "interference" else (SIMPLER[g], chosen.with_signal,
                                                                                       "")
        simpler = next((sc for sc in scores if (sc.structure, sc.with_signal, sc.enum) == target and sc.determined
                        and not sc.firmware), None)
        if simpler is not None:
            what = "the interference term" if g == "interference" else f"the {g} terms"
            notes.append(f"{what} of {chosen.name} left out: chi^2 {x:.2f} on {k} dof from zero (p {p:.2f}, not "
                         f"below {ADDED_TERMS_P:g}); held-back residual {simpler.heldout_plain * mg:.1f} mGauss "
                         f"without, {chosen.heldout_plain * mg:.1f} with: {simpler.name} chosen")
            return simpler
    return chosen


def firmware_choice(scores: list[ModelScore], not_expressible: Mapping[str, str] | None, units: str,
                    notes: list[str]) -> ModelScore:
    """``choose`` among the models the log's firmware can take: a structure in ``not_expressible`` (structure ->
    why its parameters cannot be written, ``core.firmware.rotation_fate``) is scored but not a candidate (a snapped
    rotation keeps its own verdict, ``snapped_candidates``), and a note names it where it would have been chosen."""
    barred = dict(not_expressible or {})
    for sc in scores:
        sc.firmware = sc.firmware if sc.enum else barred.get(sc.structure, "")
    chosen = choose(scores)
    if any(sc.firmware for sc in scores):
        free = [replace(sc, firmware="") for sc in scores]
        pick = choose(free)
        best = scores[next(i for i, sc in enumerate(free) if sc is pick)]
        if best.firmware:
            mg = convert_field(1.0, units, "mgauss")
            notes.append(f"{best.name} (held-back residual {best.heldout_plain * mg:.1f} mGauss, against "
                         f"{chosen.heldout_plain * mg:.1f} for {chosen.name}, chosen) is not a candidate: the "
                         f"firmware cannot take its parameters: {best.firmware}")
    return chosen


def calibrated(samples: FlightSamples, frame: np.ndarray, theta: np.ndarray, structure: str,
               s: np.ndarray | None) -> np.ndarray:
    """The body field a fit of ``structure`` (theta) in the axes ``raw @ frame.T`` makes of the samples' readings."""
    W, o, c = unpack(theta, structure, s is not None)
    x = samples.raw @ frame.T - o
    return (x if s is None else x - s[:, None] * c) @ W.T


def snapped_candidates(snap: EnumSnap, samples: FlightSamples, s: np.ndarray | None, R0: np.ndarray,
                       scored: tuple[list[ModelScore], dict], shared: tuple[np.ndarray, float],
                       problem: tuple[np.ndarray, np.ndarray, np.ndarray, list[bool]]):
    """The rotation model as a firmware that takes only the orientation enum writes it (``snap``): the best fitted
    rotation (``scored``, fitted in the axes ``raw @ R0.T``) snapped to its nearest entry E, and the symmetric part
    fitted and scored in E's axes (the iron model of ``raw @ E.T``: what the firmware applies, E exactly), with the
    shared robust weights (``shared``) on the same field, weights and blocks (``problem``: b, w_cov, blocks,
    sig_options). ``fit_flight`` keeps it a candidate where the snap drops no more than ``snap.limit_deg`` of
    heading (``fit._snap_drop_deg``). Returns (scores, fits, E, orientation info); nothing where E is R0 (then it is
    the iron model, scored already)."""
    scores, fits = scored
    rot = [sc for sc in scores if sc.structure == "rotation" and sc.determined]
    if not rot:
        return [], {}, R0, {}
    best = min(rot, key=lambda sc: sc.heldout_plain)
    W1, _, _ = unpack(fits[("rotation", best.with_signal)][1], "rotation", best.with_signal)
    R, _ = polar_decomposition(W1 @ R0)
    entry, E = snap.snap(R)
    if np.linalg.det(R) <= 0 or np.allclose(E, R0, atol=1e-9):
        return [], {}, R0, {}
    b, w_cov, blocks, sig_options = problem
    extra, extra_fits, _, _ = score_models(features(samples.raw @ E.T, s), b, w_cov, blocks, "iron", sig_options,
                                           True, shared)
    for sc in extra:
        sc.enum = entry.label
    info = {"R0": E, "changed": True, "enum": entry.label, "cost_ratio_vs_identity": np.nan,
            "euler_zyx_deg": QuaternionRotations.from_matrix(E).as_euler("ZYX", degrees=True).round(6).tolist()}
    return extra, extra_fits, E, info


def with_snapped(scores: list[ModelScore], extra: list[ModelScore]) -> list[ModelScore]:
    """``scores`` with the snapped rotation's (``snapped_candidates``) after the iron model's: as simple (the
    symmetric part in fixed axes), so the iron model as logged wins a tie."""
    k = max((i + 1 for i, sc in enumerate(scores) if sc.structure == "iron"), default=len(scores))
    return [*scores[:k], *extra, *scores[k:]]


def snapped_note(chosen: ModelScore, units: str) -> str:
    """What the choice of a snapped rotation (``snapped_candidates``) means for the file and the vehicle."""
    return (f"chosen: {chosen.name}, the fitted mounting rotation as the nearest orientation the firmware takes "
            f"(it has no custom angles): the calibration holds that entry exactly, so the default export writes it; "
            f"the snap drops {chosen.snap_drop_deg:.2f} deg RMS of heading over the flight against the free rotation "
            f"fit (held-back residual {chosen.heldout_plain * convert_field(1.0, units, 'mgauss'):.1f} mGauss as "
            "written)")


__all__ = ["SIMPLER_WITHIN", "ADDED_TERMS_P", "ModelScore", "score_models", "choose", "chi2_sf", "added_terms",
           "pruned", "firmware_choice", "snapped_candidates",
           "with_snapped", "snapped_note", "calibrated"]
