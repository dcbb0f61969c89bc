/*
 * closed_loop.c: the H-infinity controller of crane_hinf.h in closed loop
 * with the generated nonlinear plant (crane_rk4_step, 10 RK4 substeps per
 * sample, zero-order hold), on scenario s1_right of
 * crane_ctrl/data/scenarios.toml: from rest at (x_R, y_R) = (0, 1) m to
 * the setpoint (0.5, 1) m, nominal crane, default tuning of crane_ctrl/loop.py
 * (Q = diag(20, 1, 20, 1, 5, 0.5), r = 0.05, rho = 4, L = I), true state
 * feedback, feedforward u_ff = [0, (M + m) g].
 *
 * Prints t, x (6), u (2) every 0.1 s, then the mean wall time of one
 * crane_hinf_step measured with clock_gettime(CLOCK_MONOTONIC).
 *
 * Build and run: make c-example (or make -C csrc example).
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <math.h>
#include <string.h>
#include <time.h>

#include "crane_hinf.h"
#include "crane_model.h"

#define TS 0.01
#define SUBSTEPS 10
#define DURATION 10.0

static int plant_sample(double x[6], const double u[2], const double p[4])
{
    const double h = TS / SUBSTEPS;
    double xn[6];
    const double *arg[4];
    double *res[1];
    int s;
    arg[1] = u;
    arg[2] = p;
    arg[3] = &h;
    res[0] = xn;
    for (s = 0; s < SUBSTEPS; ++s) {
        arg[0] = x;
        if (crane_rk4_step(arg, res, NULL, NULL, 0) != 0) return 1;
        memcpy(x, xn, sizeof xn);
    }
    return 0;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(void)
{
    static const double qd[6] = {20.0, 1.0, 20.0, 1.0, 5.0, 0.5};
    const double p[4] = {1.0, 1.0, 0.5, 10.0}; /* M, m, L3, g */
    double x[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
    const double x_d[6] = {0.5, 0.0, 1.0, 0.0, 0.0, 0.0};
    double u_ff[2], u[2], u_prev[2], K[12], P[36], A[36], B[12];
    crane_hinf_tuning tun;
    crane_hinf_work work;
    crane_hinf_info info;
    crane_status st;
    double t_total = 0.0, err = 0.0;
    int k, i, n_samples = (int)(DURATION / TS + 0.5), counts[4] = {0, 0, 0, 0};

    memset(&tun, 0, sizeof tun);
    for (i = 0; i < 6; ++i) {
        tun.Q[i + 6 * i] = qd[i];
        tun.L[i + 6 * i] = 1.0;
    }
    tun.nL = 6;
    tun.r = 0.05;
    tun.rho = 4.0;
    tun.max_iter = 0; /* defaults */
    tun.tol = 0.0;

    u_ff[0] = 0.0;
    u_ff[1] = (p[0] + p[1]) * p[3]; /* holding input at rest */
    memcpy(u_prev, u_ff, sizeof u_ff);

    /* cold start at the initial operating point, in C */
    st = crane_hinf_linearize(x, u_prev, p, A, B);
    if (st == CRANE_OK) st = crane_hinf_cold_start(A, B, &tun, P, K, &info, &work);
    if (st != CRANE_OK) {
        fprintf(stderr, "cold start failed: %s\n", crane_status_name(st));
        return 1;
    }

    printf("# scenario s1_right, Ts = %g s, %d RK4 substeps\n", TS, SUBSTEPS);
    printf("# t x_R xdot_R y_R ydot_R theta thetadot F1 F2\n");
    for (k = 0; k < n_samples; ++k) {
        double tic = now_s();
        st = crane_hinf_step(x, u_prev, x_d, u_ff, p, &tun, P, u, K, P, &info, &work);
        t_total += now_s() - tic;
        counts[st]++;
        if (st != CRANE_OK) {
            /* hold: u, K and P are untouched; keep the last input */
            memcpy(u, u_prev, sizeof u);
        }
        if (k % 10 == 0) {
            printf("%.2f", k * TS);
            for (i = 0; i < 6; ++i) printf(" %.6f", x[i]);
            printf(" %.4f %.4f\n", u[0], u[1]);
        }
        if (plant_sample(x, u, p)) {
            fprintf(stderr, "plant integration failed at k=%d\n", k);
            return 1;
        }
        memcpy(u_prev, u, sizeof u);
    }
    for (i = 0; i < 6; ++i) {
        double d = x[i] - x_d[i];
        err += d * d;
    }
    printf("# final state error norm %.3e after %.1f s\n", sqrt(err), DURATION);
    printf("# status counts: ok %d, not converged %d, no solution %d, bad input %d\n",
           counts[0], counts[1], counts[2], counts[3]);
    printf("# mean time per control step (crane_hinf_step, clock_gettime): %.3f us over %d "
           "steps\n", 1e6 * t_total / n_samples, n_samples);
    return (counts[0] == n_samples) ? 0 : 2;
}
