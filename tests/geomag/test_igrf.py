"""IGRF-14: published igrf14syn values, the SHC file's own structure, and agreement with WMM2025."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from compasscal.core.errors import FieldModelError
from compasscal.geomag import FieldModelWarning, field
from compasscal.geomag.coefficients import load_model, parse_cof
from compasscal.geomag.synthesis import synthesize


def _igrf14syn_rows():
    """Reference values from the IAGA reference synthesis routine igrf14syn (geodetic input, itype=1) as ported
    line by line to Python by pyIGRF14 1.0.4 (test dependency; its own copy of IAGA's coefficient table, not the
    .shc file compasscal ships), at seeded random points: 60 inside the validity, 10 extrapolated to 2030-2035,
    30 above 850 km. When these replaced a copied table of the Fortran routine's printed output (JuliaSpace
    IGRF_Test, 100 rows), the port reproduced all 100 printed values to 0.010 nT. igrf14syn's spheroid
    (b^2 = 40408296 km^2) differs from WGS84 by 0.3 m, which with its arithmetic accounts for <= 0.02 nT; hence
    the 0.03 nT tolerance."""
    import contextlib
    import io

    from pyIGRF14.calculate import igrf12syn  # the port keeps the routine's old name; it synthesises IGRF-14

    rng = np.random.default_rng(14)
    date = np.concatenate([rng.uniform(1900.0, 2030.0, 60), rng.uniform(2030.01, 2035.0, 10),
                           rng.uniform(1900.0, 2035.0, 30)])
    alt = np.concatenate([rng.uniform(0.0, 850.0, 70), rng.uniform(850.5, 1600.0, 30)])
    lat = np.degrees(np.arcsin(rng.uniform(-1.0, 1.0, 100)))     # uniform over the sphere
    lon = rng.uniform(0.0, 360.0, 100)
    with contextlib.redirect_stdout(io.StringIO()):              # it prints a notice for every date after 2030
        values = np.array([igrf12syn(d, 1, h, la, lo) for d, h, la, lo in zip(date, alt, lat, lon)])
    return date, alt, lat, lon, values[:, :3], values[:, 3]


TOLERANCE_NT = 0.03


def test_igrf14syn_values_within_validity():
    date, alt, lat, lon, xyz, total = _igrf14syn_rows()
    inside = (alt <= 850.0) & (date <= 2030.0)
    assert np.count_nonzero(inside) >= 40
    result = field(lat[inside], lon[inside], alt[inside], date[inside], model="igrf14")
    ours = np.stack([result.north_nT, result.east_nT, result.down_nT], axis=1)
    assert np.max(np.abs(ours - xyz[inside])) <= TOLERANCE_NT
    assert np.max(np.abs(result.total_nT - total[inside])) <= TOLERANCE_NT


def test_igrf14syn_values_extrapolated_after_2030():
    date, alt, lat, lon, xyz, _ = _igrf14syn_rows()
    late = (alt <= 850.0) & (date > 2030.0)
    assert np.count_nonzero(late) >= 2
    with pytest.raises(FieldModelError, match="IGRF-14's validity 1900.0-2030.0"):
        field(lat[late], lon[late], alt[late], date[late], model="igrf14")
    with pytest.warns(FieldModelWarning):
        result = field(lat[late], lon[late], alt[late], date[late], model="igrf14", allow_extrapolation=True)
    ours = np.stack([result.north_nT, result.east_nT, result.down_nT], axis=1)
    assert np.max(np.abs(ours - xyz[late])) <= TOLERANCE_NT


def test_igrf14syn_values_above_850_km_through_the_synthesis():
    """The API refuses heights above 850 km (the WMM range); the spherical harmonic sum itself is checked there."""
    date, alt, lat, lon, xyz, _ = _igrf14syn_rows()
    high = alt > 850.0
    model = load_model("igrf14")
    segments = model.segment_index(date[high])
    for i, segment in enumerate(segments):
        one, _ = synthesize(model, int(segment), np.radians(lat[high][i:i + 1]), np.radians(lon[high][i:i + 1]),
                            alt[high][i:i + 1], date[high][i:i + 1] - model.epochs_yr[segment])
        assert np.max(np.abs(one[:, 0] - xyz[high][i])) <= TOLERANCE_NT


def test_shc_structure():
    model = load_model("igrf14")
    assert model.nmax == 13 and model.nmax_sv == 13
    assert model.valid_from_yr == 1900.0 and model.valid_to_yr == 2030.0
    np.testing.assert_array_equal(model.epochs_yr, np.arange(1900.0, 2026.0, 5.0))
    before_2000 = model.epochs_yr < 2000.0
    assert not np.any(model.g[before_2000, 11:]) and not np.any(model.h[before_2000, 11:])  # degree 10 models
    assert np.any(model.g[~before_2000, 13])
    # Published coefficients: g10 at 1900 and 2025, h11 at 2025, SV of g10 2025-2030 (IGRF-14 table).
    assert model.g[0, 1, 0] == -31543.0
    assert model.g[-1, 1, 0] == -29350.0 and model.h[-1, 1, 1] == 4545.5
    assert model.g_sv[-1, 1, 0] == pytest.approx(12.6)
    assert not np.any(model.g[:, 0, 0])                       # no monopole


def test_epoch_values_and_linear_interpolation():
    lat, lon = np.array([51.5, -33.9, 78.2, 0.0]), np.array([-0.1, 18.4, 15.6, -80.0])
    at = {t: field(lat, lon, 0.0, t, model="igrf14") for t in (1995.0, 1997.5, 2000.0, 2025.0, 2027.5, 2030.0)}
    # Between two epochs the coefficients, hence X, Y, Z, are linear in time.
    for start, middle, end in ((1995.0, 1997.5, 2000.0), (2025.0, 2027.5, 2030.0)):
        for name in ("north_nT", "east_nT", "down_nT"):
            mean = (getattr(at[start], name) + getattr(at[end], name)) / 2
            np.testing.assert_allclose(getattr(at[middle], name), mean, atol=1e-8)
    # Continuity across an epoch boundary: the two spans meet.
    just_before = field(lat, lon, 0.0, 2000.0 - 1e-9, model="igrf14")
    np.testing.assert_allclose(just_before.down_nT, at[2000.0].down_nT, atol=1e-4)
    # The rate inside a span is the coefficient difference over 5 years: (F(2030)-F(2025))/5 ~ X rate.
    np.testing.assert_allclose(at[2027.5].north_rate_nT_yr, (at[2030.0].north_nT - at[2025.0].north_nT) / 5, atol=1e-8)


def test_2025_epoch_equals_the_2025_column_as_a_static_model():
    """Self-consistency: IGRF-14 at 2025.0 is the synthesis of the file's 2025 column alone."""
    model = load_model("igrf14")
    text = "    2025.0            IGRF-2025\n" + "".join(
        f"{n:3d}{m:3d} {model.g[-1, n, m]:12.4f} {model.h[-1, n, m]:12.4f} 0 0\n"
        for n in range(1, 14) for m in range(n + 1)) + "9" * 48 + "\n"
    static = parse_cof(text, "IGRF-2025")
    lat, lon, alt = np.radians([10.0, -60.0, 89.0]), np.radians([20.0, 150.0, -100.0]), np.array([0.0, 300.0, 5.0])
    expected, _ = synthesize(static, 0, lat, lon, alt, np.zeros(3))
    result = field(np.degrees(lat), np.degrees(lon), alt, 2025.0, model="igrf14")
    np.testing.assert_allclose(np.stack([result.north_nT, result.east_nT, result.down_nT]), expected, atol=1e-9)


def test_igrf_and_wmm2025_agree_within_a_derived_bound():
    """At 2025.5 both models describe the same main field. By Cauchy-Schwarz and the Schmidt identities
    sum_m P^2 = 1 and sum_m (dP/dtheta)^2 + (m P/sin)^2 = n(n+1), the vector difference is bounded by
    sum_n (a/r)^(n+2) sqrt((n+1)^2 + n(n+1)) * ||delta coefficients of degree n||."""
    wmm, igrf = load_model("wmm2025"), load_model("igrf14")
    nmax = 13

    def coefficients_at(model, t):
        seg = int(model.segment_index(np.array([t]))[0])
        dt = t - model.epochs_yr[seg]
        g = np.zeros((nmax + 1, nmax + 1))
        h = np.zeros_like(g)
        n = model.nmax + 1
        g[:n, :n] = model.g[seg] + dt * model.g_sv[seg]
        h[:n, :n] = model.h[seg] + dt * model.h_sv[seg]
        return g, h

    (gw, hw), (gi, hi) = coefficients_at(wmm, 2025.5), coefficients_at(igrf, 2025.5)
    n = np.arange(nmax + 1)
    per_degree = np.sqrt(((gw - gi) ** 2 + (hw - hi) ** 2).sum(axis=1))
    rho_max = 6371.2 / (6356.752 - 1.0)                       # lowest point allowed: polar radius - 1 km
    bound_nT = float(np.sum(rho_max ** (n + 2) * np.sqrt((n + 1) ** 2 + n * (n + 1)) * per_degree))
    assert 10.0 < bound_nT < 300.0                            # the bound itself is a sane number
    lat, lon = np.meshgrid(np.arange(-90.0, 90.1, 5.0), np.arange(-180.0, 180.0, 15.0))
    a = field(lat, lon, 0.0, 2025.5, model="wmm2025")
    b = field(lat, lon, 0.0, 2025.5, model="igrf14")
    difference = np.sqrt((a.north_nT - b.north_nT) ** 2 + (a.east_nT - b.east_nT) ** 2 + (a.down_nT - b.down_nT) ** 2)
    assert np.max(difference) <= bound_nT


def test_igrf_dates_before_1900_need_extrapolation():
    with pytest.raises(FieldModelError, match="1900.0-2030.0"):
        field(0.0, 0.0, 0.0, 1899.5, model="igrf14")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = field(0.0, 0.0, 0.0, 1899.5, model="igrf14", allow_extrapolation=True)
    assert any(issubclass(w.category, FieldModelWarning) for w in caught)
    assert np.isfinite(result.total_nT)
