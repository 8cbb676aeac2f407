"""A parameter below a float32 parameter's resolution is written as 0, the same rule for ArduPilot and PX4 (stop
39: ``flight px4_sitl_tagged_params.ulg`` then ``export --format px4`` wrote CAL_MAG0_ZODIAG 1.37101773e-24): below
eps32 x the magnitude it acts with it changes nothing the firmware computes; one just above is kept."""

from __future__ import annotations

import numpy as np

from compasscal.export import export_calibration
from _support.export_helpers import make_cal
from test_export_ardupilot import load_param_file
from test_export_px4 import load_qgc_params

EPS32 = float(np.finfo(np.float32).eps)


def _cal():
    s = np.diag([1.02, 0.98, 1.0])
    s[1, 2] = s[2, 1] = 1.37e-24             # float noise of a composition
    s[0, 2] = s[2, 0] = 5.0 * EPS32          # small, but above the resolution at the matrix's 1.02: kept
    return make_cal(matrix=s, offset=(12.0, 1e-22, -3.0), strength=50.0)


def _lines(path, name):
    return [ln for ln in path.read_text().splitlines() if name in ln and not ln.startswith("#")]


def test_px4_writes_float_noise_as_zero(tmp_path):
    export_calibration(_cal(), "px4", tmp_path / "c.params")
    p = load_qgc_params(tmp_path / "c.params")
    assert p["CAL_MAG0_ZODIAG"] == 0.0 and _lines(tmp_path / "c.params", "ZODIAG")[0].split("\t")[3] == "0"
    assert p["CAL_MAG0_YODIAG"] == np.float32(5.0 * EPS32)      # kept: above the resolution
    assert p["CAL_MAG0_YOFF"] == 0.0 and p["CAL_MAG0_XOFF"] != 0.0


def test_ardupilot_writes_float_noise_as_zero(tmp_path):
    export_calibration(_cal(), "ardupilot", tmp_path / "c.param")
    p = load_param_file(tmp_path / "c.param")
    assert p["COMPASS_ODI_Z"] == 0.0 and _lines(tmp_path / "c.param", "COMPASS_ODI_Z")[0].endswith(",0")
    assert p["COMPASS_ODI_Y"] != 0.0
    assert p["COMPASS_OFS_Y"] == 0.0 and p["COMPASS_OFS_X"] != 0.0
