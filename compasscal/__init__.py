"""compasscal: magnetometer calibration, tilt-compensated heading and autopilot export.

The API the command line is built on::

    import compasscal
    cal = compasscal.calibrate(mag, accel, units="uT")  # numpy (N, 3) arrays; raises FitRefused when the data
                                                        # do not support it
    cal.offset, cal.matrix, cal.quality.field_scatter_pct, cal.quality.prediction.level
    b = cal.apply(mag)                                 # calibrated = W @ (raw - o)
    h = cal.heading(mag, accel, lat_deg=47.4, lon_deg=8.5, date="2026-05-01")  # h.heading_true_deg
    cal.save("cal.json"); cal = compasscal.Calibration.load("cal.json")

    rec = compasscal.read_recording("flight.ulg")     # CSV, PX4 ULog, ArduPilot .bin, ROS 2 bag
    cal = compasscal.calibrate(rec)                    # a Recording works too

    from compasscal.heading.table import compute_heading  # tilt-compensated magnetic / true heading
    from compasscal.geomag import field                # WMM2025, WMMHR2025, IGRF-14
    from compasscal.vehicle import run_vehicle         # vehicles that cannot be tipped over
    from compasscal.export import export_calibration   # ArduPilot, PX4, C header
"""

from typing import TYPE_CHECKING

from ._version import __version__  # noqa: E402

if TYPE_CHECKING:  # what a type checker sees; at run time the names load on first use (below)
    from .data.calibration import Calibration, CalibrationQuality, Frame, Model, PredictedHeadingError
    from .core.errors import CalibrationFileError, CompassCalError, FieldModelError, FitRefused, InputError
    from .geometry.heading import CalibratedHeading
    from .io import read_recording
    from .pipeline import CalibrationRun, calibrate, run_calibration
    from .data.recording import GpsFix, Recording
    from .simulation import scenario, simulate

# Names are imported on first use (PEP 562), so that ``compasscal`` itself loads instantly: the command line can
# then catch a Ctrl-C that arrives while numpy and scipy are still loading, and print one line instead of a traceback.
_EXPORTS = {"CalibrationRun": ".pipeline", "calibrate": ".pipeline", "run_calibration": ".pipeline",
            "Calibration": ".data.calibration", "CalibrationQuality": ".data.calibration", "Frame": ".data.calibration",
            "Model": ".data.calibration", "PredictedHeadingError": ".data.calibration", "CalibratedHeading": ".geometry.heading",
            "CalibrationFileError": ".core.errors", "CompassCalError": ".core.errors",
            "FieldModelError": ".core.errors", "FitRefused": ".core.errors", "InputError": ".core.errors",
            "read_recording": ".io", "GpsFix": ".data.recording", "Recording": ".data.recording", "scenario": ".simulation",
            "simulate": ".simulation"}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'compasscal' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
