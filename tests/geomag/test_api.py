"""field() API: broadcasting, date inputs, validity rules, zones, uncertainty, serialisation."""

from __future__ import annotations

import datetime as dt
import json
import warnings

import numpy as np
import pytest

from compasscal.core.errors import CompassCalError, FieldModelError, InputError
from compasscal.geomag import MODELS, FieldModelWarning, GeomagResult, decimal_year, field

from _support.pythons import needs_wmmhr

ARRAY_FIELDS = [name for name in GeomagResult.__dataclass_fields__ if name != "model"]


def test_models_list():
    assert MODELS == ("wmm2025", "wmmhr2025", "igrf14")
    with pytest.raises(FieldModelError, match="unknown field model"):
        field(0, 0, 0, 2026.0, model="emm2017")


@needs_wmmhr
def test_model_names_are_case_insensitive():
    assert field(0, 0, 0, 2026.0, model="WMMHR2025").model == "WMMHR2025"


def test_scalar_input_gives_0d_arrays():
    result = field(45.0, 10.0, 0.0, 2026.0)
    for name in ARRAY_FIELDS:
        value = getattr(result, name)
        assert isinstance(value, np.ndarray) and value.shape == (), name
    assert result.blackout.dtype == bool


@pytest.mark.parametrize("lat,lon,alt,date,shape", [
    (np.linspace(-80, 80, 7), 10.0, 0.0, 2026.0, (7,)),
    (np.linspace(-80, 80, 7)[:, None], np.linspace(-180, 170, 5)[None, :], 0.0, 2026.0, (7, 5)),
    (10.0, 20.0, np.array([0.0, 100.0, 800.0]), np.array([[2025.5], [2029.0]]), (2, 3)),
])
def test_broadcasting(lat, lon, alt, date, shape):
    result = field(lat, lon, alt, date)
    for name in ARRAY_FIELDS:
        assert getattr(result, name).shape == shape, name
    # Every element equals the scalar evaluation at the broadcast inputs.
    b_lat, b_lon, b_alt, b_date = np.broadcast_arrays(lat, lon, alt, date)
    index = tuple(s - 1 for s in shape)
    one = field(b_lat[index], b_lon[index], b_alt[index], b_date[index])
    assert float(one.total_nT) == pytest.approx(result.total_nT[index], abs=1e-9)


def test_decimal_year_convention():
    assert decimal_year(dt.date(2025, 1, 1)) == 2025.0
    assert decimal_year(dt.date(2025, 7, 2)) == pytest.approx(2025 + 182 / 365)   # day 183 of 365
    assert decimal_year(dt.date(2028, 12, 31)) == pytest.approx(2028 + 365 / 366)  # leap year
    assert decimal_year("2027-07-02") == pytest.approx(2027 + 182 / 365)
    assert decimal_year(dt.datetime(2025, 1, 2, 12, 0)) == pytest.approx(2025 + 1.5 / 365)
    aware = dt.datetime(2025, 1, 2, 14, 0, tzinfo=dt.timezone(dt.timedelta(hours=2)))
    assert decimal_year(aware) == pytest.approx(2025 + 1.5 / 365)
    assert decimal_year(np.datetime64("2026-01-01")) == 2026.0
    np.testing.assert_allclose(decimal_year(np.array(["2025-01-01", "2026-07-02"], dtype="datetime64[D]")),
                               [2025.0, 2026 + 182 / 365])
    np.testing.assert_allclose(decimal_year(["2025-01-01", "2029-01-01"]), [2025.0, 2029.0])
    assert decimal_year(2026.25) == 2026.25
    with pytest.raises(InputError):
        decimal_year("next tuesday")


def test_all_date_forms_give_the_same_field():
    expected = float(field(-33.9, 18.4, 0.1, 2026 + 59 / 365).declination_deg)   # 2026-03-01 = day 60
    for date in (dt.date(2026, 3, 1), dt.datetime(2026, 3, 1), np.datetime64("2026-03-01"), "2026-03-01"):
        assert float(field(-33.9, 18.4, 0.1, date).declination_deg) == pytest.approx(expected, abs=1e-12)
    array = field(-33.9, 18.4, 0.1, np.array(["2026-03-01", "2026-03-01"], dtype="datetime64[D]"))
    np.testing.assert_allclose(array.declination_deg, expected, atol=1e-12)


def test_date_outside_wmm_window():
    with pytest.raises(FieldModelError) as info:
        field(45.0, 10.0, 0.0, 2031.2)
    message = str(info.value)
    assert "2031.20" in message and "WMM2025's validity 2025.0-2030.0" in message
    assert "--allow-extrapolation" in message and "--model igrf14" in message
    with pytest.raises(FieldModelError, match="2024.50"):
        field([45.0, 45.0], 10.0, 0.0, [2026.0, 2024.5])
    assert isinstance(FieldModelError("x"), CompassCalError)
    # The window is closed: both ends are valid.
    field(0.0, 0.0, 0.0, [2025.0, 2030.0])


def test_extrapolation_warns_and_extends_linearly():
    with pytest.warns(FieldModelWarning, match="outside WMM2025's validity"):
        late = field(45.0, 10.0, 0.0, 2031.0, allow_extrapolation=True)
    edge = field(45.0, 10.0, 0.0, 2030.0)
    assert float(late.north_nT) == pytest.approx(float(edge.north_nT + edge.north_rate_nT_yr), abs=1e-6)
    assert issubclass(FieldModelWarning, UserWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        field(45.0, 10.0, 0.0, 2029.0, allow_extrapolation=True)  # inside: no warning


@pytest.mark.parametrize("kwargs,match", [
    (dict(lat_deg=90.5), "latitude"),
    (dict(lat_deg=-91.0), "latitude"),
    (dict(alt_km=-1.5), "altitude"),
    (dict(alt_km=851.0), "altitude"),
    (dict(lat_deg=np.nan), "latitude"),
    (dict(lon_deg=np.nan), "longitude"),
    (dict(alt_km=np.nan), "altitude"),
    (dict(date=np.nan), "date"),
    (dict(lon_deg=np.inf), "longitude"),
])
def test_invalid_inputs(kwargs, match):
    arguments = dict(lat_deg=10.0, lon_deg=20.0, alt_km=0.0, date=2026.0) | kwargs
    with pytest.raises(FieldModelError, match=match):
        field(**arguments)
    with pytest.raises(FieldModelError, match=match):
        field(**arguments, allow_extrapolation=True)


@pytest.mark.parametrize("name, bad, match", [("lat_deg", 90.0000001, "latitude"), ("lon_deg", -np.inf, "longitude"),
                                              ("alt_km", 850.001, "altitude"), ("date", np.nan, "date"),
                                              ("date", 2031.0, "outside WMM2025's validity")])
def test_one_bad_value_among_many_is_refused_by_name(name, bad, match):
    """The checks' fast path (a min and a max per input) lets no single bad value through."""
    arguments = dict(lat_deg=np.linspace(-90.0, 90.0, 5001), lon_deg=np.linspace(-180.0, 180.0, 5001),
                     alt_km=np.linspace(-1.0, 850.0, 5001), date=np.linspace(2025.0, 2029.9, 5001))
    arguments[name][2500] = bad
    with pytest.raises(FieldModelError, match=match):
        field(**arguments)


def test_altitude_limits_are_inclusive():
    result = field(0.0, 0.0, [-1.0, 850.0], 2026.0)
    assert np.all(result.total_nT > 0)


def test_blackout_and_caution_zones():
    # Near the north magnetic pole (~85.8N 139W in 2026) H is tiny; at the equator it is large.
    lat = np.array([85.8, 82.0, 0.0])
    lon = np.array([-139.0, -120.0, 0.0])
    result = field(lat, lon, 0.0, 2026.0)
    np.testing.assert_array_equal(result.blackout, result.horizontal_nT < 2000.0)
    np.testing.assert_array_equal(result.caution, result.horizontal_nT < 6000.0)
    assert result.blackout[0] and result.caution[0]
    assert not result.blackout[2] and not result.caution[2]
    assert np.all(result.caution[result.blackout])


def test_uncertainty_models():
    result = field([0.0, 85.8], [0.0, -139.0], 0.0, 2026.0)
    h = result.horizontal_nT
    np.testing.assert_allclose(result.declination_uncertainty_deg, np.sqrt(0.26 ** 2 + (5417 / h) ** 2))
    np.testing.assert_allclose(result.inclination_uncertainty_deg, 0.20)
    assert result.declination_uncertainty_deg[1] > 1.0   # large near the magnetic pole


@needs_wmmhr
def test_uncertainty_model_of_wmmhr():
    high = field(0.0, 0.0, 0.0, 2026.0, model="wmmhr2025")
    assert float(high.declination_uncertainty_deg) == pytest.approx(
        np.sqrt(0.25 ** 2 + (5205 / float(high.horizontal_nT)) ** 2))
    assert float(high.inclination_uncertainty_deg) == 0.19


@needs_wmmhr
def test_wmmhr_error_model_is_noaas():
    """The WMMHR2025 error model is the one NOAA's ``wmmhr`` package lists (its uncertainty.py)."""
    from wmmhr.uncertainty import err_models
    from compasscal.geomag.model import _ERROR_MODELS
    assert _ERROR_MODELS["wmmhr2025"] == (err_models["D_OFFSET"], err_models["D_COEF"], err_models["I"])


@pytest.mark.parametrize("date, shown", [("2024-12-31T23:59", "2024-12-31T23:59:00"),
                                         ("2030-01-01T00:00:30", "2030-01-01T00:00:30")])
def test_a_date_just_outside_the_window_does_not_read_as_inside(date, shown):
    """The message names the date itself and a decimal year with the digits that place it outside 2025.0-2030.0
    (to 2 digits, 2024-12-31T23:59 read "2025.00 is outside 2025.0-2030.0")."""
    with pytest.raises(FieldModelError) as refused:
        field(0.0, 0.0, 0.0, date)
    message = str(refused.value)
    assert shown in message and "validity 2025.0-2030.0" in message
    decimal = float(message.split("decimal year ")[1].split(")")[0])
    assert not 2025.0 <= decimal <= 2030.0, message
    with pytest.warns(FieldModelWarning, match=shown):
        field(0.0, 0.0, 0.0, date, allow_extrapolation=True)


def test_grid_variation_definition():
    lat = np.array([54.9, 55.0, 70.0, -55.0, -70.0, 0.0])
    lon = np.array([10.0, 10.0, -150.0, 120.0, 170.0, 10.0])
    result = field(lat, lon, 0.0, 2026.0)
    d = result.declination_deg
    gv = result.grid_variation_deg
    assert np.isnan(gv[0]) and np.isnan(gv[5])
    wrap = lambda a: (a + 180.0) % 360.0 - 180.0  # noqa: E731  (no exact +-180 in these cases)
    np.testing.assert_allclose(gv[1:3], wrap(d[1:3] - lon[1:3]), atol=1e-9)
    np.testing.assert_allclose(gv[3:5], wrap(d[3:5] + lon[3:5]), atol=1e-9)
    assert np.all(np.abs(gv[1:5]) <= 180.0)


def test_longitude_is_periodic():
    a = field(-80.0, 240.0, 0.0, 2026.0)
    b = field(-80.0, -120.0, 0.0, 2026.0)
    assert float(a.declination_deg) == pytest.approx(float(b.declination_deg), abs=1e-9)
    assert float(a.grid_variation_deg) == pytest.approx(float(b.grid_variation_deg), abs=1e-9)


def test_to_dict_is_json():
    scalar = field(70.0, 10.0, 0.0, 2026.0).to_dict()
    assert set(scalar) == {"model", *ARRAY_FIELDS}
    assert isinstance(scalar["declination_deg"], float) and isinstance(scalar["blackout"], bool)
    text = json.dumps(field([0.0, 70.0], 10.0, 0.0, 2026.0).to_dict(), allow_nan=False)
    decoded = json.loads(text)
    assert decoded["grid_variation_deg"][0] is None and isinstance(decoded["grid_variation_deg"][1], float)


def test_result_is_frozen():
    result = field(0.0, 0.0, 0.0, 2026.0)
    with pytest.raises(Exception):
        result.north_nT = np.array(1.0)
