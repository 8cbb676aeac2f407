"""Rotations as arrays of unit quaternions: the part of ``scipy.spatial.transform.Rotation`` an attitude track needs.

``QuaternionRotations`` holds (n, 4) unit quaternions, scalar first (w, x, y, z), and answers as scipy's Rotation
does -- ``from_quat``, ``from_euler("ZYX")``, ``as_quat``, ``as_matrix``, ``as_euler("ZYX")``, ``inv``, ``apply``,
``magnitude``, ``mean``, indexing -- with scipy 1.17's formulas (the same figures to the bit where the formula is
the same, else to rounding: tests/geometry/test_quaternions.py), so that ``compasscal flight`` on a CSV never
imports scipy.spatial (~0.3-0.4 s of every start, issue 23). The conversions stand alone as functions too.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..core.errors import InputError

#: scipy's tolerance (rad) for a middle Euler angle at 0 or pi (gimbal lock: the third angle is set to 0)
_GIMBAL_EPS = 1e-7


def normalised(q_wxyz: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4): each divided by its norm, summed as scipy sums it (x, y, z, then w)."""
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=np.float64))
    w, x, y, z = q.T
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    if np.any(norm == 0):
        raise InputError("a zero quaternion is not a rotation")
    return q / norm[:, None]


def matrix_from_quaternions(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of unit quaternions (n, 4), as ``Rotation.as_matrix`` forms them."""
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64).T
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.stack([x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
                     2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
                     2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2], axis=-1).reshape(-1, 3, 3)


def quaternions_from_matrices(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4) of rotation matrices (n, 3, 3), by ``Rotation.from_matrix``'s method for orthogonal
    matrices (the largest of the diagonal and the trace chooses the formula)."""
    m = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    choice = np.argmax(np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], trace], axis=-1), axis=-1)
    xyzw = np.empty((m.shape[0], 4))
    for n in range(m.shape[0]):
        i, a = int(choice[n]), m[n]
        if i == 3:
            xyzw[n] = (a[2, 1] - a[1, 2], a[0, 2] - a[2, 0], a[1, 0] - a[0, 1], 1 + trace[n])
        else:
            j, k = (i + 1) % 3, (i + 2) % 3
            xyzw[n, i] = 1 - trace[n] + 2 * a[i, i]
            xyzw[n, j] = a[j, i] + a[i, j]
            xyzw[n, k] = a[k, i] + a[i, k]
            xyzw[n, 3] = a[k, j] - a[j, k]
    return normalised(xyzw[:, [3, 0, 1, 2]])


def euler_zyx_from_quaternions(q_wxyz: np.ndarray) -> np.ndarray:
    """Intrinsic ZYX Euler angles (n, 3: yaw, pitch, roll, rad) of unit quaternions (n, 4), by scipy's method
    (Bernardes and Viollet 2022), its gimbal-lock convention included (third angle 0, with its warning)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64).T
    # scipy's sequence "ZYX" reversed (intrinsic): axes i, j, k = x, y, z, not symmetric, sign +1
    a, b, c, d = w - y, x + z, y + w, z - x
    half_sum, half_diff = np.arctan2(b, a), np.arctan2(d, c)
    middle = 2 * np.arctan2(np.hypot(c, d), np.hypot(a, b))
    case1 = np.abs(middle) <= _GIMBAL_EPS
    case2 = np.abs(middle - np.pi) <= _GIMBAL_EPS
    case0 = ~(case1 | case2)
    if not np.all(case0):
        warnings.warn("Gimbal lock detected. Setting third angle to zero since it is not possible to uniquely "
                      "determine all angles.", stacklevel=3)
    first = np.where(case0, half_sum + half_diff, np.where(case1, 2 * half_sum, 2 * half_diff))
    third = np.where(case0, half_sum - half_diff, 0.0)
    angles = np.stack([first, middle - np.pi / 2, third], axis=-1)
    # into [-pi, pi] as scipy's compiled backend does it (pi stays pi)
    return np.where(angles < -np.pi, angles + 2 * np.pi, np.where(angles > np.pi, angles - 2 * np.pi, angles))


def quaternions_from_euler_zyx(yaw_pitch_roll_rad: np.ndarray) -> np.ndarray:
    """Unit quaternions (n, 4) of intrinsic ZYX Euler angles (n, 3: yaw, pitch, roll, rad): Rz Ry Rx."""
    half = 0.5 * np.atleast_2d(np.asarray(yaw_pitch_roll_rad, dtype=np.float64))
    c, s = np.cos(half), np.sin(half)
    cy, cp, cr, sy, sp, sr = c[:, 0], c[:, 1], c[:, 2], s[:, 0], s[:, 1], s[:, 2]
    return np.stack([cy * cp * cr + sy * sp * sr, cy * cp * sr - sy * sp * cr,
                     cy * sp * cr + sy * cp * sr, sy * cp * cr - cy * sp * sr], axis=-1)


class QuaternionRotations:
    """Rotations as unit quaternions, held scalar first: scipy's ``Rotation`` API for what an attitude track
    uses (see the module docstring). ``single``: one rotation (methods return one matrix, one angle ...), as a
    Rotation made from one quaternion."""

    def __init__(self, q_wxyz: np.ndarray, *, single: bool = False, normalise: bool = True) -> None:
        q = normalised(q_wxyz) if normalise else np.atleast_2d(np.asarray(q_wxyz, dtype=np.float64))
        if q.ndim != 2 or q.shape[1] != 4:
            raise InputError(f"quaternions must be (n, 4) as w, x, y, z; got shape {np.shape(q_wxyz)}")
        self._q, self.single = q, bool(single and q.shape[0] == 1)

    @classmethod
    def from_quat(cls, quat: np.ndarray, *, scalar_first: bool = False) -> QuaternionRotations:
        q = np.asarray(quat, dtype=np.float64)
        return cls(q if scalar_first else q[..., [3, 0, 1, 2]], single=q.ndim == 1)

    @classmethod
    def from_euler(cls, seq: str, angles: np.ndarray, degrees: bool = False) -> QuaternionRotations:
        _zyx_only(seq)
        a = np.asarray(angles, dtype=np.float64)
        return cls(quaternions_from_euler_zyx(np.radians(a) if degrees else a), single=a.ndim == 1)

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> QuaternionRotations:
        m = np.asarray(matrix, dtype=np.float64)
        return cls(quaternions_from_matrices(m), single=m.ndim == 2, normalise=False)

    def _out(self, values: np.ndarray) -> np.ndarray:
        return values[0] if self.single else values

    def __len__(self) -> int:
        if self.single:
            raise TypeError("a single rotation has no len()")
        return self._q.shape[0]

    def __getitem__(self, index) -> QuaternionRotations:
        q = self._q[index]
        return QuaternionRotations(q, single=q.ndim == 1, normalise=False)

    def as_quat(self, *, scalar_first: bool = False) -> np.ndarray:
        return self._out(self._q.copy() if scalar_first else self._q[:, [1, 2, 3, 0]])

    def as_matrix(self) -> np.ndarray:
        return self._out(matrix_from_quaternions(self._q))

    def as_euler(self, seq: str, degrees: bool = False) -> np.ndarray:
        _zyx_only(seq)
        angles = euler_zyx_from_quaternions(self._q)
        return self._out(np.degrees(angles) if degrees else angles)

    def __mul__(self, other: QuaternionRotations) -> QuaternionRotations:
        """The composition (``other`` first, then this), as scipy's ``p * q``: the quaternion product."""
        from .slerp import quaternion_product

        q = quaternion_product(self._q, other.as_quat(scalar_first=True).reshape(-1, 4))
        return QuaternionRotations(q, single=self.single and getattr(other, "single", False))

    def inv(self) -> QuaternionRotations:
        return QuaternionRotations(self._q * np.array([1.0, -1.0, -1.0, -1.0]), single=self.single, normalise=False)

    def magnitude(self) -> np.ndarray | float:
        """The rotation angles (rad, 0..pi), as scipy's: 2 atan2(|x, y, z|, |w|)."""
        angle = 2 * np.arctan2(np.linalg.norm(self._q[:, 1:], axis=1), np.abs(self._q[:, 0]))
        return float(angle[0]) if self.single else angle

    def mean(self) -> QuaternionRotations:
        """The chordal L2 mean (scipy's): the eigenvector of the largest eigenvalue of mean(q q^T)."""
        xyzw = self._q[:, [1, 2, 3, 0]]
        _, v = np.linalg.eigh(xyzw.T @ xyzw / xyzw.shape[0])
        return QuaternionRotations(v[[3, 0, 1, 2], -1], single=True)

    def apply(self, vectors: np.ndarray, inverse: bool = False) -> np.ndarray:
        """The vectors (n, 3, or one (3,) for every rotation) rotated (R v; ``inverse``: R^T v)."""
        from .slerp import rotate

        v = np.asarray(vectors, dtype=np.float64)
        out = rotate(self._q, np.broadcast_to(v, (self._q.shape[0], 3)) if v.ndim == 1 else v, inverse=inverse)
        return out[0] if self.single and v.ndim == 1 else out


def _zyx_only(seq: str) -> None:
    if seq != "ZYX":
        raise InputError(f"only intrinsic ZYX Euler angles (yaw, pitch, roll) are supported here, not {seq!r}")


__all__ = ["normalised", "matrix_from_quaternions", "quaternions_from_matrices", "euler_zyx_from_quaternions",
           "quaternions_from_euler_zyx", "QuaternionRotations"]
