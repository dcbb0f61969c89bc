/*
 * crane_dhkf.c: the offset-free (disturbance-augmented, 8-state) H-infinity
 * Kalman filter step (see crane_dhkf.h). Hand-written C99; the model
 * (crane_rk4_step, crane_linearize) comes from generated/c/crane_model.c, the
 * update, expm and covariance propagation from crane_kf_core.c (shared with
 * crane_hkf.c). Same math, in the same order, as crane_ctrl/offsetfree.py
 * (DisturbanceFilter.update / .predict, _propagator, DisturbanceSettings.q_at)
 * and as crane_hkf.c on 6 states.
 */
#include "crane_dhkf.h"

#include <math.h>

#include "crane_kf_core.h"
#include "crane_model.h"

#define NX 6
#define NZ 8
#define NY 3

size_t crane_dhkf_work_size(void) { return sizeof(crane_dhkf_work); }

static int settings_ok(const crane_dhkf_settings *ds)
{
    int i;
    if (ds == NULL || !crane_kf_settings_ok(&ds->base)) return 0;
    for (i = 0; i < 2; ++i) {
        if (!(isfinite(ds->q[i]) && ds->q[i] > 0.0)) return 0;
    }
    if (!isfinite(ds->q_x_rest)) return 0;
    if (!(isfinite(ds->motion_speed) && ds->motion_speed > 0.0)) return 0;
    if (!(isfinite(ds->motion_rate) && ds->motion_rate > 0.0)) return 0;
    return 1;
}

/* The update into zo / Po: the shared update with W_aug = blockdiag(W, 0) (the
 * H-infinity inflation acts on the crane states only). */
static crane_hkf_status update_into(const crane_dhkf_settings *ds, const crane_real *y,
                                    const crane_real *z, const crane_real *P, crane_real *zo,
                                    crane_real *Po, int *fb)
{
    crane_real W[NZ * NZ];
    int i, j;
    crane_zero_real(W, NZ * NZ);
    for (j = 0; j < NX; ++j) {
        for (i = 0; i < NX; ++i) W[i + NZ * j] = ds->base.W[i + NX * j];
    }
    return crane_kf_update(&ds->base, W, NZ, y, z, P, zo, Po, fb);
}

crane_hkf_status crane_dhkf_expm(const crane_real A[64], crane_real Ts, crane_real Ad[64],
                                 int *squarings)
{
    return crane_kf_expm(A, Ts, Ad, squarings, NZ);
}

/* Intensity of d_x over the next sample (DisturbanceSettings.q_at) at the corrected z. */
static crane_real q_x_at(const crane_dhkf_settings *ds, const crane_real *z)
{
    crane_real a, b, m;
    if (!(ds->q_x_rest > 0.0)) return ds->q[0];
    a = z[1] / ds->motion_speed;
    b = z[5] / ds->motion_rate;
    m = a * a + b * b;
    if (m > 1.0) m = 1.0; /* min(1, .); m is finite (z finite, scales > 0) or +inf */
    return ds->q_x_rest + (ds->q[0] - ds->q_x_rest) * m;
}

/* The time update into zo / Po. */
static crane_hkf_status predict_into(const crane_dhkf_settings *ds, const crane_real *u,
                                     const crane_real *z, const crane_real *P, crane_real *zo,
                                     crane_real *Po, crane_dhkf_work *w)
{
    const crane_hkf_settings *s = &ds->base;
    crane_hkf_status st;
    int i, j;
    /* the model sees u + d, both held over the sample; A_aug = [[A, B], [0, 0]] at
     * (x(k), u(k) + d(k)) */
    w->ud[0] = u[0] + z[NX];
    w->ud[1] = u[1] + z[NX + 1];
    st = crane_kf_model_step(s, z, w->ud, w->x, w->A, w->B, w->xn, w->arg, w->res, w->iw,
                             w->w);
    if (st != CRANE_HKF_OK) return st;
    if (!crane_kf_all_finite(w->B, 12)) return CRANE_HKF_DIVERGED;
    crane_zero_real(w->Aa, NZ * NZ);
    for (j = 0; j < NX; ++j) {
        for (i = 0; i < NX; ++i) w->Aa[i + NZ * j] = w->A[i + NX * j];
    }
    for (j = 0; j < 2; ++j) {
        for (i = 0; i < NX; ++i) w->Aa[i + NZ * (NX + j)] = w->B[i + NX * j];
    }
    if (crane_dhkf_expm(w->Aa, s->Ts, w->Ad, NULL) != CRANE_HKF_OK) return CRANE_HKF_DIVERGED;
    /* P^-(k+1) = sym(A_d P A_d' + Q_aug), Q_aug = blockdiag(Q, diag(q_x(z), q_y) Ts) */
    crane_zero_real(w->T, NZ * NZ);
    for (j = 0; j < NX; ++j) {
        for (i = 0; i < NX; ++i) w->T[i + NZ * j] = s->Q[i + NX * j];
    }
    w->T[NX + NZ * NX] = q_x_at(ds, z) * s->Ts;
    w->T[(NX + 1) + NZ * (NX + 1)] = ds->q[1] * s->Ts;
    crane_kf_propagate_covariance(w->Ad, P, w->T, w->P, NZ);
    if (!crane_kf_all_finite(w->P, 64)) return CRANE_HKF_DIVERGED;
    crane_copy_real(zo, w->x, NX);
    zo[NX] = z[NX];
    zo[NX + 1] = z[NX + 1];
    crane_copy_real(Po, w->P, NZ * NZ);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_dhkf_update(const crane_dhkf_settings *s, const crane_real y[3],
                                   crane_real z_hat[8], crane_real P[64], int *fallback,
                                   crane_dhkf_work *work)
{
    crane_real zo[8], Po[64];
    int fb = 0;
    crane_hkf_status st;
    if (fallback != NULL) *fallback = 0;
    if (work == NULL || y == NULL || z_hat == NULL || P == NULL || !settings_ok(s) ||
        !crane_kf_measurement_ok(y) || !crane_kf_all_finite(z_hat, NZ) ||
        !crane_kf_all_finite(P, 64))
        return CRANE_HKF_BAD_INPUT;
    st = update_into(s, y, z_hat, P, zo, Po, &fb);
    if (fallback != NULL) *fallback = fb;
    if (st != CRANE_HKF_OK) return st;
    crane_copy_real(z_hat, zo, NZ);
    crane_copy_real(P, Po, NZ * NZ);
    return CRANE_HKF_OK;
}

crane_hkf_status crane_dhkf_predict(const crane_dhkf_settings *s, const crane_real u[2],
                                    crane_real z_hat[8], crane_real P[64], crane_dhkf_work *work)
{
    crane_real zo[8], Po[64];
    crane_hkf_status st;
    if (work == NULL || u == NULL || z_hat == NULL || P == NULL || !settings_ok(s) ||
        !crane_kf_all_finite(u, 2) || !crane_kf_all_finite(z_hat, NZ) ||
        !crane_kf_all_finite(P, 64))
        return CRANE_HKF_BAD_INPUT;
    st = predict_into(s, u, z_hat, P, zo, Po, work);
    if (st != CRANE_HKF_OK) return st;
    crane_copy_real(z_hat, zo, NZ);
    crane_copy_real(P, Po, NZ * NZ);
    return CRANE_HKF_OK;
}
