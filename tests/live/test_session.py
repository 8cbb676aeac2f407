"""The live session on a real recording: the thinned buffer gives the calibration calibrate gives on every sample."""

from __future__ import annotations

import numpy as np

from compasscal.pipeline import run_calibration
from _support.shared_data import shared_data
from compasscal.io import read_recording
from compasscal.live import LiveOptions, LiveSession
from compasscal.live.lines import Samples


class Fed:
    """A source the test feeds by hand."""

    kind = "test"
    finished = False
    units_source = "option"

    def __init__(self, units: str):
        self.units = units

    def start(self):
        pass

    def stop(self):
        pass


def test_bundled_real_recording_thinned_agrees_with_calibrate():
    rec = read_recording(shared_data("real/ckexplorer_acc_mag_log.csv"))  # CK-Explorer: 12,000 real samples
    session = LiveSession(lambda sink: Fed(rec.units), LiveOptions())
    n = len(rec)
    gyro = np.full((n, 3), np.nan)
    for k in range(0, n, 50):  # as a source delivers it
        rows = slice(k, k + 50)
        session.ingest(Samples(rec.mag[rows], rec.accel_mps2[rows], gyro[rows], rec.units))
    view = session.refit()
    assert session.buffer.n == session.options.capacity < n  # bounded
    assert view.state == "good", view.reason
    live = view.run.calibration
    full = run_calibration(rec).calibration
    assert live.model == full.model
    # the kept eighth of the samples determines the same offset and matrix within the uncertainty it states
    offset_error = np.abs(live.offset - full.offset)
    assert np.all(offset_error <= 3 * live.offset_std), (offset_error, live.offset_std)
    assert np.all(np.abs(live.matrix - full.matrix) <= 3 * live.matrix_std + 1e-12)
    # fewer samples: a larger, never a smaller, error from the parameters' uncertainty than calibrate states on all
    # of them; the residual's structure is the sensor's, measured by both (here over different windows: the live
    # source sends no time stamps, the file's t column is a sample index), so only the parameter part must grow
    pred_live = live.quality.predicted_heading_error_deg
    pred_full = full.quality.predicted_heading_error_deg
    assert pred_full.tilt30_from_parameters <= pred_live.tilt30_from_parameters
    assert pred_live.tilt30 <= session.options.max_heading_error_deg
