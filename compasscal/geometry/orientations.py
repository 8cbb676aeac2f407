"""Sensor orientations as the autopilots name them, and what a fitted calibration matrix says about its rotation.

Layer 0 (geometry): the pipeline, the summary and the exporters all use it.

The autopilots share one enum of sensor rotations, MAVLink's ``MAV_SENSOR_ORIENTATION``:

* ArduPilot ``libraries/AP_Math/rotations.h`` ``enum Rotation`` (COMPASS_ORIENTn, AHRS_ORIENTATION): 0..40 as MAVLink,
  41 PITCH_7, 42 ROLL_45, 43 ROLL_315 (newer firmware only), 100 the old custom rotation (converted on boot), 101/102
  ROTATION_CUSTOM_1/2 (firmware with ``AP_CustomRotations``, whose parameters hold CUST_ROT_ENABLE and
  CUST_ROTn_ROLL/PITCH/YAW, ``m.from_euler(roll, pitch, yaw)``; not ArduPlane 4.2.3, whose log has the older
  COMPASS_CUS_ROLL/PIT/YAW and no CUST_ROT_ENABLE).
* PX4 ``src/lib/conversion/rotation.h`` ``enum Rotation`` (CAL_MAGn_ROT, SENS_BOARD_ROT): 0..40 as MAVLink since
  PX4 1.12 (PR #15784 synced it and dropped PX4's own 41..47), 100 ROTATION_CUSTOM with CAL_MAGn_ROLL/PITCH/YAW in
  degrees since PX4 1.15 (PR #22000, ``Dcmf(Eulerf(roll, pitch, yaw))``).

Each entry NAME_a_..._c is the matrix ``Rz(yaw) Ry(pitch) Rx(roll)`` of its angles (ArduPilot's
``Vector3::rotate`` switch and PX4's ``get_rot_matrix`` = ``Dcmf(Eulerf(rot_lookup[rot]))`` agree), mapping a
vector in the sensor's axes to the body's: ``v_body = M v_sensor``. Entry 38 (ROLL_90_PITCH_68_YAW_293, a
particular airframe's mount) is left out: ArduPilot applies it as a hand-written matrix that is not orthonormal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .rotations import R_body_to_ned_from_euler, polar_decomposition, rotation_angle_deg

__all__ = ["Orientation", "ORIENTATIONS", "ARDUPILOT_EXTRA", "BY_VALUE", "BY_VALUE_ARDUPILOT", "CUSTOM_ARDUPILOT",
           "CUSTOM_PX4", "orientation_matrix",
           "nearest_orientation", "rotation_angle_deg", "rotation_heading_cost_deg", "rotation_heading_errors_deg", "MatrixRotation",
           "classify_matrix"]

#: (value, name, roll, pitch, yaw) of MAV_SENSOR_ORIENTATION 0..40 without 38, as both rotation.h files list them
_TABLE: tuple[tuple[int, str, int, int, int], ...] = (
    (0, "NONE", 0, 0, 0), (1, "YAW_45", 0, 0, 45), (2, "YAW_90", 0, 0, 90), (3, "YAW_135", 0, 0, 135),
    (4, "YAW_180", 0, 0, 180), (5, "YAW_225", 0, 0, 225), (6, "YAW_270", 0, 0, 270), (7, "YAW_315", 0, 0, 315),
    (8, "ROLL_180", 180, 0, 0), (9, "ROLL_180_YAW_45", 180, 0, 45), (10, "ROLL_180_YAW_90", 180, 0, 90),
    (11, "ROLL_180_YAW_135", 180, 0, 135), (12, "PITCH_180", 0, 180, 0), (13, "ROLL_180_YAW_225", 180, 0, 225),
    (14, "ROLL_180_YAW_270", 180, 0, 270), (15, "ROLL_180_YAW_315", 180, 0, 315), (16, "ROLL_90", 90, 0, 0),
    (17, "ROLL_90_YAW_45", 90, 0, 45), (18, "ROLL_90_YAW_90", 90, 0, 90), (19, "ROLL_90_YAW_135", 90, 0, 135),
    (20, "ROLL_270", 270, 0, 0), (21, "ROLL_270_YAW_45", 270, 0, 45), (22, "ROLL_270_YAW_90", 270, 0, 90),
    (23, "ROLL_270_YAW_135", 270, 0, 135), (24, "PITCH_90", 0, 90, 0), (25, "PITCH_270", 0, 270, 0),
    (26, "PITCH_180_YAW_90", 0, 180, 90), (27, "PITCH_180_YAW_270", 0, 180, 270), (28, "ROLL_90_PITCH_90", 90, 90, 0),
    (29, "ROLL_180_PITCH_90", 180, 90, 0), (30, "ROLL_270_PITCH_90", 270, 90, 0),
    (31, "ROLL_90_PITCH_180", 90, 180, 0), (32, "ROLL_270_PITCH_180", 270, 180, 0),
    (33, "ROLL_90_PITCH_270", 90, 270, 0), (34, "ROLL_180_PITCH_270", 180, 270, 0),
    (35, "ROLL_270_PITCH_270", 270, 270, 0), (36, "ROLL_90_PITCH_180_YAW_90", 90, 180, 90),
    (37, "ROLL_90_YAW_270", 90, 0, 270), (39, "PITCH_315", 0, 315, 0), (40, "ROLL_90_PITCH_315", 90, 315, 0),
)

#: the value that selects a custom (Euler-angle) rotation: ArduPilot ROTATION_CUSTOM_1 (CUST_ROT1_*), PX4
#: ROTATION_CUSTOM (CAL_MAGn_ROLL/PITCH/YAW)
CUSTOM_ARDUPILOT = 101
CUSTOM_PX4 = 100


def orientation_matrix(roll_deg: float, pitch_deg: float, yaw_deg: float, dtype=np.float64) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (both autopilots' ``from_euler``), computed in ``dtype`` (float32 = the
    firmware's own arithmetic on its float parameters)."""
    m = R_body_to_ned_from_euler(*np.radians([yaw_deg, pitch_deg, roll_deg]))
    return m.astype(dtype)


@dataclass(frozen=True)
class Orientation:
    """One entry of the shared rotation enum."""

    value: int
    name: str
    roll_deg: float
    pitch_deg: float
    yaw_deg: float

    @property
    def matrix(self) -> np.ndarray:
        return orientation_matrix(self.roll_deg, self.pitch_deg, self.yaw_deg)

    @property
    def label(self) -> str:
        return f"{self.value} ROTATION_{self.name}"


ORIENTATIONS: tuple[Orientation, ...] = tuple(Orientation(v, n, r, p, y) for v, n, r, p, y in _TABLE)
#: ArduPilot's own entries beyond MAVLink's (rotations.h; newer firmware only, PX4 has none): read from a log's
#: COMPASS_ORIENTn, never chosen as the nearest orientation
ARDUPILOT_EXTRA: tuple[Orientation, ...] = (Orientation(41, "PITCH_7", 0, 7, 0), Orientation(42, "ROLL_45", 45, 0, 0),
                                            Orientation(43, "ROLL_315", 315, 0, 0))
#: value -> entry: the shared enum (PX4's CAL_MAGn_ROT / SENS_BOARD_ROT take these), and with ArduPilot's own
BY_VALUE: dict[int, Orientation] = {o.value: o for o in ORIENTATIONS}
BY_VALUE_ARDUPILOT: dict[int, Orientation] = {**BY_VALUE, **{o.value: o for o in ARDUPILOT_EXTRA}}
_MATRICES = np.stack([o.matrix for o in ORIENTATIONS])


def nearest_orientation(r: np.ndarray) -> tuple[Orientation, float]:
    """The enum entry closest to the rotation ``r`` (sensor -> body) and the angle (deg) between them."""
    # angle of M^T r for every entry at once: trace(M^T r) = sum(M * r)
    cos = np.clip((np.einsum("kij,ij->k", _MATRICES, r) - 1.0) / 2.0, -1.0, 1.0)
    k = int(np.argmax(cos))
    return ORIENTATIONS[k], float(rotation_angle_deg(_MATRICES[k].T @ r))


def rotation_heading_cost_deg(error: np.ndarray, dip_deg: float, n_yaw: int = 3600) -> float:
    """Worst heading change (deg) over every yaw at level flight when the body-frame field c is replaced by
    ``error @ c`` (``rotation_heading_errors_deg``)."""
    return float(np.max(np.abs(rotation_heading_errors_deg(error, dip_deg, n_yaw))))


def rotation_heading_errors_deg(error: np.ndarray, dip_deg: float, n_yaw: int = 3600) -> np.ndarray:
    """The heading change (deg) at each of ``n_yaw`` evenly spaced yaws at level flight when the body-frame field c
    is replaced by ``error @ c``: a fixed function of heading (its worst and RMS over yaw are what a dropped rotation
    costs). At level with yaw psi, c = Rz(psi)^T b with b = (cos dip, 0, sin dip) (magnetic NED, unit
    strength); the heading of a level FRD vector v is atan2(-v_y, v_x). Vectorised over yaw."""
    psi = np.linspace(0.0, 2 * math.pi, n_yaw, endpoint=False)
    dip = math.radians(dip_deg)
    c = np.stack([math.cos(dip) * np.cos(psi), -math.cos(dip) * np.sin(psi), np.full_like(psi, math.sin(dip))],
                 axis=1)
    v = c @ np.asarray(error, dtype=np.float64).T
    err = np.arctan2(-v[:, 1], v[:, 0]) - np.arctan2(-c[:, 1], c[:, 0])
    err = (err + math.pi) % (2 * math.pi) - math.pi
    return np.degrees(err)


@dataclass(frozen=True)
class MatrixRotation:
    """What the orthogonal factor of a calibration matrix W says (polar decomposition W = Q S)."""

    reflection: bool              # det W < 0: Q mirrors an axis -- an axis-convention mistake, not a mounting
    rotation: np.ndarray          # Q when proper, else Q with the best single axis flipped back (see mirrored_axis)
    angle_deg: float              # angle of ``rotation``
    nearest: Orientation          # enum entry nearest ``rotation``
    residual_deg: float           # angle between ``rotation`` and ``nearest``
    mirrored_axis: str | None     # for a reflection: the magnetometer axis ("x", "y", "z") whose flip leaves
                                  # the rotation nearest an orientation of the enum

    def describe(self) -> str:
        """One line for the summary and the warnings."""
        if self.reflection:
            return ("the calibration matrix mirrors an axis (determinant < 0): the magnetometer's axis mapping is "
                    "left-handed against the accelerometer's (its " + str(self.mirrored_axis) + " axis looks "
                    "reversed); fix the mapping with --axes / --accel-axes and recalibrate -- no mounting rotation "
                    "or autopilot orientation can express a mirror")
        return (f"mounting rotation {self.angle_deg:.1f} deg; nearest autopilot orientation "
                f"{self.nearest.label} ({self.residual_deg:.2f} deg from it)")


def classify_matrix(w: np.ndarray) -> MatrixRotation:
    """The rotation a fitted W holds (sensor -> accelerometer/body axes), the autopilot orientation nearest it, and
    whether it is a reflection instead (a mirrored axis: det W < 0), naming the axis that looks reversed."""
    w = np.asarray(w, dtype=np.float64).reshape(3, 3)
    q, _ = polar_decomposition(w)
    reflection = bool(np.linalg.det(q) < 0)
    if reflection:
        # q = P F with F a mirror: try each single-axis flip of the sensor axes, keep the one nearest an enum entry
        best = None
        for k in range(3):
            flip = np.eye(3)
            flip[k, k] = -1.0
            proper = q @ flip
            entry, resid = nearest_orientation(proper)
            if best is None or resid < best[2]:
                best = (proper, entry, resid, flip)
        assert best is not None  # three flips were tried
        proper, entry, resid, flip = best
        axis = "xyz"[int(np.argmin(np.diag(flip)))]
        return MatrixRotation(True, proper, float(rotation_angle_deg(proper)), entry, resid, axis)
    entry, resid = nearest_orientation(q)
    return MatrixRotation(False, q, float(rotation_angle_deg(q)), entry, resid, None)
