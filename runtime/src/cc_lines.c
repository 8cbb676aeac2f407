/* Text lines for `compasscal live`: key=value samples and '#' status lines (skipped by its parser), formatted
 * without printf so that targets without float printf (newlib-nano, AVR) can use them. */
#include <math.h>
#include "compasscal_rt.h"

/* append text to buf[*len] while room remains (always leaves the NUL) */
static void cc_put(char *buf, int size, int *len, const char *text)
{
    while (*text != '\0') {
        if (*len + 1 < size) {
            buf[*len] = *text;
        }
        (*len)++;
        text++;
    }
    if (size > 0) {
        buf[*len < size ? *len : size - 1] = '\0';
    }
}

static void cc_put_uint(char *buf, int size, int *len, unsigned long value)
{
    char digits[24];
    int n = 0;
    do {
        digits[n++] = (char)('0' + (int)(value % 10UL));
        value /= 10UL;
    } while (value != 0UL && n < 23);
    while (n > 0) {
        char one[2];
        one[0] = digits[--n];
        one[1] = '\0';
        cc_put(buf, size, len, one);
    }
}

int cc_format_float(char *buf, int size, float value, int digits)
{
    int len = 0, i;
    unsigned long scale = 1UL, whole, frac;
    float rounded;
    if (size > 0) {
        buf[0] = '\0';
    }
    if (value != value) {
        cc_put(buf, size, &len, "nan");
        return len;
    }
    if (digits < 0) {
        digits = 0;
    }
    if (digits > 6) {
        digits = 6;
    }
    for (i = 0; i < digits; ++i) {
        scale *= 10UL;
    }
    if (value < 0.0f) {
        cc_put(buf, size, &len, "-");
        value = -value;
    }
    if (value - value != 0.0f) {
        cc_put(buf, size, &len, "inf");
        return len;
    }
    if (!(value < 4.0e9f / (float)scale)) { /* too large for the integer path: mantissa e exponent (2 digits) */
        int exponent = 0;
        char mantissa[24], tail[4];
        while (value >= 10.0f) {
            value *= 0.1f;
            exponent++;
        }
        cc_format_float(mantissa, (int)sizeof(mantissa), value, digits);
        cc_put(buf, size, &len, mantissa);
        tail[0] = 'e';
        tail[1] = (char)('0' + exponent / 10);
        tail[2] = (char)('0' + exponent % 10);
        tail[3] = '\0';
        cc_put(buf, size, &len, tail);
        return len;
    }
    rounded = floorf(value * (float)scale + 0.5f);
    whole = (unsigned long)(rounded / (float)scale);
    frac = (unsigned long)(rounded - (float)whole * (float)scale);
    if (frac >= scale) { /* float rounding of the split */
        whole += 1UL;
        frac -= scale;
    }
    cc_put_uint(buf, size, &len, whole);
    if (digits > 0) {
        unsigned long div = scale / 10UL;
        cc_put(buf, size, &len, ".");
        while (div > 0UL) {
            char one[2];
            one[0] = (char)('0' + (int)((frac / div) % 10UL));
            one[1] = '\0';
            cc_put(buf, size, &len, one);
            div /= 10UL;
        }
    }
    return len;
}

static void cc_put_float(char *buf, int size, int *len, float value, int digits)
{
    char number[32];
    cc_format_float(number, (int)sizeof(number), value, digits);
    cc_put(buf, size, len, number);
}

int cc_format_sample(char *buf, int size, const float mag[3], const float accel[3], int digits)
{
    static const char *const mag_keys[3] = {"mx=", " my=", " mz="};
    static const char *const accel_keys[3] = {" ax=", " ay=", " az="};
    int len = 0, k;
    if (size > 0) {
        buf[0] = '\0';
    }
    for (k = 0; k < 3; ++k) {
        cc_put(buf, size, &len, mag_keys[k]);
        cc_put_float(buf, size, &len, mag[k], digits);
    }
    if (accel != 0) {
        for (k = 0; k < 3; ++k) {
            cc_put(buf, size, &len, accel_keys[k]);
            cc_put_float(buf, size, &len, accel[k], digits);
        }
    }
    return len;
}

int cc_format_status(char *buf, int size, const cc_calibrator *cal)
{
    int len = 0, k;
    if (size > 0) {
        buf[0] = '\0';
    }
    cc_put(buf, size, &len, "# compasscal-rt state=");
    cc_put(buf, size, &len, cc_cal_state_name(cal->state));
    if (cal->state == CC_CAL_REFUSED) {
        cc_put(buf, size, &len, " reason=");
        cc_put(buf, size, &len, cc_cal_refusal_name(cal->refusal));
    }
    cc_put(buf, size, &len, " kept=");
    cc_put_uint(buf, size, &len, (unsigned long)cal->count);
    cc_put(buf, size, &len, " seen=");
    cc_put_uint(buf, size, &len, (unsigned long)cal->seen);
    if (cal->state == CC_CAL_GOOD || cal->state == CC_CAL_REFUSED) {
        cc_put(buf, size, &len, " coverage_pct=");
        cc_put_float(buf, size, &len, cal->coverage_pct, 1);
        cc_put(buf, size, &len, " fitness_pct=");
        cc_put_float(buf, size, &len, cal->fitness_pct, 3);
        if (cal->residual_to_noise_ratio >= 0.0f) { /* (residual / noise)^2: ~1 in a steady field */
            cc_put(buf, size, &len, " noise_ratio=");
            cc_put_float(buf, size, &len, cal->residual_to_noise_ratio, 2);
        }
        cc_put(buf, size, &len, " heading_error_deg=");
        cc_put_float(buf, size, &len, cal->heading_error_deg, 3);
        { /* the dip it is stated at, and whence (compasscal's dip_source): assumed is the span's upper end */
            static const char *const sources[3] = {" dip=assumed", " dip=given", " dip=measured"};
            /* a given dip refused (bad_config): the value given, not the assumed one nothing was stated at */
            int bad = fabsf(cal->config.dip_deg) > CC_MAX_GIVEN_DIP_DEG;
            cc_put(buf, size, &len, " dip_deg=");
            cc_put_float(buf, size, &len, bad ? cal->config.dip_deg : cal->prediction_dip_deg, 1);
            cc_put(buf, size, &len, bad ? " dip=bad" : sources[cal->prediction_dip_source]);
            if (bad) { /* what is accepted: |dip_deg| up to CC_MAX_GIVEN_DIP_DEG, not the +-90 of a dip */
                cc_put(buf, size, &len, " max_abs_dip_deg=");
                cc_put_float(buf, size, &len, CC_MAX_GIVEN_DIP_DEG, 2);
            }
        }
        for (k = 0; k < 3; ++k) {
            static const char *const keys[3] = {" ox=", " oy=", " oz="};
            cc_put(buf, size, &len, keys[k]);
            cc_put_float(buf, size, &len, cal->offset[k], 4);
        }
    }
    return len;
}
