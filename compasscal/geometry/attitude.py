"""Angles of an attitude: wrapping, pitch/roll and tilt from gravity, gravity directions from specific force.

Specific force at rest ``f = R_body_to_ned^T (0, 0, -g)``: level reads (0, 0, -g), the body's "down" is ``-f/|f|``.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError


def wrap360(angle_deg: np.ndarray | float) -> np.ndarray:
    """Angles in [0, 360). (``np.mod(-1e-17, 360)`` is 360.0 in floating point; that is folded to 0.)"""
    a = np.mod(np.asarray(angle_deg, dtype=np.float64), 360.0)
    return np.where(a >= 360.0, 0.0, a)


def wrap180(angle_deg: np.ndarray | float) -> np.ndarray:
    """Angle differences in [-180, 180)."""
    return wrap360(np.asarray(angle_deg, dtype=np.float64) + 180.0) - 180.0


def pitch_roll_from_accel(accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pitch and roll (deg) from specific force in FRD (at rest ``f = R^T (0, 0, -g)``, level reads (0, 0, -g)).

    ``theta = atan2(fx, hypot(fy, fz))`` in [-90, 90], ``phi = atan2(-fy, -fz)`` in (-180, 180]. The unit of
    ``accel`` does not matter. Only valid while the sensor is not accelerating (quasi-static).
    """
    f = np.asarray(accel, dtype=np.float64)
    if f.shape[-1] != 3:
        raise InputError(f"accelerometer samples must have 3 columns, got shape {f.shape}")
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    pitch = np.degrees(np.arctan2(fx, np.hypot(fy, fz)))
    roll = np.degrees(np.arctan2(-fy, -fz))
    return pitch, roll


def tilt_from_pitch_roll_deg(pitch_deg, roll_deg) -> np.ndarray:
    """Angle (deg) between the body z axis and down for a pitch and roll: ``arccos(cos(theta) cos(phi))``."""
    c = np.cos(np.radians(pitch_deg)) * np.cos(np.radians(roll_deg))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def tilt_deg_about(down: np.ndarray, axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Angle (deg) of each direction (N, 3) from ``axis`` (default the body z axis: the tilt from level)."""
    down = np.asarray(down, dtype=np.float64)
    axis = np.asarray(axis, dtype=np.float64)
    u = down / np.linalg.norm(down, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(u @ (axis / np.linalg.norm(axis)), -1.0, 1.0)))


def down_from_specific_force(accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit 'down' vectors ``-f/|f|`` (N, 3) and the mask of rows that have one (finite, non-zero accel).

    Rows without one are zero (not NaN), so that callers can multiply by the mask without NaN propagation."""
    accel = np.asarray(accel, dtype=np.float64)
    with np.errstate(invalid="ignore", over="ignore"):
        norm = np.sqrt(np.einsum("ij,ij->i", accel, accel))  # NaN / inf for rows with a NaN / inf component
        ok = np.isfinite(norm) & (norm > 0)
        down = np.zeros_like(accel)
        np.divide(accel, -norm[:, None], out=down, where=ok[:, None])
    return down, ok


def level_frame_from_down(down: np.ndarray) -> np.ndarray:
    """Rows: horizontal x (body x projected on the horizontal), horizontal y, down -- for one down vector (3,)."""
    down = np.asarray(down, dtype=np.float64)
    down = down / np.linalg.norm(down)
    x = np.array([1.0, 0.0, 0.0]) - down[0] * down
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(down, x), down])


def robust_relative_spread(norms: np.ndarray) -> float:
    """MAD-based relative spread (1-sigma) of magnitudes: ``1.4826 median|n - median n| / median n``."""
    med = float(np.median(norms))
    if not med > 0:
        return float("nan")
    return 1.4826 * float(np.median(np.abs(norms - med))) / med


__all__ = ["wrap360", "wrap180", "pitch_roll_from_accel", "tilt_from_pitch_roll_deg", "tilt_deg_about",
           "down_from_specific_force", "level_frame_from_down", "robust_relative_spread"]
