"""The flight reader's fast paths (issue 23) against what they replace: ``sorted_unique`` on rows already in time
order returns what the sort returns, and the CSV reader's median tilt from the quaternion formula is scipy's."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from compasscal.io.csv_log import _median_tilt_deg
from compasscal.io.log import sorted_unique


def _sorted_unique_by_sort(t, *arrays):
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = np.concatenate(([True], np.diff(t) > 0)) if t.size else np.zeros(0, dtype=bool)
    return (t[keep],) + tuple(a[order][keep] for a in arrays)


@pytest.mark.parametrize("case", ["increasing", "repeat", "backwards", "nan", "one", "empty"])
def test_sorted_unique_same_as_sort(case):
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.001, 0.02, 500))
    if case == "repeat":
        t[100] = t[99]
    elif case == "backwards":
        t[[10, 11]] = t[[11, 10]]
    elif case == "nan":
        t[50] = np.nan
    elif case == "one":
        t = t[:1]
    elif case == "empty":
        t = t[:0]
    v = rng.normal(size=(t.size, 3))
    got, expected = sorted_unique(t, v), _sorted_unique_by_sort(t, v)
    for g, e in zip(got, expected):
        np.testing.assert_array_equal(g, e)


def test_median_tilt_is_scipys():
    rng = np.random.default_rng(2)
    for scale in (0.05, 0.5, 3.0):          # near level, tilted, tumbling; not normalised (the reader's rows)
        q = np.column_stack([np.ones(2000), rng.normal(0, scale, (2000, 3))]) * rng.uniform(0.95, 1.05, (2000, 1))
        down = Rotation.from_quat(q, scalar_first=True).apply([0.0, 0.0, 1.0])[:, 2]
        expected = float(np.degrees(np.median(np.arccos(np.clip(down, -1.0, 1.0)))))
        assert _median_tilt_deg(q) == pytest.approx(expected, abs=1e-9)
