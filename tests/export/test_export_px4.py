"""PX4 export, proven by applying PX4's own correction to raw samples."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.core.errors import ExportError
from compasscal.export import ExportOptions, export_calibration, polar_decomposition
from _support.export_helpers import S_UT, make_cal, raw_samples, rel_diff, rotation


#: PX4's own declarations of every parameter the exporter may write (src/modules/sensors/module.yaml: CAL_MAG${i}_ID
#: "type: int32", _PRIO / _ROT "type: enum" (int32), _XOFF.._ZODIAG, _XCOMP.. and _ROLL/_PITCH/_YAW "type: float";
#: sensor_params_mag.c PARAM_DEFINE_INT32(CAL_MAG_COMP_TYP, 0); ekf2 PARAM_DEFINE_FLOAT(EKF2_MAG_DELAY, 0)):
#: MAV_PARAM_TYPE_INT32 = 6, MAV_PARAM_TYPE_REAL32 = 9
PX4_DECLARED_TYPES = {
    **{f"CAL_MAG{n}_{k}": "6" for n in range(4) for k in ("ID", "PRIO", "ROT")},
    **{f"CAL_MAG{n}_{a}{k}": "9" for n in range(4) for a in "XYZ" for k in ("OFF", "SCALE", "ODIAG", "COMP")},
    **{f"CAL_MAG{n}_{k}": "9" for n in range(4) for k in ("ROLL", "PITCH", "YAW")},
    "CAL_MAG_COMP_TYP": "6", "EKF2_MAG_DELAY": "9",
}


def load_qgc_params(path):
    """QGC parameter file: '# ...' comments, then 'vehicle<TAB>component<TAB>name<TAB>value<TAB>type'; every
    parameter must carry the type PX4 declares for it (QGC refuses or misreads one of another type)."""
    params = {}
    for line in path.read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        vehicle, component, name, value, ptype = line.split("\t")
        assert (vehicle, component) == ("1", "1")
        assert ptype == PX4_DECLARED_TYPES[name], f"{name} written as type {ptype}"
        params[name] = int(value) if ptype == "6" else float(np.float32(value))
    return params


def px4_correct(data_gauss, p, n=0):
    """src/lib/sensor_calibration/Magnetometer.hpp calibration::Magnetometer::Correct, in numpy:
    _rotation * (_scale * ((data + _power * _power_compensation) - _offset)), rotation identity, no power comp.
    _scale from set_scale (diagonal) and set_offdiagonal ((0,1),(0,2),(1,2) mirrored) in Magnetometer.cpp."""
    off = np.array([p[f"CAL_MAG{n}_{a}OFF"] for a in "XYZ"])
    d = [p[f"CAL_MAG{n}_{a}SCALE"] for a in "XYZ"]
    o = [p[f"CAL_MAG{n}_{a}ODIAG"] for a in "XYZ"]
    scale = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    rotation = np.eye(3)
    return ((data_gauss - off) @ scale.T) @ rotation.T


@pytest.mark.parametrize("units,to_gauss", [("uT", 0.01), ("gauss", 1.0), ("mgauss", 1e-3), ("nT", 1e-5)])
def test_round_trip(tmp_path, units, to_gauss):
    cal = make_cal(units=units, offset=np.array([0.12, -0.3, 0.05]) / to_gauss, strength=0.5 / to_gauss)
    path = tmp_path / "mag.params"
    assert export_calibration(cal, "px4", path) == []
    p = load_qgc_params(path)
    assert p["CAL_MAG0_XOFF"] == pytest.approx(0.12, rel=1e-6)  # PX4 subtracts: OFF = o, gauss
    raw = raw_samples(cal)
    out = px4_correct(raw * to_gauss, p)
    assert rel_diff(out, cal.apply(raw) * to_gauss) <= 1e-6


def test_slot_naming_and_range(tmp_path):
    path = tmp_path / "m2.params"
    export_calibration(make_cal(), "px4", path, instance=2)
    p = load_qgc_params(path)
    assert sorted(p) == sorted(f"CAL_MAG2_{a}{k}" for a in "XYZ" for k in ("OFF", "SCALE", "ODIAG"))
    raw = raw_samples(make_cal())
    assert rel_diff(px4_correct(raw * 0.01, p, 2), make_cal().apply(raw) * 0.01) <= 1e-6
    with pytest.raises(ExportError, match=r"out of range for --format px4: valid 0\.\.3 \(0-based"):
        export_calibration(make_cal(), "px4", tmp_path / "m4.params", instance=4)


def test_rotation_symmetric_part(tmp_path):
    r = rotation([1.0, 0.5, 0.2], 2.5)
    cal = make_cal(matrix=r @ S_UT, frame="accelerometer")
    path = tmp_path / "rot.params"
    with pytest.warns(UserWarning, match="ROTATION_NONE nearest the calibration's 2.50 deg mounting rotation"):
        export_calibration(cal, "px4", path, options=ExportOptions(allow_rotation_loss=True))
    assert "# WARNING:" in path.read_text()
    _, s = polar_decomposition(cal.matrix)
    raw = raw_samples(cal)
    assert rel_diff(px4_correct(raw * 0.01, load_qgc_params(path)), (raw - cal.offset) @ s.T * 0.01) <= 1e-6


def test_counts(tmp_path):
    cal = make_cal(units="counts", offset=(130.0, -327.0, 54.5), strength=545.0)
    with pytest.raises(ExportError, match="raw counts"):
        export_calibration(cal, "px4", tmp_path / "n.params")
    path = tmp_path / "y.params"
    export_calibration(cal, "px4", path, counts_per_gauss=1090.0)
    raw = raw_samples(cal)
    assert rel_diff(px4_correct(raw / 1090.0, load_qgc_params(path)), cal.apply(raw) / 1090.0) <= 1e-6
