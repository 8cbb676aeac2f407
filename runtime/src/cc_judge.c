/* The calibrator's judgement (used by cc_fit, cc_calib.c): the coverage of the 100 equal-area cells, the predicted
 * heading error from the parameter covariance, the residual and dip figures, and the verdict on them in
 * compasscal's order (coverage >= 25 %, cond(W) <= 10 and W positive definite, field strength within Earth's range,
 * RMS residual, predicted heading error, and with an accelerometer the scatter of the measured dip: a misaligned or
 * mis-signed accelerometer gives a dip that changes with attitude). */
#include <math.h>
#include <string.h>
#include "compasscal_rt.h"
#include "cc_fit.h"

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
float cc_coverage(const cc_calibrator *cal, const float c[3], float s, const float *p)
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
float cc_heading_error(const float *p, float C[CC_NP][CC_NP], float dip_deg, float tilt_deg)
{
    float W[3][3], Winv[3][3], det, worst = 0.0f, cd, sd;
    float tilt = tilt_deg * (CC_PI_F / 180.0f);
    int yaw, dir, i, j, k, ndir = tilt_deg > 0.0f ? 8 : 1;
    cc_sym_from_vec(p + 3, W);
    cc_sincos(dip_deg * (CC_PI_F / 180.0f), &sd, &cd);
    det = W[0][0] * (W[1][1] * W[2][2] - W[1][2] * W[2][1]) - W[0][1] * (W[1][0] * W[2][2] - W[1][2] * W[2][0])
          + W[0][2] * (W[1][0] * W[2][1] - W[1][1] * W[2][0]);
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) { /* adjugate / det */
            int i1 = (j + 1) % 3, i2 = (j + 2) % 3, j1 = (i + 1) % 3, j2 = (i + 2) % 3;
            Winv[i][j] = (W[i1][j1] * W[i2][j2] - W[i1][j2] * W[i2][j1]) / det;
        }
    }
    for (dir = 0; dir < ndir; ++dir) {
        float ca, sa, ct, st, cp, sp, M[3][3];
        cc_sincos((float)dir * (2.0f * CC_PI_F / 8.0f), &sa, &ca);
        cc_sincos(tilt * ca, &st, &ct);
        cc_sincos(tilt * sa, &sp, &cp);
        M[0][0] = ct; M[0][1] = st * sp; M[0][2] = st * cp;
        M[1][0] = 0.0f; M[1][1] = cp; M[1][2] = -sp;
        M[2][0] = -st; M[2][1] = ct * sp; M[2][2] = ct * cp;
        for (yaw = 0; yaw < 72; ++yaw) {
            float psi = (float)yaw * (2.0f * CC_PI_F / 72.0f), h[3], b[3], y[3], dh[3], dpsi[3], grad[CC_NP];
            float var = 0.0f, h2, spsi, cpsi;
            cc_sincos(psi, &spsi, &cpsi);
            h[0] = cd * cpsi;
            h[1] = -cd * spsi;
            h[2] = sd;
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

/* kept sample i calibrated with the fit's result: W (m_i - o), as cc_apply computes it (no interference term), without
 * copying the result into a cc_calibration: the dip check calls it 33 times a sample */
void cc_calibrated(const cc_calibrator *cal, int i, float b[3])
{
    float d[3];
    int k;
    for (k = 0; k < 3; ++k) {
        d[k] = cal->mag[i][k] - cal->offset[k];
    }
    for (k = 0; k < 3; ++k) {
        b[k] = cal->matrix[k][0] * d[0] + cal->matrix[k][1] * d[1] + cal->matrix[k][2] * d[2];
    }
}

/* sin of the dip of kept sample i: b . down / |b|, b its calibrated field, down its mean unit gravity direction
 * (not normalised: its length shrinks when readings rotated about the field are averaged, its component along the
 * field does not); 2 when the sample has no gravity direction */
static float cc_sin_dip(const cc_calibrator *cal, int i)
{
    float b[3], nb, along = 0.0f;
    int k;
    if (cal->down[i][0] == 0 && cal->down[i][1] == 0 && cal->down[i][2] == 0) {
        return 2.0f;
    }
    cc_calibrated(cal, i, b);
    nb = sqrtf(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
    for (k = 0; k < 3; ++k) {
        along += b[k] * (float)cal->down[i][k];
    }
    along = nb > 0.0f ? along / (nb * 32767.0f) : 0.0f;
    return fminf(fmaxf(along, -1.0f), 1.0f);
}

/* the readings in the samples whose dip lies in [lo, hi] deg (-90 / 90: open ends) */
static float cc_dip_mass(const cc_calibrator *cal, float lo, float hi)
{
    float slo = -1.0f, shi = 1.0f, c, n = 0.0f;
    int i;
    if (lo > -90.0f) {
        cc_sincos(lo * (CC_PI_F / 180.0f), &slo, &c);
    }
    if (hi < 90.0f) {
        cc_sincos(hi * (CC_PI_F / 180.0f), &shi, &c);
    }
    for (i = 0; i < cal->count; ++i) {
        float sd = cc_sin_dip(cal, i);
        if (sd <= 1.0f && sd >= slo && sd <= shi) {
            n += (float)cal->weight[i];
        }
    }
    return n;
}

/* the smallest dip (deg) below which half of `total` lies (cc_dip_mass), 16 halvings of 180 deg (0.003 deg); with
 * `around` (not NaN), the smallest distance from it within which half lies */
static float cc_dip_half(const cc_calibrator *cal, float total, float around)
{
    float lo = 0.0f, hi = 180.0f;
    int it;
    if (around != around) {
        lo = -90.0f;
        hi = 90.0f;
    }
    for (it = 0; it < 16; ++it) {
        float mid = 0.5f * (lo + hi), mass;
        mass = around != around ? cc_dip_mass(cal, -90.0f, mid) : cc_dip_mass(cal, around - mid, around + mid);
        if (2.0f * mass >= total) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    return hi;
}

/* The dip and its scatter over the readings at rest (|a| within 5 % of g), each kept sample's dip counted for each
 * of its readings, by weighted medians (bisection on the counts: no array of dips), from CC_MIN_DIP_READINGS
 * readings at rest on (compasscal's MIN_DIP_SAMPLES); dip_mean_deg, the readings' mean, always.
 * - prediction_dip_deg: the readings' median dip, as compasscal measures the dip its prediction uses; without
 *   (accelerometer, or enough readings at rest) the given |config.dip_deg|, else CC_ASSUMED_DIP_DEG
 *   (cc_unmeasured_dip), as compasscal's.
 * - dip_std_deg: the robust std (1.4826 x the median absolute deviation from the median) over the readings, as
 *   compasscal.pipeline.consistency.check_model over its quasi-static samples: the device decides as compasscal.
 * Stated limitation (shared with compasscal): a robust std tolerates up to half of the readings disturbed, so a
 * rest in one attitude that holds half the readings sets both medians and a scatter near 0 whatever the other
 * attitudes' dips, and a wrong mounting is then not seen (tests/runtime/test_runtime_prediction.py pins it).
 * Counting attitudes instead (one weight per coverage cell) was tried and refused correct mountings on real
 * recordings (BROAD 30 / 31, a magnet at rest; 09, fast rotation): attitudes passed through in motion, gated only
 * on |a| with no gyro here, counted as much as a long rest. */
void cc_dip_check(cc_calibrator *cal)
{
    float sum = 0.0f, total = 0.0f, median;
    int i;
    cal->dip_std_deg = -1.0f;
    cc_unmeasured_dip(cal);
    for (i = 0; i < cal->count; ++i) {
        float sd = cc_sin_dip(cal, i);
        if (sd <= 1.0f) {
            sum += (float)cal->weight[i] * asinf(sd) * (180.0f / CC_PI_F);
            total += (float)cal->weight[i];
        }
    }
    if (!(total > 0.0f)) {
        return;
    }
    cal->dip_mean_deg = sum / total;
    if (cal->accel_at_gravity < CC_MIN_DIP_READINGS) {
        return;
    }
    median = cc_dip_half(cal, total, NAN);
    cal->prediction_dip_deg = median;
    cal->prediction_dip_source = CC_DIP_MEASURED;
    cal->dip_std_deg = CC_MAD_TO_STD * cc_dip_half(cal, total, median);
}

/* The RMS radial residual per reading, as compasscal's relative_field_scatter (of every reading) measures it:
 * kept sample i, the mean of w_i readings, leaves residual r_i, and its readings scatter about their mean by the
 * noise (radial variance noise_floor^2 each, w_i - 1 degrees of freedom), so the readings' sum of squares is
 * sum w_i r_i^2 + (sum w_i - count) noise_floor^2 (without a noise floor, the first term alone). Unweighted, a lone
 * spike (one reading, a sample of its own) counted as much as a sample of thousands. */
void cc_fitness(cc_calibrator *cal)
{
    float wr2 = 0.0f, wsum = 0.0f, F = cal->config.field_strength, ms;
    int i;
    for (i = 0; i < cal->count; ++i) {
        float b[3], r, w = (float)cal->weight[i];
        cc_calibrated(cal, i, b);
        r = sqrtf(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]) - F;
        wr2 += w * r * r;
        wsum += w;
    }
    ms = wr2 / wsum;
    if (cal->noise_floor > 0.0f) {
        ms += (wsum - (float)cal->count) / wsum * cal->noise_floor * cal->noise_floor;
    }
    cal->fitness_rms = sqrtf(ms);
}

int cc_verdict(cc_calibrator *cal, float level, float tilt30)
{
    float ev[3], det, F = cal->config.field_strength;
    cc_sym3_eigenvalues(cal->matrix, ev);
    det = ev[0] * ev[1] * ev[2];
    if (!(ev[0] > 0.0f) || ev[2] > CC_MAX_CONDITION * ev[0]) {
        return CC_REFUSE_ILL_CONDITIONED;
    }
    if (cal->coverage_pct < 100.0f * CC_MIN_COVERAGE) {
        return CC_REFUSE_POOR_COVERAGE;
    }
    if (cal->config.uT_per_unit > 0.0f) {
        float fitted_uT = F / cbrtf(det) * cal->config.uT_per_unit;
        if (!(fitted_uT >= CC_EARTH_MIN_UT && fitted_uT <= CC_EARTH_MAX_UT)) {
            return CC_REFUSE_IMPLAUSIBLE_FIELD;
        }
    }
    if (!(cal->fitness_pct <= cal->config.max_residual_pct)) {
        return CC_REFUSE_HIGH_RESIDUAL;
    }
    if (!(level <= cal->config.max_heading_error_deg) || !(tilt30 <= cal->config.max_heading_error_deg)) {
        return CC_REFUSE_HEADING_ERROR;
    }
    if (!(cal->heading_error_deg <= cal->config.max_heading_error_deg)
        || !(cal->heading_error_tilt30_deg <= cal->config.max_heading_error_deg)) {
        return CC_REFUSE_FIELD_NOT_STEADY; /* the parameters alone would have passed */
    }
    if (cal->dip_std_deg > cal->config.max_dip_scatter_deg) {
        return CC_REFUSE_MOUNTING;
    }
    return CC_REFUSE_NONE;
}
