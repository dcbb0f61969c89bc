/*
 * crane_cables.c: the cable limits of the controller's input (see crane_cables.h).
 * Hand-written C99; the model's f and g come from generated/c/crane_model.c. Same
 * arithmetic, in the same order, as crane_ctrl/tension.py (project, project_torque).
 */
#include "crane_cables.h"

#include <math.h>
#include <string.h>

#include "crane_precision.h" /* R_FABS, R_SQRT; before crane_model.h: casadi_real */
#include "crane_model.h"

/* The relative tolerance of the polygon's feasibility and parallel-line tests
 * (tension.POLYGON_TOL in double): well above the rounding of the few operations that
 * place a candidate (eps 2.2e-16 in double, 1.2e-7 in float). */
#ifdef CRANE_FLOAT32
#define POLYGON_TOL 1e-5
#else
#define POLYGON_TOL 1e-12
#endif

static int finite_all(const crane_real *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

crane_status crane_cable_limits_check(const crane_cable_limits *limits)
{
    if (limits == NULL || !finite_all(limits->motors, 4) ||
        !finite_all(limits->tension_band, 2) ||
        !(limits->tension_band[0] >= 0.0 &&
          limits->tension_band[0] < limits->tension_band[1]) ||
        (limits->torque_limit != 0 && limits->torque_limit != 1))
        return CRANE_BAD_INPUT;
    if (limits->torque_limit &&
        !(finite_all(limits->drum, 3) && limits->drum[0] > 0.0 && limits->drum[1] >= 0.0 &&
          limits->drum[2] >= 0.0))
        return CRANE_BAD_INPUT;
    return CRANE_OK;
}

/* Keep (s1, s2) if it is the first candidate or beats the best cost so far (H = [[1, c],
 * [c, 1]]); *n counts the candidates. The first one is kept whatever its cost: for
 * |u| beyond ~1e150 N every cost overflows to inf, and a feasible input is still
 * returned (the first of the enumeration, not necessarily the nearest). */
static void tension_candidate(crane_real s1, crane_real s2, crane_real t1, crane_real t2, crane_real c,
                              crane_real *best, crane_real *b1, crane_real *b2, int *n)
{
    crane_real d1 = s1 - t1, d2 = s2 - t2;
    crane_real cost = d1 * d1 + 2.0 * c * d1 * d2 + d2 * d2;
    if (*n == 0 || cost < *best) {
        *best = cost;
        *b1 = s1;
        *b2 = s2;
    }
    ++*n;
}

/* ev <- (e1x, e1y, e2x, e2y, L1, L2): the unit vectors cart -> motor at (x_R, y_R) and
 * the cable lengths (tension.py _unit_vectors). Returns -1 if the cart is on a motor. */
static int unit_vectors(crane_real x_R, crane_real y_R, const crane_real motors[4], crane_real ev[6])
{
    crane_real dx1 = motors[0] - x_R, dy1 = motors[1] - y_R;
    crane_real dx2 = motors[2] - x_R, dy2 = motors[3] - y_R;
    crane_real L1 = R_SQRT(dx1 * dx1 + dy1 * dy1), L2 = R_SQRT(dx2 * dx2 + dy2 * dy2);
    if (L1 == 0.0 || L2 == 0.0) return -1;
    ev[0] = dx1 / L1;
    ev[1] = dy1 / L1;
    ev[2] = dx2 / L2;
    ev[3] = dy2 / L2;
    ev[4] = L1;
    ev[5] = L2;
    return 0;
}

/* u <- the closest input (Euclidean) whose cable tensions at the cart with the unit
 * vectors ev are in [lo, hi]: the box QP in the tensions, solved exactly by enumerating
 * the edge minimisers and the corners (tension.py project). Returns 0 (u inside,
 * unchanged), 1 (projected), -1 (cables aligned: no tension map). */
static int project_tensions(const crane_real ev[6], crane_real lo, crane_real hi, crane_real u[2])
{
    const crane_real e1x = ev[0], e1y = ev[1], e2x = ev[2], e2y = ev[3];
    crane_real det, t1, t2, c, s, best = INFINITY, b1 = 0.0, b2 = 0.0;
    int i, j, n_cand = 0;
    det = e1x * e2y - e1y * e2x;
    if (!(R_FABS(det) >= 1e-9)) return -1; /* tension.SINGULAR_DET */
    t1 = (u[0] * e2y - u[1] * e2x) / det;
    t2 = (e1x * u[1] - e1y * u[0]) / det;
    if (lo <= t1 && t1 <= hi && lo <= t2 && t2 <= hi) return 0;
    c = e1x * e2x + e1y * e2y;
    for (i = 0; i < 2; ++i) { /* T1 at a bound, T2 free */
        crane_real b = i ? hi : lo;
        s = t2 - c * (b - t1);
        if (lo <= s && s <= hi)
            tension_candidate(b, s, t1, t2, c, &best, &b1, &b2, &n_cand);
    }
    for (i = 0; i < 2; ++i) { /* T2 at a bound, T1 free */
        crane_real b = i ? hi : lo;
        s = t1 - c * (b - t2);
        if (lo <= s && s <= hi)
            tension_candidate(s, b, t1, t2, c, &best, &b1, &b2, &n_cand);
    }
    for (i = 0; i < 2; ++i)
        for (j = 0; j < 2; ++j)
            tension_candidate(i ? hi : lo, j ? hi : lo, t1, t2, c, &best, &b1, &b2,
                              &n_cand);
    u[0] = b1 * e1x + b2 * e2x;
    u[1] = b1 * e1y + b2 * e2y;
    return 1;
}

/* 1 if (s1, s2) meets every half-plane a' T <= b of pl (tension.py _feasible). */
static int polygon_feasible(crane_real s1, crane_real s2, const crane_real pl[8][3])
{
    int j;
    for (j = 0; j < 8; ++j) {
        crane_real l1 = pl[j][0] * s1, l2 = pl[j][1] * s2, b = pl[j][2];
        if (l1 + l2 - b > POLYGON_TOL * (R_FABS(b) + R_FABS(l1) + R_FABS(l2))) return 0;
    }
    return 1;
}

/* With the torque limit: u0 the controller's input, u (in) its tension projection, ev
 * the cart's unit vectors (unit_vectors). Where the winch torques of u, predicted with
 * the model p at xhat, pass r_d hi, u <- the closest input whose tensions are in
 * [lo, hi] and whose torques are within the limit (tension.py project_torque: the same
 * arithmetic and candidate order). Returns the CRANE_PROJECT_TORQUE_* bits (and MOVED)
 * it adds. The cart is off the motor line (project_tensions checked it). */
static int project_torques(const crane_cable_limits *lim, const crane_real xhat[6],
                           const crane_real ev[6], const crane_real u0[2], const crane_real p[4],
                           crane_real u[2])
{
    const crane_real lo = lim->tension_band[0], hi = lim->tension_band[1];
    const crane_real r = lim->drum[0], k1 = lim->drum[1] / r, k2 = lim->drum[2] / r;
    const crane_real tmax = r * hi;
    const crane_real e1x = ev[0], e1y = ev[1], e2x = ev[2], e2y = ev[3], L1 = ev[4], L2 = ev[5];
    crane_real det = e1x * e2y - e1y * e2x, f[6], g[12], pl[8][3];
    crane_real vx = xhat[1], vy = xhat[3], vv, ev1, ev2, c1, c2, G11, G12, G21, G22;
    crane_real ge11, ge12, ge21, ge22, N11, N12, N21, N22, t01, t02, vt1, vt2, tau1, tau2;
    crane_real t1, t2, c, best = INFINITY, b1 = 0.0, b2 = 0.0;
    int n_cand = 0;
    const crane_real *arg[2];
    crane_real *res[1];
    int i, j;
    arg[0] = xhat;
    arg[1] = p;
    res[0] = f;
    crane_f(arg, res, NULL, NULL, 0); /* SZ_IW = SZ_W = 0, no memory slot */
    res[0] = g;
    crane_g(arg, res, NULL, NULL, 0);
    vv = vx * vx + vy * vy;
    ev1 = e1x * vx + e1y * vy;
    ev2 = e2x * vx + e2y * vy;
    c1 = (vv - ev1 * ev1) / L1;
    c2 = (vv - ev2 * ev2) / L2;
    G11 = g[1]; /* column-major (6 x 2) */
    G12 = g[7];
    G21 = g[3];
    G22 = g[9];
    ge11 = G11 * e1x + G12 * e1y;
    ge12 = G11 * e2x + G12 * e2y;
    ge21 = G21 * e1x + G22 * e1y;
    ge22 = G21 * e2x + G22 * e2y;
    N11 = r + k1 * (e1x * ge11 + e1y * ge21);
    N12 = k1 * (e1x * ge12 + e1y * ge22);
    N21 = k2 * (e2x * ge11 + e2y * ge21);
    N22 = r + k2 * (e2x * ge12 + e2y * ge22);
    t01 = k1 * (e1x * f[1] + e1y * f[3] - c1);
    t02 = k2 * (e2x * f[1] + e2y * f[3] - c2);
    {
        const crane_real map[6] = { N11, N12, N21, N22, t01, t02 };
        /* an estimate so far out that the model's prediction overflows: no torque to
           limit by (reported as infeasible; u stays the tension projection) */
        if (!finite_all(map, 6)) return CRANE_PROJECT_TORQUE_INFEASIBLE;
    }
    {
        const crane_real rows[8][3] = {
            { -1.0, 0.0, -lo }, { 1.0, 0.0, hi }, { 0.0, -1.0, -lo }, { 0.0, 1.0, hi },
            { N11, N12, tmax - t01 }, { -N11, -N12, tmax + t01 },
            { N21, N22, tmax - t02 }, { -N21, -N22, tmax + t02 } };
        memcpy(pl, rows, sizeof pl);
    }
    vt1 = (u[0] * e2y - u[1] * e2x) / det;
    vt2 = (e1x * u[1] - e1y * u[0]) / det;
    tau1 = N11 * vt1 + N12 * vt2 + t01;
    tau2 = N21 * vt1 + N22 * vt2 + t02;
    if (R_FABS(tau1) <= tmax && R_FABS(tau2) <= tmax) return 0;
    t1 = (u0[0] * e2y - u0[1] * e2x) / det;
    t2 = (e1x * u0[1] - e1y * u0[0]) / det;
    c = e1x * e2x + e1y * e2y;
    for (i = 0; i < 8; ++i) { /* the minimiser on each line */
        crane_real a1 = pl[i][0], a2 = pl[i][1], w1 = a1 - c * a2, w2 = a2 - c * a1;
        crane_real den = a1 * w1 + a2 * w2, st, s1, s2;
        if (!(den > 0.0)) continue;
        st = (pl[i][2] - (a1 * t1 + a2 * t2)) / den;
        s1 = t1 + w1 * st;
        s2 = t2 + w2 * st;
        if (polygon_feasible(s1, s2, (const crane_real(*)[3])pl))
            tension_candidate(s1, s2, t1, t2, c, &best, &b1, &b2, &n_cand);
    }
    for (i = 0; i < 8; ++i) { /* each intersection of two lines */
        for (j = i + 1; j < 8; ++j) {
            crane_real a1 = pl[i][0], a2 = pl[i][1], b = pl[i][2];
            crane_real d1 = pl[j][0], d2 = pl[j][1], e = pl[j][2];
            crane_real dt = a1 * d2 - a2 * d1, s1, s2;
            if (!(R_FABS(dt) > POLYGON_TOL * (R_FABS(a1) + R_FABS(a2)) * (R_FABS(d1) + R_FABS(d2))))
                continue; /* parallel */
            s1 = (b * d2 - a2 * e) / dt;
            s2 = (a1 * e - b * d1) / dt;
            if (polygon_feasible(s1, s2, (const crane_real(*)[3])pl))
                tension_candidate(s1, s2, t1, t2, c, &best, &b1, &b2, &n_cand);
        }
    }
    if (n_cand == 0) return CRANE_PROJECT_TORQUE_INFEASIBLE;
    u[0] = b1 * e1x + b2 * e2x;
    u[1] = b1 * e1y + b2 * e2y;
    return CRANE_PROJECT_MOVED | CRANE_PROJECT_TORQUE_LIMITED;
}

crane_status crane_project_input(const crane_cable_limits *limits, const crane_real xhat[6],
                                 const crane_real p[4], crane_real u[2], int *what)
{
    crane_real v[2], ev[6];
    int pr, i;
    if (what != NULL) *what = 0;
    if (what == NULL || xhat == NULL || u == NULL ||
        crane_cable_limits_check(limits) != CRANE_OK || !finite_all(xhat, 6) ||
        !finite_all(u, 2))
        return CRANE_BAD_INPUT;
    if (limits->torque_limit) {
        if (p == NULL) return CRANE_BAD_INPUT;
        for (i = 0; i < 4; ++i) {
            if (!(isfinite(p[i]) && p[i] > 0.0)) return CRANE_BAD_INPUT;
        }
    }
    v[0] = u[0];
    v[1] = u[1];
    if (unit_vectors(xhat[0], xhat[2], limits->motors, ev) < 0) return CRANE_NO_SOLUTION;
    pr = project_tensions(ev, limits->tension_band[0], limits->tension_band[1], v);
    if (pr < 0) return CRANE_NO_SOLUTION;
    *what = pr ? CRANE_PROJECT_MOVED : 0;
    if (limits->torque_limit) *what |= project_torques(limits, xhat, ev, u, p, v);
    if (!finite_all(v, 2)) { /* values so large that the arithmetic overflowed */
        *what = 0;
        return CRANE_BAD_INPUT;
    }
    u[0] = v[0];
    u[1] = v[1];
    return CRANE_OK;
}
