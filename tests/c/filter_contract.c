/*
 * filter_contract.c: the work-struct and input-range contract of the filter steps
 * (csrc/crane_hkf.h, "Input range" and "Work struct"), run by
 * tests/test_clib_contract.py natively and under valgrind.
 *
 * The same sequence of calls (update, predict, step on the 6-state filter;
 * update, predict on the 8-state one; then out-of-range inputs) is run with
 * the work struct (a) zeroed: the reference; (b) an uninitialised stack
 * variable on a stack first scribbled with a byte pattern; (c) 0xFF bytes;
 * (d) NaN-filled; (e) stale from a run with other settings. Every status and
 * every output byte must equal the reference; the out-of-range calls must
 * return CRANE_HKF_BAD_INPUT, write *fallback = 0 and leave the outputs
 * untouched. Valgrind (--error-exitcode) flags any read of uninitialised
 * memory. Prints "ok <checks>" and exits 0, or names the first failure.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "crane_dhkf.h"
#include "crane_hkf.h"

#define STEPS 20
enum { ZEROED, UNINIT, ONES, NANS, STALE };

typedef struct {
    int status[4 * STEPS + 16];
    int fallback[4 * STEPS + 16];
    double x[8], P[64];
    int n;
} record;

static int checks = 0, failures = 0;

static void require(int cond, const char *what, int mode)
{
    ++checks;
    if (!cond) {
        ++failures;
        fprintf(stderr, "FAIL (work mode %d): %s\n", mode, what);
    }
}

/* writes a byte pattern over the stack region the next call will use */
static void scribble(unsigned char pattern)
{
    volatile unsigned char junk[1 << 16];
    size_t i;
    for (i = 0; i < sizeof junk; ++i) junk[i] = (unsigned char)(pattern ^ (i * 131u));
}

static void settings(crane_hkf_settings *s, double theta_bar, double M)
{
    const double Ts = 0.01, q = 1e-2;
    int i;
    memset(s, 0, sizeof *s);
    s->p[0] = M; s->p[1] = 1.0; s->p[2] = 0.5; s->p[3] = 10.0;
    for (i = 0; i < 6; ++i) s->W[i + 6 * i] = 1.0;
    for (i = 0; i < 3; ++i) {
        int a = 2 * i, b = 2 * i + 1;
        s->Q[a + 6 * a] = q * Ts * Ts * Ts / 3.0;
        s->Q[a + 6 * b] = s->Q[b + 6 * a] = q * Ts * Ts / 2.0;
        s->Q[b + 6 * b] = q * Ts;
        s->R[i + 3 * i] = 1e-6;
    }
    s->theta_bar = theta_bar;
    s->Ts = Ts;
    s->substeps = 4;
    s->hold = 1;
}

static void fill(void *w, size_t n, int mode)
{
    size_t i;
    const double nan = NAN;
    if (mode == ZEROED) memset(w, 0, n);
    if (mode == ONES) memset(w, 0xFF, n);
    if (mode == NANS) {
        for (i = 0; i + sizeof nan <= n; i += sizeof nan) memcpy((char *)w + i, &nan, sizeof nan);
    }
}

static void measurement(int k, double y[3])
{
    y[0] = 0.1 + 0.001 * sin(0.7 * k);
    y[1] = 1.0 + 0.001 * cos(1.3 * k);
    y[2] = 0.05 * cos(0.2 * k);
}

static void bad_inputs_hkf(const crane_hkf_settings *s0, double *x, double *P,
                           crane_hkf_work *w, record *rec, int mode)
{
    const double u[2] = {0.0, 20.0};
    double y[3] = {0.1, 1.0, 0.0}, x0[6], P0[36], xp[6] = {0};
    crane_hkf_settings s;
    int fb, i;
    memcpy(x0, x, sizeof x0);
    memcpy(P0, P, sizeof P0);
    for (i = 0; i < 6; ++i) {
        s = *s0;
        fb = 7;
        y[2] = 0.0;
        switch (i) {
        case 0: y[2] = NAN; break;
        case 1: y[2] = 1e300; break;
        case 2: y[2] = 2.0 * CRANE_HKF_Y_MAX; break;
        case 3: s.substeps = 0; break;
        case 4: s.hold = 2; break;
        default: s.R[0] = -1.0; break; /* R not PD */
        }
        rec->status[rec->n] = crane_hkf_step(&s, y, u, x, P, xp, &fb, w);
        rec->fallback[rec->n++] = fb;
        require(rec->status[rec->n - 1] == CRANE_HKF_BAD_INPUT, "out of range -> BAD_INPUT", mode);
        require(fb == 0, "*fallback written (0) on BAD_INPUT", mode);
        require(memcmp(x, x0, sizeof x0) == 0 && memcmp(P, P0, sizeof P0) == 0,
                "outputs untouched on BAD_INPUT", mode);
    }
    fb = 7;
    rec->status[rec->n] = crane_hkf_update(s0, y, x, P, &fb, NULL);
    rec->fallback[rec->n++] = fb;
    require(rec->status[rec->n - 1] == CRANE_HKF_BAD_INPUT && fb == 0, "NULL work -> BAD_INPUT",
            mode);
}

static void run_hkf(int mode, crane_hkf_work *given, record *rec)
{
    crane_hkf_work local; /* uninitialised on purpose (mode UNINIT) */
    crane_hkf_work *w = given != NULL ? given : &local;
    crane_hkf_settings s;
    const double u[2] = {0.0, 20.0};
    double y[3], x[6] = {0.1, 0.0, 1.0, 0.0, 0.05, 0.0}, P[36] = {0}, xp[6];
    int k, i, fb;
    if (mode != UNINIT && mode != STALE) fill(w, sizeof *w, mode);
    settings(&s, 3000.0, 1.0); /* theta_bar large: the hold fallback runs too */
    for (i = 0; i < 6; ++i) P[i + 6 * i] = (i % 2 == 0) ? 0.01 : 0.25;
    memset(rec, 0, sizeof *rec);
    for (k = 0; k < STEPS; ++k) {
        measurement(k, y);
        rec->status[rec->n] = crane_hkf_update(&s, y, x, P, &fb, w);
        rec->fallback[rec->n++] = fb;
        rec->status[rec->n++] = crane_hkf_predict(&s, u, x, P, w);
        measurement(k + STEPS, y);
        rec->status[rec->n] = crane_hkf_step(&s, y, u, x, P, xp, &fb, w);
        rec->fallback[rec->n++] = fb;
    }
    bad_inputs_hkf(&s, x, P, w, rec, mode);
    memcpy(rec->x, x, sizeof x);
    memcpy(rec->P, P, sizeof P);
}

static void run_dhkf(int mode, crane_dhkf_work *given, record *rec)
{
    crane_dhkf_work local; /* uninitialised on purpose (mode UNINIT) */
    crane_dhkf_work *w = given != NULL ? given : &local;
    crane_dhkf_settings ds;
    const double u[2] = {0.0, 20.0};
    double y[3], z[8] = {0.1, 0.0, 1.0, 0.0, 0.05, 0.0, 0.0, 0.0}, P[64] = {0}, z0[8], P0[64];
    int k, i, fb;
    if (mode != UNINIT && mode != STALE) fill(w, sizeof *w, mode);
    settings(&ds.base, 0.5, 1.0);
    ds.q[0] = ds.q[1] = 2.0;
    ds.q_x_rest = 0.02;
    ds.motion_speed = 0.1;
    ds.motion_rate = 0.5;
    for (i = 0; i < 6; ++i) P[i + 8 * i] = (i % 2 == 0) ? 0.01 : 0.25;
    P[6 + 8 * 6] = 0.01;
    P[7 + 8 * 7] = 25.0;
    memset(rec, 0, sizeof *rec);
    for (k = 0; k < STEPS; ++k) {
        measurement(k, y);
        rec->status[rec->n] = crane_dhkf_update(&ds, y, z, P, &fb, w);
        rec->fallback[rec->n++] = fb;
        rec->status[rec->n++] = crane_dhkf_predict(&ds, u, z, P, w);
    }
    memcpy(z0, z, sizeof z);
    memcpy(P0, P, sizeof P);
    y[2] = 1e300;
    fb = 7;
    rec->status[rec->n] = crane_dhkf_update(&ds, y, z, P, &fb, w);
    rec->fallback[rec->n++] = fb;
    require(rec->status[rec->n - 1] == CRANE_HKF_BAD_INPUT && fb == 0 &&
            memcmp(z, z0, sizeof z) == 0 && memcmp(P, P0, sizeof P) == 0,
            "dhkf y = 1e300 -> BAD_INPUT, untouched", mode);
    memcpy(rec->x, z, sizeof z);
    memcpy(rec->P, P, sizeof P);
}

static int same(const record *a, const record *b)
{
    return a->n == b->n && memcmp(a->status, b->status, sizeof a->status) == 0 &&
           memcmp(a->fallback, b->fallback, sizeof a->fallback) == 0 &&
           memcmp(a->x, b->x, sizeof a->x) == 0 && memcmp(a->P, b->P, sizeof a->P) == 0;
}

int main(void)
{
    static crane_hkf_work hw;
    static crane_dhkf_work dw;
    record ref, got;
    int mode, k, ok_steps = 0, fallbacks = 0;
    unsigned char pattern;
    run_hkf(ZEROED, &hw, &ref);
    for (k = 0; k < 3 * STEPS; ++k) {
        ok_steps += ref.status[k] == CRANE_HKF_OK;
        fallbacks += ref.fallback[k] == 1;
    }
    require(ok_steps == 3 * STEPS, "reference run: every step CRANE_HKF_OK", ZEROED);
    require(fallbacks > 0, "reference run: the hold fallback was exercised", ZEROED);
    for (pattern = 0; pattern < 3; ++pattern) {
        scribble((unsigned char)(0x5A * pattern + 1));
        run_hkf(UNINIT, NULL, &got);
        require(same(&ref, &got), "hkf: uninitialised stack work == zeroed work", UNINIT);
    }
    for (mode = ONES; mode <= NANS; ++mode) {
        run_hkf(mode, &hw, &got);
        require(same(&ref, &got), "hkf: garbage-filled work == zeroed work", mode);
    }
    run_dhkf(ZEROED, &dw, &got); /* leaves 8-state scratch in dw */
    memcpy(&hw, &dw, sizeof hw < sizeof dw ? sizeof hw : sizeof dw);
    run_hkf(STALE, &hw, &got);
    require(same(&ref, &got), "hkf: stale work (another filter's) == zeroed work", STALE);

    run_dhkf(ZEROED, &dw, &ref);
    for (k = 0; k < 2 * STEPS; ++k) ok_steps += ref.status[k] == CRANE_HKF_OK;
    require(ok_steps == 5 * STEPS, "dhkf reference run: every step CRANE_HKF_OK", ZEROED);
    for (pattern = 0; pattern < 3; ++pattern) {
        scribble((unsigned char)(0xA5 * pattern + 3));
        run_dhkf(UNINIT, NULL, &got);
        require(same(&ref, &got), "dhkf: uninitialised stack work == zeroed work", UNINIT);
    }
    for (mode = ONES; mode <= NANS; ++mode) {
        run_dhkf(mode, &dw, &got);
        require(same(&ref, &got), "dhkf: garbage-filled work == zeroed work", mode);
    }
    run_hkf(ZEROED, &hw, &got);
    memcpy(&dw, &hw, sizeof hw < sizeof dw ? sizeof hw : sizeof dw);
    run_dhkf(STALE, &dw, &got);
    require(same(&ref, &got), "dhkf: stale work == zeroed work", STALE);
    if (failures) {
        fprintf(stderr, "%d of %d checks failed\n", failures, checks);
        return 1;
    }
    printf("ok %d checks, %d hold fallbacks\n", checks, fallbacks);
    return 0;
}
