/* Shared by the calibrator's fit (cc_calib.c), its numerics (cc_solve.c), its judgement (cc_judge.c) and its
 * residual checks (cc_noise.c): not the public API. */
#ifndef CC_FIT_H
#define CC_FIT_H
#include "compasscal_rt.h"

/* IEEE-754 is required (compasscal_rt.h): a dip not given, a missing reading, is NAN, told by comparisons (a NaN
 * compares false, x - x is not 0 for NaN and +-inf). -ffast-math / -ffinite-math-only let the compiler fold those
 * tests away (an unmeasured dip was then stated "given"): refused at build time, not left to a wrong status. */
#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__)
#error "compasscal runtime: build its sources without -ffast-math / -ffinite-math-only (NaN marks missing values)"
#endif

#define CC_NP 9                    /* parameters of the fit: p (3) and the symmetric W (6) */
#define CC_PI_F 3.14159265358979f
/* limits, as compasscal's pipeline judges the 'full' model */
#define CC_MIN_COVERAGE 0.25f      /* share of the 100 coverage cells */
#define CC_MAX_CONDITION 10.0f     /* cond(W) */
#define CC_EARTH_MIN_UT 15.0f      /* compasscal.core.limits.EARTH_FIELD_UT */
#define CC_EARTH_MAX_UT 100.0f
/* Readings at rest the dip check needs, for the mounting check and for the dip the prediction is stated at:
 * compasscal's MIN_DIP_SAMPLES. compasscal measures the prediction's dip from 3 quasi-static samples
 * (judge.MIN_DIP_STATIC_SAMPLES), still by its accelerometer-and-gyro test; the device's only test is |a| within 5 %
 * of g, which a reading accelerating sideways at up to 0.3 g passes with its gravity direction (and so its dip) up
 * to 17 deg off, so a median of a few would be; 100 keep the median on the readings truly at rest. Below it the
 * device states the dip given, else CC_ASSUMED_DIP_DEG, where compasscal may measure one: the larger figure for any
 * site dip up to 75 deg (the side of stating too much), and rarely (the accelerometer's units check already needs
 * 10 % of the readings at rest: 90 of the 900 offered by default) */
#define CC_MIN_DIP_READINGS 100U
#define CC_MAD_TO_STD 1.4826f      /* robust std = 1.4826 x median absolute deviation (Gaussian) */

/* the (row, column) of each of W's 6 parameters */
extern const unsigned char cc_sym[6][2];

/* ---------------------------------------------------------------------------------- cc_solve.c: numerics */
/* Cholesky factor of symmetric positive definite A (n x n, row stride CC_NP) in place: its lower triangle becomes L
 * (A = L L^T; the upper triangle is not read); 0 if not positive definite. In place, so that no call on the fit's
 * path holds a second 9 x 9 matrix on the stack. */
int cc_cholesky(float A[CC_NP][CC_NP], int n);
/* x = (L L^T)^-1 b from cc_cholesky's factor */
void cc_cholesky_substitute(float L[CC_NP][CC_NP], int n, const float *b, float *x);
/* both: solve A x = b, A overwritten by its factor; 0 if not positive definite */
int cc_cholesky_solve(float A[CC_NP][CC_NP], int n, const float *b, float *x);
/* sin and cos of x (rad; |x| < 5000) without libm: the calibrator's angles (dip, yaw, tilt, limits of the dip
 * check, the eigenvalues' angle) all lie within a few turns, and libm's sinf / cosf reach newlib's large-argument
 * reduction (__kernel_rem_pio2f, 416 bytes of stack) on the fit's deepest path, more than the 8 KB budget leaves.
 * Reduced to [-pi/4, pi/4] by the nearest multiple of pi/2 (Cody-Waite, pi/2 in three parts), then Taylor series
 * to x^9 / x^10 (truncation below 2e-9 there): within 8.3e-8 (1.4 x 2^-24) of sin / cos over |x| <= 20 (the
 * algorithm in float32 against float64, 400,001 points) */
void cc_sincos(float x, float *s, float *c);
/* eigenvalues of a symmetric 3x3 (closed form, trigonometric), ascending */
void cc_sym3_eigenvalues(float W[3][3], float ev[3]);
void cc_sym_from_vec(const float *w, float W[3][3]);
/* conditioned sample i: x = (m - c) / s */
void cc_x(const cc_calibrator *cal, int i, const float c[3], float s, float x[3]);
/* J^T J, J^T r (both skipped when H is 0) and the cost at p over the buffer */
float cc_normal(const cc_calibrator *cal, const float c[3], float s, const float *p, float H[CC_NP][CC_NP],
                float *g);
/* closed-form sphere start p; returns the radius (0 if singular). A: scratch (the caller's) */
float cc_sphere(const cc_calibrator *cal, const float c[3], float s, float p[3], float A[CC_NP][CC_NP]);

/* ------------------------------------------------------------------------------- cc_judge.c: judgement */
/* kept sample i calibrated with the fit's result, W (m_i - o) (no cc_calibration copy on the stack) */
void cc_calibrated(const cc_calibrator *cal, int i, float b[3]);
/* share of the 100 cells hit by the directions W (x - p) */
float cc_coverage(const cc_calibrator *cal, const float c[3], float s, const float *p);
/* worst 1-sigma heading error over yaw (deg) from the parameter covariance C, level or at tilt_deg */
float cc_heading_error(const float *p, float C[CC_NP][CC_NP], float dip_deg, float tilt_deg);
/* fitness_rms: the RMS radial residual per reading of the fit's result (after cc_residual_checks: it uses the
 * noise floor) */
void cc_fitness(cc_calibrator *cal);
/* prediction_dip_deg / _source where no accelerometer measures the dip: |config.dip_deg| where given, else
 * CC_ASSUMED_DIP_DEG (compasscal's assumed_dip.source_and_dip) */
void cc_unmeasured_dip(cc_calibrator *cal);
/* dip_mean_deg, dip_std_deg (robust, over the readings) of the samples with a gravity direction */
void cc_dip_check(cc_calibrator *cal);
/* the judgement of the fitted result, in compasscal's order; level and tilt30 are the parameter parts of the
 * predicted heading error. Returns the refusal (CC_REFUSE_NONE: good). */
int cc_verdict(cc_calibrator *cal, float level, float tilt30);

#endif
