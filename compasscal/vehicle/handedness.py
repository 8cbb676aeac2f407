"""The turn's handedness: a magnetometer read mirrored (two columns swapped, one axis negated) turns its heading the
other way round while the vehicle turns, which no fit of a turn sees (the mirrored ellipse is as good an ellipse),
so every heading comes out wrong (referee 2: turn-only with mx/my swapped, 0.11 deg predicted, 90-180 deg wrong).
A gyro in the turn tells: the calibrated field must turn in the body as the gyro says. The check is calibrate's
(``heading.conventions.gyro_disagreement`` on ``pipeline.kinematic.gyro_agreement``'s figures), refused here in
either frame: a vehicle method's heading takes the field in the axes it was fitted in, so a magnetometer mounted
turned against the IMU (which the gyro cannot tell from a mirror) needs --axes as much as a mirror does. A vehicle
turns too slowly for it (about 1.5 deg of field direction per second against the 10 it needs), so where it cannot
judge, the older check on the heading alone decides (``conventions._heading_rate``: the gyro's yaw rate and the
magnetometer's heading must turn the same way), with the turn's level frame standing in for an accelerometer that
is not there."""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from ..estimators.gravity import Prepared
from ..heading.conventions import HEADING_AGAINST_GYRO, gyro_disagreement, not_checked, unexplained_gyro
# the heading-rate check is the module's own helper, reused as it stands rather than copied here
from ..heading.conventions import _heading_rate as heading_rate
from ..pipeline.kinematic import gyro_agreement
from .common import MethodResult
from .steps import STEP_NAMES

#: why the handedness goes unchecked without a usable gyro: nothing else in the recordings can tell a mirror
_UNCHECKED = ("so the magnetometer's handedness is not checked: a magnetometer read mirrored (two columns swapped or "
              "one axis of the wrong sign) fits as well and turns every heading the wrong way round; check --columns / "
              "--axes against the sensor's datasheet, or log the gyro with the turn")
NO_GYRO_NOTE = f"{STEP_NAMES['turn']} has no gyro, {_UNCHECKED}"


def check_turn_handedness(turn: Prepared | None, result: MethodResult) -> list[str]:
    """Refuse (InputError, one line naming the mirror and the fix) a turn whose gyro turns against the field
    ``result`` calibrates; else the notes: no gyro (not checked), or the check could not judge."""
    if turn is None:
        return []
    rec = turn.recording
    if rec.gyro_rad_s is None:
        return [NO_GYRO_NOTE]
    field_body = (np.asarray(rec.mag, dtype=float) - result.offset) @ result.matrix.T
    figures = gyro_agreement(rec, field_body)
    found = gyro_disagreement(rec, field_body, figures, sensor_frame=result.frame == "sensor")
    if found is not None:
        raise InputError(f"method {result.method}: {STEP_NAMES['turn']}: {found}")
    if figures is not None and not_checked(figures) is None:   # judged, and they agree
        return [f"{STEP_NAMES['turn']}: {line}" for line in (unexplained_gyro(figures),) if line]
    problems, judged = heading_rate(rec, field_body, _specific_force(turn, result))
    # its first warning is the sign's (the mirror), else the rate's size (gyro units: a note, the heading is right)
    if problems and problems[0].startswith(HEADING_AGAINST_GYRO):
        raise InputError(f"method {result.method}: {STEP_NAMES['turn']}: {problems[0]}. Read mirrored, every heading "
                         "turns the wrong way round: if two magnetometer columns are swapped give them in order "
                         "(--columns mx,my,mz,...), if one axis has the wrong sign negate it (--axes, the '!' accepts "
                         "a mirror)")
    if not judged:
        return [f"{STEP_NAMES['turn']}: the gyro turned too little or too few samples are usable, {_UNCHECKED}"]
    return [f"{STEP_NAMES['turn']}: {line}" for line in problems]


def _specific_force(turn: Prepared, result: MethodResult) -> np.ndarray:
    """The turn's accelerometer, or where it has none the specific force of a vehicle standing in the fit's level
    frame (turn-only's; else the sensor's z axis down, as the methods assume without an accelerometer)."""
    rec = turn.recording
    if rec.accel_mps2 is not None:
        return np.asarray(rec.accel_mps2, dtype=float)
    down = np.asarray(result.quality.get("level_frame_down", (0.0, 0.0, 1.0)), dtype=float)
    return np.tile(-9.80665 * down / np.linalg.norm(down), (len(rec), 1))


__all__ = ["NO_GYRO_NOTE", "check_turn_handedness"]
