"""Where a CSV recording's data row is in its file: the line an editor shows, for the messages that name a row.

The CSV readers drop lines that hold no row before they count rows (comment and blank lines, the lines before the
header, a line of empty cells), so the k-th row they return is not the file's line k + 2. ``data_row_line`` counts
the lines again as they do, only when a message needs one (reading the file up to that row).
"""

from __future__ import annotations

import csv
import os
from typing import Callable

#: characters of a line that holds no cell with content (the careful parser drops such a row, the fast readers
#: send the file to it): the delimiters it may sniff, white space and quotes (a line left with nothing else is
#: parsed as the careful parser parses it: ``_empty_cells``)
_EMPTY_CELLS = str.maketrans("", "", ',; \t\r\n\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"')


def _sniffed_delimiter(header: str) -> str:
    """The delimiter the careful parser (``compasscal.io.csv._parse_careful``) sniffs from the header line."""
    try:
        return csv.Sniffer().sniff(header, delimiters=",;\t ").delimiter
    except csv.Error:
        return ","


def _empty_cells(piece: str, delimiter: str) -> bool:
    """Whether the careful parser drops line ``piece`` as a row of empty cells: quotes are read as it reads them
    (``"",""`` is two empty cells; ``""""`` one cell holding a quote)."""
    if piece.translate(_EMPTY_CELLS):
        return False
    if '"' not in piece:
        return True
    cells = next(csv.reader([piece], delimiter=delimiter, skipinitialspace=True), [])
    return not any(c.strip() for c in cells)


def data_row_line(path: str | os.PathLike, row: int) -> int:
    """The 1-based line of the file (lines end at ``\\n``, ``\\r\\n`` or ``\\r``, as an editor counts them) that
    holds data row ``row`` (0-based) as the CSV readers count rows: after the header (the first line that is
    neither blank nor a ``#`` comment), every line but blank ones, comments and lines of empty cells. A line split
    further by a control character the careful parser splits on (``str.splitlines``) counts each piece. ``row``
    past the end: the line after the last."""
    delimiter: str | None = None   # the header's, once it is seen
    seen = -1
    line = 0
    with open(path, encoding="utf-8-sig", errors="replace", newline="") as handle:
        for line, physical in enumerate(handle, start=1):
            for piece in physical.splitlines() or [""]:
                if not piece.strip() or piece.lstrip().startswith("#"):
                    continue
                if delimiter is None:
                    delimiter = _sniffed_delimiter(piece)
                    continue
                if _empty_cells(piece, delimiter):
                    continue
                seen += 1
                if seen == row:
                    return line
    return line + 1


def row_lines(path: str | os.PathLike) -> Callable[[int], int]:
    """``data_row_line`` of ``path``, for ``compasscal.data.recording.require_time_order``'s ``line_of``."""
    return lambda row: data_row_line(path, row)


__all__ = ["data_row_line", "row_lines"]
