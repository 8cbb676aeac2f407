"""``heading`` / ``apply`` on a log: read once, with the user's input options, for the log's first stream and for the
stream the calibration was fitted to alike (``compasscal.cli.fitted_input``).

The synthetic PX4 log: two compasses, each logged raw (``sensor_mag`` at 1 Hz, with a hard iron) and onboard-calibrated
(``vehicle_magnetometer`` at 10 Hz, the true field), a level vehicle turning at 6 deg/s, a battery current whose
interference both streams carry. Compass 1 is mounted yawed by ``YAW1_DEG``. The driver of this log wrote mGauss into
PX4's gauss fields, so every command is told ``--units mgauss`` (what --units on a log is for). Two calibrations: a raw
one (the hard iron and the current term; fitted to ``sensor_mag``, the log's first stream) and a residual one (the
current term only; fitted to ``vehicle_magnetometer``, so ``heading`` switches stream).
"""

from __future__ import annotations

import argparse
import csv
import json

import numpy as np
import pytest
from _support.log_writers import SENSOR_ACCEL, SENSOR_MAG, ULogWriter

from compasscal.cli import heading as heading_cli
from compasscal.cli.fitted_input import load_fitted_input
from compasscal.cli.main import main
from compasscal.data.calibration import Calibration
from compasscal.geometry.heading import wrap180
from compasscal.io import read_csv

H, Z, N, DT_US = 200.0, -450.0, 600, 100_000   # mGauss (logged as if gauss); 60 s at 10 Hz
IRON = np.array([250.0, -150.0, 100.0])        # mGauss, in the raw streams only
COEF = np.array([1.5, -2.0, 0.8])              # mGauss per A, in every stream
YAW1_DEG = 30.0                                # compass 1's mounting yaw
VEHICLE_MAG = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("uint32_t", "device_id"),
               ("float[3]", "magnetometer_ga"), ("uint8_t", "calibration_count")]
BATTERY = [("uint64_t", "timestamp"), ("float", "current_a")]
DEVICE = {0: 0x30001, 1: 0x30002}
#: float32 readings of ~500 mGauss: 1e-4 mGauss, 1e-4 / 200 rad = 3e-5 deg; a wrong stream or unit is degrees off
TOL_DEG = 1e-3
#: the field ratio of float32 readings: 1e-6; a reading in the wrong unit is 1000x off
TOL_RATIO = 1e-4


def _truth():
    t_s = np.arange(N) * DT_US * 1e-6
    psi = np.radians(6.0) * t_s
    current = 10.0 + 8.0 * np.sin(0.4 * t_s)
    return t_s, np.degrees(psi), current


def _body(psi_deg):
    psi = np.radians(psi_deg)
    return np.column_stack([H * np.cos(psi), -H * np.sin(psi), np.full(psi.size, Z)])


def _log(tmp_path):
    _, psi_deg, current = _truth()
    w = ULogWriter()
    w.info("sys_name", "PX4")
    for inst, dev in DEVICE.items():
        w.param(f"CAL_MAG{inst}_ID", dev)
    w.format("sensor_mag", SENSOR_MAG)
    w.format("vehicle_magnetometer", VEHICLE_MAG)
    w.format("sensor_accel", SENSOR_ACCEL)
    w.format("battery_status", BATTERY)
    for inst in DEVICE:
        w.subscribe("sensor_mag", inst)
        w.subscribe("vehicle_magnetometer", inst)
    w.subscribe("sensor_accel")
    w.subscribe("battery_status")
    fields = {inst: _body(psi_deg + inst * YAW1_DEG) + current[:, None] * COEF for inst in DEVICE}
    for k in range(N):
        t = 1_000_000 + k * DT_US
        w.data("sensor_accel", 0, {"timestamp": t + 20, "timestamp_sample": t, "device_id": 1, "x": 0.0, "y": 0.0,
                                    "z": -9.80665, "temperature": 20.0, "error_count": 0})
        w.data("battery_status", 0, {"timestamp": t, "current_a": float(current[k])})
        for inst, dev in DEVICE.items():
            if k % 10 == 0:
                x, y, z = (float(v) for v in fields[inst][k] + IRON)
                w.data("sensor_mag", inst, {"timestamp": t + 50, "timestamp_sample": t, "device_id": dev, "x": x,
                                            "y": y, "z": z, "temperature": 20.0, "error_count": 0,
                                            "is_external": False})
            w.data("vehicle_magnetometer", inst, {"timestamp": t + 80, "timestamp_sample": t, "device_id": dev,
                                                  "magnetometer_ga": [float(v) for v in fields[inst][k]],
                                                  "calibration_count": 1})
    return w.save(tmp_path / "two_compasses.ulg")


def _calibration(tmp_path, residual: bool, flip=np.ones(3), instance: int = 0):
    """Fitted to the onboard-calibrated stream (``residual``: the current term only) or to the raw one (the hard
    iron too) of compass ``instance`` (its device id: heading refuses another compass's), as flight records it in
    the provenance; ``flip``: of readings read with axes that flip these signs (x,-y,-z, recorded so)."""
    axes = "frd" if np.all(flip == 1) else ",".join(("-" if f < 0 else "") + a for f, a in zip(flip, "xyz"))
    prov = {"source_format": "ulog", "autopilot": "px4", "instance": instance, "device_id": DEVICE[instance],
            "axes": {"mag": axes, "accel": axes}, "reader_axes": "frd", "onboard_calibration_applied": residual}
    cal = Calibration(offset=np.zeros(3) if residual else flip * IRON, matrix=np.eye(3),
                      field_strength=float(np.hypot(H, Z)), units="mgauss", model="flight-offsets",
                      interference={"signal": "current", "coefficients": (flip * COEF).tolist(),
                                    "units": "mgauss per A"},
                      metadata={"provenance": prov, "flight": {"residual_mode": residual}})
    path = tmp_path / ("residual.json" if residual else "raw.json")
    cal.save(path)
    return path


def _args(argv):
    parser = argparse.ArgumentParser(prog="compasscal")
    heading_cli.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(["heading", *argv])


#: the stream each calibration is applied to: its topic and every how many of the 10 Hz samples it has
STREAM = {False: ("sensor_mag", 10), True: ("vehicle_magnetometer", 1)}


@pytest.fixture()
def log(tmp_path):
    return _log(tmp_path)


@pytest.mark.parametrize("residual", [False, True], ids=["first stream", "switched stream"])
def test_units_reach_the_stream_read(tmp_path, log, residual, capsys):
    # fails on main for the switched stream: it was read again without --units, in the log's gauss, so the readings
    # were 1000x the calibration's field (field ratio 1000, every sample "disturbed")
    # ("the calibrated field is 992 times the expected 492.4 mgauss ...; check --units")
    cal_path = _calibration(tmp_path, residual)
    assert heading_cli.run(_args([str(log), "--cal", str(cal_path), "--units", "mgauss", "--json"])) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["samples"] == N // STREAM[residual][1]
    assert abs(doc["median_field_ratio"] - 1.0) < TOL_RATIO
    assert doc["disturbed_samples"] == 0
    args = _args([str(log), "--cal", str(cal_path), "--units", "mgauss"])
    rec = load_fitted_input(args, str(log), Calibration.load(cal_path)).recording
    assert rec.units == "mgauss" and rec.metadata["topic"] == STREAM[residual][0]


@pytest.mark.parametrize("residual", [False, True], ids=["first stream", "switched stream"])
@pytest.mark.parametrize("instance", [0, 1])
def test_instance_picks_the_compass_of_either_stream(tmp_path, log, residual, instance):
    # the current term applied at the log's current (read from the log already parsed), the hard iron removed from
    # the raw stream: the heading is the compass's own, compass 1's YAW1_DEG ahead
    _, psi_deg, _ = _truth()
    out = tmp_path / "h.csv"
    argv = [str(log), "--cal", str(_calibration(tmp_path, residual, instance=instance)), "--units", "mgauss",
            "--instance", str(instance), "-o", str(out)]
    assert heading_cli.run(_args(argv)) == 0
    with open(out, newline="") as handle:
        heading = np.array([float(r["heading_mag_deg"]) for r in csv.DictReader(handle)])
    truth = psi_deg[::STREAM[residual][1]] + instance * YAW1_DEG
    assert heading.size == truth.size
    assert np.abs(wrap180(heading - truth)).max() < TOL_DEG


@pytest.mark.parametrize("residual", [False, True], ids=["first stream", "switched stream"])
def test_axes_options_apply_to_either_stream(tmp_path, log, residual):
    _, psi_deg, current = _truth()
    cal_path = _calibration(tmp_path, residual)
    argv = [str(log), "--cal", str(cal_path), "--units", "mgauss", "--axes=x,-y,-z", "--accel-axes=-x,y,-z",
            "--accel-sign", "gravity"]
    rec = load_fitted_input(_args(argv), str(log), Calibration.load(cal_path)).recording
    step = STREAM[residual][1]
    logged = _body(psi_deg) + current[:, None] * COEF + (0.0 if residual else IRON)
    np.testing.assert_allclose(rec.mag, logged[::step] * [1.0, -1.0, -1.0], atol=1e-3)   # float32 of ~500
    # the accelerometer: z flipped by --accel-axes, then negated by --accel-sign gravity: -g along down again
    np.testing.assert_allclose(rec.accel_mps2, np.tile([0.0, 0.0, -9.80665], (N // step, 1)), atol=1e-5)


def _count_reads(monkeypatch):
    from compasscal.io import ulog

    calls = []
    real = ulog.read_ulog_log

    def counting(path):
        calls.append(path)
        return real(path)

    monkeypatch.setattr(ulog, "read_ulog_log", counting)
    return calls


def test_heading_reads_the_log_once(tmp_path, log, monkeypatch, capsys):
    # fails on main: the log was read by load_input, again to switch stream, and a third time for the current
    calls = _count_reads(monkeypatch)
    assert heading_cli.run(_args([str(log), "--cal", str(_calibration(tmp_path, True)), "--units", "mgauss"])) == 0
    assert len(calls) == 1
    assert "it is applied to the log's vehicle_magnetometer" in capsys.readouterr().err


@pytest.mark.parametrize("residual", [False, True], ids=["first stream", "switched stream"])
def test_apply_reads_the_log_once_with_the_options(tmp_path, log, monkeypatch, residual):
    # fails on main for the switched stream: three reads, and the readings in gauss (1000x the calibration's field:
    # refused); the calibration is of readings read with --axes x,-y,-z (its offset and current term flipped too)
    _, psi_deg, _ = _truth()
    flip = np.array([1.0, -1.0, -1.0])
    calls = _count_reads(monkeypatch)
    out = tmp_path / "applied.csv"
    argv = ["apply", str(_calibration(tmp_path, residual, flip, instance=1)), str(log), "-o", str(out), "--units",
            "mgauss", "--instance", "1", "--axes=x,-y,-z"]
    assert main(argv) == 0
    assert len(calls) == 1
    rec = read_csv(out, units="mgauss")
    # the current term (and the raw stream's iron) removed: compass 1's field, in the flipped axes
    truth = _body(psi_deg + YAW1_DEG)[::STREAM[residual][1]] * flip
    np.testing.assert_allclose(rec.mag, truth, atol=1e-3)


class _Stdin:
    """Standard input holding a file's bytes (what ``compasscal heading - < log.ulg`` gives)."""

    def __init__(self, path) -> None:
        self.buffer = open(path, "rb")

    def isatty(self) -> bool:
        return False


def test_a_log_on_standard_input_is_switched_too(tmp_path, log, monkeypatch, capsys):
    # fails on main: the log was read from standard input once, and switching stream read "-" again
    _, psi_deg, _ = _truth()
    stdin = _Stdin(log)
    monkeypatch.setattr("sys.stdin", stdin)
    out = tmp_path / "h.csv"
    try:
        argv = ["-", "--cal", str(_calibration(tmp_path, True)), "--units", "mgauss", "-o", str(out)]
        assert heading_cli.run(_args(argv)) == 0
    finally:
        stdin.buffer.close()
    assert "it is applied to the log's vehicle_magnetometer" in capsys.readouterr().err
    with open(out, newline="") as handle:
        heading = np.array([float(r["heading_mag_deg"]) for r in csv.DictReader(handle)])
    assert np.abs(wrap180(heading - psi_deg)).max() < TOL_DEG   # the current term from the log read from stdin
