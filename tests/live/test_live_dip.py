"""``compasscal live --dip-deg``: the refit states and judges a magnetometer-only stream at the site's dip given, as
calibrate --dip-deg does on the same samples (simulated sphere at a known dip of 45 deg); an impossible value is one
line at start."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.data.recording import Recording
from compasscal.live import LiveOptions, LiveSession
from compasscal.live.sources import ReplaySource
from compasscal.pipeline import assumed_dip, run_calibration
from compasscal.simulation import simulate

TRUE_DIP = 45.0


@pytest.fixture(scope="module")
def mag_only():
    rec = simulate(600, motion="sphere", seed=3, dip_deg=TRUE_DIP).recording
    return Recording(mag=rec.mag, units="uT", t_s=rec.t_s)


def _refitted(rec, **options) -> LiveSession:
    session = LiveSession(lambda sink: ReplaySource(sink, rec, speed=1e9),
                          LiveOptions(refit_worker=False, model="full", **options))
    session.source.run()
    session.refit()
    return session


@pytest.mark.parametrize("dip", [None, TRUE_DIP])
def test_the_refit_states_the_prediction_at_the_given_dip_as_calibrate(mag_only, dip):
    view = _refitted(mag_only, dip_deg=dip).view
    assert view.run is not None, view.reason
    pred = view.run.calibration.quality.prediction
    expected = ("assumed", assumed_dip.DIP_SPAN_DEG[1]) if dip is None else ("given", TRUE_DIP)
    assert (pred.dip_source, pred.dip_deg) == expected
    # calibrate's figure on the same rows (the stream hands them over as one recording)
    same = run_calibration(_stream(mag_only), model="full", dip_deg=dip)
    assert pred.level == pytest.approx(same.calibration.quality.prediction.level, rel=1e-9)


def _stream(rec: Recording) -> Recording:
    session = LiveSession(lambda sink: ReplaySource(sink, rec, speed=1e9), LiveOptions(refit_worker=False))
    session.source.run()
    return session.recording()


@pytest.mark.parametrize("bad", ["91", "nan"])
def test_an_impossible_dip_is_one_line_at_start(tmp_path, capsys, bad):
    path = tmp_path / "mag.csv"
    np.savetxt(path, np.random.default_rng(0).normal(size=(10, 3)), delimiter=",", header="mx,my,mz", comments="")
    assert main(["live", "--source", f"replay:{path}", "--no-browser", f"--dip-deg={bad}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dip-deg" in err[0] and "accepted: |dip| <= 84.26 deg" in err[0], err


@pytest.mark.parametrize("option,bad,said", [("--dip-deg", "90", "|dip| <= 84.26 deg"), ("--dip-deg", "-85", "magnetic pole"),
                                             ("--field-strength", "-5", "finite number >= 1e-12"),
                                             ("--field-strength", "nan", "finite number"),
                                             ("--field-strength", "-inf", "finite number")])
def test_a_pole_dip_or_a_bad_field_strength_is_one_line_at_start(tmp_path, capsys, option, bad, said):
    """|dip| above MAX_GIVEN_DIP_DEG (84.3: horizontal field below 6000 nT at 60000 nT) has no heading (review L3);
    --field-strength is checked as calibrate and fleet check it (L4)."""
    path = tmp_path / "mag.csv"
    np.savetxt(path, np.random.default_rng(0).normal(size=(10, 3)), delimiter=",", header="mx,my,mz", comments="")
    assert main(["live", "--source", f"replay:{path}", "--no-browser", f"{option}={bad}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and option in err[0] and said in err[0] and "Traceback" not in err[0], err
