"""The magnetometer's lag behind the gyro, as the firmware can (PX4) or cannot (ArduPilot) be told it.

Calibration quality ``mag_lag_s`` is the measured lag of the magnetometer behind the gyro/accelerometer, negative
when the magnetometer is late (``compasscal.estimators.timing``: a reading at t belongs to the attitude at
t - |lag|); ``lag_heading_error_deg`` the heading error that lag costs when it is not compensated.

PX4 compensates it with ``EKF2_MAG_DELAY`` (ekf2 params: ``PARAM_DEFINE_FLOAT(EKF2_MAG_DELAY, 0)``, unit ms,
0..300, "Magnetometer measurement delay relative to IMU measurements", reboot required): the EKF fuses each
magnetometer sample at its timestamp minus the delay, so a late magnetometer (``mag_lag_s`` < 0) is
``EKF2_MAG_DELAY = -1000 mag_lag_s``.
A magnetometer ahead of the gyro (``mag_lag_s`` > 0) cannot be expressed (the parameter's minimum is 0).
The parameter is the *vehicle's* delay, and only a vehicle log measures that (``vehicle_log``): a flight fit, or a
recording whose provenance names the autopilot that logged it (a ``.ulg`` / ``.bin`` / tlog given to calibrate),
where magnetometer and gyro came through the vehicle's own drivers and time stamps. Any other recording's lag (a CSV,
a bag, a stream) is between its own magnetometer and gyro samples -- a bench logger's or a phone's timing, not the
vehicle's -- and a CSV carries no provenance of where it came from (a PX4 log exported to CSV is known to its user
only): the value is written as a commented suggestion with that reason, never as a parameter.
ArduPilot has no such parameter, but its EKF fuses every compass reading at a fixed delay (``core.firmware``: EKF2 and
EKF3 60 ms, EKF1 40 ms). A flight of an ArduPilot log was fitted at its EKF's delay and its
``lag_heading_error_deg`` is the cost of the lag beyond it (``compasscal.flight.lag``); a recording that is not a
vehicle log measures no vehicle's compass timing, and a vehicle log given to calibrate was not fitted at the EKF's
delay, so either file states the fixed delay and no cost of what it leaves (``core.firmware.ardupilot_text``).
"""

from __future__ import annotations

import math

from ..data.calibration import Calibration
from ..data.provenance import vehicle_log as metadata_vehicle_log
from ..core.firmware import ARDUPILOT_EKF_MAG_DELAY_MS, ardupilot_text
from .compass import compass_identity

#: EKF2_MAG_DELAY range, ms (its @min / @max)
PX4_MAG_DELAY_RANGE_MS = (0.0, 300.0)


def _finite(value) -> float | None:
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None


def measured_lag(cal: Calibration) -> tuple[float | None, float | None]:
    """(mag_lag_s, lag_heading_error_deg) from the calibration's quality, None when not recorded."""
    q = cal.quality
    return _finite(q.mag_lag_s), _finite(q.lag_heading_error_deg)


def _cost(cost_deg: float | None) -> str:
    return ("" if cost_deg is None else
            f", which costs up to {cost_deg:.2f} deg of heading while turning if the firmware does not compensate it")


def _interval_cost(cal: Calibration) -> str:
    end = _finite(cal.quality.lag_heading_error_interval_deg)
    return "" if end is None else f" ({end:.2f} deg at the end of its interval)"


def _plus_minus(cal: Calibration) -> str:
    std = _finite(cal.quality.mag_lag_std_s)
    return "" if std is None else f" +- {1e3 * std:.1f}"


def undetermined_lag_note(cal: Calibration) -> str | None:
    """Why EKF2_MAG_DELAY is not written where a flight did not determine the lag (quality mag_lag_determined
    False: its interval includes 0 and is wide), else None."""
    q = cal.quality
    measured = _finite(q.mag_lag_measured_s)
    if q.mag_lag_determined is not False or measured is None:
        return None
    return (f"EKF2_MAG_DELAY not written, the vehicle's value kept: the flight measured the magnetometer "
            f"{1e3 * abs(measured):.1f}{_plus_minus(cal)} ms {'late' if measured < 0 else 'early'}, which it does "
            "not determine (" + ("no standard error: too few time blocks" if _finite(q.mag_lag_std_s) is None
                                   else "the interval includes 0 and is wide")
            + "; the parameters were fitted at the logged EKF2_MAG_DELAY)"
            f"{_cost(_finite(q.lag_heading_error_deg))}{_interval_cost(cal)}")


def vehicle_log(cal: Calibration) -> bool:
    """Whether the calibration's lag is the vehicle's: a flight fit, or readings whose provenance names the autopilot
    that logged them (not a CSV, whose provenance never does: where it came from is not recorded). The rule is
    ``data.provenance.vehicle_log``, which calibrate's notes and summary apply too."""
    return metadata_vehicle_log(cal.metadata)


def px4_lag_params(cal: Calibration) -> tuple[dict[str, float], list[str]]:
    """{"EKF2_MAG_DELAY": ms} when a vehicle log (``vehicle_log``) measured a late magnetometer within the
    parameter's range (and, from a flight, determined it), and the file's comment lines; from any other recording
    the value is only suggested in a comment, with the reason."""
    undetermined = undetermined_lag_note(cal)
    if undetermined is not None:
        return {}, ["# " + undetermined]
    lag_s, cost = measured_lag(cal)
    if lag_s is None:
        return {}, []
    delay_ms = -1000.0 * lag_s
    lo, hi = PX4_MAG_DELAY_RANGE_MS
    if lo <= delay_ms <= hi and not vehicle_log(cal):
        return {}, [f"# EKF2_MAG_DELAY not written (suggested {delay_ms:.1f} ms): this recording's magnetometer was "
                    f"measured {delay_ms:.1f} ms late against its gyro (quality mag_lag_s){_cost(cost)}, but it is no "
                    "vehicle log, so that is its own sensors' timing, not the vehicle's; set it by hand only if these "
                    "samples came through the vehicle's drivers (e.g. a PX4 log exported to CSV; reboot after)"]
    if lo <= delay_ms <= hi:
        return {"EKF2_MAG_DELAY": round(delay_ms, 1)}, [
            f"# EKF2_MAG_DELAY {delay_ms:.1f} ms: the vehicle's log measured its magnetometer {delay_ms:.1f} ms late "
            f"against the gyro (quality mag_lag_s){_cost(cost)}; it is a vehicle-wide EKF2 setting, not per compass (reboot "
            "after setting it)"]
    why = "ahead of" if delay_ms < lo else "later than EKF2_MAG_DELAY's 300 ms maximum behind"
    return {}, [f"# EKF2_MAG_DELAY not written: the magnetometer was measured {abs(delay_ms):.1f} ms {why} the gyro "
                f"(quality mag_lag_s){_cost(cost)}; check the sensor's time stamps"]


def _ardupilot_flight(cal: Calibration) -> bool:
    """A flight fit of an ArduPilot log: fitted at its EKF's delay, its lag cost already that of the rest."""
    flight = cal.metadata.get("flight") if isinstance(cal.metadata, dict) else None
    return isinstance(flight, dict) and compass_identity(cal).autopilot == "ardupilot"


def lag_comment(cal: Calibration, fmt: str) -> list[str]:
    """The comment lines on the measured lag for ``fmt`` ("ardupilot": what its EKF's fixed compass delay leaves of
    it, and what that costs)."""
    if fmt == "px4":
        return px4_lag_params(cal)[1]
    q = cal.quality
    lag_s, cost = measured_lag(cal)
    lag_s = _finite(q.mag_lag_measured_s) if lag_s is None else lag_s   # measured, not compensated: said too
    if lag_s is None:
        return []
    word = "late" if lag_s < 0 else "early"
    poorly = ", poorly determined," if q.mag_lag_determined is False else ""
    head = (f"# the magnetometer was measured {1e3 * abs(lag_s):.1f}{_plus_minus(cal)} ms {word}{poorly} against "
            f"the {'logged attitude' if _ardupilot_flight(cal) else 'gyro'} (quality mag_lag_s); ArduPilot has no "
            "parameter for it, so it is not exported")
    if _ardupilot_flight(cal):
        # fit_flight fitted these parameters at the EKF's own delay; the cost stated is of the lag beyond it
        d = ARDUPILOT_EKF_MAG_DELAY_MS
        return [head + f": its EKF fuses every compass reading at a fixed delay (EKF2/EKF3 {d[3]:g} ms, EKF1 {d[1]:g} "
                "ms, from the log's parameters; see the calibration's notes), which the flight fitted these parameters "
                "at" + (f"; the lag beyond it costs up to {cost:.2f} deg of heading at this flight's turn rates"
                        f"{_interval_cost(cal)}" if cost is not None else "")]
    return [head + (f" (at this recording's turn rates it costs {cost:.2f} deg where a firmware pairs a reading with "
                    "its own time)" if cost else "") + "; " + ardupilot_text(vehicle_log(cal))]
