/*
 * crane_hkf: one sample of the H-infinity Kalman filter (paper Section 5.2,
 * Eqs 70-71) for the two-cable 3-DOF crane, as dependency-free C99 (libm
 * only). Same arithmetic as crane_ctrl/hkf.py (HInfKalmanFilter); the Python
 * wrapper is crane_ctrl/cbackend.py CHKF.
 *
 * Measured: y = C x = [x1, x3, x5] = [x_R m, y_R m, theta rad] (3).
 *
 * Measurement update (Eq 70), crane_hkf_update:
 *   P^- = L L' (Cholesky; fails -> CRANE_HKF_NOT_PD)
 *   S   = I + sym(L' (C'R^-1 C - theta_bar W) L); S PD <=> the paper's
 *         condition P^-^-1 - theta_bar W + C'R^-1 C > 0 (Cholesky S = Lc Lc')
 *         fails -> CRANE_HKF_FILTER_CONDITION, or with hold = 1 the step
 *         uses theta_bar = 0 (S = I + sym(L' C'R^-1 C L)) and sets *fallback = 1
 *   P   = sym(X' X), X = Lc^-1 L'   (= P^- D(k), the posterior covariance)
 *   K   = P C' R^-1,  xhat = xhat^- + K (y - C xhat^-)
 * Time update (Eq 71 as corrected in hkf.py), crane_hkf_predict:
 *   xhat^-(k+1) = `substeps` RK4 steps of the generated crane_rk4_step,
 *                 h = Ts / substeps, u held (zero-order hold)
 *   A = crane_linearize(xhat(k), u(k), p) (continuous Jacobian, Eq 33)
 *   A_d = expm(A Ts): degree-10 Taylor polynomial (Horner) of expm(A Ts / 2^s)
 *         squared s times, s = 4 while ||A Ts||_1 <= 2 (hkf.py's in-graph
 *         expm, EXPM_ORDER / EXPM_SQUARINGS / EXPM_TAYLOR_MAX). Above 2,
 *         hkf.py calls scipy.linalg.expm (Pade 13); here s is raised to
 *         4 + ceil(log2(||A Ts||_1 / 2)) so that ||A Ts / 2^s||_1 <= 1/8 as
 *         in the nominal range: truncation error ~1e-16 relative, agreement
 *         with scipy to ~1e-13 (tests/test_clib.py), not bit-identical.
 *   P^-(k+1) = sym(A_d P A_d' + Q)
 * sym(X) = (X + X') / 2.
 *
 * Conventions: all arrays crane_real (crane_real.h: double; float in the
 * CRANE_FLOAT32 build), dense, matrices COLUMN-MAJOR (element
 * (i, j) of an n-row matrix is M[i + n*j]); SI units.
 *   x (xhat)  6: [x_R m, xdot_R m/s, y_R m (up), ydot_R m/s, theta rad, thetadot rad/s]
 *   u         2: [F1 N (on the cart along x), F2 N (along y)]
 *   y         3: [x_R m, y_R m, theta rad] (noisy measurement)
 *   p         4: [M kg (cart), m kg (payload), L3 m (link), g m/s^2], all > 0
 *   P         6x6 (36) symmetric covariance, units of x_i x_j
 *
 * Memory: no heap allocation, no global or static mutable state; scratch in
 * a caller-owned crane_hkf_work (one per filter). Stack: about 5.4 KB on
 * Cortex-M4 (the 8x8 temporaries of the shared update in crane_kf_core.h;
 * measured by tests/firmware.py), no recursion.
 *
 * Failure: every entry point returns a crane_hkf_status. On anything but
 * CRANE_HKF_OK the caller's x_hat, P and x_post are left untouched (no NaN is
 * ever written); *fallback (if not NULL) is written on every return (0 unless
 * the hold fallback was used).
 *
 * Input range (anything outside it returns CRANE_HKF_BAD_INPUT before any
 * arithmetic, nothing written but *fallback = 0): no NULL pointer except
 * fallback / x_post; every number of y, u, x_hat, P and the settings finite;
 * |y_i| <= CRANE_HKF_Y_MAX; p[i] > 0, theta_bar >= 0, Ts > 0,
 * 1 <= substeps <= CRANE_HKF_MAX_SUBSTEPS, hold 0 or 1; R positive definite
 * (checked by Cholesky). Inside the range every result is either CRANE_HKF_OK
 * with finite outputs or a failure status (NOT_PD, FILTER_CONDITION,
 * DIVERGED) with the outputs untouched; x_hat and P are the filter's own
 * state and are not range-limited (a diverging estimate ends in DIVERGED).
 *
 * Work struct: pure scratch. Every entry point writes each scratch entry it
 * reads before reading it, so its content on entry (uninitialised stack,
 * stale results of another filter, NaN fill) never changes a result or a
 * status, and it needs no initialisation (tests/test_clib_contract.py runs
 * the steps under valgrind with garbage-filled stack and work memory).
 */
#ifndef CRANE_HKF_H
#define CRANE_HKF_H

#include <stddef.h>

#include "crane_real.h"
#include "crane_version.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CRANE_HKF_NX 6
#define CRANE_HKF_NU 2
#define CRANE_HKF_NY 3
#define CRANE_HKF_NP 4
#define CRANE_HKF_EXPM_ORDER 10      /* hkf.EXPM_ORDER */
#define CRANE_HKF_EXPM_SQUARINGS 4   /* hkf.EXPM_SQUARINGS */
#define CRANE_HKF_EXPM_TAYLOR_MAX 2.0 /* hkf.EXPM_TAYLOR_MAX (||A Ts||_1) */
#define CRANE_HKF_MAX_SUBSTEPS 10000
#define CRANE_HKF_Y_MAX 1e6          /* largest |y_i| accepted (m, m, rad); hkf.Y_MAX */
#define CRANE_HKF_RK4_W 8            /* >= crane_rk4_step_work sz_w (0 today), checked */
#define CRANE_HKF_RK4_IW 8           /* >= sz_iw, checked */

typedef enum {
    CRANE_HKF_OK = 0,
    CRANE_HKF_FILTER_CONDITION = 1, /* P^-^-1 - theta_bar W + C'R^-1 C not PD (theta_bar too
                                       large) and hold == 0 */
    CRANE_HKF_NOT_PD = 2,           /* predicted covariance P^- (input P) not PD (Cholesky) */
    CRANE_HKF_BAD_INPUT = 3,        /* NULL pointer, non-finite entry, Ts / p / substeps /
                                       theta_bar out of range, R not PD */
    CRANE_HKF_DIVERGED = 4          /* propagated estimate or Jacobian A not finite */
} crane_hkf_status;

/* Filter constants (fill every field; nothing is precomputed). */
typedef struct {
    crane_real p[4];      /* filter model parameters [M, m, L3, g], > 0 */
    crane_real W[36];     /* 6x6 symmetric PSD weight W of Eq 70, column-major */
    crane_real Q[36];     /* 6x6 process covariance Q (discrete, per sample), column-major */
    crane_real R[9];      /* 3x3 measurement covariance R, symmetric PD, column-major */
    crane_real theta_bar; /* H-infinity level of Eq 70, >= 0 (0: extended Kalman filter) */
    crane_real Ts;        /* sampling period s, > 0 */
    int substeps;     /* RK4 substeps per sample, 1..CRANE_HKF_MAX_SUBSTEPS */
    int hold;         /* 0: condition failure -> CRANE_HKF_FILTER_CONDITION;
                         1: use theta_bar = 0 for that step, *fallback = 1 */
} crane_hkf_settings;

/* Scratch, owned by the caller (one per filter); any content, no initialisation
 * needed (see "Work struct" above). */
typedef struct {
    crane_real x[6], xn[6], A[36], B[12], Ad[36], P[36], T[36];
    crane_real w[CRANE_HKF_RK4_W];
    int iw[CRANE_HKF_RK4_IW];
    const crane_real *arg[8];
    crane_real *res[8];
} crane_hkf_work;

/* sizeof(crane_hkf_work), for callers (e.g. ctypes) that allocate it opaquely. */
CRANE_API size_t crane_hkf_work_size(void);

/*
 * Measurement update (Eq 70) at one sample.
 *   s          filter constants (theta_bar, W, R, hold used here)
 *   y[3]       measurement [x_R m, y_R m, theta rad]
 *   x_hat[6]   in: prior estimate xhat^-(k); out: corrected xhat(k)   (written on OK)
 *   P[36]      in: predicted covariance P^-(k), 6x6 symmetric, column-major (lower
 *              triangle read by the Cholesky); out: posterior P^-(k) D(k) (written on OK)
 *   fallback   out, may be NULL: 1 if theta_bar = 0 was used (hold), else 0
 *   work       scratch, not NULL
 */
CRANE_API crane_hkf_status crane_hkf_update(const crane_hkf_settings *s, const crane_real y[3],
                                            crane_real x_hat[6], crane_real P[36], int *fallback,
                                            crane_hkf_work *work);

/*
 * Time update (Eq 71, corrected) over one sample with u held.
 *   s          filter constants (p, Q, Ts, substeps used here)
 *   u[2]       input [F1, F2] N applied over [k Ts, (k+1) Ts]
 *   x_hat[6]   in: corrected xhat(k); out: predicted xhat^-(k+1)        (written on OK)
 *   P[36]      in: posterior covariance; out: P^-(k+1) = sym(A_d P A_d' + Q) (on OK)
 *   work       scratch, not NULL
 */
CRANE_API crane_hkf_status crane_hkf_predict(const crane_hkf_settings *s, const crane_real u[2],
                                             crane_real x_hat[6], crane_real P[36], crane_hkf_work *work);

/*
 * One full sample: update with y(k), then predict with u(k). All or nothing:
 * on any failure nothing is written except *fallback.
 *   x_hat[6]   in: xhat^-(k); out: xhat^-(k+1)
 *   P[36]      in: P^-(k);    out: P^-(k+1)
 *   x_post[6]  out, may be NULL: corrected estimate xhat(k) (what the controller uses)
 */
CRANE_API crane_hkf_status crane_hkf_step(const crane_hkf_settings *s, const crane_real y[3],
                                          const crane_real u[2], crane_real x_hat[6], crane_real P[36],
                                          crane_real x_post[6], int *fallback, crane_hkf_work *work);

/*
 * A_d = expm(A Ts) by the method described above (Taylor 10 + squarings).
 *   A[36] 6x6 column-major, Ts > 0 s, Ad[36] out (written on OK).
 *   squarings, may be NULL: out, the number of squarings used (4 up to ||A Ts||_1 = 2).
 * CRANE_HKF_BAD_INPUT for non-finite A or Ts, or ||A Ts||_1 > 2^60.
 */
CRANE_API crane_hkf_status crane_hkf_expm(const crane_real A[36], crane_real Ts, crane_real Ad[36],
                                          int *squarings);

/* Short English name of a status ("ok", "filter condition", ...). */
CRANE_API const char *crane_hkf_status_name(crane_hkf_status status);

#ifdef __cplusplus
}
#endif

#endif /* CRANE_HKF_H */
