"""Rotation matrices: elementary rotations, ZYX Euler angles, quaternions, rotation vectors, polar decomposition.

Everything is vectorised over leading axes. Angles in radians unless the name says ``_deg``.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..core.errors import InputError


def rot_x(a: np.ndarray) -> np.ndarray:
    """Rotation about x by ``a`` (rad), (..., 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(a: np.ndarray) -> np.ndarray:
    """Rotation about y by ``a`` (rad), (..., 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(a: np.ndarray) -> np.ndarray:
    """Rotation about z by ``a`` (rad), (..., 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def R_body_to_ned_from_euler(yaw_rad, pitch_rad, roll_rad) -> np.ndarray:
    """ZYX Euler angles (heading, pitch, roll) -> rotation matrices (..., 3, 3) taking body FRD to NED."""
    yaw, pitch, roll = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (yaw_rad, pitch_rad, roll_rad)))
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def euler_from_R(R_body_to_ned: np.ndarray) -> np.ndarray:
    """(yaw, pitch, roll) in rad from rotation matrices (..., 3, 3), ZYX convention."""
    R = R_body_to_ned
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1, 1))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return np.stack([yaw, pitch, roll], -1)


def matrix_from_quaternion_wxyz(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) as (w, x, y, z), normalised here.

    A zero quaternion has no rotation: its matrix is NaN (flagged downstream), never a silent identity."""
    a = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(a, axis=-1, keepdims=True)
    u = np.divide(a, norm, out=np.full_like(a, np.nan), where=norm > 0)
    w, x, y, z = u[..., 0], u[..., 1], u[..., 2], u[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def as_rotation_matrix(attitude) -> np.ndarray:
    """R_body_to_ned (..., 3, 3) from a scipy Rotation, (..., 4) quaternions (w, x, y, z) or (..., 3, 3) matrices."""
    if hasattr(attitude, "as_matrix") and callable(attitude.as_matrix):  # scipy.spatial.transform.Rotation
        return np.asarray(attitude.as_matrix(), dtype=np.float64)
    a = np.asarray(attitude, dtype=np.float64)
    if a.shape[-2:] == (3, 3):
        return a
    if a.shape[-1] == 4:
        return matrix_from_quaternion_wxyz(a)
    raise InputError("attitude must be a scipy Rotation, quaternions (..., 4) as w, x, y, z, or rotation matrices "
                     f"(..., 3, 3) body->NED; got shape {a.shape}")


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Uniformly distributed rotation matrices (from random unit quaternions)."""
    R = matrix_from_quaternion_wxyz(rng.normal(size=(1 if n is None else n, 4)))
    return R[0] if n is None else R


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices [v]x (..., 3, 3): ``skew(v) @ u == cross(v, u)``."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


#: below this squared angle (rad^2) the Rodrigues coefficients use their series to th^4 (relative error < th^6/5040)
_SERIES_TH2 = 1e-4


def rodrigues_coefficients(theta_sq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a = sin(th)/th`` and ``b = (1 - cos(th))/th^2`` from ``th^2``, exact to rounding also near zero.

    ``R = I + a K + b K^2`` with ``K = skew(v)``, ``th = |v|`` (Rodrigues' formula)."""
    th2 = np.asarray(theta_sq, dtype=np.float64)
    if float(th2.max(initial=0.0)) < _SERIES_TH2:  # all small (the usual per-sample update): no trigonometry
        return 1 - th2 / 6 * (1 - th2 / 20), 0.5 - th2 / 24 * (1 - th2 / 30)
    small = th2 < _SERIES_TH2
    th = np.sqrt(np.where(small, 1.0, th2))
    a = np.where(small, 1 - th2 / 6 * (1 - th2 / 20), np.sin(th) / th)
    b = np.where(small, 0.5 - th2 / 24 * (1 - th2 / 30), (1 - np.cos(th)) / (th * th))
    return a, b


def matrix_from_rotation_vector(v: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from rotation vectors (..., 3) (axis times angle in rad)."""
    v = np.asarray(v, dtype=np.float64)
    a, b = rodrigues_coefficients(np.einsum("...i,...i->...", v, v))
    K = skew(v)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def rotation_vector_from_matrix(R: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) (axis times angle in rad, angle 0..pi) of a rotation matrix (3, 3): the inverse of
    ``matrix_from_rotation_vector``, as scipy's ``Rotation.as_rotvec`` (numpy only: no scipy.spatial start-up).

    The skew part is 2 sin(th) times the axis and trace - 1 is 2 cos(th), so ``atan2`` gives the angle accurately
    at every angle; within ~1e-7 rad of pi, where the skew part vanishes, the axis comes from ``(R + I) / 2 = a a^T``
    instead (its sign then does not matter: a rotation by pi about a and about -a is the same)."""
    R = np.asarray(R, dtype=np.float64)
    skew_part = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s2 = float(np.sqrt(skew_part @ skew_part))
    c2 = float(np.trace(R) - 1.0)
    theta = float(np.arctan2(s2, c2))
    if s2 > 1e-7 or c2 > 0:
        return skew_part * (theta / s2) if s2 > 0 else 0.5 * skew_part
    aat = (R + R.T) / 4.0 + np.eye(3) / 2.0
    k = int(np.argmax(np.diag(aat)))
    axis = aat[:, k] / np.sqrt(aat[k, k])
    if skew_part @ axis < 0:
        axis = -axis
    return theta * axis


def small_rotation(rng: np.random.Generator, angle_deg: float) -> np.ndarray:
    """A rotation by ``angle_deg`` about a random axis."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return matrix_from_rotation_vector(np.radians(angle_deg) * axis)


def polar_decomposition(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``W = R S`` with R orthogonal (a rotation when det W > 0) and S symmetric positive semi-definite."""
    u, sigma, vt = np.linalg.svd(np.asarray(w, dtype=np.float64))
    return u @ vt, (vt.T * sigma) @ vt


def rotation_angle_deg(R: np.ndarray) -> np.ndarray | float:
    """Angle (deg, 0..180) of rotation matrices (..., 3, 3): atan2 of twice its sine (the skew part) and twice its
    cosine (trace - 1), accurate also near 0 deg, where ``arccos`` loses ~1e-6 deg."""
    R = np.asarray(R, dtype=np.float64)
    skew_part = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    angle = np.degrees(np.arctan2(np.linalg.norm(skew_part, axis=-1), np.trace(R, axis1=-2, axis2=-1) - 1.0))
    return float(angle) if np.ndim(angle) == 0 else angle


def polar_rotation_deg(w: np.ndarray) -> float:
    """Angle (deg) of the rotation R in the polar decomposition ``W = R S`` (what a symmetric fit cannot see)."""
    return float(rotation_angle_deg(polar_decomposition(w)[0]))


def signed_permutations(det: int) -> list[np.ndarray]:
    """The 24 signed permutation matrices of determinant ``det`` (+1: the right-angle rotations, every autopilot
    right-angle mounting; -1: the mirrors, two axes swapped or one negated), ``m[i, perm[i]] = signs[i]``, in the
    order of ``itertools.permutations`` then ``itertools.product((1, -1))`` (callers break ties by it)."""
    if det not in (1, -1):
        raise ValueError(f"det must be 1 or -1, not {det!r}")
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if round(np.linalg.det(m)) == det:
                out.append(m)
    return out


__all__ = ["rot_x", "rot_y", "rot_z", "R_body_to_ned_from_euler", "euler_from_R", "matrix_from_quaternion_wxyz",
           "as_rotation_matrix", "random_rotation", "skew", "rodrigues_coefficients", "matrix_from_rotation_vector",
           "small_rotation", "polar_decomposition", "rotation_angle_deg", "polar_rotation_deg",
           "signed_permutations"]
