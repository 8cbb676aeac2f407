/* The calibrator's noise floor and residual checks (cc_noise.c), used by cc_calib.c: not the public API. */
#ifndef CC_NOISE_H
#define CC_NOISE_H
#include "compasscal_rt.h"

/* count the second difference the reading completes (call once per finite reading offered, after seen++) */
void cc_noise_add(cc_calibrator *cal, const float mag[3]);
/* noise std per raw axis (stream units) from the histograms; 0 when fewer than 10 second differences */
int cc_noise_axes(const cc_calibrator *cal, float sigma[3]);

/* the coverage cell (0..99) of direction v, -1 for zero (cc_judge.c) */
int cc_cell_of(const float v[3]);
/* after the fit: sum a (y^T M d)^2 / F^4 of the within-sample sums (compasscal_rt.h), cc_residual_checks'
 * argument (called apart, so that its frame is not on the fit's deepest stack path) */
float cc_within_sum(const cc_calibrator *cal);
/* after the fit (and cc_dip_check, whose dip it uses): noise_floor, residual_to_noise_ratio,
 * beyond_noise_heading_deg, within_structure, structure_heading_deg; returns the factor that makes the fit's
 * per-sample variance sum w r^2 / (n - 9) the per-reading one compasscal's covariance uses, widened for correlation
 * (1 when unknown) */
float cc_residual_checks(cc_calibrator *cal, float within_sum);

#endif
