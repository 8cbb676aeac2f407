"""In-flight calibration from an ordinary flight log (``compasscal flight``).

The logged attitude rotates the geomagnetic model's field into the body frame at every magnetometer sample; the
model ``raw = D b + o + c s`` (``s`` battery current in A or throttle 0-1) is then fitted by robust weighted least
squares, with nested models chosen on held-back time blocks. Modules: ``inputs`` (read DataFlash / ULog / tlog /
CSV into a ``FlightLog``), ``fit`` (the estimator), ``simulated_log`` (the ``FlightLog`` of
``compasscal.simulation.flight``'s simulated flight) and ``workflow`` (``run_flight``). The COMPASS_MOT* /
CAL_MAGn_*COMP parameters of a fit's interference term are written by ``compasscal.export.motor``. ArduPilot
MAGFit, the comparator, is a benchmark baseline: ``benchmarks/peers/magfit.py``.
"""

from typing import TYPE_CHECKING

import numpy as np

from .fit import FlightFit, FlightSamples, fit_flight, prepare_samples
from .inputs import FlightLog, MagStream, Series, read_flight
from .workflow import FlightResult, run_flight

if TYPE_CHECKING:   # the simulator imports scipy.ndimage (~1.3 s): `compasscal flight` on a real log never needs it
    from ..simulation.flight import SimulatedFlight


def simulated_log(flight: "SimulatedFlight") -> FlightLog:
    """The simulated flight as the log ``run_flight`` reads: one magnetometer (instance 0), the attitude at its
    times, the site as the position, current and throttle."""
    t = flight.t_s
    pos = Series(np.array([t[0], t[-1]]), np.array([flight.site, flight.site], dtype=np.float64), "simulated")
    return FlightLog("simulated flight", "simulation", {0: MagStream(0, t, flight.mag_ut, "uT", False, "simulated")},
                     t, flight.attitude, "simulated EKF", pos, flight.date, Series(t, flight.current_a,
                                                                                  "simulated current"),
                     Series(t, flight.throttle, "simulated throttle"))


__all__ = ["FlightFit", "FlightLog", "FlightResult", "FlightSamples", "MagStream", "Series", "fit_flight",
           "prepare_samples", "read_flight", "run_flight", "simulated_log"]
