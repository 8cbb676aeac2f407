/* compasscal runtime: magnetometer calibration, tilt-compensated true heading, WMM/IGRF field model and an
 * on-device calibrator for microcontrollers. Plain C99, float32, no malloc, no global state.
 *
 * Conventions (the same as the compasscal Python package): body axes FRD (x forward, y right, z down), navigation
 * frame NED, heading clockwise from north in degrees [0, 360), pitch nose up, roll right wing down, the
 * accelerometer reads specific force (at rest f = R^T (0, 0, -g): a level board reads az = -g). Map a sensor's
 * own axes to FRD before calling (compasscal's --axes option names the mapping).
 *
 * Build the library's sources with IEEE-754 float semantics: NAN marks a missing value (a dip not given, a reading
 * not there) and is told by comparisons, which -ffast-math / -ffinite-math-only remove; the sources refuse to
 * compile under them (#error). Your own files may use them.
 */
#ifndef CC_RUNTIME_H
#define CC_RUNTIME_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------------------------------------------ apply */
/* what the interference signal s of calibrated = W (raw - o - c s) is */
enum cc_signal { CC_SIGNAL_NONE = 0, CC_SIGNAL_CURRENT = 1 /* A */, CC_SIGNAL_THROTTLE = 2 /* 0..1 */ };

/* A calibration exactly as compasscal's Calibration: `compasscal export --format c` writes an initialiser
 * NAME_CALIBRATION_INIT for it. Units: raw readings in the calibration's units; output in the same units
 * (or gauss for a counts calibration exported with --counts-per-gauss). */
typedef struct {
    float offset[3];                  /* o: hard iron, raw units */
    float matrix[3][3];               /* W: soft iron, scale, non-orthogonality (and rotation), row-major */
    float interference_coefficients[3]; /* c: raw units per A or per unit throttle (raw frame) */
    int interference_signal;          /* enum cc_signal; CC_SIGNAL_NONE: c is not used */
    float field_strength;             /* F = |W (raw - o)| expected, output units */
    /* predicted 1-sigma heading error of the calibration itself (deg), level and at 30 deg tilt; < 0: unknown */
    float predicted_heading_error_level_deg;
    float predicted_heading_error_tilt30_deg;
} cc_calibration;

/* out = W (raw - o - c signal); signal is ignored without an interference term. raw and out may alias. */
void cc_apply(const cc_calibration *cal, const float raw[3], float signal, float out[3]);

/* ---------------------------------------------------------------------------------------------- heading */
#define CC_GIMBAL_LIMIT_DEG 88.0f          /* |pitch| beyond which heading is ill-defined (Python: same) */
#define CC_MIN_HORIZONTAL_FRACTION 0.05f   /* horizontal field below this share of |b| cannot point */

enum cc_heading_flag {
    CC_HEADING_GIMBAL = 1,      /* |pitch| > 88 deg */
    CC_HEADING_WEAK = 2,        /* horizontal field < 5 % of |b| (or |b| = 0) */
    CC_HEADING_NO_TILT = 4,     /* accelerometer reads ~0: no gravity, tilt unknown */
    CC_HEADING_NONFINITE = 8    /* NaN or infinite input */
};

typedef struct {
    float heading_deg;          /* magnetic heading, clockwise from magnetic north, [0, 360) */
    float pitch_deg, roll_deg;
    float field_level[3];       /* field in the level frame (x along the heading, y right, z down) */
    float dip_deg;              /* measured dip: angle of the field below the horizontal (accel given), else NaN */
    int flags;                  /* enum cc_heading_flag bits; 0: reliable */
} cc_heading;

/* Tilt-compensated heading (the paper's eq. 3, misprints corrected) from a calibrated body-frame field. */
int cc_heading_from_pitch_roll(const float field_body[3], float pitch_deg, float roll_deg, cc_heading *out);
/* The same with pitch and roll from the accelerometer's specific force (FRD, any unit). Returns out->flags. */
int cc_heading_from_accel(const float field_body[3], const float accel[3], cc_heading *out);
/* Measured dip (deg, positive down): angle of the field below the horizontal the accelerometer sees; it does not
 * depend on heading or tilt, so its scatter shows a disturbance or a misaligned accelerometer. */
float cc_dip_deg(const float field_body[3], const float accel[3]);
/* eq. (4): magnetic + declination (east positive), wrapped to [0, 360) */
float cc_true_heading_deg(float magnetic_deg, float declination_deg);
/* The calibration's predicted heading error at a tilt (deg): linear between its level and 30-deg figures, held
 * beyond 30 deg, as compasscal heading does; < 0 when the calibration carries none. */
float cc_calibration_heading_error_deg(const cc_calibration *cal, float tilt_deg);
/* 1-sigma true-heading uncertainty: hypot(calibration term, declination term); a negative term counts as 0. */
float cc_true_heading_uncertainty_deg(float calibration_error_deg, float declination_uncertainty_deg);
/* tilt from pitch and roll (deg): the angle between body z and down */
float cc_tilt_deg(float pitch_deg, float roll_deg);

/* --------------------------------------------------------------------------------------- field model */
/* One spherical-harmonic model, piecewise linear in time: segment k holds from epochs_yr[k]; coefficient
 * (n, m) of a segment sits at index n (n + 1) / 2 + m - 1 (n >= 1). Generated by tools/gen_coefficients.py. */
typedef struct {
    const char *name;
    int nmax;
    int segments;
    const float *epochs_yr;     /* [segments] */
    const float *g, *h;         /* [segments][terms], nT */
    const float *g_sv, *h_sv;   /* [segments][terms], nT/yr */
    float valid_from_yr, valid_to_yr;
    /* error model: declination 1-sigma = sqrt(c^2 + (k / H)^2) deg, inclination deg */
    float declination_unc_const_deg, declination_unc_coef_nT, inclination_unc_deg;
} cc_geomag_model;

enum cc_geomag_status {
    CC_GEOMAG_OK = 0,
    CC_GEOMAG_EXTRAPOLATED = 1,   /* date outside the window, extrapolation allowed: result given, degraded */
    CC_GEOMAG_BAD_DATE = -1,      /* date outside the validity window (no result) */
    CC_GEOMAG_BAD_POSITION = -2,  /* latitude outside -90..90, altitude outside -1..850 km, or NaN */
    CC_GEOMAG_NO_MODEL = -3
};
enum cc_geomag_zone { CC_GEOMAG_CAUTION = 1 /* H < 6000 nT */, CC_GEOMAG_BLACKOUT = 2 /* H < 2000 nT */ };

typedef struct {
    float north_nT, east_nT, down_nT, horizontal_nT, total_nT;
    float declination_deg, inclination_deg;
    float declination_uncertainty_deg, inclination_uncertainty_deg;
    int zone;                   /* enum cc_geomag_zone bits */
} cc_geomag_result;

/* Field at geodetic latitude/longitude (deg, WGS84), height above the ellipsoid (km), decimal year. */
int cc_geomag_field(const cc_geomag_model *model, float lat_deg, float lon_deg, float alt_km, float year,
                    int allow_extrapolation, cc_geomag_result *out);
/* decimal year of a calendar date (UTC midnight), as compasscal.geomag.decimal_year; NAN for a month or day that
 * does not exist (Feb 30, day 0), which cc_geomag_field refuses */
float cc_decimal_year(int year, int month, int day);

/* the generated tables (cc_coefficients.c, tools/gen_coefficients.py); cc_igrf14 exists only when generated
 * with --igrf-from YEAR (the epochs from YEAR to 2030) */
extern const cc_geomag_model cc_wmm2025;
extern const cc_geomag_model cc_igrf14;

/* ----------------------------------------------------------------------------------- on-device fit */
#ifndef CC_CAL_SAMPLES
#define CC_CAL_SAMPLES 300         /* buffer size (ArduPilot's COMPASS_CAL_NUM_SAMPLES) */
#endif
#define CC_COVERAGE_CELLS 100      /* equal-area cells of the sphere (compasscal.quality) */

enum cc_cal_state {
    CC_CAL_COLLECTING = 0,
    CC_CAL_FITTING = 1,
    CC_CAL_GOOD = 2,
    CC_CAL_REFUSED = 3
};
enum cc_cal_refusal {
    CC_REFUSE_NONE = 0,
    CC_REFUSE_TOO_FEW_SAMPLES,     /* fewer than CC_CAL_MIN_SAMPLES readings offered */
    CC_REFUSE_POOR_COVERAGE,       /* calibrated directions cover < 25 % of the sphere (Python 'full': same), or
                                      fewer than CC_CAL_MIN_DISTINCT distinct directions */
    CC_REFUSE_NOT_CONVERGED,       /* the fit did not reach finite numbers */
    CC_REFUSE_ILL_CONDITIONED,     /* cond(W) > 10 or det <= 0 (Python judge: same) */
    CC_REFUSE_IMPLAUSIBLE_FIELD,   /* fitted field outside Earth's 15..100 uT (units in uT_per_unit) */
    CC_REFUSE_HIGH_RESIDUAL,       /* RMS radial residual above max_residual_pct of F */
    CC_REFUSE_HEADING_ERROR,       /* predicted heading error from the parameters (level or 30 deg) above
                                      max_heading_error_deg */
    CC_REFUSE_MOUNTING,            /* accelerometer given: the dip (angle between the calibrated field and gravity)
                                      scatters more than max_dip_scatter_deg over the readings at rest, where it is
                                      the site's dip in every attitude: the accelerometer's axes are not the
                                      magnetometer's (mounting, axis order/sign), OR the field changed with attitude
                                      or time (a magnet, iron or current nearby); check both, as compasscal's
                                      message says */
    CC_REFUSE_BAD_CONFIG,          /* field_strength not a positive number, or dip_deg a number outside
                                      +-CC_MAX_GIVEN_DIP_DEG: set them before cc_cal_init */
    CC_REFUSE_ACCEL_UNITS,         /* readings came with an accelerometer, but fewer than CC_CAL_MIN_AT_GRAVITY of
                                      them had |accel| within 5 % of config.gravity: its units are not gravity's
                                      (set gravity to 1 for g, 0 for no gate) and the mounting check would not run */
    CC_REFUSE_FIELD_NOT_STEADY     /* the kept samples disagree with the fit beyond the sensor's noise (a field
                                      that changed during collection: a magnet, iron or a current nearby) and
                                      what that costs (structure_heading_deg, beyond_noise_heading_deg), added to
                                      the parameters' predicted heading error, takes it above
                                      max_heading_error_deg, which the parameters alone were not */
};
/* compasscal.pipeline.assumed_dip.DIP_SPAN_DEG's upper end (DEFAULT_DIP_DEG 60 + 15): where the dip is neither
 * measured (accelerometer) nor given (config.dip_deg), the prediction is stated and judged at the dip that makes it
 * worst over the 45-75 deg compasscal assumes (heading sees the horizontal field F cos(dip); at 60 it predicted 1.84x
 * too little for a site at 75), so the refusal rests on no chosen dip inside the span */
#define CC_ASSUMED_DIP_DEG 75.0f
/* compasscal.pipeline.assumed_dip.MAX_GIVEN_DIP_DEG: the largest |config.dip_deg| (deg); nearer a magnetic pole the
 * horizontal field is below the World Magnetic Model's compass caution limit, 6000 nT of a ~60000 nT polar field
 * (cos dip = 0.1), and heading is undefined at the pole itself: refused, CC_REFUSE_BAD_CONFIG */
#define CC_MAX_GIVEN_DIP_DEG 84.2608295f
/* where prediction_dip_deg comes from, as compasscal's dip_source */
enum cc_dip_source { CC_DIP_ASSUMED = 0, CC_DIP_GIVEN = 1, CC_DIP_MEASURED = 2 };
#define CC_CAL_MIN_SAMPLES 150     /* readings offered: compasscal's 'full' needs 150 */
#define CC_CAL_MIN_DISTINCT 50     /* distinct directions kept (the rest is averaged into them) */
#define CC_CAL_MIN_AT_GRAVITY 0.1f /* share of the readings with an accelerometer that must be at rest (|a| ~ g) */
/* compasscal.pipeline.consistency.MODEL_MISFIT_LIMIT_RAD: the largest field scatter (relative RMS of |b| - F) and
 * dip scatter (rad) a fit may leave, 10 % of F or 5.7 deg (compasscal's argument: a magnetometer's noise is below
 * ~1 % of Earth's field, its tuning recordings' accepted fits leave at most 3.2 % and 1.8 deg); the defaults of
 * max_residual_pct and max_dip_scatter_deg */
#define CC_MODEL_MISFIT_LIMIT 0.1f
/* compasscal.pipeline.consistency.RESIDUAL_IN_PREDICTION_RATIO: a residual whose variance is this many times the
 * sensor noise's is a field the model misses (compasscal set it on its tuning recordings, whose accepted fits
 * leave 2.5-5.5x); its cost beyond_noise_heading_deg then enters the predicted heading error */
#define CC_RESIDUAL_IN_PREDICTION_RATIO 20.0f
/* the noise floor: |second difference| of consecutive readings per axis, in bins of 2^(1/4) from F 2^-16 */
#define CC_NOISE_BINS 64
#define CC_NOISE_BINS_PER_OCTAVE 4
#define CC_NOISE_LOWEST_OCTAVE (-16)

typedef struct {
    float field_strength;          /* expected |b| in the stream's units (the model's total field); > 0 */
    float uT_per_unit;             /* unit of the stream in uT (0.1 for mGauss, 100 for gauss); 0: counts */
    float max_residual_pct;        /* refuse above this RMS radial residual per reading (% of F); default 10
                                      (100 CC_MODEL_MISFIT_LIMIT) */
    float max_heading_error_deg;   /* refuse above this predicted 1-sigma heading error; default 3.0 (compasscal) */
    float max_dip_scatter_deg;     /* refuse a mounting whose robust dip std exceeds this (accel given); default
                                      5.73 (CC_MODEL_MISFIT_LIMIT rad) */
    float dip_deg;                 /* the site's dip, given (deg: the field model's inclination, cc_geomag_result's
                                      inclination_deg), as compasscal's --dip-deg: where no accelerometer measures
                                      the dip the prediction is stated and judged at |dip_deg|. Default NAN, not
                                      given: stated and judged at CC_ASSUMED_DIP_DEG, as compasscal's. With an
                                      accelerometer (>= 100 readings at rest) the measured dip is used, as
                                      compasscal's (prediction_dip_deg, prediction_dip_source). A finite value
                                      beyond +-CC_MAX_GIVEN_DIP_DEG (84.3: near a magnetic pole heading is
                                      undefined) or an infinite one is refused, CC_REFUSE_BAD_CONFIG */
    uint32_t fit_after_samples;    /* with a full buffer, fit once this many samples were offered; default 3 N */
    float gravity;                 /* |accel| at rest in the accelerometer's units (default 9.80665 m/s^2); a
                                      reading more than 5 % off accelerates and is not used for the mounting
                                      check (its magnetometer part still is); 0: no gate */
} cc_cal_config;

typedef struct {
    /* configuration (cc_cal_init) */
    cc_cal_config config;
    /* state */
    int state;                     /* enum cc_cal_state */
    int refusal;                   /* enum cc_cal_refusal when REFUSED */
    int count;                     /* samples kept */
    uint32_t seen;                 /* samples offered */
    float mag[CC_CAL_SAMPLES][3];  /* raw readings kept */
    /* mean gravity direction of each kept sample's readings (-accel / |accel|) x 32767; 0 0 0 when none was given:
     * 6 bytes instead of 12, its component along the field is all the mounting check needs */
    int16_t down[CC_CAL_SAMPLES][3];
    uint16_t weight[CC_CAL_SAMPLES]; /* readings averaged into each kept sample (the fit weights by it) */
    /* noise floor (compasscal.pipeline.consistency.noise_floor): the robust spread of second differences
     * m[k+1] - 2 m[k] + m[k-1] of the readings in the order offered, from a histogram of their size per axis */
    float previous[2][3];          /* the two readings before the newest */
    uint8_t noise_hist[3][CC_NOISE_BINS]; /* counts (all halved when one reaches 255: the median is kept) */
    uint32_t noise_count;          /* second differences seen */
    float spacing2;                /* squared spacing of kept samples (stream units^2): (2 F sin(theta/2))^2 at
                                      first, x 1.5625 each time the full buffer makes room for a new direction */
    uint32_t widened;              /* times the full buffer widened the spacing */
    uint32_t accel_seen;           /* readings offered with a finite, non-zero accelerometer reading */
    uint32_t accel_at_gravity;     /* ... whose |accel| was within 5 % of config.gravity (used for the mounting) */
    /* What averaging into a kept sample hides (a field that changed between the visits of one direction): each
     * merge of a group of readings (a visit: consecutive readings into one sample; or a sample merged into another
     * when the spacing widens) into a sample of n readings adds the group's difference d from the sample's mean
     * with weight a = n k / (n + k) (Chan's pooled second moment). The fit's radial residual changes by
     * y^T M d / F^2 (M = W^T W, y = the midpoint of the two means - o: |W (x + d - o)|^2 - |W (x - o)|^2 is
     * exactly 2 y^T M d, only |W y| is taken as F; at the merged mean instead the error grew with d^2 and, where
     * long recordings widen the spacing, overstated a steady field's scatter 18x), known only after the fit, so
     * the sums are kept in a form it evaluates for any o and W: with z = midpoint - within_ref and s = sym(z d^T) (6:
     * the order of cc_sym), (y^T M d)^2 needs sum a s s^T, sum a s d^T and sum a d d^T. 212 bytes with the open
     * visit, not a float per kept sample (1,200 bytes, beyond the 8 KB budget): so the scatter is weighted by
     * readings, not by coverage cell as compasscal's windows are */
    float within_ref[3];           /* the first reading offered: |z| <= the sphere's diameter whatever the offset */
    float within_ss[21];           /* sum a s s^T, upper triangle row by row */
    float within_sd[6][3];         /* sum a s d^T */
    float within_dd[6];            /* sum a d d^T, in cc_sym's order */
    uint32_t within_merges;        /* merges counted: each adds one reading's noise variance in expectation */
    float visit_sum[3];            /* the open visit: sum of (reading - its sample's mean before the visit) */
    int16_t visit_sample;          /* the sample it merges into (-1: none) */
    uint16_t visit_count;          /* its readings */
    /* result */
    float offset[3];
    float matrix[3][3];            /* symmetric W, |W (m - o)| = field_strength */
    float fitness_rms;             /* RMS radial residual per reading, stream units: the kept samples' residuals
                                      weighted by their readings, plus the noise about each sample's mean */
    float fitness_pct;             /* the same in % of F */
    float coverage_pct;            /* calibrated directions: share of the 100 cells hit */
    float offset_std[3];           /* 1-sigma from the fit covariance */
    float heading_error_deg;       /* predicted 1-sigma heading error, worst over yaw, level (parameter covariance;
                                      with structure_heading_deg and, beyond CC_RESIDUAL_IN_PREDICTION_RATIO,
                                      beyond_noise_heading_deg added in quadrature, as compasscal predicts) */
    float heading_error_tilt30_deg; /* the same at 30 deg tilt (compasscal's "level" and "tilt30") */
    float dip_std_deg;             /* accelerometer given (>= 100 readings at rest): robust std of the measured dip
                                      over the readings at rest (1.4826 x median absolute deviation, as compasscal's
                                      check_model; a rest holding half the readings sets it near 0, see
                                      cc_dip_check); else -1 */
    float dip_mean_deg;            /* the measured dip's mean over the readings */
    float prediction_dip_deg;      /* the dip the predicted heading error is stated and judged at: the readings'
                                      median measured dip (accelerometer, >= 100 readings at rest), else
                                      |config.dip_deg| where given, else CC_ASSUMED_DIP_DEG */
    int prediction_dip_source;     /* where it comes from: enum cc_dip_source (compasscal's dip_source) */
    float noise_floor;             /* calibrated sensor noise per axis (stream units) from the second differences,
                                      as compasscal's; -1 when fewer than 10 were seen */
    float residual_to_noise_ratio; /* (per-reading RMS radial residual / noise_floor)^2, estimated from the kept
                                      samples' residuals and weights: ~1 in a steady field (less where motion
                                      between readings adds to the noise floor); -1 unknown */
    float beyond_noise_heading_deg; /* its cost, sqrt(2) sqrt(ratio - 1) noise_floor / F rad, in the predicted
                                      heading error when the ratio exceeds CC_RESIDUAL_IN_PREDICTION_RATIO */
    float structure_heading_deg;   /* the kept samples' radial residual beyond their noise, RMS over directions,
                                      plus the scatter of the visits merged into them, as heading error
                                      (compasscal's "residual structure"): in the prediction */
    float within_structure;        /* that scatter: the radial residual's variance per reading (rho = |b| / F - 1)
                                      between visits of one kept sample, less one reading's white noise per merge
                                      (the noise floor, or wr2 / (n - 9) where lower: motion inflates the floor);
                                      may be below 0 by the noise's own scatter, and enters structure_heading_deg
                                      only where positive; 0 without a noise floor */
    float heading_error_from_parameters_deg;        /* the predicted heading error's parameter part, level */
    float heading_error_tilt30_from_parameters_deg; /* and at 30 deg tilt */
    int iterations;
} cc_calibrator;

void cc_cal_default_config(cc_cal_config *config, float field_strength, float uT_per_unit);
void cc_cal_init(cc_calibrator *cal, const cc_cal_config *config);
/* Offer one raw reading, mag in the stream's units, accel (may be NULL) in the units of config.gravity (m/s^2 by
 * default; set gravity to 1 for an accelerometer in g). A reading within the spacing of a kept sample (at first
 * 2 F sin(theta/2), ArduPilot accept_sample, theta = 6.3 deg for 300 samples) is averaged into the nearest one
 * (its weight grows; its gravity direction is averaged with the same weights, so the dip check reads the field and
 * gravity of the same readings; an all-zero accel is no accel reading); a farther one becomes a new
 * sample, and when the buffer is full the spacing widens by 1.25 and kept samples now closer than it are merged
 * to make room. So no reading is averaged with one farther than the spacing and none is thrown away (unless one
 * place already holds 65535). Returns the state; once the buffer has filled and fit_after_samples were offered
 * the fit runs (FITTING -> GOOD / REFUSED) inside this call. */
int cc_cal_add(cc_calibrator *cal, const float mag[3], const float accel[3]);
/* Fit what has been kept now (the user ends collection early). Returns the state. */
int cc_cal_finish(cc_calibrator *cal);
/* The result as a calibration (valid when state is GOOD). */
void cc_cal_result(const cc_calibrator *cal, cc_calibration *out);
const char *cc_cal_state_name(int state);
const char *cc_cal_refusal_name(int refusal);

/* --------------------------------------------------------------------------------- streaming lines */
/* Lines that `compasscal live` reads: a sample "mx=.. my=.. mz=.. ax=.. ay=.. az=.." (key=value, as
 * compasscal.live.lines parses them) and status lines starting with '#', which the live parser skips. Writes at
 * most `size` bytes including the terminating NUL; returns the length. Numbers with `digits` decimals. */
int cc_format_sample(char *buf, int size, const float mag[3], const float accel[3], int digits);
int cc_format_status(char *buf, int size, const cc_calibrator *cal);
/* A float as text with `digits` decimals, no printf (portable to printf-less targets). Returns the length. */
int cc_format_float(char *buf, int size, float value, int digits);

#ifdef __cplusplus
}
#endif
#endif /* CC_RUNTIME_H */
