"""Does a recording support the magnetometer-to-accelerometer rotation? Observability and a held-back check.

A fitted rotation can overfit: on real sets it has looked better in-sample and worse on held-back samples. The
rotation about the mean vertical is observable only if gravity spans more than one axis; and a rotation is worth
using only if it lowers the held-back dip-angle scatter.
"""

from __future__ import annotations

import numpy as np

from ..geometry.attitude import pitch_roll_from_accel
from ..geometry.rotations import polar_rotation_deg
from . import full, full_accel
from .base import FitResult
from .full_accel import gravity_directions

#: share of the recording (in blocks of consecutive samples) held back to validate a fitted rotation
HOLDOUT_FRACTION = 0.3
#: the second-largest eigenvalue of the gravity-direction scatter below which a rotation about the mean vertical
#: is treated as unobservable (~ 6 deg RMS of tilt about the second axis)
OBSERVABLE_EIGENVALUE = 0.01


def observability(accel, field_body=None) -> dict:
    """Attitude diversity of a recording, for deciding whether the mag-accel rotation can be estimated.

    ``eigenvalues``: of the scatter matrix mean(ghat ghat^T) of the gravity directions (sum 1); a rotation about the
    vertical is observable only if gravity spans more than one axis (second eigenvalue large enough).
    ``roll_std_deg`` / ``pitch_std_deg``: spread of tilt about body x and y. With ``field_body`` (calibrated field in
    the accelerometer frame) also ``rotation_information``: eigenvalues of the (normalised) information
    mean((b x g)(b x g)^T)/|b|^2 that the dot-product constraint holds about a rotation of W, and its per-body-axis
    diagonal (the weakest direction is the one an overfitted rotation lives in).
    """
    accel = np.asarray(accel, dtype=np.float64)
    g, ok = gravity_directions(accel)
    g = g[ok]
    out: dict = {"n_static": int(ok.sum())}
    if g.shape[0] < 2:
        out.update({"eigenvalues": [1.0, 0.0, 0.0], "rotation_observable": False})
        return out
    S = g.T @ g / g.shape[0]
    lam, V = np.linalg.eigh(S)
    lam, V = lam[::-1], V[:, ::-1]
    pitch, roll = pitch_roll_from_accel(-g)  # -g: the specific force direction
    out.update({"eigenvalues": lam.tolist(), "mean_vertical": V[:, 0].tolist(),
                "roll_std_deg": float(np.std(roll)), "pitch_std_deg": float(np.std(pitch)),
                "roll_range_deg": float(np.ptp(roll)), "pitch_range_deg": float(np.ptp(pitch)),
                "rotation_observable": bool(lam[1] >= OBSERVABLE_EIGENVALUE),
                "threshold": OBSERVABLE_EIGENVALUE})
    if field_body is not None:
        b = np.asarray(field_body, dtype=np.float64)[ok]
        bxg = np.cross(b, g) / np.linalg.norm(b, axis=1, keepdims=True)
        I = bxg.T @ bxg / b.shape[0]
        out["rotation_information"] = np.linalg.eigvalsh(I)[::-1].tolist()
        out["rotation_information_per_axis"] = np.diag(I).tolist()
    return out


def _dip_std(res: FitResult, mag, ghat) -> float:
    b = res.calibrated(mag)
    sd = np.einsum("ij,ij->i", b, ghat) / np.linalg.norm(b, axis=1)
    return float(np.degrees(np.std(np.arcsin(np.clip(sd, -1, 1)))))


def holdout_dip_std(mag, accel, fit_with_rotation=None, fit_without_rotation=None, fraction: float = HOLDOUT_FRACTION,
                    seed: int = 0, n_blocks: int = 10) -> dict:
    """Validate the fitted rotation on held-back data.

    The recording is cut into ``n_blocks`` blocks of consecutive samples (real data are correlated in time, so
    random rows would leak); ``round(fraction * n_blocks)`` blocks chosen with ``seed`` are held back. Both fits run on
    the rest: ``fit_with_rotation(mag, accel)`` (default: this module's joint fit) and ``fit_without_rotation(mag,
    accel)`` (default: the symmetric magnetometer-only ``full`` fit, i.e. the rotation-free alignment). On the
    held-back quasi-static samples the std of the dip angle (angle between b = W (m - o) and gravity) is compared:
    the rotation is worth using only if it is observable and ``improves`` is True. ``train``: the mask of the rows
    both were fitted on.
    """
    mag = np.asarray(mag, dtype=np.float64)
    accel = np.asarray(accel, dtype=np.float64)
    n = mag.shape[0]
    fit_with_rotation = fit_with_rotation or (lambda m, a: full_accel.fit(m, accel=a))
    fit_without_rotation = fit_without_rotation or (lambda m, a: full.fit(m))
    edges = np.linspace(0, n, n_blocks + 1).astype(int)
    k = int(np.clip(round(fraction * n_blocks), 1, n_blocks - 1))
    test_blocks = np.sort(np.random.default_rng(seed).choice(n_blocks, size=k, replace=False))
    test = np.zeros(n, dtype=bool)
    for bidx in test_blocks:
        test[edges[bidx]:edges[bidx + 1]] = True
    train = ~test
    r_rot = fit_with_rotation(mag[train], accel[train])
    r_sym = fit_without_rotation(mag[train], accel[train])
    ghat, ok = gravity_directions(accel[test])
    mt = mag[test][ok]
    gt = ghat[ok]
    with_rot = _dip_std(r_rot, mt, gt)
    without = _dip_std(r_sym, mt, gt)
    return {"dip_std_with_rotation_deg": with_rot, "dip_std_without_rotation_deg": without,
            "improves": bool(with_rot < without), "rotation_deg": polar_rotation_deg(r_rot.matrix),
            "test_blocks": test_blocks.tolist(),
            "n_train": int(train.sum()), "n_test": int(ok.sum()), "train": train,
            "fit_with_rotation": r_rot, "fit_without_rotation": r_sym}


__all__ = ["OBSERVABLE_EIGENVALUE", "observability", "holdout_dip_std"]
