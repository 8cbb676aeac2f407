"""A truncated .tlog (the first 200,000 bytes of the ArduPlane SITL telemetry log, a tuning log) is read with a
truncation warning and "truncated": true in the extracted table's sidecar, as a cut .bin and .ulg are; the whole
log is not. The framing walk finds the cut wherever it falls inside a record, and only a cut on a record boundary
(which leaves a whole log, shorter) reads as whole."""

from __future__ import annotations

import json

import pytest

from compasscal.cli.main import main
from compasscal.io.tlog import tlog_truncation
from _support.shared_data import shared_data


@pytest.fixture(scope="module")
def whole():
    return shared_data("logs/arduplane_sitl_vtol.tlog").read_bytes()


def test_whole_log_is_not_truncated(whole, tmp_path):
    assert tlog_truncation(shared_data("logs/arduplane_sitl_vtol.tlog")) is None


def test_cut_log_warns_and_says_so_in_the_sidecar(whole, tmp_path):
    cut = tmp_path / "vtol_cut.tlog"
    cut.write_bytes(whole[:200000])
    with pytest.warns(UserWarning, match=r"vtol_cut.tlog: the telemetry log is truncated: it ends mid-record at byte"):
        assert main(["extract", str(cut), "-o", str(tmp_path / "t.csv")]) == 0
    meta = json.loads((tmp_path / "t.csv.meta.json").read_text())
    assert meta["metadata"]["truncated"] is True and 199900 < meta["metadata"]["truncated_at_byte"] < 200000


def test_every_cut_inside_a_record_is_found(whole, tmp_path):
    path = tmp_path / "c.tlog"
    found = []
    for size in range(100000, 100400):
        path.write_bytes(whole[:size])
        cut = tlog_truncation(path)
        found.append(cut)
        if cut is not None:
            assert cut["size"] == size and cut["offset"] < size and cut["missing"] >= 1
    # the cuts read as whole are record boundaries: the next cut's record starts there
    boundaries = [100000 + i for i, c in enumerate(found) if c is None]
    assert boundaries and len(boundaries) < len(found) // 10   # records of ~40 bytes
    for b in boundaries[1:]:
        assert found[b - 100000 + 1]["offset"] == b
