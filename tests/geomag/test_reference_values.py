"""compasscal.geomag against the official NOAA/BGS test values and the tables printed in the technical reports.

Tolerances follow the printed precision of each column:
* test-value files: X, Y, Z, H, F to 1e-3 nT (NOAA's X, H, F differ from every double-precision implementation,
  including pygeomag, by up to 7e-4 nT); D, I are printed to 0.01 deg -> 0.005 deg; the rates are printed to
  1e-6 but NOAA's X rate shares the ~1.5e-8 relative offset of X, so rates are checked to 2e-6.
* report tables: nT columns printed to 0.1 -> 0.05, angles and angle rates to 0.01 -> 0.005.
"""

from __future__ import annotations

import numpy as np
import pytest

from compasscal.geomag import field

from _support.pythons import needs_wmmhr

EPS = 1e-9  # room for a printed value that sits exactly on a rounding boundary

VALUE_COLUMNS = {"X_nT": "north_nT", "Y_nT": "east_nT", "Z_nT": "down_nT", "H_nT": "horizontal_nT",
                 "F_nT": "total_nT"}
ANGLE_COLUMNS = {"D_deg": "declination_deg", "I_deg": "inclination_deg"}
RATE_COLUMNS = {"Xdot_nT_yr": "north_rate_nT_yr", "Ydot_nT_yr": "east_rate_nT_yr", "Zdot_nT_yr": "down_rate_nT_yr",
                "Hdot_nT_yr": "horizontal_rate_nT_yr", "Fdot_nT_yr": "total_rate_nT_yr"}
ANGLE_RATE_COLUMNS = {"Ddot_deg_yr": "declination_rate_deg_yr", "Idot_deg_yr": "inclination_rate_deg_yr"}


def _evaluate(rows, model):
    return field(rows["lat_deg"], rows["lon_deg"], rows["height_km"], rows["date_decyear"], model=model)


def _check(rows, result, columns, tolerance):
    for column, attribute in columns.items():
        ours = getattr(result, attribute)
        worst = np.max(np.abs(ours - rows[column]))
        assert worst <= tolerance + EPS, f"{column}: worst difference {worst:.3g} > {tolerance}"


@pytest.mark.parametrize("model,filename", [("wmm2025", "WMM2025_test_values.csv"),
                                            pytest.param("wmmhr2025", "WMMHR2025_test_values.csv",
                                                         marks=needs_wmmhr)])
def test_official_test_values(table, model, filename):
    rows = table(filename)
    assert rows["lat_deg"].size == 100
    result = _evaluate(rows, model)
    _check(rows, result, VALUE_COLUMNS, 1e-3)
    _check(rows, result, ANGLE_COLUMNS, 0.005)
    _check(rows, result, RATE_COLUMNS, 2e-6)
    _check(rows, result, ANGLE_RATE_COLUMNS, 2e-6)


@pytest.mark.parametrize("model,filename", [("wmm2025", "WMM2025_report_table.csv"),
                                            pytest.param("wmmhr2025", "WMMHR2025_report_table.csv",
                                                         marks=needs_wmmhr)])
def test_report_tables_including_grid_variation(table, model, filename):
    rows = table(filename)
    assert rows["lat_deg"].size == 12
    result = _evaluate(rows, model)
    _check(rows, result, VALUE_COLUMNS, 0.05)
    _check(rows, result, ANGLE_COLUMNS, 0.005)
    _check(rows, result, RATE_COLUMNS, 0.05)
    _check(rows, result, ANGLE_RATE_COLUMNS, 0.005)
    defined = ~np.isnan(rows["GV_deg"])
    np.testing.assert_array_equal(np.isnan(result.grid_variation_deg), ~defined)
    assert np.max(np.abs(result.grid_variation_deg[defined] - rows["GV_deg"][defined])) <= 0.005 + EPS


def test_single_point_calls_match_the_vectorised_call(table):
    rows = table("WMM2025_test_values.csv")
    vector = _evaluate(rows, "wmm2025")
    for i in range(0, 100, 17):
        one = field(rows["lat_deg"][i], rows["lon_deg"][i], rows["height_km"][i], rows["date_decyear"][i])
        assert one.north_nT.shape == ()
        assert float(one.declination_deg) == pytest.approx(vector.declination_deg[i], abs=1e-12)
        assert float(one.down_nT) == pytest.approx(vector.down_nT[i], abs=1e-9)


def test_agrees_with_pygeomag_at_random_points():
    """pygeomag (a per-point pure Python WMM implementation, test dependency) at random points and heights."""
    import pygeomag  # in requirements.lock
    rng = np.random.default_rng(7)
    lat = rng.uniform(-89.9, 89.9, 40)
    lon = rng.uniform(-180, 180, 40)
    alt = rng.uniform(-1, 850, 40)
    date = rng.uniform(2025.0, 2030.0, 40)
    ours = field(lat, lon, alt, date)
    reference = pygeomag.GeoMag(coefficients_file="wmm/WMM_2025.COF")
    for i in range(lat.size):
        theirs = reference.calculate(glat=lat[i], glon=lon[i], alt=alt[i], time=date[i])
        assert ours.north_nT[i] == pytest.approx(theirs.x, abs=1e-5)
        assert ours.east_nT[i] == pytest.approx(theirs.y, abs=1e-5)
        assert ours.down_nT[i] == pytest.approx(theirs.z, abs=1e-5)
        assert ours.declination_deg[i] == pytest.approx(theirs.d, abs=1e-8)
