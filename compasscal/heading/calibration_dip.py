"""The measured dip's sign against the one the calibration records (``heading`` without a site): the same sensor
measures its site's dip with the same sign, whatever its heading; the mirror of it means the accelerometer's or the
magnetometer's z sign was flipped since the fit (--accel-sign, --axes), which mirrors every tilt-compensated
heading (referee refb H1: a --accel-sign gravity calibration applied without it gave 153.4 deg for 206.6)."""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError
from ..data.calibration import Calibration
from ..data.recording import Recording
from .conventions import DIP_MIRRORED, DIP_OPPOSITE, dip_sign_against, mirrored_dip_causes


def against_calibration_dip(recording: Recording, calibration: Calibration, dip_error: np.ndarray,
                            reference: float | None, accel_tilts: bool) -> list[str]:
    """Without a site (the model's inclination judges the sign where there is one: ``check_conventions``), the
    measured dip's sign against the calibration's signed dip (fitted, else measured: the same sensor's): its mirror
    is a flipped accelerometer or magnetometer z sign since the fit, which mirrors every tilt-compensated heading:
    InputError where the accelerometer tilts them, else a warning; an opposite sign that is no mirror is warned
    about. ``reference``: the recording's median dip, which ``dip_error`` is relative to."""
    q = calibration.quality
    fitted = q.dip_deg if q.dip_deg is not None else q.dip_deg_measured
    if fitted is None or reference is None or not np.any(np.isfinite(dip_error)):
        return []
    median = float(np.nanmedian(dip_error + reference))
    found = dip_sign_against(median, float(fitted))
    said = (f"the measured dip {median:+.1f} deg has the opposite sign of the dip {float(fitted):+.1f} deg the "
            "calibration records")
    other = "the calibration is another sensor's, or this recording is from the other magnetic hemisphere"
    if found == DIP_OPPOSITE:
        return [f"{said} but is not its mirror: a disturbed field, or {other}"]
    if found != DIP_MIRRORED:
        return []
    causes = (f"read it as the calibration's readings were ({mirrored_dip_causes(recording, calibration)}); "
              f"or {other} (give "
              "--lat/--lon/--date: the model's inclination then judges the sign)")
    if not accel_tilts:
        return [f"{said}, its mirror: the headings (--tilt level) do not use the accelerometer; either {causes}"]
    raise InputError(f"{said}, its mirror, so every heading would be mirrored: either {causes}")


__all__ = ["against_calibration_dip"]
