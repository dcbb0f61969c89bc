/*
 * crane_hinf_controller.c: the crane-hinf controller as an FMI 2.0
 * co-simulation FMU: the H-infinity Kalman filter (crane_hkf.h) on the
 * measured [x_R, y_R, theta] and the H-infinity control step (crane_hinf.h),
 * one sample per communication step of length Ts. Built with the library's C
 * sources by fmu/build_fmu.py (make fmu); variables in the generated
 * crane_hinf_controller_vars.h and modelDescription.xml.
 *
 * Per sample k (the order of crane_ctrl/loop.py run_loop with
 * state_source = "estimate", offset_free = False):
 *   at t_k, the outputs (read after the inputs y(k), x_d(k), u_ff(k) are set):
 *     xhat(k) = crane_hkf_update(y(k)) from the prior xhat^-(k), P^-(k)
 *     u(k)    = crane_hinf_step(xhat(k), u(k-1), x_d(k), u_ff(k)), P warm from k-1;
 *               at k = 0 P comes from crane_hinf_cold_start at (xhat(0), u(-1)),
 *               u(-1) = [0, (M + m) g] (the holding input, as run_loop)
 *     a step that fails is retried from a cold start at the same point (status 1);
 *     if that fails too: hold = true keeps the last K (status 2), hold = false
 *     is an fmi2Error (logged with the library's status name)
 *   fmi2DoStep(t_k, Ts): crane_hkf_predict(u(k)) -> xhat^-(k+1), P^-(k+1)
 * The outputs are recomputed from the same prior whenever an input changes
 * before the step, so reading them twice never advances the filter.
 *
 * Filter settings from the parameters: W = diag(W_i), Q the white-acceleration
 * model q_accel [[Ts^3/3, Ts^2/2], [Ts^2/2, Ts]] per (position, velocity) pair,
 * R = diag(max(R_std_i, R_FLOOR_STD)^2), P^-(0) = diag(P0_i), xhat^-(0) =
 * [xhat0_x_R, 0, xhat0_y_R, 0, xhat0_theta, 0] (hkf.FilterSettings' defaults).
 * Controller: Q = diag(Q_i), L = I (6 columns), r, rho.
 *
 * offset_free = true (the runtime's default, run_loop with offset_free = True):
 * the 8-state disturbance filter crane_dhkf.h on z = [x, d] replaces crane_hkf,
 * with z^-(0) = [xhat^-(0), 0, 0], P^-(0) = blockdiag(P^-(0), diag(P0_d_x, P0_d_y)),
 * intensities q_d_x, q_d_y, the motion schedule q_x_rest / motion_speed /
 * motion_rate (offsetfree.DisturbanceSettings); the step gets u_ff - d_hat(k)
 * and d_hat is an output.
 *
 * tension_projection = true (the runtime's default): u(k) <- crane_project_input
 * (crane_cables.h) at xhat(k) with the model, on the band [T_min + projection_margin,
 * T_max - projection_margin] of the motors x_a .. y_b and, with torque_limit, on the
 * winch torques (drum_radius, I_a, I_b); its bits are the output `projected`. The
 * projected u is the output, u(k-1) of the next step and the filter's prediction input.
 */
#include "crane_cables.h"
#include "crane_dhkf.h"
#include "crane_hinf.h"
#include "crane_hkf.h"

typedef struct {
    crane_hinf_tuning tun;
    crane_hkf_settings fs;
    crane_dhkf_settings ds;
    crane_hinf_work work;
    crane_hkf_work fwork;
    crane_dhkf_work dwork;
    crane_hinf_info info;
    double p[4];
    double xprior[6], Pprior[36]; /* filter state xhat^-(k), P^-(k) */
    double xpost[6], Ppost[36];   /* candidate corrected estimate at t_k */
    double zprior[8], Pzprior[64]; /* offset-free filter state z^-(k) = [x, d], P^-(k) */
    double zpost[8], Pzpost[64];
    double P[36], K[12];          /* controller: last accepted P, K */
    double Pn[36], Kn[12];        /* candidate at t_k */
    double u_prev[2], u[2];
    crane_cable_limits cables;    /* with tension_projection */
    int have_P, have_Pn;
} model_state;

#include "crane_hinf_controller_vars.h"

#include "fmi2_frame.h"

static int all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

static fmi2Status model_init(fmu *c)
{
    model_state *m = &c->m;
    const double Ts = c->r[VR_Ts];
    const double q = c->r[VR_q_accel];
    int i, j;
    memset(m, 0, sizeof *m);
    for (i = 0; i < 4; ++i) m->p[i] = c->r[VR_M + i];
    for (i = 0; i < 6; ++i) {
        m->tun.Q[i + 6 * i] = c->r[VR_Q_1 + i];
        m->tun.L[i + 6 * i] = 1.0;
        m->fs.W[i + 6 * i] = c->r[VR_W_1 + i];
        m->Pprior[i + 6 * i] = c->r[VR_P0_1 + i];
    }
    m->tun.nL = 6;
    m->tun.r = c->r[VR_r];
    m->tun.rho = c->r[VR_rho];
    memcpy(m->fs.p, m->p, sizeof m->p);
    for (i = 0; i < 3; ++i) {
        const int a = 2 * i, b = 2 * i + 1;
        const double sd = c->r[VR_R_std_1 + i] > FMU_R_FLOOR_STD ? c->r[VR_R_std_1 + i]
                                                                  : FMU_R_FLOOR_STD;
        m->fs.Q[a + 6 * a] = q * Ts * Ts * Ts / 3.0;
        m->fs.Q[a + 6 * b] = m->fs.Q[b + 6 * a] = q * Ts * Ts / 2.0;
        m->fs.Q[b + 6 * b] = q * Ts;
        m->fs.R[i + 3 * i] = sd * sd;
    }
    m->fs.theta_bar = c->r[VR_theta_bar];
    m->fs.Ts = Ts;
    m->fs.substeps = c->i[VRI_filter_substeps];
    m->fs.hold = c->b[VRB_filter_hold] ? 1 : 0;
    m->xprior[0] = c->r[VR_xhat0_x_R];
    m->xprior[2] = c->r[VR_xhat0_y_R];
    m->xprior[4] = c->r[VR_xhat0_theta];
    /* offset-free: z = [x, d], P^-(0) = blockdiag(P0, diag(P0_d)) (offsetfree.py) */
    m->ds.base = m->fs;
    m->ds.q[0] = c->r[VR_q_d_x];
    m->ds.q[1] = c->r[VR_q_d_y];
    m->ds.q_x_rest = c->r[VR_q_x_rest];
    m->ds.motion_speed = c->r[VR_motion_speed];
    m->ds.motion_rate = c->r[VR_motion_rate];
    memcpy(m->zprior, m->xprior, sizeof m->xprior);
    for (i = 0; i < 6; ++i) {
        for (j = 0; j < 6; ++j) m->Pzprior[i + 8 * j] = m->Pprior[i + 6 * j];
    }
    m->Pzprior[6 + 8 * 6] = c->r[VR_P0_d_x];
    m->Pzprior[7 + 8 * 7] = c->r[VR_P0_d_y];
    m->u_prev[0] = 0.0;
    m->u_prev[1] = (m->p[0] + m->p[1]) * m->p[3]; /* holding input u(-1) */
    m->cables.motors[0] = c->r[VR_x_a];
    m->cables.motors[1] = c->r[VR_y_a];
    m->cables.motors[2] = c->r[VR_x_b];
    m->cables.motors[3] = c->r[VR_y_b];
    m->cables.tension_band[0] = c->r[VR_T_min] + c->r[VR_projection_margin];
    m->cables.tension_band[1] = c->r[VR_T_max] - c->r[VR_projection_margin];
    m->cables.torque_limit = c->b[VRB_torque_limit] ? 1 : 0;
    m->cables.drum[0] = c->r[VR_drum_radius];
    m->cables.drum[1] = c->r[VR_I_a];
    m->cables.drum[2] = c->r[VR_I_b];
    if (c->b[VRB_tension_projection] &&
        (crane_cable_limits_check(&m->cables) != CRANE_OK ||
         !(c->r[VR_projection_margin] >= 0.0) || !(c->r[VR_T_min] >= 0.0)))
        return fmu_fail(c, "cable parameters out of range: %s",
                        "need finite motors, 0 <= T_min, projection_margin >= 0 leaving "
                        "T_min + margin < T_max - margin, and with torque_limit "
                        "drum_radius > 0, I_a, I_b >= 0");
    if (c->b[VRB_torque_limit] && !c->b[VRB_tension_projection])
        return fmu_fail(c, "torque_limit = true needs %s", "tension_projection = true");
    if (!(isfinite(Ts) && Ts > 0.0) || !(q > 0.0) || !all_finite(m->p, 4) ||
        !(m->tun.r > 0.0) || !(m->tun.rho > 0.0) || m->fs.substeps < 1 ||
        m->fs.substeps > CRANE_HKF_MAX_SUBSTEPS)
        return fmu_fail(c, "parameters out of range: %s",
                        "need Ts > 0, q_accel > 0, r > 0, rho > 0, finite M, m, L3, g, "
                        "1 <= filter_substeps <= 10000");
    return fmi2OK;
}

/* P, K by the cold start at (x, u_prev). */
static crane_status cold(model_state *m, const double x[6], double P[36], double K[12])
{
    double A[36], B[12];
    crane_status s = crane_hinf_linearize(x, m->u_prev, m->p, A, B);
    if (s != CRANE_OK) return s;
    return crane_hinf_cold_start(A, B, &m->tun, P, K, &m->info, &m->work);
}

static fmi2Status model_outputs(fmu *c)
{
    model_state *m = &c->m;
    const double y[3] = {c->r[VR_x_R_meas], c->r[VR_y_R_meas], c->r[VR_theta_meas]};
    const double *x_d = &c->r[VR_x_R_d];
    const double u_ff_in[2] = {c->r[VR_F1_ff], c->r[VR_F2_ff]};
    double u_eff[2]; /* the feedforward the step gets: u_ff, minus d_hat if offset-free */
    const double *u_ff = u_eff;
    double Pw[36];
    int fallback = 0, i, j, status = 0;
    crane_hkf_status fst;
    crane_status st = CRANE_NOT_CONVERGED;

    if (c->b[VRB_offset_free]) { /* u_ff - d_hat, as run_loop with offset_free */
        memcpy(m->zpost, m->zprior, sizeof m->zpost);
        memcpy(m->Pzpost, m->Pzprior, sizeof m->Pzpost);
        fst = crane_dhkf_update(&m->ds, y, m->zpost, m->Pzpost, &fallback, &m->dwork);
        memcpy(m->xpost, m->zpost, sizeof m->xpost);
    } else {
        memcpy(m->xpost, m->xprior, sizeof m->xpost);
        memcpy(m->Ppost, m->Pprior, sizeof m->Ppost);
        fst = crane_hkf_update(&m->fs, y, m->xpost, m->Ppost, &fallback, &m->fwork);
        m->zpost[6] = m->zpost[7] = 0.0;
    }
    if (fst != CRANE_HKF_OK)
        return fmu_fail(c, "filter update failed: %s", crane_hkf_status_name(fst));
    u_eff[0] = u_ff_in[0] - m->zpost[6];
    u_eff[1] = u_ff_in[1] - m->zpost[7];

    m->have_Pn = 0;
    if (m->have_P) {
        memcpy(Pw, m->P, sizeof Pw);
        st = crane_hinf_step(m->xpost, m->u_prev, x_d, u_ff, m->p, &m->tun, Pw, m->u, m->Kn,
                             m->Pn, &m->info, &m->work);
    }
    if (st != CRANE_OK) { /* first sample, or retry from a cold start at the same point */
        st = cold(m, m->xpost, Pw, m->Kn);
        if (st == CRANE_OK)
            st = crane_hinf_step(m->xpost, m->u_prev, x_d, u_ff, m->p, &m->tun, Pw, m->u,
                                 m->Kn, m->Pn, &m->info, &m->work);
        if (st == CRANE_OK && m->have_P) status = 1;
    }
    if (st == CRANE_OK) {
        m->have_Pn = 1;
    } else if (m->have_P && c->b[VRB_hold]) {
        for (i = 0; i < 2; ++i) { /* u = u_ff - K (xhat - x_d) with the last K */
            double v = u_ff[i];
            for (j = 0; j < 6; ++j) v -= m->K[i + 2 * j] * (m->xpost[j] - x_d[j]);
            m->u[i] = v;
        }
        status = 2;
    } else {
        return fmu_fail(c, "control step failed: %s (set hold = true to keep the last gain)",
                        crane_status_name(st));
    }
    c->i[VRI_projected] = 0;
    if (c->b[VRB_tension_projection]) {
        int what;
        crane_status ps = crane_project_input(&m->cables, m->xpost, m->p, m->u, &what);
        if (ps != CRANE_OK)
            return fmu_fail(c, "tension projection: %s",
                            ps == CRANE_NO_SOLUTION ? "the cart estimate is on the line "
                            "through the motors (no tension map)" : "bad input");
        c->i[VRI_projected] = what;
    }
    c->r[VR_F1] = m->u[0];
    c->r[VR_F2] = m->u[1];
    for (i = 0; i < 6; ++i) c->r[VR_x_R_hat + i] = m->xpost[i];
    c->r[VR_d_hat_x] = m->zpost[6];
    c->r[VR_d_hat_y] = m->zpost[7];
    c->i[VRI_status] = status;
    c->i[VRI_filter_fallback] = fallback;
    return fmi2OK;
}

static fmi2Status model_step(fmu *c, fmi2Real h)
{
    model_state *m = &c->m;
    crane_hkf_status fst;
    char detail[96];
    if (fabs(h - m->fs.Ts) > 1e-9 * m->fs.Ts) {
        snprintf(detail, sizeof detail, "%.17g s; this FMU samples at Ts = %.17g s", h,
                 m->fs.Ts);
        return fmu_fail(c, "communication step size %s", detail);
    }
    if (c->b[VRB_offset_free]) {
        fst = crane_dhkf_predict(&m->ds, m->u, m->zpost, m->Pzpost, &m->dwork);
        memcpy(m->zprior, m->zpost, sizeof m->zprior);
        memcpy(m->Pzprior, m->Pzpost, sizeof m->Pzprior);
    } else {
        fst = crane_hkf_predict(&m->fs, m->u, m->xpost, m->Ppost, &m->fwork);
        memcpy(m->xprior, m->xpost, sizeof m->xprior);
        memcpy(m->Pprior, m->Ppost, sizeof m->Pprior);
    }
    if (fst != CRANE_HKF_OK)
        return fmu_fail(c, "filter predict failed: %s", crane_hkf_status_name(fst));
    if (m->have_Pn) {
        memcpy(m->P, m->Pn, sizeof m->P);
        memcpy(m->K, m->Kn, sizeof m->K);
        m->have_P = 1;
    }
    memcpy(m->u_prev, m->u, sizeof m->u_prev);
    return fmi2OK;
}
