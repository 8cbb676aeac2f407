"""PX4 residual mode: a fit of readings that already carry the onboard calibration, exported composed with it.

Raw readings r are made, the log's onboard calibration applied to them as PX4 does (``b = A S0 (r - o0)``, A the
board rotation and levelling of an internal magnetometer or CAL_MAGn_ROT of an external one) to make the "logged"
readings, a known residual ``W (b - h)`` is the truth; the exported parameters, applied to r PX4's way
(Magnetometer.hpp ``Correct``: ``R (S ((r + power COMP) - OFF))``, R built here from Euler angles, not from
compasscal's tables), must give the truth to float32; where the log lacks what the composition needs, the refusal
names it and writes nothing."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.data.calibration import Calibration
from compasscal.export import ExportOptions, PredictedErrorRefused, ResidualRefused, export_calibration
from compasscal.io.ulog import _onboard_calibration
from test_export_px4 import load_qgc_params

#: float32 parameters (24-bit mantissa) of order 1 acting on a ~0.5 gauss field: a few 1e-8 gauss each; the bound
#: allows some twenty such roundings
FLOAT32_GAUSS = 1e-6
LEVEL_DEG = [1.5, -1.0, 2.0]                          # SENS_BOARD_X/Y/Z_OFF
S0 = np.array([[1.03, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])
O0 = np.array([0.05, -0.12, 0.08])                    # CAL_MAG0_X/Y/ZOFF, gauss
K = np.array([[0.99, -0.012, 0.004], [-0.012, 1.02, 0.006], [0.004, 0.006, 0.985]])   # the full scale wanted
H = np.array([0.011, -0.023, 0.017])                  # the residual's offset, gauss (logged frame)


def euler(roll=0.0, pitch=0.0, yaw=0.0) -> np.ndarray:
    """PX4's Dcmf(Eulerf(roll, pitch, yaw)) = Rz Ry Rx."""
    return Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).as_matrix()


#: PX4 Rotation enum entries used here (src/lib/conversion/rotation.h): 0 none, 2 yaw 90, 4 yaw 180
ENTRY = {0: euler(), 2: euler(yaw=90), 4: euler(yaw=180)}


def raw_readings(n=400, seed=3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return 0.45 * d / np.linalg.norm(d, axis=1, keepdims=True) + np.array([0.08, -0.1, 0.05])


def onboard(extra=None, *, odiag=True, rot=-1) -> dict:
    p = {"CAL_MAG0_ID": 396809, "CAL_MAG0_ROT": rot, "CAL_MAG_COMP_TYP": 0,
         **{f"CAL_MAG0_{a}OFF": O0[i] for i, a in enumerate("XYZ")},
         **{f"CAL_MAG0_{a}SCALE": S0[i, i] for i, a in enumerate("XYZ")},
         **{f"CAL_MAG0_{a}COMP": 0.0 for a in "XYZ"}}
    if odiag:
        p.update({f"CAL_MAG0_{a}ODIAG": S0[i, j] for a, (i, j) in zip("XYZ", ((0, 1), (0, 2), (1, 2)))})
    return {**p, **(extra or {})}


def residual(w, h, params, *, board=2, level=LEVEL_DEG, interference=None, **prov_extra) -> Calibration:
    """A flight fit ``w (b - h)`` of the logged (onboard-calibrated) readings of PX4 slot 0."""
    prov = {"source_format": "ulog", "autopilot": "px4", "instance": 0, "axes": {"mag": "frd", "accel": "frd"},
            "reader_axes": "frd", "onboard_calibration_applied": True, "calibration_slot": 0,
            "onboard_parameters": params, "board_rotation": board, "board_level_deg": list(level),
            "rotation_frame": "attitude", "other_corrections": {}, "mag_topic": "vehicle_magnetometer",
            "changed_during_log": [], **prov_extra}
    meta = {"provenance": prov, "flight": {"format": "ulog", "instance": 0, "residual_mode": True}}
    return Calibration(offset=np.asarray(h, float), matrix=np.asarray(w, float), field_strength=0.48, units="gauss",
                       model="flight-rotation", frame="accelerometer", metadata=meta, interference=interference)


def px4_applies(r, p, rotation, current_a=None) -> np.ndarray:
    off = np.array([p[f"CAL_MAG0_{a}OFF"] for a in "XYZ"])
    d = [p[f"CAL_MAG0_{a}SCALE"] for a in "XYZ"]
    o = [p.get(f"CAL_MAG0_{a}ODIAG", 0.0) for a in "XYZ"]
    scale = np.array([[d[0], o[0], o[1]], [o[0], d[1], o[2]], [o[1], o[2], d[2]]])
    data = r
    if p.get("CAL_MAG_COMP_TYP") == 2:      # battery current in kA (VehicleMagnetometer: current_a * 0.001)
        comp = np.array([p[f"CAL_MAG0_{a}COMP"] for a in "XYZ"])
        data = r + (np.asarray(current_a) * 0.001)[:, None] * comp
    return ((data - off) @ scale.T) @ rotation.T


def test_internal_magnetometer_composed_with_board_rotation_and_levelling(tmp_path):
    a = euler(*LEVEL_DEG) @ ENTRY[2]                  # internal: R_level R(SENS_BOARD_ROT 2)
    r = raw_readings()
    logged = (r - O0) @ S0.T @ a.T
    w = a @ K @ np.linalg.inv(S0) @ a.T               # the residual that makes the full scale K
    truth = (logged - H) @ w.T
    cal = residual(w, H, onboard())
    assert np.allclose(cal.apply(logged), truth)
    export_calibration(cal, "px4", tmp_path / "p.params")
    p = load_qgc_params(tmp_path / "p.params")
    assert "CAL_MAG0_ROT" not in p                    # an internal one follows SENS_BOARD_ROT whatever it says
    assert np.abs(px4_applies(r, p, a) - truth).max() < FLOAT32_GAUSS
    # the composition in numbers: S = K, OFF = o0 + S0^-1 A^T h
    assert np.allclose([p["CAL_MAG0_XSCALE"], p["CAL_MAG0_XODIAG"], p["CAL_MAG0_ZODIAG"]],
                       [K[0, 0], K[0, 1], K[1, 2]], atol=1e-6)
    assert np.allclose([p[f"CAL_MAG0_{x}OFF"] for x in "XYZ"], O0 + np.linalg.solve(S0, a.T @ H), atol=1e-7)
    assert "replace the vehicle's" in (tmp_path / "p.params").read_text()


def test_external_magnetometer_rotation_and_current_term(tmp_path):
    level = euler(*LEVEL_DEG)
    a = level @ ENTRY[2]                              # external, CAL_MAG0_ROT 2, levelled (PX4 1.12 on)
    r = raw_readings(seed=5)
    amps = np.linspace(5.0, 60.0, r.shape[0])
    logged = (r - O0) @ S0.T @ a.T
    c = np.array([1.2e-4, -2.0e-4, 0.6e-4])           # gauss per A, logged frame
    w = level @ ENTRY[4] @ K @ np.linalg.inv(S0) @ a.T   # its mount turned 180 deg: entry 4 carries it
    truth = (logged - H - amps[:, None] * c) @ w.T
    cal = residual(w, H, onboard(rot=2), interference={"signal": "current", "coefficients": c.tolist(),
                                                       "units": "gauss per A"},
                   ver_sw_release=0x010E00FF)         # v1.14.0 release
    assert np.allclose(cal.apply(logged, amps), truth)
    export_calibration(cal, "px4", tmp_path / "p.params")
    p = load_qgc_params(tmp_path / "p.params")
    assert p["CAL_MAG0_ROT"] == 4 and p["CAL_MAG_COMP_TYP"] == 2
    assert np.abs(px4_applies(r, p, level @ ENTRY[4], amps) - truth).max() < FLOAT32_GAUSS


def test_external_magnetometer_of_a_release_that_did_not_level_it(tmp_path):
    """PX4 before 1.12 gave an external magnetometer R(CAL_MAGn_ROT) alone, the levelling to the IMU only
    (voted_sensors_update.cpp; PX4-Autopilot #16127): composed and written so, the logged attitude's levelling
    becomes part of the fitted rotation."""
    a = ENTRY[2]                                      # external, CAL_MAG0_ROT 2, not levelled (v1.11.3)
    r = raw_readings(seed=9)
    logged = (r - O0) @ S0.T @ a.T
    w = ENTRY[4] @ K @ np.linalg.inv(S0) @ a.T
    truth = (logged - H) @ w.T
    export_calibration(residual(w, H, onboard(rot=2), ver_sw_release=0x010B03FF), "px4", tmp_path / "p.params")
    p = load_qgc_params(tmp_path / "p.params")
    assert p["CAL_MAG0_ROT"] == 4
    assert np.abs(px4_applies(r, p, ENTRY[4]) - truth).max() < FLOAT32_GAUSS


def test_firmware_without_odiag_gets_a_diagonal_scale_or_a_refusal(tmp_path):
    s0 = np.diag(np.diag(S0))
    params = onboard(odiag=False, rot=0)
    params.update({f"CAL_MAG0_{a}SCALE": s0[i, i] for i, a in enumerate("XYZ")})
    r = raw_readings(seed=7)
    logged = (r - O0) @ s0.T                          # external, CAL_MAG0_ROT 0, board not levelled (PX4 1.9)
    w = np.diag([1.01, 0.98, 1.02])
    truth = (logged - H) @ w.T
    export_calibration(residual(w, H, params, board=7, level=[0, 0, 0]), "px4", tmp_path / "p.params")
    p = load_qgc_params(tmp_path / "p.params")
    assert not any(k.endswith("ODIAG") for k in p)    # that firmware has none
    assert np.abs(px4_applies(r, p, ENTRY[0]) - truth).max() < FLOAT32_GAUSS


def level_heading_deg(field: np.ndarray) -> np.ndarray:
    """Heading (deg) of body-frame fields at level: atan2(-y, x) (FRD)."""
    return np.degrees(np.arctan2(-field[:, 1], field[:, 0]))


def test_off_diagonals_a_firmware_without_odiag_lacks_are_judged_by_their_heading_cost(tmp_path):
    """PX4 without CAL_MAGn_*ODIAG (a diagonal scale): a soft-iron residual on a levelled board is written with its
    off-diagonals dropped where that costs no more than --max-heading-error (the cost stated, the parameters PX4's
    way giving the heading within it at every yaw at level), else refused naming a refit the firmware takes (a scale
    fit: written, nothing dropped). Before, any off-diagonal above 1e-6 of the diagonal was refused."""
    from compasscal.export.options import ExportOptions
    s0 = np.diag(np.diag(S0))
    params = onboard(odiag=False, rot=-1)
    params.update({f"CAL_MAG0_{a}SCALE": s0[i, i] for i, a in enumerate("XYZ")})
    a = euler(2.0, -1.0, 0.0) @ ENTRY[2]               # internal: R_level R(SENS_BOARD_ROT 2), 2-deg levelling
    w = a @ K @ np.linalg.inv(s0) @ a.T                # the full scale K, off-diagonals up to 0.012
    cal = residual(w, H, params, level=[2.0, -1.0, 0.0])   # no dip recorded: DEFAULT_DIP_DEG 60
    notes = export_calibration(cal, "px4", tmp_path / "p.params")
    stated = [n for n in notes if "off-diagonal terms" in n]
    cost = float(stated[0].split("cost up to ")[1].split(" deg")[0])
    assert len(stated) == 1 and 0.3 < cost < 3.0 and "(dip 60 deg)" in stated[0]
    text = (tmp_path / "p.params").read_text()
    assert "WARNING: the composed scale's off-diagonal" in text and "Correct" not in text   # its driver's form
    assert "scale = diag(XSCALE, YSCALE, ZSCALE)" in text
    p = load_qgc_params(tmp_path / "p.params")
    assert not any(k.endswith("ODIAG") for k in p)
    # the written parameters PX4's way against the wanted calibration, for the level field at every yaw (dip 60)
    yaw = np.radians(np.arange(0.0, 360.0, 0.5))
    body = 0.45 * np.column_stack([np.cos(np.radians(60)) * np.cos(yaw), -np.cos(np.radians(60)) * np.sin(yaw),
                                   np.full_like(yaw, np.sin(np.radians(60)))])
    logged = body @ np.linalg.inv(w).T + H             # what the residual maps to ``body``
    raw = logged @ np.linalg.inv(a @ s0).T + O0
    err = (level_heading_deg(px4_applies(raw, p, a)) - level_heading_deg(body) + 180.0) % 360.0 - 180.0
    assert 0.5 * cost < np.abs(err).max() <= cost + 0.01   # the stated cost is the worst heading change
    with pytest.raises(ResidualRefused, match="off-diagonal .* no CAL_MAG0_\\*ODIAG.*more than --max-heading-error "
                                              "0.2 deg.*--model scale"):
        export_calibration(cal, "px4", tmp_path / "k.params", options=ExportOptions(max_heading_error_deg=0.2))
    assert not (tmp_path / "k.params").exists()
    # the refit named: a scale residual composes to a diagonal scale exactly, at the same limit
    notes = export_calibration(residual(1.013 * np.eye(3), H, params, level=[2.0, -1.0, 0.0]), "px4",
                               tmp_path / "s.params", options=ExportOptions(max_heading_error_deg=0.2))
    assert not any("off-diagonal terms" in n for n in notes)


@pytest.mark.parametrize("change,match", [
    (lambda p, x: p.pop("CAL_MAG0_YSCALE"), "does not record CAL_MAG0_YSCALE"),
    (lambda p, x: x.update(other_corrections={"TC_M_ENABLE": 1}), "TC_M_ENABLE 1"),
    (lambda p, x: x.pop("other_corrections"), "does not record whether TC_M_ENABLE"),
    (lambda p, x: x.update(mag_topic="sensor_mag"), "older PX4's sensor_mag, calibrated by its driver before"),
    (lambda p, x: x.pop("mag_topic"), "does not record which PX4 topic"),
    (lambda p, x: x.update(changed_during_log=["CAL_MAG0_XOFF"]), "changed CAL_MAG0_XOFF while it recorded"),
    (lambda p, x: x.update(changed_during_log=["SENS_BOARD_X_OFF"]), "changed SENS_BOARD_X_OFF while it recorded"),
    (lambda p, x: x.update(calibration_slot=None), "which CAL_MAGn slot"),
    (lambda p, x: p.update(CAL_MAG_COMP_TYP=2, CAL_MAG0_XCOMP=0.3), "power compensation"),
    (lambda p, x: p.update(CAL_MAG0_ROT=2), "levelled board .* version does not tell which \\(no ver_sw_release"),
    (lambda p, x: (p.pop("CAL_MAG0_ROT"), x.update(device_id=0)), "internal .* or external .* not known"),
])
def test_refused_naming_what_the_log_lacks(tmp_path, change, match):
    cal = residual(np.eye(3), H, onboard())
    prov = cal.metadata["provenance"]
    change(prov["onboard_parameters"], prov)
    with pytest.raises(ResidualRefused, match=match) as err:
        export_calibration(cal, "px4", tmp_path / "r.params")
    assert err.value.exit_code == 3 and "\n" not in str(err.value) and not (tmp_path / "r.params").exists()


def test_reader_finds_the_slot_of_a_stream_without_device_id():
    """vehicle_magnetometer before PX4 1.10 and sensor_combined record no device id: the voted magnetometer is the
    one slot in use (CAL_MAGn_ID set, CAL_MAGn_EN not 0), and none where more than one is."""
    params = {"CAL_MAG0_ID": 396809, "CAL_MAG0_EN": 1, "CAL_MAG1_ID": 263202, "CAL_MAG1_EN": 0, "CAL_MAG2_ID": 0,
              "TC_M_ENABLE": 0}
    got = _onboard_calibration(params, None, True, [])
    assert got["index"] == 0 and got["other_corrections"] == {"TC_M_ENABLE": 0}
    assert _onboard_calibration({**params, "CAL_MAG1_EN": 1}, None, True, [])["index"] is None
    assert _onboard_calibration(params, None, False, [])["index"] is None      # a raw stream: by device id only


def test_reader_counts_a_parameter_changed_only_where_its_value_changed():
    """pyulog lists every parameter message after the header as changed, one that repeats the value in effect too
    (px4_sample.ulg logs MPC_Z_VEL_MAX_DN 1.0, its initial value, twice): such a repeat of CAL_MAG0_* or
    SENS_BOARD_* at the log's start is no change (the composed export refused it before); a new value is, also one
    set back later."""
    params = {"CAL_MAG0_ID": 396809, "CAL_MAG0_XOFF": 0.05, "SENS_BOARD_X_OFF": 1.5, "CAL_MAG0_EN": 1}
    same = [(0, "CAL_MAG0_XOFF", 0.05), (0, "SENS_BOARD_X_OFF", 1.5), (4_000_000, "CAL_MAG0_XOFF", 0.05)]
    assert _onboard_calibration(params, None, True, same)["changed_during_log"] == []
    moved = same + [(9_000_000, "SENS_BOARD_X_OFF", 2.0), (9_500_000, "SENS_BOARD_X_OFF", 1.5)]
    assert _onboard_calibration(params, None, True, moved)["changed_during_log"] == ["SENS_BOARD_X_OFF"]


def test_stream_without_device_id_gets_its_slots_logged_id(tmp_path):
    """vehicle_magnetometer before PX4 1.10 (and sensor_combined) records no device id; the reader takes the stream
    as the sensor of the one slot in use, so the composed export writes that slot's logged CAL_MAGn_ID, which PX4
    needs to apply the slot (FindCurrentCalibrationIndex), and says where it came from."""
    cal = residual(1.01 * np.eye(3), H, onboard())
    assert "device_id" not in cal.metadata["provenance"]
    notes = export_calibration(cal, "px4", tmp_path / "p.params")
    assert load_qgc_params(tmp_path / "p.params")["CAL_MAG0_ID"] == 396809
    assert any("records no device id: CAL_MAG0_ID is written as the log's 396809" in n for n in notes)
    notes = export_calibration(residual(1.01 * np.eye(3), H, onboard(), device_id=396809), "px4",
                               tmp_path / "q.params")
    assert load_qgc_params(tmp_path / "q.params")["CAL_MAG0_ID"] == 396809
    assert not any("records no device id" in n for n in notes)


@pytest.mark.parametrize("odiag,comp,match", [
    (False, False, "no CAL_MAG0_\\*COMP \\(power compensation\\)"),
    (False, True, "CAL_MAG0_\\*COMP but neither CAL_MAG0_\\*ODIAG nor CAL_MAG0_PRIO, .*do not tell which"),
])
def test_current_term_refused_where_the_firmware_cannot_take_it_as_written(tmp_path, odiag, comp, match):
    """A current term goes into CAL_MAGn_*COMP as Correct() adds it, to the raw reading before offset and scale
    (S0^-1 A^T c, tested with a levelled external magnetometer above). A firmware without CAL_MAGn_*COMP (before PX4
    1.11) cannot take it; one with it but neither ODIAG nor PRIO may add it after the driver's scale
    (VehicleMagnetometer on MAGIOCSSCALE) or to the raw reading (MagnetometerCalibration's first form), which its
    parameters do not tell: both refused, naming --interference no."""
    params = onboard(odiag=odiag, rot=0)
    if not comp:
        for a in "XYZ":
            params.pop(f"CAL_MAG0_{a}COMP")
    s0 = np.diag(np.diag(S0))
    params.update({f"CAL_MAG0_{a}SCALE": s0[i, i] for i, a in enumerate("XYZ")})
    cal = residual(1.01 * np.eye(3), H, params, board=0, level=[0, 0, 0],
                   interference={"signal": "current", "coefficients": [1e-4, 0.0, 0.0], "units": "gauss per A"})
    with pytest.raises(ResidualRefused, match=match + ".*--interference no"):
        export_calibration(cal, "px4", tmp_path / "r.params")
    assert not (tmp_path / "r.params").exists()


def test_residual_identity_writes_the_onboard_calibration_back(tmp_path):
    """A residual that keeps the logged readings as they are is the onboard calibration itself: its parameters come
    back as the log recorded them (not zeros, and no note that zeros replace the vehicle's)."""
    cal = residual(np.eye(3), np.zeros(3), onboard())
    cal = Calibration(offset=cal.offset, matrix=cal.matrix, field_strength=0.48, units="gauss", model="identity",
                      frame="sensor", metadata=cal.metadata)
    notes = export_calibration(cal, "px4", tmp_path / "p.params")
    p = load_qgc_params(tmp_path / "p.params")
    assert np.allclose([p[f"CAL_MAG0_{a}OFF"] for a in "XYZ"], O0, atol=1e-7)
    assert np.allclose([p["CAL_MAG0_XSCALE"], p["CAL_MAG0_YSCALE"], p["CAL_MAG0_XODIAG"], p["CAL_MAG0_ZODIAG"]],
                       [S0[0, 0], S0[1, 1], S0[0, 1], S0[1, 2]], atol=1e-7)
    assert not any("zero offsets" in n for n in notes)


#: what each shared log lacks for the field model (bench_flight's MISSING_INPUTS), and the model its firmware takes
_REAL = {"px4_sample.ulg": {"date": "2017-01-01", "position": (40.43, -86.93, 0.0)},
         "px4_esc_status_log.ulg": {"structure": "scale", "with_signal": False},   # PX4 1.9: no ODIAG, no COMP
         "px4_sitl_tagged_params.ulg": {}}


@pytest.mark.parametrize("name", sorted(_REAL))
def test_shared_residual_logs_export_what_the_fit_applies(tmp_path, name):
    """The real residual-mode logs: the raw readings the log's firmware had (its CAL_MAG0_* and rotation undone from
    the logged field, as the module docstring of export.px4_compose states PX4 applied them), through the exported
    parameters PX4's way, give what the fit gives the logged field, to float32."""
    import warnings
    from _support.shared_data import shared_data
    from compasscal.flight import run_flight
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run_flight(shared_data(f"logs/{name}"), **_REAL[name])
        r = result.compasses[0]
        cal = r.calibration
        export_calibration(cal, "px4", tmp_path / "p.params")
    prov = cal.metadata["provenance"]
    params = prov["onboard_parameters"]
    logged = result.log.mags[0].field
    # what PX4 applied after CAL_MAG0_* (built here from the angles; none of these boards levels an external one)
    board = {0: euler(), 7: euler(yaw=315)}[prov["board_rotation"]]
    external = params["CAL_MAG0_ROT"] != -1
    a = ENTRY[params["CAL_MAG0_ROT"]] if external else euler(*prov["board_level_deg"]) @ board
    s0 = np.diag([params[f"CAL_MAG0_{x}SCALE"] for x in "XYZ"])
    if "CAL_MAG0_XODIAG" in params:
        s0[[0, 0, 1, 1, 2, 2], [1, 2, 0, 2, 0, 1]] = [params[f"CAL_MAG0_{x}ODIAG"] for x in "XXYZYZ"]
    raw = logged @ np.linalg.inv(a @ s0).T + np.array([params[f"CAL_MAG0_{x}OFF"] for x in "XYZ"])
    p = load_qgc_params(tmp_path / "p.params")
    rotation = ENTRY[p.get("CAL_MAG0_ROT", params["CAL_MAG0_ROT"])] if external else a
    assert not np.allclose([p[f"CAL_MAG0_{x}OFF"] for x in "XYZ"], [params[f"CAL_MAG0_{x}OFF"] for x in "XYZ"])
    assert np.abs(px4_applies(raw, p, rotation) - cal.apply(logged)).max() < FLOAT32_GAUSS


@pytest.mark.parametrize("external", [False, True])
def test_a_diagonal_only_firmware_costs_the_dropped_off_diagonals_and_rotation_together(tmp_path, external):
    """Reviewer's case (rev1): W = Rz(2.8 deg) x soft iron 0.026 on a PX4 without CAL_MAGn_*ODIAG. Dropping the
    off-diagonals and dropping (internal: SENS_BOARD_ROT is fixed) or rounding (external: the nearest CAL_MAG0_ROT
    entry) the rotation each cost ~2.8 deg, together ~5.6 deg: costed once, in total, against --max-heading-error
    (before, each alone passed the default 3 deg and the file stated 2.81 / 2.81). Above the limit refused; below
    it written with the total stated, which is the worst heading error of the written parameters applied PX4's way
    (to the 0.05 deg a 0.25-deg yaw grid and float32 parameters allow)."""
    from compasscal.export.options import ExportOptions
    s0 = np.diag(np.diag(S0))
    params = onboard(odiag=False, rot=0 if external else -1)
    params.update({f"CAL_MAG0_{a}SCALE": s0[i, i] for i, a in enumerate("XYZ")})
    a = ENTRY[0] if external else ENTRY[2]
    soft = 0.026
    w = euler(yaw=2.8) @ np.array([[1, soft, 0.3 * soft], [soft, 1, -0.5 * soft], [0.3 * soft, -0.5 * soft, 1]])
    cal = residual(w, H, params, board=0 if external else 2, level=[0, 0, 0])
    with pytest.raises(ResidualRefused, match="in total .*more than --max-heading-error 3 deg"):
        export_calibration(cal, "px4", tmp_path / "k.params")
    assert not (tmp_path / "k.params").exists()
    notes = export_calibration(cal, "px4", tmp_path / "p.params", options=ExportOptions(max_heading_error_deg=5.7))
    stated = [n for n in notes if "in total" in n]
    assert len(stated) == 1 and not any("orientation" in n and "unexpressed" in n for n in notes)
    total = float(stated[0].split("cost up to ")[1].split(" deg")[0])
    p = load_qgc_params(tmp_path / "p.params")
    applied_rotation = ENTRY[int(p["CAL_MAG0_ROT"])] if external else a
    yaw = np.radians(np.arange(0.0, 360.0, 0.25))
    body = 0.45 * np.column_stack([np.cos(np.radians(60)) * np.cos(yaw), -np.cos(np.radians(60)) * np.sin(yaw),
                                   np.full_like(yaw, np.sin(np.radians(60)))])
    raw = (body @ np.linalg.inv(w).T + H) @ np.linalg.inv(a @ s0).T + O0
    err = (level_heading_deg(px4_applies(raw, p, applied_rotation)) - level_heading_deg(body) + 180.0) % 360.0 - 180.0
    assert 5.0 < total < 5.7 and abs(np.abs(err).max() - total) < 0.05


def test_current_term_written_for_the_sensors_modules_diagonal_calibration(tmp_path):
    """CAL_MAGn_*COMP and _PRIO but no ODIAG: the sensors module's MagnetometerCalibration (Correct: R (S ((r + power
    COMP) - OFF)), S diagonal), which takes the raw-reading term S0^-1 A^T c as written: the parameters PX4's way give
    the truth to float32, and the file's header says that form, not the driver's. Before, refused ("adds the power
    compensation after its driver's scale", false for this firmware)."""
    s0 = np.diag(np.diag(S0))
    params = onboard(odiag=False, rot=0, extra={"CAL_MAG0_PRIO": 75})
    params.update({f"CAL_MAG0_{a}SCALE": s0[i, i] for i, a in enumerate("XYZ")})
    r = raw_readings(seed=11)
    amps = np.linspace(5.0, 60.0, r.shape[0])
    logged = (r - O0) @ s0.T                          # external, CAL_MAG0_ROT 0, board not levelled
    c = np.array([1.2e-4, -2.0e-4, 0.6e-4])           # gauss per A, logged frame
    w = np.diag([1.01, 0.98, 1.02])
    truth = (logged - H - amps[:, None] * c) @ w.T
    cal = residual(w, H, params, board=0, level=[0, 0, 0],
                   interference={"signal": "current", "coefficients": c.tolist(), "units": "gauss per A"})
    export_calibration(cal, "px4", tmp_path / "p.params")
    text = (tmp_path / "p.params").read_text()
    assert "MagnetometerCalibration::Correct" in text and "MAGIOCSSCALE" not in text
    p = load_qgc_params(tmp_path / "p.params")
    assert p["CAL_MAG_COMP_TYP"] == 2 and not any(k.endswith("ODIAG") for k in p)
    assert np.abs(px4_applies(r, p, ENTRY[int(p["CAL_MAG0_ROT"])], amps) - truth).max() < FLOAT32_GAUSS


def diagonal_only_residual() -> Calibration:
    """The reviewer's case above: a residual whose composed scale's off-diagonals and 2.8 deg of yaw a diagonal-only
    PX4 firmware (no CAL_MAG0_*ODIAG, CAL_MAG0_ROT 0) drops, 5.65 deg of heading at level in total."""
    s0 = np.diag(np.diag(S0))
    params = onboard(odiag=False, rot=0)
    params.update({f"CAL_MAG0_{a}SCALE": s0[i, i] for i, a in enumerate("XYZ")})
    soft = 0.026
    w = euler(yaw=2.8) @ np.array([[1, soft, 0.3 * soft], [soft, 1, -0.5 * soft], [0.3 * soft, -0.5 * soft, 1]])
    return residual(w, H, params, board=0, level=[0, 0, 0])


def test_a_diagonal_only_firmwares_drop_is_judged_with_the_calibrations_own_error(tmp_path):
    """The total drop (5.65 deg, the reviewer's case above) is judged as every export judges a drop
    (export.rotation.error_with_prediction): with the calibration's own predicted 1.5 deg in quadrature,
    sqrt(1.5^2 + 5.65^2) = 5.85 deg, refused at a 5.7-deg limit the drop alone passes; written at 6 deg, stating it."""
    from dataclasses import replace
    from compasscal.data.quality_record import PredictedHeadingError
    cal = diagonal_only_residual()
    cal = replace(cal, quality=replace(cal.quality, predicted_heading_error_deg=PredictedHeadingError(
        level=1.5, tilt30=2.0, from_lag=0.0, dip_deg=60.0)))
    with pytest.raises(ResidualRefused, match=r"as written 5\.8\d deg.*more than --max-heading-error 5\.7 deg"):
        export_calibration(cal, "px4", tmp_path / "k.params", options=ExportOptions(max_heading_error_deg=5.7))
    assert not (tmp_path / "k.params").exists()
    notes = export_calibration(cal, "px4", tmp_path / "p.params", options=ExportOptions(max_heading_error_deg=6.0))
    assert any("as written 5.8" in n and "calibration's 1.50 deg" in n for n in notes)


def test_a_diagonal_only_firmware_judges_nothing_where_nothing_is_dropped(tmp_path):
    """A scale fit composes to a diagonal exactly: nothing is dropped, so the composition judges nothing (reviewer
    rev5: it was refused naming '--model scale', the fit it was). Its own stated error (3.5 deg, above the default
    limit: a user who raised --max-heading-error at flight) is judged as every export judges it (exprule: one rule,
    whether or not anything is dropped): refused at the default limit naming that error and the limit, written at
    the limit it was accepted at, as a firmware with ODIAG writes it."""
    from dataclasses import replace
    from compasscal.data.quality_record import PredictedHeadingError
    s0 = np.diag(np.diag(S0))
    params = onboard(odiag=False, rot=0)
    params.update({f"CAL_MAG0_{a}SCALE": s0[i, i] for i, a in enumerate("XYZ")})
    cal = residual(1.01 * np.eye(3), H, params, board=0, level=[0, 0, 0])
    cal = replace(cal, quality=replace(cal.quality, predicted_heading_error_deg=PredictedHeadingError(
        level=3.5, tilt30=3.6, from_lag=0.0, dip_deg=60.0)))
    with pytest.raises(PredictedErrorRefused, match="calibration's own predicted heading error 3.50 deg") as e:
        export_calibration(cal, "px4", tmp_path / "no.params")
    assert "--model scale" not in str(e.value) and "--max-heading-error 3.5 or more" in str(e.value)
    assert not (tmp_path / "no.params").exists()
    export_calibration(cal, "px4", tmp_path / "p.params", options=ExportOptions(max_heading_error_deg=3.5))
    p = load_qgc_params(tmp_path / "p.params")
    assert all(f"CAL_MAG0_{x}ODIAG" not in p for x in "XYZ")
    assert [p[f"CAL_MAG0_{x}SCALE"] for x in "XYZ"] == pytest.approx(list(1.01 * np.diag(s0)), rel=1e-6)


def test_allow_rotation_loss_is_named_only_where_it_alone_would_write_the_file(tmp_path):
    """A drop over the limit beside a current term the log's firmware cannot take (CAL_MAG0_*COMP without ODIAG or
    PRIO): --allow-rotation-loss would be refused again, so the refusal names the refit only (reviewer rev2: the
    px4_esc_status advice did not work when followed literally); the drop alone names the flag."""
    from dataclasses import replace
    cal = replace(diagonal_only_residual(),
                  interference={"signal": "current", "coefficients": [1e-4, 0.0, 0.0], "units": "gauss per A"})
    with pytest.raises(ResidualRefused, match="power compensation|COMP") as both:
        export_calibration(cal, "px4", tmp_path / "no.params")
    assert "--allow-rotation-loss" not in str(both.value) and "--interference no" in str(both.value)
    with pytest.raises(ResidualRefused):   # followed literally, the flag does not write it
        export_calibration(cal, "px4", tmp_path / "no.params", options=ExportOptions(allow_rotation_loss=True))
    with pytest.raises(ResidualRefused, match="--allow-rotation-loss writes it anyway"):
        export_calibration(diagonal_only_residual(), "px4", tmp_path / "no.params")
    assert not (tmp_path / "no.params").exists()
