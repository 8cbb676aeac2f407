"""Fixed facts of the autopilot firmwares that several layers state: the compass delay ArduPilot's EKFs assume.

ArduPilot's EKFs fuse a compass reading against their state at the reading's time minus a fixed delay that no
parameter sets: EKF1 (``AP_NavEKF``) ``msecMagDelay(40)``; EKF2 (AP_NavEKF2.h ``const uint8_t magDelay_ms = 60``)
and EKF3 (AP_NavEKF3.h ``const uint16_t magDelay_ms = 60; // Magnetometer measurement delay (msec)``), used as
``magDataNew.time_ms = imuSampleTime_ms - magDelay_ms`` (then half the filter step, 5-10 ms with the loop rate,
not modelled here). A magnetometer whose own lag differs from that delay costs heading while turning: the cost of
the difference, not of the lag.
"""

from __future__ import annotations

import math

#: the magnetometer delay each ArduPilot EKF assumes (ms), by EKF (AHRS_EKF_TYPE)
ARDUPILOT_EKF_MAG_DELAY_MS = {1: 40.0, 2: 60.0, 3: 60.0}
#: the EKF assumed where a recording names no firmware (a CSV): EKF3, current ArduPilot's default AHRS_EKF_TYPE
ARDUPILOT_DEFAULT_EKF = 3


def ardupilot_residual(lag_s: float, cost_deg: float | None,
                       ekf: int = ARDUPILOT_DEFAULT_EKF) -> tuple[float, float | None, float]:
    """(what is left of a measured lag where ArduPilot's EKF ``ekf`` fuses the compass at its fixed delay D:
    lag_s + D, s, in calibrate's sign (negative: later than the EKF assumes); its heading cost at the recording's
    rates, None without a cost of the lag itself; D, s). ``pipeline.lag.heading_cost_deg`` is linear in |lag|, so
    the cost of the residual is ``cost_deg`` |lag_s + D| / |lag_s|, exactly."""
    delay_s = ARDUPILOT_EKF_MAG_DELAY_MS[ekf] * 1e-3
    residual = lag_s + delay_s
    if cost_deg is None or not math.isfinite(cost_deg) or lag_s == 0.0 or cost_deg == 0.0:
        return residual, None, delay_s
    return residual, cost_deg * abs(residual) / abs(lag_s), delay_s


def ardupilot_text(lag_s: float, cost_deg: float | None, ekf: int = ARDUPILOT_DEFAULT_EKF,
                   assumed: bool = True) -> str:
    """The statement of what ArduPilot's fixed compass delay leaves of a measured lag, and its cost."""
    residual, cost, delay_s = ardupilot_residual(lag_s, cost_deg, ekf)
    which = (f"EKF{ekf}'s fixed magDelay_ms, assumed: the recording names no firmware; EKF1's is "
             f"{ARDUPILOT_EKF_MAG_DELAY_MS[1]:g} ms" if assumed else f"EKF{ekf}'s fixed magDelay_ms")
    left = (f"the reading is paired with the attitude {1e3 * residual:.1f} ms before its own" if residual > 0 else
            f"the magnetometer is {1e3 * abs(residual):.1f} ms later than the EKF assumes")
    size = (f", which costs {cost:.2f} deg of heading at this recording's turn rates" if cost is not None else
            ", whose cost this recording does not give (it shows no lag of its own to scale it by)")
    return (f"ArduPilot's EKF fuses every compass reading as {1e3 * delay_s:g} ms late ({which}), so {left}"
            f"{size}")


__all__ = ["ARDUPILOT_EKF_MAG_DELAY_MS", "ARDUPILOT_DEFAULT_EKF", "ardupilot_residual", "ardupilot_text"]
