"""The flight fit's model choice: every candidate model's held-back score (``score_models``), the simplest within
SIMPLER_WITHIN of the best (``choose``), among the models the log's firmware takes (``firmware_choice``), with a
rotation the firmware takes only as its nearest orientation entry scored as that entry (``snapped_candidates``).
Moved out of ``fit`` unchanged but for the snapped rotation."""

from __future__ import annotations

import itertools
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
    held-back block 3 mGauss worse."""
    usable = [sc for sc in scores if sc.determined and not sc.firmware]
    if not usable:
        raise FitRefused("no requested model is determined by this flight: " + "; ".join(
            sorted({sc.reason for sc in scores})) + "; fly yaw turns and banked turns, or choose --model offsets")
    best = min(sc.heldout_plain for sc in usable)
    return next(sc for sc in usable if sc.heldout_plain <= best * (1 + SIMPLER_WITHIN))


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


__all__ = ["SIMPLER_WITHIN", "ModelScore", "score_models", "choose", "firmware_choice", "snapped_candidates",
           "with_snapped", "snapped_note", "calibrated"]
