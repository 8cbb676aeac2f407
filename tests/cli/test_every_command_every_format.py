"""Every command that reads a recording reads every log kind the project knows: ULog (ESC-status log and PX4's
sample log, whose magnetometer is in sensor_combined), DataFlash (old MAG/MAG2/MAG3 layout and the modern MAG with
instance field), MAVLink .tlog (MAVLink 1 shared, MAVLink 2 written here), ROS 2 bag (written here), CSV. Each
command's outcome on each kind is stated and checked: a result, or the named refusal (exit 3) or input error (exit 2)
that kind of data gets. A log that carries its date and position is read without --date/--lat/--lon."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from _support.log_writers import write_ros2_bag
from _support.shared_data import shared_data

from compasscal.cli.main import main
from compasscal.io import detect_format, read_log
from compasscal.simulation import simulate

LOGS = {"ulog": "logs/px4_esc_status_log.ulg", "ulog_sample": "logs/px4_sample.ulg",
        "dataflash_old": "logs/dronekit_la_log171.bin", "dataflash_new": "logs/arduplane_423_center_0003.bin",
        "tlog_v1": "logs/arduplane_sitl_vtol.tlog"}
KINDS = list(LOGS) + ["tlog_v2", "rosbag2", "csv"]
#: the kinds whose log carries a GPS date and position (the others get --lat 47.4 --lon 8.5 --date 2025-06-01)
DATED = {"ulog", "dataflash_old", "dataflash_new", "tlog_v1", "tlog_v2"}
SITE = ["--lat", "47.4", "--lon", "8.5", "--date", "2025-06-01"]
#: a calibration of another (simulated) sensor applied to the kind's readings: these two are not in its units
NOT_MATCHING = {"dataflash_old", "tlog_v2"}
#: the bag (simulated FRD readings as a REP-103 FLU bag, read FLU -> FRD) with that calibration of another sensor
#: measures a dip of -12.5 deg at the site's +63.5: of the opposite sign but not its mirror, so warned (a sign error
#: mirrors the dip), not refused, as the other kinds: exit 0 with every sample disturbed
#: (exit code, a phrase of the one-line error) per kind; 0 has no error
CALIBRATE = {"ulog": (3, "no model is supported by the data"), "ulog_sample": (3, "no model is supported by the data"),
             "dataflash_new": (3, "yaw-only turn"),
             # the gyro's own integration error is most of the held-back heading criterion here (identitygate: 85 %
             # of it), so the field scatter keeps the input, which its own prediction (its misfit) refuses
             "dataflash_old": (3, "the input as it stands (no fit beat it on held-back samples) describes the field "
                                  "too poorly")}
FLIGHT = {"dataflash_new": (3, "determines the calibration too poorly"),
          # dronekit compass 0 (dataflash_old): COMPASS_ORIENT 38 takes no fitted rotation; iron predicts 2.06 deg
          # (leverage-corrected jackknife; 2.81 > 2.5 and refused before): calibrated
          "tlog_v2": (3, "determines the calibration too poorly"),
          "rosbag2": (3, "no attitude in the log"), "csv": (2, "no attitude columns")}
VEHICLE = {"ulog": (3, "the turn covers only"), "dataflash_new": (3, "the turn covers only"),
           "dataflash_old": (3, "horizontal scales differ"), "ulog_sample": (3, "horizontal scales differ"),
           # the simulated logs tumble the sensor through every orientation: not a level turn (TURN_MAX_RESIDUAL)
           "tlog_v1": (3, "do not lie on one horizontal ellipse"),
           "tlog_v2": (3, "do not lie on one horizontal ellipse"),
           "rosbag2": (3, "do not lie on one horizontal ellipse"), "csv": (3, "do not lie on one horizontal ellipse")}


def site(kind: str) -> list[str]:
    return [] if kind in DATED else SITE


def check(outcome: tuple, rc: int, err: str) -> None:
    code = outcome[0]
    assert rc == code, err
    if code:   # one line names it (warnings may stand before it)
        errors = [line for line in err.splitlines() if ": error: " in line]
        assert len(errors) == 1 and outcome[1] in errors[0], err


def write_tlog_v2(path, n: int = 400, seed: int = 4):
    """A MAVLink 2 telemetry log: HEARTBEAT, RAW_IMU (id 0) and ATTITUDE at 10 Hz from a simulated rotation."""
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    rec = simulate(n, motion="sphere", seed=seed, duration_s=n / 10).recording
    link = mav2.MAVLink(None, srcSystem=7)
    with open(path, "wb") as f:
        def put(msg, k):
            f.write(struct.pack(">Q", int(1.75e15) + k * 100_000) + msg.pack(link))
        for k in range(n):
            if k % 10 == 0:
                put(mav2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3), k)
            mag = np.round(rec.mag[k] * 10).astype(int)
            acc = np.round(rec.accel_mps2[k] / 9.80665 * 1000).astype(int)
            gyr = np.round(rec.gyro_rad_s[k] * 1000).astype(int)
            put(mav2.MAVLink_raw_imu_message(k * 100_000, *acc, *gyr, *mag, 0, 0), k)
            put(mav2.MAVLink_attitude_message(k * 100, 0.0, 0.0, 0.1 * k, 0.0, 0.0, 0.0), k)
            put(mav2.MAVLink_global_position_int_message(k * 100, 474000000, 85000000, 400000, 0, 0, 0, 0, 0), k)
    return path, rec


def write_csv(path, n: int = 300):
    from compasscal.io import write_table

    rec = simulate(n, motion="sphere", seed=2).recording
    cols = {"t": np.arange(n) * 0.02, **{f"m{a}_uT": rec.mag[:, i] for i, a in enumerate("xyz")},
            **{f"a{a}": rec.accel_mps2[:, i] for i, a in enumerate("xyz")}}
    write_table(path, cols)
    return path


@pytest.fixture(scope="module")
def kinds(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("kinds")
    paths = {k: shared_data(v) for k, v in LOGS.items()}
    paths["tlog_v2"] = write_tlog_v2(tmp / "v2.tlog")[0]
    rec = simulate(300, motion="sphere", seed=5).recording
    paths["rosbag2"] = write_ros2_bag(tmp / "bag", rec.mag * 1e-6)  # uT -> tesla
    paths["csv"] = write_csv(tmp / "rec.csv")
    cal = tmp / "cal.json"
    assert main(["calibrate", str(write_csv(tmp / "cal_src.csv", 600)), "-o", str(cal), "-q"]) == 0
    paths["cal"] = cal
    return paths


def test_the_formats_are_recognised_by_content(kinds):
    expected = {"ulog": "ulog", "ulog_sample": "ulog", "dataflash_old": "dataflash", "dataflash_new": "dataflash",
                "tlog_v1": "tlog", "tlog_v2": "tlog", "rosbag2": "rosbag2", "csv": "csv"}
    assert {k: detect_format(kinds[k]) for k in KINDS} == expected


def test_the_dated_kinds_carry_their_date_and_position(kinds):
    for kind in KINDS:
        log = read_log(kinds[kind])
        dated = log.utc_at_zero is not None and (log.position is not None or log.gps is not None)
        assert dated == (kind in DATED), kind


@pytest.mark.parametrize("kind", KINDS)
def test_calibrate_extract_apply_heading(kind, kinds, tmp_path, capsys):
    src = str(kinds[kind])
    rc = main(["calibrate", src, "-o", str(tmp_path / "c.json"), "-q"])
    check(CALIBRATE.get(kind, (0,)), rc, capsys.readouterr().err)
    assert main(["extract", src, "-o", str(tmp_path / "t.csv")]) == 0
    capsys.readouterr()
    table = np.genfromtxt(tmp_path / "t.csv", delimiter=",", names=True)
    rec = read_log(src).recording(warn=False)
    assert table.shape[0] == len(rec)
    np.testing.assert_allclose(table["mx"], rec.mag[:, 0], rtol=1e-8)
    # a calibration of another sensor: applied, or refused because the calibrated field is not the expected one
    mismatch = (2, "do not match") if kind in NOT_MATCHING else (0,)
    rc = main(["apply", str(kinds["cal"]), src, "-o", str(tmp_path / "a.csv")])
    check(mismatch, rc, capsys.readouterr().err)
    capsys.readouterr()
    rc = main(["heading", src, "--cal", str(kinds["cal"]), *site(kind), "-o", str(tmp_path / "h.csv"), "--json"])
    out, err = capsys.readouterr()
    check(mismatch, rc, err)
    if rc == 0:   # true heading from the log's own date and place, or the options'
        doc = json.loads(out)
        year = read_log(src).utc_at_zero.astype("datetime64[Y]").astype(int) + 1970 if kind in DATED else 2025
        assert doc["model"] == ("wmm2025" if year >= 2025 else "igrf14"), (kind, year, doc["notes"])


@pytest.mark.parametrize("kind", KINDS)
def test_flight(kind, kinds, tmp_path, capsys):
    argv = ["flight", str(kinds[kind]), "-o", str(tmp_path / "f.json")]
    if kind == "ulog_sample":   # no GPS time in it: the date is asked for by name
        assert main(argv) == 2 and "pass --date" in capsys.readouterr().err
    rc = main(argv + site(kind))
    check(FLIGHT.get(kind, (0,)), rc, capsys.readouterr().err)
    if rc == 0:
        prov = json.loads((tmp_path / "f.json").read_text())["provenance"]
        assert prov["instance"] == 0 and prov["source_format"] == detect_format(kinds[kind]).rstrip("2")


@pytest.mark.parametrize("kind", KINDS)
def test_vehicle_turn_only_reads_it(kind, kinds, tmp_path, capsys):
    rc = main(["vehicle", "--turn", str(kinds[kind]), "--method", "turn-only", *site(kind),
               "-o", str(tmp_path / "v.json"), "-q"])
    check(VEHICLE.get(kind, (0,)), rc, capsys.readouterr().err)
    assert (tmp_path / "v.json").exists() == (rc == 0)


@pytest.mark.parametrize("kind", KINDS)
def test_live_replay(kind, kinds):
    import time

    from compasscal.live.sources import make_source, parse_source

    got = []
    src = make_source(parse_source(f"replay:{kinds[kind]}"), lambda b: got.append(len(b)), speed=1e6)
    src.start()
    deadline = time.monotonic() + 60
    while not src.finished and time.monotonic() < deadline:
        time.sleep(0.05)
    src.stop()
    assert src.finished and sum(got) == len(src.recording) > 0


def test_fleet_reads_every_format(kinds, tmp_path):
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from compasscal.fleet import FleetOptions, open_client, read_rows, run_fleet

    logs = tmp_path / "logs"
    logs.mkdir()
    chosen = ("ulog", "dataflash_new", "tlog_v1", "tlog_v2")   # each carries its date: no --date
    for kind in chosen:
        (logs / f"{kind}{kinds[kind].suffix}").symlink_to(kinds[kind])
    client = open_client(workers=1, processes=False)
    try:
        run_fleet([str(logs)], str(tmp_path / "out"), FleetOptions(job="flight"), client=client)
    finally:
        client.close()
        client.cluster.close()
    rows = read_rows(tmp_path / "out")
    status = {next(k for k in chosen if f"/{k}." in r["source"]): r["status"] for r in rows}
    assert status == {k: "refused" if k in FLIGHT else "ok" for k in chosen}, [r["message"] for r in rows]
