"""A calibration made to act on the sensor's own readings: the ``--axes`` mapping it was fitted with folded in.

``calibrate --axes flu`` fits W and o to the readings mapped into body FRD, ``m_body = A m_sensor``; so
``W (A m - o - c s) = (W A) (m - A^T o - A^T c s)``: the calibration with ``W A``, ``A^T o`` and ``A^T c`` applied to
the sensor's raw readings gives what ``compasscal apply --axes flu`` gives on the mapped ones. The C header and the
MATLAB script are written that way (a firmware reads the chip, not the mapped CSV); the autopilot formats fold the
mapping into the orientation instead (``compasscal.export.firmware_input``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data.axes import describe_axes, parse_axes
from ..data.calibration import Calibration
from ..data.provenance import recorded_axes
from .firmware_input import composed


@dataclass(frozen=True)
class SensorAxes:
    """The magnetometer and accelerometer mappings (body FRD = M sensor) the calibration's readings were fitted
    with, as given (``spec``) and in explicit form (``explicit``: ``x,-y,-z``); ``recorded`` False where the file
    records none (taken as the identity, and said so)."""

    mag_spec: str
    accel_spec: str
    recorded: bool = True

    @property
    def mag(self) -> np.ndarray:
        return parse_axes(self.mag_spec, allow_left_handed=True)

    @property
    def accel(self) -> np.ndarray:
        return parse_axes(self.accel_spec, allow_left_handed=True)

    @property
    def mag_identity(self) -> bool:
        return bool(np.array_equal(self.mag, np.eye(3)))

    @property
    def accel_identity(self) -> bool:
        return bool(np.array_equal(self.accel, np.eye(3)))

    def identity_text(self) -> str:
        """What an identity magnetometer mapping means for the raw readings: none given, or none recorded."""
        if not self.recorded:
            return ("the calibration records no --axes mapping: if its readings were mapped, map the sensor's the "
                    "same way first")
        return "no --axes mapping: the sensor's own"

    def explicit(self, which: str) -> str:
        return describe_axes(self.mag if which == "mag" else self.accel)


def fitted_axes(cal: Calibration) -> SensorAxes:
    """The ``--axes`` / ``--accel-axes`` ``cal`` was fitted with, relative to the recording's reader
    (``data.provenance.recorded_axes``, the order ``apply`` checks them in); FRD, the identity, not recorded, when the
    file records none."""
    stored = recorded_axes(cal.metadata)
    if stored is None:
        return SensorAxes("frd", "frd", recorded=False)
    return SensorAxes(stored["mag"], stored["accel"])


def sensor_axes_calibration(cal: Calibration) -> tuple[Calibration, SensorAxes]:
    """``cal`` acting on the raw readings in the sensor's own axes (see the module docstring), and the mappings;
    ``cal`` itself when its magnetometer mapping was the identity."""
    axes = fitted_axes(cal)
    if axes.mag_identity:
        return cal, axes
    return composed(cal, np.eye(3), axes.mag, f"axes {axes.mag_spec}"), axes
