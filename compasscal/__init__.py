"""compasscal: magnetometer calibration, tilt-compensated heading and autopilot export.

The API the command line is built on::

    from compasscal import read_recording, calibrate, Calibration
    rec = read_recording("flight.ulg")                 # CSV, PX4 ULog, ArduPilot .bin, ROS 2 bag
    cal = calibrate(rec)                               # raises FitRefused when the data do not support it
    cal.save("cal.json"); b = cal.apply(rec.mag)       # calibrated = W @ (raw - o)

    from compasscal.heading_table import compute_heading  # tilt-compensated magnetic / true heading
    from compasscal.geomag import field                # WMM2025, WMMHR2025, IGRF-14
    from compasscal.vehicle import run_vehicle         # vehicles that cannot be tipped over
    from compasscal.export import export_calibration   # ArduPilot, PX4, C header
"""

from ._version import __version__  # noqa: E402

from .pipeline import CalibrationRun, calibrate, run_calibration  # noqa: E402
from .calibration import Calibration  # noqa: E402
from .errors import CalibrationFileError, CompassCalError, FieldModelError, FitRefused, InputError  # noqa: E402
from .io import read_recording  # noqa: E402
from .recording import GpsFix, Recording  # noqa: E402
from .simulation import scenario, simulate  # noqa: E402

__all__ = ["Calibration", "CalibrationFileError", "CalibrationRun", "CompassCalError", "FieldModelError",
           "FitRefused", "GpsFix", "InputError", "Recording", "calibrate", "read_recording", "run_calibration",
           "scenario", "simulate", "__version__"]
