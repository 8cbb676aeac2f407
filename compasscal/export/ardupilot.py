"""ArduPilot ``.param`` file: COMPASS_OFS*, COMPASS_DIA*, COMPASS_ODI*, COMPASS_SCALE* for one compass.

ArduPilot's correction (libraries/AP_Compass/AP_Compass_Backend.cpp, ``AP_Compass_Backend::correct_field``)::

    mag += offsets;                       // COMPASS_OFS{,2,3}_{X,Y,Z}, mGauss -- ArduPilot ADDS the offsets
    if (have_scale_factor(i)) mag *= scale_factor;   // COMPASS_SCALE{,2,3}, used when 0.85 <= s <= 1.4
    mat = [[DIA_X, ODI_X, ODI_Y], [ODI_X, DIA_Y, ODI_Z], [ODI_Y, ODI_Z, DIA_Z]];   // symmetric
    mag = mat * mag;
    mag += motor_offset;                  // COMPASS_MOT*, not touched here

so with compasscal's ``W (raw - o)``: OFS = -o (mGauss), DIA = diag(S), ODI = (S01, S02, S12), SCALE = 1.
Parameter names per compass (AP_Compass.cpp ``Compass::var_info``): "OFS", "OFS2", "OFS3", "DIA"/"DIA2"/"DIA3",
"ODI"/"ODI2"/"ODI3", "SCALE"/"SCALE2"/"SCALE3"; vector parameters get _X/_Y/_Z. The correction is applied after
``rotate_field`` (COMPASS_ORIENTn / AHRS_ORIENTATION), i.e. in body axes: the calibration must be of readings in
those axes (as the DataFlash reader returns them).

File format: one ``NAME,VALUE`` per line, ``#`` comments -- what Mission Planner writes and both Mission Planner
and MAVProxy/pymavlink (``mavparm.MAVParmDict.load``: strips ``#`` comments, accepts ',' or blanks) load.
"""

from __future__ import annotations

import os

from .._version import __version__
from ..atomic import write_text_atomic
from ..calibration import Calibration
from . import ARDUPILOT_LIMITS, AutopilotForm, autopilot_form, check_autopilot_form, check_instance, fmt_float


def _suffix(instance: int) -> str:
    check_instance("ardupilot", instance)
    return "" if instance == 1 else str(instance)


def ardupilot_parameters(cal: Calibration, *, instance: int = 1,
                         counts_per_gauss: float | None = None) -> tuple[dict[str, float], AutopilotForm]:
    """Parameter name -> value for compass ``instance`` (1..3), and the form they express."""
    sfx = _suffix(instance)
    form = autopilot_form(cal, "mgauss", counts_per_gauss, label="ArduPilot")
    s, o = form.matrix, form.offset
    params: dict[str, float] = {}
    for i, axis in enumerate("XYZ"):
        params[f"COMPASS_OFS{sfx}_{axis}"] = float(-o[i])  # ArduPilot adds offsets: field += OFS
    for i, axis in enumerate("XYZ"):
        params[f"COMPASS_DIA{sfx}_{axis}"] = float(s[i, i])
    for axis, (i, j) in zip("XYZ", ((0, 1), (0, 2), (1, 2))):
        params[f"COMPASS_ODI{sfx}_{axis}"] = float(s[i, j])
    params[f"COMPASS_SCALE{sfx}"] = 1.0
    return params, form


def param_file_text(cal: Calibration, *, instance: int = 1,
                    counts_per_gauss: float | None = None) -> tuple[str, list[str]]:
    params, form = ardupilot_parameters(cal, instance=instance, counts_per_gauss=counts_per_gauss)
    notes = list(form.notes) + check_autopilot_form(form, ARDUPILOT_LIMITS)
    lines = [
        f"# compasscal {__version__}: magnetometer calibration for ArduPilot compass {instance}",
        f"# model {cal.model}, frame {cal.frame}, field strength {form.field_strength:.6g} mGauss",
        "# ArduPilot applies (AP_Compass_Backend.cpp correct_field): field += OFS; field *= SCALE;",
        "#   field = [[DIA_X,ODI_X,ODI_Y],[ODI_X,DIA_Y,ODI_Z],[ODI_Y,ODI_Z,DIA_Z]] * field   (mGauss, body axes)",
        "# COMPASS_MOT* (motor compensation) and COMPASS_ORIENT* are left as they are.",
    ]
    lines += [f"# WARNING: {n}" for n in notes]
    lines += [f"{name},{fmt_float(value)}" for name, value in params.items()]
    return "\n".join(lines) + "\n", notes


def write_param_file(cal: Calibration, path: str | os.PathLike, *, instance: int = 1,
                     counts_per_gauss: float | None = None) -> list[str]:
    """Write the .param file atomically; return the warnings (also written into the file as comments)."""
    text, notes = param_file_text(cal, instance=instance, counts_per_gauss=counts_per_gauss)
    write_text_atomic(path, text)
    return notes
