/* On-device calibration in fixed memory: sphere start, ellipsoid refinement, judgement (the sample buffer,
 * cc_cal_add, is cc_buffer.c).
 *
 * Buffer: a reading is kept when it is at least 2 R sin(theta/2) from every kept reading (ArduPilot
 * CompassCalibrator::accept_sample; theta from the 2N-4 faces of a sphere tiled by N points, 6.3 deg for N = 300),
 * so that dwelling in one orientation does not fill the buffer with copies of it.
 * Fit (as compasscal.estimators.full, in float32): conditioning x = (m - c) / s (mean, RMS distance), a
 * closed-form sphere (linear least squares on |x|^2 = 2 x.p + k), then Levenberg-Marquardt on the normalised
 * residual r = (|W (x - p)| - 1) / |W^T u| with its exact Jacobian, W symmetric (9 parameters).
 * Judgement (as compasscal's pipeline for the 'full' model): coverage of the 100 equal-area cells >= 25 %, cond(W)
 * <= 10 and W positive definite, field strength within Earth's range, RMS residual, predicted heading error from
 * the parameter covariance, and with an accelerometer the scatter of the measured dip (a misaligned or
 * mis-signed accelerometer gives a dip that changes with attitude). */
#include <math.h>
#include <string.h>
#include "compasscal_rt.h"
#include "cc_noise.h"
#include "cc_buffer.h"

#define CC_NP 9
#define CC_MIN_COVERAGE 0.25f
#define CC_MAX_CONDITION 10.0f
#define CC_EARTH_MIN_UT 15.0f
#define CC_EARTH_MAX_UT 100.0f
#define CC_MAX_ITER 50
#define CC_PI_F 3.14159265358979f
/* theta of accept_sample for the buffer size: faces F = 2N - 4, a = 4 pi / (3F) + pi / 3 */
#define CC_FACES (2.0f * (float)CC_CAL_SAMPLES - 4.0f)

static const unsigned char cc_sym[6][2] = {{0, 0}, {1, 1}, {2, 2}, {0, 1}, {0, 2}, {1, 2}};

int cc_isfinite3(const float v[3])
{
    int i;
    for (i = 0; i < 3; ++i) {
        if (!(v[i] - v[i] == 0.0f)) {
            return 0;
        }
    }
    return 1;
}

void cc_cal_default_config(cc_cal_config *config, float field_strength, float uT_per_unit)
{
    config->field_strength = field_strength;
    config->uT_per_unit = uT_per_unit;
    config->max_residual_pct = 5.0f;
    config->max_heading_error_deg = 2.5f;  /* compasscal.core.limits.MAX_HEADING_ERROR_DEG: the whole prediction */
    config->max_dip_scatter_deg = 5.0f;
    config->dip_deg = 60.0f;               /* compasscal's DEFAULT_DIP_DEG */
    config->fit_after_samples = 3U * (uint32_t)CC_CAL_SAMPLES;
    config->gravity = 9.80665f;
}

static float cc_min_distance(const cc_calibrator *cal)
{
    float a = 4.0f * CC_PI_F / (3.0f * CC_FACES) + CC_PI_F / 3.0f;
    float theta = 0.5f * acosf(cosf(a) / (1.0f - cosf(a)));
    return cal->config.field_strength * 2.0f * sinf(theta * 0.5f);
}

void cc_cal_init(cc_calibrator *cal, const cc_cal_config *config)
{
    memset(cal, 0, sizeof(*cal));
    cal->config = *config;
    cal->state = CC_CAL_COLLECTING;
    cal->refusal = CC_REFUSE_NONE;
    cal->dip_std_deg = -1.0f;
    cal->noise_floor = -1.0f;
    cal->residual_to_noise_ratio = -1.0f;
    cal->structure_heading_deg = -1.0f;
    cal->beyond_noise_heading_deg = -1.0f;
    cal->spacing2 = cc_min_distance(cal) * cc_min_distance(cal);
    if (!(config->field_strength > 0.0f) || config->field_strength - config->field_strength != 0.0f) {
        cal->state = CC_CAL_REFUSED; /* the sample spacing and the scale of W both need it */
        cal->refusal = CC_REFUSE_BAD_CONFIG;
    }
}

int cc_cal_finish(cc_calibrator *cal)
{
    if (cal->state == CC_CAL_COLLECTING) {
        cc_fit(cal);
    }
    return cal->state;
}

/* ------------------------------------------------------------------------------------ linear algebra */
/* Solve A x = b for symmetric positive definite A (n x n, row stride CC_NP) by Cholesky; 0 if not PD. */
static int cc_cholesky_solve(float A[CC_NP][CC_NP], int n, const float *b, float *x)
{
    float L[CC_NP][CC_NP];
    int i, j, k;
    for (i = 0; i < n; ++i) {
        for (j = 0; j <= i; ++j) {
            float s = A[i][j];
            for (k = 0; k < j; ++k) {
                s -= L[i][k] * L[j][k];
            }
            if (i == j) {
                if (!(s > 0.0f)) {
                    return 0;
                }
                L[i][i] = sqrtf(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
    }
    for (i = 0; i < n; ++i) {
        float s = b[i];
        for (k = 0; k < i; ++k) {
            s -= L[i][k] * x[k];
        }
        x[i] = s / L[i][i];
    }
    for (i = n - 1; i >= 0; --i) {
        float s = x[i];
        for (k = i + 1; k < n; ++k) {
            s -= L[k][i] * x[k];
        }
        x[i] = s / L[i][i];
    }
    return 1;
}

/* eigenvalues of a symmetric 3x3 (closed form, trigonometric), ascending */
static void cc_sym3_eigenvalues(float W[3][3], float ev[3])
{
    float p1 = W[0][1] * W[0][1] + W[0][2] * W[0][2] + W[1][2] * W[1][2];
    float q = (W[0][0] + W[1][1] + W[2][2]) / 3.0f;
    float p2 = (W[0][0] - q) * (W[0][0] - q) + (W[1][1] - q) * (W[1][1] - q) + (W[2][2] - q) * (W[2][2] - q)
               + 2.0f * p1;
    float p = sqrtf(p2 / 6.0f), B[3][3], r, phi, detB;
    int i, j;
    if (!(p > 0.0f)) {
        ev[0] = ev[1] = ev[2] = q;
        return;
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            B[i][j] = (W[i][j] - (i == j ? q : 0.0f)) / p;
        }
    }
    detB = B[0][0] * (B[1][1] * B[2][2] - B[1][2] * B[2][1]) - B[0][1] * (B[1][0] * B[2][2] - B[1][2] * B[2][0])
           + B[0][2] * (B[1][0] * B[2][1] - B[1][1] * B[2][0]);
    r = detB * 0.5f;
    phi = r <= -1.0f ? CC_PI_F / 3.0f : (r >= 1.0f ? 0.0f : acosf(r) / 3.0f);
    ev[2] = q + 2.0f * p * cosf(phi);
    ev[0] = q + 2.0f * p * cosf(phi + 2.0f * CC_PI_F / 3.0f);
    ev[1] = 3.0f * q - ev[0] - ev[2];
}

static void cc_sym_from_vec(const float *w, float W[3][3])
{
    W[0][0] = w[0]; W[1][1] = w[1]; W[2][2] = w[2];
    W[0][1] = W[1][0] = w[3];
    W[0][2] = W[2][0] = w[4];
    W[1][2] = W[2][1] = w[5];
}

/* -------------------------------------------------------------------------------------------- pieces */
/* conditioned sample i: x = (m - c) / s */
static void cc_x(const cc_calibrator *cal, int i, const float c[3], float s, float x[3])
{
    int k;
    for (k = 0; k < 3; ++k) {
        x[k] = (cal->mag[i][k] - c[k]) / s;
    }
}

/* normalised residual and its Jacobian row (compasscal.estimators.full._resjac) */
static float cc_resjac(const float *p, const float x[3], float *J)
{
    float W[3][3], y[3], b[3], u[3], a[3], ah[3], q[3], pv[3], pw[3], e[3], rah[3], nb, na, qu, r;
    int k, col;
    cc_sym_from_vec(p + 3, W);
    for (k = 0; k < 3; ++k) {
        y[k] = x[k] - p[k];
    }
    for (k = 0; k < 3; ++k) {
        b[k] = W[k][0] * y[0] + W[k][1] * y[1] + W[k][2] * y[2];
    }
    nb = sqrtf(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
    for (k = 0; k < 3; ++k) {
        u[k] = b[k] / nb;
    }
    for (k = 0; k < 3; ++k) {
        a[k] = W[k][0] * u[0] + W[k][1] * u[1] + W[k][2] * u[2];
    }
    na = sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    for (k = 0; k < 3; ++k) {
        ah[k] = a[k] / na;
    }
    for (k = 0; k < 3; ++k) {
        q[k] = W[k][0] * ah[0] + W[k][1] * ah[1] + W[k][2] * ah[2];
    }
    qu = q[0] * u[0] + q[1] * u[1] + q[2] * u[2];
    for (k = 0; k < 3; ++k) {
        pv[k] = (q[k] - qu * u[k]) / nb;
    }
    r = (nb - 1.0f) / na;
    if (J == 0) {
        return r;
    }
    for (k = 0; k < 3; ++k) {
        pw[k] = W[k][0] * pv[0] + W[k][1] * pv[1] + W[k][2] * pv[2];
        J[k] = (r * pw[k] - a[k]) / na;
        e[k] = u[k] - r * pv[k];
        rah[k] = r * ah[k];
    }
    for (col = 0; col < 6; ++col) {
        int i = cc_sym[col][0], l = cc_sym[col][1];
        if (i == l) {
            J[3 + col] = (e[i] * y[i] - rah[i] * u[i]) / na;
        } else {
            J[3 + col] = (e[i] * y[l] + e[l] * y[i] - rah[i] * u[l] - rah[l] * u[i]) / na;
        }
    }
    return r;
}

/* J^T J, J^T r and the cost at p over the buffer */
static float cc_normal(const cc_calibrator *cal, const float c[3], float s, const float *p, float H[CC_NP][CC_NP],
                       float *g)
{
    float cost = 0.0f, x[3], J[CC_NP], r;
    int i, j, k;
    if (H != 0) {
        memset(H, 0, sizeof(float) * CC_NP * CC_NP);
        memset(g, 0, sizeof(float) * CC_NP);
    }
    for (i = 0; i < cal->count; ++i) {
        cc_x(cal, i, c, s, x);
        float w = (float)cal->weight[i];
        r = cc_resjac(p, x, H != 0 ? J : 0);
        cost += w * r * r;
        if (H != 0) {
            for (j = 0; j < CC_NP; ++j) {
                g[j] += w * J[j] * r;
                for (k = 0; k <= j; ++k) {
                    H[j][k] += w * J[j] * J[k];
                }
            }
        }
    }
    if (H != 0) {
        for (j = 0; j < CC_NP; ++j) {
            for (k = j + 1; k < CC_NP; ++k) {
                H[j][k] = H[k][j];
            }
        }
    }
    return cost;
}

/* closed-form sphere: minimise sum (|x|^2 - 2 x.p - k)^2 over (p, k); returns the radius (0 if singular) */
static float cc_sphere(const cc_calibrator *cal, const float c[3], float s, float p[3])
{
    float A[CC_NP][CC_NP], b[4] = {0.0f, 0.0f, 0.0f, 0.0f}, sol[4], x[3], row[4], r2;
    int i, j, k;
    memset(A, 0, sizeof(A));
    for (i = 0; i < cal->count; ++i) {
        cc_x(cal, i, c, s, x);
        row[0] = 2.0f * x[0];
        row[1] = 2.0f * x[1];
        row[2] = 2.0f * x[2];
        row[3] = 1.0f;
        r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        for (j = 0; j < 4; ++j) {
            b[j] += (float)cal->weight[i] * row[j] * r2;
            for (k = 0; k < 4; ++k) {
                A[j][k] += (float)cal->weight[i] * row[j] * row[k];
            }
        }
    }
    if (!cc_cholesky_solve(A, 4, b, sol)) {
        return 0.0f;
    }
    p[0] = sol[0];
    p[1] = sol[1];
    p[2] = sol[2];
    r2 = sol[3] + sol[0] * sol[0] + sol[1] * sol[1] + sol[2] * sol[2];
    return r2 > 0.0f ? sqrtf(r2) : 0.0f;
}

/* the coverage cell (of the 100 Fibonacci cells, compasscal.quality) of direction v; -1 when v is zero */
int cc_cell_of(const float v[3])
{
    /* azimuth step per cell pi (1 + sqrt 5) = 2 pi + step; the first cell (t = 1/2) sits at pi + step / 2 */
    const float step = CC_PI_F * (2.2360679775f - 1.0f);
    const float cos_step = cosf(step), sin_step = sinf(step);
    float best = -2.0f, cr = -cosf(0.5f * step), sr = -sinf(0.5f * step);
    int cell, best_cell = -1;
    if (!(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] > 0.0f)) {
        return -1; /* no direction; otherwise the argmax of the dot product needs no normalising */
    }
    /* centres of the Fibonacci lattice: z = 1 - 2 t / n, azimuth pi (1 + sqrt 5) t (t = cell + 1/2), the azimuth
     * advanced by one rotation per cell (no trigonometric call per cell: libm's are costly on a microcontroller,
     * and 100 rotations keep the centres within ~1e-5 of compasscal's) */
    for (cell = 0; cell < CC_COVERAGE_CELLS; ++cell) {
        float z = 1.0f - 2.0f * ((float)cell + 0.5f) / (float)CC_COVERAGE_CELLS;
        float rr = sqrtf(1.0f - z * z), next;
        float dot = rr * cr * v[0] + rr * sr * v[1] + z * v[2];
        if (dot > best) {
            best = dot;
            best_cell = cell;
        }
        next = cr * cos_step - sr * sin_step;
        sr = sr * cos_step + cr * sin_step;
        cr = next;
    }
    return best_cell;
}

/* share of the 100 cells hit by the directions W (x - p) */
static float cc_coverage(const cc_calibrator *cal, const float c[3], float s, const float *p)
{
    unsigned char hit[CC_COVERAGE_CELLS];
    float W[3][3], x[3], y[3], v[3];
    int i, cell, k, hits = 0;
    memset(hit, 0, sizeof(hit));
    cc_sym_from_vec(p + 3, W);
    for (i = 0; i < cal->count; ++i) {
        cc_x(cal, i, c, s, x);
        for (k = 0; k < 3; ++k) {
            y[k] = x[k] - p[k];
        }
        for (k = 0; k < 3; ++k) {
            v[k] = W[k][0] * y[0] + W[k][1] * y[1] + W[k][2] * y[2];
        }
        cell = cc_cell_of(v);
        if (cell >= 0 && !hit[cell]) {
            hit[cell] = 1;
            hits++;
        }
    }
    return (float)hits / (float)CC_COVERAGE_CELLS;
}

/* Worst 1-sigma heading error over 72 yaws from the parameter covariance C (normalised parameters), level
 * (tilt 0) or at `tilt_deg` in 8 tilt directions: compasscal.quality.heading_error_gradient with W symmetric.
 * With M = Ry(pitch) Rx(roll) the level frame sees h = Rz(yaw)^T b_ned, the body b = M^T h, and
 * d psi / d b = (h_y, -h_x, 0) M / H^2; the calibrated field moves by dW W^-1 b - W dp. */
static float cc_heading_error(const float *p, float C[CC_NP][CC_NP], float dip_deg, float tilt_deg)
{
    float W[3][3], Winv[3][3], det, worst = 0.0f, dip = dip_deg * (CC_PI_F / 180.0f);
    float tilt = tilt_deg * (CC_PI_F / 180.0f);
    int yaw, dir, i, j, k, ndir = tilt_deg > 0.0f ? 8 : 1;
    cc_sym_from_vec(p + 3, W);
    det = W[0][0] * (W[1][1] * W[2][2] - W[1][2] * W[2][1]) - W[0][1] * (W[1][0] * W[2][2] - W[1][2] * W[2][0])
          + W[0][2] * (W[1][0] * W[2][1] - W[1][1] * W[2][0]);
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) { /* adjugate / det */
            int i1 = (j + 1) % 3, i2 = (j + 2) % 3, j1 = (i + 1) % 3, j2 = (i + 2) % 3;
            Winv[i][j] = (W[i1][j1] * W[i2][j2] - W[i1][j2] * W[i2][j1]) / det;
        }
    }
    for (dir = 0; dir < ndir; ++dir) {
        float a = (float)dir * (2.0f * CC_PI_F / 8.0f);
        float th = tilt * cosf(a), ph = tilt * sinf(a);
        float ct = cosf(th), st = sinf(th), cp = cosf(ph), sp = sinf(ph);
        float M[3][3];
        M[0][0] = ct; M[0][1] = st * sp; M[0][2] = st * cp;
        M[1][0] = 0.0f; M[1][1] = cp; M[1][2] = -sp;
        M[2][0] = -st; M[2][1] = ct * sp; M[2][2] = ct * cp;
        for (yaw = 0; yaw < 72; ++yaw) {
            float psi = (float)yaw * (2.0f * CC_PI_F / 72.0f), h[3], b[3], y[3], dh[3], dpsi[3], grad[CC_NP];
            float var = 0.0f, h2;
            h[0] = cosf(dip) * cosf(psi);
            h[1] = -cosf(dip) * sinf(psi);
            h[2] = sinf(dip);
            h2 = h[0] * h[0] + h[1] * h[1];
            dh[0] = h[1] / h2;
            dh[1] = -h[0] / h2;
            dh[2] = 0.0f;
            for (k = 0; k < 3; ++k) {
                b[k] = M[0][k] * h[0] + M[1][k] * h[1] + M[2][k] * h[2];
                dpsi[k] = dh[0] * M[0][k] + dh[1] * M[1][k] + dh[2] * M[2][k];
            }
            for (k = 0; k < 3; ++k) {
                y[k] = Winv[k][0] * b[0] + Winv[k][1] * b[1] + Winv[k][2] * b[2];
            }
            for (k = 0; k < 3; ++k) { /* d psi / d p = -dpsi . W */
                grad[k] = -(dpsi[0] * W[0][k] + dpsi[1] * W[1][k] + dpsi[2] * W[2][k]);
            }
            for (k = 0; k < 6; ++k) {
                int r = cc_sym[k][0], l = cc_sym[k][1];
                grad[3 + k] = dpsi[r] * y[l] + (r != l ? dpsi[l] * y[r] : 0.0f);
            }
            for (i = 0; i < CC_NP; ++i) {
                for (j = 0; j < CC_NP; ++j) {
                    var += grad[i] * C[i][j] * grad[j];
                }
            }
            if (var > worst) {
                worst = var;
            }
        }
    }
    return sqrtf(worst) * (180.0f / CC_PI_F);
}

/* kept sample i calibrated with the fit's result: W (m_i - o) */
static void cc_calibrated(const cc_calibrator *cal, int i, float b[3])
{
    cc_calibration result;
    int j, k;
    memset(&result, 0, sizeof(result));
    for (j = 0; j < 3; ++j) {
        result.offset[j] = cal->offset[j];
        for (k = 0; k < 3; ++k) {
            result.matrix[j][k] = cal->matrix[j][k];
        }
    }
    cc_apply(&result, cal->mag[i], 0.0f, b);
}

static int cc_refuse(cc_calibrator *cal, int reason)
{
    cal->refusal = reason;
    cal->state = CC_CAL_REFUSED;
    return 0;
}

/* the dip of every sample with a gravity direction: mean and std (deg). sin dip = b . down / |b| with down the
 * mean unit gravity direction (not normalised: its length shrinks when readings rotated about the field are
 * averaged, its component along the field does not) */
static void cc_dip_check(cc_calibrator *cal)
{
    float sum = 0.0f, sum2 = 0.0f, b[3], along, nb, dip;
    int i, k, n = 0;
    for (i = 0; i < cal->count; ++i) {
        if (cal->down[i][0] == 0 && cal->down[i][1] == 0 && cal->down[i][2] == 0) {
            continue;
        }
        cc_calibrated(cal, i, b);
        nb = sqrtf(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
        along = 0.0f;
        for (k = 0; k < 3; ++k) {
            along += b[k] * (float)cal->down[i][k];
        }
        along = nb > 0.0f ? along / (nb * 32767.0f) : 0.0f;
        dip = asinf(fminf(fmaxf(along, -1.0f), 1.0f)) * (180.0f / CC_PI_F);
        sum += dip;
        sum2 += dip * dip;
        n++;
    }
    if (n < 10) {
        cal->dip_std_deg = -1.0f;
        return;
    }
    cal->dip_mean_deg = sum / (float)n;
    cal->dip_std_deg = sqrtf(fmaxf(sum2 / (float)n - cal->dip_mean_deg * cal->dip_mean_deg, 0.0f));
}

/* ------------------------------------------------------------------------------------------- the fit */
int cc_fit(cc_calibrator *cal)
{
    float c[3] = {0.0f, 0.0f, 0.0f}, s = 0.0f, p[CC_NP], trial[CC_NP], H[CC_NP][CC_NP], A[CC_NP][CC_NP];
    float g[CC_NP], step[CC_NP], neg[CC_NP], cost, lam = 1e-4f, radius, ev[3], F = cal->config.field_strength;
    float sigma2, rms = 0.0f, det, level, tilt30, extra;
    int i, j, k, it, n = cal->count;

    cal->state = CC_CAL_FITTING;
    if (cal->seen < (uint32_t)CC_CAL_MIN_SAMPLES) {
        return cc_refuse(cal, CC_REFUSE_TOO_FEW_SAMPLES);
    }
    if (cal->accel_seen > 0U && cal->config.gravity > 0.0f
        && (float)cal->accel_at_gravity < CC_CAL_MIN_AT_GRAVITY * (float)cal->accel_seen) {
        return cc_refuse(cal, CC_REFUSE_ACCEL_UNITS); /* an accelerometer in g read as m/s^2, say */
    }
    if (n < CC_CAL_MIN_DISTINCT) {
        /* many readings but few distinct directions: the sensor was not turned through enough orientations */
        return cc_refuse(cal, CC_REFUSE_POOR_COVERAGE);
    }
    for (i = 0; i < n; ++i) {
        for (k = 0; k < 3; ++k) {
            c[k] += cal->mag[i][k];
        }
    }
    for (k = 0; k < 3; ++k) {
        c[k] /= (float)n;
    }
    for (i = 0; i < n; ++i) {
        for (k = 0; k < 3; ++k) {
            s += (cal->mag[i][k] - c[k]) * (cal->mag[i][k] - c[k]);
        }
    }
    s = sqrtf(s / (float)n);
    if (!(s > 0.0f)) {
        return cc_refuse(cal, CC_REFUSE_NOT_CONVERGED);
    }
    /* sphere start, and the coverage it sees: a yaw-only turn is refused here as in compasscal */
    radius = cc_sphere(cal, c, s, p);
    if (!(radius > 0.0f)) {
        return cc_refuse(cal, CC_REFUSE_NOT_CONVERGED);
    }
    p[3] = p[4] = p[5] = 1.0f / radius;
    p[6] = p[7] = p[8] = 0.0f;
    cal->coverage_pct = 100.0f * cc_coverage(cal, c, s, p);
    if (cal->coverage_pct < 100.0f * CC_MIN_COVERAGE) {
        return cc_refuse(cal, CC_REFUSE_POOR_COVERAGE);
    }
    /* Levenberg-Marquardt (Marquardt's diagonal scaling), float32: stop when the step no longer lowers the cost */
    cost = cc_normal(cal, c, s, p, H, g);
    for (it = 0; it < CC_MAX_ITER; ++it) {
        float new_cost, step2 = 0.0f, p2 = 0.0f;
        for (j = 0; j < CC_NP; ++j) {
            for (k = 0; k < CC_NP; ++k) {
                A[j][k] = H[j][k] + (j == k ? lam * H[j][j] : 0.0f);
            }
            neg[j] = -g[j];
        }
        if (!cc_cholesky_solve(A, CC_NP, neg, step)) {
            lam *= 10.0f;
            if (lam > 1e6f) {
                break;
            }
            continue;
        }
        for (j = 0; j < CC_NP; ++j) {
            trial[j] = p[j] + step[j];
            step2 += step[j] * step[j];
            p2 += p[j] * p[j];
        }
        new_cost = cc_normal(cal, c, s, trial, 0, 0);
        if (new_cost <= cost) {
            memcpy(p, trial, sizeof(p));
            cost = cc_normal(cal, c, s, p, H, g);
            lam = fmaxf(lam * 0.1f, 1e-7f);
            if (step2 <= 1e-12f * p2) { /* below float32 resolution of the parameters */
                it++;
                break;
            }
        } else {
            lam *= 10.0f;
            if (lam > 1e6f) {
                break;
            }
        }
    }
    cal->iterations = it;
    /* output: o = c + s p, W = F W_n / s */
    for (k = 0; k < 3; ++k) {
        cal->offset[k] = c[k] + s * p[k];
    }
    cc_sym_from_vec(p + 3, cal->matrix);
    for (j = 0; j < 3; ++j) {
        for (k = 0; k < 3; ++k) {
            cal->matrix[j][k] *= F / s;
        }
    }
    for (k = 0; k < 3; ++k) {
        if (!cc_isfinite3(cal->matrix[k]) || !cc_isfinite3(cal->offset)) {
            return cc_refuse(cal, CC_REFUSE_NOT_CONVERGED);
        }
    }
    /* covariance sigma^2 (J^T J)^-1 at the solution, column by column */
    sigma2 = cost / (float)(n - CC_NP);
    /* H is J^T W J at p (recomputed with every accepted step); the covariance goes into A, column by column */
    for (j = 0; j < CC_NP; ++j) {
        float e[CC_NP];
        memset(e, 0, sizeof(e));
        e[j] = 1.0f;
        if (!cc_cholesky_solve(H, CC_NP, e, step)) {
            return cc_refuse(cal, CC_REFUSE_ILL_CONDITIONED);
        }
        for (k = 0; k < CC_NP; ++k) {
            A[k][j] = step[k] * sigma2;
        }
    }
    for (k = 0; k < 3; ++k) {
        cal->offset_std[k] = s * sqrtf(fmaxf(A[k][k], 0.0f));
    }
    cal->heading_error_deg = cc_heading_error(p, A, cal->config.dip_deg, 0.0f);
    cal->heading_error_tilt30_deg = cc_heading_error(p, A, cal->config.dip_deg, 30.0f);
    /* figures */
    for (i = 0; i < n; ++i) {
        float b[3], r;
        cc_calibrated(cal, i, b);
        r = sqrtf(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]) - F;
        rms += r * r;
    }
    cal->fitness_rms = sqrtf(rms / (float)n);
    /* what the fit leaves beyond the noise costs heading, and the prediction says so (compasscal's
     * complete_prediction and run_calibration) */
    level = cal->heading_error_from_parameters_deg = cal->heading_error_deg;
    tilt30 = cal->heading_error_tilt30_from_parameters_deg = cal->heading_error_tilt30_deg;
    cc_residual_checks(cal);
    extra = cal->structure_heading_deg > 0.0f ? cal->structure_heading_deg : 0.0f;
    if (cal->residual_to_noise_ratio > CC_RESIDUAL_IN_PREDICTION_RATIO) {
        extra = sqrtf(extra * extra + cal->beyond_noise_heading_deg * cal->beyond_noise_heading_deg);
    }
    /* in quadrature (degrees: no overflow, so no hypotf, which costs flash) */
    cal->heading_error_deg = sqrtf(level * level + extra * extra);
    cal->heading_error_tilt30_deg = sqrtf(tilt30 * tilt30 + extra * extra);
    cal->fitness_pct = 100.0f * cal->fitness_rms / F;
    cal->coverage_pct = 100.0f * cc_coverage(cal, c, s, p);
    cc_dip_check(cal);
    /* judgement, in compasscal's order: conditioning, coverage, field, residual, heading error, mounting */
    cc_sym3_eigenvalues(cal->matrix, ev);
    det = ev[0] * ev[1] * ev[2];
    if (!(ev[0] > 0.0f) || ev[2] > CC_MAX_CONDITION * ev[0]) {
        return cc_refuse(cal, CC_REFUSE_ILL_CONDITIONED);
    }
    if (cal->coverage_pct < 100.0f * CC_MIN_COVERAGE) {
        return cc_refuse(cal, CC_REFUSE_POOR_COVERAGE);
    }
    if (cal->config.uT_per_unit > 0.0f) {
        float fitted_uT = F / cbrtf(det) * cal->config.uT_per_unit;
        if (!(fitted_uT >= CC_EARTH_MIN_UT && fitted_uT <= CC_EARTH_MAX_UT)) {
            return cc_refuse(cal, CC_REFUSE_IMPLAUSIBLE_FIELD);
        }
    }
    if (!(cal->fitness_pct <= cal->config.max_residual_pct)) {
        return cc_refuse(cal, CC_REFUSE_HIGH_RESIDUAL);
    }
    if (!(level <= cal->config.max_heading_error_deg) || !(tilt30 <= cal->config.max_heading_error_deg)) {
        return cc_refuse(cal, CC_REFUSE_HEADING_ERROR);
    }
    if (!(cal->heading_error_deg <= cal->config.max_heading_error_deg)
        || !(cal->heading_error_tilt30_deg <= cal->config.max_heading_error_deg)) {
        return cc_refuse(cal, CC_REFUSE_FIELD_NOT_STEADY); /* the parameters alone would have passed */
    }
    if (cal->dip_std_deg > cal->config.max_dip_scatter_deg) {
        return cc_refuse(cal, CC_REFUSE_MOUNTING);
    }
    cal->state = CC_CAL_GOOD;
    return 1;
}

void cc_cal_result(const cc_calibrator *cal, cc_calibration *out)
{
    int j, k;
    memset(out, 0, sizeof(*out));
    for (j = 0; j < 3; ++j) {
        out->offset[j] = cal->offset[j];
        for (k = 0; k < 3; ++k) {
            out->matrix[j][k] = cal->matrix[j][k];
        }
    }
    out->interference_signal = CC_SIGNAL_NONE;
    out->field_strength = cal->config.field_strength;
    out->predicted_heading_error_level_deg = cal->state == CC_CAL_GOOD ? cal->heading_error_deg : -1.0f;
    out->predicted_heading_error_tilt30_deg = cal->state == CC_CAL_GOOD ? cal->heading_error_tilt30_deg : -1.0f;
}

const char *cc_cal_state_name(int state)
{
    static const char *const names[] = {"collecting", "fitting", "good", "refused"};
    return state >= 0 && state <= 3 ? names[state] : "unknown";
}

const char *cc_cal_refusal_name(int refusal)
{
    static const char *const names[] = {"none", "too_few_samples", "poor_coverage", "not_converged",
                                        "ill_conditioned", "implausible_field", "high_residual", "heading_error",
                                        "mounting", "bad_config", "accel_units", "field_not_steady"};
    return refusal >= 0 && refusal <= 11 ? names[refusal] : "unknown";
}
