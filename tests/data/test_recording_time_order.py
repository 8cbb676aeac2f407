"""``require_time_order``: the one rule every verb's reader applies to a recording's time stamps (rows out of time
order refused, named by their file row; NaN stamps passed over; equal stamps fine; carried across blocks)."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.core.errors import InputError
from compasscal.data.recording import require_time_order


def test_increasing_equal_and_missing_stamps_pass_and_the_last_is_returned():
    assert require_time_order(np.array([0.0, 0.1, 0.1, np.nan, 0.3]), "r.csv") == 0.3
    assert require_time_order(None, "r.csv", before=2.0) == 2.0
    assert require_time_order(np.array([np.nan, np.nan]), "r.csv") is None


def test_the_first_decrease_is_named_by_its_file_row_past_missing_stamps():
    # data rows 0..4 are file rows 2..6: 0.3 at data row 4 (file row 6) follows 0.5 (data row 2; row 3 has no stamp)
    with pytest.raises(InputError, match=r"^r\.csv: time goes backwards at row 6 \(t 0\.5 s, then 0\.3 s\): sort the "
                                         r"rows by time, or split recordings joined into one file$"):
        require_time_order(np.array([0.1, 0.2, 0.5, np.nan, 0.3, 0.1]), "r.csv")


def test_blocks_are_checked_across_their_boundary():
    last = require_time_order(np.array([0.0, 0.1, 0.2]), "r.csv")
    # the next block starts at file row 5 (three data rows before it): its first stamp is below the last one
    with pytest.raises(InputError, match=r"at row 5 \(t 0\.2 s, then 0\.15 s\)"):
        require_time_order(np.array([0.15, 0.3]), "r.csv", first_row=5, before=last)
    with pytest.raises(InputError, match=r"at row 7 \(t 0\.3 s, then 0\.25 s\)"):
        require_time_order(np.array([np.nan, 0.3, 0.25]), "r.csv", first_row=5, before=last)
