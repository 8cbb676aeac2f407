"""Fixed facts of the autopilot firmwares that several layers state: the compass delay ArduPilot's EKFs assume.

ArduPilot's EKFs fuse a compass reading against their state at the reading's time minus a fixed delay that no
parameter sets: EKF1 (``AP_NavEKF``) ``msecMagDelay(40)``; EKF2 (AP_NavEKF2.h ``const uint8_t magDelay_ms = 60``)
and EKF3 (AP_NavEKF3.h ``const uint16_t magDelay_ms = 60; // Magnetometer measurement delay (msec)``), used as
``magDataNew.time_ms = imuSampleTime_ms - magDelay_ms`` (then half the filter step, 5-10 ms with the loop rate,
not modelled here). A magnetometer whose own lag differs from that delay costs heading while turning: the cost of
the difference, not of the lag.
"""

from __future__ import annotations

#: the magnetometer delay each ArduPilot EKF assumes (ms), by EKF (AHRS_EKF_TYPE)
ARDUPILOT_EKF_MAG_DELAY_MS = {1: 40.0, 2: 60.0, 3: 60.0}


def ardupilot_text() -> str:
    """What ArduPilot's fixed compass delay means for a lag measured in a recording that is not a flight fit of the
    vehicle's own log (``compasscal flight`` fits and costs that at the log's EKF delay). The recording's lag is
    between its own magnetometer and gyro samples, not the vehicle's compass driver timing, so what the fixed delay
    leaves on a vehicle is not measured by it: no cost is stated for it (an outside review found 3-15 deg stated
    from hand-held recordings' 9-12 ms lags, a figure the recording cannot support)."""
    d = ARDUPILOT_EKF_MAG_DELAY_MS
    return (f"ArduPilot's EKF fuses every compass reading as {d[3]:g} ms late (EKF2/EKF3's fixed magDelay_ms; EKF1 "
            f"{d[1]:g} ms), whatever the sensor's own delay: this recording's lag is between its own magnetometer and "
            "gyro samples, not the vehicle's compass timing, so what that delay leaves on an ArduPilot vehicle is not "
            "measured here (`compasscal flight` on the vehicle's log fits at its EKF's delay and costs the rest)")


__all__ = ["ARDUPILOT_EKF_MAG_DELAY_MS", "ardupilot_text"]
