/*
 * crane_dhkf: one sample of the offset-free (disturbance-augmented) H-infinity
 * Kalman filter for the two-cable 3-DOF crane, as dependency-free C99 (libm
 * only). Same arithmetic as crane_ctrl/offsetfree.py (DisturbanceFilter); the
 * Python wrapper is crane_ctrl/cbackend.py CDisturbanceFilter.
 *
 * Augmented state z = [x (6), d (2)] (8): the crane state of crane_hkf.h and a
 * constant input disturbance d = [d_x, d_y] N entering like u:
 *   xdot = f(x) + g(x) (u + d),   ddot = w_d (random walk)
 * Measured: y = C z = [x1, x3, x5] (3), as crane_hkf.
 *
 * Measurement update (Eq 70), crane_dhkf_update: the recursion of crane_hkf.h
 * on 8 states with W_aug = blockdiag(W, 0) (the H-infinity inflation acts on
 * the crane states only):
 *   P^- = L L';  S = I + sym(L' (C'R^-1 C - theta_bar W_aug) L) = Lc Lc'
 *   (fails -> CRANE_HKF_FILTER_CONDITION, or with hold = 1 theta_bar = 0 for
 *   that step and *fallback = 1);  P = sym(X'X), X = Lc^-1 L';
 *   K = P C'R^-1;  z = z^- + K (y - C z^-)
 * Time update (Eq 71, corrected), crane_dhkf_predict:
 *   x^-(k+1) = `substeps` RK4 steps of crane_rk4_step with u + d held, d kept
 *   A_aug = [[A, B], [0, 0]], (A, B) = crane_linearize(x(k), u(k) + d(k))
 *   A_d = expm(A_aug Ts): degree-10 Taylor (Horner) of expm(A_aug Ts / 2^s)
 *         squared s times, s = 4 while ||A_aug Ts||_1 <= 2 (offsetfree.py's
 *         in-graph expm). Above 2 offsetfree.py calls scipy.linalg.expm; here,
 *         as in crane_hkf.c, s = 4 + ceil(log2(||A_aug Ts||_1 / 2)) (same
 *         ||A_aug Ts / 2^s||_1 <= 1/8): not bit-identical to SciPy, ~1e-13.
 *   Q_aug = blockdiag(Q, q_x' Ts, q_y Ts) with the motion schedule of
 *         offsetfree.DisturbanceSettings.q_at on the corrected estimate z(k):
 *         s = min(1, (xdot_R / motion_speed)^2 + (thetadot / motion_rate)^2),
 *         q_x' = q_x_rest + (q_x - q_x_rest) s   (q_x_rest <= 0: q_x' = q_x)
 *   P^-(k+1) = sym(A_d P A_d' + Q_aug)
 *
 * Conventions as crane_hkf.h: crane_real, SI units, matrices column-major;
 *   z 8: [x_R, xdot_R, y_R, ydot_R, theta, thetadot, d_x N, d_y N]
 *   P 8x8 (64) symmetric covariance of z. The caller builds P^-(0) (e.g.
 *   blockdiag(P0, diag(P0_d))) and z^-(0) (e.g. [x0_hat, 0, 0]).
 * Memory: no heap, no global or static mutable state; scratch in a
 * caller-owned crane_dhkf_work. Stack: the 8x8 temporaries of the shared update
 * (crane_kf_core.h; not measured for this entry point: the 6-state filter's
 * crane_hkf_step needs about 5.4 KB on Cortex-M4).
 * Failure: statuses are crane_hkf_status (crane_hkf.h). On anything but
 * CRANE_HKF_OK z_hat and P are left untouched (no NaN is ever written);
 * *fallback (if not NULL) is written on every return.
 * Input range and work struct: as crane_hkf.h ("Input range", "Work struct"),
 * with z_hat (8) and P (8x8) in place of x_hat and P, and q[i] > 0,
 * motion_speed > 0, motion_rate > 0, q_x_rest finite.
 */
#ifndef CRANE_DHKF_H
#define CRANE_DHKF_H

#include <stddef.h>

#include "crane_hkf.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CRANE_DHKF_NZ 8

/* Filter constants (fill every field; nothing is precomputed). */
typedef struct {
    crane_hkf_settings base; /* p, W (6x6), Q (6x6, crane-state block per sample), R,
                                theta_bar, Ts, substeps, hold: as crane_hkf */
    crane_real q[2];             /* random-walk intensities (q_x, q_y) N^2/s (q_x while
                                moving), > 0; per sample Q_d = diag(q) Ts */
    crane_real q_x_rest;         /* intensity of d_x at rest N^2/s; <= 0: no schedule */
    crane_real motion_speed;     /* scale of xdot_R in the motion indicator m/s, > 0 */
    crane_real motion_rate;      /* scale of thetadot rad/s, > 0 */
} crane_dhkf_settings;

/* Scratch, owned by the caller (one per filter); any content, no initialisation
 * needed (crane_hkf.h, "Work struct"). */
typedef struct {
    crane_real x[6], xn[6], ud[2], A[36], B[12], Aa[64], Ad[64], P[64], T[64];
    crane_real w[CRANE_HKF_RK4_W];
    int iw[CRANE_HKF_RK4_IW];
    const crane_real *arg[8];
    crane_real *res[8];
} crane_dhkf_work;

/* sizeof(crane_dhkf_work), for callers (e.g. ctypes) that allocate it opaquely. */
CRANE_API size_t crane_dhkf_work_size(void);

/*
 * Measurement update (Eq 70) at one sample.
 *   y[3]       measurement [x_R m, y_R m, theta rad]
 *   z_hat[8]   in: z^-(k); out: corrected z(k)                        (written on OK)
 *   P[64]      in: P^-(k) (lower triangle read by the Cholesky); out: posterior (on OK)
 *   fallback   out, may be NULL: 1 if theta_bar = 0 was used (hold), else 0
 */
CRANE_API crane_hkf_status crane_dhkf_update(const crane_dhkf_settings *s, const crane_real y[3],
                                             crane_real z_hat[8], crane_real P[64], int *fallback,
                                             crane_dhkf_work *work);

/*
 * Time update (Eq 71, corrected) over one sample with u held (the model sees u + d).
 *   u[2]       input [F1, F2] N applied over [k Ts, (k+1) Ts]
 *   z_hat[8]   in: corrected z(k); out: z^-(k+1)                     (written on OK)
 *   P[64]      in: posterior; out: P^-(k+1) = sym(A_d P A_d' + Q_aug)  (written on OK)
 */
CRANE_API crane_hkf_status crane_dhkf_predict(const crane_dhkf_settings *s, const crane_real u[2],
                                              crane_real z_hat[8], crane_real P[64], crane_dhkf_work *work);

/*
 * A_d = expm(A Ts) for an 8x8 A (column-major) by the method above.
 *   squarings, may be NULL: out, the number of squarings (4 up to ||A Ts||_1 = 2).
 * CRANE_HKF_BAD_INPUT for non-finite A or Ts, or ||A Ts||_1 > 2^60.
 */
CRANE_API crane_hkf_status crane_dhkf_expm(const crane_real A[64], crane_real Ts, crane_real Ad[64],
                                           int *squarings);

#ifdef __cplusplus
}
#endif

#endif /* CRANE_DHKF_H */
