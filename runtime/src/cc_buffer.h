/* Shared by the calibrator's buffer (cc_buffer.c) and its fit (cc_calib.c): not the public API. */
#ifndef CC_BUFFER_H
#define CC_BUFFER_H
#include "compasscal_rt.h"

/* 1 when all three components are finite */
int cc_isfinite3(const float v[3]);
/* end the open visit: its scatter about its sample's mean into the within-sample sums (before the fit) */
void cc_visit_close(cc_calibrator *cal);
/* fit the kept samples and judge the result: state GOOD or REFUSED (cc_calib.c); returns 1 when good */
int cc_fit(cc_calibrator *cal);

#endif
