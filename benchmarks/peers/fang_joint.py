"""Fang et al. 2011's ellipsoid, then the magnetometer-to-accelerometer rotation from the dot-product invariance.

What the sources do, and what is this module's choice (issue 20, "What to build" 4: "a joint ellipsoid-and-alignment
method (Fang et al. 2011, as in the magyc package)"):

* Step 1, from the paper: the ellipsoid of J. Fang, H. Sun, J. Cao, X. Zhang, Y. Tao, "A novel calibration method
  of magnetic compass based on ellipsoid fitting", IEEE TIM 60(6), 2011, 2053-2061, section III (constrained least
  squares), exactly ``peers.fang.fit_fang`` (see its docstring for how it follows magyc's ``ellipsoid_fit_fang``).
  Fang et al. stop there: their method is magnetometer-only (the abstract: the parameters "are relative values"),
  and magyc 1.0.0 (``magyc/benchmark_methods/ellipsoidfit.py``, read for this module) has no alignment step either:
  ``ellipsoid_fit_fang`` returns the hard iron and the inverse of the symmetric square root of A, nothing that
  uses the accelerometer. The fitted W is therefore known only up to a rotation (the magnetometer's mounting and
  non-orthogonality relative to the accelerometer).
* Step 2, from the literature's usual second step (not from Fang): the dot-product invariance, also called the
  constant intersection angle -- the angle between gravity and the Earth field is the same in every attitude, so the
  rotation R that makes ``u_k . R h_k`` constant (u the gravity direction from the accelerometer, h the unit
  ellipsoid-calibrated field) is the magnetometer-to-body rotation. Followed: Y. X. Liu, X. S. Li, X. J. Zhang,
  Y. B. Feng, "Novel calibration algorithm for a three-axis strapdown magnetometer", Sensors, May 2014 (the ellipsoid
  coefficient matrix known up to a rotation R, R from the constant intersection angle; read from its abstract and
  summary, not its full text); the same constraint is the dot-product invariance issue 20's brief names after Li &
  Li 2012 (not read here) and Vasconcelos et al. 2011 (IEEE TAES 47(2)).
* This module's choices (where those sources leave freedom or could not be read in full here): the residual is the
  intersection angle itself, asin(u_k . R h_k) - delta (delta the dip), minimised over the rotation and delta by
  Gauss-Newton from the ellipsoid's own frame (R = I); Liu et al. solve the constraint linearly with a Tikhonov
  term, which is not reproduced. Why the angle and not the dot product u_k . R h_k - d: the dot product's residual
  shrinks as cos(dip), so least squares on it rewards a rotation that steepens the dip whenever the angular noise
  is not small against the misalignment -- measured on the fitting part of BROAD trial 01 (a tuning recording,
  hand-held, with motion left in its quasi-static samples): dip 73.8 deg against 69.4 deg, a rotation of 8.4 deg
  against 1.1 deg, held-back heading RMS 13.4 deg against 3.7 deg (the linear solve for R / d, whose residual
  shrinks as cot(dip), has the same pull, stronger). The samples are the quasi-static ones, chosen by
  ``compasscal.data.preprocess.quasi_static_mask`` -- the same rule ``benchmarks/real/scoring.py`` uses to select
  the samples its dip-angle score reads -- on the fitting part only. No observability check and no held-back test of
  the rotation: the peer does what the method does (on recordings whose attitudes leave the rotation weakly
  determined it overfits, as any unchecked fit of it does).
* Its 65-90 deg rotations on BROAD trials 30 and 31 (issue 20's referee) are the method's, not this module's: the
  Gauss-Newton steps lower the intersection angle's scatter at every step and converge (trial 30: 1.67 deg RMS at
  R = I, 0.98 deg at the 65.2 deg rotation, dip 69.4 -> 20.1 deg; trial 31: 2.32 -> 1.34 deg at 89.7 deg), a true
  minimum of the objective, not a divergence, a wrong sign (the tests recover a known rotation and the dip's sign
  in both hemispheres) or a branch. The cause is that the fitting parts' quasi-static samples barely change
  attitude (their gravity directions spread by 1.2 and 3.7 deg RMS about their mean): the intersection angle
  then determines hardly more than one combination of the rotation and the dip, and least squares spends the
  free ones on the samples' residual motion. Liu et al.'s Tikhonov term, which would hold R near I, is not
  reproduced (its weight is not in the parts read), and no observability check is added: the method has none.
  ``metadata`` records the spread and both costs for the benchmark's notes (``gravity_spread_deg``,
  ``angle_rms_deg``, ``angle_rms_at_identity_deg``).

The result is a compasscal ``Calibration`` in the accelerometer (body) frame, ``b = R G (m - o)``, scored by
``bench_real`` exactly as it scores compasscal (same split, lag treatment, selection and offset removal).
"""

from __future__ import annotations

import math

import numpy as np

from compasscal.core.arrays import row_norms
from compasscal.data.calibration import Calibration, Frame
from compasscal.data.preprocess import quasi_static_mask
from compasscal.geometry.rotations import matrix_from_rotation_vector, rotation_angle_deg

from .fang import fit_fang

#: fewest quasi-static samples for the four unknowns (rotation, dip) (a choice)
MIN_STATIC_SAMPLES = 40
#: Gauss-Newton steps, and the step (rad) below which it stops
REFINE_STEPS = 20
REFINE_TOL_RAD = 1e-10


def intersection_angle_alignment(down: np.ndarray, field: np.ndarray) -> tuple[np.ndarray, float]:
    """Rotation R (magnetometer -> accelerometer axes) and the dip delta (rad) with asin(down . R field) most
    constant, by Gauss-Newton from R = I.

    ``down``: unit gravity directions (n, 3) in accelerometer axes; ``field``: unit calibrated fields (n, 3) in the
    magnetometer's axes."""
    R = np.eye(3)
    delta = float(np.mean(np.arcsin(np.clip(np.einsum("ni,ni->n", down, field), -1.0, 1.0))))
    for _ in range(REFINE_STEPS):
        rh = field @ R.T
        s = np.clip(np.einsum("ni,ni->n", down, rh), -1.0 + 1e-12, 1.0 - 1e-12)
        r = np.arcsin(s) - delta
        # d asin(down . (I + [phi]x) R h) / d phi = ((R h) x down) / cos(dip_k); d r / d delta = -1
        J = np.column_stack([np.cross(rh, down) / np.sqrt(1.0 - s * s)[:, None], -np.ones(len(r))])
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        R = matrix_from_rotation_vector(step[:3]) @ R
        delta += float(step[3])
        if float(np.linalg.norm(step[:3])) < REFINE_TOL_RAD:
            break
    return R, delta


def fit_fang_joint(rec) -> Calibration:
    """Fang et al.'s ellipsoid on all of ``rec``'s magnetometer samples, then R from its quasi-static samples;
    ValueError when there is no accelerometer, too few quasi-static samples, or no ellipsoid."""
    if rec.accel_mps2 is None:
        raise ValueError("no accelerometer: the alignment step needs one")
    ell = fit_fang(rec.mag, rec.units)
    static = quasi_static_mask(rec) & np.all(np.isfinite(rec.mag), axis=1)
    n = int(static.sum())
    if n < MIN_STATIC_SAMPLES:
        raise ValueError(f"only {n} quasi-static samples; the alignment step needs at least {MIN_STATIC_SAMPLES}")
    h = ell.apply(rec.mag[static])
    f = rec.accel_mps2[static]
    down, field = -f / row_norms(f)[:, None], h / row_norms(h)[:, None]
    R, delta = intersection_angle_alignment(down, field)
    mean_down = down.mean(axis=0) / np.linalg.norm(down.mean(axis=0))
    spread = np.degrees(np.arccos(np.clip(down @ mean_down, -1.0, 1.0)))
    return Calibration(offset=ell.offset, matrix=R @ ell.matrix, field_strength=ell.field_strength, units=rec.units,
                       model="Fang 2011 + alignment", frame=Frame.ACCELEROMETER,
                       metadata={"alignment_deg": float(rotation_angle_deg(R)),
                                 "dip_deg": math.degrees(delta), "n_static": n,
                                 "gravity_spread_deg": float(np.sqrt(np.mean(spread ** 2))),
                                 "angle_rms_deg": _angle_rms_deg(down, field @ R.T),
                                 "angle_rms_at_identity_deg": _angle_rms_deg(down, field)})


def _angle_rms_deg(down: np.ndarray, field: np.ndarray) -> float:
    """RMS scatter (deg) of the intersection angle asin(down . field) about its mean: the alignment's cost."""
    a = np.arcsin(np.clip(np.einsum("ni,ni->n", down, field), -1.0, 1.0))
    return float(np.degrees(np.sqrt(np.mean((a - a.mean()) ** 2))))
