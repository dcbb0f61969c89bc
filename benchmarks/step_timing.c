/*
 * step_timing.c: the time distribution of crane_hinf_step along recorded
 * closed loops (the percentile run of `make bench`, crane_ctrl/bench.py
 * pure_c_percentiles).
 *
 *   step_timing TRACE [MIN_STEPS [MAX_ITER [DUMP]]]
 *
 * TRACE (written by crane_ctrl/bench.py write_step_trace) holds the tuning,
 * the model parameters and, per scenario, the controller's inputs of every
 * sample (xhat, u_prev, x_d, u_ff) of one closed-loop run. The program cycles
 * through the scenarios until at least MIN_STEPS (default 100000) warm steps
 * were timed. At each scenario's first sample it times the cold start
 * (crane_hinf_linearize + crane_hinf_cold_start) separately; the warm steps
 * then chain P from one call to the next exactly as the loop does, so every
 * move start (the setpoint step at t = 0, the largest change of the
 * linearisation point) is among the timed steps.
 *
 * Time: the x86 time-stamp counter (rdtsc, calibrated against CLOCK_MONOTONIC)
 * where available, since clock_gettime itself costs about 0.15 us in this
 * VM; clock_gettime elsewhere. Output: one line of key=value pairs (times in
 * microseconds) for the benchmark to parse, after human-readable lines.
 *
 * Precision-agnostic: built with -DCRANE_FLOAT32 (crane_real = float) it runs the
 * single-precision step on the same trace. With DUMP, one pass over the
 * scenarios writes per warm step the status, u (2) and P (36) as doubles to
 * DUMP (crane_ctrl/bench.py float_accuracy compares a float and a double run).
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "crane_hinf.h"

#if defined(__x86_64__) || defined(__i386__)
#include <x86intrin.h>
#define HAVE_TSC 1
#else
#define HAVE_TSC 0
#endif

static double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static unsigned long long ticks(void)
{
#if HAVE_TSC
    return __rdtsc();
#else
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (unsigned long long)ts.tv_sec * 1000000000ULL + (unsigned long long)ts.tv_nsec;
#endif
}

/* seconds per tick */
static double tick_seconds(void)
{
#if HAVE_TSC
    double t0 = mono_s(), t1;
    unsigned long long c0 = ticks(), c1;
    do { t1 = mono_s(); } while (t1 - t0 < 0.05);
    c1 = ticks();
    return (t1 - t0) / (double)(c1 - c0);
#else
    return 1e-9;
#endif
}

static int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* the q-quantile of sorted v[n] (nearest rank) */
static double quantile(const double *v, size_t n, double q)
{
    size_t k = (size_t)ceil(q * (double)n);
    if (k < 1) k = 1;
    if (k > n) k = n;
    return v[k - 1];
}

#define NIN 16 /* xhat 6, u_prev 2, x_d 6, u_ff 2 */

int main(int argc, char **argv)
{
    FILE *f;
    int nscen, s, i, nL;
    int *len;
    double **data, hdr[36 + 36 + 2 + 1 + 4];
    long min_steps = argc > 2 ? atol(argv[2]) : 100000L;
    crane_hinf_tuning tun;
    crane_hinf_work work;
    crane_hinf_info info;
    crane_real p[4], P[36], K[12], u[2], A[36], B[12], in[NIN];
    double *t_step, *t_cold, sec;
    FILE *dump = NULL;
    long n_steps = 0, cap_steps, n_cold = 0, cap_cold, counts[8] = {0, 0, 0, 0, 0, 0, 0, 0}, above10 = 0;
    long iters_hist[64], fails = 0, iters_sum = 0;
    int max_iters = 0;

    if (argc < 2) {
        fprintf(stderr, "usage: step_timing TRACE [MIN_STEPS]\n");
        return 1;
    }
    f = fopen(argv[1], "rb");
    if (f == NULL || fread(hdr, sizeof(double), 79, f) != 79 ||
        fread(&nscen, sizeof nscen, 1, f) != 1 || nscen < 1 || nscen > 1000) {
        fprintf(stderr, "%s: not a step trace\n", argv[1]);
        return 1;
    }
    memset(&tun, 0, sizeof tun);
    for (i = 0; i < 36; ++i) {
        tun.Q[i] = (crane_real)hdr[i];
        tun.L[i] = (crane_real)hdr[36 + i];
    }
    tun.r = (crane_real)hdr[72];
    tun.rho = (crane_real)hdr[73];
    nL = (int)hdr[74];
    tun.nL = nL;
    for (i = 0; i < 4; ++i) p[i] = (crane_real)hdr[75 + i];
    if (argc > 3) tun.max_iter = atoi(argv[3]);
    if (argc > 4 && (dump = fopen(argv[4], "wb")) == NULL) {
        fprintf(stderr, "cannot write %s\n", argv[4]);
        return 1;
    }
    len = malloc(sizeof(int) * (size_t)nscen);
    data = malloc(sizeof(double *) * (size_t)nscen);
    for (s = 0; s < nscen; ++s) {
        if (fread(&len[s], sizeof(int), 1, f) != 1 || len[s] < 1) {
            fprintf(stderr, "%s: truncated\n", argv[1]);
            return 1;
        }
        data[s] = malloc(sizeof(double) * NIN * (size_t)len[s]);
        if (fread(data[s], sizeof(double), (size_t)(NIN * len[s]), f) != (size_t)(NIN * len[s])) {
            fprintf(stderr, "%s: truncated\n", argv[1]);
            return 1;
        }
    }
    fclose(f);
    cap_steps = min_steps + 100000L;
    cap_cold = cap_steps / 10 + nscen;
    t_step = malloc(sizeof(double) * (size_t)cap_steps);
    t_cold = malloc(sizeof(double) * (size_t)cap_cold);
    memset(iters_hist, 0, sizeof iters_hist);
    sec = tick_seconds();
    while (n_steps < min_steps || (dump != NULL && n_steps == 0)) {
        for (s = 0; s < nscen && n_steps < cap_steps - len[s]; ++s) {
            const double *d = data[s];
            unsigned long long c0;
            crane_status st;
            for (i = 0; i < NIN; ++i) in[i] = (crane_real)d[i];
            c0 = ticks();
            st = crane_hinf_linearize(in, in + 6, p, A, B);
            if (st == CRANE_OK) st = crane_hinf_cold_start(A, B, &tun, P, K, &info, &work);
            t_cold[n_cold++] = (double)(ticks() - c0) * sec;
            if (st != CRANE_OK) {
                fprintf(stderr, "scenario %d: cold start failed: %s\n", s, crane_status_name(st));
                return 1;
            }
            for (i = 0; i < len[s]; ++i) {
                const double *r = d + NIN * i;
                int m;
                for (m = 0; m < NIN; ++m) in[m] = (crane_real)r[m];
                c0 = ticks();
                st = crane_hinf_step(in, in + 6, in + 8, in + 14, p, &tun, P, u, K, P, &info,
                                     &work);
                t_step[n_steps++] = (double)(ticks() - c0) * sec;
                if (dump != NULL) {
                    double row[39];
                    row[0] = (double)st;
                    for (m = 0; m < 2; ++m) row[1 + m] = st == CRANE_OK ? (double)u[m] : NAN;
                    for (m = 0; m < 36; ++m) row[3 + m] = (double)P[m];
                    fwrite(row, sizeof row, 1, dump);
                }
                if ((int)st >= 0 && (int)st < 8) counts[st]++;
                iters_sum += info.iterations;
                if (st != CRANE_OK) ++fails; /* hold: P, K, u untouched */
                if (info.iterations >= 0 && info.iterations < 64) iters_hist[info.iterations]++;
                if (info.iterations > max_iters) max_iters = info.iterations;
            }
        }
    }
    if (dump != NULL) fclose(dump);
    qsort(t_step, (size_t)n_steps, sizeof(double), cmp_double);
    qsort(t_cold, (size_t)n_cold, sizeof(double), cmp_double);
    {
        double med = quantile(t_step, (size_t)n_steps, 0.5);
        long k;
        for (k = 0; k < n_steps; ++k) above10 += t_step[k] > 10.0 * med;
        printf("# %ld warm steps over %d scenarios (%s timer)\n", n_steps, nscen,
               HAVE_TSC ? "rdtsc" : "clock_gettime");
        printf("# iterations per step:");
        for (k = 0; k <= max_iters && k < 64; ++k) printf(" %ld:%ld", k, iters_hist[k]);
        printf("\n");
        printf("steps=%ld p50=%.4f p99=%.4f p999=%.4f max=%.4f mean_iters=%.4f above10x=%ld "
               "ok=%ld not_converged=%ld no_solution=%ld bad_input=%ld budget=%ld "
               "cold_n=%ld cold_p50=%.4f cold_max=%.4f\n",
               n_steps, 1e6 * med, 1e6 * quantile(t_step, (size_t)n_steps, 0.99),
               1e6 * quantile(t_step, (size_t)n_steps, 0.999), 1e6 * t_step[n_steps - 1],
               (double)iters_sum / (double)n_steps, above10, counts[0], counts[1], counts[2], counts[3], fails, n_cold,
               1e6 * quantile(t_cold, (size_t)n_cold, 0.5), 1e6 * t_cold[n_cold - 1]);
    }
    return 0;
}
