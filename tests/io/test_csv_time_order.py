"""Rows out of time order in a CSV are refused whatever the reader: a thinned block-wise read checks every row (not
only the rows it keeps), and the message names the file's line, past comment and blank lines."""

from __future__ import annotations

import numpy as np
import pytest

import compasscal.io as cio
from compasscal.cli.main import main as cli
from compasscal.core.errors import InputError
from compasscal.io.csv import read_csv
from compasscal.io.csv_lines import data_row_line
from compasscal.io.csv_stream import read_csv_streamed
from compasscal.io.thinning import _keep, thin_recording, thinning_keys, thinning_level
from compasscal.simulation import simulate

#: rows of the thinned files, and what the thinned reads keep (a tenth)
ROWS, MAX_SAMPLES = 3000, 300


def _rows(n: int = ROWS, seed: int = 0) -> tuple[str, list[str], np.ndarray]:
    """(header, data lines, magnetometer values as written): t at 100 Hz, a simulated sphere in uT."""
    rec = simulate(n, seed=seed).recording
    mag = np.round(rec.mag, 6)          # written as repr (shortest round trip): read back bit for bit
    lines = [f"{i * 0.01!r}," + ",".join(repr(float(v)) for v in mag[i]) for i in range(n)]
    return "t,mx_uT,my_uT,mz_uT", lines, mag


def _swap_time(lines: list[str], i: int) -> list[str]:
    """The time cells of data rows i and i + 1 swapped (their readings stay)."""
    out = list(lines)
    a, b = out[i].split(",", 1), out[i + 1].split(",", 1)
    out[i], out[i + 1] = f"{b[0]},{a[1]}", f"{a[0]},{b[1]}"
    return out


def _dropped_pair(mag: np.ndarray) -> int:
    """A data row i (past the first tenth) that the thinned read drops together with row i + 1."""
    keys = thinning_keys(mag)
    keep = _keep(keys, thinning_level(keys, MAX_SAMPLES))
    return next(i for i in range(ROWS // 10, ROWS - 1) if not keep[i] and not keep[i + 1])


def test_a_backward_step_that_thinning_drops_is_refused_by_the_block_reader(tmp_path, monkeypatch):
    header, lines, mag = _rows()
    i = _dropped_pair(mag)
    path = tmp_path / "big.csv"
    path.write_text("\n".join([header, *_swap_time(lines, i)]) + "\n")
    # the rows thinning keeps are in order: a check on them alone (as read_recording made) accepted the file
    kept = thin_recording(read_csv(path), MAX_SAMPLES)
    assert len(kept) <= MAX_SAMPLES and np.all(np.diff(kept.t_s) >= 0)
    expected = (f"{path}: time goes backwards at row {i + 3} (t {(i + 1) * 0.01:.9g} s, then {i * 0.01:.9g} s): "
                "sort the rows by time, or split recordings joined into one file")
    with pytest.raises(InputError) as err:   # many blocks: the pair may lie across two
        read_csv_streamed(path, max_samples=MAX_SAMPLES, block_bytes=512)
    assert str(err.value) == expected
    monkeypatch.setattr(cio, "STREAM_MIN_BYTES", 0)   # read_recording streams this small file as a large one
    with pytest.raises(InputError) as err:
        cio.read_recording(path, max_samples=MAX_SAMPLES)
    assert str(err.value) == expected
    # in order, the same file is read and thinned as before
    path.write_text("\n".join([header, *lines]) + "\n")
    rec = cio.read_recording(path, max_samples=MAX_SAMPLES)
    assert len(rec) == len(kept) and np.all(np.diff(rec.t_s) > 0)


def test_the_first_backward_step_is_named_across_blocks_and_missing_stamps(tmp_path):
    header, lines, _ = _rows(400)
    # no stamp at data row 250; row 251's (2.485 s) is below row 249's (2.49 s): file line 253
    lines[250] = "," + lines[250].split(",", 1)[1]
    lines[251] = "2.485," + lines[251].split(",", 1)[1]
    path = tmp_path / "r.csv"
    path.write_text("\n".join([header, *lines]) + "\n")
    for block_bytes in (64, 700, 1 << 20):   # about a row per block, a few rows, the whole file
        with pytest.raises(InputError, match=r"at row 253 \(t 2\.49 s, then 2\.485 s\): sort"):
            read_csv_streamed(path, max_samples=50, block_bytes=block_bytes)


def _with_comments_and_blanks(header: str, lines: list[str], *, in_body: bool) -> tuple[str, dict[int, int]]:
    """The file's text with two comment lines and a blank line before the header and, every 7th row, a blank line
    (and, ``in_body``, a comment line and a line of empty cells); and the file line of each data row."""
    out = ["# logger v2", "", "# sensor A", header]
    line_of: dict[int, int] = {}
    for k, line in enumerate(lines):
        if k % 7 == 3:
            out += ["", "  # a note", ",,,"] if in_body else [""]
        out.append(line)
        line_of[k] = len(out)
    return "\n".join(out) + "\n", line_of


@pytest.mark.parametrize("reader", ["careful", "fast", "streamed"])
def test_the_message_names_the_files_line_past_comments_and_blank_lines(tmp_path, monkeypatch, reader):
    from compasscal.io.csv import _read_numeric_fast

    header, lines, _ = _rows(200)
    swapped = _swap_time(lines, 120)
    text, line_of = _with_comments_and_blanks(header, swapped, in_body=reader == "careful")
    path = tmp_path / "r.csv"
    path.write_text(text)
    assert text.splitlines()[line_of[121] - 1] == swapped[121]   # the test's own count of lines
    # comments in the body go to the careful parser; blank lines and comments before the header do not
    assert (_read_numeric_fast(text, path, None) is None) == (reader == "careful")
    if reader == "streamed":
        monkeypatch.setattr(cio, "STREAM_MIN_BYTES", 0)
        with pytest.raises(InputError, match=rf"at row {line_of[121]} "):   # the block reader itself refuses
            read_csv_streamed(path, max_samples=50, block_bytes=256)
    with pytest.raises(InputError, match=rf"time goes backwards at row {line_of[121]} \(t 1\.21 s, then 1\.2 s\)"):
        cio.read_recording(path, max_samples=50 if reader == "streamed" else None)


def test_flight_and_apply_readers_name_the_files_line_too(tmp_path, monkeypatch):
    from compasscal.data.calibration import Calibration
    from compasscal.io import csv_stream, read_log
    from compasscal.io.calibrated_csv import write_calibrated_csv

    header, lines, _ = _rows(200)
    text, line_of = _with_comments_and_blanks(header, _swap_time(lines, 120), in_body=False)
    path = tmp_path / "r.csv"
    path.write_text(text)
    expected = rf"r\.csv: time goes backwards at row {line_of[121]} \(t 1\.21 s, then 1\.2 s\)"
    with pytest.raises(InputError, match=expected):
        read_log(path)
    cal = Calibration(offset=np.zeros(3), matrix=np.eye(3), field_strength=50.0, units="uT", model="full",
                      frame="sensor")

    def whole():   # apply streams this file: it must not fall back to reading it whole
        raise AssertionError("read whole")
    monkeypatch.setattr(csv_stream, "FIRST_ROWS", 50)   # blocks after the first 50 rows
    with pytest.raises(InputError, match=expected):
        write_calibrated_csv(cal, path, tmp_path / "out.csv", block_bytes=256, read_whole=whole)
    assert not (tmp_path / "out.csv").exists()


def test_calibrate_refuses_in_one_line_naming_the_line(tmp_path, capsys):
    header, lines, _ = _rows(600)
    text, line_of = _with_comments_and_blanks(header, _swap_time(lines, 400), in_body=True)
    path = tmp_path / "r.csv"
    path.write_text(text)
    assert cli(["calibrate", str(path), "-o", str(tmp_path / "c.json"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"time goes backwards at row {line_of[401]} (t 4.01 s, then 4 s)" in err and "\n" not in err
    assert "Traceback" not in err and not (tmp_path / "c.json").exists()


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_data_row_line_counts_lines_as_an_editor_does(tmp_path, newline):
    path = tmp_path / "r.csv"
    text = newline.join(["\ufeff# c", "", "t,mx,my,mz", "0,1,2,3", "", " # x", ", ,", "1,1,2,3", "2,,,"]) + newline
    path.write_bytes(text.encode("utf-8"))
    assert [data_row_line(path, k) for k in range(4)] == [4, 8, 9, 10]
