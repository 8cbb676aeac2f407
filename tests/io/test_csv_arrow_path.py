"""The whole-file CSV reader's fast path: pyarrow's reader where installed (issue 23: a 50 MB flight log in 0.2 s
of CPU where np.loadtxt took 0.8 s), np.loadtxt without it or for any row pyarrow does not take (a ragged row, an
empty cell, a cell that is not a number) -- the same arrays to the bit either way, and the same None (the careful
parser's turn) for what neither takes."""

import sys

import numpy as np
import pytest

from compasscal.io import csv as csv_io

pytest.importorskip("pyarrow")

ROWS = [(0.0, 0.1, -2.5e-7, 1e300), (0.01, 0.30000000000000004, 5.0, -0.0), (0.02, 1 / 3, 12345.678901234567, 7e-310)]
PLAIN = "t,mx,my,mz\n" + "".join(",".join(repr(v) for v in row) + "\n" for row in ROWS)
CASES = {
    "plain": PLAIN,
    "empty cells": "t,mx,my,mz\n0,,2,3\n1,4,5,\n",
    "nan and inf": "t,mx,my,mz\n0,nan,NaN,inf\n1,-inf,Infinity,5\n",
    "a blank line": "t,mx,my,mz\n0,1,2,3\n\n1,4,5,6\n",
    "no final line break": "t,mx,my,mz\n0,1,2,3\n1,4,5,6",
    "semicolons": "t;mx;my;mz\n0;1;2;3\n1;4;5;6\n",
    "a text column": "t,mx,my,mz,note\n0,1,2,3,x\n1,4,5,6,y\n",
    "a ragged row": "t,mx,my,mz\n0,1,2,3,4\n1,4,5,6\n",
    "a short row": "t,mx,my,mz\n0,1,2\n1,4,5,6\n",
    "a blank cell": "t,mx,my,mz\n0, ,2,3\n1,4,5,6\n",
    "not a number": "t,mx,my,mz\n0,abc,2,3\n1,4,5,6\n",
}


def _read(text, every_column):
    parsed = csv_io._read_numeric_fast(text, "x.csv", None, every_column=every_column)
    if parsed is None:
        return None
    header, _, _, column_block = parsed
    cols = range(len(header)) if every_column else [0, 1, 2, 3]
    return [column_block([i]) for i in cols]


def _same(a, b):
    return (a is None and b is None) or (a is not None and b is not None and len(a) == len(b) and all(
        x.shape == y.shape and x.tobytes() == y.tobytes() for x, y in zip(a, b)))


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("every_column", [False, True])
def test_pyarrow_and_loadtxt_read_the_same(name, every_column, monkeypatch):
    text = CASES[name]
    with_arrow = _read(text, every_column)
    monkeypatch.setitem(sys.modules, "pyarrow", None)           # import pyarrow now raises ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.csv", None)
    assert _same(with_arrow, _read(text, every_column))


def test_the_plain_numbers_come_from_pyarrow_exactly(monkeypatch):
    def no_loadtxt(*args, **kwargs):
        raise AssertionError("np.loadtxt called for a plain CSV")

    monkeypatch.setattr(csv_io.np, "loadtxt", no_loadtxt)
    cols = _read(PLAIN, True)
    assert cols is not None
    np.testing.assert_array_equal(np.column_stack(cols), np.array(ROWS))


def test_empty_cells_are_nan_through_loadtxts_path():
    empty = _read(CASES["empty cells"], False)
    assert np.isnan(empty[1][0, 0]) and np.isnan(empty[3][1, 0]) and empty[1][1, 0] == 4.0


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_file_bytes_read_as_the_decoded_text(name):
    """read_csv and read_csv_log hand the fast reader the file's bytes (no decoded copy of a 50 MB log and no
    re-encoded one, issue 23): the same arrays and the same None as from the text, a byte-order mark skipped."""
    text = CASES[name]
    for every_column in (False, True):
        want = _read(text, every_column)
        assert _same(want, _read(text.encode("ascii"), every_column))
        assert _same(want, _read(b"\xef\xbb\xbf" + text.encode("ascii"), every_column))
        assert _same(want, _read(text.replace("\n", "\r\n").encode("ascii"), every_column))
    assert _read("t,mx,my,mz\n0,1,2,3\n".encode("utf-8") + "1,\u00e9,5,6\n".encode("utf-8"), True) is None
