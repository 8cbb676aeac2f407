"""Simulated recordings with their truth beside them (layer 2: estimation and physics).

``sensor``: attitude trajectories and a distorted magnetometer with accelerometer and gyro (``simulate``,
``scenario``: the paper's compass of Table 1, a full sphere, a tilt-limited vehicle, a turn).
``vehicle``: the four recordings of the paper's large-vehicle procedure with their truth
(``compasscal simulate --scenario vehicle``).
``driving``: a car drive (standing, circles in a sloped lot, a town drive) whose accelerometer and gyro follow from
one trajectory: centripetal and longitudinal acceleration, road grade, body roll, a tilted phone mount, gyro bias.
"""

from .sensor import (MOTIONS, PAPER_DECLINATION_DEG, PAPER_DIP_DEG, PAPER_OFFSET_COUNTS, PAPER_SCALE_COUNTS, SCENARIOS,
                     Simulation, SimulationTruth, attitude_trajectory, body_rate, field_ned, random_distortion,
                     scenario, simulate, tilt_per_axis_deg)
from .driving import DriveSimulation, simulate_drive
from .vehicle import (VehicleSimulation, heading_errors_deg, simulate_vehicle, worst_heading_error_deg,
                      write_vehicle_simulation)

__all__ = ["MOTIONS", "PAPER_DECLINATION_DEG", "PAPER_DIP_DEG", "PAPER_OFFSET_COUNTS", "PAPER_SCALE_COUNTS",
           "SCENARIOS", "Simulation", "SimulationTruth", "attitude_trajectory", "body_rate", "field_ned",
           "random_distortion", "scenario", "simulate", "tilt_per_axis_deg", "VehicleSimulation", "heading_errors_deg",
           "simulate_vehicle", "worst_heading_error_deg", "write_vehicle_simulation", "DriveSimulation", "simulate_drive"]
