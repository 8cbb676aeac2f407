"""``compasscal.calibrate``: the short path from numpy arrays (or a Recording) to a Calibration."""

from __future__ import annotations

from typing import Callable

import numpy as np
import numpy.typing as npt

from ..data.calibration import Calibration, Model
from ..core.errors import InputError
from ..data.recording import Recording
from ..core.units import STANDARD_GRAVITY_MPS2
from ..io.csv import accel_scale
from .assumed_dip import check_given_dip
from .judge import MAX_HEADING_ERROR_DEG
from .run import run_calibration

#: accelerometer units ``calibrate`` takes: specific force in m/s^2 or in g
ACCEL_UNITS = {"mps2": 1.0, "g": STANDARD_GRAVITY_MPS2}
#: how ``accel_scale``'s refusals spell the option here: the keyword, not the CLI's --accel-units
API_ACCEL_OPTION = 'accel_units="{}"'
#: how ``check_given_dip``'s refusal spells the option here: the keyword, not the CLI's --dip-deg
API_DIP_OPTION = "dip_deg={}"
#: gyro units: rad/s or deg/s
GYRO_UNITS = {"rad/s": 1.0, "deg/s": np.pi / 180.0}


def calibrate(mag: npt.ArrayLike | Recording, accel: npt.ArrayLike | None = None, gyro: npt.ArrayLike | None = None,
              *, units: str | None = None, t: npt.ArrayLike | None = None, model: Model | str = Model.AUTO,
              max_heading_error_deg: float = MAX_HEADING_ERROR_DEG, field_strength: float | None = None,
              use_accel: bool = True, accel_units: str = "mps2", gyro_units: str = "rad/s",
              progress: Callable[[float], None] | None = None, dip_deg: float | None = None) -> Calibration:
    """Calibrate magnetometer readings and return the Calibration; raise ``FitRefused`` (with the reason and what
    to do) when the data do not support it, ``InputError`` for input it cannot use.

    ``mag``: raw readings (N, 3) in ``units`` (default uT; "gauss", "mgauss", "nT", "counts", ...), body FRD axes,
    or a ``Recording`` (which carries its own units and sensors: then pass none of accel, gyro, t, units).
    ``accel``: specific force (N, 3) in ``accel_units`` ("mps2", "g", or "auto": told from its magnitude; reads
    about (0, 0, -1 g) when level; a stated unit in which gravity is not ~9.8 m/s^2 is refused, naming the one that
    fits, as the CLI's --accel-units is);
    ``gyro``: angular rate (N, 3) in ``gyro_units`` ("rad/s" or "deg/s"); ``t``: time stamps (N,) in seconds (with
    the gyro, the magnetometer's lag is measured and compensated). ``model``: ``Model.AUTO`` (the richest model
    the data support) or a model name (see ``compasscal.data.calibration.Model``). ``max_heading_error_deg``: refuse a
    fit whose predicted 1-sigma heading error (level or at 30 deg tilt, worst over yaw) is larger.
    ``field_strength`` (in ``units``) fixes |calibrated field|; ``use_accel=False`` ignores the accelerometer and
    fits no rotation to the body (frame sensor), the gyro's measure of it included.
    ``dip_deg``: the site's magnetic inclination (deg, within +-84.3, ``assumed_dip.MAX_GIVEN_DIP_DEG``: nearer a
    pole heading is undefined; e.g. ``compasscal.geomag.field``'s, or ``compasscal field --lat --lon --date``), as
    the CLI's ``--dip-deg``: where the readings do not measure the dip
    (no accelerometer, or too few samples at rest) the predicted heading error is stated and judged at |dip_deg|
    instead of the upper end of the assumed span (``pipeline.assumed_dip``; ``cal.quality.prediction.dip_source``
    is then "given"); where they measure it, the measured one is used ("measured") and a given one more than
    ``assumed_dip.GIVEN_DIP_TOLERANCE_DEG`` from it is a line in ``cal.warnings``. None (default): not given.
    ``compasscal.run_calibration`` returns the whole run (candidates, coverage, notes) instead.
    """
    # before the arrays are read: the same check and message as --dip-deg, naming this keyword
    check_given_dip(dip_deg, API_DIP_OPTION)
    if isinstance(mag, Recording):
        extra = [name for name, v in (("accel", accel), ("gyro", gyro), ("t", t), ("units", units)) if v is not None]
        if extra:
            raise InputError(f"a Recording carries its own sensors and units: do not pass {', '.join(extra)} too")
        recording = mag
    else:
        recording = recording_from_arrays(mag, accel, gyro, units="uT" if units is None else units, t=t,
                                          accel_units=accel_units, gyro_units=gyro_units)
    return run_calibration(recording, model=str(model), field_strength=field_strength, use_accel=use_accel,
                           max_heading_error_deg=max_heading_error_deg, progress=progress,
                           dip_deg=dip_deg).calibration


def recording_from_arrays(mag: npt.ArrayLike, accel: npt.ArrayLike | None = None,
                          gyro: npt.ArrayLike | None = None, *, units: str = "uT", t: npt.ArrayLike | None = None,
                          accel_units: str = "mps2", gyro_units: str = "rad/s", source: str = "arrays") -> Recording:
    """A Recording from arrays, every shape checked with a message that names the array; the accelerometer's unit
    is checked against its median magnitude by the CSV reader's check (``io.csv.accel_scale``, its refusal naming
    this keyword, not the CLI's flag)."""
    if accel_units not in (*ACCEL_UNITS, "auto"):
        raise InputError(f"unknown accel_units {accel_units!r}; use one of {', '.join(ACCEL_UNITS)} or auto")
    if gyro_units not in GYRO_UNITS:
        raise InputError(f"unknown gyro_units {gyro_units!r}; use one of {', '.join(GYRO_UNITS)}")
    m = _rows("mag", mag, None)
    a = None if accel is None else _rows("accel", accel, m.shape[0])
    if a is not None:
        a = a * accel_scale(a, accel_units, source, option=API_ACCEL_OPTION)
    g = None if gyro is None else _rows("gyro", gyro, m.shape[0]) * GYRO_UNITS[gyro_units]
    t_s = None
    if t is not None:
        t_s = np.asarray(t, dtype=np.float64)
        if t_s.shape != (m.shape[0],):
            raise InputError(f"t must hold one time (s) per mag row ({m.shape[0]}), got shape {t_s.shape}")
    return Recording(mag=m, units=units, t_s=t_s, accel_mps2=a, gyro_rad_s=g, source=source)


def _rows(name: str, value: npt.ArrayLike, n: int | None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an (N, 3) array of numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must be an (N, 3) array, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise InputError(f"{name} has {arr.shape[0]} rows, mag has {n}: give one row per magnetometer reading")
    return arr


__all__ = ["ACCEL_UNITS", "GYRO_UNITS", "calibrate", "recording_from_arrays"]
