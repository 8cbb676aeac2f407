/* Test-vector runner: reads one command per line, prints the runtime's answers (tests/runtime, benchmarks).
 * Host build: commands from stdin. Emulator build (-DCC_EMBEDDED_SCRIPT): from cc_script[], generated. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <math.h>
#include "compasscal_rt.h"
#include "cc_fit.h"

#ifdef CC_EMBEDDED_SCRIPT
double cc_target_seconds(void); /* the target's own clock (runtime/test/m4/startup.c) */
static double seconds(void)
{
    return cc_target_seconds();
}
#else
static double seconds(void)
{
    return (double)clock() / (double)CLOCKS_PER_SEC;
}
#endif

#ifdef CC_EMBEDDED_SCRIPT
/* A painted stack, on the target only: "paint" fills CC_PAINT_WORDS words from CC_PAINT_GAP bytes below run_line's
 * stack pointer down with a pattern (below the painting function's own frame), "stackused" prints how far below
 * that stack pointer the deepest word no longer holding it lies: the stack the commands between used (SysTick's
 * exception frames included), measured, against the static bound of the call graph. */
#include <stdint.h>
#define CC_PAINT_WORDS 4096L
#define CC_PAINT_GAP 128U
#define CC_PAINT_WORD 0xA5C3E10FUL
static uintptr_t g_paint_sp;
static uintptr_t stack_pointer(void)
{
    uintptr_t sp;
    __asm volatile("mov %0, sp" : "=r"(sp));
    return sp;
}
static volatile uint32_t *paint_region(void)
{
    return (volatile uint32_t *)((g_paint_sp - CC_PAINT_GAP) & ~(uintptr_t)3U) - CC_PAINT_WORDS;
}
static void __attribute__((noinline)) paint_stack(uintptr_t sp)
{
    volatile uint32_t *low;
    long i;
    g_paint_sp = sp;
    low = paint_region();
    for (i = 0; i < CC_PAINT_WORDS; ++i) {
        low[i] = (uint32_t)CC_PAINT_WORD;
    }
}
static unsigned long stack_used(void)
{
    volatile uint32_t *low = paint_region();
    long i = 0;
    while (i < CC_PAINT_WORDS && low[i] == (uint32_t)CC_PAINT_WORD) {
        i++;
    }
    return (unsigned long)(g_paint_sp - (uintptr_t)(low + i));
}
#endif

static cc_calibration g_cal;
static cc_calibrator g_fit;
static cc_calibrator g_copy;

/* time of the fit of the current buffer, repeated n times on a copy */
static void bench_fit(long n)
{
    double t0 = seconds(), dt;
    long i;
    for (i = 0; i < n; ++i) {
        g_copy = g_fit;
        g_copy.state = CC_CAL_COLLECTING;
        cc_cal_finish(&g_copy);
    }
    dt = seconds() - t0;
    printf("bench fit %ld %.6g %s\n", n, dt, cc_cal_state_name(g_copy.state));
}

/* A long stream generated on the target (the emulated M4 holds no million-line script): K field directions
 * 360/K deg apart on the horizon, F long, read in turn; each one's gravity direction turns from 0.3 rad to 1.3 rad
 * off body z over the stream, at azimuth 0.7 k rad: reading i is direction k = i mod K at progress f =
 * (i / K) / (N / K). Each direction stays one kept sample; "buffer" then prints its gravity mean. */
static void gravity_stream(long K, long N, float F)
{
    long i;
    for (i = 0; i < N; ++i) {
        long k = i % K;
        float f = (float)(i / K) / (float)(N / K), az = 2.0f * 3.14159265f * (float)k / (float)K;
        float phi = 0.3f + f, psi = 0.7f * (float)k, mag[3], accel[3];
        mag[0] = F * cosf(az);
        mag[1] = F * sinf(az);
        mag[2] = 0.0f;
        accel[0] = -9.80665f * sinf(phi) * cosf(psi);
        accel[1] = -9.80665f * sinf(phi) * sinf(psi);
        accel[2] = -9.80665f * cosf(phi);
        cc_cal_add(&g_fit, mag, accel);
    }
    printf("gravity %ld %ld %lu\n", K, N, (unsigned long)g_fit.seen);
}

/* A fixed gravity direction for each of K samples (the field directions of gravity_stream), N readings in turn,
 * each accelerometer axis off by a uniform +-noise (in g, xorshift32): mode 0 a device lying flat (gravity on body
 * +-z, the int16 mean's edge), mode 1 two axes at +-0.62 and one at +-0.48 (about +-20,300 and +-15,700 counts),
 * the signs from sample k's bits. Per sample it prints the float64 mean of the gravity directions offered (in
 * counts, as cc_cal_add scales them), their range, and the range of the int16 mean over the stream. */
#define GFIX_K 20
static double g_gsum[GFIX_K][3];
static float g_glo[GFIX_K][3], g_ghi[GFIX_K][3];
static int g_dlo[GFIX_K][3], g_dhi[GFIX_K][3];
static void gravity_fixed(long K, long N, float F, float noise, int mode)
{
    unsigned long x = 2463534242UL;
    long i;
    int j;
    for (i = 0; i < N; ++i) {
        int k = (int)(i % K);
        float az = 2.0f * 3.14159265f * (float)k / (float)K, mag[3], dir[3], accel[3], n;
        mag[0] = F * cosf(az);
        mag[1] = F * sinf(az);
        mag[2] = 0.0f;
        for (j = 0; j < 3; ++j) {
            float s = (k >> j) & 1 ? -1.0f : 1.0f, e;
            dir[j] = mode == 0 ? (j == 2 ? (k & 1 ? -1.0f : 1.0f) : 0.0f) : s * (j == 2 ? 0.4808f : 0.62f);
            x ^= (x << 13) & 0xffffffffUL;
            x ^= x >> 17;
            x ^= (x << 5) & 0xffffffffUL;
            e = ((float)(x >> 8) * (1.0f / 8388608.0f) - 1.0f) * noise;
            accel[j] = -9.80665f * (dir[j] + e);
        }
        cc_cal_add(&g_fit, mag, accel);
        n = sqrtf(accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]);
        for (j = 0; j < 3; ++j) {
            float d = -accel[j] / n * 32767.0f;
            int dn = k < g_fit.count ? g_fit.down[k][j] : 0;
            g_gsum[k][j] += (double)d;
            g_glo[k][j] = i < K || d < g_glo[k][j] ? d : g_glo[k][j];
            g_ghi[k][j] = i < K || d > g_ghi[k][j] ? d : g_ghi[k][j];
            g_dlo[k][j] = i < K || dn < g_dlo[k][j] ? dn : g_dlo[k][j];
            g_dhi[k][j] = i < K || dn > g_dhi[k][j] ? dn : g_dhi[k][j];
        }
    }
    for (j = 0; j < K; ++j) {
        long m = N / K + (j < N % K);
        printf("gfix %d %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %d %d %d %d %d %d\n", j, g_gsum[j][0] / (double)m,
               g_gsum[j][1] / (double)m, g_gsum[j][2] / (double)m, (double)g_glo[j][0], (double)g_glo[j][1],
               (double)g_glo[j][2], (double)g_ghi[j][0], (double)g_ghi[j][1], (double)g_ghi[j][2], g_dlo[j][0],
               g_dlo[j][1], g_dlo[j][2], g_dhi[j][0], g_dhi[j][1], g_dhi[j][2]);
    }
}

static const cc_geomag_model *model_named(const char *name)
{
    if (strcmp(name, "wmm2025") == 0) {
        return &cc_wmm2025;
    }
#ifdef CC_RUNNER_IGRF
    if (strcmp(name, "igrf14") == 0) {
        return &cc_igrf14;
    }
#endif
    return 0;
}

static void print_floats(const float *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        printf(i ? " %.9g" : "%.9g", (double)v[i]);
    }
}


static void bench(const char *what, long n)
{
    volatile float sink = 0.0f;
    float raw[3] = {12.0f, -30.0f, 41.0f}, out[3], acc[3] = {0.3f, -0.2f, -9.7f};
    cc_heading h;
    cc_geomag_result r;
    /* the operation is chosen once, outside the timed loop */
    int mode = strcmp(what, "apply") == 0 ? 1 : strcmp(what, "heading") == 0 ? 2 : strcmp(what, "field") == 0 ? 3 : 0;
    double t0 = seconds(), dt;
    long i;
    for (i = 0; i < n; ++i) {
        raw[0] = 12.0f + (float)(i & 63) * 0.01f;
        if (mode == 1) {
            cc_apply(&g_cal, raw, 1.0f, out);
            sink += out[0];
        } else if (mode == 2) {
            cc_heading_from_accel(raw, acc, &h);
            sink += h.heading_deg;
        } else if (mode == 3) {
            cc_geomag_field(&cc_wmm2025, 40.0f + (float)(i & 63) * 0.5f, -105.0f + (float)(i & 31), 0.2f, 2026.5f,
                            0, &r);
            sink += r.declination_deg;
        }
    }
    dt = seconds() - t0;
    printf("bench %s %ld %.6g\n", what, n, dt);
    (void)sink;
}

static void run_line(char *line)
{
    char cmd[16], name[16];
    float v[24];
    int k;
    if (sscanf(line, "%15s", cmd) != 1) {
        return;
    }
    if (strcmp(cmd, "cal") == 0) {
        /* cal ox oy oz w00..w22 cx cy cz signal F level tilt30 */
        int sig = 0;
        k = sscanf(line, "cal %f %f %f %f %f %f %f %f %f %f %f %f %f %f %f %d %f %f %f", &v[0], &v[1], &v[2],
                   &v[3], &v[4], &v[5], &v[6], &v[7], &v[8], &v[9], &v[10], &v[11], &v[12], &v[13], &v[14], &sig,
                   &v[15], &v[16], &v[17]);
        if (k == 19) {
            int i, j;
            for (i = 0; i < 3; ++i) {
                g_cal.offset[i] = v[i];
                g_cal.interference_coefficients[i] = v[12 + i];
                for (j = 0; j < 3; ++j) {
                    g_cal.matrix[i][j] = v[3 + 3 * i + j];
                }
            }
            g_cal.interference_signal = sig;
            g_cal.field_strength = v[15];
            g_cal.predicted_heading_error_level_deg = v[16];
            g_cal.predicted_heading_error_tilt30_deg = v[17];
        }
    } else if (strcmp(cmd, "apply") == 0) {
        float out[3];
        if (sscanf(line, "apply %f %f %f %f", &v[0], &v[1], &v[2], &v[3]) == 4) {
            cc_apply(&g_cal, v, v[3], out);
            print_floats(out, 3);
            printf("\n");
        }
    } else if (strcmp(cmd, "head") == 0 || strcmp(cmd, "headpr") == 0) {
        cc_heading h;
        int n = sscanf(line + strlen(cmd), "%f %f %f %f %f %f", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5]);
        if (cmd[4] == 'p' && n == 5) {
            cc_heading_from_pitch_roll(v, v[3], v[4], &h);
        } else if (n == 6) {
            cc_heading_from_accel(v, v + 3, &h);
        } else {
            return;
        }
        v[6] = h.heading_deg;
        v[7] = h.pitch_deg;
        v[8] = h.roll_deg;
        v[9] = h.dip_deg;
        v[10] = cc_tilt_deg(h.pitch_deg, h.roll_deg);
        v[11] = cc_calibration_heading_error_deg(&g_cal, v[10]);
        print_floats(v + 6, 6);
        printf(" %.9g %.9g %.9g %d\n", (double)h.field_level[0], (double)h.field_level[1], (double)h.field_level[2],
               h.flags);
    } else if (strcmp(cmd, "true") == 0) {
        if (sscanf(line, "true %f %f %f %f", &v[0], &v[1], &v[2], &v[3]) == 4) {
            printf("%.9g %.9g\n", (double)cc_true_heading_deg(v[0], v[1]),
                   (double)cc_true_heading_uncertainty_deg(v[2], v[3]));
        }
    } else if (strcmp(cmd, "field") == 0) {
        cc_geomag_result r;
        int allow = 0, status;
        if (sscanf(line, "field %15s %f %f %f %f %d", name, &v[0], &v[1], &v[2], &v[3], &allow) == 6) {
            status = cc_geomag_field(model_named(name), v[0], v[1], v[2], v[3], allow, &r);
            printf("%d", status);
            if (status >= 0) {
                printf(" %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %d", (double)r.north_nT, (double)r.east_nT,
                       (double)r.down_nT, (double)r.horizontal_nT, (double)r.total_nT, (double)r.declination_deg,
                       (double)r.inclination_deg, (double)r.declination_uncertainty_deg,
                       (double)r.inclination_uncertainty_deg, r.zone);
            }
            printf("\n");
        }
    } else if (strcmp(cmd, "year") == 0) {
        int y, m, d;
        if (sscanf(line, "year %d %d %d", &y, &m, &d) == 3) {
            printf("%.9g\n", (double)cc_decimal_year(y, m, d));
        }
    } else if (strcmp(cmd, "sincos") == 0) { /* cc_sincos of one float: sin cos */
        float sv, cv;
        if (sscanf(line, "sincos %f", &v[0]) == 1) {
            cc_sincos(v[0], &sv, &cv);
            printf("%.9g %.9g\n", (double)sv, (double)cv);
        }
    } else if (strcmp(cmd, "calinit") == 0) {
        cc_cal_config config;
        if (sscanf(line, "calinit %f %f", &v[0], &v[1]) == 2) {
            cc_cal_default_config(&config, v[0], v[1]);
            k = sscanf(line, "calinit %f %f %f %f %f %f %f %f", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &v[6],
                       &v[7]);
            if (k >= 6) {
                config.max_residual_pct = v[2];
                config.max_heading_error_deg = v[3];
                config.max_dip_scatter_deg = v[4];
                config.dip_deg = v[5];
            }
            if (k >= 7) {
                config.fit_after_samples = (uint32_t)v[6];
            }
            if (k >= 8) {
                config.gravity = v[7];
            }
            cc_cal_init(&g_fit, &config);
        }
    } else if (strcmp(cmd, "s") == 0) { /* sample, short: the most frequent line */
        int n = sscanf(line, "s %f %f %f %f %f %f", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5]);
        if (n == 3 || n == 6) {
            cc_cal_add(&g_fit, v, n == 6 ? v + 3 : 0);
        }
    } else if (strcmp(cmd, "gravity") == 0) {
        long K = 0, N = 0;
        if (sscanf(line, "gravity %ld %ld %f", &K, &N, &v[0]) == 3 && K > 0 && N >= K) {
            gravity_stream(K, N, v[0]);
        }
    } else if (strcmp(cmd, "gravityfix") == 0) {
        long K = 0, N = 0;
        int mode = 0;
        if (sscanf(line, "gravityfix %ld %ld %f %f %d", &K, &N, &v[0], &v[1], &mode) == 5 && K > 0 &&
            K <= GFIX_K && N >= K) {
            gravity_fixed(K, N, v[0], v[1], mode);
        }
    } else if (strcmp(cmd, "finish") == 0) {
        double t0 = seconds();
        int i;
        cc_cal_finish(&g_fit);
        printf("fit %s %s %d %lu %d %.6g\n", cc_cal_state_name(g_fit.state), cc_cal_refusal_name(g_fit.refusal),
               g_fit.count, (unsigned long)g_fit.seen, g_fit.iterations, seconds() - t0);
        print_floats(g_fit.offset, 3);
        printf(" ");
        for (i = 0; i < 3; ++i) {
            print_floats(g_fit.matrix[i], 3);
            printf(" ");
        }
        v[0] = g_fit.fitness_rms;
        v[1] = g_fit.fitness_pct;
        v[2] = g_fit.coverage_pct;
        v[3] = g_fit.heading_error_deg;
        v[4] = g_fit.dip_std_deg;
        v[5] = g_fit.dip_mean_deg;
        print_floats(v, 6);
        printf(" ");
        print_floats(g_fit.offset_std, 3);
        printf(" %.9g %.9g %.9g %.9g %.9g %.9g %.9g %.9g %d\n", (double)g_fit.heading_error_tilt30_deg,
               (double)g_fit.residual_to_noise_ratio, (double)g_fit.noise_floor,
               (double)g_fit.beyond_noise_heading_deg, (double)g_fit.structure_heading_deg,
               (double)g_fit.heading_error_from_parameters_deg, (double)g_fit.heading_error_tilt30_from_parameters_deg,
               (double)g_fit.prediction_dip_deg, g_fit.prediction_dip_source);
        printf("spacing %.9g accel %lu %lu\n", (double)sqrtf(g_fit.spacing2), (unsigned long)g_fit.accel_seen,
               (unsigned long)g_fit.accel_at_gravity);
    } else if (strcmp(cmd, "buffer") == 0) {
        int i;
        for (i = 0; i < g_fit.count; ++i) {
            print_floats(g_fit.mag[i], 3);
            printf(" %u %d %d %d\n", (unsigned)g_fit.weight[i], g_fit.down[i][0], g_fit.down[i][1], g_fit.down[i][2]);
        }
        printf("end\n");
    } else if (strcmp(cmd, "within") == 0) { /* the within-sample sums: ref ss sd dd merges within_structure */
        int i;
        print_floats(g_fit.within_ref, 3);
        printf(" ");
        print_floats(g_fit.within_ss, 21);
        printf(" ");
        for (i = 0; i < 6; ++i) {
            print_floats(g_fit.within_sd[i], 3);
            printf(" ");
        }
        print_floats(g_fit.within_dd, 6);
        printf(" %lu %.9g\n", (unsigned long)g_fit.within_merges, (double)g_fit.within_structure);
    } else if (strcmp(cmd, "status") == 0) {
        char buf[256];
        cc_format_status(buf, (int)sizeof(buf), &g_fit);
        printf("%s\n", buf);
    } else if (strcmp(cmd, "line") == 0) {
        char buf[160];
        int digits = 3;
        if (sscanf(line, "line %d %f %f %f %f %f %f", &digits, &v[0], &v[1], &v[2], &v[3], &v[4], &v[5]) == 7) {
            cc_format_sample(buf, (int)sizeof(buf), v, v + 3, digits);
            printf("%s\n", buf);
        }
    } else if (strcmp(cmd, "bench") == 0) {
        long n = 0;
        if (sscanf(line, "bench %15s %ld", name, &n) == 2) {
            if (strcmp(name, "fit") == 0) {
                bench_fit(n);
            } else {
                bench(name, n);
            }
        }
#ifdef CC_EMBEDDED_SCRIPT
    } else if (strcmp(cmd, "paint") == 0) {
        paint_stack(stack_pointer());
    } else if (strcmp(cmd, "stackused") == 0) {
        printf("stackused %lu\n", stack_used());
#endif
    } else if (strcmp(cmd, "echo") == 0) {
        printf("%s", line + 5);
    }
    fflush(stdout);
}

#ifdef CC_EMBEDDED_SCRIPT
extern const char *const cc_script[];
int main(void)
{
    char line[256];
    int i;
    for (i = 0; cc_script[i] != 0; ++i) {
        strncpy(line, cc_script[i], sizeof(line) - 1);
        line[sizeof(line) - 1] = '\0';
        run_line(line);
    }
    printf("done\n");
    return 0;
}
#else
int main(void)
{
    char line[512];
    while (fgets(line, (int)sizeof(line), stdin) != 0) {
        run_line(line);
    }
    return 0;
}
#endif
