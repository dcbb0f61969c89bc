/*
 * crane_hkf.c: the H-infinity Kalman filter step (see crane_hkf.h).
 * Hand-written C99; the model (crane_rk4_step, crane_linearize) comes from
 * generated/c/crane_model.c. Same math, in the same order, as
 * crane_ctrl/hkf.py (HInfKalmanFilter.update / .predict, _propagator).
 */
#include "crane_hkf.h"

#include <math.h>
#include <string.h>

#include "crane_model.h"

#define N 6
#define NY 3

/* Rows of x measured by y = C x (C = hkf.C_MEAS). */
static const int MEAS[NY] = {0, 2, 4};

size_t crane_hkf_work_size(void) { return sizeof(crane_hkf_work); }

const char *crane_hkf_status_name(crane_hkf_status status)
{
    switch (status) {
    case CRANE_HKF_OK: return "ok";
    case CRANE_HKF_FILTER_CONDITION: return "filter condition";
    case CRANE_HKF_NOT_PD: return "covariance not positive definite";
    case CRANE_HKF_BAD_INPUT: return "bad input";
    case CRANE_HKF_DIVERGED: return "diverged";
    }
    return "unknown status";
}

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* C = A B, n x n column-major (C must not alias A or B). */
static void mul(const double *A, const double *B, double *C)
{
    int i, j, k;
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            double s = 0.0;
            for (k = 0; k < N; ++k) s += A[i + N * k] * B[k + N * j];
            C[i + N * j] = s;
        }
    }
}

/* M <- (M + M') / 2 */
static void symmetrise(double *M)
{
    int i, j;
    for (j = 0; j < N; ++j) {
        for (i = j + 1; i < N; ++i) {
            double a = 0.5 * (M[i + N * j] + M[j + N * i]);
            M[i + N * j] = a;
            M[j + N * i] = a;
        }
    }
}

/* Lower Cholesky factor Lc of the n x n column-major M (lower triangle read;
 * the strict upper triangle of Lc is zeroed, like LAPACK dpotrf + clean).
 * Returns 1 if M is positive definite, 0 otherwise. */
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

/* Inverse of a lower-triangular 6x6 with nonzero diagonal (Li lower too). */
static void tri_inverse(const double *L, double *Li)
{
    int i, j, k;
    memset(Li, 0, sizeof(double) * N * N);
    for (j = 0; j < N; ++j) {
        Li[j + N * j] = 1.0 / L[j + N * j];
        for (i = j + 1; i < N; ++i) {
            double s = 0.0;
            for (k = j; k < i; ++k) s += L[i + N * k] * Li[k + N * j];
            Li[i + N * j] = -s / L[i + N * i];
        }
    }
}

/* S = I + sym(L' M L) */
static void scaled_condition(const double *L, const double *M, double *S)
{
    double T[36];
    int i, j, k;
    mul(M, L, T);
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            double s = 0.0;
            for (k = 0; k < N; ++k) s += L[k + N * i] * T[k + N * j];
            S[i + N * j] = s;
        }
    }
    symmetrise(S);
    for (i = 0; i < N; ++i) S[i + N * i] += 1.0;
}

static int settings_ok(const crane_hkf_settings *s)
{
    int i;
    if (s == NULL) return 0;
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
    return 1;
}

/* R^-1 (3x3) by the adjugate, after a Cholesky PD check of R. 0 if R not PD. */
static int inverse3(const double *R, double *Ri)
{
    double Lr[9], det;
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
    {
        int i;
        for (i = 0; i < 9; ++i) Ri[i] /= det;
    }
    return 1;
}

/* The update into xo / Po (no alias with x_hat / P needed). */
static crane_hkf_status update_into(const crane_hkf_settings *s, const double *y,
                                    const double *x_hat, const double *P, double *xo,
                                    double *Po, int *fb)
{
    double Ri[9], CtRi[18], CtRiC[36], M[36], L[36], S[36], Lc[36], Lci[36], X[36];
    double innov[NY];
    int i, j, k;
    *fb = 0;
    if (!inverse3(s->R, Ri)) return CRANE_HKF_BAD_INPUT;
    /* C'R^-1 (6x3) and C'R^-1 C (6x6): C selects rows MEAS. */
    memset(CtRi, 0, sizeof CtRi);
    memset(CtRiC, 0, sizeof CtRiC);
    for (j = 0; j < NY; ++j) {
        for (i = 0; i < NY; ++i) {
            CtRi[MEAS[i] + N * j] = Ri[i + NY * j];
            CtRiC[MEAS[i] + N * MEAS[j]] = Ri[i + NY * j];
        }
    }
    for (i = 0; i < 36; ++i) M[i] = CtRiC[i] - s->theta_bar * s->W[i];
    /* P^-(k) = L L' */
    if (!cholesky(P, N, L)) return CRANE_HKF_NOT_PD;
    /* S = I + L'(C'R^-1 C - theta_bar W) L: PD <=> the condition of Eq 70 */
    scaled_condition(L, M, S);
    if (!cholesky(S, N, Lc)) {
        if (!s->hold) return CRANE_HKF_FILTER_CONDITION;
        *fb = 1;
        scaled_condition(L, CtRiC, S); /* theta_bar = 0: I + PSD, always PD */
        if (!cholesky(S, N, Lc)) return CRANE_HKF_NOT_PD;
    }
    /* P^- D = L S^-1 L' = X'X, X = Lc^-1 L' */
    tri_inverse(Lc, Lci);
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            double a = 0.0;
            for (k = 0; k < N; ++k) a += Lci[i + N * k] * L[j + N * k];
            X[i + N * j] = a;
        }
    }
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            double a = 0.0;
            for (k = 0; k < N; ++k) a += X[k + N * i] * X[k + N * j];
            Po[i + N * j] = a;
        }
    }
    symmetrise(Po);
    /* K = P C'R^-1 (6x3), xhat = xhat^- + K (y - C xhat^-) */
    for (i = 0; i < NY; ++i) innov[i] = y[i] - x_hat[MEAS[i]];
    for (i = 0; i < N; ++i) {
        double dx = 0.0;
        for (j = 0; j < NY; ++j) {
            double Kij = 0.0;
            for (k = 0; k < N; ++k) Kij += Po[i + N * k] * CtRi[k + N * j];
            dx += Kij * innov[j];
        }
        xo[i] = x_hat[i] + dx;
    }
    if (!all_finite(xo, N) || !all_finite(Po, 36)) return CRANE_HKF_DIVERGED;
    return CRANE_HKF_OK;
}

crane_hkf_status crane_hkf_expm(const double A[36], double Ts, double Ad[36], int *squarings)
{
    double At[36], Bs[36], E[36], T[36], norm1 = 0.0;
    int i, j, nsq = CRANE_HKF_EXPM_SQUARINGS;
    if (A == NULL || Ad == NULL || !all_finite(A, 36) || !isfinite(Ts))
        return CRANE_HKF_BAD_INPUT;
    for (i = 0; i < 36; ++i) At[i] = A[i] * Ts;
    for (j = 0; j < N; ++j) {
        double c = 0.0;
        for (i = 0; i < N; ++i) c += fabs(At[i + N * j]);
        if (c > norm1) norm1 = c;
    }
    if (!(norm1 <= ldexp(1.0, 60))) return CRANE_HKF_BAD_INPUT;
    /* beyond hkf's Taylor range: more squarings, same ||A Ts / 2^s||_1 <= 1/8 */
    while (ldexp(norm1, -nsq) > CRANE_HKF_EXPM_TAYLOR_MAX / 16.0) ++nsq;
    for (i = 0; i < 36; ++i) Bs[i] = ldexp(At[i], -nsq);
    /* Horner: E = I + Bs/j (I + Bs/(j+1) (...)), j = 10..1 */
    memset(E, 0, sizeof E);
    for (i = 0; i < N; ++i) E[i + N * i] = 1.0;
    for (j = CRANE_HKF_EXPM_ORDER; j >= 1; --j) {
        mul(Bs, E, T);
        for (i = 0; i < 36; ++i) E[i] = T[i] / (double)j;
        for (i = 0; i < N; ++i) E[i + N * i] += 1.0;
    }
    for (j = 0; j < nsq; ++j) {
        mul(E, E, T);
        memcpy(E, T, sizeof E);
    }
    if (!all_finite(E, 36)) return CRANE_HKF_BAD_INPUT;
    memcpy(Ad, E, sizeof E);
    if (squarings != NULL) *squarings = nsq;
    return CRANE_HKF_OK;
}

/* The time update into xo / Po. */
static crane_hkf_status predict_into(const crane_hkf_settings *s, const double *u,
                                     const double *x_hat, const double *P, double *xo,
                                     double *Po, crane_hkf_work *w)
{
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    double h = s->Ts / (double)s->substeps;
    int i, j, k;
    crane_hkf_status st;
    crane_rk4_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > CRANE_HKF_RK4_IW || sz_w > CRANE_HKF_RK4_W)
        return CRANE_HKF_BAD_INPUT; /* generated model needs more scratch than reserved */
    crane_linearize_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > CRANE_HKF_RK4_IW || sz_w > CRANE_HKF_RK4_W)
        return CRANE_HKF_BAD_INPUT;
    /* xhat^-(k+1): substeps RK4 steps of length h, u held (Eq 71, corrected) */
    memcpy(w->x, x_hat, sizeof w->x);
    for (k = 0; k < s->substeps; ++k) {
        w->arg[0] = w->x;
        w->arg[1] = u;
        w->arg[2] = s->p;
        w->arg[3] = &h;
        w->res[0] = w->xn;
        if (crane_rk4_step(w->arg, w->res, w->iw, w->w, 0) != 0) return CRANE_HKF_DIVERGED;
        memcpy(w->x, w->xn, sizeof w->x);
    }
    /* A at (xhat(k), u(k)) (Eq 33) */
    w->arg[0] = x_hat;
    w->arg[1] = u;
    w->arg[2] = s->p;
    w->res[0] = w->A;
    w->res[1] = w->B;
    if (crane_linearize(w->arg, w->res, w->iw, w->w, 0) != 0) return CRANE_HKF_DIVERGED;
    if (!all_finite(w->x, N) || !all_finite(w->A, 36)) return CRANE_HKF_DIVERGED;
    st = crane_hkf_expm(w->A, s->Ts, w->Ad, NULL);
    if (st != CRANE_HKF_OK) return CRANE_HKF_DIVERGED;
    /* P^-(k+1) = sym(A_d P A_d' + Q) */
    mul(w->Ad, P, w->T);
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            double a = 0.0;
            for (k = 0; k < N; ++k) a += w->T[i + N * k] * w->Ad[j + N * k];
            w->P[i + N * j] = a + s->Q[i + N * j];
        }
    }
    symmetrise(w->P);
    if (!all_finite(w->P, 36)) return CRANE_HKF_DIVERGED;
    memcpy(xo, w->x, sizeof w->x);
    memcpy(Po, w->P, sizeof w->P);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_hkf_update(const crane_hkf_settings *s, const double y[3],
                                  double x_hat[6], double P[36], int *fallback,
                                  crane_hkf_work *work)
{
    double xo[6], Po[36];
    int fb = 0;
    crane_hkf_status st;
    if (fallback != NULL) *fallback = 0;
    if (work == NULL || y == NULL || x_hat == NULL || P == NULL || !settings_ok(s) ||
        !all_finite(y, NY) || !all_finite(x_hat, N) || !all_finite(P, 36))
        return CRANE_HKF_BAD_INPUT;
    st = update_into(s, y, x_hat, P, xo, Po, &fb);
    if (fallback != NULL) *fallback = fb;
    if (st != CRANE_HKF_OK) return st;
    memcpy(x_hat, xo, sizeof xo);
    memcpy(P, Po, sizeof Po);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_hkf_predict(const crane_hkf_settings *s, const double u[2],
                                   double x_hat[6], double P[36], crane_hkf_work *work)
{
    double xo[6], Po[36];
    crane_hkf_status st;
    if (work == NULL || u == NULL || x_hat == NULL || P == NULL || !settings_ok(s) ||
        !all_finite(u, 2) || !all_finite(x_hat, N) || !all_finite(P, 36))
        return CRANE_HKF_BAD_INPUT;
    st = predict_into(s, u, x_hat, P, xo, Po, work);
    if (st != CRANE_HKF_OK) return st;
    memcpy(x_hat, xo, sizeof xo);
    memcpy(P, Po, sizeof Po);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_hkf_step(const crane_hkf_settings *s, const double y[3],
                                const double u[2], double x_hat[6], double P[36],
                                double x_post[6], int *fallback, crane_hkf_work *work)
{
    double xc[6], Pc[36], xo[6], Po[36];
    int fb = 0;
    crane_hkf_status st;
    if (fallback != NULL) *fallback = 0;
    if (work == NULL || y == NULL || u == NULL || x_hat == NULL || P == NULL ||
        !settings_ok(s) || !all_finite(y, NY) || !all_finite(u, 2) ||
        !all_finite(x_hat, N) || !all_finite(P, 36))
        return CRANE_HKF_BAD_INPUT;
    st = update_into(s, y, x_hat, P, xc, Pc, &fb);
    if (fallback != NULL) *fallback = fb;
    if (st != CRANE_HKF_OK) return st;
    st = predict_into(s, u, xc, Pc, xo, Po, work);
    if (st != CRANE_HKF_OK) return st;
    if (x_post != NULL) memcpy(x_post, xc, sizeof xc);
    memcpy(x_hat, xo, sizeof xo);
    memcpy(P, Po, sizeof Po);
    return CRANE_HKF_OK;
}
