"""Candidate fixes for issue 12, as monkeypatches of the current pipeline (compasscal/calibrate.py), so that the
benchmark numbers with each fix are known before the pipeline is changed. ``python benchmarks/real/fixes.py``
runs bench_real with every patch combination and prints the tables' summary lines.

Each patch names the function it replaces and the rule it proposes; nothing here is tuned on one recording.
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

from compasscal import quality  # noqa: E402

P = importlib.import_module("compasscal.calibrate")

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
    """Replacement for calibrate._is_yaw_only: judge attitude diversity from distinct attitudes (gyro where present,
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
    """Replacement for calibrate._rotation_supported: never unvalidated (also when the magnetometer-only fit is
    refused), and the rotation must be stable: train (70 %) vs all within ROTATION_STABILITY_CHI2."""
    from scipy.spatial.transform import Rotation
    from compasscal.estimators import full_accel
    ok, why, info = ORIGINAL["_rotation_supported"](rec, static, True)
    if not ok:
        return False, why, info
    accel = np.where(static[:, None], rec.accel_mps2, np.nan)
    every = full_accel.fit(rec.mag, accel=accel)
    hold = full_accel.holdout_dip_std(rec.mag, accel)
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
    """Replacement for calibrate._add_model_misfit: the reference must itself be usable (not refused), and the
    reason becomes 'cannot represent the distortion' only when the misfit alone exceeds the threshold and is at
    least the parameter part; otherwise the parameter-uncertainty reason stays."""
    usable_refs = {n: v for n, v in verdicts.items() if not v[0]}
    saved = {n: list(v[0]) for n, v in verdicts.items()}
    fake = {n: (v if n in usable_refs or n not in ("full-accel", "full") else ([], {})) for n, v in verdicts.items()}
    ORIGINAL["_add_model_misfit"](candidates, fake, rec, max_heading_error_deg, references)
    for n, (problems, q) in verdicts.items():
        pred = q.get("predicted_heading_error_deg") or {}
        misfit = pred.get("from_model_misfit")
        if misfit is None:
            continue
        param = max((pred.get(k) or 0.0) for k in ("level_from_parameters", "tilt30_from_parameters"))
        if not (misfit > max_heading_error_deg and misfit >= param):
            problems[:] = [p for p in problems if "cannot represent" not in p] or saved[n]
            if not problems and max(pred.get("level") or 0, pred.get("tilt30") or 0) > max_heading_error_deg:
                problems[:] = saved[n]


ORIGINAL = {"_is_yaw_only": P._is_yaw_only, "_rotation_supported": P._rotation_supported,
            "_add_model_misfit": P._add_model_misfit}
PATCHES = {"yaw": {"_is_yaw_only": is_yaw_only_fixed}, "rotation": {"_rotation_supported": rotation_supported_fixed},
           "misfit": {"_add_model_misfit": add_model_misfit_fixed}}


@contextmanager
def patched(*names):
    saved = {}
    try:
        for n in names:
            for attr, fn in PATCHES[n].items():
                saved.setdefault(attr, getattr(P, attr))
                setattr(P, attr, fn)
        yield
    finally:
        for attr, fn in saved.items():
            setattr(P, attr, fn)


def main() -> int:
    """The benchmark's summary line with each combination of the patches above (current code first)."""
    import bench_real as B
    cases = B.load_cases(False)
    for combo in ((), ("yaw",), ("yaw", "misfit"), ("yaw", "misfit", "rotation")):
        with patched(*combo):
            results = [B.evaluate(c) for c in cases]
        text = B.render(results, 0.0, False)
        summary = next(line for line in text.splitlines() if line.startswith("Target"))
        refused = [r["case"].name for r in results if not isinstance(r["cals"]["auto"], B.Calibration)]
        print(f"patches {'+'.join(combo) or 'none'}: {summary}\n  auto refuses: {', '.join(refused)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
