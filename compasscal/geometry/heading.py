"""Tilt-compensated magnetic and true heading (paper eqs. 1-4, with the misprints of eqs. 2 and 3 corrected).

Conventions (explicit, as in ``scipy.spatial.transform.Rotation``): body axes FRD (x forward, y right, z down),
navigation frame NED, attitude ``R_body_to_ned = Rz(psi) Ry(theta) Rx(phi)`` (heading psi clockwise from north,
pitch theta nose up, roll phi right wing down), ``v_ned = R_body_to_ned @ v_body``. Sensors in other axes are mapped
to FRD first (``compasscal.data.axes``).

Because ``b_body = R^T b_ned``, the field in the *level frame* (heading-aligned, horizontal) is
``b_level = Ry(theta) Rx(phi) b_body = Rz(psi)^T b_ned = (H cos(psi_m), -H sin(psi_m), Z)``, so the magnetic heading
is ``psi_m = atan2(-b_level_y, b_level_x)``. Written out this is the corrected eq. (3)::

    psi = atan2(Hz sin(phi) - Hy cos(phi), Hx cos(theta) + Hy sin(theta) sin(phi) + Hz sin(theta) cos(phi))

The paper prints ``Ry Rx`` (its eq. 2) with element (2,2) ``cos phi + sin phi sin theta`` (is ``cos phi``) and eq. (3)
with ``Hx sin phi`` in the numerator (is ``Hz sin phi``), ``Hy sin theta cos phi`` in the denominator (is
``Hy sin theta sin phi``) and ``arctan`` of the ratio (loses the quadrant; is ``atan2``). Its eq. (1)
``arctan(Hy/Hx)`` measures the angle counter-clockwise for a y-right frame; the clockwise heading that eq. (3)
computes needs ``atan2(-Hy, Hx)``.

The per-recording table (``compute_heading``: tilt source, site and date, true heading, disturbance flags) is
``compasscal.heading.table``; this module is the maths. Every function is vectorised over leading axes and returns degrees in [0, 360). Where a heading cannot be trusted
(pitch near +-90 deg, a horizontal field too weak to point, no gravity reading, non-finite input) it is still
returned and flagged in ``unreliable`` -- never a crash or an unannounced NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ..core.errors import InputError
from .attitude import pitch_roll_from_accel, wrap180, wrap360
from .rotations import as_rotation_matrix
from ..core.units import STANDARD_GRAVITY_MPS2

FloatArray = npt.NDArray[np.float64]

#: |pitch| above which heading is flagged: roll, and so the heading, is ill-defined at +-90 deg and the heading's
#: sensitivity to a pitch/roll error grows like tan(pitch) (29x at 88 deg).
GIMBAL_LIMIT_DEG = 88.0
#: the horizontal field must be at least this fraction of |b| to define a direction (|dip| < ~87 deg).
MIN_HORIZONTAL_FRACTION = 0.05


@dataclass(frozen=True)
class HeadingResult:
    """Per-sample magnetic heading with the tilt it was computed with."""

    #: magnetic heading, degrees clockwise from magnetic north, [0, 360)
    heading_deg: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    #: the field in the level frame (x along the heading, y to its right, z down), same units as the input
    field_level: np.ndarray
    #: |pitch| > gimbal limit: heading ill-defined
    gimbal: np.ndarray
    #: gimbal, or horizontal field too weak, or no valid tilt / non-finite input
    unreliable: np.ndarray




def level_from_body_matrix(pitch_deg, roll_deg) -> np.ndarray:
    """``Ry(theta) Rx(phi)``, (..., 3, 3): body FRD -> level frame (the corrected eq. 2; its (2,2) is cos(phi))."""
    th, ph = np.radians(np.asarray(pitch_deg, dtype=np.float64)), np.radians(np.asarray(roll_deg, dtype=np.float64))
    th, ph = np.broadcast_arrays(th, ph)
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ph), np.sin(ph)
    z = np.zeros_like(th)
    return np.stack([np.stack([ct, st * sp, st * cp], -1),
                     np.stack([z, cp, -sp], -1),
                     np.stack([-st, ct * sp, ct * cp], -1)], -2)


# ---------------------------------------------------------------------------------------------------- heading
def level_heading(field_level: np.ndarray) -> np.ndarray:
    """Eq. (1) for a level compass: heading (deg, [0, 360)) from a field already in the level frame (FRD axes).

    ``atan2(-Hy, Hx)``: clockwise from magnetic north with y to the right (the paper's ``arctan(Hy/Hx)`` would be
    counter-clockwise and quadrant-blind).
    """
    b = np.asarray(field_level, dtype=np.float64)
    return wrap360(np.degrees(np.arctan2(-b[..., 1], b[..., 0])))


def tilt_compensated_heading(field_body: np.ndarray, pitch_deg, roll_deg, *,
                             gimbal_limit_deg: float = GIMBAL_LIMIT_DEG,
                             min_horizontal_fraction: float = MIN_HORIZONTAL_FRACTION) -> HeadingResult:
    """Magnetic heading from a calibrated body-frame field (FRD, (..., 3)) and pitch/roll in degrees (eq. 3)."""
    b = np.asarray(field_body, dtype=np.float64)
    if b.shape[-1] != 3:
        raise InputError(f"field samples must have 3 columns, got shape {b.shape}")
    pitch = np.asarray(pitch_deg, dtype=np.float64)
    roll = np.asarray(roll_deg, dtype=np.float64)
    M = level_from_body_matrix(pitch, roll)
    b_level = np.einsum("...ij,...j->...i", M, b)
    heading = level_heading(b_level)
    pitch, roll = np.broadcast_arrays(pitch, roll)
    pitch = np.broadcast_to(pitch, heading.shape)
    roll = np.broadcast_to(roll, heading.shape)
    # cos(pitch) rather than |pitch| so that a pitch outside [-90, 90] (from a rotation) is judged the same way
    gimbal = np.abs(np.cos(np.radians(pitch))) < math.cos(math.radians(gimbal_limit_deg))
    horizontal = np.hypot(b_level[..., 0], b_level[..., 1])
    total = np.linalg.norm(b, axis=-1)
    with np.errstate(invalid="ignore"):
        weak = ~(horizontal >= min_horizontal_fraction * total) | ~(total > 0)
    finite = np.isfinite(heading) & np.isfinite(pitch) & np.isfinite(roll)
    unreliable = gimbal | weak | ~finite
    return HeadingResult(heading_deg=heading, pitch_deg=np.array(pitch), roll_deg=np.array(roll),
                         field_level=b_level, gimbal=np.asarray(gimbal), unreliable=np.asarray(unreliable))


def heading_from_accel(field_body: np.ndarray, accel: np.ndarray, *, gimbal_limit_deg: float = GIMBAL_LIMIT_DEG,
                       accel_tolerance_pct: float | None = None,
                       gravity: float = STANDARD_GRAVITY_MPS2) -> HeadingResult:
    """Heading with pitch/roll from the accelerometer (specific force, FRD).

    Samples with no usable gravity (|f| ~ 0 or non-finite) are flagged unreliable. With ``accel_tolerance_pct``
    (accel in m/s^2), samples whose |f| differs from ``gravity`` by more are flagged too: they accelerate, so the
    accelerometer is not measuring tilt.
    """
    f = np.asarray(accel, dtype=np.float64)
    pitch, roll = pitch_roll_from_accel(f)
    res = tilt_compensated_heading(field_body, pitch, roll, gimbal_limit_deg=gimbal_limit_deg)
    norm = np.linalg.norm(f, axis=-1)
    with np.errstate(invalid="ignore"):
        bad = ~(norm > 1e-9 * max(gravity, 1.0))
        if accel_tolerance_pct is not None:
            bad = bad | ~(np.abs(norm / gravity - 1.0) <= accel_tolerance_pct / 100.0)
    return HeadingResult(heading_deg=res.heading_deg, pitch_deg=res.pitch_deg, roll_deg=res.roll_deg,
                         field_level=res.field_level, gimbal=res.gimbal, unreliable=res.unreliable | bad)


def heading_from_rotation(field_body: np.ndarray, attitude: Any, *,
                          gimbal_limit_deg: float = GIMBAL_LIMIT_DEG) -> HeadingResult:
    """Heading of the field projected with an attitude's pitch and roll (its yaw is not used).

    ``attitude``: ``scipy.spatial.transform.Rotation`` taking body to NED (``R.apply(v_body) = v_ned``), quaternions
    (..., 4) as (w, x, y, z) of the same rotation, or matrices R_body_to_ned (..., 3, 3). The level frame needs only
    the third row of R (``(-sin theta, cos theta sin phi, cos theta cos phi)``, the body's view of "down").
    """
    R = as_rotation_matrix(attitude)
    down = R[..., 2, :]
    pitch = np.degrees(np.arctan2(-down[..., 0], np.hypot(down[..., 1], down[..., 2])))
    roll = np.degrees(np.arctan2(down[..., 1], down[..., 2]))
    return tilt_compensated_heading(field_body, pitch, roll, gimbal_limit_deg=gimbal_limit_deg)


def true_heading(magnetic_deg, declination_deg) -> np.ndarray:
    """Eq. (4): true heading = magnetic heading + declination (east-positive), degrees in [0, 360)."""
    return wrap360(np.asarray(magnetic_deg, dtype=np.float64) + np.asarray(declination_deg, dtype=np.float64))


def measured_dip_deg(field_body: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Angle of the field below the horizontal (deg, positive down), from field and specific force (same frame).

    The body's "down" is ``-f/|f|``; ``atan2(b.down, |b x down|)`` stays accurate near +-90 deg. The dip does not
    depend on heading or tilt, so its deviation from the model's inclination shows a disturbed field (or a
    magnetometer/accelerometer misalignment or sign error).
    """
    b = np.asarray(field_body, dtype=np.float64)
    f = np.asarray(accel, dtype=np.float64)
    norm = np.linalg.norm(f, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        down = -f / norm
    along = np.sum(b * down, axis=-1)
    across = np.linalg.norm(np.cross(b, down), axis=-1)
    return np.degrees(np.arctan2(along, across))


@dataclass(frozen=True)
class CalibratedHeading:
    """Heading from calibrated readings (what ``Calibration.heading`` returns), per sample."""

    #: magnetic heading, degrees clockwise from magnetic north, [0, 360)
    heading_mag_deg: FloatArray
    #: true heading (magnetic + declination), [0, 360); None without a declination
    heading_true_deg: FloatArray | None
    #: declination used (deg, east positive), given or from the field model; None when unknown
    declination_deg: float | None
    #: pitch and roll used (deg): from the accelerometer, or 0 when there is none (``level_assumed``)
    pitch_deg: FloatArray
    roll_deg: FloatArray
    #: the calibrated field in body FRD axes, in the calibration's units
    field_body: FloatArray
    #: pitch near +-90 deg, horizontal field too weak, no usable gravity, or non-finite input
    unreliable: npt.NDArray[np.bool_]
    level_assumed: bool

    def __len__(self) -> int:
        return int(self.heading_mag_deg.shape[0]) if self.heading_mag_deg.ndim else 1


def calibrated_heading(field_body: np.ndarray, accel: np.ndarray | None = None, *,
                       declination_deg: float | None = None,
                       gimbal_limit_deg: float = GIMBAL_LIMIT_DEG) -> CalibratedHeading:
    """Magnetic (and with a declination, true) heading of a calibrated body-frame field; tilt from ``accel``
    (specific force, FRD), or level when it is None."""
    b = np.asarray(field_body, dtype=np.float64)
    if accel is None:
        res = tilt_compensated_heading(b, np.zeros(b.shape[:-1]), np.zeros(b.shape[:-1]),
                                       gimbal_limit_deg=gimbal_limit_deg)
    else:
        f = np.asarray(accel, dtype=np.float64)
        if f.shape != b.shape:
            raise InputError(f"accel must have the shape of mag {b.shape}, got {f.shape}")
        res = heading_from_accel(b, f, gimbal_limit_deg=gimbal_limit_deg)
    true = None if declination_deg is None else true_heading(res.heading_deg, declination_deg)
    return CalibratedHeading(heading_mag_deg=res.heading_deg, heading_true_deg=true,
                             declination_deg=None if declination_deg is None else float(declination_deg),
                             pitch_deg=res.pitch_deg, roll_deg=res.roll_deg, field_body=b,
                             unreliable=res.unreliable, level_assumed=accel is None)


__all__ = ["HeadingResult", "CalibratedHeading", "calibrated_heading", "pitch_roll_from_accel",
           "level_from_body_matrix", "level_heading", "tilt_compensated_heading", "heading_from_accel", "heading_from_rotation", "true_heading",
           "measured_dip_deg", "wrap360", "wrap180"]
