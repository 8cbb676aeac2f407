"""A table ``compasscal extract`` wrote, piped in on standard input, is warned about once (read in counts, no GPS
fix: standard input has no sidecar beside it), naming standard input, not the temporary copy that was read: by
calibrate (``load_input``), heading (``load_fitted_input``) and apply (its copy handed on to ``load_fitted_input``).
The copy is read with ``read_recording(..., sidecar=False)``: an explicit argument, no module state."""

from __future__ import annotations

import io
import sys
import warnings

import numpy as np
import pytest

from compasscal.cli.main import main
from compasscal.io import read_recording
from compasscal.simulation import simulate
from _support.log_writers import write_dataflash

#: what both warnings of a table read without its sidecar say (``io.sidecar._warn_counts``)
COUNTS = "the magnetometer is read as counts, with no GPS fix"


@pytest.fixture(scope="module")
def table_alone(tmp_path_factory):
    """An extracted table (extract's header, a DataFlash log's mGauss) with no sidecar beside it, and the
    calibration of it in counts."""
    folder = tmp_path_factory.mktemp("piped")
    sim = simulate(800, motion="sphere", noise_std=0.3, seed=5).recording
    log, _ = write_dataflash(folder / "log.bin", {0: sim.mag * 10.0}, {"COMPASS_DEV_ID": 1.0})
    table = folder / "t.csv"
    assert main(["extract", str(log), "-o", str(table)]) == 0
    (folder / "t.csv.meta.json").unlink()
    cal = folder / "cal.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["calibrate", str(table), "--no-accel", "--model", "full", "--max-heading-error", "90", "-q",
                     "-o", str(cal)]) == 0
    return table, cal


class _Stdin:
    def __init__(self, data: bytes) -> None:
        self.buffer = io.BytesIO(data)

    def isatty(self) -> bool:
        return False


def _said(argv, table, monkeypatch, tmp_path) -> list[str]:
    monkeypatch.setattr(sys, "stdin", _Stdin(table.read_bytes()))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(argv + ["-o", str(tmp_path / "out")]) == 0
    return [str(w.message) for w in caught if COUNTS in str(w.message)]


@pytest.mark.parametrize("verb", ["calibrate", "heading"])
def test_standard_input_is_warned_about_once_by_its_name(table_alone, monkeypatch, tmp_path, verb):
    table, cal = table_alone
    argv = {"calibrate": ["calibrate", "-", "--no-accel", "--model", "full", "--max-heading-error", "90"],
            "heading": ["heading", "--cal", str(cal), "-"]}[verb]
    said = _said(argv, table, monkeypatch, tmp_path)
    assert len(said) == 1 and said[0].startswith("'-' (standard input): no unit in its header"), said


def test_apply_streams_standard_input_in_the_calibrations_unit_unwarned(table_alone, monkeypatch, tmp_path):
    """apply streams a CSV, taking an unnamed unit as the calibration's (it says so in a note): no sidecar is looked
    for beside the copy, so none is missed (as before the flag was replaced)."""
    table, cal = table_alone
    assert _said(["apply", str(cal), "-"], table, monkeypatch, tmp_path) == []


def test_a_copy_is_read_without_looking_for_a_sidecar(table_alone):
    """The same file read as the user's table warns that no sidecar is beside it; as a stream's copy, not."""
    table, _ = table_alone
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        as_copy = read_recording(table, sidecar=False)
    assert not [w for w in caught if COUNTS in str(w.message)]
    with pytest.warns(UserWarning, match="no sidecar t.csv.meta.json beside it"):
        as_table = read_recording(table)
    np.testing.assert_array_equal(as_copy.mag, as_table.mag)


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="needs named pipes")
@pytest.mark.parametrize("verb", ["calibrate", "heading"])
def test_a_named_pipe_is_warned_about_once_by_its_name(table_alone, tmp_path, verb):
    """A FIFO's copy has no sidecar beside it: heading (``cli.fitted_input.read_once``, extract's read too) warns
    for it by the pipe's name as calibrate (``io.read_recording``) does; before, heading said nothing."""
    import os
    import threading

    table, cal = table_alone
    pipe = tmp_path / "t.fifo"
    os.mkfifo(pipe)

    def writer():
        with open(pipe, "wb") as handle:
            handle.write(table.read_bytes())
    thread = threading.Thread(target=writer)
    thread.start()
    argv = {"calibrate": ["calibrate", str(pipe), "--no-accel", "--model", "full", "--max-heading-error", "90"],
            "heading": ["heading", "--cal", str(cal), str(pipe)]}[verb]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(argv + ["-o", str(tmp_path / "out")]) == 0
    thread.join()
    said = [str(w.message) for w in caught if COUNTS in str(w.message)]
    assert len(said) == 1 and said[0].startswith(f"{pipe}: no unit in its header"), said
