"""Spherical linear interpolation of an attitude track, in plain numpy quaternion algebra.

The same interpolation as ``scipy.spatial.transform.Slerp`` (constant angular rate between successive attitudes,
the shorter way round) and a drop-in for it (``times``, called with times returns a ``Rotation``), written out
because scipy 1.17's generic rotation products cost ~0.4 s per 360,000 (a 1-hour log at 100 Hz: building the
Slerp and three evaluations took half of the in-flight fit, issue 23) where the same algebra on arrays takes
~20 ms. ``rotate_to_body`` applies R_body_to_ned^T to vectors without building a Rotation at all.

Quaternions are scalar first (w, x, y, z), as in the rest of ``compasscal.geometry``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.errors import InputError

if TYPE_CHECKING:  # scipy.spatial costs ~0.3 s of start-up: imported only where a Rotation is returned
    from scipy.spatial.transform import Rotation


def quaternion_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products p q of (..., 4) quaternions (w, x, y, z): the rotation q first, then p. The components
    are copied out contiguous first (the arithmetic on strided columns took twice as long; issue 23)."""
    pw, px, py, pz = np.ascontiguousarray(np.moveaxis(p, -1, 0))
    qw, qx, qy, qz = np.ascontiguousarray(np.moveaxis(q, -1, 0))
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def rotate(q: np.ndarray, v: np.ndarray, inverse: bool = False) -> np.ndarray:
    """v (n, 3) rotated by the unit quaternions q (n, 4), or by their inverses: v + w c + u x c with c = 2 u x v.
    The cross products written out per component, as ``np.cross`` forms them (the same figures to the bit,
    without its copies of both operands: 40 % less CPU on a 1-hour flight's 360,000 rows, issue 23)."""
    qT = np.asarray(q).T
    w = qT[0]
    ux, uy, uz = (-qT[1], -qT[2], -qT[3]) if inverse else (qT[1], qT[2], qT[3])
    vx, vy, vz = np.asarray(v).T
    cx = 2.0 * (uy * vz - uz * vy)
    cy = 2.0 * (uz * vx - ux * vz)
    cz = 2.0 * (ux * vy - uy * vx)
    return np.column_stack([vx + w * cx + (uy * cz - uz * cy), vy + w * cy + (uz * cx - ux * cz),
                            vz + w * cz + (ux * cy - uy * cx)])


class AttitudeSlerp:
    """R_body_to_ned(t) interpolated between logged attitudes ``rotations`` at strictly increasing ``times``."""

    def __init__(self, times: np.ndarray, rotations) -> None:
        times = np.asarray(times, dtype=np.float64)
        if times.ndim != 1 or times.size < 2 or times.size != len(rotations):
            raise InputError(f"an attitude track needs at least 2 times, one per attitude ({times.size} times, "
                             f"{len(rotations)} attitudes)")
        if not np.all(np.diff(times) > 0):
            raise InputError("the attitude times must be strictly increasing")
        self.times = times
        self.quat = rotations.as_quat(scalar_first=True)
        self.quat /= np.linalg.norm(self.quat, axis=1, keepdims=True)
        # each step as the half-angle and the unit axis of q_i^-1 q_{i+1}, taken the shorter way (w >= 0)
        conj = self.quat[:-1] * np.array([1.0, -1.0, -1.0, -1.0])
        step = quaternion_product(conj, self.quat[1:])
        step *= np.where(step[:, :1] < 0, -1.0, 1.0)
        sin_half = np.linalg.norm(step[:, 1:], axis=1)
        self._half_angle = np.arctan2(sin_half, step[:, 0])
        self._axis = step[:, 1:] / np.where(sin_half > 0, sin_half, 1.0)[:, None]   # zero step: any axis, angle 0

    def quaternions(self, t: np.ndarray) -> np.ndarray:
        """Unit quaternions (n, 4) of R_body_to_ned at times ``t`` (within ``times``, both ends included). At a
        knot's own time they are the stored quaternions ``quat``, to the bit: a knot starts the step it is the
        first of (fraction 0), and the last knot, which ends a step instead, is given as stored, not as the end of
        the whole last step (1 ulp off, and possibly of the other sign)."""
        t = np.asarray(t, dtype=np.float64)
        if t.size and (t.min() < self.times[0] or t.max() > self.times[-1]):
            raise InputError(f"interpolation times must lie within {self.times[0]} - {self.times[-1]} s")
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.times.size - 2)
        frac = (t - self.times[i]) / (self.times[i + 1] - self.times[i])
        last = t == self.times[-1]
        if t.size and np.count_nonzero(frac) == np.count_nonzero(last):
            # every time is a knot's own (the magnetometer logged with the attitude, at lag 0; the last knot ends the
            # last step, at a fraction of exactly 1, and is set to its own below either way): the stored
            # quaternions, which the product below returns for a fraction of 0 too (q (1, 0, 0, 0) = q), without
            # it (issue 23)
            out = self.quat[i]
            out[last] = self.quat[-1]
            return out
        half = frac * self._half_angle[i]
        part = np.column_stack([np.cos(half), np.sin(half)[:, None] * self._axis[i]])
        out = quaternion_product(self.quat[i], part)
        out[last] = self.quat[-1]
        return out

    def __call__(self, t: np.ndarray) -> Rotation:
        from scipy.spatial.transform import Rotation

        return Rotation.from_quat(self.quaternions(np.atleast_1d(t)), scalar_first=True)

    def rotate_to_body(self, t: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
        """R_body_to_ned(t)^T v_ned: NED vectors (n, 3) into the body frame at times ``t``."""
        return rotate(self.quaternions(t), v_ned, inverse=True)


__all__ = ["quaternion_product", "rotate", "AttitudeSlerp"]
