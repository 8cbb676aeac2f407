"""The calibration pipeline: clean -> check samples and coverage -> fit -> judge -> Calibration (layer 3).

``run`` runs it; ``api`` is ``compasscal.calibrate`` (arrays or a Recording in, a Calibration out); ``judge`` judges one candidate fit (refusal reasons, quality figures, a simpler model's misfit);
``attitudes`` decides whether a recording is a yaw-only turn; ``rotation`` whether the data support the
magnetometer-to-accelerometer rotation; ``prediction`` completes the predicted heading error with what no fit can
determine; ``identity`` checks whether a fit beats the input as logged; ``choice`` chooses among sphere / axis /
full on held-back samples by the gyro's kinematic residual; ``lag`` measures the magnetometer's lag, compensates
it in the fit and predicts what it costs heading where the firmware does not remove it.
"""

from __future__ import annotations

from .api import calibrate, recording_from_arrays
from .judge import MAX_CONDITION_NUMBER, MAX_HEADING_ERROR_DEG, MIN_STATIC_SAMPLES, Verdict
from .lag import LAG_MIN_SAMPLES
from .run import MIN_COVERAGE, MIN_SAMPLES, MODELS, CalibrationRun, run_calibration, run_joint_or_full

__all__ = ["MAX_CONDITION_NUMBER", "MAX_HEADING_ERROR_DEG", "MIN_STATIC_SAMPLES", "MIN_COVERAGE", "MIN_SAMPLES",
           "MODELS", "LAG_MIN_SAMPLES", "Verdict", "CalibrationRun", "calibrate", "recording_from_arrays",
           "run_calibration", "run_joint_or_full"]
