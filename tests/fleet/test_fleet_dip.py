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
from compasscal.fleet.dataset import calibration_path  # noqa: E402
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
            pred = Calibration.load(calibration_path(out, row["sha256"], 0)).quality.prediction
            assert (pred.dip_source, pred.dip_deg) == expected
            # calibrate's figure on the same log
            same = run_calibration(read_recording(str(mag_csv), units="uT"), model="full", dip_deg=dip)
            assert pred.level == pytest.approx(same.calibration.quality.prediction.level, rel=1e-9)
    finally:
        client.close()
        client.cluster.close()


@pytest.mark.parametrize("extra,named", [(["--job", "calibrate", "--dip-deg", "91"], "--dip-deg 91"),
                                         (["--job", "calibrate", "--dip-deg", "nan"], "--dip-deg nan"),
                                         (["--dip-deg", "45"], "--job calibrate")])
def test_a_dip_that_would_fail_or_be_ignored_on_every_log_is_refused_first(extra, named, mag_csv, tmp_path,
                                                                           capsys, monkeypatch):
    monkeypatch.setattr(fleet_cli, "open_client", lambda **kw: pytest.fail("a cluster was started"))
    assert main(["fleet", str(mag_csv), "--out", str(tmp_path / "out")] + extra) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith(("fleet", "dash"))]
    assert len(err) == 1 and named in err[0] and "Traceback" not in err[0], err
