/*
 * crane_sim: a whole closed-loop run in C (the loop of crane_ctrl/loop.py
 * run_loop): the nonlinear plant (generated crane_rk4_step, zero-order hold),
 * the optional H-infinity Kalman filter (crane_hkf.h) or the offset-free
 * disturbance-augmented filter (crane_dhkf.h) and the H-infinity control step
 * (crane_hinf.h), sample by sample. crane_sim_run is the paper's loop
 * (offset_free=False), crane_sim_run_offset_free the offset-free one. For
 * firmware-in-the-loop checks, Monte Carlo runs and the benchmark's "10 s
 * closed loop with the C backend"; the Python wrapper is crane_ctrl/cbackend.py
 * run_loop_c, equal to run_loop with CHinfController to round-off (tests/test_clib.py).
 *
 * Per sample k = 0 .. n-1 (t = k Ts):
 *   with the filter: y = [x1, x3, x5] + noise[k]; crane_hkf_update -> xhat(k)
 *   without:         xhat(k) = x(k) (true state feedback)
 *   u(k) = crane_hinf_step(xhat(k), u(k-1), x_d[k], u_ff[k]) with P warm from
 *          k-1; u(-1) = the holding input [0, (M + m) g] of the model
 *   a step that fails (not converged / no solution) is retried once from a
 *   cold start (crane_hinf_cold_start at the same point: the Python path's
 *   SciPy fallback); if that fails too, hold = 1 keeps the last K (flags[k]
 *   records it) and hold = 0 stops the run with CRANE_SIM_CONTROL_FAILED;
 *   with n_rho_fallback > 0, before holding: the same (step, then cold start) at
 *   rho x rho_fallback[j], j = 0, 1, ...; the first that succeeds gives K (flags[k]
 *   records FLAG_RHO_RAISED and j + 1; P warm from the last good sample each time);
 *   with rho_backoff > 0 a rung counts only if rho x rho_fallback[j] / (1 + rho_backoff)
 *   solves first (the rung then starts from that probe's P), and rho itself only if
 *   rho / (1 + rho_backoff) solves after it (from its P; its result kept as it was)
 *   a step that ends on its iteration cap (CRANE_BUDGET_EXHAUSTED, tuning.max_iter)
 *   is treated alike and flagged CRANE_SIM_FLAG_BUDGET: the cold start's own caps
 *   bound the sample's time (docs/speed.md)
 *   x(k+1) = `substeps` RK4 steps of h = Ts / substeps with u(k) held, on the
 *            plant parameters (which may differ from the model's)
 *   with tension_projection: u(k) <- crane_project_input (crane_cables.h) at xhat(k)
 *            with the controller's model, before it is applied, recorded and used
 *            as u(k-1) / by the filter's prediction
 *   with the filter: crane_hkf_predict(u(k))
 * Offset-free (crane_sim_run_offset_free; loop.py with offset_free=True): the
 * 8-state filter crane_dhkf always runs, z^-(0) = [x0 with zero velocities, 0, 0]:
 *   y = [x1, x3, x5] + noise[k] (use_filter = 1) or the exact [x1, x3, x5]
 *   (use_filter = 0: ideal sensing, only d_hat is used); crane_dhkf_update -> z(k)
 *   xhat(k) = z(k)[0..5] (use_filter = 1) or x(k) (use_filter = 0)
 *   u(k) = crane_hinf_step(xhat(k), u(k-1), x_d[k], u_ff[k] - d_hat(k))
 *   d_hat(k) = z(k)[6..7] is returned in D_hat[2 k .. 2 k + 1]
 *   after the plant: crane_dhkf_predict(u(k))
 * At k = 0 the controller's P comes from crane_hinf_cold_start at
 * (xhat(0), u(-1)) unless P_init is given.
 *
 * Conventions as crane_hinf.h: column-major 6x6 / 6x2 matrices; trajectories
 * are sample-major: X[6 k + i] is state i at sample k.
 * Memory: no heap, no globals; scratch in a caller-owned crane_sim_work.
 * On any status the outputs of samples 0 .. *n_done - 1 are valid.
 */
#ifndef CRANE_SIM_H
#define CRANE_SIM_H

#include "crane_hinf.h"
#include "crane_cables.h"
#include "crane_dhkf.h"
#include "crane_hkf.h"

#ifdef CRANE_FLOAT32 /* its plant and outputs are double: crane_real.h */
#error "crane_sim (the closed loop in C) is built in double only; the float32 build is crane_hinf, crane_hkf, crane_dhkf and crane_cables"
#endif

#ifdef __cplusplus
extern "C" {
#endif

#define CRANE_SIM_MAX_SUBSTEPS 10000
#define CRANE_SIM_MAX_RHO_FALLBACK 8 /* most factors in crane_sim_config.rho_fallback */

typedef enum {
    CRANE_SIM_OK = 0,
    CRANE_SIM_CONTROL_FAILED = 1, /* control step and cold start failed, hold == 0 */
    CRANE_SIM_FILTER_FAILED = 2,  /* crane_hkf_update / predict did not return OK */
    CRANE_SIM_DIVERGED = 3,       /* plant state not finite */
    CRANE_SIM_BAD_INPUT = 4,      /* NULL pointer, n < 1, Ts / substeps / p out of range,
                                     non-finite x0 / x_d / u_ff / noise */
    CRANE_SIM_TENSION_SINGULAR = 5 /* tension_projection: the cart estimate is on a motor
                                     or the line through the motors (no tension map) */
} crane_sim_status;

/* Per-sample flags, OR-ed into flags[k] (0: nothing to report). */
#define CRANE_SIM_FLAG_COLD 1     /* crane_hinf_step failed; the cold start at the same point
                                     succeeded and gave K */
#define CRANE_SIM_FLAG_HELD 2     /* both failed; the last K was kept (hold = 1) */
#define CRANE_SIM_FLAG_FILTER 4   /* the filter update used theta_bar = 0 (filter hold) */
#define CRANE_SIM_FLAG_PROJECTED 8 /* the tension projection changed u(k) */
#define CRANE_SIM_FLAG_BUDGET 16  /* crane_hinf_step ended on its iteration cap
                                     (CRANE_BUDGET_EXHAUSTED); with FLAG_COLD or FLAG_HELD */
#define CRANE_SIM_FLAG_RHO_RAISED 32 /* solved at rho x rho_fallback[j]: j + 1 is in the
                                     bits from CRANE_SIM_RHO_RUNG_SHIFT up */
#define CRANE_SIM_FLAG_BACKED_OFF 64 /* rho itself solved but not rho / (1 + rho_backoff):
                                     the ladder gave K (with FLAG_RHO_RAISED) or FLAG_HELD */
#define CRANE_SIM_FLAG_TORQUE_LIMITED 128 /* cables.torque_limit: a winch torque limit
                                     shaped u(k) (with FLAG_PROJECTED) */
#define CRANE_SIM_FLAG_TORQUE_INFEASIBLE 256 /* cables.torque_limit: no tension in the band
                                     met the torque limit; u(k) is the tension
                                     projection (FLAG_PROJECTED if it moved u) */
#define CRANE_SIM_RHO_RUNG_SHIFT 9

typedef struct {
    double p_model[4];  /* the controller's (and filter's) model [M, m, L3, g], > 0 */
    double p_plant[4];  /* the simulated crane, > 0 */
    double Ts;          /* sampling period s, > 0 */
    int substeps;       /* plant RK4 substeps per sample, 1..CRANE_SIM_MAX_SUBSTEPS */
    int n;              /* number of samples, >= 1 */
    int use_filter;     /* 1: feedback on the filter estimate, 0: on the true state
                           (offset-free: the filter still runs, on exact measurements) */
    int hold;           /* 1: keep the last K when a sample has no solution, 0: stop */
    int mass_estimate;  /* offset-free loop only: the controller's model mass follows the
                           weight error of d_hat (offsetfree.estimated_params):
                           0 none, 1 cart (M_hat = M - d_y / g), 2 payload (m_hat =
                           m - d_y / g), clipped to mass_range x the model's value */
    double mass_range[2]; /* with mass_estimate: the clip [lo, hi] as factors of the
                           model's mass, 0 < lo <= hi, finite (the caller's constant,
                           offsetfree.MASS_ESTIMATE_RANGE; no copy of it here) */
    int tension_projection; /* 1: u(k) <- crane_project_input(&cables, xhat(k), the
                           controller's model p, u(k)) (crane_cables.h): the closest input
                           whose cable tensions are in cables.tension_band and, with
                           cables.torque_limit, whose winch torques are within their
                           limit; flags[k] records it (FLAG_PROJECTED, FLAG_TORQUE_*);
                           0: off */
    crane_cable_limits cables; /* with tension_projection: the motors, the band, the drums */
    int n_rho_fallback; /* rho scheduling: 0 off, else the number of factors below */
    double rho_fallback[CRANE_SIM_MAX_RHO_FALLBACK]; /* factors > 1, strictly increasing
                           (the caller's, settings.RHO_FALLBACK; no copy here): a sample
                           without solution at tuning->rho is solved again (warm step, then
                           cold start) at tuning->rho x each, first success kept, flagged
                           CRANE_SIM_FLAG_RHO_RAISED; each try has its own iteration caps */
    double rho_backoff; /* rho scheduling, >= 0, finite (loop.rho_backoff): a rung
                           tuning->rho x f is used only if tuning->rho x f / (1 + rho_backoff)
                           solves too (a probe, the same warm step then cold start, whose P
                           the rung starts from), i.e. the point's feasibility bound is that
                           far below the rung: near the bound the gain grows without limit;
                           with n_rho_fallback > 0 tuning->rho itself likewise: after it
                           solved, its probe from its P, then P, K, u and the step's work
                           as after the solve (FLAG_BACKED_OFF and the ladder from the
                           state before it if the probe fails); 0: the first rung that
                           solves */
} crane_sim_config;

/* The controller's state around the probe of rho itself (rho_backoff > 0). */
typedef struct {
    crane_hinf_work hinf;
    double P[36], K[12], u[2];
} crane_sim_snapshot;

typedef struct {
    crane_hinf_work hinf;
    crane_hkf_work hkf;
    crane_dhkf_work dhkf;
    crane_hinf_info info;
    crane_sim_snapshot before, solved; /* before the try at rho, after it */
} crane_sim_work;

CRANE_API size_t crane_sim_work_size(void);

/*
 * One closed-loop run.
 *   cfg, tuning      run and controller constants
 *   filter           filter constants (used when cfg->use_filter), else may be NULL
 *   P0_filter[36]    initial filter covariance P^-(0) (use_filter), else may be NULL
 *   x0[6]            true initial state; the filter starts from it with zero velocities
 *   x_d[6 n]         setpoint per sample;  u_ff[2 n] feedforward per sample
 *   noise[3 n]       measurement noise added to [x1, x3, x5] (use_filter), may be NULL
 *   P_init[36]       controller P at k = 0 to polish, or NULL for the C cold start
 *   X[6 n], XH[6 n], U[2 n], K_norm[n], flags[n]   out: x(k), xhat(k), u(k),
 *                    ||K(k)||_F, the per-sample flags above
 *   x_final[6]       out: x(n) (valid when the run returned CRANE_SIM_OK)
 *   n_done           out: samples completed (their outputs are valid)
 *   work             scratch, not NULL
 */
CRANE_API crane_sim_status crane_sim_run(const crane_sim_config *cfg,
                                         const crane_hinf_tuning *tuning,
                                         const crane_hkf_settings *filter, const double *P0_filter,
                                         const double *x0, const double *x_d, const double *u_ff,
                                         const double *noise, const double *P_init, double *X,
                                         double *XH, double *U, double *K_norm, int *flags,
                                         double *x_final, int *n_done, crane_sim_work *work);

/*
 * One offset-free closed-loop run (see above); arguments as crane_sim_run except
 *   filter           the 8-state filter's constants, not NULL
 *   P0_filter[64]    its initial covariance P^-(0) (8x8), not NULL
 *   noise[3 n]       measurement noise (use_filter = 1), else may be NULL
 *   D_hat[2 n]       out: d_hat(k) = [d_x, d_y] N, the estimate the step used, not NULL
 *   XH               xhat(k) the controller used (the true x(k) with use_filter = 0)
 */
CRANE_API crane_sim_status crane_sim_run_offset_free(const crane_sim_config *cfg,
                                                     const crane_hinf_tuning *tuning,
                                                     const crane_dhkf_settings *filter,
                                                     const double *P0_filter, const double *x0,
                                                     const double *x_d, const double *u_ff,
                                                     const double *noise, const double *P_init,
                                                     double *X, double *XH, double *U,
                                                     double *K_norm, double *D_hat, int *flags,
                                                     double *x_final, int *n_done,
                                                     crane_sim_work *work);

/* Short English name of a status ("ok", "control failed", ...). */
CRANE_API const char *crane_sim_status_name(crane_sim_status status);

#ifdef __cplusplus
}
#endif

#endif /* CRANE_SIM_H */
