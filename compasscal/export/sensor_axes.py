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
from ..data.provenance import read_provenance
from .firmware_input import _composed


@dataclass(frozen=True)
class SensorAxes:
    """The magnetometer and accelerometer mappings (body FRD = M sensor) the calibration's readings were fitted
    with, as given (``spec``) and in explicit form (``explicit``: ``x,-y,-z``)."""

    mag_spec: str
    accel_spec: str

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

    def explicit(self, which: str) -> str:
        return describe_axes(self.mag if which == "mag" else self.accel)


def fitted_axes(cal: Calibration) -> SensorAxes:
    """The ``--axes`` / ``--accel-axes`` ``cal`` was fitted with (the file's ``input_axes``, else its provenance's
    for files without it; FRD, the identity, when neither records one)."""
    meta = cal.metadata if isinstance(cal.metadata, dict) else {}
    stored = meta.get("input_axes")
    if not isinstance(stored, dict):
        stored = (read_provenance(meta) or {}).get("axes")
    stored = stored if isinstance(stored, dict) else {}
    mag = str(stored.get("mag") or "frd")
    return SensorAxes(mag, str(stored.get("accel") or mag))


def sensor_axes_calibration(cal: Calibration) -> tuple[Calibration, SensorAxes]:
    """``cal`` acting on the raw readings in the sensor's own axes (see the module docstring), and the mappings;
    ``cal`` itself when its magnetometer mapping was the identity."""
    axes = fitted_axes(cal)
    if axes.mag_identity:
        return cal, axes
    return _composed(cal, np.eye(3), axes.mag, f"axes {axes.mag_spec}"), axes
