"""ArduPilot .param export, proven by applying ArduPilot's own correction to raw samples."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from compasscal.core.errors import ExportError
from compasscal.export import ExportOptions, RotationLossError, export_calibration, heading_cost, polar_decomposition
from compasscal.export.ardupilot import ardupilot_parameters
from _support.export_helpers import S_UT, make_cal, raw_samples, rel_diff, rotation


def load_param_file(path):
    """Parse the file back with pymavlink's own loader (what MAVProxy's 'param load' uses)."""
    from pymavlink.mavparm import MAVParmDict

    params = MAVParmDict()
    assert params.load(str(path), mav=None)
    return dict(params)


def ardupilot_correct_field(raw_mgauss, p, sfx=""):
    """libraries/AP_Compass/AP_Compass_Backend.cpp AP_Compass_Backend::correct_field, vectorised in numpy:
    mag += offsets; if (have_scale_factor) mag *= scale_factor; mag = mat * mag (motor offsets zero)."""
    ofs = np.array([p[f"COMPASS_OFS{sfx}_{a}"] for a in "XYZ"])
    dia = np.array([p[f"COMPASS_DIA{sfx}_{a}"] for a in "XYZ"])
    odi = np.array([p[f"COMPASS_ODI{sfx}_{a}"] for a in "XYZ"])
    scale = p.get(f"COMPASS_SCALE{sfx}", 0.0)
    mag = raw_mgauss + ofs
    if 0.85 <= scale <= 1.4:  # Compass::have_scale_factor, COMPASS_MIN/MAX_SCALE_FACTOR (CompassCalibrator.h)
        mag = mag * scale
    mat = np.array([[dia[0], odi[0], odi[1]], [odi[0], dia[1], odi[2]], [odi[1], odi[2], dia[2]]])
    return mag @ mat.T


@pytest.mark.parametrize("units,to_mgauss", [("uT", 10.0), ("nT", 0.01), ("gauss", 1000.0), ("mgauss", 1.0)])
def test_symmetric_calibration_round_trip(tmp_path, units, to_mgauss):
    cal = make_cal(units=units, offset=np.array([12.0, -30.0, 5.0]) / to_mgauss * 10,
                   strength=500.0 / to_mgauss)
    raw = raw_samples(cal)
    path = tmp_path / "compass.param"
    assert export_calibration(cal, "ardupilot", path) == []
    p = load_param_file(path)
    # frame sensor: no rotation determined, COMPASS_ORIENT left as it is
    assert set(p) == {f"COMPASS_{s}_{a}" for s in ("OFS", "DIA", "ODI") for a in "XYZ"} | {"COMPASS_SCALE"}
    out = ardupilot_correct_field(raw * to_mgauss, p)
    assert rel_diff(out, cal.apply(raw) * to_mgauss) <= 1e-6
    assert p["COMPASS_OFS_X"] == pytest.approx(-120.0)  # ArduPilot adds offsets: OFS = -o, in mGauss
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 500.0, rtol=1e-6)  # physical mGauss out


def test_file_format_name_value_lines(tmp_path):
    path = tmp_path / "c.param"
    export_calibration(make_cal(), "ardupilot", path)
    lines = path.read_text().splitlines()
    body = [ln for ln in lines if not ln.startswith("#")]
    assert all(len(ln.split(",")) == 2 for ln in body) and len(body) == 10
    assert body[0].startswith("COMPASS_OFS_X,")


@pytest.mark.parametrize("instance,sfx", [(1, ""), (2, "2"), (3, "3")])
def test_instance_naming(tmp_path, instance, sfx):
    cal = make_cal()
    path = tmp_path / f"c{instance}.param"
    export_calibration(cal, "ardupilot", path, instance=instance)
    p = load_param_file(path)
    assert f"COMPASS_OFS{sfx}_X" in p and f"COMPASS_DIA{sfx}_Z" in p and f"COMPASS_ODI{sfx}_Y" in p
    assert f"COMPASS_SCALE{sfx}" in p
    raw = raw_samples(cal)
    assert rel_diff(ardupilot_correct_field(raw * 10, p, sfx), cal.apply(raw) * 10) <= 1e-6


@pytest.mark.parametrize("instance", [0, 4])
def test_bad_instance(tmp_path, instance):
    with pytest.raises(ExportError, match=r"out of range for --format ardupilot: valid 1\.\.3 \(1-based"):
        export_calibration(make_cal(), "ardupilot", tmp_path / "x.param", instance=instance)
    assert not (tmp_path / "x.param").exists()


def test_rotation_loss_refused_then_written_with_its_cost(tmp_path):
    r = rotation([0.3, -0.2, 1.0], 4.0)
    cal = make_cal(matrix=r @ S_UT, frame="accelerometer", quality={"dip_deg": 65.0})
    path = tmp_path / "rot.param"
    with pytest.raises(RotationLossError, match=r"ROTATION_NONE nearest .* leaves 4\.000 deg unexpressed.*"
                                                r"more than --max-heading-error 3 deg.*COMPASS_ORIENT = 101") as err:
        export_calibration(cal, "ardupilot", path)
    assert err.value.exit_code == 3 and not path.exists()
    with pytest.warns(UserWarning, match="leaves 4.000 deg unexpressed"):
        notes = export_calibration(cal, "ardupilot", path, options=ExportOptions(allow_rotation_loss=True))
    text = path.read_text()
    assert "# WARNING: ArduPilot: the orientation 0 ROTATION_NONE" in text and "--allow-rotation-loss" in text
    r_got, s = polar_decomposition(cal.matrix)
    np.testing.assert_allclose(s, S_UT, atol=1e-12)
    np.testing.assert_allclose(r_got, r, atol=1e-12)
    p = load_param_file(path)
    raw = raw_samples(cal)
    out = ardupilot_correct_field(raw * 10, p)
    assert rel_diff(out, (raw - cal.offset) @ s.T * 10) <= 1e-6   # equals S (m - o), not W (m - o)
    assert rel_diff(out, cal.apply(raw) * 10) > 1e-3
    # the reported heading cost is the worst heading change over yaw at level at the stated dip
    cost = heading_cost(cal.matrix, s, 65.0)
    assert f"{cost:.3f} deg of heading at level (dip 65 deg)" in notes[0]
    psi = np.radians(np.arange(0, 360, 0.05))
    dip = np.radians(65.0)
    c = np.column_stack([np.cos(dip) * np.cos(psi), -np.cos(dip) * np.sin(psi), np.full_like(psi, np.sin(dip))])
    v = c @ r  # R^T c, row-wise
    err = np.degrees(np.angle(np.exp(1j * (np.arctan2(-v[:, 1], v[:, 0]) - psi))))
    assert cost == pytest.approx(np.max(np.abs(err)), abs=1e-3)
    assert 2.0 < cost < 10.0


def test_pure_yaw_rotation_costs_its_angle():
    r = rotation([0, 0, 1], 3.0)
    _, s = polar_decomposition(r @ S_UT)
    assert heading_cost(r @ S_UT, s, 60.0) == pytest.approx(3.0, abs=1e-6)


def test_counts_need_scale(tmp_path):
    cal = make_cal(units="counts", matrix=S_UT, offset=(130.0, -327.0, 54.5), strength=545.0)
    with pytest.raises(ExportError, match="--counts-per-gauss"):
        export_calibration(cal, "ardupilot", tmp_path / "n.param")
    assert not (tmp_path / "n.param").exists()
    path = tmp_path / "y.param"
    export_calibration(cal, "ardupilot", path, counts_per_gauss=1090.0)
    p = load_param_file(path)
    raw = raw_samples(cal)
    to_mg = 1000.0 / 1090.0
    assert rel_diff(ardupilot_correct_field(raw * to_mg, p), cal.apply(raw) * to_mg) <= 1e-6
    with pytest.raises(ExportError, match="positive"):
        ardupilot_parameters(cal, counts_per_gauss=-1.0)


def test_far_from_identity_warns(tmp_path):
    cal = make_cal(matrix=S_UT * 0.5, strength=25.0)  # inside CompassCalibrator's 0.2..5, far from identity
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_calibration(cal, "ardupilot", tmp_path / "u.param")
    assert any("far from identity" in str(w.message) for w in caught)


def test_motor_compensation_is_written_with_the_iron_only_when_the_fit_has_it(tmp_path):
    export_calibration(make_cal(), "ardupilot", tmp_path / "a.param")
    assert not any(k.startswith("COMPASS_MOT") for k in load_param_file(tmp_path / "a.param"))
    assert "are not written: the fit has no interference term" in (tmp_path / "a.param").read_text()
    cal = make_cal(interference={"signal": "current", "coefficients": [0.2, -0.1, 0.05], "units": "uT per A"})
    export_calibration(cal, "ardupilot", tmp_path / "b.param")
    text = (tmp_path / "b.param").read_text()
    written = load_param_file(tmp_path / "b.param")
    assert written["COMPASS_MOTCT"] == 2.0 and "MOT* (motor compensation) is left" not in text  # no contradiction
    raw = raw_samples(cal)
    current = np.linspace(0.0, 40.0, raw.shape[0])
    mot = np.array([written[f"COMPASS_MOT_{a}"] for a in "XYZ"])
    # correct_field: the iron correction, then mag += motor_offset (COMPASS_MOT * current for MOTCT 2)
    firmware = ardupilot_correct_field(raw * 10, written) + current[:, None] * mot
    assert rel_diff(firmware, cal.apply(raw, current) * 10) <= 1e-6


def test_one_heading_limit_for_calibrate_flight_and_export(tmp_path):
    """The rotation an export drops is judged by the limit calibrate and flight refuse a calibration at
    (core.limits.MAX_HEADING_ERROR_DEG), in the API and in every command's default."""
    from compasscal.cli.parser import build_parser
    from compasscal.core.limits import MAX_HEADING_ERROR_DEG

    assert ExportOptions().max_heading_error_deg == MAX_HEADING_ERROR_DEG
    parser = build_parser(load=["calibrate", "flight", "export"])
    defaults = {cmd: parser.parse_args(argv).max_heading_error for cmd, argv in (
        ("calibrate", ["calibrate", "r.csv"]), ("flight", ["flight", "l.bin", "-o", "c.json"]),
        ("export", ["export", "c.json", "--format", "ardupilot", "-o", "c.param"]))}
    assert defaults == dict.fromkeys(defaults, MAX_HEADING_ERROR_DEG)
    # a 1.5 deg rotation about the vertical costs ~1.5 deg of heading: within the limit, written with its cost
    cal = make_cal(matrix=rotation([0.0, 0.0, 1.0], 1.5) @ S_UT, frame="accelerometer", quality={"dip_deg": 65.0})
    with pytest.warns(UserWarning, match=r"leaves 1\.500 deg unexpressed, which costs up to 1\.5\d* deg"):
        export_calibration(cal, "ardupilot", tmp_path / "r.param")
    assert (tmp_path / "r.param").exists()
