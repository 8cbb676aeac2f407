"""``compasscal live --accel-sign gravity`` reads the accelerometer as calibrate does (negated on arrival): on a
simulated sphere whose accelerometer logs the gravity direction, live's calibration is calibrate's (measured dip
+60 deg, the simulation's), where it ignored the option and fitted the dip mirrored (-60 deg)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.core.errors import InputError
from compasscal.data.axes import ACCEL_SIGN_KEY
from compasscal.live import LiveOptions, LiveSession
from compasscal.live.lines import Samples
from compasscal.live.sources import ReplaySource
from compasscal.pipeline import run_calibration
from compasscal.simulation import simulate

#: the simulation's site (``simulate``'s default dip, deg)
TRUE_DIP = 60.0
#: the same rows through the same arithmetic in this process (as tests/live/test_session.py's SAME)
SAME = 1e-9


@pytest.fixture(scope="module")
def gravity_logged():
    """(the recording as simulated, the same with the accelerometer logging the gravity direction)."""
    rec = simulate(1500, motion="sphere", noise_std=0.3, seed=11).recording
    return rec, dataclasses.replace(rec, accel_mps2=-rec.accel_mps2)


def _replayed(rec, **options) -> LiveSession:
    session = LiveSession(lambda sink: ReplaySource(sink, rec, speed=1e9), LiveOptions(refit_worker=False, **options))
    session.source.run()
    session.refit()
    return session


def test_live_reads_a_gravity_accelerometer_as_calibrate(gravity_logged):
    rec, logged = gravity_logged
    expected = run_calibration(rec).calibration   # what calibrate --accel-sign gravity fits: the negation undone
    assert expected.quality.prediction.dip_deg == pytest.approx(TRUE_DIP, abs=0.5)
    session = _replayed(logged, accel_sign="gravity")
    assert session.view.state == "good", session.view.verdict
    cal = session.calibration()
    assert cal.quality.prediction.dip_deg == pytest.approx(expected.quality.prediction.dip_deg, abs=SAME)
    np.testing.assert_allclose(cal.matrix, expected.matrix, rtol=SAME, atol=SAME)
    assert cal.quality.prediction.level == pytest.approx(expected.quality.prediction.level, rel=SAME)
    # the stream says what it was read with, as calibrate's reading does (the convention check's advice reads it)
    assert session.recording(fitted=False).metadata[ACCEL_SIGN_KEY] == "gravity"
    # the thinned picture holds specific force too: each kept sample's accelerometer is the simulation's
    row_of = {tuple(m): i for i, m in enumerate(rec.mag)}
    kept = session.buffer.n
    rows = [row_of[tuple(m)] for m in session.buffer.mag[:kept]]
    assert kept > 100 and np.array_equal(session.buffer.accel[:kept], rec.accel_mps2[rows])
    # without the option the same stream fits the dip mirrored: what live did before it honoured --accel-sign
    mirrored = _replayed(logged).calibration()
    assert mirrored.quality.prediction.dip_deg == pytest.approx(-expected.quality.prediction.dip_deg, abs=0.01)


def test_the_cli_hands_accel_sign_to_the_session(tmp_path, monkeypatch, capsys):
    path = tmp_path / "mag.csv"
    np.savetxt(path, np.random.default_rng(0).normal(size=(10, 3)), delimiter=",", header="mx,my,mz", comments="")
    seen = {}

    def stop(factory, options):   # the session the CLI would start, stopped before any port is bound
        seen["accel_sign"] = options.accel_sign
        raise InputError("stopped here")

    monkeypatch.setattr("compasscal.cli.live.LiveSession", stop)
    assert main(["live", "--source", f"replay:{path}", "--no-browser", "--accel-sign", "gravity"]) == 2
    assert seen == {"accel_sign": "gravity"}


def test_a_bad_accel_sign_is_refused_by_the_session():
    with pytest.raises(InputError, match="accelerometer sign 'down'"):
        LiveSession(lambda sink: ReplaySource(sink, simulate(10, seed=1).recording), LiveOptions(accel_sign="down"))


def test_a_mirrored_dip_against_dip_deg_is_refused_while_streaming(gravity_logged):
    """calibrate's refusal of the input as read (here the gravity-logging accelerometer read as specific force
    against --dip-deg 60) is "refused" at once, not "keep turning": no orientation mends it."""
    _, logged = gravity_logged
    session = LiveSession(lambda sink: ReplaySource(sink, logged, speed=1e9),
                          LiveOptions(refit_worker=False, dip_deg=TRUE_DIP))
    half = len(logged) // 2
    session.ingest(Samples(logged.mag[:half], logged.accel_mps2[:half], logged.gyro_rad_s[:half], logged.units,
                           logged.t_s[:half]))
    assert not session.source.finished
    view = session.refit()
    assert view.state == "refused" and view.run is None, view.verdict
    assert view.verdict.startswith("refused: the dip given (+60 deg) has the opposite sign"), view.verdict
    assert "--accel-sign gravity" in view.verdict
    # read as logged, the same samples are calibrated
    session = LiveSession(lambda sink: ReplaySource(sink, logged, speed=1e9),
                          LiveOptions(refit_worker=False, dip_deg=TRUE_DIP, accel_sign="gravity"))
    session.ingest(Samples(logged.mag[:half], logged.accel_mps2[:half], logged.gyro_rad_s[:half], logged.units,
                           logged.t_s[:half]))
    assert session.refit().state != "refused"
