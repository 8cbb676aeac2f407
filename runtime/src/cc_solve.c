/* The calibrator's fit, numerics (used by cc_calib.c and cc_judge.c): Cholesky solve, the closed-form sphere, and
 * the normalised residual of compasscal.estimators.full with its exact Jacobian, summed into the normal equations
 * J^T W J, J^T W r (W: the samples' weights) that Levenberg-Marquardt (cc_fit, cc_calib.c) steps with. */
#include <math.h>
#include <string.h>
#include "compasscal_rt.h"
#include "cc_fit.h"

const unsigned char cc_sym[6][2] = {{0, 0}, {1, 1}, {2, 2}, {0, 1}, {0, 2}, {1, 2}};

/* ------------------------------------------------------------------------------------ linear algebra */
int cc_cholesky(float A[CC_NP][CC_NP], int n)
{
    int i, j, k;
    for (i = 0; i < n; ++i) {
        for (j = 0; j <= i; ++j) {
            float s = A[i][j];
            for (k = 0; k < j; ++k) {
                s -= A[i][k] * A[j][k];
            }
            if (i == j) {
                if (!(s > 0.0f)) {
                    return 0;
                }
                A[i][i] = sqrtf(s);
            } else {
                A[i][j] = s / A[j][j];
            }
        }
    }
    return 1;
}

void cc_cholesky_substitute(float L[CC_NP][CC_NP], int n, const float *b, float *x)
{
    int i, k;
    for (i = 0; i < n; ++i) {
        float s = b[i];
        for (k = 0; k < i; ++k) {
            s -= L[i][k] * x[k];
        }
        x[i] = s / L[i][i];
    }
    for (i = n - 1; i >= 0; --i) {
        float s = x[i];
        for (k = i + 1; k < n; ++k) {
            s -= L[k][i] * x[k];
        }
        x[i] = s / L[i][i];
    }
}

int cc_cholesky_solve(float A[CC_NP][CC_NP], int n, const float *b, float *x)
{
    if (!cc_cholesky(A, n)) {
        return 0;
    }
    cc_cholesky_substitute(A, n, b, x);
    return 1;
}

void cc_sincos(float x, float *s, float *c)
{
    /* pi / 2 in three parts of 11 significant bits (the last rounded): k x part is exact for |k| < 2^13 */
    const float p1 = 1.5703125f, p2 = 4.83751297e-4f, p3 = 7.54979013e-8f;
    float k, r, r2, sr, cr;
    int q;
    if (x - x != 0.0f) { /* NaN or +-inf: NaN out (the quadrant's int conversion of a NaN is undefined) */
        *s = *c = x - x;
        return;
    }
    k = floorf(x * 0.636619772f + 0.5f);
    q = (int)(k - 4.0f * floorf(0.25f * k)); /* the quadrant, 0..3, for negative k too (0 when k is huge) */
    r = ((x - k * p1) - k * p2) - k * p3;
    r2 = r * r;
    sr = r + r * r2 * (-1.0f / 6.0f + r2 * (1.0f / 120.0f + r2 * (-1.0f / 5040.0f + r2 * (1.0f / 362880.0f))));
    cr = 1.0f + r2 * (-0.5f + r2 * (1.0f / 24.0f + r2 * (-1.0f / 720.0f + r2 * (1.0f / 40320.0f
                                                                                + r2 * (-1.0f / 3628800.0f)))));
    *s = q == 0 ? sr : q == 1 ? cr : q == 2 ? -sr : -cr;
    *c = q == 0 ? cr : q == 1 ? -sr : q == 2 ? -cr : sr;
}

void cc_sym3_eigenvalues(float W[3][3], float ev[3])
{
    float p1 = W[0][1] * W[0][1] + W[0][2] * W[0][2] + W[1][2] * W[1][2];
    float q = (W[0][0] + W[1][1] + W[2][2]) / 3.0f;
    float p2 = (W[0][0] - q) * (W[0][0] - q) + (W[1][1] - q) * (W[1][1] - q) + (W[2][2] - q) * (W[2][2] - q)
               + 2.0f * p1;
    float p = sqrtf(p2 / 6.0f), B[3][3], r, phi, detB, s0, c0, s2, c2;
    int i, j;
    if (!(p > 0.0f)) {
        ev[0] = ev[1] = ev[2] = q;
        return;
    }
    for (i = 0; i < 3; ++i) {
        for (j = 0; j < 3; ++j) {
            B[i][j] = (W[i][j] - (i == j ? q : 0.0f)) / p;
        }
    }
    detB = B[0][0] * (B[1][1] * B[2][2] - B[1][2] * B[2][1]) - B[0][1] * (B[1][0] * B[2][2] - B[1][2] * B[2][0])
           + B[0][2] * (B[1][0] * B[2][1] - B[1][1] * B[2][0]);
    r = detB * 0.5f;
    phi = r <= -1.0f ? CC_PI_F / 3.0f : (r >= 1.0f ? 0.0f : acosf(r) / 3.0f);
    cc_sincos(phi, &s0, &c0);
    cc_sincos(phi + 2.0f * CC_PI_F / 3.0f, &s2, &c2);
    ev[2] = q + 2.0f * p * c0;
    ev[0] = q + 2.0f * p * c2;
    ev[1] = 3.0f * q - ev[0] - ev[2];
}

void cc_sym_from_vec(const float *w, float W[3][3])
{
    W[0][0] = w[0]; W[1][1] = w[1]; W[2][2] = w[2];
    W[0][1] = W[1][0] = w[3];
    W[0][2] = W[2][0] = w[4];
    W[1][2] = W[2][1] = w[5];
}

/* -------------------------------------------------------------------------------------------- pieces */
void cc_x(const cc_calibrator *cal, int i, const float c[3], float s, float x[3])
{
    int k;
    for (k = 0; k < 3; ++k) {
        x[k] = (cal->mag[i][k] - c[k]) / s;
    }
}

/* normalised residual and its Jacobian row (compasscal.estimators.full._resjac) */
static float cc_resjac(const float *p, const float x[3], float *J)
{
    float W[3][3], y[3], b[3], u[3], a[3], ah[3], q[3], pv[3], pw[3], e[3], rah[3], nb, na, qu, r;
    int k, col;
    cc_sym_from_vec(p + 3, W);
    for (k = 0; k < 3; ++k) {
        y[k] = x[k] - p[k];
    }
    for (k = 0; k < 3; ++k) {
        b[k] = W[k][0] * y[0] + W[k][1] * y[1] + W[k][2] * y[2];
    }
    nb = sqrtf(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]);
    for (k = 0; k < 3; ++k) {
        u[k] = b[k] / nb;
    }
    for (k = 0; k < 3; ++k) {
        a[k] = W[k][0] * u[0] + W[k][1] * u[1] + W[k][2] * u[2];
    }
    na = sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    for (k = 0; k < 3; ++k) {
        ah[k] = a[k] / na;
    }
    for (k = 0; k < 3; ++k) {
        q[k] = W[k][0] * ah[0] + W[k][1] * ah[1] + W[k][2] * ah[2];
    }
    qu = q[0] * u[0] + q[1] * u[1] + q[2] * u[2];
    for (k = 0; k < 3; ++k) {
        pv[k] = (q[k] - qu * u[k]) / nb;
    }
    r = (nb - 1.0f) / na;
    if (J == 0) {
        return r;
    }
    for (k = 0; k < 3; ++k) {
        pw[k] = W[k][0] * pv[0] + W[k][1] * pv[1] + W[k][2] * pv[2];
        J[k] = (r * pw[k] - a[k]) / na;
        e[k] = u[k] - r * pv[k];
        rah[k] = r * ah[k];
    }
    for (col = 0; col < 6; ++col) {
        int i = cc_sym[col][0], l = cc_sym[col][1];
        if (i == l) {
            J[3 + col] = (e[i] * y[i] - rah[i] * u[i]) / na;
        } else {
            J[3 + col] = (e[i] * y[l] + e[l] * y[i] - rah[i] * u[l] - rah[l] * u[i]) / na;
        }
    }
    return r;
}

float cc_normal(const cc_calibrator *cal, const float c[3], float s, const float *p, float H[CC_NP][CC_NP],
                       float *g)
{
    float cost = 0.0f, x[3], J[CC_NP], r;
    int i, j, k;
    if (H != 0) {
        memset(H, 0, sizeof(float) * CC_NP * CC_NP);
        memset(g, 0, sizeof(float) * CC_NP);
    }
    for (i = 0; i < cal->count; ++i) {
        cc_x(cal, i, c, s, x);
        float w = (float)cal->weight[i];
        r = cc_resjac(p, x, H != 0 ? J : 0);
        cost += w * r * r;
        if (H != 0) {
            for (j = 0; j < CC_NP; ++j) {
                g[j] += w * J[j] * r;
                for (k = 0; k <= j; ++k) {
                    H[j][k] += w * J[j] * J[k];
                }
            }
        }
    }
    if (H != 0) {
        for (j = 0; j < CC_NP; ++j) {
            for (k = j + 1; k < CC_NP; ++k) {
                H[j][k] = H[k][j];
            }
        }
    }
    return cost;
}

/* closed-form sphere: minimise sum (|x|^2 - 2 x.p - k)^2 over (p, k); returns the radius (0 if singular) */
float cc_sphere(const cc_calibrator *cal, const float c[3], float s, float p[3], float A[CC_NP][CC_NP])
{
    float b[4] = {0.0f, 0.0f, 0.0f, 0.0f}, sol[4], x[3], row[4], r2;
    int i, j, k;
    memset(A, 0, sizeof(float) * CC_NP * CC_NP);
    for (i = 0; i < cal->count; ++i) {
        cc_x(cal, i, c, s, x);
        row[0] = 2.0f * x[0];
        row[1] = 2.0f * x[1];
        row[2] = 2.0f * x[2];
        row[3] = 1.0f;
        r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        for (j = 0; j < 4; ++j) {
            b[j] += (float)cal->weight[i] * row[j] * r2;
            for (k = 0; k < 4; ++k) {
                A[j][k] += (float)cal->weight[i] * row[j] * row[k];
            }
        }
    }
    if (!cc_cholesky_solve(A, 4, b, sol)) {
        return 0.0f;
    }
    p[0] = sol[0];
    p[1] = sol[1];
    p[2] = sol[2];
    r2 = sol[3] + sol[0] * sol[0] + sol[1] * sol[1] + sol[2] * sol[2];
    return r2 > 0.0f ? sqrtf(r2) : 0.0f;
}
