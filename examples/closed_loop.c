/*
 * closed_loop.c: the H-infinity controller of crane_hinf.h in closed loop
 * with the generated nonlinear plant (crane_rk4_step, 10 RK4 substeps per
 * sample, zero-order hold), on scenario s1_right of
 * crane_ctrl/data/scenarios.toml: from rest at (x_R, y_R) = (0, 1) m to
 * the setpoint (0.5, 1) m, nominal crane, default tuning of crane_ctrl/loop.py
 * (Q = diag(20, 1, 20, 1, 5, 0.5), r = 0.05, rho = 10, L = I), true state
 * feedback, feedforward u_ff = [0, (M + m) g].
 *
 * Prints t, x (6), u (2) every 0.1 s, then the median, mean and max wall
 * time of one crane_hinf_step, each call timed with
 * clock_gettime(CLOCK_MONOTONIC) (the benchmark's targets are medians).
 *
 * With the argument --filter the controller runs on the estimate of the
 * H-infinity Kalman filter (crane_hkf.h, default settings of
 * crane_ctrl/hkf.py FilterSettings: theta_bar = 0.5, W = I, white-acceleration
 * Q with q = 1e-2, R = diag(1e-6), P0 = diag(0.1^2, 0.5^2, ...), 4 RK4
 * substeps) from measurements y = [x_R, y_R, theta] + N(0, (1e-3)^2)
 * (a seeded xorshift64* generator with Box-Muller, local state), as
 * run_loop(state_source="estimate", offset_free=False). It also prints the
 * per-state estimation RMSE and the mean time per filter sample
 * (crane_hkf_update + crane_hkf_predict).
 *
 * With the argument --exact every printed number of the trajectory has 17
 * significant digits (for comparing builds: tests/test_firmware.py runs an
 * aarch64 build under qemu-user against the native one).
 *
 * Build and run: make c-example (or make -C csrc example); then
 * build/closed_loop --filter.
 *
 * The controller, the filter and the plant model are crane_real: built with
 * -DCRANE_FLOAT32 -Dcasadi_real=float against the single-precision library objects
 * (the model among them) the whole loop runs in float, the plant too
 * (tests/firmware.py runs it so on the emulated Cortex-M4F). The noise, the errors
 * and the timing stay double.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <string.h>
#include <time.h>

#include "crane_hinf.h"
#include "crane_hkf.h"
#include "crane_model.h"

#define TS 0.01
#define SUBSTEPS 10
#define DURATION 10.0
#define MAX_SAMPLES 1000

static int plant_sample(crane_real x[6], const crane_real u[2], const crane_real p[4])
{
    const crane_real h = (crane_real)(TS / SUBSTEPS);
    crane_real xn[6];
    const crane_real *arg[4];
    crane_real *res[1];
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

/* xorshift64* uniform in (0, 1), state owned by the caller */
static double uniform01(unsigned long long *state)
{
    unsigned long long z;
    *state ^= *state >> 12;
    *state ^= *state << 25;
    *state ^= *state >> 27;
    z = *state * 2685821657736338717ULL;
    return ((double)(z >> 11) + 0.5) / 9007199254740992.0; /* 2^53 */
}

static double gauss(unsigned long long *state)
{
    const double two_pi = 6.283185307179586;
    double a = uniform01(state), b = uniform01(state);
    return sqrt(-2.0 * log(a)) * cos(two_pi * b);
}

/* The defaults of crane_ctrl/hkf.py FilterSettings for the nominal crane. */
static void filter_defaults(crane_hkf_settings *fs, crane_real P0[36], const crane_real p[4])
{
    const double q = 1e-2, std = 1e-3;
    const double p0d[6] = {0.01, 0.25, 0.01, 0.25, 0.01, 0.25};
    int i;
    memset(fs, 0, sizeof *fs);
    memset(P0, 0, 36 * sizeof(crane_real));
    memcpy(fs->p, p, sizeof fs->p);
    for (i = 0; i < 6; ++i) {
        fs->W[i + 6 * i] = 1.0;
        P0[i + 6 * i] = (crane_real)p0d[i];
    }
    for (i = 0; i < 3; ++i) { /* q [[Ts^3/3, Ts^2/2], [Ts^2/2, Ts]] per (pos, vel) pair */
        int a = 2 * i, b = 2 * i + 1;
        fs->Q[a + 6 * a] = (crane_real)(q * TS * TS * TS / 3.0);
        fs->Q[a + 6 * b] = fs->Q[b + 6 * a] = (crane_real)(q * TS * TS / 2.0);
        fs->Q[b + 6 * b] = (crane_real)(q * TS);
        fs->R[i + 3 * i] = (crane_real)(std * std);
    }
    fs->theta_bar = 0.5;
    fs->Ts = (crane_real)TS;
    fs->substeps = 4;
    fs->hold = 0;
}

static int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    static const crane_real qd[6] = {20.0, 1.0, 20.0, 1.0, 5.0, 0.5};
    const crane_real p[4] = {1.0, 1.0, 0.5, 10.0}; /* M, m, L3, g */
    crane_real x[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
    const crane_real x_d[6] = {0.5, 0.0, 1.0, 0.0, 0.0, 0.0};
    crane_real u_ff[2], u[2], u_prev[2], K[12], P[36], A[36], B[12];
    crane_hinf_tuning tun;
    crane_hinf_work work;
    crane_hinf_info info;
    crane_status st;
    double t_total = 0.0, err = 0.0, t_step[MAX_SAMPLES], t_max = 0.0;
    int k, i, n_samples = (int)(DURATION / TS + 0.5), counts[4] = {0, 0, 0, 0};
    int use_filter = 0, exact = 0;
    crane_hkf_settings fs;
    crane_hkf_work fwork;
    crane_hkf_status fst;
    crane_real x_hat[6], Pf[36], y[3];
    double sq_err[6] = {0, 0, 0, 0, 0, 0}, t_filter = 0.0;
    unsigned long long seed = 20261213ULL;
    int fallback = 0, n_fallback = 0;

    for (i = 1; i < argc; ++i) {
        if (strcmp(argv[i], "--filter") == 0) {
            use_filter = 1;
        } else if (strcmp(argv[i], "--exact") == 0) {
            exact = 1;
        } else {
            fprintf(stderr, "unknown argument %s (expected --filter or --exact)\n", argv[i]);
            return 1;
        }
    }
    if (n_samples > MAX_SAMPLES) {
        fprintf(stderr, "DURATION / TS = %d samples exceeds MAX_SAMPLES = %d\n", n_samples,
                MAX_SAMPLES);
        return 1;
    }
    memset(&tun, 0, sizeof tun);
    for (i = 0; i < 6; ++i) {
        tun.Q[i + 6 * i] = qd[i];
        tun.L[i + 6 * i] = 1.0;
    }
    tun.nL = 6;
    tun.r = (crane_real)0.05;
    tun.rho = 10.0;
    tun.max_iter = 0; /* defaults */
    tun.tol = 0.0;

    u_ff[0] = 0.0;
    u_ff[1] = (p[0] + p[1]) * p[3]; /* holding input at rest */
    memcpy(u_prev, u_ff, sizeof u_ff);

    filter_defaults(&fs, Pf, p);
    memcpy(x_hat, x, sizeof x_hat);
    x_hat[1] = x_hat[3] = x_hat[5] = 0.0; /* velocities are not measured */

    /* cold start at the initial operating point, in C */
    st = crane_hinf_linearize(x, u_prev, p, A, B);
    if (st == CRANE_OK) st = crane_hinf_cold_start(A, B, &tun, P, K, &info, &work);
    if (st != CRANE_OK) {
        fprintf(stderr, "cold start failed: %s\n", crane_status_name(st));
        return 1;
    }

    printf("# scenario s1_right, Ts = %g s, %d RK4 substeps, %s\n", TS, SUBSTEPS,
           use_filter ? "feedback on the H-inf Kalman filter estimate (noise 1e-3)"
                      : "true state feedback");
    printf("# t x_R xdot_R y_R ydot_R theta thetadot F1 F2\n");
    for (k = 0; k < n_samples; ++k) {
        const crane_real *xfb = x;
        double tic;
        if (use_filter) {
            y[0] = (crane_real)(x[0] + 1e-3 * gauss(&seed));
            y[1] = (crane_real)(x[2] + 1e-3 * gauss(&seed));
            y[2] = (crane_real)(x[4] + 1e-3 * gauss(&seed));
            tic = now_s();
            fst = crane_hkf_update(&fs, y, x_hat, Pf, &fallback, &fwork);
            t_filter += now_s() - tic;
            if (fst != CRANE_HKF_OK) {
                fprintf(stderr, "filter update failed at k=%d: %s\n", k,
                        crane_hkf_status_name(fst));
                return 1;
            }
            n_fallback += fallback;
            for (i = 0; i < 6; ++i) {
                double e = (double)x_hat[i] - (double)x[i];
                sq_err[i] += e * e;
            }
            xfb = x_hat;
        }
        tic = now_s();
        st = crane_hinf_step(xfb, u_prev, x_d, u_ff, p, &tun, P, u, K, P, &info, &work);
        t_step[k] = now_s() - tic;
        t_total += t_step[k];
        if (t_step[k] > t_max) t_max = t_step[k];
        counts[st]++;
        if (st != CRANE_OK) {
            /* hold: u, K and P are untouched; keep the last input */
            memcpy(u, u_prev, sizeof u);
        }
        if (k % 10 == 0) {
            printf("%.2f", k * TS);
            for (i = 0; i < 6; ++i) printf(exact ? " %.17g" : " %.6f", (double)x[i]);
            printf(exact ? " %.17g %.17g\n" : " %.4f %.4f\n", (double)u[0], (double)u[1]);
        }
        if (plant_sample(x, u, p)) {
            fprintf(stderr, "plant integration failed at k=%d\n", k);
            return 1;
        }
        if (use_filter) {
            tic = now_s();
            fst = crane_hkf_predict(&fs, u, x_hat, Pf, &fwork);
            t_filter += now_s() - tic;
            if (fst != CRANE_HKF_OK) {
                fprintf(stderr, "filter predict failed at k=%d: %s\n", k,
                        crane_hkf_status_name(fst));
                return 1;
            }
        }
        memcpy(u_prev, u, sizeof u);
    }
    for (i = 0; i < 6; ++i) {
        double d = (double)x[i] - (double)x_d[i];
        err += d * d;
    }
    printf(exact ? "# final state error norm %.17g after %.1f s\n"
                 : "# final state error norm %.3e after %.1f s\n", sqrt(err), DURATION);
    printf("# status counts: ok %d, not converged %d, no solution %d, bad input %d\n",
           counts[0], counts[1], counts[2], counts[3]);
    qsort(t_step, (size_t)n_samples, sizeof t_step[0], cmp_double);
    printf("# time per control step (crane_hinf_step, clock_gettime) over %d steps: "
           "median %.3f us, mean %.3f us, max %.3f us\n", n_samples,
           1e6 * 0.5 * (t_step[(n_samples - 1) / 2] + t_step[n_samples / 2]),
           1e6 * t_total / n_samples, 1e6 * t_max);
    if (use_filter) {
        printf("# estimation RMSE (x_R, xdot_R, y_R, ydot_R, theta, thetadot):");
        for (i = 0; i < 6; ++i) printf(" %.3e", sqrt(sq_err[i] / n_samples));
        printf("\n# filter fallbacks %d\n", n_fallback);
        printf("# mean time per filter sample (crane_hkf_update + crane_hkf_predict): "
               "%.3f us over %d samples\n", 1e6 * t_filter / n_samples, n_samples);
    }
    return (counts[0] == n_samples) ? 0 : 2;
}
