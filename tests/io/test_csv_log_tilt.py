"""The flight CSV's quaternion-order check (io.csv_log._scalar_last) takes the arccos of the middle values only
(issue 23): the same median tilt to the bit as the arccos of every row, for odd and even counts, both orders."""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.io.csv_log import LEVEL_TILT_DEG, _median_tilt_deg, _scalar_last


def _every_row(q):
    w, x, y, z = np.asarray(q, dtype=np.float64).T
    down = (w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z)
    return float(np.degrees(np.median(np.arccos(np.clip(down, -1.0, 1.0)))))


@pytest.mark.parametrize("n", [1, 2, 3, 10, 11, 5000, 5001])
def test_the_median_tilt_is_the_median_of_every_rows_tilt(rng, n):
    for level in (1.0, 10.0):           # random attitudes, and mostly level ones (w large)
        q = rng.normal(size=(n, 4)) * np.array([level, 1.0, 1.0, 1.0])
        swapped = q[:, [3, 0, 1, 2]]
        assert _median_tilt_deg(q) == _every_row(q)
        assert _median_tilt_deg(swapped) == _every_row(swapped)
        for p in (q, swapped):          # the columns read as written, and as x,y,z,w
            assert _scalar_last(p) == (_every_row(p) > LEVEL_TILT_DEG >= _every_row(p[:, [3, 0, 1, 2]]))
