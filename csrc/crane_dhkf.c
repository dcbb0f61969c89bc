/*
 * crane_dhkf.c: the offset-free (disturbance-augmented, 8-state) H-infinity
 * Kalman filter step (see crane_dhkf.h). Hand-written C99; the model
 * (crane_rk4_step, crane_linearize) comes from generated/c/crane_model.c.
 * Same math, in the same order, as crane_ctrl/offsetfree.py
 * (DisturbanceFilter.update / .predict, _propagator, DisturbanceSettings.q_at)
 * and as crane_hkf.c on 6 states.
 */
#include "crane_dhkf.h"

#include <math.h>
#include <string.h>

#include "crane_model.h"

#define NX 6
#define NZ 8
#define NY 3

/* Rows of z measured by y = C z (offsetfree.C_AUG). */
static const int MEAS[NY] = {0, 2, 4};

size_t crane_dhkf_work_size(void) { return sizeof(crane_dhkf_work); }

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* C = A B, 8x8 column-major (C must not alias A or B). */
static void mul(const double *A, const double *B, double *C)
{
    int i, j, k;
    for (j = 0; j < NZ; ++j) {
        for (i = 0; i < NZ; ++i) {
            double s = 0.0;
            for (k = 0; k < NZ; ++k) s += A[i + NZ * k] * B[k + NZ * j];
            C[i + NZ * j] = s;
        }
    }
}

/* M <- (M + M') / 2 */
static void symmetrise(double *M)
{
    int i, j;
    for (j = 0; j < NZ; ++j) {
        for (i = j + 1; i < NZ; ++i) {
            double a = 0.5 * (M[i + NZ * j] + M[j + NZ * i]);
            M[i + NZ * j] = a;
            M[j + NZ * i] = a;
        }
    }
}

/* Lower Cholesky factor (lower triangle of M read, strict upper of Lc zeroed, as
 * LAPACK dpotrf + clean). 1 if M is positive definite, else 0. */
static int cholesky(const double *M, int n, double *Lc)
{
    int i, j, k;
    for (j = 0; j < n; ++j) {
        double d = M[j + n * j];
        for (k = 0; k < j; ++k) d -= Lc[j + n * k] * Lc[j + n * k];
        if (!(d > 0.0) || !isfinite(d)) return 0;
        d = sqrt(d);
        Lc[j + n * j] = d;
        for (i = 0; i < j; ++i) Lc[i + n * j] = 0.0;
        for (i = j + 1; i < n; ++i) {
            double s = M[i + n * j];
            for (k = 0; k < j; ++k) s -= Lc[i + n * k] * Lc[j + n * k];
            Lc[i + n * j] = s / d;
        }
    }
    return 1;
}

/* Inverse of a lower-triangular 8x8 with nonzero diagonal (Li lower too). */
static void tri_inverse(const double *L, double *Li)
{
    int i, j, k;
    memset(Li, 0, sizeof(double) * NZ * NZ);
    for (j = 0; j < NZ; ++j) {
        Li[j + NZ * j] = 1.0 / L[j + NZ * j];
        for (i = j + 1; i < NZ; ++i) {
            double s = 0.0;
            for (k = j; k < i; ++k) s += L[i + NZ * k] * Li[k + NZ * j];
            Li[i + NZ * j] = -s / L[i + NZ * i];
        }
    }
}

/* S = I + sym(L' M L) */
static void scaled_condition(const double *L, const double *M, double *S)
{
    double T[64];
    int i, j, k;
    mul(M, L, T);
    for (j = 0; j < NZ; ++j) {
        for (i = 0; i < NZ; ++i) {
            double s = 0.0;
            for (k = 0; k < NZ; ++k) s += L[k + NZ * i] * T[k + NZ * j];
            S[i + NZ * j] = s;
        }
    }
    symmetrise(S);
    for (i = 0; i < NZ; ++i) S[i + NZ * i] += 1.0;
}

static int settings_ok(const crane_dhkf_settings *ds)
{
    const crane_hkf_settings *s;
    int i;
    if (ds == NULL) return 0;
    s = &ds->base;
    if (!all_finite(s->p, 4) || !all_finite(s->W, 36) || !all_finite(s->Q, 36) ||
        !all_finite(s->R, 9))
        return 0;
    for (i = 0; i < 4; ++i) {
        if (!(s->p[i] > 0.0)) return 0;
    }
    if (!(isfinite(s->theta_bar) && s->theta_bar >= 0.0)) return 0;
    if (!(isfinite(s->Ts) && s->Ts > 0.0)) return 0;
    if (s->substeps < 1 || s->substeps > CRANE_HKF_MAX_SUBSTEPS) return 0;
    if (s->hold != 0 && s->hold != 1) return 0;
    for (i = 0; i < 2; ++i) {
        if (!(isfinite(ds->q[i]) && ds->q[i] > 0.0)) return 0;
    }
    if (!isfinite(ds->q_x_rest)) return 0;
    if (!(isfinite(ds->motion_speed) && ds->motion_speed > 0.0)) return 0;
    if (!(isfinite(ds->motion_rate) && ds->motion_rate > 0.0)) return 0;
    return 1;
}

/* R^-1 (3x3) by the adjugate, after a Cholesky PD check of R. 0 if R not PD. */
static int inverse3(const double *R, double *Ri)
{
    double Lr[9], det;
    int i;
    if (!cholesky(R, NY, Lr)) return 0;
    Ri[0] = R[4] * R[8] - R[7] * R[5];
    Ri[1] = R[7] * R[2] - R[1] * R[8];
    Ri[2] = R[1] * R[5] - R[4] * R[2];
    Ri[3] = R[6] * R[5] - R[3] * R[8];
    Ri[4] = R[0] * R[8] - R[6] * R[2];
    Ri[5] = R[3] * R[2] - R[0] * R[5];
    Ri[6] = R[3] * R[7] - R[6] * R[4];
    Ri[7] = R[6] * R[1] - R[0] * R[7];
    Ri[8] = R[0] * R[4] - R[3] * R[1];
    det = R[0] * Ri[0] + R[3] * Ri[1] + R[6] * Ri[2];
    if (!(det > 0.0) || !isfinite(det)) return 0;
    for (i = 0; i < 9; ++i) Ri[i] /= det;
    return 1;
}

/* The update into zo / Po. */
static crane_hkf_status update_into(const crane_dhkf_settings *ds, const double *y,
                                    const double *z, const double *P, double *zo,
                                    double *Po, int *fb)
{
    const crane_hkf_settings *s = &ds->base;
    double Ri[9], CtRi[24], CtRiC[64], M[64], L[64], S[64], Lc[64], Lci[64], X[64];
    double innov[NY];
    int i, j, k;
    *fb = 0;
    if (!inverse3(s->R, Ri)) return CRANE_HKF_BAD_INPUT;
    memset(CtRi, 0, sizeof CtRi);
    memset(CtRiC, 0, sizeof CtRiC);
    for (j = 0; j < NY; ++j) {
        for (i = 0; i < NY; ++i) {
            CtRi[MEAS[i] + NZ * j] = Ri[i + NY * j];
            CtRiC[MEAS[i] + NZ * MEAS[j]] = Ri[i + NY * j];
        }
    }
    /* M = C'R^-1 C - theta_bar W_aug, W_aug = blockdiag(W, 0) */
    memcpy(M, CtRiC, sizeof M);
    for (j = 0; j < NX; ++j) {
        for (i = 0; i < NX; ++i) M[i + NZ * j] = CtRiC[i + NZ * j] - s->theta_bar * s->W[i + NX * j];
    }
    if (!cholesky(P, NZ, L)) return CRANE_HKF_NOT_PD;
    scaled_condition(L, M, S);
    if (!cholesky(S, NZ, Lc)) {
        if (!s->hold) return CRANE_HKF_FILTER_CONDITION;
        *fb = 1;
        scaled_condition(L, CtRiC, S); /* theta_bar = 0: I + PSD, always PD */
        if (!cholesky(S, NZ, Lc)) return CRANE_HKF_NOT_PD;
    }
    /* posterior = L S^-1 L' = X'X, X = Lc^-1 L' */
    tri_inverse(Lc, Lci);
    for (j = 0; j < NZ; ++j) {
        for (i = 0; i < NZ; ++i) {
            double a = 0.0;
            for (k = 0; k < NZ; ++k) a += Lci[i + NZ * k] * L[j + NZ * k];
            X[i + NZ * j] = a;
        }
    }
    for (j = 0; j < NZ; ++j) {
        for (i = 0; i < NZ; ++i) {
            double a = 0.0;
            for (k = 0; k < NZ; ++k) a += X[k + NZ * i] * X[k + NZ * j];
            Po[i + NZ * j] = a;
        }
    }
    symmetrise(Po);
    /* K = P C'R^-1 (8x3), z = z^- + K (y - C z^-) */
    for (i = 0; i < NY; ++i) innov[i] = y[i] - z[MEAS[i]];
    for (i = 0; i < NZ; ++i) {
        double dz = 0.0;
        for (j = 0; j < NY; ++j) {
            double Kij = 0.0;
            for (k = 0; k < NZ; ++k) Kij += Po[i + NZ * k] * CtRi[k + NZ * j];
            dz += Kij * innov[j];
        }
        zo[i] = z[i] + dz;
    }
    if (!all_finite(zo, NZ) || !all_finite(Po, 64)) return CRANE_HKF_DIVERGED;
    return CRANE_HKF_OK;
}

crane_hkf_status crane_dhkf_expm(const double A[64], double Ts, double Ad[64],
                                 int *squarings)
{
    double At[64], Bs[64], E[64], T[64], norm1 = 0.0;
    int i, j, nsq = CRANE_HKF_EXPM_SQUARINGS;
    if (A == NULL || Ad == NULL || !all_finite(A, 64) || !isfinite(Ts))
        return CRANE_HKF_BAD_INPUT;
    for (i = 0; i < 64; ++i) At[i] = A[i] * Ts;
    for (j = 0; j < NZ; ++j) {
        double c = 0.0;
        for (i = 0; i < NZ; ++i) c += fabs(At[i + NZ * j]);
        if (c > norm1) norm1 = c;
    }
    if (!(norm1 <= ldexp(1.0, 60))) return CRANE_HKF_BAD_INPUT;
    /* beyond the Taylor range: more squarings, same ||A Ts / 2^s||_1 <= 1/8 */
    while (ldexp(norm1, -nsq) > CRANE_HKF_EXPM_TAYLOR_MAX / 16.0) ++nsq;
    for (i = 0; i < 64; ++i) Bs[i] = ldexp(At[i], -nsq);
    /* Horner: E = I + Bs/j (I + Bs/(j+1) (...)), j = 10..1 */
    memset(E, 0, sizeof E);
    for (i = 0; i < NZ; ++i) E[i + NZ * i] = 1.0;
    for (j = CRANE_HKF_EXPM_ORDER; j >= 1; --j) {
        mul(Bs, E, T);
        for (i = 0; i < 64; ++i) E[i] = T[i] / (double)j;
        for (i = 0; i < NZ; ++i) E[i + NZ * i] += 1.0;
    }
    for (j = 0; j < nsq; ++j) {
        mul(E, E, T);
        memcpy(E, T, sizeof E);
    }
    if (!all_finite(E, 64)) return CRANE_HKF_BAD_INPUT;
    memcpy(Ad, E, sizeof E);
    if (squarings != NULL) *squarings = nsq;
    return CRANE_HKF_OK;
}

/* Intensity of d_x over the next sample (DisturbanceSettings.q_at) at the corrected z. */
static double q_x_at(const crane_dhkf_settings *ds, const double *z)
{
    double a, b, m;
    if (!(ds->q_x_rest > 0.0)) return ds->q[0];
    a = z[1] / ds->motion_speed;
    b = z[5] / ds->motion_rate;
    m = a * a + b * b;
    if (m > 1.0) m = 1.0; /* min(1, .); m is finite (z finite, scales > 0) or +inf */
    return ds->q_x_rest + (ds->q[0] - ds->q_x_rest) * m;
}

/* The time update into zo / Po. */
static crane_hkf_status predict_into(const crane_dhkf_settings *ds, const double *u,
                                     const double *z, const double *P, double *zo,
                                     double *Po, crane_dhkf_work *w)
{
    const crane_hkf_settings *s = &ds->base;
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    double h = s->Ts / (double)s->substeps;
    int i, j, k;
    crane_rk4_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > CRANE_HKF_RK4_IW || sz_w > CRANE_HKF_RK4_W)
        return CRANE_HKF_BAD_INPUT; /* generated model needs more scratch than reserved */
    crane_linearize_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > CRANE_HKF_RK4_IW || sz_w > CRANE_HKF_RK4_W)
        return CRANE_HKF_BAD_INPUT;
    /* the model sees u + d, both held over the sample */
    w->ud[0] = u[0] + z[NX];
    w->ud[1] = u[1] + z[NX + 1];
    memcpy(w->x, z, sizeof w->x);
    for (k = 0; k < s->substeps; ++k) {
        w->arg[0] = w->x;
        w->arg[1] = w->ud;
        w->arg[2] = s->p;
        w->arg[3] = &h;
        w->res[0] = w->xn;
        if (crane_rk4_step(w->arg, w->res, w->iw, w->w, 0) != 0) return CRANE_HKF_DIVERGED;
        memcpy(w->x, w->xn, sizeof w->x);
    }
    /* A_aug = [[A, B], [0, 0]] at (x(k), u(k) + d(k)) */
    w->arg[0] = z;
    w->arg[1] = w->ud;
    w->arg[2] = s->p;
    w->res[0] = w->A;
    w->res[1] = w->B;
    if (crane_linearize(w->arg, w->res, w->iw, w->w, 0) != 0) return CRANE_HKF_DIVERGED;
    if (!all_finite(w->x, NX) || !all_finite(w->A, 36) || !all_finite(w->B, 12))
        return CRANE_HKF_DIVERGED;
    memset(w->Aa, 0, sizeof w->Aa);
    for (j = 0; j < NX; ++j) {
        for (i = 0; i < NX; ++i) w->Aa[i + NZ * j] = w->A[i + NX * j];
    }
    for (j = 0; j < 2; ++j) {
        for (i = 0; i < NX; ++i) w->Aa[i + NZ * (NX + j)] = w->B[i + NX * j];
    }
    if (crane_dhkf_expm(w->Aa, s->Ts, w->Ad, NULL) != CRANE_HKF_OK) return CRANE_HKF_DIVERGED;
    /* P^-(k+1) = sym(A_d P A_d' + Q_aug) */
    mul(w->Ad, P, w->T);
    for (j = 0; j < NZ; ++j) {
        for (i = 0; i < NZ; ++i) {
            double a = 0.0;
            for (k = 0; k < NZ; ++k) a += w->T[i + NZ * k] * w->Ad[j + NZ * k];
            w->P[i + NZ * j] = a;
        }
    }
    for (j = 0; j < NX; ++j) {
        for (i = 0; i < NX; ++i) w->P[i + NZ * j] += s->Q[i + NX * j];
    }
    w->P[NX + NZ * NX] += q_x_at(ds, z) * s->Ts;
    w->P[(NX + 1) + NZ * (NX + 1)] += ds->q[1] * s->Ts;
    symmetrise(w->P);
    if (!all_finite(w->P, 64)) return CRANE_HKF_DIVERGED;
    memcpy(zo, w->x, sizeof w->x);
    zo[NX] = z[NX];
    zo[NX + 1] = z[NX + 1];
    memcpy(Po, w->P, sizeof w->P);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_dhkf_update(const crane_dhkf_settings *s, const double y[3],
                                   double z_hat[8], double P[64], int *fallback,
                                   crane_dhkf_work *work)
{
    double zo[8], Po[64];
    int fb = 0;
    crane_hkf_status st;
    if (fallback != NULL) *fallback = 0;
    if (work == NULL || y == NULL || z_hat == NULL || P == NULL || !settings_ok(s) ||
        !all_finite(y, NY) || !all_finite(z_hat, NZ) || !all_finite(P, 64))
        return CRANE_HKF_BAD_INPUT;
    st = update_into(s, y, z_hat, P, zo, Po, &fb);
    if (fallback != NULL) *fallback = fb;
    if (st != CRANE_HKF_OK) return st;
    memcpy(z_hat, zo, sizeof zo);
    memcpy(P, Po, sizeof Po);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_dhkf_predict(const crane_dhkf_settings *s, const double u[2],
                                    double z_hat[8], double P[64], crane_dhkf_work *work)
{
    double zo[8], Po[64];
    crane_hkf_status st;
    if (work == NULL || u == NULL || z_hat == NULL || P == NULL || !settings_ok(s) ||
        !all_finite(u, 2) || !all_finite(z_hat, NZ) || !all_finite(P, 64))
        return CRANE_HKF_BAD_INPUT;
    st = predict_into(s, u, z_hat, P, zo, Po, work);
    if (st != CRANE_HKF_OK) return st;
    memcpy(z_hat, zo, sizeof zo);
    memcpy(P, Po, sizeof Po);
    return CRANE_HKF_OK;
}
