"""The status before the first refit: the session has samples (3000 replayed) but has not fitted them yet; the
verdict said "keep turning: no samples yet" (a referee saw it after 3000 samples). It says the fit has not run."""

from __future__ import annotations

from compasscal.cli.live import status_line
from compasscal.live import LiveOptions, LiveSession
from compasscal.live.sources import ReplaySource
from compasscal.simulation import simulate


def test_samples_received_but_not_fitted_do_not_read_as_no_samples():
    rec = simulate(3000, seed=2).recording
    session = LiveSession(lambda sink: ReplaySource(sink, rec, speed=1e9), LiveOptions(refit_worker=False))
    session.source.run()   # every row received, no refit yet
    state = session.state()
    assert state["samples"] == 3000
    line = status_line(state)
    assert "no samples" not in line and "not fitted yet" in line, line
