/*
 * crane_kf_core.h: library-internal numerics shared by the 6-state filter
 * (crane_hkf.c) and the 8-state offset-free filter (crane_dhkf.c): the same
 * algorithm on n states, n <= CRANE_KF_MAXN. Not part of the public API.
 * Header-only (static inline) on purpose: each filter calls it with a
 * constant n, so the compiler specialises the loops as it did when each file
 * had its own copy (a shared object with a run-time n made the 6-state
 * filter step twice as slow). Same arithmetic, in the same order, as
 * crane_ctrl/hkf.py and crane_ctrl/offsetfree.py (the tests compare to 1e-12).
 * Matrices are n x n, column-major; the measurement selects rows 0, 2, 4
 * (y = [x_R, y_R, theta]).
 *
 *   crane_kf_all_finite(v, n)            1 if every v[i] is finite
 *   crane_kf_measurement_ok(y)           1 if y (3) is finite with |y_i| <= CRANE_HKF_Y_MAX
 *   crane_kf_settings_ok(s)              the crane_hkf_settings fields in range
 *   crane_kf_update(s, W, n, y, x, P, xo, Po, &fb)
 *       measurement update (Eq 70) into xo / Po: P^- = L L',
 *       S = I + sym(L'(C'R^-1 C - theta_bar W)L) (PD <=> Eq 70's condition; with
 *       s->hold, theta_bar = 0 and fb = 1), posterior X'X with X = Lc^-1 L', gain
 *       P C'R^-1; W is n x n (the 6-state W, zero-padded for n = 8)
 *   crane_kf_expm(A, Ts, Ad, &squarings, n)   A_d = expm(A Ts), see crane_hkf_expm
 *   crane_kf_propagate_covariance(Ad, P, Q, Po, n)   Po = sym(A_d P A_d' + Q)
 *   crane_kf_model_step(s, x, u, x_next, A, B, scratch...)   the 6-state model
 *       over one sample: RK4 substeps of crane_rk4_step with u held, and (A, B)
 *       = crane_linearize(x, u) (Eq 33)
 */
#ifndef CRANE_KF_CORE_H
#define CRANE_KF_CORE_H

#include <math.h>

#include "crane_hkf.h"
#include "crane_precision.h" /* before crane_model.h: its casadi_real */
#include "crane_model.h"

#define CRANE_KF_MAXN 8
#define CRANE_KF_NN (CRANE_KF_MAXN * CRANE_KF_MAXN)
#define CRANE_KF_NY 3


static inline int crane_kf_all_finite(const crane_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

static inline int crane_kf_measurement_ok(const crane_real *y)
{
    int i;
    for (i = 0; i < CRANE_KF_NY; ++i) {
        if (!(R_FABS(y[i]) <= CRANE_HKF_Y_MAX)) return 0; /* also false for NaN */
    }
    return 1;
}

static inline int crane_kf_settings_ok(const crane_hkf_settings *s)
{
    int i;
    if (s == NULL) return 0;
    if (!crane_kf_all_finite(s->p, 4) || !crane_kf_all_finite(s->W, 36) ||
        !crane_kf_all_finite(s->Q, 36) || !crane_kf_all_finite(s->R, 9))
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

/* The rows i < m of C = A B, n x n column-major (C must not alias A or B; its other
 * rows are not written). */
static inline void crane_kf_mul_rows(const crane_real *A, const crane_real *B, crane_real *C,
                                     int n, int m)
{
    int i, j, k;
    for (j = 0; j < n; ++j) {
        for (i = 0; i < m; ++i) {
            crane_real s = 0.0;
            for (k = 0; k < n; ++k) s += A[i + n * k] * B[k + n * j];
            C[i + n * j] = s;
        }
    }
}

/* C = A B, n x n column-major (C must not alias A or B). */
static inline void crane_kf_mul(const crane_real *A, const crane_real *B, crane_real *C, int n)
{
    crane_kf_mul_rows(A, B, C, n, n);
}

/* M <- (M + M') / 2 */
static inline void crane_kf_symmetrise(crane_real *M, int n)
{
    int i, j;
    for (j = 0; j < n; ++j) {
        for (i = j + 1; i < n; ++i) {
            crane_real a = 0.5 * (M[i + n * j] + M[j + n * i]);
            M[i + n * j] = a;
            M[j + n * i] = a;
        }
    }
}

/* Lower Cholesky factor Lc of M (lower triangle read; the strict upper triangle
 * of Lc is zeroed, like LAPACK dpotrf + clean). 1 if M is positive definite. */
static inline int crane_kf_cholesky(const crane_real *M, int n, crane_real *Lc)
{
    int i, j, k;
    for (j = 0; j < n; ++j) {
        crane_real d = M[j + n * j];
        for (k = 0; k < j; ++k) d -= Lc[j + n * k] * Lc[j + n * k];
        if (!(d > 0.0) || !isfinite(d)) return 0;
        d = R_SQRT(d);
        Lc[j + n * j] = d;
        for (i = 0; i < j; ++i) Lc[i + n * j] = 0.0;
        for (i = j + 1; i < n; ++i) {
            crane_real s = M[i + n * j];
            for (k = 0; k < j; ++k) s -= Lc[i + n * k] * Lc[j + n * k];
            Lc[i + n * j] = s / d;
        }
    }
    return 1;
}

/* Inverse of a lower-triangular matrix with nonzero diagonal (Li lower too). */
static inline void crane_kf_tri_inverse(const crane_real *L, crane_real *Li, int n)
{
    int i, j, k;
    crane_zero_real(Li, n * n);
    for (j = 0; j < n; ++j) {
        Li[j + n * j] = 1.0 / L[j + n * j];
        for (i = j + 1; i < n; ++i) {
            crane_real s = 0.0;
            for (k = j; k < i; ++k) s += L[i + n * k] * Li[k + n * j];
            Li[i + n * j] = -s / L[i + n * i];
        }
    }
}

/* S = I + sym(L' M L) */
static inline void crane_kf_scaled_condition(const crane_real *L, const crane_real *M, crane_real *S,
                                             int n)
{
    crane_real T[CRANE_KF_NN];
    int i, j, k;
    crane_kf_mul(M, L, T, n);
    for (j = 0; j < n; ++j) {
        for (i = 0; i < n; ++i) {
            crane_real s = 0.0;
            for (k = 0; k < n; ++k) s += L[k + n * i] * T[k + n * j];
            S[i + n * j] = s;
        }
    }
    crane_kf_symmetrise(S, n);
    for (i = 0; i < n; ++i) S[i + n * i] += 1.0;
}

/* R^-1 (3x3) by the adjugate, after a Cholesky PD check of R. 0 if R not PD. */
static inline int crane_kf_inverse3(const crane_real *R, crane_real *Ri)
{
    crane_real Lr[9], det;
    int i;
    if (!crane_kf_cholesky(R, CRANE_KF_NY, Lr)) return 0;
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

static inline crane_hkf_status crane_kf_update(const crane_hkf_settings *s, const crane_real *W,
                                               int n, const crane_real *y, const crane_real *x,
                                               const crane_real *P, crane_real *xo, crane_real *Po,
                                               int *fb)
{
    crane_real Ri[9], CtRi[CRANE_KF_MAXN * CRANE_KF_NY], CtRiC[CRANE_KF_NN], M[CRANE_KF_NN];
    crane_real L[CRANE_KF_NN];
    crane_real S[CRANE_KF_NN], Lc[CRANE_KF_NN];
    crane_real Lci[CRANE_KF_NN], X[CRANE_KF_NN];
    crane_real innov[CRANE_KF_NY];
    const int meas[CRANE_KF_NY] = {0, 2, 4}; /* rows measured by y = C x (hkf.C_MEAS) */
    const int nn = n * n;
    int i, j, k;
    *fb = 0;
    if (n < CRANE_KF_NY || n > CRANE_KF_MAXN) return CRANE_HKF_BAD_INPUT;
    if (!crane_kf_inverse3(s->R, Ri)) return CRANE_HKF_BAD_INPUT;
    /* C'R^-1 (n x 3) and C'R^-1 C (n x n): C selects rows MEAS */
    crane_zero_real(CtRi, n * CRANE_KF_NY);
    crane_zero_real(CtRiC, nn);
    for (j = 0; j < CRANE_KF_NY; ++j) {
        for (i = 0; i < CRANE_KF_NY; ++i) {
            CtRi[meas[i] + n * j] = Ri[i + CRANE_KF_NY * j];
            CtRiC[meas[i] + n * meas[j]] = Ri[i + CRANE_KF_NY * j];
        }
    }
    for (i = 0; i < nn; ++i) M[i] = CtRiC[i] - s->theta_bar * W[i];
    /* P^-(k) = L L' */
    if (!crane_kf_cholesky(P, n, L)) return CRANE_HKF_NOT_PD;
    /* S = I + L'(C'R^-1 C - theta_bar W) L: PD <=> the condition of Eq 70 */
    crane_kf_scaled_condition(L, M, S, n);
    if (!crane_kf_cholesky(S, n, Lc)) {
        if (!s->hold) return CRANE_HKF_FILTER_CONDITION;
        *fb = 1;
        crane_kf_scaled_condition(L, CtRiC, S, n); /* theta_bar = 0: I + PSD, always PD */
        if (!crane_kf_cholesky(S, n, Lc)) return CRANE_HKF_NOT_PD;
    }
    /* P^- D = L S^-1 L' = X'X, X = Lc^-1 L' */
    crane_kf_tri_inverse(Lc, Lci, n);
    for (j = 0; j < n; ++j) {
        for (i = 0; i < n; ++i) {
            crane_real a = 0.0;
            for (k = 0; k < n; ++k) a += Lci[i + n * k] * L[j + n * k];
            X[i + n * j] = a;
        }
    }
    for (j = 0; j < n; ++j) {
        for (i = 0; i < n; ++i) {
            crane_real a = 0.0;
            for (k = 0; k < n; ++k) a += X[k + n * i] * X[k + n * j];
            Po[i + n * j] = a;
        }
    }
    crane_kf_symmetrise(Po, n);
    /* K = P C'R^-1 (n x 3), x = x^- + K (y - C x^-) */
    for (i = 0; i < CRANE_KF_NY; ++i) innov[i] = y[i] - x[meas[i]];
    for (i = 0; i < n; ++i) {
        crane_real dx = 0.0;
        for (j = 0; j < CRANE_KF_NY; ++j) {
            crane_real Kij = 0.0;
            for (k = 0; k < n; ++k) Kij += Po[i + n * k] * CtRi[k + n * j];
            dx += Kij * innov[j];
        }
        xo[i] = x[i] + dx;
    }
    if (!crane_kf_all_finite(xo, n) || !crane_kf_all_finite(Po, nn)) return CRANE_HKF_DIVERGED;
    return CRANE_HKF_OK;
}

/* E = expm(Bs 2^nsq) by the Taylor polynomial of Bs (Horner: E = I + Bs/j (I +
 * Bs/(j+1) (...)), j = 10..1) and nsq squarings, T scratch, where the rows i >= m of Bs
 * are zero. Those rows are zero in every Horner term Bs E, so E keeps the rows of I
 * there, through the squarings too (a row e_i' of E gives e_i' E = e_i'): only the
 * rows i < m are computed, each entry with the same operations as when all are (the
 * others come out as exact zeros and ones). For the offset-free filter (m = 6 of 8) a
 * quarter of the exponential's products and divisions: on the Cortex-M4 the filter's
 * sample went from 121 k to 106 k instructions in float (docs/speed.md). */
static inline void crane_kf_taylor(const crane_real *Bs, crane_real *E, crane_real *T, int n,
                                   int m, int nsq)
{
    int i, j, c;
    crane_zero_real(E, n * n);
    for (i = 0; i < n; ++i) E[i + n * i] = 1.0;
    for (j = CRANE_HKF_EXPM_ORDER; j >= 1; --j) {
        crane_kf_mul_rows(Bs, E, T, n, m);
        for (c = 0; c < n; ++c) {
            for (i = 0; i < m; ++i) E[i + n * c] = T[i + n * c] / (crane_real)j;
        }
        for (i = 0; i < m; ++i) E[i + n * i] += 1.0;
    }
    for (j = 0; j < nsq; ++j) {
        crane_kf_mul_rows(E, E, T, n, m);
        if (m == n) {
            crane_copy_real(E, T, n * n);
        } else {
            for (c = 0; c < n; ++c) crane_copy_real(E + n * c, T + n * c, m);
        }
    }
}

static inline crane_hkf_status crane_kf_expm(const crane_real *A, crane_real Ts, crane_real *Ad,
                                             int *squarings, int n)
{
    crane_real At[CRANE_KF_NN], Bs[CRANE_KF_NN], E[CRANE_KF_NN], T[CRANE_KF_NN], norm1 = 0.0;
    const int nn = n * n;
    int i, j, m = n, nsq = CRANE_HKF_EXPM_SQUARINGS;
    if (n < 1 || n > CRANE_KF_MAXN || A == NULL || Ad == NULL || !crane_kf_all_finite(A, nn) ||
        !isfinite(Ts))
        return CRANE_HKF_BAD_INPUT;
    for (i = 0; i < nn; ++i) At[i] = A[i] * Ts;
    for (j = 0; j < n; ++j) {
        crane_real c = 0.0;
        for (i = 0; i < n; ++i) c += R_FABS(At[i + n * j]);
        if (c > norm1) norm1 = c;
    }
    if (!(norm1 <= R_LDEXP(1.0, 60))) return CRANE_HKF_BAD_INPUT;
    /* beyond hkf's Taylor range: more squarings, same ||A Ts / 2^s||_1 <= 1/8 */
    while (R_LDEXP(norm1, -nsq) > CRANE_HKF_EXPM_TAYLOR_MAX / 16.0) ++nsq;
    for (i = 0; i < nn; ++i) Bs[i] = R_LDEXP(At[i], -nsq);
    /* Trailing rows of A that are zero (the offset-free filter's A_aug = [[A, B], [0, 0]]
     * has two): crane_kf_taylor computes only the other rows */
    while (m > 0) {
        int zero = 1;
        for (j = 0; j < n; ++j) zero &= A[(m - 1) + n * j] == 0.0;
        if (!zero) break;
        --m;
    }
    /* m == n as a constant: the loops' bounds stay known at compile time */
    if (m == n) crane_kf_taylor(Bs, E, T, n, n, nsq);
    else crane_kf_taylor(Bs, E, T, n, m, nsq);
    if (!crane_kf_all_finite(E, nn)) return CRANE_HKF_BAD_INPUT;
    crane_copy_real(Ad, E, nn);
    if (squarings != NULL) *squarings = nsq;
    return CRANE_HKF_OK;
}

static inline void crane_kf_propagate_covariance(const crane_real *Ad, const crane_real *P,
                                                 const crane_real *Q, crane_real *Po, int n)
{
    crane_real T[CRANE_KF_NN];
    int i, j, k;
    crane_kf_mul(Ad, P, T, n);
    for (j = 0; j < n; ++j) {
        for (i = 0; i < n; ++i) {
            crane_real a = 0.0;
            for (k = 0; k < n; ++k) a += T[i + n * k] * Ad[j + n * k];
            Po[i + n * j] = a + Q[i + n * j];
        }
    }
    crane_kf_symmetrise(Po, n);
}


/* x_next = `substeps` RK4 steps of h = Ts / substeps from x with u held (zero-order
 * hold), and (A, B) = crane_linearize(x, u) (Eq 33), on the model p of s. Scratch:
 * xs (6) and the generated functions' arg / res (8 each), iw / w. Returns
 * CRANE_HKF_BAD_INPUT if the generated model needs more scratch than reserved,
 * CRANE_HKF_DIVERGED if x_next or A is not finite. */
static inline crane_hkf_status crane_kf_model_step(const crane_hkf_settings *s,
                                                   const crane_real *x, const crane_real *u,
                                                   crane_real *x_next, crane_real *A, crane_real *B,
                                                   crane_real *xs, const crane_real **arg,
                                                   crane_real **res, int *iw, crane_real *wk)
{
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    crane_real h = s->Ts / (crane_real)s->substeps;
    int k;
    crane_rk4_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > CRANE_HKF_RK4_IW || sz_w > CRANE_HKF_RK4_W)
        return CRANE_HKF_BAD_INPUT;
    crane_linearize_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    if (sz_arg > 8 || sz_res > 8 || sz_iw > CRANE_HKF_RK4_IW || sz_w > CRANE_HKF_RK4_W)
        return CRANE_HKF_BAD_INPUT;
    crane_copy_real(x_next, x, 6);
    for (k = 0; k < s->substeps; ++k) {
        arg[0] = x_next;
        arg[1] = u;
        arg[2] = s->p;
        arg[3] = &h;
        res[0] = xs;
        if (crane_rk4_step(arg, res, iw, wk, 0) != 0) return CRANE_HKF_DIVERGED;
        crane_copy_real(x_next, xs, 6);
    }
    arg[0] = x;
    arg[1] = u;
    arg[2] = s->p;
    res[0] = A;
    res[1] = B;
    if (crane_linearize(arg, res, iw, wk, 0) != 0) return CRANE_HKF_DIVERGED;
    if (!crane_kf_all_finite(x_next, 6) || !crane_kf_all_finite(A, 36))
        return CRANE_HKF_DIVERGED;
    return CRANE_HKF_OK;
}

#endif /* CRANE_KF_CORE_H */
