"""A compass mounted rotated: the exported parameters, applied with each firmware's own formula and rotation
matrices (transcribed here from the firmware, not taken from compasscal), reproduce the calibration's output.

ArduPilot (AP_Compass_Backend.cpp accumulate_sample): rotate_field (Vector3::rotate(COMPASS_ORIENTn), or for
ROTATION_CUSTOM_1 the matrix AP_CustomRotation::init builds with Matrix3::from_euler(CUST_ROT1_*)), then
correct_field: field += OFS; field *= SCALE; field = [[DIA..ODI]] * field.
PX4 (Magnetometer.hpp Correct): _rotation * (_scale * (data - _offset)), _rotation = get_rot_matrix(CAL_MAGn_ROT) =
Dcmf(Eulerf(rot_lookup[rot])) or, for ROTATION_CUSTOM (100), Dcmf(Eulerf(CAL_MAGn_ROLL, PITCH, YAW)).
"""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.pipeline import calibrate
from compasscal.export import ExportOptions, RotationLossError, export_calibration
from compasscal.simulation import simulate
from _support.export_helpers import S_UT, make_cal, rel_diff
from test_export_ardupilot import ardupilot_correct_field, load_param_file
from test_export_px4 import load_qgc_params, px4_correct

# libraries/AP_Math/vector3.cpp Vector3<T>::rotate, the entries these tests use, as matrices (v' = M v)
ARDUPILOT_ROTATE = {
    0: np.eye(3),                                               # NONE
    2: np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float),    # YAW_90: tmp = x; x = -y; y = tmp
    8: np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float),   # ROLL_180: y = -y; z = -z
    10: np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]], float),   # ROLL_180_YAW_90: tmp = x; x = y; y = tmp; z = -z
}
# src/lib/conversion/rotation.h rot_lookup[] {roll, pitch, yaw} of the same entries
PX4_ROT_LOOKUP = {2: (0, 0, 90), 8: (180, 0, 0), 10: (180, 0, 90)}


def from_euler_f32(roll_deg, pitch_deg, yaw_deg):
    """ArduPilot Matrix3::from_euler / PX4 matrix::Dcm(Euler), in float32 like the firmware."""
    r, p, y = (np.float32(np.radians(np.float32(a))) for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
                     [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
                     [-sp, sr * cp, cr * cp]], dtype=np.float32).astype(np.float64)


def ardupilot_field(raw_mgauss, p, sfx=""):
    orient = int(p.get(f"COMPASS_ORIENT{sfx}", 0))
    if orient in (101, 102):
        n = orient - 100
        m = from_euler_f32(p[f"CUST_ROT{n}_ROLL"], p[f"CUST_ROT{n}_PITCH"], p[f"CUST_ROT{n}_YAW"])
        assert p["CUST_ROT_ENABLE"] == 1
    elif orient == 100:   # the older ROTATION_CUSTOM: COMPASS_CUS_* (AP_Compass_Backend _custom_external_rotation)
        m = from_euler_f32(p["COMPASS_CUS_ROLL"], p["COMPASS_CUS_PIT"], p["COMPASS_CUS_YAW"])
    else:
        m = ARDUPILOT_ROTATE[orient]
    return ardupilot_correct_field(raw_mgauss @ m.T, p, sfx)


def px4_field(raw_gauss, p, n=0):
    rot = p[f"CAL_MAG{n}_ROT"]
    if rot == 100:
        m = from_euler_f32(p[f"CAL_MAG{n}_ROLL"], p[f"CAL_MAG{n}_PITCH"], p[f"CAL_MAG{n}_YAW"])
    else:
        m = from_euler_f32(*PX4_ROT_LOOKUP[rot])
    return px4_correct(raw_gauss, p, n) @ m.T  # px4_correct applies the identity rotation


def px4_unknown_mounting(cal, path, **kw):
    """A PX4 export of a calibration whose log does not tell internal from external (here: no log at all): the
    rotation is written, with one warning stating what it would cost on an internal magnetometer (where PX4 applies
    SENS_BOARD_ROT instead, assumed 0). Returns that stated cost (deg)."""
    with pytest.warns(UserWarning, match="whether this one is internal is not known"):
        notes = export_calibration(cal, "px4", path, **kw)
    assert len(notes) == 1 and "SENS_BOARD_ROT 0 (assumed)" in notes[0]
    return float(notes[0].split("costs up to ")[1].split(" deg")[0])


def mounted(roll_deg, pitch_deg, yaw_deg, seed=3):
    """A simulated recording of a compass mounted with this rotation (sensor -> body, Rz Ry Rx), and the exact
    calibration of it: W = (K R^T)^-1 with K the soft iron, so W (m - o) is the body-frame field."""
    r_mount = from_euler_f32(roll_deg, pitch_deg, yaw_deg)
    distortion = np.linalg.inv(S_UT) @ r_mount.T   # m = K R^T b_body + o
    sim = simulate(1500, motion="sphere", distortion=distortion, offset=np.array([12.0, -30.0, 5.0]), seed=seed)
    cal = make_cal(matrix=np.linalg.inv(distortion), frame="accelerometer", quality={"dip_deg": 60.0})
    return sim, cal


@pytest.mark.parametrize("rpy,value", [((0, 0, 90), 2), ((180, 0, 0), 8), ((180, 0, 90), 10)])
def test_grid_mounting_exports_exactly(tmp_path, rpy, value):
    sim, cal = mounted(*rpy)
    raw = sim.recording.mag
    assert rel_diff(cal.apply(raw), sim.field_body) < 0.05  # the calibration is right (up to the noise)
    ap, px = tmp_path / "a.param", tmp_path / "p.params"
    assert export_calibration(cal, "ardupilot", ap) == []
    # on an internal magnetometer PX4 would drop the whole mounting rotation: at level a yaw of 90 deg, or a roll
    # of 180 deg (which mirrors heading: up to 180 deg), is that much heading
    assert px4_unknown_mounting(cal, px) == pytest.approx(90.0 if rpy == (0, 0, 90) else 180.0, abs=0.05)
    p, q = load_param_file(ap), load_qgc_params(px)
    assert p["COMPASS_ORIENT"] == value and q["CAL_MAG0_ROT"] == value
    assert rel_diff(ardupilot_field(raw * 10, p), cal.apply(raw) * 10) <= 1e-6
    assert rel_diff(px4_field(raw * 0.01, q), cal.apply(raw) * 0.01) <= 1e-6
    # ArduPilot's offsets act in body axes: OFS = -R o, not -o
    np.testing.assert_allclose([p[f"COMPASS_OFS_{a}"] for a in "XYZ"], -from_euler_f32(*rpy) @ cal.offset * 10,
                               atol=1e-4)


def test_off_grid_mounting_refused_lossy_or_custom(tmp_path):
    sim, cal = mounted(181.0, 2.0, 92.0)  # roll 180 yaw 90 and 3 deg off the grid
    raw = sim.recording.mag
    with pytest.raises(RotationLossError, match=r"10 ROTATION_ROLL_180_YAW_90 nearest .* leaves 2\.\d+ deg "
                                                r"unexpressed, which costs up to [\d.]+ deg of heading") as err:
        export_calibration(cal, "ardupilot", tmp_path / "no.param")
    assert err.value.exit_code == 3 and not (tmp_path / "no.param").exists()
    with pytest.raises(RotationLossError, match="CAL_MAG0_ROT = 100 with CAL_MAG0_ROLL/PITCH/YAW"):
        export_calibration(cal, "px4", tmp_path / "no.params")

    # written anyway: the firmware's field is E R^T times compasscal's, E the enum matrix; the stated cost is its
    # worst heading error at level
    lossy = ExportOptions(allow_rotation_loss=True)
    with pytest.warns(UserWarning, match="written anyway"):
        notes = export_calibration(cal, "ardupilot", tmp_path / "l.param", options=lossy)
    p = load_param_file(tmp_path / "l.param")
    r_true = from_euler_f32(181.0, 2.0, 92.0)
    error = ARDUPILOT_ROTATE[10] @ r_true.T
    assert rel_diff(ardupilot_field(raw * 10, p), cal.apply(raw) @ error.T * 10) <= 1e-5
    psi = np.radians(np.arange(0, 360, 0.1))
    c = np.column_stack([np.cos(np.radians(60)) * np.cos(psi), -np.cos(np.radians(60)) * np.sin(psi),
                         np.full_like(psi, np.sin(np.radians(60)))])
    v = c @ error.T
    worst = np.max(np.abs(np.degrees(np.angle(np.exp(1j * (np.arctan2(-v[:, 1], v[:, 0]) - psi))))))
    stated = float(notes[0].split("costs up to ")[1].split(" deg")[0])
    assert stated == pytest.approx(worst, abs=2e-3) and stated > 1.0

    # custom: exact, in both firmwares
    custom = ExportOptions(rotation="custom")
    assert export_calibration(cal, "ardupilot", tmp_path / "c.param", options=custom) == []
    assert px4_unknown_mounting(cal, tmp_path / "c.params", options=custom) > 90.0
    p, q = load_param_file(tmp_path / "c.param"), load_qgc_params(tmp_path / "c.params")
    assert p["COMPASS_ORIENT"] == 101 and q["CAL_MAG0_ROT"] == 100
    assert rel_diff(ardupilot_field(raw * 10, p), cal.apply(raw) * 10) <= 2e-6
    assert rel_diff(px4_field(raw * 0.01, q), cal.apply(raw) * 0.01) <= 2e-6
    assert "nearest orientation 10 ROTATION_ROLL_180_YAW_90" in (tmp_path / "c.param").read_text()


def test_pipeline_fit_of_a_flipped_compass_exports_exactly(tmp_path):
    """Through calibrate(): the fitted W of a compass mounted upside down and yawed 90 deg (3 deg off) exports so
    that each firmware reproduces compasscal's calibrated field on the raw samples."""
    sim, truth = mounted(181.0, 2.0, 92.0, seed=5)
    cal = calibrate(sim.recording)
    assert cal.frame == "accelerometer"
    raw = sim.recording.mag
    custom = ExportOptions(rotation="custom")
    export_calibration(cal, "ardupilot", tmp_path / "c.param", options=custom)
    export_calibration(cal, "px4", tmp_path / "c.params", options=custom)
    assert rel_diff(ardupilot_field(raw * 10, load_param_file(tmp_path / "c.param")), cal.apply(raw) * 10) <= 2e-6
    assert rel_diff(px4_field(raw * 0.01, load_qgc_params(tmp_path / "c.params")), cal.apply(raw) * 0.01) <= 2e-6
    # and the fitted rotation is the mounting (to the noise: 0.3 uT on 50 uT over 1500 samples)
    from compasscal.export import polar_decomposition
    r_fit, _ = polar_decomposition(cal.matrix)
    angle = np.degrees(np.arccos(np.clip((np.trace(r_fit.T @ from_euler_f32(181.0, 2.0, 92.0)) - 1) / 2, -1, 1)))
    assert angle < 0.3


def test_sysid_compid_and_offsets_max(tmp_path):
    path = tmp_path / "v.params"
    export_calibration(make_cal(), "px4", path, options=ExportOptions(sysid=7, compid=1))
    rows = [ln.split("\t") for ln in path.read_text().splitlines() if not ln.startswith("#")]
    assert rows and all(r[:2] == ["7", "1"] for r in rows)
    with pytest.raises(Exception, match="MAVLink id 1..255"):
        ExportOptions(sysid=0)
    # offsets of 2065 mGauss: refused at the default COMPASS_OFFS_MAX 1800, accepted at a raised 2500
    big = make_cal(offset=(150.0, 140.0, 50.0))  # uT -> 1500, 1400, 500 mGauss: length 2112
    with pytest.raises(Exception, match="COMPASS_OFFS_MAX"):
        export_calibration(big, "ardupilot", tmp_path / "b.param")
    export_calibration(big, "ardupilot", tmp_path / "b.param", options=ExportOptions(offsets_max_mgauss=2500))
    assert "COMPASS_OFFS_MAX 2500" in (tmp_path / "b.param").read_text()
    with pytest.raises(Exception, match="500..3000"):
        ExportOptions(offsets_max_mgauss=4000)


def test_field_strength_from_the_model_at_a_recorded_site(tmp_path):
    from compasscal.geomag import field

    site = {"lat_deg": 47.4, "lon_deg": 8.5, "alt_km": 0.5, "date": "2026-05-01"}
    cal = make_cal(metadata={"provenance": {"source_format": "csv", "site": site}})
    export_calibration(cal, "px4", tmp_path / "s.params")
    text = (tmp_path / "s.params").read_text()
    assert "WMM2025 intensity" in text
    total_gauss = float(field(47.4, 8.5, 0.5, "2026-05-01").total_nT) * 1e-5
    raw = cal.invert(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]) * cal.field_strength)
    out = px4_correct(raw * 0.01, load_qgc_params(tmp_path / "s.params"))  # frame sensor: no CAL_MAG0_ROT
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), total_gauss, rtol=1e-6)
    # without a site: the fitted radius, and the file says so
    export_calibration(make_cal(), "px4", tmp_path / "n.params")
    assert "records no site" in (tmp_path / "n.params").read_text()


def _stated_cost(notes: list[str]) -> float:
    return float(notes[0].split("costs up to ")[1].split(" deg")[0])


def test_rotation_loss_is_costed_at_the_dip_the_prediction_measured(tmp_path):
    # a sensor-frame fit has no fitted dip; its prediction measured the recording's (BROAD: ~69 deg). The rotation
    # loss is costed there, not at DEFAULT_DIP_DEG's 60 deg, where a horizontal error's heading cost is tan(dip)
    # times smaller (referee finding F9: the default export's refusals were understated ~1.5x)
    from compasscal.geometry.orientations import rotation_heading_cost_deg

    _, cal = mounted(181.0, 2.0, 92.0)
    lossy = ExportOptions(allow_rotation_loss=True)
    costs = {}
    for dip in (60.0, 70.0):
        measured = make_cal(matrix=cal.matrix, frame="accelerometer",
                            quality={"predicted_heading_error_deg": {"level": 1.0, "tilt30": 1.5,
                                                                      "dip_deg_assumed": dip}})
        with pytest.warns(UserWarning, match="written anyway"):
            costs[dip] = _stated_cost(export_calibration(measured, "ardupilot", tmp_path / f"{dip}.param",
                                                         options=lossy))
    r_true = from_euler_f32(181.0, 2.0, 92.0)
    error_t = (ARDUPILOT_ROTATE[10] @ r_true.T).T
    for dip, stated in costs.items():
        assert stated == pytest.approx(rotation_heading_cost_deg(error_t, dip, 3600), abs=2e-3)
    assert costs[70.0] > 1.3 * costs[60.0]
