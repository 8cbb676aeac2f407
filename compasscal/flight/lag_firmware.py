"""The magnetometer delay a firmware applies itself when it fuses the compass, read from a log's parameters.

ArduPilot's EKFs fuse a compass reading against their state at the reading's time minus a fixed delay that no
parameter sets: EKF1 (``AP_NavEKF``) ``msecMagDelay(40)``, EKF2 and EKF3 ``magDelay_ms = 60``
(``magDataNew.time_ms = imuSampleTime_ms - magDelay_ms``, then half the filter step, 5-10 ms with the loop rate,
not modelled here). PX4's EKF2 subtracts EKF2_MAG_DELAY (ms) from the sample time. A calibration the firmware
applies that way is compared with the attitude that much earlier, so it is fitted, and scored, there.
"""

from __future__ import annotations

# ArduPilot's EKF delays (ms, by EKF) live in core.firmware: calibrate's statement and the export state them too
from ..core.firmware import ARDUPILOT_EKF_MAG_DELAY_MS


def firmware_mag_delay_s(autopilot: str | None, parameters: dict[str, float]) -> tuple[float, str]:
    """The magnetometer delay the log's firmware applies when it fuses the compass, from the log's parameters, and
    where that figure comes from. ArduPilot: its EKF's fixed delay (the EKF from AHRS_EKF_TYPE, else EK3_ENABLE /
    EK2_ENABLE, else EKF1 for logs with EKF_* parameters: ArduCopter 3.3 always runs EKF1); PX4: EKF2_MAG_DELAY
    when EKF2 runs (SYS_MC_EST_GROUP 2), else 0 (the attitude estimators without a delay). 0 when unknown."""
    p = parameters
    if autopilot == "ardupilot":
        kind = int(p.get("AHRS_EKF_TYPE", -1))
        if kind not in ARDUPILOT_EKF_MAG_DELAY_MS:
            # AHRS_EKF_TYPE 10 is SITL's own attitude; the EKF that runs beside it still fuses the compass
            kind = 3 if p.get("EK3_ENABLE") else 2 if p.get("EK2_ENABLE") else 1 if any(
                k.startswith("EKF_") for k in p) else -1
        if kind in ARDUPILOT_EKF_MAG_DELAY_MS:
            return ARDUPILOT_EKF_MAG_DELAY_MS[kind] * 1e-3, f"ArduPilot EKF{kind}'s fixed magnetometer delay"
        return 0.0, "no ArduPilot EKF found in the parameters"
    if autopilot == "px4":
        if int(p.get("SYS_MC_EST_GROUP", 2)) == 2 and "EKF2_MAG_DELAY" in p:
            return float(p["EKF2_MAG_DELAY"]) * 1e-3, "PX4 EKF2_MAG_DELAY as logged"
        return 0.0, "PX4 without EKF2 (no magnetometer delay)"
    return 0.0, "firmware unknown"


__all__ = ["ARDUPILOT_EKF_MAG_DELAY_MS", "firmware_mag_delay_s"]
