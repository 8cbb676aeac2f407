"""A fleet re-run into the same dataset with other options calibrates again (the options are part of the skip key,
``FleetOptions.fingerprint``, recorded per row), the same options skip; options that would fail on every log are
refused before a cluster starts (exit 2, one line)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

import compasscal.cli.fleet as fleet_cli  # noqa: E402
from compasscal.cli.main import main  # noqa: E402
from compasscal.data.calibration import Calibration  # noqa: E402
from compasscal.fleet import FleetOptions, latest, read_rows, run_fleet  # noqa: E402
from compasscal.fleet.dataset import calibration_path, row_calibration_path  # noqa: E402
from compasscal.pipeline import assumed_dip  # noqa: E402
from compasscal.simulation import simulate  # noqa: E402


@pytest.fixture(scope="module")
def mag_csv(tmp_path_factory):
    rec = simulate(600, motion="sphere", seed=3, dip_deg=45.0).recording
    path = tmp_path_factory.mktemp("rerun") / "mag.csv"
    np.savetxt(path, np.column_stack([rec.t_s, rec.mag]), delimiter=",", header="t,mx,my,mz", comments="",
               fmt="%.9g")
    return path



def test_other_options_calibrate_again_and_the_same_skip(mag_csv, tmp_path, client):
    out = str(tmp_path / "out")
    first = FleetOptions(job="calibrate", units="uT", model="full")
    given = FleetOptions(job="calibrate", units="uT", model="full", dip_deg=45.0)
    assert first.fingerprint != given.fingerprint
    assert FleetOptions(job="calibrate", units="uT", model="full").fingerprint == first.fingerprint
    r1 = run_fleet([str(mag_csv)], out, first, client=client)
    assert (r1.run, r1.skipped) == (1, 0)
    r2 = run_fleet([str(mag_csv)], out, given, client=client)
    assert (r2.run, r2.skipped) == (1, 0)       # was: skipped, the file still "dip assumed 75"
    r3 = run_fleet([str(mag_csv)], out, given, client=client)
    assert (r3.run, r3.skipped) == (0, 1)
    rows = read_rows(out)
    assert sorted(r["options"] for r in rows) == sorted([first.fingerprint, given.fingerprint])
    row, = latest(rows)
    assert row["options"] == given.fingerprint
    pred = Calibration.load(row_calibration_path(out, row)).quality.prediction
    assert (pred.dip_source, pred.dip_deg) == ("given", 45.0)
    assert assumed_dip.DIP_SPAN_DEG[1] != 45.0
    # the earlier row's calibration is its own file, not overwritten by the re-run's (was one <sha256>-0.json):
    # still the assumed dip it was stated at
    older, = (r for r in rows if r["options"] == first.fingerprint)
    assert row_calibration_path(out, older) != row_calibration_path(out, row)
    pred_older = Calibration.load(row_calibration_path(out, older)).quality.prediction
    assert (pred_older.dip_source, pred_older.dip_deg) == ("assumed", assumed_dip.DIP_SPAN_DEG[1])
    assert not calibration_path(out, row["sha256"], 0).exists()   # the old name is no longer written


def test_error_rows_of_other_options_do_not_block_the_corrected_run(mag_csv, tmp_path, client):
    out = str(tmp_path / "out")
    wrong = FleetOptions(job="calibrate", units="uT", model="full", columns="p,q,r")  # not in the header
    r1 = run_fleet([str(mag_csv)], out, wrong, client=client)
    assert (r1.run, r1.ok, r1.failed_logs) == (1, 0, 1)
    assert read_rows(out)[0]["status"] == "error"
    right = FleetOptions(job="calibrate", units="uT", model="full", columns="mx,my,mz")
    r2 = run_fleet([str(mag_csv)], out, right, client=client)
    assert (r2.run, r2.ok, r2.skipped) == (1, 1, 0)


def test_a_row_without_a_fingerprint_is_retried(mag_csv, tmp_path, client):
    """A task that never finished (its worker died) writes a row without options: the next run retries it."""
    from compasscal.fleet.dataset import write_part
    from compasscal.fleet.tasks import failure_row, sha256_file

    out = str(tmp_path / "out")
    write_part(out, [failure_row(str(mag_csv), sha256_file(str(mag_csv)), "calibrate", "KilledWorker: died")])
    r = run_fleet([str(mag_csv)], out, FleetOptions(job="calibrate", units="uT", model="full"), client=client)
    assert (r.run, r.ok, r.skipped) == (1, 1, 0)


@pytest.mark.parametrize("extra,named", [
    (["--columns", "a,b"], "--columns takes 3"),
    (["--no-accel", "--model", "full-accel"], "--model full-accel needs the accelerometer"),
    (["--axes", "x,x,z"], "--axes: axis spec"),
    (["--accel-axes", "up"], "--accel-axes:"),
])
def test_batch_wide_option_errors_are_refused_before_the_cluster(extra, named, mag_csv, tmp_path, capsys,
                                                                 monkeypatch):
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: pytest.fail("a cluster was started"))
    assert main(["fleet", str(mag_csv), "--out", str(tmp_path / "out"), "--job", "calibrate"] + extra) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith(("fleet", "dash"))]
    assert len(err) == 1 and named in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "out").exists()
