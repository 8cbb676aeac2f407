"""``compasscal fleet --job calibrate --dip-deg``: every log of the batch is calibrated as calibrate --dip-deg
calibrates it (a magnetometer-only CSV simulated at a known dip of 45 deg: its prediction stated at the dip given,
else at the assumed span's upper end); an impossible value, or --dip-deg with the flight job, is refused before a
cluster starts."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

import compasscal.cli.fleet as fleet_cli  # noqa: E402
from compasscal.cli.main import main  # noqa: E402
from compasscal.data.calibration import Calibration  # noqa: E402
from compasscal.fleet import FleetOptions, open_client, read_rows, run_fleet  # noqa: E402
from compasscal.fleet.dataset import row_calibration_path  # noqa: E402
from compasscal.pipeline import assumed_dip, run_calibration  # noqa: E402
from compasscal.io import read_recording  # noqa: E402
from compasscal.simulation import simulate  # noqa: E402

TRUE_DIP = 45.0


@pytest.fixture(scope="module")
def mag_csv(tmp_path_factory):
    rec = simulate(600, motion="sphere", seed=3, dip_deg=TRUE_DIP).recording
    path = tmp_path_factory.mktemp("dip") / "mag.csv"
    np.savetxt(path, np.column_stack([rec.t_s, rec.mag]), delimiter=",", header="t,mx,my,mz", comments="",
               fmt="%.9g")
    return path


def test_each_log_is_stated_at_the_given_dip(mag_csv, tmp_path):
    client = open_client(workers=1, processes=False)
    try:
        for dip, expected in ((TRUE_DIP, ("given", TRUE_DIP)), (None, ("assumed", assumed_dip.DIP_SPAN_DEG[1]))):
            out = tmp_path / f"out-{dip}"
            opts = FleetOptions(job="calibrate", units="uT", model="full", dip_deg=dip)
            run_fleet([str(mag_csv)], str(out), opts, client=client)
            row, = read_rows(out)
            assert row["status"] == "ok", row["message"]
            pred = Calibration.load(row_calibration_path(out, row)).quality.prediction
            assert (pred.dip_source, pred.dip_deg) == expected
            # calibrate's figure on the same log
            same = run_calibration(read_recording(str(mag_csv), units="uT"), model="full", dip_deg=dip)
            assert pred.level == pytest.approx(same.calibration.quality.prediction.level, rel=1e-9)
    finally:
        client.close()
        client.cluster.close()


@pytest.mark.parametrize("extra,named", [(["--job", "calibrate", "--dip-deg", "91"], "--dip-deg 91"),
                                         (["--job", "calibrate", "--dip-deg", "nan"], "--dip-deg nan"),
                                         (["--job", "calibrate", "--dip-deg", "88"], "|dip| <= 84.26 deg"),
                                         (["--dip-deg", "45"], "--job calibrate")])
def test_a_dip_that_would_fail_or_be_ignored_on_every_log_is_refused_first(extra, named, mag_csv, tmp_path,
                                                                           capsys, monkeypatch):
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: pytest.fail("a cluster was started"))
    assert main(["fleet", str(mag_csv), "--out", str(tmp_path / "out")] + extra) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith(("fleet", "dash"))]
    assert len(err) == 1 and named in err[0] and "Traceback" not in err[0], err


@pytest.fixture(scope="module")
def imu_csv(tmp_path_factory):
    """A simulated recording with an accelerometer, written the way calibrate's input options exist for: columns
    no reader guesses, the accelerometer in g and logging the gravity direction (the negated specific force)."""
    rec = simulate(600, motion="sphere", seed=3, dip_deg=TRUE_DIP).recording
    path = tmp_path_factory.mktemp("imu") / "imu.csv"
    rows = np.column_stack([rec.t_s, rec.mag, -rec.accel_mps2 / 9.80665])
    np.savetxt(path, rows, delimiter=",", header="t,p,q,r,u,v,w", comments="", fmt="%.9g")
    return path


@pytest.mark.parametrize("fit", [["--model", "auto"], ["--model", "full", "--no-accel", "--field-strength", "50"]])
def test_the_calibrate_jobs_input_options_are_calibrates(imu_csv, tmp_path, monkeypatch, fit):
    """The same command-line options to fleet --job calibrate and to calibrate give the same calibration (to
    rounding: the same reading and the same run_calibration call)."""
    options = ["--units", "uT", "--columns", "p,q,r,u,v,w", "--accel-units", "g", "--accel-sign", "gravity", *fit]
    alone = tmp_path / "cal.json"
    assert main(["calibrate", str(imu_csv), "-o", str(alone), "-q", *options]) == 0
    client = open_client(workers=1, processes=False)
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: client)
    try:
        out = tmp_path / "out"
        assert main(["fleet", str(imu_csv), "--out", str(out), "--job", "calibrate", *options]) == 0
    finally:
        client.close()
        client.cluster.close()
    row, = read_rows(out)
    batch, single = Calibration.load(row_calibration_path(out, row)), Calibration.load(alone)
    assert (batch.model, batch.frame) == (single.model, single.frame)
    assert single.frame == ("sensor" if "--no-accel" in fit else single.frame)
    np.testing.assert_allclose(batch.offset, single.offset, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(batch.matrix, single.matrix, rtol=1e-9, atol=1e-12)
    assert batch.field_strength == pytest.approx(single.field_strength, rel=1e-12)
    if "--field-strength" in fit:
        assert batch.field_strength == 50.0
    else:   # the accelerometer read (in g, gravity's sign) measures the dip
        assert batch.quality.prediction.dip_source == "measured"
        assert abs(batch.quality.prediction.dip_deg - TRUE_DIP) < 2.0


@pytest.mark.parametrize("extra", [["--no-accel"], ["--field-strength", "50"], ["--columns", "p,q,r"],
                                   ["--accel-units", "g"], ["--accel-sign", "gravity"], ["--gyro-units", "deg/s"]])
def test_calibrate_options_with_the_flight_job_are_refused(extra, mag_csv, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: pytest.fail("a cluster was started"))
    assert main(["fleet", str(mag_csv), "--out", str(tmp_path / "out")] + extra) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith(("fleet", "dash"))]
    assert len(err) == 1 and extra[0] in err[0] and "--job calibrate" in err[0], err
