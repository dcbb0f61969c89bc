/*
 * crane_hkf.c: the H-infinity Kalman filter step (see crane_hkf.h).
 * Hand-written C99; the model (crane_rk4_step, crane_linearize) comes from
 * generated/c/crane_model.c, the update, expm and covariance propagation from
 * crane_kf_core.c (shared with the 8-state crane_dhkf.c). Same math, in the
 * same order, as crane_ctrl/hkf.py (HInfKalmanFilter.update / .predict,
 * _propagator).
 */
#include "crane_hkf.h"

#include <math.h>

#include "crane_kf_core.h"
#include "crane_model.h"

#define N 6
#define NY 3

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

crane_hkf_status crane_hkf_expm(const crane_real A[36], crane_real Ts, crane_real Ad[36], int *squarings)
{
    return crane_kf_expm(A, Ts, Ad, squarings, N);
}

/* The time update into xo / Po. */
static crane_hkf_status predict_into(const crane_hkf_settings *s, const crane_real *u,
                                     const crane_real *x_hat, const crane_real *P, crane_real *xo,
                                     crane_real *Po, crane_hkf_work *w)
{
    /* xhat^-(k+1): RK4 substeps with u held (Eq 71, corrected); A at (xhat(k), u(k)) */
    crane_hkf_status st = crane_kf_model_step(s, x_hat, u, w->x, w->A, w->B, w->xn, w->arg,
                                              w->res, w->iw, w->w);
    if (st != CRANE_HKF_OK) return st;
    st = crane_hkf_expm(w->A, s->Ts, w->Ad, NULL);
    if (st != CRANE_HKF_OK) return CRANE_HKF_DIVERGED;
    /* P^-(k+1) = sym(A_d P A_d' + Q) */
    crane_kf_propagate_covariance(w->Ad, P, s->Q, w->P, N);
    if (!crane_kf_all_finite(w->P, 36)) return CRANE_HKF_DIVERGED;
    crane_copy_real(xo, w->x, N);
    crane_copy_real(Po, w->P, N * N);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_hkf_update(const crane_hkf_settings *s, const crane_real y[3],
                                  crane_real x_hat[6], crane_real P[36], int *fallback,
                                  crane_hkf_work *work)
{
    crane_real xo[6], Po[36];
    int fb = 0;
    crane_hkf_status st;
    if (fallback != NULL) *fallback = 0;
    if (work == NULL || y == NULL || x_hat == NULL || P == NULL || !crane_kf_settings_ok(s) ||
        !crane_kf_measurement_ok(y) || !crane_kf_all_finite(x_hat, N) ||
        !crane_kf_all_finite(P, 36))
        return CRANE_HKF_BAD_INPUT;
    st = crane_kf_update(s, s->W, N, y, x_hat, P, xo, Po, &fb);
    if (fallback != NULL) *fallback = fb;
    if (st != CRANE_HKF_OK) return st;
    crane_copy_real(x_hat, xo, N);
    crane_copy_real(P, Po, N * N);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_hkf_predict(const crane_hkf_settings *s, const crane_real u[2],
                                   crane_real x_hat[6], crane_real P[36], crane_hkf_work *work)
{
    crane_real xo[6], Po[36];
    crane_hkf_status st;
    if (work == NULL || u == NULL || x_hat == NULL || P == NULL || !crane_kf_settings_ok(s) ||
        !crane_kf_all_finite(u, 2) || !crane_kf_all_finite(x_hat, N) ||
        !crane_kf_all_finite(P, 36))
        return CRANE_HKF_BAD_INPUT;
    st = predict_into(s, u, x_hat, P, xo, Po, work);
    if (st != CRANE_HKF_OK) return st;
    crane_copy_real(x_hat, xo, N);
    crane_copy_real(P, Po, N * N);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_hkf_step(const crane_hkf_settings *s, const crane_real y[3],
                                const crane_real u[2], crane_real x_hat[6], crane_real P[36],
                                crane_real x_post[6], int *fallback, crane_hkf_work *work)
{
    crane_real xc[6], Pc[36], xo[6], Po[36];
    int fb = 0;
    crane_hkf_status st;
    if (fallback != NULL) *fallback = 0;
    if (work == NULL || y == NULL || u == NULL || x_hat == NULL || P == NULL ||
        !crane_kf_settings_ok(s) || !crane_kf_measurement_ok(y) ||
        !crane_kf_all_finite(u, 2) || !crane_kf_all_finite(x_hat, N) ||
        !crane_kf_all_finite(P, 36))
        return CRANE_HKF_BAD_INPUT;
    st = crane_kf_update(s, s->W, N, y, x_hat, P, xc, Pc, &fb);
    if (fallback != NULL) *fallback = fb;
    if (st != CRANE_HKF_OK) return st;
    st = predict_into(s, u, xc, Pc, xo, Po, work);
    if (st != CRANE_HKF_OK) return st;
    if (x_post != NULL) crane_copy_real(x_post, xc, N);
    crane_copy_real(x_hat, xo, N);
    crane_copy_real(P, Po, N * N);
    return CRANE_HKF_OK;
}
