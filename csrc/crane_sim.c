/*
 * crane_sim.c: a closed-loop run in C (see crane_sim.h). Hand-written C99;
 * the plant is the generated crane_rk4_step, the controller crane_hinf.c and
 * the filter crane_hkf.c. The sample order is that of crane_ctrl/loop.py
 * run_loop (measure, update, control, plant, predict).
 */
#include "crane_sim.h"

#include <math.h>
#include <string.h>

#include "crane_model.h"

size_t crane_sim_work_size(void) { return sizeof(crane_sim_work); }

const char *crane_sim_status_name(crane_sim_status status)
{
    switch (status) {
    case CRANE_SIM_OK: return "ok";
    case CRANE_SIM_CONTROL_FAILED: return "control failed";
    case CRANE_SIM_FILTER_FAILED: return "filter failed";
    case CRANE_SIM_DIVERGED: return "diverged";
    case CRANE_SIM_BAD_INPUT: return "bad input";
    case CRANE_SIM_TENSION_SINGULAR: return "tension map singular";
    }
    return "unknown status";
}

static int finite_all(const double *v, long n)
{
    long i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

static int params_ok(const double *p)
{
    int i;
    for (i = 0; i < 4; ++i) {
        if (!(isfinite(p[i]) && p[i] > 0.0)) return 0;
    }
    return 1;
}

/* x <- x after one sample with u held: `substeps` RK4 steps of h. 1 if not finite. */
static int plant_sample(double x[6], const double u[2], const double p[4], double h,
                        int substeps)
{
    double xn[6];
    const double *arg[crane_rk4_step_SZ_ARG];
    double *res[crane_rk4_step_SZ_RES];
    int s;
    arg[1] = u;
    arg[2] = p;
    arg[3] = &h;
    res[0] = xn;
    for (s = 0; s < substeps; ++s) {
        arg[0] = x;
        /* crane_rk4_step needs no iw / w (SZ_IW = SZ_W = 0) and no memory slot */
        if (crane_rk4_step(arg, res, NULL, NULL, 0) != 0) return 1;
        memcpy(x, xn, sizeof xn);
    }
    return !finite_all(x, 6);
}

/* u = u_ff - K (xhat - x_d) */
static void feedback(const double K[12], const double xhat[6], const double x_d[6],
                     const double u_ff[2], double u[2])
{
    int i, j;
    for (i = 0; i < 2; ++i) {
        double v = u_ff[i];
        for (j = 0; j < 6; ++j) v -= K[i + 2 * j] * (xhat[j] - x_d[j]);
        u[i] = v;
    }
}

/* P, K by the cold start at (xhat, u_prev) on the model. */
static crane_status cold(const double xhat[6], const double u_prev[2], const double p[4],
                         const crane_hinf_tuning *tuning, double P[36], double K[12],
                         crane_sim_work *w)
{
    double A[36], B[12];
    crane_status s = crane_hinf_linearize(xhat, u_prev, p, A, B);
    if (s != CRANE_OK) return s;
    return crane_hinf_cold_start(A, B, tuning, P, K, &w->info, &w->hinf);
}

#define SOLVE_FAILED (-1)
#define SOLVE_BAD_INPUT (-2)

/* One try at the sample with `tun`: the warm step from P (after a cold start when there
 * is no K yet and no P_init), else the cold start at the same point (the Python path's
 * SciPy fallback; also after CRANE_BUDGET_EXHAUSTED, flagged: holding a gain the cap cut
 * short destabilised a marginal loop (docs/speed.md), and the cold start is bounded by
 * its own caps, at most 100 sign-function and CRANE_COLD_POLISH_ITER polish iterations,
 * about 3.5 Mflop worst case). On success P, K, u are set (1); else they are untouched
 * (0), or SOLVE_BAD_INPUT. */
static int solve_once(const crane_hinf_tuning *tun, int have_K, const double *P_init,
                      const double xhat[6], const double u_prev[2], const double xd[6],
                      const double uf[2], const double p[4], double P[36], double K[12],
                      double u[2], int *flag, crane_sim_work *work)
{
    crane_status cs;
    if (!have_K) { /* first sample: P to polish */
        if (P_init != NULL) {
            memcpy(P, P_init, 36 * sizeof(double));
        } else if (cold(xhat, u_prev, p, tun, P, K, work) != CRANE_OK) {
            return 0;
        }
    }
    cs = crane_hinf_step(xhat, u_prev, xd, uf, p, tun, P, u, K, P, &work->info, &work->hinf);
    if (cs == CRANE_BAD_INPUT) return SOLVE_BAD_INPUT;
    if (cs == CRANE_OK) return 1;
    if (cs == CRANE_BUDGET_EXHAUSTED) *flag |= CRANE_SIM_FLAG_BUDGET;
    if (cold(xhat, u_prev, p, tun, P, K, work) != CRANE_OK) return 0;
    *flag |= CRANE_SIM_FLAG_COLD;
    feedback(K, xhat, xd, uf, u);
    return 1;
}

static void snapshot_save(crane_sim_snapshot *s, const crane_hinf_work *hinf,
                          const double P[36], const double K[12], const double u[2])
{
    memcpy(&s->hinf, hinf, sizeof s->hinf);
    memcpy(s->P, P, sizeof s->P);
    memcpy(s->K, K, sizeof s->K);
    memcpy(s->u, u, sizeof s->u);
}

static void snapshot_load(const crane_sim_snapshot *s, crane_hinf_work *hinf, double P[36],
                          double K[12], double u[2])
{
    memcpy(hinf, &s->hinf, sizeof s->hinf);
    memcpy(P, s->P, sizeof s->P);
    memcpy(K, s->K, sizeof s->K);
    memcpy(u, s->u, sizeof s->u);
}

/* The sample's control step: the try at tuning->rho, then (rho scheduling) at
 * tuning->rho x cfg->rho_fallback[j] in order. With rho scheduling and
 * cfg->rho_backoff > 0 every rung is used only if rung / (1 + rho_backoff) solves too:
 * for the raised rungs a probe before the rung (whose P the rung starts from), for
 * tuning->rho one after it (from its P; then its P, K, u and work restored, so its result
 * is that of the try alone; if the probe fails, the state before the try and
 * FLAG_BACKED_OFF). controller.py HinfControllerBase.step: the same order of solves, so
 * the same warm starts. Returns the rung that solved (0: rho itself, j + 1: the j-th
 * factor), SOLVE_FAILED (no solution: K untouched; P untouched, or a probe's) or
 * SOLVE_BAD_INPUT. */
static int solve_sample(const crane_sim_config *cfg, const crane_hinf_tuning *tuning,
                        int have_K, const double *P_init, const double xhat[6],
                        const double u_prev[2], const double xd[6], const double uf[2],
                        const double p[4], double P[36], double K[12], double u[2], int *flag,
                        crane_sim_work *work)
{
    crane_hinf_tuning raised = *tuning;
    const int probe_rho = cfg->rho_backoff > 0.0 && cfg->n_rho_fallback > 0;
    int j, r;
    if (probe_rho) snapshot_save(&work->before, &work->hinf, P, K, u);
    r = solve_once(tuning, have_K, P_init, xhat, u_prev, xd, uf, p, P, K, u, flag, work);
    if (r == 1 && probe_rho) {
        int probe_flag = 0; /* K is the try's: the probe's cold start is not reported */
        snapshot_save(&work->solved, &work->hinf, P, K, u);
        raised.rho = tuning->rho / (1.0 + cfg->rho_backoff);
        r = solve_once(&raised, 1, P_init, xhat, u_prev, xd, uf, p, P, K, u, &probe_flag,
                       work);
        if (r == SOLVE_BAD_INPUT) return r;
        snapshot_load(r == 1 ? &work->solved : &work->before, &work->hinf, P, K, u);
        if (r == 0) *flag |= CRANE_SIM_FLAG_BACKED_OFF;
    }
    if (r != 0) return r == 1 ? 0 : r;
    for (j = 0; j < cfg->n_rho_fallback; ++j) {
        if (cfg->rho_backoff > 0.0) { /* the bound at least that far below the rung */
            raised.rho = tuning->rho * cfg->rho_fallback[j] / (1.0 + cfg->rho_backoff);
            r = solve_once(&raised, have_K, P_init, xhat, u_prev, xd, uf, p, P, K, u, flag,
                           work);
            if (r == SOLVE_BAD_INPUT) return r;
            if (r == 0) continue;
        }
        raised.rho = tuning->rho * cfg->rho_fallback[j];
        r = solve_once(&raised, have_K, P_init, xhat, u_prev, xd, uf, p, P, K, u, flag,
                       work);
        if (r != 0) return r == 1 ? j + 1 : r;
    }
    return SOLVE_FAILED;
}

/* The loop of both entry points: dfilter != NULL runs the offset-free loop. */
static crane_sim_status run(const crane_sim_config *cfg, const crane_hinf_tuning *tuning,
                            const crane_hkf_settings *filter,
                            const crane_dhkf_settings *dfilter, const double *P0_filter,
                            const double *x0, const double *x_d, const double *u_ff,
                            const double *noise, const double *P_init, double *X,
                            double *XH, double *U, double *K_norm, double *D_hat,
                            int *flags, double *x_final, int *n_done, crane_sim_work *work)
{
    double x[6], xhat[6], u[2], u_prev[2], K[12], P[36], Pf[64], y[3], h;
    double z[8], uf_eff[2], p_eff[4];
    int k, i, n, have_K = 0, fb = 0, npf, rung;
    int offset_free = dfilter != NULL, noisy = cfg != NULL && cfg->use_filter;
    crane_hkf_status fs;

    if (n_done != NULL) *n_done = 0;
    if (cfg == NULL || tuning == NULL || x0 == NULL || x_d == NULL || u_ff == NULL ||
        X == NULL || XH == NULL || U == NULL || K_norm == NULL || flags == NULL ||
        x_final == NULL || n_done == NULL || work == NULL ||
        (offset_free && (D_hat == NULL || P0_filter == NULL)))
        return CRANE_SIM_BAD_INPUT;
    n = cfg->n;
    if (cfg->mass_estimate < 0 || cfg->mass_estimate > 2 ||
        (cfg->mass_estimate != 0 && !offset_free))
        return CRANE_SIM_BAD_INPUT;
    if (cfg->mass_estimate != 0 &&
        !(isfinite(cfg->mass_range[0]) && isfinite(cfg->mass_range[1]) &&
          cfg->mass_range[0] > 0.0 && cfg->mass_range[0] <= cfg->mass_range[1]))
        return CRANE_SIM_BAD_INPUT;
    if (cfg->tension_projection != 0 &&
        (cfg->tension_projection != 1 || crane_cable_limits_check(&cfg->cables) != CRANE_OK))
        return CRANE_SIM_BAD_INPUT;
    if (cfg->n_rho_fallback < 0 || cfg->n_rho_fallback > CRANE_SIM_MAX_RHO_FALLBACK)
        return CRANE_SIM_BAD_INPUT;
    for (i = 0; i < cfg->n_rho_fallback; ++i) {
        if (!(isfinite(cfg->rho_fallback[i]) && cfg->rho_fallback[i] > 1.0 &&
              (i == 0 || cfg->rho_fallback[i] > cfg->rho_fallback[i - 1])))
            return CRANE_SIM_BAD_INPUT;
    }
    if (!(isfinite(cfg->rho_backoff) && cfg->rho_backoff >= 0.0)) return CRANE_SIM_BAD_INPUT;
    if (n < 1 || !(isfinite(cfg->Ts) && cfg->Ts > 0.0) || cfg->substeps < 1 ||
        cfg->substeps > CRANE_SIM_MAX_SUBSTEPS || !params_ok(cfg->p_model) ||
        !params_ok(cfg->p_plant))
        return CRANE_SIM_BAD_INPUT;
    if (noisy && ((filter == NULL && !offset_free) || P0_filter == NULL || noise == NULL))
        return CRANE_SIM_BAD_INPUT;
    npf = offset_free ? 64 : 36;
    if (!finite_all(x0, 6) || !finite_all(x_d, 6L * n) || !finite_all(u_ff, 2L * n) ||
        (noisy && !finite_all(noise, 3L * n)) ||
        ((noisy || offset_free) && !finite_all(P0_filter, npf)) ||
        (P_init != NULL && !finite_all(P_init, 36)))
        return CRANE_SIM_BAD_INPUT;

    h = cfg->Ts / cfg->substeps;
    memcpy(x, x0, sizeof x);
    memcpy(xhat, x0, sizeof xhat);
    if (noisy || offset_free) {
        memcpy(z, x0, 6 * sizeof(double));
        z[1] = z[3] = z[5] = 0.0; /* velocities are not measured */
        z[6] = z[7] = 0.0;        /* d starts at 0 */
        memcpy(xhat, z, sizeof xhat);
        memcpy(Pf, P0_filter, npf * sizeof(double));
    }
    /* u(-1): at rest, held against gravity (loop.py: model.holding_input) */
    u_prev[0] = 0.0;
    u_prev[1] = (cfg->p_model[0] + cfg->p_model[1]) * cfg->p_model[3];
    memcpy(p_eff, cfg->p_model, sizeof p_eff);

    for (k = 0; k < n; ++k) {
        const double *xd = x_d + 6 * k, *uf = u_ff + 2 * k;
        double s2 = 0.0;
        flags[k] = 0;
        if (noisy || offset_free) {
            /* with use_filter = 0 the offset-free filter gets exact positions */
            y[0] = x[0];
            y[1] = x[2];
            y[2] = x[4];
            if (noisy) {
                y[0] += noise[3 * k];
                y[1] += noise[3 * k + 1];
                y[2] += noise[3 * k + 2];
            }
            if (offset_free) {
                fs = crane_dhkf_update(dfilter, y, z, Pf, &fb, &work->dhkf);
            } else {
                fs = crane_hkf_update(filter, y, xhat, Pf, &fb, &work->hkf);
            }
            if (fs != CRANE_HKF_OK) return CRANE_SIM_FILTER_FAILED;
            if (fb) flags[k] |= CRANE_SIM_FLAG_FILTER;
        }
        if (offset_free) memcpy(xhat, z, sizeof xhat);
        if (!noisy) memcpy(xhat, x, sizeof xhat);
        uf_eff[0] = uf[0];
        uf_eff[1] = uf[1];
        if (offset_free) { /* u = (u_ff - d_hat) - K e, linearised at u(k-1) */
            uf_eff[0] -= z[6];
            uf_eff[1] -= z[7];
            D_hat[2 * k] = z[6];
            D_hat[2 * k + 1] = z[7];
            if (cfg->mass_estimate != 0) { /* the weight error attributed to one mass */
                const int m = cfg->mass_estimate == 1 ? 0 : 1;
                const double lo = cfg->mass_range[0] * cfg->p_model[m];
                const double hi = cfg->mass_range[1] * cfg->p_model[m];
                double v = cfg->p_model[m] - z[7] / cfg->p_model[3];
                if (v < lo) v = lo;
                if (v > hi) v = hi;
                p_eff[m] = v;
            }
        }
        rung = solve_sample(cfg, tuning, have_K, P_init, xhat, u_prev, xd, uf_eff, p_eff, P,
                            K, u, &flags[k], work);
        if (rung == SOLVE_BAD_INPUT) return CRANE_SIM_BAD_INPUT;
        if (rung == SOLVE_FAILED) {
            if (!(cfg->hold && have_K)) return CRANE_SIM_CONTROL_FAILED;
            flags[k] |= CRANE_SIM_FLAG_HELD; /* K, P from the last good sample */
            feedback(K, xhat, xd, uf_eff, u);
        } else if (rung > 0) {
            flags[k] |= CRANE_SIM_FLAG_RHO_RAISED | (rung << CRANE_SIM_RHO_RUNG_SHIFT);
        }
        have_K = 1;
        if (!finite_all(u, 2)) return CRANE_SIM_CONTROL_FAILED;
        if (cfg->tension_projection) {
            int what;
            crane_status ps = crane_project_input(&cfg->cables, xhat, p_eff, u, &what);
            if (ps == CRANE_NO_SOLUTION) return CRANE_SIM_TENSION_SINGULAR;
            if (ps != CRANE_OK) return CRANE_SIM_BAD_INPUT; /* checked above: not reached */
            if (what & CRANE_PROJECT_MOVED) flags[k] |= CRANE_SIM_FLAG_PROJECTED;
            if (what & CRANE_PROJECT_TORQUE_LIMITED) flags[k] |= CRANE_SIM_FLAG_TORQUE_LIMITED;
            if (what & CRANE_PROJECT_TORQUE_INFEASIBLE)
                flags[k] |= CRANE_SIM_FLAG_TORQUE_INFEASIBLE;
        }
        for (i = 0; i < 12; ++i) s2 += K[i] * K[i];
        memcpy(X + 6 * k, x, sizeof x);
        memcpy(XH + 6 * k, xhat, sizeof xhat);
        memcpy(U + 2 * k, u, sizeof u);
        K_norm[k] = sqrt(s2);
        *n_done = k + 1;
        if (plant_sample(x, u, cfg->p_plant, h, cfg->substeps)) return CRANE_SIM_DIVERGED;
        if (offset_free) {
            fs = crane_dhkf_predict(dfilter, u, z, Pf, &work->dhkf);
            if (fs != CRANE_HKF_OK) return CRANE_SIM_FILTER_FAILED;
        } else if (noisy) {
            fs = crane_hkf_predict(filter, u, xhat, Pf, &work->hkf);
            if (fs != CRANE_HKF_OK) return CRANE_SIM_FILTER_FAILED;
        }
        memcpy(u_prev, u, sizeof u);
    }
    memcpy(x_final, x, sizeof x);
    return CRANE_SIM_OK;
}

crane_sim_status crane_sim_run(const crane_sim_config *cfg, const crane_hinf_tuning *tuning,
                               const crane_hkf_settings *filter, const double *P0_filter,
                               const double *x0, const double *x_d, const double *u_ff,
                               const double *noise, const double *P_init, double *X,
                               double *XH, double *U, double *K_norm, int *flags,
                               double *x_final, int *n_done, crane_sim_work *work)
{
    return run(cfg, tuning, filter, NULL, P0_filter, x0, x_d, u_ff, noise, P_init, X, XH, U,
               K_norm, NULL, flags, x_final, n_done, work);
}

crane_sim_status crane_sim_run_offset_free(const crane_sim_config *cfg,
                                           const crane_hinf_tuning *tuning,
                                           const crane_dhkf_settings *filter,
                                           const double *P0_filter, const double *x0,
                                           const double *x_d, const double *u_ff,
                                           const double *noise, const double *P_init,
                                           double *X, double *XH, double *U,
                                           double *K_norm, double *D_hat, int *flags,
                                           double *x_final, int *n_done,
                                           crane_sim_work *work)
{
    if (n_done != NULL) *n_done = 0;
    if (filter == NULL) return CRANE_SIM_BAD_INPUT;
    return run(cfg, tuning, NULL, filter, P0_filter, x0, x_d, u_ff, noise, P_init, X, XH, U,
               K_norm, D_hat, flags, x_final, n_done, work);
}
