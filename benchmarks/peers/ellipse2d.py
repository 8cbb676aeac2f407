"""The 2-D ellipse in the level plane: the ground vehicle's baseline (a yaw-only turn sees only the horizontal field).

The level frame is given (pitch/roll of the vehicle on flat ground, e.g. the mean specific force of its quasi-static
samples); the horizontal components are fitted by the best algebraic ellipse (smallest right singular vector of the
conic design matrix on centred, scaled points), mapped to a circle of radius H by the symmetric square root (no
rotation invented); the Z offset cannot be seen from a level turn and is set so that the mean level Z equals the
model's Z. A dozen lines: what a careful user without compasscal would do.
"""

from __future__ import annotations

import math

import numpy as np

from compasscal.data.calibration import Calibration
from compasscal.geometry.heading import level_from_body_matrix


def fit_ellipse_2d(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre c and symmetric Q with (p - c)^T Q (p - c) = 1 for the best algebraic ellipse through points (N, 2).

    Smallest right singular vector of [x^2, xy, y^2, x, y, 1] on centred, scaled data (for conditioning).
    """
    mu = xy.mean(axis=0)
    s = xy.std(axis=0).mean()
    x, y = ((xy - mu) / s).T
    design = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    a, b, c, d, e, f = np.linalg.svd(design, full_matrices=False)[2][-1]
    Q0 = np.array([[a, b / 2], [b / 2, c]])
    centre = np.linalg.solve(2 * Q0, [-d, -e])
    k = -(centre @ Q0 @ centre + d * centre[0] + e * centre[1] + f)
    Q = Q0 / k
    if np.any(np.linalg.eigvalsh(Q) <= 0):
        raise RuntimeError("the horizontal points do not lie on an ellipse")
    return mu + s * centre, Q / s ** 2



def horizontal_calibration(rec, H: float, Z: float, pitch: float, roll: float) -> tuple[Calibration, dict]:
    """The yaw-only baseline as a compasscal Calibration (body frame, the recording's units), fitted in the level
    frame given by ``pitch``/``roll``: a 2-D ellipse of the horizontal components mapped to a circle of radius H;
    the Z offset is not observable from a level turn and is set so that the mean level Z equals ``Z``."""
    L = level_from_body_matrix(pitch, roll)                  # body -> mean level frame
    level = rec.mag @ L.T
    centre, Q = fit_ellipse_2d(level[:, :2])
    w, V = np.linalg.eigh(Q)
    W2 = H * (V * np.sqrt(w)) @ V.T                          # symmetric: no rotation is invented
    B = np.eye(3)
    B[:2, :2] = W2
    oz = float(level[:, 2].mean() - Z)
    offset_level = np.array([centre[0], centre[1], oz])
    cal = Calibration(offset=L.T @ offset_level, matrix=L.T @ B @ L, field_strength=float(math.hypot(H, Z)),
                      units=rec.units, model="horizontal-ellipse (benchmark-local)", frame="sensor")
    radii = 1 / np.sqrt(w)
    info = {"mean_pitch_deg": float(pitch), "mean_roll_deg": float(roll), "centre_level": centre.tolist(),
            "z_offset_level": oz, "radii": sorted(radii.tolist()), "flattening": float(1 - radii.min() / radii.max())}
    return cal, info
