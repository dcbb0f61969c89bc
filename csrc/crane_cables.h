/*
 * crane_cables: the cable limits of the controller's input (crane_ctrl/tension.py in C).
 *
 * The model's input u = [F1, F2] is the net cable force on the cart:
 * u = T1 e1 + T2 e2, e_i the unit vector from the cart to motor i. Cables only pull
 * and have a rated maximum, and each winch a rated torque. crane_project_input maps a
 * controller's u (crane_hinf_step's, say) to the closest input (Euclidean: the Riccati
 * cost's input weight r I) whose tensions are in [lo, hi] and, with torque_limit,
 * whose winch torques
 *
 *     tau_i = r_d T_i - (I_i / r_d) Lddot_i,   |tau_i| <= r_d hi,
 *
 * are within the static rated torque r_d hi (hi = T_max - margin). The cable's
 * acceleration Lddot_i follows the cart's, which the model (parameters p, at the
 * estimate xhat) makes affine in u: rows x2', x4' of f(x) + g(x) u. So the feasible
 * tensions are a box, or with the torques a convex polygon, and the closest input is
 * found exactly by enumerating its edges' minimisers and its corners. Where no
 * tension in the band meets the torque limit (the model's cart acceleration needs
 * more torque than the winch has), the tension projection is applied and reported.
 * The same arithmetic in the same order as crane_ctrl/tension.py (project,
 * project_torque); tests/test_clib.py compares the two, and tests/test_tension.py
 * checks the Python one against SciPy.
 *
 * Use: once per sample after the control step, at the estimate the step used, with
 * the step's model p; the loop then applies, records and linearises at the returned u
 * (crane_sim.c does so with crane_sim_config.tension_projection). Double precision
 * (the CRANE_FLOAT32 build covers crane_hinf_step only). No heap, no globals.
 */
#ifndef CRANE_CABLES_H
#define CRANE_CABLES_H

#include "crane_hinf.h" /* crane_status, CRANE_API */

#ifdef __cplusplus
extern "C" {
#endif

/* Bits of crane_project_input's *what (crane_ctrl.tension PROJECTED, TORQUE_LIMITED,
 * TORQUE_INFEASIBLE) */
#define CRANE_PROJECT_MOVED 1             /* u was changed */
#define CRANE_PROJECT_TORQUE_LIMITED 2    /* a winch torque limit shaped u (with MOVED) */
#define CRANE_PROJECT_TORQUE_INFEASIBLE 4 /* no tension in the band met the torque limit:
                                             u is the tension projection (MOVED if that
                                             changed it) */

typedef struct {
    crane_real motors[4];       /* motor positions x_a, y_a, x_b, y_b (m), finite */
    crane_real tension_band[2]; /* [lo, hi] N, finite, 0 <= lo < hi (T_min + margin,
                               T_max - margin) */
    int torque_limit;       /* 0: tensions only; 1: also |tau_i| <= drum[0] tension_band[1] */
    crane_real drum[3];         /* with torque_limit: drum radius r_d > 0 (m), drum inertias
                               I_a, I_b >= 0 (kg m^2), finite */
} crane_cable_limits;

/* CRANE_OK if the limits are usable (the fields' ranges above), else CRANE_BAD_INPUT
 * (also for NULL). A caller checks its configuration once with it. */
CRANE_API crane_status crane_cable_limits_check(const crane_cable_limits *limits);

/* u <- the closest input within `limits` at the estimate xhat (6) with the model
 * p = [M, m, L3, g] (used with torque_limit only); *what <- the CRANE_PROJECT_* bits
 * (0: u was inside and is unchanged).
 * Returns CRANE_OK (u finite); CRANE_BAD_INPUT for NULL pointers, bad limits, a
 * non-finite xhat / u (or p with torque_limit, or p <= 0), or values so large that the
 * arithmetic overflows (u would not be finite); CRANE_NO_SOLUTION if the cart is on a
 * motor or on the line through the motors (no tension map). On an error u is
 * untouched and *what = 0 (if what is not NULL). */
CRANE_API crane_status crane_project_input(const crane_cable_limits *limits,
                                           const crane_real xhat[6], const crane_real p[4],
                                           crane_real u[2], int *what);

#ifdef __cplusplus
}
#endif

#endif /* CRANE_CABLES_H */
