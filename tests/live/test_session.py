"""The live session on real recordings: on a replay of a whole recording its verdict and stated error are
``calibrate``'s on the same samples (the refit calibrates the consecutive stream, not the thinned picture)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from _support.shared_data import shared_data
from compasscal.cli.main import main
from compasscal.data.calibration import Calibration
from compasscal.io import read_recording
from compasscal.live import LiveOptions, LiveSession
from compasscal.live.lines import Samples
from compasscal.live.sources import ReplaySource
from compasscal.live.stream import Stream

#: the refit and calibrate run the same arithmetic on the same rows in this process: equal to rounding (1e-9 covers
#: a different summation order, e.g. BLAS threads); the stated figures are printed to 2-3 digits and must match
SAME = 1e-9


def _replayed(path: str, **options) -> LiveSession:
    """A session that has received the whole recording at ``path`` (replayed at once) and refitted it."""
    session = LiveSession(lambda sink: ReplaySource(sink, read_recording(path), speed=1e9),
                          LiveOptions(refit_worker=False, **options))
    session.source.run()   # in this thread: every row, in the source's batches
    assert session.source.finished
    session.refit()
    return session


def test_refused_by_calibrate_is_refused_live_with_the_same_figure(capsys):
    """Tuning recording broad_01 with --axes flu --model full: calibrate refuses it at --max-heading-error 2.5 (2.68
    deg; the default is 3 since the limit was re-set, so the limit is given: the point is the refusal's path); live on
    the thinned buffer said "accepted: save" at 0.76 deg (referee)."""
    path = str(shared_data("real/broad/broad_01_undisturbed_slow_rotation_A.csv"))
    assert main(["calibrate", path, "--axes", "flu", "--model", "full", "--max-heading-error", "2.5", "-q"]) == 3
    refusal = capsys.readouterr().err.strip().splitlines()[-1]
    session = _replayed(path, model="full", mag_axes="flu", max_heading_error_deg=2.5)
    view = session.view
    assert view.state == "refused" and view.run is None
    assert view.reason and view.reason in refusal, (view.reason, refusal)   # calibrate's message, word for word
    figure = re.search(r"predicted heading error [0-9.]+ deg", refusal).group(0)   # 2.68 deg (2.67 before stop 33)
    assert figure in view.verdict and float(figure.split()[3]) > 2.5
    assert view.n_fitted == len(session.source.recording) > session.buffer.n


def test_accepted_by_calibrate_states_calibrates_figures(tmp_path):
    """Tuning recording CK-Explorer (auto): live's model, parameters and predicted error are calibrate's."""
    path = str(shared_data("real/ckexplorer_acc_mag_log.csv"))
    out = tmp_path / "cal.json"
    assert main(["calibrate", path, "-o", str(out), "-q"]) == 0
    full = Calibration.load(out)
    session = _replayed(path)
    assert session.view.state == "good", session.view.verdict
    live = session.calibration()
    assert live.model == full.model and live.quality.n_samples == full.quality.n_samples
    np.testing.assert_allclose(live.offset, full.offset, rtol=SAME)
    np.testing.assert_allclose(live.matrix, full.matrix, rtol=SAME, atol=SAME)
    pred, expected = live.quality.prediction, full.quality.prediction
    for key in ("level", "tilt30", "level_from_parameters", "from_residual_structure"):
        assert getattr(pred, key) == pytest.approx(getattr(expected, key), rel=SAME), key
    assert session.state()["predicted_heading_error_deg"] == pytest.approx(
        max(expected.level, expected.tilt30), rel=SAME)


def test_stream_keeps_the_newest_rows_in_order_with_their_times():
    rng = np.random.default_rng(3)
    stream, keep = Stream(keep=1000), 1000
    rows, sizes = [], []
    while sum(sizes) < 5000:   # batches of every size, larger than the ring too
        sizes.append(int(rng.choice([1, 2, 7, 50, 333, 1500])))
    for k in sizes:
        table = rng.normal(size=(k, 10))
        rows.append(table)
        stream.append(Samples(table[:, 0:3], table[:, 3:6], table[:, 6:9], "uT", table[:, 9]))
    expected = np.concatenate(rows)[-keep:]
    mag, accel, gyro, t = stream.snapshot()
    assert stream.n == keep and stream.received == sum(sizes)
    np.testing.assert_array_equal(np.hstack([mag, accel, gyro, t[:, None]]), expected)
    untimed = Stream(keep=10)
    untimed.append(Samples(np.ones((3, 3)), np.ones((3, 3)), np.ones((3, 3)), "uT"))
    assert untimed.snapshot()[3] is None and untimed.n == 3


def test_a_stream_longer_than_kept_is_calibrated_on_its_newest_samples_and_says_so():
    """Beyond what the stream keeps, the refit is calibrate's verdict on the newest samples, and the state says so."""
    rec = read_recording(str(shared_data("real/ckexplorer_acc_mag_log.csv")))
    session = LiveSession(lambda sink: ReplaySource(sink, rec, speed=1e9), LiveOptions(refit_worker=False))
    session.stream = Stream(keep=5000)
    session.source.run()
    fitted = session.recording()
    assert len(fitted) == 5000 and session.stream.received == len(rec)
    np.testing.assert_array_equal(fitted.mag, rec.mag[-5000:])
    np.testing.assert_array_equal(fitted.t_s, rec.t_s[-5000:])
    session.refit()
    assert session.view.n_fitted == 5000
    assert any(f"newest 5000 of the {len(rec)} samples" in w for w in session.state()["warnings"])
