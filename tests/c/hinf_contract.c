/*
 * hinf_contract.c: the contract of crane_hinf_step (csrc/crane_hinf.h), run by
 * tests/test_hinf_contract.py natively and under valgrind memcheck.
 *
 *   1. any work-struct content is safe: random bytes, all NaN, all 0xFF bytes,
 *      the reuse tag set over a NaN / garbage / out-of-range factorisation, and
 *      the stale operator of another problem all give CRANE_OK and the P of a
 *      zeroed work struct to 1e-9 relative (round-off: the path differs);
 *   2. info is written on every return (filled with a byte pattern first);
 *   3. inputs outside the documented range give CRANE_BAD_INPUT;
 *   4. the iteration cap: CRANE_BUDGET_EXHAUSTED, failed_check 6, outputs untouched.
 *
 * The work structs live on the stack and are filled by hand before use (the
 * "garbage-filled stack memory" of issue 18); prints "contract ok" and
 * returns 0, or names the first broken promise and returns 1.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "crane_hinf.h"

#include "expect.h"

static void fill_random(void *buf, size_t n)
{
    unsigned char *b = buf;
    size_t i;
    for (i = 0; i < n; ++i) b[i] = (unsigned char)(next_u64() >> 56);
}

static double rel_diff(const double *a, const double *b, int n)
{
    double d = 0.0, m = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        if (fabs(a[i] - b[i]) > d || a[i] != a[i] || b[i] != b[i]) d = fabs(a[i] - b[i]);
        if (fabs(b[i]) > m) m = fabs(b[i]);
    }
    return d / (m > 0.0 ? m : 1.0);
}

static crane_hinf_tuning tun;
static const double p[4] = {1.0, 1.0, 0.5, 10.0};
static const double x0[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
static const double x1[6] = {0.01, 0.02, 1.01, -0.01, 0.05, 0.1};
static const double xd[6] = {0.5, 0.0, 1.0, 0.0, 0.0, 0.0};
static double uff[2], P0[36];

/* one step at x1 from P0 with a given work struct: status, P, u */
static crane_status step_with(crane_hinf_work *w, const crane_hinf_tuning *t, double P[36],
                              double u[2], crane_hinf_info *info)
{
    double K[12];
    return crane_hinf_step(x1, uff, xd, uff, p, t, P0, u, K, P, info, w);
}

static int info_written(const crane_hinf_info *info, int max_iter)
{
    return info->failed_check >= 0 && info->failed_check <= 7 && info->iterations >= 0 &&
           info->iterations <= max_iter;
}

int main(void)
{
    crane_hinf_work w0, w; /* on the stack, filled by hand below */
    crane_hinf_info info;
    double A[36], B[12], K[12], Pref[36], uref[2], P[36], u[2];
    crane_status st;
    int pattern;

    default_tuning(&tun);
    uff[0] = 0.0;
    uff[1] = (p[0] + p[1]) * p[3];

    memset(&w0, 0, sizeof w0);
    st = crane_hinf_linearize(x0, uff, p, A, B);
    if (st == CRANE_OK) st = crane_hinf_cold_start(A, B, &tun, P0, K, &info, &w0);
    EXPECT(st == CRANE_OK, "cold start: %s", crane_status_name(st));
    memset(&w0, 0, sizeof w0);
    st = step_with(&w0, &tun, Pref, uref, &info);
    EXPECT(st == CRANE_OK, "fresh step: %s", crane_status_name(st));

    /* 1. any work content: same result as the zeroed struct */
    for (pattern = 0; pattern < 7; ++pattern) {
        static const char *names[] = {"random bytes", "all NaN", "all 0xFF", "tag + NaN factor",
                                      "tag + random factor", "tag + pivots out of range",
                                      "stale (other problem)"};
        double *d = (double *)(void *)&w;
        size_t nd = sizeof w / sizeof(double), k;
        fill_random(&w, sizeof w);
        switch (pattern) {
        case 1: for (k = 0; k < nd; ++k) d[k] = NAN; break;
        case 2: memset(&w, 0xFF, sizeof w); break;
        case 3: case 4: case 5:
            /* a successful step leaves the tag and a valid operator: copy its tag */
            memcpy(&w, &w0, sizeof w);
            if (pattern == 3) for (k = 0; k < sizeof w.M / sizeof w.M[0]; ++k) w.M[k] = NAN;
            if (pattern == 4) fill_random(w.M, sizeof w.M);
            if (pattern == 5) for (k = 0; k < sizeof w.piv / sizeof w.piv[0]; ++k) w.piv[k] = 1000;
            if (pattern == 5) fill_random(w.dinv, sizeof w.dinv);
            break;
        case 6: {
            crane_hinf_tuning other = tun;
            const double xo[6] = {-0.4, 0.3, 1.6, 0.2, -0.3, 0.5};
            double Po[36];
            other.rho = 5.0;
            other.r = 0.2;
            memset(&w, 0, sizeof w);
            st = crane_hinf_linearize(xo, uff, p, A, B);
            if (st == CRANE_OK) st = crane_hinf_cold_start(A, B, &other, Po, K, &info, &w);
            if (st == CRANE_OK)
                st = crane_hinf_step(xo, uff, xd, uff, p, &other, Po, u, K, Po, &info, &w);
            EXPECT(st == CRANE_OK, "stale set-up: %s", crane_status_name(st));
            break;
        }
        default: break;
        }
        memset(&info, 0xA5, sizeof info);
        st = step_with(&w, &tun, P, u, &info);
        EXPECT(st == CRANE_OK, "work '%s': %s", names[pattern], crane_status_name(st));
        EXPECT(st != CRANE_OK || rel_diff(P, Pref, 36) <= 1e-9, "work '%s': P differs by %.3g",
               names[pattern], rel_diff(P, Pref, 36));
        EXPECT(st != CRANE_OK || rel_diff(u, uref, 2) <= 1e-9, "work '%s': u differs by %.3g",
               names[pattern], rel_diff(u, uref, 2));
        EXPECT(info_written(&info, CRANE_NEWTON_MAX_ITER) && info.failed_check == 0,
               "work '%s': info not written", names[pattern]);
    }

    /* 2 + 3. bad input: status, info written (failed_check 7), outputs untouched */
    for (pattern = 0; pattern < 9; ++pattern) {
        static const char *names[] = {"NULL u", "NaN xhat", "xhat 1e300", "u_ff 1.7e308",
                                      "x_d 2e6", "p 0", "max_iter 101", "r 0", "nL 7"};
        double xb[6], ub[2], xdb[6], pb[4], Pout[36], Kout[12], uout[2], sentinel;
        crane_hinf_tuning tb = tun;
        memcpy(xb, x1, sizeof xb);
        memcpy(ub, uff, sizeof ub);
        memcpy(xdb, xd, sizeof xdb);
        memcpy(pb, p, sizeof pb);
        memset(Pout, 0x5A, sizeof Pout);
        memset(Kout, 0x5A, sizeof Kout);
        memset(uout, 0x5A, sizeof uout);
        memcpy(&sentinel, Pout, sizeof sentinel);
        switch (pattern) {
        case 1: xb[2] = NAN; break;
        case 2: xb[0] = 1e300; break;
        case 3: ub[1] = 1.7e308; break;
        case 4: xdb[0] = 2e6; break;
        case 5: pb[1] = 0.0; break;
        case 6: tb.max_iter = CRANE_MAX_ITER_LIMIT + 1; break;
        case 7: tb.r = 0.0; break;
        case 8: tb.nL = 7; break;
        default: break;
        }
        memset(&info, 0xA5, sizeof info);
        st = crane_hinf_step(xb, uff, xdb, ub, pb, &tb, P0, pattern == 0 ? NULL : uout, Kout,
                             Pout, &info, &w0);
        EXPECT(st == CRANE_BAD_INPUT, "%s: %s, expected bad input", names[pattern],
               crane_status_name(st));
        EXPECT(info.failed_check == 7 && info.iterations == 0 && isnan(info.residual) &&
                   isnan(info.A[0]), "%s: info not written", names[pattern]);
        EXPECT(memcmp(&Pout[0], &sentinel, sizeof sentinel) == 0 &&
                   memcmp(&Kout[0], &sentinel, sizeof sentinel) == 0 &&
                   memcmp(&uout[0], &sentinel, sizeof sentinel) == 0,
               "%s: outputs written", names[pattern]);
    }
    /* bad input of the other entry points writes info too */
    memset(&info, 0xA5, sizeof info);
    st = crane_hinf_riccati(A, B, NULL, P0, P, K, &info, &w0);
    EXPECT(st == CRANE_BAD_INPUT && info.failed_check == 7, "riccati NULL tuning: info");
    memset(&info, 0xA5, sizeof info);
    st = crane_hinf_cold_start(A, NULL, &tun, P, K, &info, &w0);
    EXPECT(st == CRANE_BAD_INPUT && info.failed_check == 7, "cold start NULL B: info");

    /* 4. the iteration cap: one iteration from P0 cannot reach the stop rule at x1 */
    {
        crane_hinf_tuning t1 = tun;
        double Pout[36], sentinel;
        memset(Pout, 0x5A, sizeof Pout);
        memcpy(&sentinel, Pout, sizeof sentinel);
        t1.max_iter = 1;
        memset(&w, 0, sizeof w);
        memset(&info, 0xA5, sizeof info);
        st = crane_hinf_step(x1, uff, xd, uff, p, &t1, P0, u, K, Pout, &info, &w);
        EXPECT(st == CRANE_BUDGET_EXHAUSTED, "max_iter 1: %s, expected budget exhausted",
               crane_status_name(st));
        EXPECT(info.failed_check == 6 && info.iterations == 1, "max_iter 1: info %d %d",
               info.failed_check, info.iterations);
        EXPECT(memcmp(&Pout[0], &sentinel, sizeof sentinel) == 0, "max_iter 1: P written");
        EXPECT(strcmp(crane_status_name(CRANE_BUDGET_EXHAUSTED), "budget exhausted") == 0,
               "status name");
    }
    /* every other return path writes info: rho far below the feasible bound */
    {
        crane_hinf_tuning tl = tun;
        tl.rho = 0.05;
        memset(&w, 0, sizeof w);
        memset(&info, 0xA5, sizeof info);
        st = step_with(&w, &tl, P, u, &info);
        EXPECT(st != CRANE_OK, "rho 0.05 accepted");
        EXPECT(info_written(&info, CRANE_NEWTON_MAX_ITER) && info.failed_check != 0,
               "rho 0.05 (%s): info not written", crane_status_name(st));
    }
    if (failures == 0) printf("contract ok\n");
    return failures != 0;
}
