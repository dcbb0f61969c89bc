/*
 * step_trace.h: what benchmarks/step_timing.c and benchmarks/step_cap.c share:
 * the step trace written by crane_ctrl/bench.py write_step_trace (tuning, model
 * parameters, per scenario the controller's inputs of every sample), the timer and the
 * quantiles, the last two also used by benchmarks/filter_timing.c. Header-only (static
 * functions), for these programs.
 */
#ifndef STEP_TRACE_H
#define STEP_TRACE_H
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "crane_hinf.h"

#define NIN 16 /* xhat 6, u_prev 2, x_d 6, u_ff 2 */

#if defined(__x86_64__) || defined(__i386__)
#include <x86intrin.h>
#define HAVE_TSC 1
#else
#define HAVE_TSC 0
#endif

static inline double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static inline unsigned long long ticks(void)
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
static inline double tick_seconds(void)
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

static inline int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* the q-quantile of sorted v[n] (nearest rank) */
static inline double quantile(const double *v, size_t n, double q)
{
    size_t k = (size_t)ceil(q * (double)n);
    if (k < 1) k = 1;
    if (k > n) k = n;
    return v[k - 1];
}

typedef struct {
    crane_hinf_tuning tun;
    crane_real p[4];
    int nscen;
    int *len;      /* samples per scenario */
    double **data; /* per scenario len[s] rows of NIN doubles */
} step_trace;

/* Read TRACE into t (tuning with max_iter 0: the library's default). 0, or 1
 * with a one-line message on stderr. */
static inline int read_trace(const char *path, step_trace *t)
{
    FILE *f = fopen(path, "rb");
    double hdr[36 + 36 + 2 + 1 + 4];
    int i, s;
    if (f == NULL || fread(hdr, sizeof(double), 79, f) != 79 ||
        fread(&t->nscen, sizeof t->nscen, 1, f) != 1 || t->nscen < 1 || t->nscen > 1000) {
        fprintf(stderr, "%s: not a step trace\n", path);
        return 1;
    }
    memset(&t->tun, 0, sizeof t->tun);
    for (i = 0; i < 36; ++i) {
        t->tun.Q[i] = (crane_real)hdr[i];
        t->tun.L[i] = (crane_real)hdr[36 + i];
    }
    t->tun.r = (crane_real)hdr[72];
    t->tun.rho = (crane_real)hdr[73];
    t->tun.nL = (int)hdr[74];
    for (i = 0; i < 4; ++i) t->p[i] = (crane_real)hdr[75 + i];
    t->len = malloc(sizeof(int) * (size_t)t->nscen);
    t->data = malloc(sizeof(double *) * (size_t)t->nscen);
    for (s = 0; s < t->nscen; ++s) {
        size_t n;
        if (fread(&t->len[s], sizeof(int), 1, f) != 1 || t->len[s] < 1) {
            fprintf(stderr, "%s: truncated\n", path);
            return 1;
        }
        n = (size_t)NIN * (size_t)t->len[s];
        t->data[s] = malloc(sizeof(double) * n);
        if (fread(t->data[s], sizeof(double), n, f) != n) {
            fprintf(stderr, "%s: truncated\n", path);
            return 1;
        }
    }
    fclose(f);
    return 0;
}

#endif
