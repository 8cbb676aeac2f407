/* The calibrator's sample buffer: cc_cal_add keeps a reading as a new sample when it lies at least the spacing
 * from every kept one, else averages it into the nearest; a full buffer widens the spacing and merges its closest
 * samples (see cc_calib.c for the rule and compasscal_rt.h for the contract). The fit is cc_calib.c's. */
#include <math.h>
#include <string.h>
#include "compasscal_rt.h"
#include "cc_noise.h"
#include "cc_buffer.h"
#include "cc_fit.h"

/* A number in [0, 1) from a hash of key (Chris Wellons' lowbias32: every output bit depends on every input bit). */
static float cc_uniform(uint32_t key)
{
    key ^= key >> 16;
    key *= 0x7feb352dU;
    key ^= key >> 15;
    key *= 0x846ca68bU;
    key ^= key >> 16;
    return (float)(key >> 8) * (1.0f / 16777216.0f);
}

/* Average sample (or reading) `m` with gravity direction `down` (0 0 0: none) and weight `wm` into kept sample j:
 * the running mean of the readings of both, which the fit weights by their count. The gravity direction is
 * averaged with the same weights as the field, so that the two belong to the same readings: readings rotated about
 * the field shorten the mean gravity direction but keep its component along the field, which is what the dip
 * check reads (sin dip = b . down / |b|); averaging gravity over fewer readings than the field scattered the dip of
 * a correct mounting by about the spacing angle.
 * The gravity mean is int16 (6 bytes a sample; a remainder or a wider sum would take 1,800 bytes more than the
 * 8 KB budget has): rounded to nearest, an update (x - mean) w / n below half a count is lost, and after a few
 * thousand readings the mean stopped moving. It is rounded up or down at random instead, up with the probability
 * of its fraction (mean + floor(update + u), u uniform from a hash of the reading count, the sample, the axis and
 * `salt`, which tells apart the merges of one coarsening): exact on average whatever the stream's length, at a
 * random error of at most sqrt(sum_k (k / n)^2 / 4), about sqrt(n / 12) counts after n readings (65 counts,
 * 0.11 deg, at n = 50,000; tests/runtime/test_runtime_buffer.py). The update is rounded on its own, where float32
 * resolves u to 2^-24: rounding mean + update + u at |mean| >= 16384 (a step of 2^-9) made ties at k + 0.5 that
 * lroundf sent away from zero (a bias of about n / 2000 counts) and turned 32767 into 32768, which wrapped. */
static void cc_merge(cc_calibrator *cal, int j, const float m[3], const float down[3], unsigned wm, uint32_t salt)
{
    float inv = (float)wm / ((float)cal->weight[j] + (float)wm);
    int16_t *dn = cal->down[j];
    int k, has_down = down[0] != 0.0f || down[1] != 0.0f || down[2] != 0.0f;
    for (k = 0; k < 3; ++k) {
        cal->mag[j][k] += (m[k] - cal->mag[j][k]) * inv;
    }
    if (has_down && dn[0] == 0 && dn[1] == 0 && dn[2] == 0) {
        for (k = 0; k < 3; ++k) {
            dn[k] = (int16_t)lroundf(down[k]);
        }
    } else if (has_down) {
        for (k = 0; k < 3; ++k) {
            float u = cc_uniform((cal->seen * 3U + (uint32_t)k) ^ ((uint32_t)j << 22) ^ salt);
            /* the mean + floor(update + u) lies within a count of a convex combination of values within +-32767;
             * clamped so that float32 rounding of a large first update cannot leave int16 */
            long next = (long)dn[k] + (long)floorf((down[k] - (float)dn[k]) * inv + u);
            dn[k] = (int16_t)(next > 32767L ? 32767L : next < -32767L ? -32767L : next);
        }
    }
    cal->weight[j] = (uint16_t)(cal->weight[j] + wm);
}

/* Merge a group of c readings with difference d from the n of kept sample j's mean (its mean already updated, by
 * t d, t = c / (n + c)) into the within-sample sums with weight a = n c / (n + c) (compasscal_rt.h):
 * s = sym(z d^T), z = the midpoint of the two means - within_ref = mean now + (1/2 - t) d - within_ref, where the
 * difference of the squared radii is linear in d. */
static void cc_within_add(cc_calibrator *cal, int j, const float d[3], float n, float c)
{
    float z[3], s[6], a = n * c / (n + c), t = c / (n + c);
    int k, i, m, at = 0;
    for (k = 0; k < 3; ++k) {
        z[k] = cal->mag[j][k] - cal->within_ref[k] + (0.5f - t) * d[k];
    }
    for (k = 0; k < 6; ++k) {
        int r = cc_sym[k][0], l = cc_sym[k][1];
        s[k] = z[r] * d[l] + (r != l ? z[l] * d[r] : 0.0f);
        cal->within_dd[k] += a * d[r] * d[l];
    }
    for (i = 0; i < 6; ++i) {
        for (m = i; m < 6; ++m) {
            cal->within_ss[at++] += a * s[i] * s[m];
        }
        for (m = 0; m < 3; ++m) {
            cal->within_sd[i][m] += a * s[i] * d[m];
        }
    }
    cal->within_merges++;
}

void cc_visit_close(cc_calibrator *cal)
{
    int j = cal->visit_sample, k;
    /* the first visit of a sample (it held none of its readings before) has nothing to differ from */
    if (j >= 0 && cal->weight[j] > cal->visit_count) {
        float n = (float)(cal->weight[j] - cal->visit_count), c = (float)cal->visit_count, d[3];
        for (k = 0; k < 3; ++k) {
            d[k] = cal->visit_sum[k] / c;
        }
        cc_within_add(cal, j, d, n, c);
    }
    cal->visit_sample = -1;
    cal->visit_count = 0;
    memset(cal->visit_sum, 0, sizeof(cal->visit_sum));
}

/* reading m joins kept sample j (before cc_merge moves its mean): the visit continues or a new one opens. The sum is
 * of m - mean before the visit, = (m - mean now) + visit_sum / weight now (the mean moved by that much), so the
 * visit's mean difference is exact without keeping the old mean, whose float32 update loses the small steps */
static void cc_visit_add(cc_calibrator *cal, int j, const float m[3])
{
    int k;
    if (j != cal->visit_sample) {
        cc_visit_close(cal);
        cal->visit_sample = (int16_t)j;
    }
    for (k = 0; k < 3; ++k) {
        cal->visit_sum[k] += (m[k] - cal->mag[j][k]) + cal->visit_sum[k] / (float)cal->weight[j];
    }
    cal->visit_count++;
}

/* The buffer is full and a reading lies farther than the spacing from every kept sample: widen the spacing by
 * 1.25 and merge the kept samples that are now closer than it (each into the nearest earlier one), so that no
 * reading is ever averaged with one farther than the spacing and the new direction gets a place. 0 when no
 * sample could be merged (weights at their limit). */
static int cc_coarsen(cc_calibrator *cal)
{
    int i, j, kept = 0, k;
    cc_visit_close(cal); /* the samples move */
    cal->spacing2 *= 1.5625f;
    cal->widened++;
    for (i = 0; i < cal->count; ++i) {
        float best = cal->spacing2, down[3];
        int target = -1;
        for (j = 0; j < kept; ++j) {
            float dx = cal->mag[j][0] - cal->mag[i][0], dy = cal->mag[j][1] - cal->mag[i][1];
            float dz = cal->mag[j][2] - cal->mag[i][2], d2 = dx * dx + dy * dy + dz * dz;
            if (d2 < best && (unsigned)cal->weight[j] + cal->weight[i] <= 65535U) {
                best = d2;
                target = j;
            }
        }
        if (target >= 0) {
            float d[3], n = (float)cal->weight[target], c = (float)cal->weight[i];
            for (k = 0; k < 3; ++k) {
                down[k] = (float)cal->down[i][k];
                d[k] = cal->mag[i][k] - cal->mag[target][k];
            }
            /* a key of its own for each merged sample (the golden-ratio multiple spreads i over every bit) */
            cc_merge(cal, target, cal->mag[i], down, cal->weight[i], ((uint32_t)i + 1U) * 0x9e3779b9U);
            /* their radial difference was between samples, now it is within one */
            cc_within_add(cal, target, d, n, c);
        } else if (kept != i) {
            memcpy(cal->mag[kept], cal->mag[i], sizeof(cal->mag[i]));
            memcpy(cal->down[kept], cal->down[i], sizeof(cal->down[i]));
            cal->weight[kept++] = cal->weight[i];
        } else {
            kept++;
        }
    }
    k = kept < cal->count;
    cal->count = kept;
    return k;
}

int cc_cal_add(cc_calibrator *cal, const float mag[3], const float accel[3])
{
    float down[3] = {0.0f, 0.0f, 0.0f};
    int i, k, widen;
    if (cal->state != CC_CAL_COLLECTING || !cc_isfinite3(mag)) {
        return cal->state;
    }
    if (cal->seen++ == 0U) {
        memcpy(cal->within_ref, mag, sizeof(cal->within_ref));
    }
    cc_noise_add(cal, mag);
    if (accel != 0 && cc_isfinite3(accel)) {
        float n = sqrtf(accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]);
        float g = cal->config.gravity;
        if (n > 0.0f) {
            cal->accel_seen++; /* a zero vector is "no new accel reading" (a zeroed struct), not a unit */
        }
        if (n > 0.0f && (!(g > 0.0f) || fabsf(n - g) <= 0.05f * g)) {
            for (k = 0; k < 3; ++k) {
                down[k] = -accel[k] / n * 32767.0f;
            }
            cal->accel_at_gravity++;
        }
    }
    for (widen = 0; widen < 16; ++widen) {
        float best = -1.0f;
        int nearest = -1;
        for (i = 0; i < cal->count; ++i) {
            float dx = cal->mag[i][0] - mag[0], dy = cal->mag[i][1] - mag[1], dz = cal->mag[i][2] - mag[2];
            float d2 = dx * dx + dy * dy + dz * dz;
            if (nearest < 0 || d2 < best) {
                best = d2;
                nearest = i;
            }
        }
        if (nearest >= 0 && best < cal->spacing2) {
            if (cal->weight[nearest] < 65535U) { /* a reading beyond 65535 in one place adds nothing the fit sees */
                cc_visit_add(cal, nearest, mag);
                cc_merge(cal, nearest, mag, down, 1U, 0U);
            }
            break;
        }
        if (cal->count < CC_CAL_SAMPLES) {
            i = cal->count++;
            for (k = 0; k < 3; ++k) {
                cal->mag[i][k] = mag[k];
                cal->down[i][k] = (int16_t)lroundf(down[k]);
            }
            cal->weight[i] = 1;
            cc_visit_close(cal);
            cal->visit_sample = (int16_t)i; /* its first visit */
            cal->visit_count = 1;
            break;
        }
        if (!cc_coarsen(cal)) {
            break;
        }
    }
    if ((cal->count == CC_CAL_SAMPLES || cal->widened > 0U) && cal->seen >= cal->config.fit_after_samples) {
        cc_fit(cal); /* the buffer filled (and may have made room since) and enough readings were offered */
    }
    return cal->state;
}

