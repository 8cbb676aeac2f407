"""The predicted heading error a user is shown: the parameter part the refusal threshold judges, plus what no fit
can determine from these data.

On real recordings the parameter covariance alone predicted 2-13x less than the realised error
(benchmarks/real/DIAGNOSIS.md, item 3). What it misses, largest first:

* the magnetometer's time lag, which the fit compensates but no ArduPilot parameter carries: what it costs at the
  recording's rates (``pipeline.lag``), predicted but not judged by the refusal threshold;
* what the calibration leaves in the field: the radial residual's 1-s window means beyond its noise
  (``structure_misfit_deg``), or a simpler model's misfit (``judge.add_model_misfit``), the larger once;
* the residuals' correlation in time, which leaves fewer independent samples than readings: the covariance widened
  per attitude by a Newey-West block sandwich (``score_meat``; ``judge.judge``'s lag-1 figure is part of it), of
  what the fitted field strength does not absorb (``strength_free``);
* for the input returned as it stands (``identity``): its own parts only (``identity_prediction``), none of the fit
  the identity check turned down.

These are the *predicted* heading error (``level`` / ``tilt30``), all measured on the recording, and the refusal
threshold (--max-heading-error) applies to the whole of it but the lag part (``quality.judged_heading_error_deg``).
What the recording cannot tell is kept apart:

* the unknown magnetometer-to-body rotation of a sensor-frame (magnetometer-only) fit: a prior of
  MISALIGNMENT_PRIOR_DEG per axis, propagated per attitude like the parameter covariance (dW = [e_k]x W), is
  reported under ``assumed`` with what it costs and how to measure it, never counted as predicted (issue 20: it was
  91-99 % of the stated error on the BROAD trials, which made the prediction a constant);
* where a part cannot be predicted at all, ``unpredicted`` names it and a warning says why.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..data.quality_record import MISFIT_MEASURES, misfit_measures
from ..data.recording import Recording
from ..estimators.base import FitResult
from ..quality import figures as quality
from ..geometry.rotations import skew
from ..core.arrays import row_norms
from ..core.limits import DEFAULT_DIP_DEG
from . import assumed_dip, represent
# the residuals' correlation (moved there for size; re-exported: ``prediction.ar1_meat`` etc. as before)
from .residual_correlation import (MIN_WINDOWS, _project, _score_sums, ar1_factor, ar1_meat, correlation_factor,
                                   directions, newey_west_block, radial_jacobian, radial_regressors, score_meat,
                                   strength_free, vector_lag1)

#: 1-sigma prior per axis (deg) of the magnetometer-to-body rotation a sensor-frame fit cannot see: 1-2 deg of
#: misalignment are common on real boards (/work/shared/estimation-notes.md; the README's warning); the optical
#: truth of the BROAD trials shows 0.8-2.2 deg. The low end, because the prediction is a 1-sigma figure.
MISALIGNMENT_PRIOR_DEG = 1.0


#: how the assumed rotation is measured instead of assumed (stated with it)
MEASURE_MISALIGNMENT = ("record with an accelerometer and hold the sensor still in several tilted attitudes (auto then "
                        "fits the rotation jointly, full-accel, and checks it on held-back samples), or compare the "
                        "heading with a known reference ('compasscal heading')")


def _worst_deg(var: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.max(np.clip(var, 0, None)))))


def at_worst_yaw(total_var: np.ndarray, parts_var: dict[str, np.ndarray]) -> tuple[float, dict[str, float]]:
    """The worst 1-sigma heading error (deg) of per-attitude variances ``total_var`` (rad^2, over yaw) and each part
    of it at that attitude, so that the parts add in quadrature to it (referee L4: each part's own worst over yaw,
    at different attitudes, summed to more than the total)."""
    worst = int(np.argmax(np.clip(total_var, 0, None)))
    return _worst_deg(total_var[worst:worst + 1]), {k: _worst_deg(v[worst:worst + 1]) for k, v in parts_var.items()}


# ------------------------------------------------------------------------------------- what the recording measures
#: the window the residual's structure is measured over: white noise averages out within it, and what persists is
#: the error of attitudes held that long (what changes faster is not in this term; the lag part, per sample, and the
#: misfit carry what the recording measures of it)
STRUCTURE_WINDOW_S = 1.0
#: rows the misfit reads at most (MISFIT_STRETCHES evenly spaced stretches of consecutive rows beyond)
MISFIT_MAX_SAMPLES = 200_000
MISFIT_STRETCHES = 20


def _windows(t_s: np.ndarray | None, n: int, window_s: float, rows_per_window: int) -> np.ndarray:
    """Window number of each row: consecutive ``window_s`` stretches of time, or of ``rows_per_window`` rows
    without time stamps."""
    if t_s is None:
        return np.arange(n) // max(rows_per_window, 1)
    t = np.asarray(t_s, dtype=np.float64)
    w = np.floor((t - np.nanmin(t)) / window_s)
    return np.unique(np.nan_to_num(w, nan=-1.0), return_inverse=True)[1]


def white_noise_var(r: np.ndarray) -> float:
    """Variance of the white noise of a series in time order, from its second differences (robust: MAD), which
    cancel slow structure; 0 with fewer than 10 of them."""
    d2 = np.diff(np.asarray(r, dtype=np.float64), 2)
    return float((1.4826 * np.median(np.abs(d2 - np.median(d2)))) ** 2 / 6.0) if d2.size >= 10 else 0.0


def input_misfit_pct(rec: Recording, scatter_pct: float) -> float:
    """What the input returned as it stands (``identity``) leaves in the field: its held-back field scatter
    (``identity.identity_check``; % of F, RMS) with its white noise apart -- the sample noise that a heading
    filter's 1-s average removes, as the structure part (``structure_misfit_deg``) and the realised error leave it
    apart (tuning set: broad_16 as logged scatters by 1.72 % on held-back samples, 1.18 % of it per-sample noise;
    counted whole it stated 1.39 deg of the 2.24 predicted for 0.76 realised). As heading: ``input_misfit_deg``."""
    parts = _stretches(len(rec))
    norm = np.concatenate([row_norms(rec.mag[r]) for r in parts])
    norm = norm[np.isfinite(norm)]
    if norm.size == 0:
        return float(scatter_pct)
    noise = white_noise_var(norm / np.median(norm))
    return 100.0 * math.sqrt(max((scatter_pct / 100.0) ** 2 - noise, 0.0))


def input_misfit_deg(misfit_pct: float, dip_deg: float) -> float:
    """The input's own radial misfit (% of F: ``input_misfit_pct``, or its resolution floor,
    ``input_misfit_floor_pct``) as heading error at ``dip_deg``, as the structure part converts a radial figure
    (``structure_heading_deg``), and why: what the input leaves is an error e(u) of the field it calibrates, u the
    field's direction in the sensor (an error of its offset, scale or soft iron). The held-back scatter measures its
    radial component u . e; heading sees its east component over the horizontal field F cos(dip). An error of the
    maker's calibration has no reason to favour one component of the field it distorts, so the east one is taken as
    large as the radial: heading error e_r / cos(dip). (It was sqrt(2) e_r: the 2-D ellipse's factor, set without
    the dip, which ``judge.misfit_heading_deg`` had already found 1/cos^2(dip) too small near level; 2.0x below
    e_r / cos(dip) at the BROAD trials' 69-71 deg.) Like the structure part's, the figure is an RMS over attitudes,
    not the worst over yaw: an offset o along x leaves e_r = |o| / sqrt(3) over the sphere and up to |o| / (F cos(dip))
    of heading, sqrt(3) more; an x-scale error s leaves e_r = s sqrt(4/45) and s/2 of heading at level, about s at
    30 deg tilt (the vertical field through it). Simulation, 0.5 % x-offset or x-scale errors, 6 seeds, with and
    without an accelerometer, the input kept as it stands (the whole prediction, floor and structure included):
    realised / stated 1.1-1.5 (offset) and 0.5-0.9 (scale) at 100-200 samples, 1.4-2.0 and 0.8-1.5 at 2000; the
    worst-over-yaw factor sqrt(2) on top would have refused broad_01 (tuning: 3.97 deg of own misfit > 3)."""
    return structure_heading_deg(misfit_pct, dip_deg)


def input_misfit_floor_pct(rec: Recording, scatter_var_se: float) -> float:
    """The smallest radial error (% of the field, RMS) ``input_misfit_pct`` resolves on these data: the 1-sigma of
    the noise-subtracted held-back scatter where the input leaves nothing beyond the noise, sqrt(sigma(scatter^2 -
    noise)), from the held-back scatter's square's standard error (``scatter_var_se``, ``identity.identity_check``:
    of its rows as correlated as they are, ``identity.mean_se``, not as independent ones) and the white-noise
    estimate's (a MAD variance: efficiency 0.37 of the rows' second differences, which cancel what is correlated
    from one sample to the next). The measure
    is clipped at 0, so below this it states nothing of an error it cannot see (reviewer: a 0.5 % x-scale error,
    100-200 samples, no gyro: 0.000 deg stated, 0.279 realised); the floor is what these data leave possible,
    stated as predicted (``identity_prediction``)."""
    parts = _stretches(len(rec))
    norm = np.concatenate([row_norms(rec.mag[r]) for r in parts])
    norm = norm[np.isfinite(norm)]
    noise = white_noise_var(norm / np.median(norm)) if norm.size else 0.0
    noise_se = noise * math.sqrt(2.0 / (0.37 * max(norm.size - 2, 1)))
    return 100.0 * math.sqrt(math.hypot(scatter_var_se, noise_se))


def structure_misfit_deg(field_body: np.ndarray, t_s: np.ndarray | None, field_strength: float, dip_deg: float,
                         window_s: float = STRUCTURE_WINDOW_S) -> dict | None:
    """What the calibrated field does that no steady field does, held over STRUCTURE_WINDOW_S windows, as heading
    error (deg): the radial residual (|b| - F) / F, its window means, less what its white noise leaves in them.

    The radial residual is the component of the field's error the recording shows; the component heading sees --
    east, over the horizontal field H = F cos(dip) -- is taken as large (an unmodelled distortion has no reason to
    favour a direction): heading error = e / cos(dip). Window means average the noise down by their sample count;
    its share (from second differences in time, which cancel slow structure) is subtracted, so that a model that
    describes the data leaves ~0. The RMS is over field directions in the sensor (coverage cells of the windows'
    mean directions, each cell's windows sharing one weight), not over time: how long a recording rests in one
    attitude says nothing about the calibration's error elsewhere.

    The radial residual, not the field's angle to gravity: on the tuning recordings (benchmarks/real/manifest.toml)
    the angle to the accelerometer's down carried the accelerometer's own errors -- with the gyro-carried 1-s
    average of ``pipeline.lag.down_in_body`` broad_16 gave 7.6 deg for 1.55 realised (raw quasi-static samples:
    117), broad_09 2.8 for 2.25 -- where the radial figure gave 1.5 and 1.0."""
    b = np.asarray(field_body, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        r = np.linalg.norm(b, axis=1) / field_strength
    ok = np.isfinite(r)
    if ok.sum() < 3 * MIN_WINDOWS:
        return None
    r = r[ok]
    win = _windows(None if t_s is None else np.asarray(t_s)[ok], r.size, window_s, 100)
    count = np.bincount(win)
    keep = count > 0
    means = np.bincount(win, weights=r)[keep] / count[keep]
    if means.size < MIN_WINDOWS:
        return None
    noise_var = white_noise_var(r)
    # each field direction once (the windows' mean directions in the sensor, the coverage cells): a calibration's error
    # is a function of the field's direction in the sensor, so a direction held still for 30 s is one attitude's
    # error, not thirty (tuning set: broad_01 opens with 34 s at rest 3.5 % off; counted per window its structure
    # stated 4.9 deg for the sphere model, 2.05 realised)
    direction = np.stack([np.bincount(win, weights=b[ok, j])[keep] for j in range(3)], 1)
    cell = np.unique(quality.cell_index(direction), return_inverse=True)[1]
    weight = 1.0 / np.bincount(cell)[cell]
    weight /= weight.sum()
    centre = float(weight @ means)   # a constant field strength error costs no heading
    structure = max(float(weight @ ((means - centre) ** 2 - noise_var / count[keep])), 0.0)
    return {"misfit_deg": structure_heading_deg(100.0 * math.sqrt(structure), dip_deg), "windows": int(means.size),
            "directions": int(cell.max() + 1), "noise_pct": 100.0 * math.sqrt(noise_var),
            "structure_pct": 100.0 * math.sqrt(structure)}


def _stretches(n: int) -> list[slice]:
    """All rows, or MISFIT_STRETCHES evenly spaced stretches of consecutive rows totalling MISFIT_MAX_SAMPLES."""
    if n <= MISFIT_MAX_SAMPLES:
        return [slice(0, n)]
    size = MISFIT_MAX_SAMPLES // MISFIT_STRETCHES
    return [slice(int(s), int(s) + size) for s in np.linspace(0, n - size, MISFIT_STRETCHES)]


def recording_misfit(rec: Recording, calibrate: Callable[[np.ndarray], np.ndarray], field_strength: float,
                     dip_deg: float | None) -> dict | None:
    """``structure_misfit_deg`` of the calibration ``calibrate(mag) -> field`` on the recording (at most
    MISFIT_MAX_SAMPLES rows).

    On all samples, not held-back blocks: refitted on 7 of 10 blocks, the BROAD trials' held-back blocks left
    2-10x their realised heading error (tuning set: broad_16 14.4 deg for 1.55 realised, broad_31 7.5 for 4.4),
    since a block of a hand-held recording holds attitudes the other blocks lack and the refit extrapolates to
    them, which the calibration fitted on every block does not; with 4-13 parameters on thousands of samples what
    the fit absorbs of a misfit is a few parameters' worth."""
    parts = _stretches(len(rec))
    field = np.concatenate([calibrate(np.asarray(rec.mag[r], dtype=np.float64)) for r in parts])
    t = None if rec.t_s is None else np.concatenate([rec.t_s[r] for r in parts])
    return structure_misfit_deg(field, t, field_strength, assumed_dip.stated_dip(dip_deg))


def measured_parts(rec: Recording, fit: FitResult, identity: bool, dip_deg: float | None,
                   sample: Recording | None = None
                   ) -> tuple[dict | None, tuple[np.ndarray, np.ndarray, int] | None]:
    """(``recording_misfit``, ``score_meat``) of a fit with a covariance: what the calibration leaves in the field
    (not for the input returned as it stands, which carries its own held-back misfit) and how correlated its
    residuals are in time; (None, None) without a covariance. A long recording judged on its representative
    ``sample`` (``pipeline.represent``): the correlation (of which only ratios are used) summed over the sample's
    runs of consecutive rows, at the Newey-West block of all the recording's rows (on all 1e6 rows it was 0.2 s,
    issue 23)."""
    if fit.covariance is None:
        return None, None
    misfit = None if identity else recording_misfit(rec, fit.calibrated, fit.field_strength, dip_deg)
    if sample is None:
        return misfit, score_meat(rec.mag, fit.offset, fit.matrix, fit.field_strength)
    block = newey_west_block(len(rec))
    M_block, M_one, blocks, M_j = np.zeros((12, 12)), np.zeros((12, 12)), 0, np.zeros((12, 12))
    for run in represent.runs(len(sample)):
        part = _score_sums(sample.mag[run], fit.offset, fit.matrix, fit.field_strength, block)
        M_block, M_one, blocks, M_j = M_block + part[0], M_one + part[1], blocks + part[2], M_j + part[3]
    M_block, M_one = _project(strength_free(M_j, fit.matrix), M_block, M_one)   # once, over every run
    return misfit, (M_block, M_one, blocks)


def measured_misfit_deg(pred: dict, key: str | None = None) -> float:
    """The misfit part a prediction carries at ``key`` (level / tilt30; None: the larger): the largest of its
    measures of what the calibration leaves, the iron a simpler model leaves out (``judge.add_unresolved_iron``)
    among them."""
    return max(misfit_measures(pred, key).values(), default=0.0)


def unsupported_rotation(rotation_check: dict) -> list[str]:
    """What a full-accel fit asked for by name cannot predict where its rotation is observable but not validated
    (``rotation.rotation_supported``: held-back check or stability): its covariance takes the rotation as
    determined. (Where it is not observable, full-accel by name is refused, ``pipeline.run``: on the tuning trials
    broad_09 and broad_31 the fit applied 24 and 90 deg and realised 22 and 31 deg of heading error for a predicted
    3.0 and 2.1. A held-back refit does not measure it either: the joint fit refitted without 3 of 10 blocks, as a
    delete-d jackknife, stated 11.7 and 8.4 deg on the tuning trials broad_01 and broad_03 for 2.7 and 2.4 realised:
    a block of a hand-held recording holds attitudes the others lack, as ``recording_misfit`` found.)"""
    if not rotation_check or rotation_check.get("supported", True):
        return []
    observable = rotation_check.get("observability", {}).get("rotation_observable", True)
    why = "not observable from these attitudes" if not observable else "not validated on held-back samples"
    return [f"the error of the magnetometer-to-accelerometer rotation full-accel applies ({why}; --model full "
            "leaves it out)"]


def _cos_dip(dip_deg: float) -> float:
    """cos(dip), floored at 0.1 (a horizontal field under a tenth of F: the heading's 1 / cos(dip) capped at 10)."""
    return max(math.cos(math.radians(dip_deg)), 0.1)


def structure_heading_deg(structure_pct: float, dip_deg: float) -> float:
    """A radial structure (% of F) as heading error at ``dip_deg`` (``structure_misfit_deg``: east component as
    large, over the horizontal field)."""
    return math.degrees(structure_pct / 100.0) / _cos_dip(dip_deg)


def rotation_covariance(rotated: FitResult, unrotated: FitResult) -> np.ndarray | None:
    """The part of a rotated fit's covariance that is its applied rotation's own (``kinematic.rotated_fit``:
    C' = T C T' + rot, T = I (offset) and R^T kron I (W), R^T = W' W^-1); None where it is the same fit."""
    if rotated is unrotated or rotated.covariance is None or unrotated.covariance is None:
        return None
    T = np.eye(12)
    T[3:, 3:] = np.kron(rotated.matrix @ np.linalg.inv(unrotated.matrix), np.eye(3))
    return rotated.covariance - T @ unrotated.covariance @ T.T


def _at_dip(out: dict, dip: float, base_dip: float, matrix: np.ndarray, covariance: np.ndarray | None,
            field_strength: float, frame: str, lag: float, meat, inflation_applied: float,
            rotation_cov: np.ndarray | None, input_misfit: Callable[[float], float] | None = None) -> dict:
    """Every dip-dependent part of the prediction at ``dip``: the parameter part, the rotation's and the correlation's
    at the attitude (of 360 deg of yaw, level / tilted) where their sum is worst, so that they add in quadrature to it
    (referee L4: worst-over-yaw values at different attitudes summed to 1.10 for a total of 0.99 on
    magcal_fixture_bh); the residual structure from its radial figure; the unresolved iron (``judge``'s, at
    ``base_dip``) as a horizontal error, 1 / cos(dip). The assumed rotation prior is at ``dip`` too. ``covariance``
    None: no parameter part (nor its correlation's widening), stated as none. ``input_misfit(dip)``: the input's own
    misfit at ``dip`` (``identity_prediction``), a radial figure over the horizontal field as the structure part."""
    res: dict = {}
    if out.get("residual_structure") is not None:
        res["from_residual_structure"] = structure_heading_deg(out["residual_structure"]["structure_pct"], dip)
    if input_misfit is not None:
        res["from_input_misfit"] = input_misfit(dip)
    for key in ("level", "tilt30"):
        if out.get(f"{key}_from_unresolved_iron") is not None:
            res[f"{key}_from_unresolved_iron"] = out[f"{key}_from_unresolved_iron"] * _cos_dip(base_dip) / _cos_dip(dip)
    s2 = math.radians(MISALIGNMENT_PRIOR_DEG) ** 2
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        extra = measured_misfit_deg({**out, **res}, key) ** 2 + lag ** 2
        g = quality.heading_error_gradient(matrix, field_strength, dip, tilt)
        # no covariance: parameters not estimated here (the input as it stands), no parameter part at all
        var = np.zeros(g.shape[0]) if covariance is None else np.einsum("ni,ij,nj->n", g, covariance, g)
        rot = np.zeros_like(var) if rotation_cov is None else np.einsum("ni,ij,nj->n", g, rotation_cov, g)
        factor = np.ones_like(var)
        if meat is not None:
            # independent residuals would make the covariance shrink as 1/N; correlated ones carry fewer samples
            factor = np.maximum(correlation_factor(g @ covariance, meat) / max(inflation_applied, 1.0), 1.0)
            res[f"{key}_correlation_inflation"] = float(np.max(factor) * max(inflation_applied, 1.0))
        total = np.clip(var, 0, None) * factor
        worst, at = at_worst_yaw(total, {"parameters": var - rot, "measured_rotation": rot,
                                         "correlation": (factor - 1.0) * var})
        res[key] = float(math.sqrt(worst ** 2 + extra))
        if covariance is not None:
            res[f"{key}_from_parameters"] = at["parameters"]
        if rotation_cov is not None:
            res[f"{key}_from_measured_rotation"] = at["measured_rotation"]
        if meat is not None:
            res[f"{key}_from_correlation"] = at["correlation"]
        if frame == "sensor":
            # each axis k of an unknown small rotation moves W by [e_k]x W; per attitude its variance adds
            rot_var = sum((g[:, 3:] @ (skew(np.eye(3)[k]) @ matrix).ravel()) ** 2 for k in range(3)) * s2
            res.setdefault("assumed", {})[key] = _worst_deg(rot_var)
            res["assumed"][f"{key}_with_assumed"] = float(math.sqrt(_worst_deg(total + rot_var) ** 2 + extra))
    return res


def stated_dips(pred: dict, dip_measured: bool | None = None) -> tuple[float, float, bool, bool]:
    """(the dip ``complete_prediction`` states ``pred`` at, the dip judge's parts were stated at, whether it was
    measured, whether it is known: measured or given by the user, --dip-deg, ``judge.judge``'s "given", stated at
    as a measured one)."""
    measured = not assumed_dip.assumed(pred, dip_measured)
    base = pred.get("dip_deg_assumed")   # 0 is a dip: not `or`
    base = DEFAULT_DIP_DEG if base is None else base
    known = measured or pred.get("dip_source") == "given"
    return assumed_dip.stated_dip(base, known), base, measured, known


def complete_prediction(pred: dict, matrix: np.ndarray, covariance: np.ndarray | None, field_strength: float,
                        frame: str, lag_part_deg: float | None, unpredicted: list[str],
                        input_misfit_deg: Callable[[float], float] | None = None, *,
                        misfit: dict | None = None,
                        meat: tuple[np.ndarray, np.ndarray, int] | None = None,
                        inflation_applied: float = 1.0, dip_measured: bool | None = None,
                        rotation_covariance: np.ndarray | None = None) -> dict:
    """``pred`` (the parameter and misfit parts) completed with what the recording measures and the list of what
    could not be predicted; ``level`` / ``tilt30`` become the predicted figures: what the recording tells, nothing
    assumed.

    * ``misfit`` (``recording_misfit``): what the calibration leaves in the field's direction, as
      heading error (``from_residual_structure``). It, a simpler model's radial misfit (``from_model_misfit``) and
      the input's own (``input_misfit_deg``) measure the same thing -- what the calibration leaves in the field --
      each in part, so the largest of them enters, once.
    * ``meat`` (``score_meat``): the residuals' correlation in time. The covariance (already widened by
      ``inflation_applied``, the lag-1 figure of ``judge.judge``) is widened per attitude to what the residuals'
      1-s windows carry (``correlation_factor``); the widening is ``{key}_from_correlation``.
    * ``rotation_covariance`` (``rotation_covariance``): the part of ``covariance`` that is a gyro-measured
      rotation's own (``{key}_from_measured_rotation``, computed, not the remainder of a subtraction).
    * ``lag_part_deg``: what the uncompensated lag costs (``from_lag``, predicted, not judged).

    The parts are those at the attitude where the total is worst, so that they add (in quadrature) to it.

    The dip: ``dip_deg`` is the one the figures are stated at, ``dip_measured`` whether the recording measured it
    (``pred``'s ``dip_deg_assumed``, which held a measured dip as often as an assumed one, is replaced; files with it
    still load). Where it is not measured every dip-dependent part is stated at ``assumed_dip.stated_dip``, the
    upper end of the span, and the whole prediction over the span goes into ``assumed_dip``, apart.

    ``input_misfit_deg``: for the input returned as it stands (``identity``, ``identity_prediction``), what its own
    held-back residual costs (its field scatter beyond the white noise over the horizontal field, the function
    ``input_misfit_deg``) as a function of the dip, stated at each dip of an assumed span as the structure part is
    (``assumed_dip``'s ``from_input_misfit``).

    The unknown magnetometer-to-body rotation of a sensor-frame fit is assumed, not measured: it goes into
    ``assumed`` (its prior per axis, what it costs, the total with it, and how to measure it), never into
    ``level`` / ``tilt30``.

    With ``input_misfit_deg`` (and ``covariance`` None) the parameters were not estimated here (the input as it
    stands): every part but the parameter part. Otherwise a fit without a covariance keeps ``pred``'s figures (none
    are computed)."""
    out = dict(pred)
    lag = lag_part_deg or 0.0
    out["from_lag"] = lag_part_deg
    if misfit is not None:
        out["from_residual_structure"] = misfit["misfit_deg"]
        out["residual_structure"] = {k: misfit[k] for k in ("windows", "directions", "noise_pct", "structure_pct")}
    out["unpredicted"] = list(unpredicted)
    dip, base, measured, known = stated_dips(out, dip_measured)
    out.pop("dip_deg_assumed", None)
    out.update(dip_deg=dip, dip_measured=measured)
    own = input_misfit_deg   # the input as it stands: a radial figure, stated at each dip
    if own is not None:
        out["from_input_misfit"] = own(dip)
    elif covariance is None:   # a fit without a covariance: nothing to compute
        return out
    parts = dict(out)   # judge's parts, at ``base``
    args = (base, matrix, covariance, field_strength, frame, lag, meat, inflation_applied, rotation_covariance, own)
    out.update(_at_dip(parts, dip, *args))
    if not known:   # the dip nobody measured or gave: the whole prediction over its span, apart
        widen = None if meat is None or covariance is None else (lambda g: np.maximum(correlation_factor(
            g @ covariance, meat) / max(inflation_applied, 1.0), 1.0))
        span = assumed_dip.dip_span(matrix, covariance, field_strength, dip, widen)
        dips = (assumed_dip.DIP_SPAN_DEG[0], DEFAULT_DIP_DEG, assumed_dip.DIP_SPAN_DEG[1])
        at = [_at_dip(parts, d, *args) for d in dips]
        span.update(dips_deg=list(dips), level=[a["level"] for a in at], tilt30=[a["tilt30"] for a in at],
                    from_residual_structure=[a.get("from_residual_structure") for a in at], stated_at="upper end")
        if own is not None:
            span["from_input_misfit"] = [a["from_input_misfit"] for a in at]
        out["assumed_dip"] = span
    if "assumed" in out:
        out["assumed"].update({"misalignment_prior_deg": MISALIGNMENT_PRIOR_DEG, "term": "the rotation between the "
                               "magnetometer's and the body's (accelerometer's) axes, unknown to a magnetometer-only "
                               "fit", "how_to_measure": MEASURE_MISALIGNMENT})
    return out


def identity_prediction(pred: dict, field_strength: float, lag_part_deg: float | None, unpredicted: list[str],
                        input_misfit_pct: float, misfit: dict | None, floor_pct: float = 0.0,
                        beyond_noise_deg: float | None = None) -> dict:
    """The predicted heading error of the input returned as it stands (``identity``), from its own parts only:
    ``pred`` is the identity judged as a candidate (``identity.judged_as_candidate``), ``misfit`` its
    ``recording_misfit`` as logged, ``input_misfit_pct`` its held-back misfit (``input_misfit_pct``, % of F).

    Which parts, and why:

    * no parameter part (nor its widening by the residuals' correlation): the parameters are the input's (its
      maker's calibration), not estimated here, and their uncertainty is not known. The fit the identity check
      turned down is not handed out, so its covariance is no one's uncertainty: it was (issue 20, an outside
      referee) with that fit's model misfit, 1.19 of the 1.31 deg stated on broad_02 (judging) and 2.35 of 2.65 on
      broad_01 (tuning). An error of the input's parameters shows in what it leaves in the field, which the next
      part carries;
    * its misfit, by the rule every candidate's is stated by: the largest, once, of the measures of what it leaves
      in the field -- its held-back field scatter beyond the white noise (``from_input_misfit``, the measure the
      identity check decides on where no gyro does), no less than what these data resolve of it (``floor_pct``,
      ``input_misfit_floor_pct``), both as heading at the dip stated, as the structure part converts a radial
      figure (``input_misfit_deg``: ``from_input_misfit_measured``, ``input_misfit_floor``; without the dip an
      offset of 0.5 % F at 100 samples realised 3.8x the former sqrt(2) conversion), and its residual's 1-s
      structure as logged
      (``from_residual_structure``,
      ``recording_misfit``); not the radial residual beyond a full fit on the fit rows (``identity.
      judged_as_candidate``: on held-back rows it is 0);
    * the lag's part (``lag_part_deg``, on the input's own field);
    * the residual beyond the noise of its own consistency check (``beyond_noise_deg``, given by ``pipeline.run``
      where it is far beyond the noise): for the input the same quantity as its held-back misfit (what it leaves in
      the field), so one more reading of the input's own misfit, the larger stated (``from_input_misfit``) -- one of
      the measures of which the largest enters, once, not added on top (for a fit it is added: its structure);
    * the unknown magnetometer-to-body rotation apart (``assumed``, at W = I), never counted.

    Not the held-back heading criterion the identity check may decide on (``heading_cost_identity_deg``): an angle
    between field directions 1 s apart carried by the gyro, its white noise and the gyro's integration in it, which
    ranks the candidates and is no heading error."""
    dip, _, _, _ = stated_dips(pred)   # the radial figures as heading at the dip the figures are stated at
    measured_deg, floor_deg = input_misfit_deg(input_misfit_pct, dip), input_misfit_deg(floor_pct, dip)

    def own_deg(at_dip: float) -> float:   # the input's own misfit, its largest reading, at a dip
        return max(input_misfit_deg(max(input_misfit_pct, floor_pct), at_dip), beyond_noise_deg or 0.0)
    # judge's placeholders for a fit without a covariance (None): no parameter part, not a parameter part of None
    given = {k: v for k, v in pred.items() if k not in ("level_from_parameters", "tilt30_from_parameters")}
    out = complete_prediction(given, np.eye(3), None, field_strength, "sensor", lag_part_deg, unpredicted, own_deg,
                              misfit=misfit)
    out.update(input_misfit_floor=floor_deg, from_input_misfit_measured=measured_deg)
    return out


__all__ = ["MISALIGNMENT_PRIOR_DEG", "MEASURE_MISALIGNMENT", "STRUCTURE_WINDOW_S", "MIN_WINDOWS", "MISFIT_MAX_SAMPLES",
           "MISFIT_STRETCHES", "newey_west_block", "radial_jacobian", "strength_free", "radial_regressors", "ar1_meat",
           "directions", "vector_lag1",
           "ar1_factor",
           "score_meat", "correlation_factor", "white_noise_var",
           "input_misfit_pct", "input_misfit_deg", "input_misfit_floor_pct", "structure_misfit_deg",
           "recording_misfit",
           "measured_parts", "MISFIT_MEASURES", "misfit_measures", "measured_misfit_deg", "at_worst_yaw",
           "unsupported_rotation", "structure_heading_deg", "rotation_covariance",
           "stated_dips", "complete_prediction", "identity_prediction"]
