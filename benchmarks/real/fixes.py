"""Candidate fixes for issue 12 as monkeypatches of today's pipeline (compasscal/pipeline.py), so that the benchmark's
numbers with each fix are known before the pipeline is changed (see DIAGNOSIS.md).

    .venv/bin/python benchmarks/real/fixes.py      # ~4 min: the target summary for each combination of patches

Patches: ``yaw`` (fix 1, ``_is_yaw_only``), ``rotation`` (fix 2 ii, ``_rotation_supported``), ``misfit`` (fix 4,
``_add_model_misfit``), and wrappers around ``run_calibration`` as the benchmark calls it: ``prediction`` (fix 3),
``identity`` (fix 5), ``lag`` (fix 2 i). Each names the function it replaces and the named threshold it proposes;
none is tuned on one recording.
"""
from __future__ import annotations

import importlib
import math
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_real as B  # noqa: E402
import realdata as RD  # noqa: E402
from compasscal import quality  # noqa: E402
from compasscal.calibration import Calibration  # noqa: E402
from compasscal.limits import DEFAULT_DIP_DEG, EARTH_FIELD_UT  # noqa: E402

P = importlib.import_module("compasscal.pipeline")

# ---------------------------------------------------------------------------------------------------- fix 1
#: with a gyro: a yaw-only turn rotates (almost) only about gravity; the share of the rotation (integrated |omega|)
#: about horizontal axes below which it is one. A circling car: 0.17 (its centripetal acceleration tilts the
#: "gravity" it is judged against by ~9 deg, sin 9 deg = 0.16); every hand-held BROAD trial, even translation: >= 0.73
YAW_ONLY_TILT_ROTATION_SHARE = 0.4
#: without a gyro: tilt of the distinct gravity directions (coverage cells of the quasi-static samples, each cell
#: once: a long rest counts once, not thousands of times) from their mean; cells are ~20 deg wide, so a level turn
#: with vehicle wobble reaches up to ~1 cell spacing
YAW_ONLY_CELL_TILT_DEG = 25.0


def is_yaw_only_fixed(rec, static):
    """Replacement for pipeline._is_yaw_only: judge attitude diversity from distinct attitudes (gyro where present,
    else gravity coverage cells), never from the count of samples in one pose."""
    if rec.accel_mps2 is not None and static.sum() >= P.MIN_STATIC_SAMPLES:
        f = rec.accel_mps2
        ok = np.all(np.isfinite(f), axis=1)
        down = np.zeros_like(f)
        down[ok] = -f[ok] / np.linalg.norm(f[ok], axis=1, keepdims=True)
        if rec.gyro_rad_s is not None and np.all(np.isfinite(rec.gyro_rad_s[ok])):
            w = rec.gyro_rad_s[ok]
            along = np.einsum("ij,ij->i", w, down[ok])
            perp = np.linalg.norm(w - along[:, None] * down[ok], axis=1)
            total = float(np.linalg.norm(w, axis=1).sum())
            share = float(perp.sum() / total) if total > 0 else 0.0
            return share < YAW_ONLY_TILT_ROTATION_SHARE, (
                f"the gyro says {100 * share:.0f}% of the rotation is about horizontal axes")
        cells = np.unique(quality.cell_index(down[static]))
        centres = quality.fibonacci_sphere()[cells[cells >= 0]]
        mean = centres.mean(axis=0)
        mean /= np.linalg.norm(mean)
        tilt = float(np.percentile(np.degrees(np.arccos(np.clip(centres @ mean, -1, 1))), 90))
        return tilt < YAW_ONLY_CELL_TILT_DEG, (
            f"the {cells.size} distinct gravity directions tilt less than {tilt:.0f} deg")
    return ORIGINAL["_is_yaw_only"](rec, static)


# ---------------------------------------------------------------------------------------------------- fix 2
#: the rotation fitted on the held-back check's training blocks and on all samples must agree within their
#: uncertainty: Mahalanobis distance^2 of the rotation-vector difference below the chi2(3 dof) 99 % point
ROTATION_STABILITY_CHI2 = 11.34


def _polar(W):
    U, _, Vt = np.linalg.svd(W)
    return U @ Vt


def rotation_vector_covariance(fit) -> np.ndarray:
    """3x3 covariance of the rotation vector of polar(W) (W's covariance through a numerical Jacobian)."""
    from scipy.spatial.transform import Rotation
    R0 = _polar(fit.matrix)
    J = np.zeros((3, 9))
    for i in range(9):
        d = np.zeros(9)
        d[i] = 1e-6
        J[:, i] = Rotation.from_matrix(_polar(fit.matrix + d.reshape(3, 3)) @ R0.T).as_rotvec() / 1e-6
    return J @ fit.covariance[3:, 3:] @ J.T


def rotation_supported_fixed(rec, static, mag_only_usable):
    """Replacement for pipeline._rotation_supported: never unvalidated (also when the magnetometer-only fit is
    refused), and the rotation must be stable: train (70 %) vs all within ROTATION_STABILITY_CHI2."""
    from scipy.spatial.transform import Rotation
    from compasscal.estimators import alignment, full_accel
    ok, why, info = ORIGINAL["_rotation_supported"](rec, static, True)
    if not ok:
        return False, why, info
    accel = np.where(static[:, None], rec.accel_mps2, np.nan)
    every = full_accel.fit(rec.mag, accel=accel)
    hold = alignment.holdout_dip_std(rec.mag, accel)
    train = hold["fit_with_rotation"]
    d = Rotation.from_matrix(_polar(train.matrix) @ _polar(every.matrix).T).as_rotvec()
    cov = rotation_vector_covariance(train) + rotation_vector_covariance(every)
    m2 = float(d @ np.linalg.solve(cov, d))
    info["stability"] = {"train_vs_all_deg": float(np.degrees(np.linalg.norm(d))), "mahalanobis2": m2}
    if m2 > ROTATION_STABILITY_CHI2:
        return False, (f"it is not stable: fitted on 70 % of the samples and on all of them it differs by "
                       f"{np.degrees(np.linalg.norm(d)):.2f} deg, {math.sqrt(m2):.1f} sigma"), info
    return True, "", info


# ---------------------------------------------------------------------------------------------------- fix 4
def add_model_misfit_fixed(candidates, verdicts, rec, max_heading_error_deg, references):
    """Replacement for pipeline._add_model_misfit: the reference must itself be usable (not refused), and the
    reason becomes 'cannot represent the distortion' only when the misfit alone exceeds the threshold and is at
    least the parameter part; otherwise the parameter-uncertainty reason stays."""
    saved = {n: list(v.problems) for n, v in verdicts.items()}
    # a refused rich fit is hidden from the reference search (its quality is still there for the others)
    hidden = {n: verdicts.pop(n) for n in ("full-accel", "full") if n in verdicts and not verdicts[n].usable}
    hidden_fits = {n: candidates.pop(n) for n in hidden}
    try:
        ORIGINAL["_add_model_misfit"](candidates, verdicts, rec, max_heading_error_deg, references)
    finally:
        candidates.update(hidden_fits)
        verdicts.update(hidden)
    for n, v in verdicts.items():
        pred = v.quality.get("predicted_heading_error_deg") or {}
        misfit = pred.get("from_model_misfit")
        if misfit is None:
            continue
        param = max((pred.get(k) or 0.0) for k in ("level_from_parameters", "tilt30_from_parameters"))
        if saved[n] and not (misfit > max_heading_error_deg and misfit >= param):
            v.problems[:] = saved[n]   # refused for its parameters already: that stays the reason


# ---------------------------------------------------------------------------------------------------- fix 3
#: 1-sigma prior per axis of the magnetometer-to-body rotation a sensor-frame fit cannot see (README: 1-2 deg are
#: common on real boards; the optical truth shows 0.8-2.2 deg on the BROAD trials)
MISALIGNMENT_PRIOR_DEG = 1.0


def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def predicted_with_misalignment(cal: Calibration) -> dict:
    """The predicted heading error with the unknown mag-to-body rotation added, per attitude, to the parameter
    covariance (dW = [e_k]x W per axis k), then combined with the model-misfit part."""
    pred = dict(cal.quality["predicted_heading_error_deg"])
    dip = pred.get("dip_deg_assumed") or DEFAULT_DIP_DEG
    s2 = math.radians(MISALIGNMENT_PRIOR_DEG) ** 2
    for key, tilt in (("level", 0.0), ("tilt30", quality.PREDICTION_TILT_DEG)):
        g = quality.heading_error_gradient(cal.matrix, cal.field_strength, dip, tilt)
        var = np.einsum("ni,ij,nj->n", g, cal.covariance, g)
        var_rot = sum((g[:, 3:] @ (_skew(np.eye(3)[k]) @ cal.matrix).ravel()) ** 2 for k in range(3)) * s2
        pred[f"{key}_from_unknown_rotation"] = float(np.degrees(np.sqrt(var_rot.max())))
        pred[key] = float(math.hypot(np.degrees(np.sqrt((var + var_rot).max())), pred.get("from_model_misfit", 0.0)))
    return pred


def prediction_fixed(prev):
    """After the fit (the refusal threshold is unchanged): a sensor-frame calibration's reported prediction
    includes the rotation it cannot see."""
    def run(recording, **kw):
        out = prev(recording, **kw)
        cal = out.calibration
        if cal.frame == "sensor" and cal.covariance is not None:
            cal.quality["predicted_heading_error_deg"] = predicted_with_misalignment(cal)
        return out
    return run


# ---------------------------------------------------------------------------------------------------- fix 5
def identity_candidate(prev):
    """auto also tries the input as it is: on the rotation check's held-back blocks (10 blocks, 3 held back, seed 0)
    the chosen model fitted on the other 7 must have a lower field scatter than the identity, else the input is
    returned unchanged (with a note) -- only where the input's |m| is a plausible field in physical units."""
    def run(recording, **kw):
        out = prev(recording, **kw)
        cal, rec = out.calibration, out.recording
        if kw.get("model", "auto") != "auto":
            return out
        f_ut = P._field_ut(float(np.median(np.linalg.norm(rec.mag, axis=1))), rec.units)
        if f_ut is None or not EARTH_FIELD_UT[0] <= f_ut <= EARTH_FIELD_UT[1]:
            return out
        n = len(rec)
        edges = np.linspace(0, n, 11).astype(int)
        test = np.zeros(n, dtype=bool)
        for b in np.random.default_rng(0).choice(10, size=3, replace=False):
            test[edges[b]:edges[b + 1]] = True
        static = out.static_mask if out.static_mask is not None else np.zeros(n, dtype=bool)
        fit = P._fit(cal.model, rec.select(~test), static[~test], None, None)

        def scatter(b):
            r = np.linalg.norm(b, axis=1)
            return float(np.std(r) / np.mean(r))
        s_fit, s_id = scatter(fit.calibrated(rec.mag[test])), scatter(rec.mag[test])
        if s_id <= s_fit:
            q = dict(cal.quality)
            q["identity_check"] = {"scatter_fit_pct": 100 * s_fit, "scatter_identity_pct": 100 * s_id}
            note = (f"auto: the input is already calibrated: on held-back samples the {cal.model} fit does not beat "
                    f"it (field scatter {100 * s_fit:.2f} % vs {100 * s_id:.2f} % as logged); returned unchanged")
            out.calibration = Calibration(offset=np.zeros(3), matrix=np.eye(3), units=cal.units, model="identity",
                                          field_strength=float(np.median(np.linalg.norm(rec.mag, axis=1))),
                                          quality=q, covariance=cal.covariance, warnings=(note,) + cal.warnings)
        return out
    return run


# ---------------------------------------------------------------------------------------------------- fix 2 (i)
def lag_compensated(prev):
    """With a gyro: estimate the magnetometer's lag behind the gyro (kinematics of the calibrated field), resample
    the magnetometer onto the gyro/accelerometer clock and fit again; the calibration records the lag
    (quality["mag_lag_s"]) so that heading uses the magnetometer at the same instant as the attitude."""
    from dataclasses import replace

    def shift(rec, lag):
        t = rec.t_s
        return replace(rec, mag=np.column_stack([np.interp(t - lag, t, rec.mag[:, i]) for i in range(3)]))

    def run(recording, **kw):
        out = prev(recording, **kw)
        rec = out.recording
        if rec.gyro_rad_s is None or rec.t_s is None:
            return out
        lag = RD.kinematic_lag_s(out.calibration.apply(rec.mag), rec.gyro_rad_s, rec.t_s)
        if abs(lag) < 0.25 * float(np.median(np.diff(rec.t_s))):
            return out
        out = prev(shift(recording, lag), **kw)
        out.calibration.quality["mag_lag_s"] = lag
        return out
    return run


def _replace(fn):
    return lambda prev: fn


PATCHES = {"yaw": [(P, "_is_yaw_only", _replace(is_yaw_only_fixed))],
           "rotation": [(P, "_rotation_supported", _replace(rotation_supported_fixed))],
           "misfit": [(P, "_add_model_misfit", _replace(add_model_misfit_fixed))],
           "prediction": [(B, "run_calibration", prediction_fixed)],
           "identity": [(B, "run_calibration", identity_candidate)],
           "lag": [(B, "run_calibration", lag_compensated)]}
ORIGINAL = {"_is_yaw_only": P._is_yaw_only, "_rotation_supported": P._rotation_supported,
            "_add_model_misfit": P._add_model_misfit}


@contextmanager
def patched(*names):
    """Apply the named patches in order (wrappers wrap what the previous patches left); undo them on exit."""
    saved: dict = {}
    try:
        for n in names:
            for module, attr, factory in PATCHES[n]:
                saved.setdefault((module, attr), getattr(module, attr))
                setattr(module, attr, factory(getattr(module, attr)))
        yield
    finally:
        for (module, attr), fn in saved.items():
            setattr(module, attr, fn)


def main() -> int:
    """The benchmark's summary line with each combination of the patches above (current code first)."""
    cases = B.load_cases(False)
    for combo in ((), ("yaw",), ("yaw", "misfit"), ("yaw", "misfit", "rotation"),
                  ("yaw", "misfit", "rotation", "prediction"), ("yaw", "misfit", "rotation", "prediction", "identity"),
                  ("yaw", "misfit", "rotation", "lag", "prediction", "identity")):
        for compensate in (False, True):
            with patched(*combo):
                results = [B.evaluate(c, compensate_lag=compensate) for c in cases]
            text = B.render(results, 0.0, False)
            summary = next(line for line in text.splitlines() if line.startswith("Target"))
            refused = [r["case"].name for r in results if not isinstance(r["cals"]["auto"], B.Calibration)]
            print(f"patches {'+'.join(combo) or 'none'}{', every method scored lag-compensated' if compensate else ''}:"
                  f" {summary}\n  auto refuses: {', '.join(refused)}", flush=True)
            if compensate and len(combo) == 6:
                print("\n".join(line for line in text.splitlines() if line.startswith("| broad")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
