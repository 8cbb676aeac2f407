"""The noise-free, undistorted simulated recording the heading convention tests differ from by one convention only
(tests/heading/test_heading_refusals.py, test_heading_tilt_and_axes_advice.py)."""

from __future__ import annotations

import numpy as np

from compasscal.data.calibration import Calibration
from compasscal.data.recording import Recording
from compasscal.simulation import simulate

#: the true calibration of ``clean_tilt``'s readings: none (identity, 50 uT)
IDENTITY_CAL = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="truth",
                           frame="accelerometer")


def clean_tilt(dip_deg: float) -> Recording:
    """1500 samples of simulate's tilt motion at ``dip_deg``, without noise, offset or distortion (seed 8)."""
    return simulate(1500, motion="tilt", noise_std=0.0, accel_noise_mps2=0.0, gyro_noise_rad_s=0.0,
                    offset=np.zeros(3), distortion=np.eye(3), dip_deg=dip_deg, seed=8).recording
