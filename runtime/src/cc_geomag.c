/* Spherical-harmonic main field (WMM2025, IGRF-14) in float32: compasscal.geomag.synthesis, each model at its
 * full degree (WMM2025 12, IGRF-14 13).
 *
 * V = a sum_n (a/r)^(n+1) sum_m (g cos(m lon) + h sin(m lon)) P_n^m(cos theta), Schmidt semi-normalised, B = -grad V.
 * P_n^m = u^m Q_n^m (u = sin theta): Q starts from a constant and never divides by sin(theta), so the poles need
 * no special case; P/u = u^(m-1) Q for the east component and
 *   dP_n^m/dtheta = u^(m-1) (n t Q_n^m - sqrt(n^2 - m^2) Q_(n-1)^m)  (m >= 1),  -sqrt(n(n+1)/2) u Q_n^1  (m = 0).
 * The geocentric (north, east, down) vector is rotated to the geodetic frame at the end. */
#include <math.h>
#include "compasscal_rt.h"
#include "cc_fit.h" /* cc_sincos: no libm range reduction (its 416-byte frame) on the field's stack path */

#define CC_NMAX 13 /* IGRF-14 from 2000 (WMM2025: 12) */
#define CC_REFERENCE_RADIUS_KM 6371.2f
#define CC_WGS84_A_KM 6378.137f
#define CC_WGS84_E2 0.0066943799901413165f  /* f (2 - f), f = 1 / 298.257223563 */
#define CC_ALT_MIN_KM (-1.0f)
#define CC_ALT_MAX_KM 850.0f
#define CC_PI 3.14159265358979f

static int cc_term(int n, int m)
{
    return n * (n + 1) / 2 + m - 1;
}

float cc_decimal_year(int year, int month, int day)
{
    static const int before[12] = {0, 31, 59, 90, 120, 151, 181, 212, 243, 273, 304, 334};
    static const int length[12] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
    int leap = (year % 4 == 0 && year % 100 != 0) || year % 400 == 0;
    int doy;
    if (month < 1 || month > 12 || day < 1 || day > length[month - 1] + (leap && month == 2 ? 1 : 0)) {
        return NAN; /* no such date: the field model then refuses it (CC_GEOMAG_BAD_POSITION) */
    }
    doy = before[month - 1] + day + (leap && month > 2 ? 1 : 0);
    return (float)year + (float)(doy - 1) / (leap ? 366.0f : 365.0f);
}

int cc_geomag_field(const cc_geomag_model *model, float lat_deg, float lon_deg, float alt_km, float year,
                    int allow_extrapolation, cc_geomag_result *out)
{
    float q[CC_NMAX + 1][CC_NMAX + 1]; /* Q[m][n] */
    float rho_pow[CC_NMAX + 1];         /* (a/r)^(n+2) */
    float term_cos[CC_NMAX + 1], term_sin[CC_NMAX + 1]; /* u^(m-1) cos(m lon), u^(m-1) sin(m lon) */
    float lat, sin_lat, cos_lat, nu, p_km, z_km, r_km, t, u, rho, cl, sl, dt;
    float north = 0.0f, east = 0.0f, down = 0.0f, sin_psi, cos_psi, x, y, z, h2;
    int status = CC_GEOMAG_OK, seg, nmax, n, m, k;
    const float *g, *h, *gs, *hs;

    if (model == 0 || out == 0) {
        return CC_GEOMAG_NO_MODEL;
    }
    if (!(lat_deg >= -90.0f && lat_deg <= 90.0f) || !(alt_km >= CC_ALT_MIN_KM && alt_km <= CC_ALT_MAX_KM)
        || !(lon_deg == lon_deg) || !(lon_deg - lon_deg == 0.0f) || !(year - year == 0.0f)) {
        return CC_GEOMAG_BAD_POSITION;
    }
    if (year < model->valid_from_yr || year > model->valid_to_yr) {
        if (!allow_extrapolation) {
            return CC_GEOMAG_BAD_DATE;
        }
        status = CC_GEOMAG_EXTRAPOLATED;
    }
    seg = 0;
    for (k = 1; k < model->segments; ++k) { /* the last segment starting at or before the date */
        if (year >= model->epochs_yr[k]) {
            seg = k;
        }
    }
    nmax = model->nmax < CC_NMAX ? model->nmax : CC_NMAX;
    k = nmax * (nmax + 3) / 2;
    g = model->g + seg * k;
    h = model->h + seg * k;
    gs = model->g_sv + seg * k;
    hs = model->h_sv + seg * k;
    dt = year - model->epochs_yr[seg];

    /* geodetic -> geocentric radius and colatitude (t = cos theta, u = sin theta) */
    lat = lat_deg * (CC_PI / 180.0f);
    cc_sincos(lat, &sin_lat, &cos_lat);
    nu = CC_WGS84_A_KM / sqrtf(1.0f - CC_WGS84_E2 * sin_lat * sin_lat);
    p_km = (nu + alt_km) * cos_lat;
    z_km = (nu * (1.0f - CC_WGS84_E2) + alt_km) * sin_lat;
    r_km = sqrtf(p_km * p_km + z_km * z_km);
    t = z_km / r_km;
    u = p_km / r_km;
    rho = CC_REFERENCE_RADIUS_KM / r_km;
    cc_sincos(lon_deg * (CC_PI / 180.0f), &sl, &cl);

    /* Q by the forward-column recursion, all orders */
    for (m = 0; m <= nmax; ++m) {
        float sectoral = 1.0f;
        for (k = 2; k <= m; ++k) {
            sectoral *= sqrtf((2.0f * (float)k - 1.0f) / (2.0f * (float)k));
        }
        q[m][m] = sectoral;
        for (n = m + 1; n <= nmax; ++n) {
            float nn = (float)n, mm = (float)m, root = sqrtf(nn * nn - mm * mm);
            float a = (2.0f * nn - 1.0f) / root;
            float b = sqrtf((nn - 1.0f) * (nn - 1.0f) - mm * mm) / root;
            q[m][n] = a * t * q[m][n - 1] - (n >= m + 2 ? b * q[m][n - 2] : 0.0f);
        }
    }
    rho_pow[0] = rho * rho;
    for (n = 1; n <= nmax; ++n) {
        rho_pow[n] = rho_pow[n - 1] * rho;
    }
    term_cos[0] = 0.0f;
    term_sin[0] = 0.0f;
    if (nmax >= 1) {
        term_cos[1] = cl;
        term_sin[1] = sl;
    }
    for (m = 2; m <= nmax; ++m) { /* multiply by u e^(i lon) */
        term_cos[m] = term_cos[m - 1] * u * cl - term_sin[m - 1] * u * sl;
        term_sin[m] = term_cos[m - 1] * u * sl + term_sin[m - 1] * u * cl;
    }

    for (n = 1; n <= nmax; ++n) {
        float nn = (float)n, sum_down = 0.0f, sum_north = 0.0f, sum_east = 0.0f;
        for (m = 0; m <= n; ++m) {
            int i = cc_term(n, m);
            float gnm = g[i] + dt * gs[i], hnm = h[i] + dt * hs[i];
            if (m == 0) {
                sum_down += gnm * q[0][n];
                /* dP_n^0/dtheta = -sqrt(n(n+1)/2) u Q_n^1 */
                sum_north += gnm * (-sqrtf(nn * (nn + 1.0f) * 0.5f) * u * q[1][n]);
            } else {
                float mm = (float)m;
                float c = gnm * term_cos[m] + hnm * term_sin[m];    /* (g cos + h sin) u^(m-1) */
                float dq = nn * t * q[m][n] - (n > m ? sqrtf(nn * nn - mm * mm) * q[m][n - 1] : 0.0f);
                sum_down += c * u * q[m][n];
                sum_north += c * dq;
                sum_east += mm * (gnm * term_sin[m] - hnm * term_cos[m]) * q[m][n];
            }
        }
        down -= (nn + 1.0f) * rho_pow[n] * sum_down;
        north += rho_pow[n] * sum_north;
        east += rho_pow[n] * sum_east;
    }
    /* geocentric -> geodetic: rotate by psi = geocentric latitude - geodetic latitude */
    sin_psi = t * cos_lat - u * sin_lat;
    cos_psi = u * cos_lat + t * sin_lat;
    x = north * cos_psi - down * sin_psi;
    y = east;
    z = north * sin_psi + down * cos_psi;
    h2 = x * x + y * y;
    out->north_nT = x;
    out->east_nT = y;
    out->down_nT = z;
    out->horizontal_nT = sqrtf(h2);
    out->total_nT = sqrtf(h2 + z * z);
    out->declination_deg = atan2f(y, x) * (180.0f / CC_PI);
    out->inclination_deg = atan2f(z, out->horizontal_nT) * (180.0f / CC_PI);
    {
        float kh = model->declination_unc_coef_nT / out->horizontal_nT;
        out->declination_uncertainty_deg = sqrtf(model->declination_unc_const_deg * model->declination_unc_const_deg
                                                 + kh * kh);
    }
    out->inclination_uncertainty_deg = model->inclination_unc_deg;
    out->zone = (out->horizontal_nT < 6000.0f ? CC_GEOMAG_CAUTION : 0)
                | (out->horizontal_nT < 2000.0f ? CC_GEOMAG_BLACKOUT : 0);
    return status;
}
