/* The sensor's noise floor on the device, as compasscal.pipeline.consistency.noise_floor computes it: second
 * differences m[k+1] - 2 m[k] + m[k-1] of the readings in time order (white noise gives them variance 6 sigma^2;
 * a steady turn cancels, what remains of the motion only adds), their robust spread 1.4826 x median per axis.
 * The device keeps no readings, so the median comes from a histogram of |second difference| per axis: bins of
 * 2^(1/4) (19 %) from F 2^-16 up, interpolated linearly within the bin (the lowest holds the zeros of a quantised
 * sensor at rest). 64 bins x 3 axes of uint8: 192 bytes. After the fit, what the kept
 * samples leave beyond that noise (cc_residual_checks). */
#include <math.h>
#include <string.h>
#include "cc_noise.h"
#include "cc_fit.h"

#define CC_SQRT6 2.44948974f

/* floor(4 log2 x) + 1 - 4 L, clipped to 0..BINS-1 (bin 0: below F 2^L), exactly, from the float's exponent */
static int cc_noise_bin(float x)
{
    static const float quarter[3] = {0.594603558f, 0.707106781f, 0.840896415f}; /* 2^(-3/4), 2^(-1/2), 2^(-1/4) */
    int e, q = 0, level;
    float m;
    if (!(x > 0.0f)) {
        return 0;
    }
    m = frexpf(x, &e); /* x = m 2^e, 0.5 <= m < 1 */
    while (q < 3 && m >= quarter[q]) {
        q++;
    }
    level = CC_NOISE_BINS_PER_OCTAVE * (e - 1 - CC_NOISE_LOWEST_OCTAVE) + q;
    return level < 0 ? 0 : level + 1 >= CC_NOISE_BINS ? CC_NOISE_BINS - 1 : level + 1;
}

void cc_noise_add(cc_calibrator *cal, const float mag[3])
{
    int k, b;
    if (cal->seen >= 3U) {
        for (k = 0; k < 3; ++k) {
            float d = fabsf(mag[k] - 2.0f * cal->previous[1][k] + cal->previous[0][k]);
            uint8_t *h = cal->noise_hist[k];
            int bin = cc_noise_bin(d / cal->config.field_strength);
            if (h[bin] == 255U) { /* halve the axis: the proportions, and so the median, stay */
                for (b = 0; b < CC_NOISE_BINS; ++b) {
                    h[b] = (uint8_t)(h[b] >> 1);
                }
            }
            h[bin]++;
        }
        cal->noise_count++;
    }
    for (k = 0; k < 3; ++k) {
        cal->previous[0][k] = cal->previous[1][k];
        cal->previous[1][k] = mag[k];
    }
}

int cc_noise_axes(const cc_calibrator *cal, float sigma[3])
{
    const float low = ldexpf(cal->config.field_strength, CC_NOISE_LOWEST_OCTAVE);
    int k, b;
    if (cal->noise_count < 10U) {
        sigma[0] = sigma[1] = sigma[2] = 0.0f;
        return 0;
    }
    for (k = 0; k < 3; ++k) {
        const uint8_t *h = cal->noise_hist[k];
        float total = 0.0f, half, cum = 0.0f, median = 0.0f;
        for (b = 0; b < CC_NOISE_BINS; ++b) {
            total += (float)h[b];
        }
        half = 0.5f * total;
        for (b = 0; b < CC_NOISE_BINS; ++b) {
            if (h[b] > 0U && cum + (float)h[b] >= half) {
                /* linearly within the bin [edge, 2^(1/4) edge) (no powf: 1.9 KB of flash) */
                static const float quarter[4] = {1.0f, 1.189207115f, 1.414213562f, 1.681792831f};
                float frac = (half - cum) / (float)h[b], edge = low;
                if (b > 0) {
                    edge = ldexpf(low, (b - 1) / CC_NOISE_BINS_PER_OCTAVE) * quarter[(b - 1) % CC_NOISE_BINS_PER_OCTAVE];
                }
                median = b == 0 ? frac * low : edge * (1.0f + frac * (quarter[1] - 1.0f));
                break;
            }
            cum += (float)h[b];
        }
        sigma[k] = CC_MAD_TO_STD * median / CC_SQRT6;
    }
    return 1;
}

/* sum a (y^T M d)^2 / F^4 over the within-sample merges (compasscal_rt.h): the radial residual each merge hid, y at
 * the midpoint of the two means, where the difference of the squared radii is exactly 2 y^T M d (only |W y| taken
 * as F: the residuals are a few % of it), at the fit's o and symmetric W (M = W W).
 * With c = M / F^2 in cc_sym's order (c . s = z^T M d / F^2) and g = M q / F^2, q = o - within_ref
 * (q^T M d / F^2 = g . d): sum a (c . s - g . d)^2 = c^T SS c - 2 c^T SD g + g^T DD g. */
float cc_within_sum(const cc_calibrator *cal)
{
    float M[3][3], c[6], g[3], F2 = cal->config.field_strength * cal->config.field_strength, total = 0.0f;
    int i, m, at = 0;
    for (i = 0; i < 3; ++i) {
        for (m = 0; m < 3; ++m) {
            M[i][m] = (cal->matrix[i][0] * cal->matrix[0][m] + cal->matrix[i][1] * cal->matrix[1][m]
                       + cal->matrix[i][2] * cal->matrix[2][m]) / F2;
        }
    }
    for (i = 0; i < 3; ++i) {
        g[i] = 0.0f;
        for (m = 0; m < 3; ++m) {
            g[i] += M[i][m] * (cal->offset[m] - cal->within_ref[m]);
        }
    }
    for (i = 0; i < 6; ++i) {
        c[i] = M[cc_sym[i][0]][cc_sym[i][1]];
    }
    for (i = 0; i < 6; ++i) {
        int r = cc_sym[i][0], l = cc_sym[i][1];
        for (m = i; m < 6; ++m) {
            total += (m == i ? 1.0f : 2.0f) * c[i] * c[m] * cal->within_ss[at++];
        }
        for (m = 0; m < 3; ++m) {
            total -= 2.0f * c[i] * cal->within_sd[i][m] * g[m];
        }
        total += (r != l ? 2.0f : 1.0f) * g[r] * g[l] * cal->within_dd[i];
    }
    return total;
}

/* What the kept samples do that no steady field does, against the sensor's noise, as compasscal's pipeline judges
 * it (the noise floor per calibrated axis from the raw one: sum_j W_ij^2 sigma_j^2, RMS over the axes):
 * - structure (compasscal.pipeline.prediction.structure_misfit_deg): the radial residual rho = |b| / F - 1 of the
 *   kept samples, each the mean of w readings as compasscal's 1-s windows are means, less the noise that mean
 *   keeps (noise^2 / (w F^2)); RMS about its centre over field directions, each of the 100 coverage cells one
 *   weight, shared by its samples as their readings (so that a lone spike, a sample of one reading, weighs as
 *   one reading does in a window); plus the scatter the averaging hid, between the visits merged into one kept
 *   sample (within_structure, from the within-sample sums of compasscal_rt.h, per reading, less one reading's
 *   white-noise variance per merge, the floor or wr2 / (n - 9) where lower; added where positive), which
 *   compasscal's windows keep and a sample's mean does not; as heading error
 *   sqrt(structure) / cos(dip). In the prediction, in quadrature.
 * - beyond the noise (compasscal.pipeline.consistency.check_model): (per-reading RMS residual / noise)^2. A kept
 *   sample's residual has variance noise^2 / w in a steady field, so sum_i w_i r_i^2 ~ (n - 9) noise^2 at the
 *   optimum and the excess is the misfit of w_i readings each: the ratio is 1 + (sum w r^2 / noise^2 - (n - 9)) /
 *   sum w. Its cost sqrt(2) sqrt(ratio - 1) noise / F rad enters above CC_RESIDUAL_IN_PREDICTION_RATIO.
 * Readings of one kept sample from before and after a change of the field average out of its mean, but not out of
 * the within-sample sums: the structure sees the change (tomisuarez, tests/runtime/test_runtime_real.py).
 * Returns what the fit's sigma^2 = sum w r^2 / (n - 9) is to be multiplied by to become compasscal's: the variance
 * of one reading's residual, sum over readings r^2 / (readings - 9), here noise^2 x ratio, widened by the
 * residuals' correlation in time (cc_fit). sum w r^2 / (n - 9) is that variance only where a sample's residual is
 * the mean of independent noise; a misfit shared by a sample's readings does not average out, so it counted once
 * per reading (BROAD 09, tuning: a sample of 6,649 readings, half the stream, at rest: 46x the noise variance).
 * 1 (the fit's own figure) without a noise floor. */
float cc_residual_checks(cc_calibrator *cal, float within_sum)
{
    /* readings per coverage cell, in units of 2^shift readings (uint16: 200 bytes of stack, not 400) */
    uint16_t in_cell[CC_COVERAGE_CELLS];
    unsigned shift = 0U;
    float sigma[3], noise2 = 0.0f, F = cal->config.field_strength, b[3], rho, omega, nu;
    float wr2 = 0.0f, wsum = 0.0f, cells = 0.0f, m1 = 0.0f, m2 = 0.0f, mn = 0.0f, structure, cos_dip, sin_dip;
    float white, excess, lag1;
    int i, j, cell;
    if (!cc_noise_axes(cal, sigma)) {
        return 1.0f;
    }
    while ((cal->seen >> shift) > 60000U) {
        shift++;
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            noise2 += cal->matrix[i][j] * cal->matrix[i][j] * sigma[j] * sigma[j];
        }
    }
    noise2 /= 3.0f;
    if (!(noise2 > 0.0f)) {
        return 1.0f;
    }
    cal->noise_floor = sqrtf(noise2);
    nu = noise2 / (F * F);
    memset(in_cell, 0, sizeof(in_cell));
    for (i = 0; i < cal->count; ++i) {
        cc_calibrated(cal, i, b);
        cell = cc_cell_of(b);
        if (cell >= 0) {
            cells += in_cell[cell] == 0U ? 1.0f : 0.0f;
            in_cell[cell] = (uint16_t)(in_cell[cell] + ((cal->weight[i] + (1U << shift) - 1U) >> shift));
        }
    }
    for (i = 0; i < cal->count; ++i) {
        float w = (float)cal->weight[i];
        cc_calibrated(cal, i, b);
        rho = sqrtf(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]) / F - 1.0f;
        wr2 += w * rho * rho;
        wsum += w;
        cell = cc_cell_of(b);
        if (cell >= 0) {
            /* each coverage cell one weight, shared by its samples as by their readings (compasscal's windows
             * of one cell share it equally, and each window holds 1 s of readings) */
            omega = w / (ldexpf((float)in_cell[cell], (int)shift) * cells);
            m1 += omega * rho;
            m2 += omega * rho * rho;
            mn += omega * nu / w;
        }
    }
    cal->residual_to_noise_ratio = 1.0f + (wr2 / nu - (float)(cal->count - CC_NP)) / wsum;
    cal->beyond_noise_heading_deg = 1.41421356f * sqrtf(fmaxf(cal->residual_to_noise_ratio - 1.0f, 0.0f) * nu)
                                    * (180.0f / CC_PI_F);
    /* the per-reading white noise (see below): the noise floor, or the kept samples' own wr2 / (n - 9) where lower */
    white = fminf(nu, wr2 / (float)(cal->count - CC_NP));
    /* and what the merges hid, the scatter between visits of one direction (a field that changed between them), less
     * the one reading's noise variance each merge adds in expectation; weighted by readings (no per-sample sums).
     * That variance is the white noise, not the floor: motion between readings adds to the second differences (a
     * steady sphere at 0.3 uT: floor 0.44 uT), and nu per merge took more than the noise, -7 to -13 sigma, out of the
     * between-sample structure. Added only where positive: its noise's scatter cannot cancel what lies between. */
    cal->within_structure = (within_sum - white * (float)cal->within_merges) / wsum;
    structure = fmaxf(m2 - m1 * m1 - mn + fmaxf(cal->within_structure, 0.0f), 0.0f);
    cc_sincos(cal->prediction_dip_deg * (CC_PI_F / 180.0f), &sin_dip, &cos_dip);
    cal->structure_heading_deg = sqrtf(structure) * (180.0f / CC_PI_F) / fmaxf(cos_dip, 0.1f);
    /* The per-reading residual variance, split into white noise v (what changes from one reading to the next) and
     * structure e (what a sample's readings share): v is the noise floor, or the kept samples' own estimate
     * wr2 / (n - 9) where that is lower (motion between readings adds to the floor's second differences, and in a
     * steady field wr2 / (n - 9) is the noise variance itself); e = (wr2 - (n - 9) v) / readings, >= 0.
     * compasscal widens its covariance for the residuals' correlation in time by (1 + rho) / (1 - rho), the
     * variance factor of a mean of AR(1) residuals with lag-1 rho (its sandwich where attitudes change slowly
     * between readings; rho at most 0.95, MAX_AUTOCORRELATION). The device keeps no residuals in time order, but
     * the split tells rho: structure persists between neighbouring readings, noise does not, so rho = e / (v + e).
     * sigma^2 = (v + e) (1 + rho) / (1 - rho): in a steady field (e = 0) the fit's own wr2 / (n - 9). */
    if (!(wr2 > 0.0f)) {
        return 1.0f;
    }
    excess = fmaxf(wr2 - (float)(cal->count - CC_NP) * white, 0.0f) / wsum;
    lag1 = fminf(excess / (white + excess), 0.95f);
    return (white + excess) * (1.0f + lag1) / (1.0f - lag1) * (float)(cal->count - CC_NP) / wr2;
}
