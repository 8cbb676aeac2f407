"""Exporters: a compasscal calibration as autopilot parameters, a C header, a MATLAB magcal script or our own JSON.

compasscal's calibration is ``calibrated = W @ (raw - o)`` with W a general 3x3 matrix (det > 0). Autopilots
accept less:

* ArduPilot (``COMPASS_OFS*/DIA*/ODI*/SCALE*``) and PX4 (``CAL_MAGn_*OFF/*SCALE/*ODIAG``) take a **symmetric**
  matrix and a separate rotation (COMPASS_ORIENTn / CAL_MAGn_ROT). W is split by its polar decomposition
  ``W = R S``: S goes into the matrix, R into the orientation parameter as the firmware can express it
  (``compasscal.export.rotation``: by default, ``rotation="auto"``, the exact Euler angles where the calibration's
  log shows its firmware has custom angles, else the nearest enum entry; ``"enum"`` / ``"custom"`` force either).
  What the file cannot carry is measured as heading error and judged with the calibration's own predicted error
  (in quadrature): above ``max_heading_error_deg`` the export is refused (RotationLossError, exit 3) unless
  ``allow_rotation_loss``, which waives the drop's part, never the calibration's own (a calibration stating more
  than the limit is refused, PredictedErrorRefused, whether or not anything is dropped: export it at the limit it
  was accepted at). Each firmware applies the parameters in its own
  frame: PX4 ``R (S (raw - off))`` in the sensor's axes, ArduPilot ``M (R raw + OFS)`` in the body's, so ArduPilot
  gets ``M = R S R^T`` and ``OFS = -R o``.
* Units: ArduPilot works in mGauss, PX4 in gauss. A calibration in uT/nT/gauss/mgauss is converted; one in raw
  counts needs ``counts_per_gauss`` (ExportError otherwise).

Scale convention (all formats): the exported matrix maps raw readings in the autopilot's unit to a calibrated field
in the **same physical unit** (``|S (raw - o)|`` = the field strength in mGauss or gauss). W is dimensionless under a
change of unit, so it is exported as it is (no renormalisation), the offsets are converted, and the exported
parameters reproduce ``Calibration.apply`` exactly (to float32 precision). Diagonals are near 1 when the raw unit
is already close to physical units; ArduPilot's COMPASS_SCALE is written as 1 (not at all for a firmware
without it, before ArduPilot 4.0). When the calibration file records
the site it was made at (``provenance.site``, from a log's GPS fix), S is scaled so that the field strength is the
geomagnetic model's intensity there (what ArduPilot's ``fix_radius`` does) instead of the fitted radius; the file
says which.

Provenance (``compasscal.export.firmware_input``): a calibration fitted to an autopilot log is first re-expressed for
that firmware's raw input (composed with the orientation or board rotation the log's readings already had), a
residual fitted to PX4's onboard-calibrated data is composed with the log's CAL_MAGn_* (``px4_compose``) or, where
the log lacks what that needs, refused (ResidualRefused, exit 3), and the compass it was recorded
from (``compasscal.export.compass``: firmware, 0-based log instance, device id) is the default ``instance``; PX4
files carry CAL_MAGn_ID, ArduPilot files name the COMPASS_DEV_IDn the offsets belong to. An ``identity``
calibration of a log whose onboard calibration was undone exports the onboard parameters
(``compasscal.export.onboard``), never zeros. A measured magnetometer lag becomes PX4's EKF2_MAG_DELAY
(``compasscal.export.lag``).

Modules: ``options`` (formats, numbering, ExportOptions), ``form`` (the firmware form and limits), ``rotation``,
``provenance``, ``compass``, ``onboard``, ``motor`` (COMPASS_MOT* / CAL_MAGn_*COMP), ``lag``, one per format
(``ardupilot``, ``px4``, ``c_header``, ``matlab``) and ``writer`` (files). This package front only re-exports.
"""

from __future__ import annotations

from .compass import CompassIdentity, compass_identity, recorded_instance
from .form import (ARDUPILOT_LIMITS, PX4_LIMITS, AutopilotForm, AutopilotLimits, autopilot_form, check_autopilot_form,
                   heading_cost)
from .options import (COUNTS_PER_GAUSS_RANGE, EARTH_FIELD_GAUSS, EXPORT_FORMATS, INSTANCE_NUMBERING, ExportOptions,
                      check_counts_per_gauss, check_instance, fmt_float, unit_factor)
from .firmware_input import ResidualRefused
from .rotation import ROTATION_MODES, PredictedErrorRefused, RotationLossError, polar_decomposition
from .writer import export_calibration, export_calibrations, export_text

__all__ = ["EXPORT_FORMATS", "INSTANCE_NUMBERING", "COUNTS_PER_GAUSS_RANGE", "EARTH_FIELD_GAUSS", "ROTATION_MODES",
           "AutopilotForm", "AutopilotLimits", "ARDUPILOT_LIMITS", "PX4_LIMITS", "autopilot_form",
           "check_autopilot_form", "check_counts_per_gauss", "check_instance", "fmt_float", "unit_factor",
           "polar_decomposition", "heading_cost", "export_calibration", "ExportOptions", "RotationLossError",
           "PredictedErrorRefused",
           "ResidualRefused", "CompassIdentity", "compass_identity", "recorded_instance", "export_calibrations",
           "export_text"]
