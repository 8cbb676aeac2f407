"""cc_geomag_field (float32, each model at its full degree: WMM2025 12, IGRF-14 13) against the official WMM2025
test values and compasscal.geomag.

Tolerance from float32 rounding (u = 2^-24). Each term of the sum is (n+1) rho^(n+2) (g + dt g_sv) P_n^m times a
trigonometric factor; P_n^m comes from a recursion of at most 2 n steps, each step adding <= 3 roundings, and the
term adds <= 10 more (time update, products, the sum it enters): at most L = 6 nmax + 10 roundings on the longest
path. A first-order bound on the error of every component is therefore
    tol_nT = L u sum_{n,m} (n + 1) (|g_nm| + |h_nm| + 5 |g_sv| + 5 |h_sv|) rho^(n+2)   (rho <= 1 at and above the
surface; 5 years of secular variation at most), about 0.8 nT for WMM2025 against fields of 20000-67000 nT.
Declination and inclination then differ by at most tol_nT / H rad (atan2 of perturbed components) plus 4 ulp of
the angle. Against the official table the printed rounding (0.005 deg for D and I) is added."""

from __future__ import annotations

import numpy as np
import pytest

from _support.shared_data import shared_data
from cc_harness import U32
from compasscal.core.errors import InputError
from compasscal.geomag import field
from compasscal.geomag.coefficients import load_model

#: the runtime's highest degree (runtime/src/cc_geomag.c CC_NMAX): IGRF-14's 13
RUNTIME_NMAX = 13
from compasscal.geomag.synthesis import synthesize


def _read(name):
    import csv
    with open(shared_data(f"wmm/{name}"), newline="") as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def float32_bound_nT(key: str) -> float:
    model = load_model(key)
    nmax = min(RUNTIME_NMAX, model.nmax)
    n = np.arange(nmax + 1)[:, None]
    total = 0.0
    for seg in range(len(model.epochs_yr)):  # the worst segment
        s = ((n + 1) * (np.abs(model.g[seg, :nmax + 1, :nmax + 1]) + np.abs(model.h[seg, :nmax + 1, :nmax + 1])
                        + 5 * np.abs(model.g_sv[seg, :nmax + 1, :nmax + 1])
                        + 5 * np.abs(model.h_sv[seg, :nmax + 1, :nmax + 1]))).sum()
        total = max(total, float(s))
    return (6 * nmax + 10) * U32 * total


def _run_field(runner, key, lat, lon, alt, year, allow=0):
    lines = [f"field {key} {a:.9g} {b:.9g} {c:.9g} {d:.9g} {allow}" for a, b, c, d in zip(lat, lon, alt, year)]
    return [line.split() for line in runner.run(lines)]


def test_official_wmm2025_test_values(runner):
    t = _read("WMM2025_test_values.csv")
    out = _run_field(runner, "wmm2025", t["lat_deg"], t["lon_deg"], t["height_km"], t["date_decyear"])
    assert all(row[0] == "0" for row in out)
    res = np.array([[float(x) for x in row[1:10]] for row in out])
    tol_nT = float32_bound_nT("wmm2025")
    assert tol_nT < 2.0  # the bound itself must be useful
    # inputs are read as float32: the position moves by <= u |lat| deg (~1 mm) and the date by u * 2030 yr
    # (~1 min): far below tol_nT
    for col, name in enumerate(["X_nT", "Y_nT", "Z_nT", "H_nT", "F_nT"]):
        assert np.all(np.abs(res[:, col] - t[name]) <= tol_nT + 1e-6 * np.abs(t[name])), name
    H = t["H_nT"]
    angle_tol = np.degrees(tol_nT / H) + 0.005 + 4 * U32 * 180
    for col, name in ((5, "D_deg"), (6, "I_deg")):
        diff = (res[:, col] - t[name] + 180) % 360 - 180
        assert np.all(np.abs(diff) <= angle_tol), name


@pytest.mark.parametrize("key", ["wmm2025", "igrf14"])
def test_matches_python_synthesis(runner, key, rng):
    n = 300
    lat = rng.uniform(-90, 90, n)
    lat[:4] = [90.0, -90.0, 89.999, 0.0]    # poles: no division by sin(theta) on either side
    lon = rng.uniform(-180, 180, n)
    alt = rng.uniform(-1, 850, n)
    year = rng.uniform(2015.0 if key == "igrf14" else 2025.0, 2030.0, n)
    lat, lon, alt, year = (np.asarray(v, dtype=np.float32).astype(float) for v in (lat, lon, alt, year))
    out = _run_field(runner, key, lat, lon, alt, year)
    assert all(row[0] == "0" for row in out)
    res = np.array([[float(x) for x in row[1:10]] for row in out])
    model = load_model(key)   # untruncated: the runtime goes to each model's full degree
    assert model.nmax <= RUNTIME_NMAX
    seg = model.segment_index(year)
    ref = np.empty((3, n))
    for s in np.unique(seg):
        sel = seg == s
        vec, _ = synthesize(model, int(s), np.radians(lat[sel]), np.radians(lon[sel]), alt[sel],
                            year[sel] - model.epochs_yr[s])
        ref[:, sel] = vec
    tol = float32_bound_nT(key)
    assert np.max(np.abs(res[:, :3] - ref.T)) <= tol
    H = np.hypot(ref[0], ref[1])
    D = np.degrees(np.arctan2(ref[1], ref[0]))
    ok = H > 100  # at a pole H can vanish only by accident; D is defined where H is not ~0
    diff = (res[ok, 5] - D[ok] + 180) % 360 - 180
    assert np.all(np.abs(diff) <= np.degrees(tol / H[ok]) + 4 * U32 * 180)
    if key == "wmm2025":  # and the public API agrees, uncertainty model included
        api = field(lat, lon, alt, year, model=key)
        unc_rel = np.abs(res[:, 7] - api.declination_uncertainty_deg) / api.declination_uncertainty_deg
        assert np.all(unc_rel[ok] <= tol / H[ok] + 1e-5)
        assert np.all(res[:, 8].astype(np.float32) == np.float32(api.inclination_uncertainty_deg[0]))


def test_validity_window_and_bad_positions(runner):
    out = runner.run(["field wmm2025 10 20 0 2031.0 0", "field wmm2025 10 20 0 2024.9 0",
                      "field wmm2025 10 20 0 2031.0 1", "field wmm2025 91 20 0 2026.0 0",
                      "field wmm2025 10 20 900 2026.0 0", "field wmm2025 10 20 -2 2026.0 0",
                      "field wmm2025 10 nan 0 2026.0 0", "field wmm2025 10 20 0 2030.0 0",
                      "field igrf14 10 20 0 2014.0 0", "field igrf14 10 20 0 2016.0 0"])
    assert [line.split()[0] for line in out] == ["-1", "-1", "1", "-2", "-2", "-2", "-2", "0", "-1", "0"]


def test_decimal_year_matches_python(runner):
    from compasscal.geomag.dates import decimal_year
    dates = ["2024-03-01", "2025-01-01", "2025-12-31", "2100-03-01", "2000-02-29"]
    out = runner.run([f"year {d.replace('-', ' ')}" for d in dates])
    for line, d in zip(out, dates):
        assert abs(float(line) - decimal_year(d)) <= 2030 * U32
    # dates that do not exist are NaN (Python refuses them too), which the field model refuses
    bad = ["2026 2 30", "2026 2 29", "2026 1 0", "2026 4 31", "2026 6 400", "2026 13 1", "2026 0 10"]
    for line, d in zip(runner.run([f"year {d}" for d in bad]), bad):
        assert line.lower() == "nan", d
        with pytest.raises(InputError):
            decimal_year("%04d-%02d-%02d" % tuple(int(x) for x in d.split()))
    assert runner.run(["field wmm2025 10 20 0 nan 0"]) == ["-2"]
