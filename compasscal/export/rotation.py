"""The rotation an autopilot export carries: the calibration's mounting rotation as the firmware can express it.

compasscal's ``W = R S`` (polar decomposition) holds the rotation R from the magnetometer's axes to the
accelerometer's, which compasscal takes as the vehicle's body axes (FRD). The autopilots rotate a compass with an
entry of the shared rotation enum (``compasscal.geometry.orientations``) or, in newer firmware, with custom Euler angles:

* ``auto`` (default): ``enum`` where the nearest entry's figure as written (``written_error``: its drop with the
  calibration's own predicted error) is within ``max_heading_error_deg``, or where the calibration's own error is
  above it already (custom angles cannot cure that: the export is refused either way), else ``custom`` where the
  calibration's log shows its firmware has custom angles and a custom slot is free
  (``compasscal.export.firmware_input.resolve_rotation``, deciding by ``core.firmware.auto_writes_entry`` alone):
  an enum entry loads at once, ArduPilot's CUST_ROTn_* only after CUST_ROT_ENABLE = 1 and a reboot. Flight counts
  the default export's drop (``flight.rotation_left.export_left``) by that same rule on that same figure.
* ``enum``: the nearest enum entry E. What it cannot express, the rotation ``E R^T``, is dropped; its
  worst heading error at level is computed and, with the calibration's own predicted error (``written_error``: in
  quadrature, the lag part apart), judged.
* The rule (``form.judge_written``): --max-heading-error judges what the firmware applies, that figure, whether or
  not anything is dropped: above the limit nothing is written (exit 3). ``allow_rotation_loss`` waives a drop's
  part (its cost stated in the file and as a warning), never the calibration's own error: a calibration accepted
  at a higher limit (``calibrate --max-heading-error 5``) is refused at the default, naming its error and the
  limit to export it at (``PredictedErrorRefused``), for the firmware would apply that error.
* ``custom``: the exact rotation as roll/pitch/yaw (ArduPilot with AP_CustomRotations: COMPASS_ORIENTn = 101 and
  CUST_ROT1_*; older ArduPilot, ArduPlane 4.2.3 among them: COMPASS_ORIENTn = 100 and COMPASS_CUS_ROLL/PIT/YAW; PX4
  1.15+: CAL_MAGn_ROT = 100 and CAL_MAGn_ROLL/PITCH/YAW), rounded to float32 like the parameters.
* a calibration in the ``sensor`` frame (magnetometer only) determines no rotation: the orientation parameter is
  left as it is (``keep``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.errors import ExportError
# ROTATION_TOL_DEG: export.px4 imports it from here
from ..core.firmware import (DEFAULT_EXPORT_PART, ROTATION_PART_FROM, ROTATION_TOL_DEG, nearest_entry,  # noqa: F401
                             rotation_loss)
from ..data.calibration import Calibration
from ..geometry.rotations import polar_decomposition as geometry_polar
from ..geometry.orientations import (Orientation, nearest_orientation, orientation_matrix, rotation_angle_deg,
                                     rotation_heading_errors_deg)
from ..quality.figures import judged_heading_error_deg

ROTATION_MODES = ("auto", "enum", "custom")


class RotationLossError(ExportError):
    """The firmware cannot express the calibration's rotation well enough: a refusal (exit 3), not bad input."""

    exit_code = 3


class PredictedErrorRefused(RotationLossError):
    """The calibration's own predicted heading error is above --max-heading-error: the firmware would apply that
    error whatever the file drops (``form.judge_written``). A RotationLossError, so that every caller handling the
    export's heading limit handles it (exit 3); ``needed_deg``: the lowest --max-heading-error it is written at."""

    def __init__(self, message: str, needed_deg: float) -> None:
        super().__init__(message)
        self.needed_deg = needed_deg


@dataclass(frozen=True)
class FirmwareRotation:
    """The rotation an export writes, and what it leaves out."""

    mode: str                                   # "keep", "enum" or "custom"
    fitted: np.ndarray                          # R of W = R S (sensor -> body)
    matrix: np.ndarray                          # the rotation the firmware will apply (identity for "keep")
    nearest: Orientation | None                 # enum entry nearest R (None for "keep")
    custom_rpy_deg: tuple[float, float, float] | None   # roll, pitch, yaw written for "custom" (float32 values)
    lost_deg: float                             # angle of matrix R^T: the rotation the file does not carry
    heading_cost_deg: float                     # worst heading error at level from that
    dip_deg: float
    fixed_reason: str = ""                      # for "keep": why the orientation parameter is not written

    @property
    def fitted_deg(self) -> float:
        return float(rotation_angle_deg(self.fitted))


def polar_decomposition(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``W = R S`` (``geometry.rotations.polar_decomposition``) with R a proper rotation; a mirrored W is refused."""
    r, s = geometry_polar(w)
    if np.linalg.det(r) < 0:
        raise ExportError("the calibration matrix has a negative determinant (a mirrored axis); fix the axis "
                          "mapping (--axes / --accel-axes) and recalibrate")
    return r, 0.5 * (s + s.T)


def custom_angles_deg(r: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (deg, float32 like the parameters) with ``Rz(yaw) Ry(pitch) Rx(roll) = r``."""
    yaw, pitch, roll = Rotation.from_matrix(r).as_euler("ZYX", degrees=True)
    return tuple(float(np.float32(a)) for a in (roll, pitch, yaw))  # type: ignore[return-value]


def plan_rotation(w: np.ndarray, rotatable: bool, mode: str, dip_deg: float,
                  fixed_reason: str = "") -> tuple[FirmwareRotation, np.ndarray]:
    """The rotation to write for calibration matrix ``w``, and the symmetric factor S of W = R S. When the rotation
    cannot be written (``rotatable`` false, because of ``fixed_reason``) it is kept out and its cost measured."""
    if mode not in ROTATION_MODES:
        raise ExportError(f"unknown --rotation {mode!r}; use one of {', '.join(ROTATION_MODES)}")
    if np.allclose(w, w.T, rtol=0.0, atol=1e-12 * max(1.0, float(np.max(np.abs(w))))):
        r, s = np.eye(3), 0.5 * (w + w.T)
    else:
        r, s = polar_decomposition(w)
    if not rotatable:   # the firmware applies none in its place: what is lost is r itself
        _, angle, cost = rotation_loss(np.eye(3), r, dip_deg)
        return FirmwareRotation("keep", r, np.eye(3), None, None, angle if cost else 0.0, cost, dip_deg,
                                fixed_reason), s
    if mode == "custom":   # else the nearest entry ("auto" unresolved, with no log to tell, as "enum")
        rpy = custom_angles_deg(r)
        applied = orientation_matrix(*rpy)
        nearest, _ = nearest_orientation(r)
        _, lost, cost = rotation_loss(applied, r, dip_deg)
    else:   # the firmware's body field = (E r^T) @ compasscal's (core.firmware.nearest_entry, which flight counts)
        rpy = None
        nearest, _, lost, cost = nearest_entry(r, dip_deg)
        applied = nearest.matrix
    return FirmwareRotation(mode, r, applied, nearest, rpy, lost, cost, dip_deg), s


def calibration_dip_deg(cal: Calibration) -> float | None:
    """The dip a rotation loss is costed at: the calibration's own, where it states one (None where not)."""
    q = cal.quality
    metadata = cal.metadata if isinstance(cal.metadata, dict) else {}
    # the fitted dip, else the one the prediction measured (a sensor-frame fit has no fitted dip, but its prediction
    # measured the recording's: BROAD ~69 deg, where DEFAULT_DIP_DEG's 60 understated a rotation loss 1.5x), else
    # what files of other versions named it (kept in the record's extra) or the metadata states
    predicted = q.predicted_heading_error_deg
    # the prediction's dip is the one it is stated at: measured, given (--dip-deg) or the assumed span's upper end
    stated = (q.dip_deg, None if predicted is None else predicted.dip_deg,
              None if predicted is None else predicted.dip_deg_assumed,
              q.extra.get("inclination_deg"), q.extra.get("dip_deg_assumed"),
              *(metadata.get(key) for key in ("dip_deg", "inclination_deg", "dip_deg_assumed")))
    for value in stated:
        if isinstance(value, (int, float)) and math.isfinite(value):
            return float(value)
    return None


def describe_loss(rot: FirmwareRotation, label: str) -> str:
    """What the file leaves out and what it costs."""
    if rot.mode == "keep":
        return (f"{label}: the calibration matrix holds a {rot.lost_deg:.3f} deg rotation that the orientation "
                f"parameter cannot carry ({rot.fixed_reason or 'no rotation was determined'}): exported its "
                f"symmetric part, which costs up to {rot.heading_cost_deg:.3f} deg of heading at level (dip "
                f"{rot.dip_deg:.0f} deg)")
    assert rot.nearest is not None  # every mode but "keep" has one
    return (f"{label}: the orientation {rot.nearest.label} nearest the calibration's {rot.fitted_deg:.2f} deg "
            f"mounting rotation leaves {rot.lost_deg:.3f} deg unexpressed, which costs up to "
            f"{rot.heading_cost_deg:.3f} deg of heading at level (dip {rot.dip_deg:.0f} deg)")


@dataclass(frozen=True)
class WrittenError:
    """The predicted heading error of what the firmware applies (level, 1 sigma, worst over yaw): the calibration's
    own stated figure with the error of the rotation the file drops (``written_error``)."""

    stated_deg: float | None    # the calibration's level figure as judged (without its lag part); None: it states none
    lag_deg: float              # the lag part left out of it (not judged, as calibrate and flight judge)
    loss_worst_deg: float       # the dropped rotation's heading error: worst over yaw at level ...
    loss_rms_deg: float         # ... and its RMS over yaw
    combined_deg: float         # what --max-heading-error judges
    combined_rms_deg: float     # the same with the loss's RMS over yaw in place of its worst
    counted_by_flight: bool = False   # a flight file's level already counted its export's drop (kept apart here)

    def describe(self) -> str:
        if self.stated_deg is None:
            return (f"the calibration states no predicted heading error, so only the dropped rotation is judged: "
                    f"up to {self.loss_worst_deg:.2f} deg (RMS over yaw {self.loss_rms_deg:.2f} deg)")
        lag = f", without its lag's {self.lag_deg:.2f} deg, not judged" if self.lag_deg else ""
        flight = (", the flight's own count of the export's drop taken out (the parameters' part)"
                  if self.counted_by_flight else "")
        return (f"predicted heading error as written {self.combined_deg:.2f} deg at level (1 sigma at the worst "
                f"heading; {self.combined_rms_deg:.2f} deg with the drop's RMS over yaw): the calibration's "
                f"{self.stated_deg:.2f} deg{lag}{flight}, and the dropped rotation's error, a fixed function of "
                f"heading, up to {self.loss_worst_deg:.2f} deg (RMS over yaw {self.loss_rms_deg:.2f} deg), in "
                "quadrature (at each heading a random error and a fixed one add as squares)")


def written_error(cal: Calibration, rot: FirmwareRotation) -> WrittenError:
    """What --max-heading-error judges of an export: at each heading the firmware's error is the calibration's random
    error (1 sigma s(psi), its worst over yaw the stated level figure, the lag part apart as ``quality.figures
    .judged_heading_error_deg`` leaves it) plus the dropped rotation's fixed error d(psi) (``rot``'s error rotation
    ``matrix fitted^T`` at level, ``rotation_heading_errors_deg``); its RMS there, sqrt(s^2 + d^2), is at most
    sqrt(max s^2 + max d^2): the figure judged. Nothing is counted twice: the stated figure holds no part of the drop
    (a flight file's ``level`` may: where flight marks its rotation part as the default export's drop,
    ``core.firmware.ROTATION_PART_FROM``, its ``level_from_parameters`` is taken with this export's drop, the flight's
    level kept as a floor where the export drops anything; a part from a rotation model the firmware cannot take, or
    unmarked, stays in the stated figure and the drop adds to it)."""
    return error_with_prediction(cal, rot.matrix @ rot.fitted.T if rot.heading_cost_deg > 0.0 else None,
                                 rot.dip_deg)


def error_with_prediction(cal: Calibration, error: np.ndarray | None, dip_deg: float) -> WrittenError:
    """``written_error`` for any fixed error rotation ``error`` (the firmware's body field = error @ the
    calibration's; None: none) at ``dip_deg``: the one rule an export judges a drop by (px4_compose's dropped
    off-diagonals can take it the same way)."""
    d = np.zeros(1) if error is None else rotation_heading_errors_deg(error, dip_deg)
    worst, rms = float(np.max(np.abs(d))), float(np.sqrt(np.mean(d ** 2)))
    pred = cal.quality.predicted_heading_error_deg
    level = None if pred is None else pred.level
    if pred is None or level is None or not math.isfinite(level):
        return WrittenError(None, 0.0, worst, rms, worst, rms)
    lag = pred.from_lag if pred.from_lag is not None and math.isfinite(pred.from_lag) else 0.0
    stated = float(judged_heading_error_deg({"level": level, "from_lag": lag}) or 0.0)
    flight = cal.metadata.get("flight") if isinstance(cal.metadata, dict) else None
    own = pred.level_from_parameters if isinstance(flight, dict) else None
    if isinstance(flight, dict) and flight.get(ROTATION_PART_FROM) == DEFAULT_EXPORT_PART and own is not None \
            and math.isfinite(own) and own < stated:
        # the flight's level counts its default export's drop (flight.rotation_left.export_left, RMS over the
        # flight): this export's own drop stands in its place, counted once; what the flight measured is kept as a
        # floor where the export drops as much (the same entry), none where it drops nothing (custom angles)
        floor = stated if error is not None else own
        return WrittenError(float(own), lag, worst, rms, max(floor, math.hypot(own, worst)),
                            max(floor, math.hypot(own, rms)), True)
    # any other part of the level (a better rotation model the firmware cannot take: flight.rotation_left) is an
    # error of the calibration itself, which the export's drop adds to
    return WrittenError(stated, lag, worst, rms, math.hypot(stated, worst), math.hypot(stated, rms))

