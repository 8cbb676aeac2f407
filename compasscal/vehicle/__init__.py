"""Calibrating a compass on a vehicle that cannot be tipped over: the paper's sec. 4.2 procedure, and better.

::

    from compasscal.vehicle import run_vehicle, load_plan
    vr = run_vehicle({"bench": b, "bench_level": l1, "turn": t, "vehicle_level": l2})   # Recordings
    vr.calibration.save("cal.json"); print(vr.text())

Modules: ``steps`` (the bench step, level readings, turn coverage, covariance, soft-iron check), one module per
method (``paper``, ``tilt_aware``, ``turn_only``, ``known_heading``; registry ``methods``, shared pieces ``common`` and
``whitening``), ``workflow`` (method choice, reference check, TOML plan); its report is ``compasscal.report.vehicle_report``. The simulated vehicle with known
truth (``compasscal simulate --scenario vehicle``) is ``compasscal.simulation.vehicle``.
"""

from ..simulation.vehicle import (VehicleSimulation, heading_errors_deg, simulate_vehicle, worst_heading_error_deg,
                                  write_vehicle_simulation)
from .methods import METHODS, MethodResult, Site
from .workflow import VehicleResult, load_plan, run_vehicle

__all__ = ["METHODS", "MethodResult", "Site", "VehicleSimulation", "VehicleResult", "heading_errors_deg",
           "load_plan", "run_vehicle", "simulate_vehicle", "worst_heading_error_deg",
           "write_vehicle_simulation"]
