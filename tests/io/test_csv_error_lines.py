"""The careful CSV parser's refusals name the file's line, comment and blank lines counted (as the time-order
refusal does, ``io.csv_lines``): a user's editor shows that line. Before, they counted data rows only."""

from __future__ import annotations

import pytest

from compasscal.core.errors import InputError
from compasscal.io.csv import read_csv
from compasscal.io.csv_log import read_csv_log

#: comment and blank lines before the header and between the rows, and a row of empty cells (dropped, not refused)
LEAD = "# logger v2\n\nt,mx,my,mz\n0,1,2,3\n# paused\n\n,,,\n1,4,5,6\n"


@pytest.mark.parametrize("reader", [read_csv, lambda p: read_csv_log(p)])
def test_a_ragged_row_is_named_by_its_line(tmp_path, reader):
    path = tmp_path / "ragged.csv"
    path.write_text(LEAD + "2,7,8\n3,1,1,1\n")         # line 9 has 3 cells
    with pytest.raises(InputError) as err:
        reader(path)
    assert str(err.value) == f"{path}: row 9 has a different number of cells than the header (4)"


@pytest.mark.parametrize("reader", [read_csv, lambda p: read_csv_log(p)])
def test_a_cell_that_is_not_a_number_is_named_by_its_line(tmp_path, reader):
    path = tmp_path / "text.csv"
    path.write_text(LEAD + "2,7,8,9\n\n3,1,abc,1\n")   # line 11
    with pytest.raises(InputError) as err:
        reader(path)
    assert str(err.value).startswith(f"{path}: row 11, column 'my': 'abc' is not a number")


def test_without_comment_or_blank_lines_the_line_is_the_row_as_before(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("mx,my,mz\n1,2,3\n1,2\n")
    with pytest.raises(InputError, match="row 3 has a different number of cells"):
        read_csv(path)


@pytest.mark.parametrize("dropped, line", [
    ('"","",""', 3),      # quoted empty cells: dropped by the careful parser like ',,', so not counted
    ('" ", "",""', 3),     # white space inside and between the quotes: empty cells too
    ('""""', 2),          # one cell holding a quote: a row (of one cell), the short one
])
def test_a_row_of_quoted_empty_cells_is_not_counted_as_a_line(tmp_path, dropped, line):
    path = tmp_path / "quoted.csv"
    path.write_text(f"mx,my,mz\n{dropped}\n1,2\n")
    with pytest.raises(InputError) as err:
        read_csv(path)
    assert str(err.value) == f"{path}: row {line} has a different number of cells than the header (3)"
