/* On-device calibration in fixed memory: the calibrator's state, and the fit that drives the sphere start and the
 * ellipsoid refinement (the sample buffer, cc_cal_add, is cc_buffer.c; the numerics cc_solve.c; the judgement
 * cc_judge.c; the noise floor and residual checks cc_noise.c).
 *
 * Buffer: a reading is kept when it is at least 2 R sin(theta/2) from every kept reading (ArduPilot
 * CompassCalibrator::accept_sample; theta from the 2N-4 faces of a sphere tiled by N points, 6.3 deg for N = 300),
 * so that dwelling in one orientation does not fill the buffer with copies of it.
 * Fit (as compasscal.estimators.full, in float32): conditioning x = (m - c) / s (mean, RMS distance), a
 * closed-form sphere (linear least squares on |x|^2 = 2 x.p + k), then Levenberg-Marquardt on the normalised
 * residual r = (|W (x - p)| - 1) / |W^T u| with its exact Jacobian, W symmetric (9 parameters).
 * Judgement as compasscal's pipeline judges the 'full' model (cc_judge.c). */
#include <math.h>
#include <string.h>
#include "compasscal_rt.h"
#include "cc_noise.h"
#include "cc_buffer.h"
#include "cc_fit.h"

#define CC_MAX_ITER 50
/* theta of accept_sample for the buffer size: faces F = 2N - 4, a = 4 pi / (3F) + pi / 3 */
#define CC_FACES (2.0f * (float)CC_CAL_SAMPLES - 4.0f)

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
    config->max_residual_pct = 100.0f * CC_MODEL_MISFIT_LIMIT;
    config->max_heading_error_deg = 3.0f;  /* compasscal.core.limits.MAX_HEADING_ERROR_DEG: the whole prediction */
    config->max_dip_scatter_deg = CC_MODEL_MISFIT_LIMIT * (180.0f / CC_PI_F);
    config->dip_deg = NAN;                 /* not given: stated at CC_ASSUMED_DIP_DEG, as compasscal */
    config->fit_after_samples = 3U * (uint32_t)CC_CAL_SAMPLES;
    config->gravity = 9.80665f;
}

void cc_unmeasured_dip(cc_calibrator *cal)
{
    float given = cal->config.dip_deg;
    /* NAN compares false: not given (the sign, the hemisphere, does not change what heading sees) */
    cal->prediction_dip_source = fabsf(given) <= CC_MAX_GIVEN_DIP_DEG ? CC_DIP_GIVEN : CC_DIP_ASSUMED;
    cal->prediction_dip_deg = fabsf(given) <= CC_MAX_GIVEN_DIP_DEG ? fabsf(given) : CC_ASSUMED_DIP_DEG;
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
    cc_unmeasured_dip(cal);
    cal->noise_floor = -1.0f;
    cal->residual_to_noise_ratio = -1.0f;
    cal->structure_heading_deg = -1.0f;
    cal->beyond_noise_heading_deg = -1.0f;
    cal->visit_sample = -1;
    cal->spacing2 = cc_min_distance(cal) * cc_min_distance(cal);
    /* the sample spacing and the scale of W both need the field strength; a given dip is the site's inclination
     * (NAN: not given; compasscal refuses --dip-deg beyond its MAX_GIVEN_DIP_DEG alike) */
    if (!(config->field_strength > 0.0f) || config->field_strength - config->field_strength != 0.0f
        || fabsf(config->dip_deg) > CC_MAX_GIVEN_DIP_DEG) {
        cal->state = CC_CAL_REFUSED;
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

static int cc_refuse(cc_calibrator *cal, int reason)
{
    cal->refusal = reason;
    cal->state = CC_CAL_REFUSED;
    return 0;
}

/* ------------------------------------------------------------------------------------------- the fit */
int cc_fit(cc_calibrator *cal)
{
    /* trial is A's last row: A, the damped normal matrix, is rebuilt each iteration and not read after its solve
     * (36 bytes of the fit's frame, which is most of the deepest stack path) */
    float c[3] = {0.0f, 0.0f, 0.0f}, s = 0.0f, p[CC_NP], H[CC_NP][CC_NP], A[CC_NP][CC_NP], *trial = A[CC_NP - 1];
    float g[CC_NP], step[CC_NP], cost, lam = 1e-4f, radius, F = cal->config.field_strength;
    float sigma2, level, tilt30, extra, scale;
    int i, j, k, it, n = cal->count;

    cal->state = CC_CAL_FITTING;
    cc_visit_close(cal);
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
    radius = cc_sphere(cal, c, s, p, A);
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
        }
        if (!cc_cholesky_solve(A, CC_NP, g, step)) {
            lam *= 10.0f;
            if (lam > 1e6f) {
                break;
            }
            continue;
        }
        for (j = 0; j < CC_NP; ++j) {
            trial[j] = p[j] - step[j]; /* the step solves A step = g: the Gauss-Newton step is -step */
            step2 += step[j] * step[j];
            p2 += p[j] * p[j];
        }
        new_cost = cc_normal(cal, c, s, trial, 0, 0);
        if (new_cost <= cost) {
            memcpy(p, trial, sizeof(p));   /* (sizeof(p): trial is a pointer) */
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
    /* the dip the prediction uses (measured, with an accelerometer) and the residual against the noise floor */
    cc_dip_check(cal);
    scale = cc_residual_checks(cal, cc_within_sum(cal));
    cc_fitness(cal);
    /* covariance sigma^2 (J^T W J)^-1 at the solution, sigma^2 the per-reading residual variance widened for the
     * residuals' correlation, as compasscal's (cc_residual_checks' scale; without a noise floor the kept samples'
     * sum w r^2 / (n - 9)). H is J^T W J at p (recomputed with every accepted step), factored in place (not needed
     * after); the covariance goes into A, column by column */
    sigma2 = cost / (float)(n - CC_NP) * scale;
    if (!cc_cholesky(H, CC_NP)) {
        return cc_refuse(cal, CC_REFUSE_ILL_CONDITIONED);
    }
    for (j = 0; j < CC_NP; ++j) { /* column j of H^-1 from the unit vector e_j, in g (not read after the fit) */
        memset(g, 0, sizeof(g));
        g[j] = 1.0f;
        cc_cholesky_substitute(H, CC_NP, g, step);
        for (k = 0; k < CC_NP; ++k) {
            A[k][j] = step[k] * sigma2;
        }
    }
    for (k = 0; k < 3; ++k) {
        cal->offset_std[k] = s * sqrtf(fmaxf(A[k][k], 0.0f));
    }
    /* what the fit leaves beyond the noise costs heading, and the prediction says so (compasscal's
     * complete_prediction and run_calibration) */
    level = cal->heading_error_from_parameters_deg = cc_heading_error(p, A, cal->prediction_dip_deg, 0.0f);
    tilt30 = cal->heading_error_tilt30_from_parameters_deg = cc_heading_error(p, A, cal->prediction_dip_deg, 30.0f);
    extra = cal->structure_heading_deg > 0.0f ? cal->structure_heading_deg : 0.0f;
    if (cal->residual_to_noise_ratio > CC_RESIDUAL_IN_PREDICTION_RATIO) {
        extra = sqrtf(extra * extra + cal->beyond_noise_heading_deg * cal->beyond_noise_heading_deg);
    }
    /* in quadrature (degrees: no overflow, so no hypotf, which costs flash) */
    cal->heading_error_deg = sqrtf(level * level + extra * extra);
    cal->heading_error_tilt30_deg = sqrtf(tilt30 * tilt30 + extra * extra);
    cal->fitness_pct = 100.0f * cal->fitness_rms / F;
    cal->coverage_pct = 100.0f * cc_coverage(cal, c, s, p);
    /* judgement, in compasscal's order: conditioning, coverage, field, residual, heading error, mounting */
    k = cc_verdict(cal, level, tilt30);
    if (k != CC_REFUSE_NONE) {
        return cc_refuse(cal, k);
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
