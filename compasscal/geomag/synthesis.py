"""Spherical harmonic synthesis of the internal geomagnetic field, vectorised over points.

The potential is ``V = a * sum_n sum_m (a/r)^(n+1) (g_nm cos(m lon) + h_nm sin(m lon)) P_n^m(cos theta)`` with
Schmidt semi-normalised associated Legendre functions ``P_n^m`` (no Condon-Shortley phase), ``a = 6371.2 km``
and ``theta`` the geocentric colatitude. ``B = -grad V``.

How the sum is organised (and why):

* ``P_n^m = u^m Q_n^m`` with ``u = sin theta``. ``Q`` obeys the same three-term recursion in ``n`` as ``P`` but
  starts from a constant, so it never underflows near the poles at high order (degree 133), and the factors
  ``u^m`` / ``u^(m-1)`` are applied once per order ``m`` instead of per coefficient. ``P/u`` (needed for the east
  component) is then ``Q u^(m-1)``: finite at the pole, no division by ``sin theta`` anywhere.
* The radial factor ``(a/r)^(n+2)`` is folded into the recursion ("solid" Legendre functions ``Qh``), so the
  recursion is the only per-coefficient work; the sums over ``n`` for every order are one batched matrix
  product with precomputed coefficient rows.
* The theta-derivative uses ``dP_n^m/dtheta = u^(m-1) (n t Q_n^m - sqrt(n^2-m^2) Q_(n-1)^m)`` for ``m >= 1`` and
  ``dP_n^0/dtheta = -sqrt(n(n+1)/2) P_n^1`` for ``m = 0``, again free of ``1/sin theta``.
"""

from __future__ import annotations

import functools

import numpy as np

from .coefficients import SphericalHarmonicModel

REFERENCE_RADIUS_KM = 6371.2          # geomagnetic reference radius of WMM and IGRF
WGS84_A_KM = 6378.137                 # WGS84 semi-major axis
WGS84_F = 1.0 / 298.257223563         # WGS84 flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared

# Bytes allowed for the per-chunk Legendre table (nmax+1, nmax+1, chunk); keeps memory flat and the table in cache.
_TABLE_BYTES = 2 ** 25
_MAX_CHUNK = 4096


def geodetic_to_geocentric(lat_rad: np.ndarray, alt_km: np.ndarray, sin_lat: np.ndarray | None = None,
                           cos_lat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic latitude and height above the WGS84 ellipsoid -> geocentric radius (km) and the cosine and sine
    of the geocentric colatitude (``t = cos theta = sin(geocentric lat)``, ``u = sin theta``). ``sin_lat``,
    ``cos_lat``: the latitude's sine and cosine when the caller has them."""
    sin_lat = np.sin(lat_rad) if sin_lat is None else sin_lat
    cos_lat = np.cos(lat_rad) if cos_lat is None else cos_lat
    prime_vertical_km = WGS84_A_KM / np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    p_km = (prime_vertical_km + alt_km) * cos_lat                    # distance from the rotation axis
    z_km = (prime_vertical_km * (1.0 - WGS84_E2) + alt_km) * sin_lat
    r_km = np.sqrt(p_km * p_km + z_km * z_km)        # km-sized: no overflow, and np.hypot is 5x slower
    return r_km, z_km / r_km, p_km / r_km


@functools.lru_cache(maxsize=None)
def _recursion_constants(nmax: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Constants of the Schmidt recursion, indexed ``[m, n]``:

    ``Q_n^m = a_mn t Q_(n-1)^m - b_mn Q_(n-2)^m`` with ``a = (2n-1)/sqrt(n^2-m^2)``,
    ``b = sqrt(((n-1)^2-m^2)/(n^2-m^2))``; sectoral ``Q_m^m = prod_(k=2..m) sqrt((2k-1)/(2k))``;
    and ``s_mn = sqrt(n^2-m^2)`` for the derivative.
    """
    n = np.arange(nmax + 1)[None, :].astype(float)
    m = np.arange(nmax + 1)[:, None].astype(float)
    upper = n > m
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.where(upper, n * n - m * m, 1.0))
        a = np.where(upper, (2.0 * n - 1.0) / root, 0.0)
        b = np.where(upper, np.sqrt(np.clip((n - 1.0) ** 2 - m * m, 0.0, None)) / root, 0.0)
    s = np.sqrt(np.clip(n * n - m * m, 0.0, None))
    k = np.arange(2, nmax + 1)
    sectoral = np.concatenate([[1.0, 1.0], np.cumprod(np.sqrt((2.0 * k - 1.0) / (2.0 * k)))])[: nmax + 1]
    return a, b, sectoral, s


@functools.lru_cache(maxsize=None)
def _scaling(nmax: int) -> tuple[np.ndarray, np.ndarray]:
    """``(c, beta)`` indexed ``[m, n]`` of the scaled recursion: with ``R = Qh / c`` and ``c_mn = a_mn c_m(n-1)``
    (``c_mm = 1``; 1 for n < m, where the table is zero) the recursion loses its first constant,
    ``R_n = t rho R_(n-1) - beta_mn rho^2 R_(n-2)``, ``beta_mn = b_mn / (a_mn a_m(n-1))``: one pass over the
    table fewer. ``c`` grows like 2^n (~1e40 at degree 133), far inside float64."""
    a, b, _, _ = _recursion_constants(nmax)
    c = np.ones((nmax + 1, nmax + 1))
    for n in range(1, nmax + 1):
        c[:n, n] = a[:n, n] * c[:n, n - 1]
    beta = np.zeros((nmax + 1, nmax + 1))
    for n in range(2, nmax + 1):
        beta[: n - 1, n] = b[: n - 1, n] / (a[: n - 1, n] * a[: n - 1, n - 1])
    for array in (c, beta):
        array.flags.writeable = False
    return c, beta


def scaled_legendre(t: np.ndarray, rho: np.ndarray, nmax: int, out: np.ndarray | None = None,
                    work: np.ndarray | None = None) -> np.ndarray:
    """``solid_legendre`` divided by ``_scaling(nmax)[0]`` (what the synthesis uses: its coefficient rows carry
    the factor). ``out`` and ``work`` ((max(nmax-1, 1), P)) are reused when given."""
    _, _, sectoral, _ = _recursion_constants(nmax)
    _, beta = _scaling(nmax)
    size = t.shape[0]
    if out is None:
        out = np.zeros((nmax + 1, nmax + 1, size))
    rho_t = rho * t
    rho2 = rho * rho
    rho_power = rho2.copy()                      # (a/r)^(n+2) for the sectoral term of the current n
    out[0, 0] = rho_power
    if work is None:
        work = np.empty((max(nmax - 1, 1), size))
    for n in range(1, nmax + 1):
        rho_power *= rho
        current = out[:n, n]                     # orders 0..n-1 of degree n
        np.multiply(out[:n, n - 1], rho_t, out=current)
        if n >= 2:                               # R_(n-2)^m is zero for m = n-1: only n-1 orders take part
            second = work[: n - 1]
            np.multiply(out[: n - 1, n - 2], rho2, out=second)
            second *= beta[: n - 1, n, None]
            current[: n - 1] -= second
        np.multiply(rho_power, sectoral[n], out=out[n, n])
    return out


def solid_legendre(t: np.ndarray, rho: np.ndarray, nmax: int) -> np.ndarray:
    """``Qh[m, n, :] = (a/r)^(n+2) P_n^m(t) / u^m`` for ``0 <= m <= n <= nmax`` (zero for ``m > n``).

    ``t = cos theta``, ``rho = a/r``; both 1-D arrays of the same length. Recursion upward in ``n`` for all
    orders at once (the standard forward-column recursion, stable to high degree), scaled (``scaled_legendre``).
    """
    return scaled_legendre(t, rho, nmax) * _scaling(nmax)[0][:, :, None]


def _weight_rows(g: np.ndarray, h: np.ndarray, nmax: int) -> tuple[np.ndarray, np.ndarray]:
    """The 6 rows of one coefficient set ``g``, ``h`` (indexed ``[m, n]``, zero-padded to ``nmax``), 3 that weight
    ``u^(m-1) cos(m lon)`` (``g``, ``n g``, ``s_(n+1) g_(n+1)`` at index n) and the same 3 of ``h`` for the sine;
    and the m=0 theta-derivative row. Weights that are these times a constant of the order ((n+1) g = g + n g,
    m g, m h) are not rows of their own: ``_partial_sums`` combines the sums."""
    _, _, _, s = _recursion_constants(nmax)
    n = np.arange(nmax + 1)[None, :].astype(float)
    shift = np.zeros_like(g), np.zeros_like(h)               # s_(n+1) c_(n+1) placed at index n
    shift[0][:, :-1] = (s * g)[:, 1:]
    shift[1][:, :-1] = (s * h)[:, 1:]
    rows = np.stack([g, n * g, shift[0], h, n * h, shift[1]], axis=1)
    return rows, -np.sqrt(n[0] * (n[0] + 1.0) / 2.0) * g[0]   # dP_n^0/dtheta = -sqrt(n(n+1)/2) P_n^1


@functools.lru_cache(maxsize=256)
def _coefficient_rows(model: SphericalHarmonicModel, segment: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows that turn the Legendre table of one order into the order's partial sums (see ``_partial_sums``), of
    the main field and its secular variation together, so that one product per order serves both.

    Returns ``rows[m, j * 6 + k, n]`` (shape (nmax+1, 12, nmax+1): j = 0 the weights of ``u^(m-1) cos(m lon)``,
    1 of ``sin``; k = 0..2 the main field's, 3..5 the secular variation's, zero above its degree) and
    ``zonal_dtheta[k, n]`` (main, secular) for the m=0 theta derivative.
    """
    nmax = model.nmax
    sets = []
    for g, h, degree in ((model.g, model.h, model.nmax), (model.g_sv, model.h_sv, model.nmax_sv)):
        padded = [np.zeros((nmax + 1, nmax + 1)) for _ in range(2)]
        padded[0][: degree + 1, : degree + 1] = g[segment, : degree + 1, : degree + 1].T     # now [m, n]
        padded[1][: degree + 1, : degree + 1] = h[segment, : degree + 1, : degree + 1].T
        sets.append(_weight_rows(padded[0], padded[1], nmax))
    (main, main_zonal), (sv, sv_zonal) = sets
    rows = np.concatenate([main.reshape(nmax + 1, 2, 3, nmax + 1), sv.reshape(nmax + 1, 2, 3, nmax + 1)], axis=2)
    scale = _scaling(nmax)[0]                                 # the table is scaled_legendre: rows carry c
    rows = np.ascontiguousarray(rows.reshape(nmax + 1, 12, nmax + 1) * scale[:, None, :])
    zonal_dtheta = np.stack([main_zonal, sv_zonal]) * scale[1]
    rows.flags.writeable = False
    zonal_dtheta.flags.writeable = False
    return rows, zonal_dtheta


class _Workspace:
    """The per-chunk arrays of ``synthesize``, made once and reused chunk after chunk: a fresh array of this size
    per chunk is a fresh memory mapping, and its page faults cost as much as the arithmetic (issue 23)."""

    def __init__(self, nmax: int, size: int) -> None:
        self.table = np.zeros((nmax + 1, nmax + 1, size))      # scaled_legendre; m > n stays zero
        self.work = np.empty((max(nmax - 1, 1), size))
        self.terms = np.zeros((nmax + 1, 2, size))             # u^(m-1) (cos, sin)(m lon)
        self.terms_east = np.empty((nmax + 1, 2, size))        # u^(m-1) m (sin, -cos)(m lon)
        self.sums = np.empty((nmax + 1, 12, size))
        self.total = np.empty((6, size))
        self.east = np.empty((2, size))
        self.zonal = np.empty((2, size))
        m = np.arange(nmax + 1, dtype=float)
        self.order_sign = np.column_stack([m, -m])[:, :, None]


def _partial_sums(ws: _Workspace, model: SphericalHarmonicModel, segment: int, t: np.ndarray, u: np.ndarray,
                  rho: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """North, east, down components in the geocentric frame, each (2, P): row 0 the main field (nT), row 1 its
    secular variation in ``segment`` (nT/yr). ``ws.table`` holds ``scaled_legendre``, ``ws.terms[m, j]``
    ``u^(m-1) cos(m lon)`` (j=0) and ``u^(m-1) sin(m lon)`` (j=1).

    Per order m the sums over n of g Q, n g Q and s g' Q (and of h) give, over the orders, A = sum (g cos + h sin)
    u^(m-1) P-sums, B the same with n g, C with the shifted rows, E = sum m (g sin - h cos): the radial sum
    is A + B, the theta derivative t B - rho C (+ the zonal term), the east component E."""
    rows, zonal_dtheta = _coefficient_rows(model, segment)
    nmax = rows.shape[0] - 1
    size = ws.table.shape[-1]
    for m in range(nmax + 1):                                 # sums over n >= m, one order at a time
        np.matmul(rows[m, :, m:], ws.table[m, m: nmax + 1], out=ws.sums[m])
    sums = ws.sums.reshape(nmax + 1, 2, 6, size)
    # over the orders m >= 1: (A, B, C) of the main field then of the secular variation, (6, P)
    total = np.einsum("mjkp,mjp->kp", sums[1:], ws.terms[1: nmax + 1], out=ws.total).reshape(2, 3, size)
    np.multiply(ws.terms[:, ::-1], ws.order_sign, out=ws.terms_east)
    east = np.einsum("mjkp,mjp->kp", sums[1:, :, 0::3], ws.terms_east[1: nmax + 1], out=ws.east)
    np.matmul(zonal_dtheta, ws.table[1, : nmax + 1], out=ws.zonal)
    radial = total[:, 0] + total[:, 1]
    down = -(sums[0, 0, 0::3] + sums[0, 0, 1::3] + u * radial)   # with the m = 0 terms of sum (n+1) g P
    north = t * total[:, 1] - rho * total[:, 2] + u * ws.zonal
    return north, east, down


def _order_terms(u: np.ndarray, cos_lon: np.ndarray, sin_lon: np.ndarray, mmax: int,
                 out: np.ndarray | None = None) -> np.ndarray:
    """``[m, 0] = u^(m-1) cos(m lon)``, ``[m, 1] = u^(m-1) sin(m lon)`` for 1 <= m <= mmax (row 0 unused), by
    complex multiplication with ``u e^(i lon)``: no trigonometric call per order, exact at the poles."""
    out = np.zeros((mmax + 1, 2, u.shape[0])) if out is None else out
    if mmax == 0:
        return out
    out[1, 0], out[1, 1] = cos_lon, sin_lon
    step_cos, step_sin = u * cos_lon, u * sin_lon
    scratch = np.empty_like(u)
    for m in range(2, mmax + 1):
        prev_cos, prev_sin, cos_m, sin_m = out[m - 1, 0], out[m - 1, 1], out[m, 0], out[m, 1]
        np.multiply(prev_cos, step_cos, out=cos_m)
        cos_m -= np.multiply(prev_sin, step_sin, out=scratch)
        np.multiply(prev_cos, step_sin, out=sin_m)
        sin_m += np.multiply(prev_sin, step_cos, out=scratch)
    return out


def synthesize(model: SphericalHarmonicModel, segment: int, lat_rad: np.ndarray, lon_rad: np.ndarray,
               alt_km: np.ndarray, dt_yr: np.ndarray,
               out: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Field and its secular variation in the geodetic (north, east, down) frame for 1-D point arrays.

    ``alt_km`` is the height above the WGS84 ellipsoid; ``dt_yr`` the time since the segment's epoch.
    Returns ``(field_nT, rate_nT_yr)``, each of shape (3, P), written into ``out`` when given. Points are
    processed in chunks (one workspace, reused) so memory stays flat for any number of points.
    """
    size = lat_rad.shape[0]
    field, rate = (np.empty((3, size)), np.empty((3, size))) if out is None else out
    nmax = model.nmax
    chunk = int(max(64, min(_MAX_CHUNK, _TABLE_BYTES // (8 * (nmax + 1) ** 2))))
    ws = _Workspace(nmax, min(chunk, size))
    for start in range(0, size, chunk):
        stop = min(start + chunk, size)
        part = slice(start, stop)
        if stop - start != ws.table.shape[-1]:
            ws = _Workspace(nmax, stop - start)
        sin_gd, cos_gd = np.sin(lat_rad[part]), np.cos(lat_rad[part])
        r_km, t, u = geodetic_to_geocentric(lat_rad[part], alt_km[part], sin_gd, cos_gd)
        rho = REFERENCE_RADIUS_KM / r_km
        scaled_legendre(t, rho, nmax, out=ws.table, work=ws.work)
        _order_terms(u, np.cos(lon_rad[part]), np.sin(lon_rad[part]), nmax, out=ws.terms)
        north, east, down = _partial_sums(ws, model, segment, t, u, rho)
        # Rotate from the geocentric to the geodetic frame by psi = geocentric lat - geodetic lat.
        sin_psi = t * cos_gd - u * sin_gd
        cos_psi = u * cos_gd + t * sin_gd
        north_gd = north * cos_psi - down * sin_psi
        down_gd = north * sin_psi + down * cos_psi
        rate[0, part], rate[1, part], rate[2, part] = north_gd[1], east[1], down_gd[1]
        dt = dt_yr[part]
        field[0, part] = north_gd[0] + dt * north_gd[1]
        field[1, part] = east[0] + dt * east[1]
        field[2, part] = down_gd[0] + dt * down_gd[1]
    return field, rate
