/*
 * step_internals.c: the warm step's speed-ups checked against independent truths
 * (tests/test_step_internals.py). Built as one translation unit with the library's
 * step (it includes csrc/crane_hinf.c) so that it can call the static helpers.
 *
 *   1. gj_inverse_ns (two pivots per sweep, its row exchanges applied to each
 *      solution by inv_apply_ns) is bit for bit a textbook one-pivot Gauss-Jordan
 *      inverse written here, on 200 random Lyapunov operators of stable 6x6
 *      matrices: the same matrix once the exchanges are undone, the same inv(M) b for
 *      random b; |inv(M) M - I| <= 21 kappa_1(M) eps; a singular operator is
 *      refused;
 *   2. along a smooth closed loop (scenario s1_right, true state, the generated
 *      plant) every step's P equals, to 1e-10 relative, the P of the same step from
 *      the plain warm start (a copy of the work struct with the chain broken);
 *      the extrapolation is used on most steps and saves iterations;
 *   3. a jump of the operating point during steady tracking: the same P as the
 *      plain start, and the next step does not extrapolate;
 *   4. a corrupted history (P_in / P_in2 garbage, NaN, or off by 0.5 %) with the
 *      chain intact: CRANE_OK and the plain start's P to 1e-9;
 *   5. the tuning cache (its validation verdict): with a corrupted key or tag, or
 *      another tuning, the step gives the P of a fresh work struct bit for bit; a
 *      changed, invalid tuning is refused;
 *   6. the stored operator's debt (CHORD_DEBT_MAX): along s1 with noise on the
 *      state the controller sees (as the filter's estimate has), every step's P
 *      equals to 1e-9 relative the P of the same step with the debt spent (the
 *      rule before it: refactor at the first slow chord step), with fewer
 *      factorisations; a corrupted debt (NaN, negative, huge) gives that P too.
 * Prints "internals ok" and returns 0, or names the first broken promise.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "../../csrc/crane_hinf.c"

#include "expect.h"

static double uniform(void) /* in [-0.5, 0.5) */
{
    return (double)(next_u64() >> 11) / 9007199254740992.0 - 0.5;
}

static double rel_diff(const double *a, const double *b, int n)
{
    double d = 0.0, m = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        if (!(fabs(a[i] - b[i]) <= d)) d = fabs(a[i] - b[i]); /* NaN counts */
        if (fabs(b[i]) > m) m = fabs(b[i]);
    }
    return d / (m > 0.0 ? m : 1.0);
}

/* the textbook in-place Gauss-Jordan inverse (one pivot per sweep, row-major T) */
static int gj_reference(double *T)
{
    int perm[NS], i, j, k;
    for (k = 0; k < NS; ++k) {
        int p = k;
        double best = fabs(T[NS * k + k]), inv;
        for (i = k + 1; i < NS; ++i) {
            if (fabs(T[NS * i + k]) > best) { best = fabs(T[NS * i + k]); p = i; }
        }
        perm[k] = p;
        if (!(best > 0.0) || !isfinite(best)) return 1;
        for (j = 0; j < NS && p != k; ++j) {
            double t = T[NS * k + j];
            T[NS * k + j] = T[NS * p + j];
            T[NS * p + j] = t;
        }
        inv = 1.0 / T[NS * k + k];
        T[NS * k + k] = 1.0;
        for (j = 0; j < NS; ++j) T[NS * k + j] *= inv;
        for (i = 0; i < NS; ++i) {
            double f = T[NS * i + k];
            if (i == k || f == 0.0) continue;
            T[NS * i + k] = 0.0;
            for (j = 0; j < NS; ++j) T[NS * i + j] -= f * T[NS * k + j];
        }
    }
    for (k = NS - 1; k >= 0; --k) {
        for (i = 0; i < NS && perm[k] != k; ++i) {
            double t = T[NS * i + k];
            T[NS * i + k] = T[NS * i + perm[k]];
            T[NS * i + perm[k]] = t;
        }
    }
    return 0;
}

static void check_inverse(void)
{
    double Ac[36], M[NS * NS], Mi[NS * NS], Mr[NS * NS], b[NS], x[NS], xr[NS];
    int t, i, j, k, perm[NS], equal = 1, equal_solve = 1;
    double worst = 0.0; /* the largest |inv(M) M - I| in units of kappa_1(M) eps */
    for (t = 0; t < 200; ++t) {
        for (i = 0; i < 36; ++i) Ac[i] = 2.0 * uniform();
        for (i = 0; i < N; ++i) Ac[i + N * i] -= 1.5 + uniform(); /* Hurwitz: M invertible */
        lyap_operator(Ac, M);
        memcpy(Mi, M, sizeof M);
        memcpy(Mr, M, sizeof M);
        EXPECT(gj_inverse_ns(Mi, perm) == 0 && gj_reference(Mr) == 0, "operator %d refused", t);
        for (i = 0; i < NS; ++i) b[i] = uniform();
        inv_apply_ns(Mi, perm, b, x);
        for (i = 0; i < NS; ++i) { /* the reference inverse (column-major) times b */
            xr[i] = 0.0;
        }
        for (k = 0; k < NS; ++k) {
            for (i = 0; i < NS; ++i) xr[i] += Mr[i + NS * k] * b[k];
        }
        equal_solve &= memcmp(x, xr, sizeof x) == 0;
        for (k = NS - 1; k >= 0; --k) { /* undo the exchanges: the reference's matrix */
            for (i = 0; i < NS && perm[k] != k; ++i) {
                double s = Mi[NS * i + k];
                Mi[NS * i + k] = Mi[NS * i + perm[k]];
                Mi[NS * i + perm[k]] = s;
            }
        }
        equal &= memcmp(Mi, Mr, sizeof Mi) == 0;
        { /* inv(M) M - I against the rounding bound, relative to kappa_1(M) eps */
            double n1 = 0.0, ni1 = 0.0, dev = 0.0;
            for (j = 0; j < NS; ++j) {
                double c1 = 0.0, ci1 = 0.0;
                for (i = 0; i < NS; ++i) {
                    double s = 0.0;
                    for (k = 0; k < NS; ++k) s += Mi[i + NS * k] * M[k + NS * j];
                    s -= (i == j);
                    if (fabs(s) > dev) dev = fabs(s);
                    c1 += fabs(M[i + NS * j]);
                    ci1 += fabs(Mi[i + NS * j]);
                }
                if (c1 > n1) n1 = c1;
                if (ci1 > ni1) ni1 = ci1;
            }
            dev /= n1 * ni1 * 2.220446049250313e-16; /* in units of kappa_1 eps */
            if (dev > worst) worst = dev;
        }
    }
    EXPECT(equal, "two-pivot Gauss-Jordan differs from the one-pivot reference");
    EXPECT(equal_solve, "inv_apply_ns differs from the reference inverse times b");
    EXPECT(worst <= (double)NS, "inv(M) M - I up to %.3g kappa_1(M) eps", worst);
    printf("# 200 operators: inv(M) M - I at most %.3f kappa_1(M) eps\n", worst);
    for (i = 0; i < 36; ++i) Ac[i] = 0.0; /* Ac = 0: the operator is 0 */
    lyap_operator(Ac, M);
    EXPECT(gj_inverse_ns(M, perm) == 1, "a singular operator was inverted");
}

static crane_hinf_tuning tun;
static const double p[4] = {1.0, 1.0, 0.5, 10.0};
static const double xd[6] = {0.5, 0.0, 1.0, 0.0, 0.0, 0.0};
static double uff[2];

static int plant_sample(double x[6], const double u[2])
{
    const double h = 0.001;
    double xn[6];
    const double *arg[4];
    double *res[1];
    int s;
    arg[1] = u;
    arg[2] = p;
    arg[3] = &h;
    res[0] = xn;
    for (s = 0; s < 10; ++s) {
        arg[0] = x;
        if (crane_rk4_step(arg, res, NULL, NULL, 0) != 0) return 1;
        memcpy(x, xn, sizeof xn);
    }
    return 0;
}

/* the loops' start: u_prev the holding input, P the cold start's at x (work w) */
static crane_status cold_start_at(const double *x, double *u_prev, double *P, crane_hinf_work *w)
{
    crane_hinf_info info;
    double A[36], B[12], K[12];
    crane_status st;
    memcpy(u_prev, uff, 2 * sizeof u_prev[0]);
    st = crane_hinf_linearize(x, u_prev, p, A, B);
    if (st == CRANE_OK) st = crane_hinf_cold_start(A, B, &tun, P, K, &info, w);
    return st;
}

/* one step from P_warm with a copy of w whose chain is broken: the plain start */
static crane_status plain_step(const double *x, const double *u_prev, const double *P_warm,
                               const crane_hinf_work *w, double *P, int *iterations)
{
    static crane_hinf_work c; /* 10 KB: not on the stack */
    crane_hinf_info info;
    double u[2], K[12];
    crane_status st;
    memcpy(&c, w, sizeof c);
    c.chain = 0.0;
    st = crane_hinf_step(x, u_prev, xd, uff, p, &tun, P_warm, u, K, P, &info, &c);
    *iterations = info.iterations;
    return st;
}

static void check_chain(void)
{
    static crane_hinf_work w, keep;
    crane_hinf_info info;
    double x[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0}, P[36], Pw[36], Pp[36], K[12];
    double u[2], u_prev[2], worst = 0.0;
    long it_chain = 0, it_plain = 0, used = 0, n = 0;
    int k, itp;
    crane_status st;

    st = cold_start_at(x, u_prev, P, &w);
    EXPECT(st == CRANE_OK, "cold start: %s", crane_status_name(st));
    for (k = 0; k < 1000 && st == CRANE_OK; ++k) {
        const int extrapolating = w.chain == CHAIN_TAG && w.extrapolate != 0;
        memcpy(Pw, P, sizeof Pw);
        if (k > 0) {
            EXPECT(plain_step(x, u_prev, Pw, &w, Pp, &itp) == CRANE_OK, "plain step %d", k);
        }
        st = crane_hinf_step(x, u_prev, xd, uff, p, &tun, Pw, u, K, P, &info, &w);
        EXPECT(st == CRANE_OK, "step %d: %s", k, crane_status_name(st));
        if (k > 0) {
            double d = rel_diff(P, Pp, 36);
            if (d > worst) worst = d;
            it_chain += info.iterations;
            it_plain += itp;
            used += extrapolating;
            ++n;
        }
        if (k == 600) memcpy(&keep, &w, sizeof keep);
        if (plant_sample(x, u)) break;
        memcpy(u_prev, u, sizeof u_prev);
        if (k == 600) { /* 3. a jump during steady tracking (checked right here) */
            double xj[6], Pj[36], Pjp[36], uj[2];
            int itj;
            memcpy(xj, x, sizeof xj);
            xj[0] += 0.3;
            xj[4] += 0.2;
            EXPECT(keep.extrapolate != 0, "no extrapolation at sample 600 (steady tracking)");
            EXPECT(plain_step(xj, u_prev, P, &w, Pjp, &itj) == CRANE_OK, "jump, plain start");
            memcpy(&keep, &w, sizeof keep);
            st = crane_hinf_step(xj, u_prev, xd, uff, p, &tun, P, uj, K, Pj, &info, &keep);
            EXPECT(st == CRANE_OK && rel_diff(Pj, Pjp, 36) <= 1e-9,
                   "jump: %s, P differs from the plain start's by %.3g", crane_status_name(st),
                   rel_diff(Pj, Pjp, 36));
            EXPECT(info.iterations > EXTRAP_MAX_ITER && keep.extrapolate == 0,
                   "after the jump (%d iterations) the next step extrapolates (rule %d)",
                   info.iterations, keep.extrapolate);
            st = CRANE_OK;
        }
    }
    EXPECT(worst <= 1e-10, "chained P differs from the plain start's by %.3g", worst);
    EXPECT(used * 2 > n, "the extrapolation was used on %ld of %ld steps", used, n);
    EXPECT(it_chain + n / 4 < it_plain, "iterations with the history %ld, plain %ld", it_chain,
           it_plain);
    printf("# s1 true state: extrapolated on %ld of %ld steps, iterations %.3f vs %.3f per "
           "step, max rel. difference of P %.2e\n", used, n, (double)it_chain / (double)n,
           (double)it_plain / (double)n, worst);
}

/* 4. + 5.: a chain in steady tracking, then corrupted state in the work struct */
static void check_corruption(void)
{
    static crane_hinf_work w, c;
    crane_hinf_info info;
    double x[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0}, P[36], K[12], u[2], u_prev[2];
    double Pref[36], Pc[36], Pfresh[36];
    int k, pattern, itp;
    crane_status st;

    st = cold_start_at(x, u_prev, P, &w);
    for (k = 0; k < 700 && st == CRANE_OK; ++k) {
        st = crane_hinf_step(x, u_prev, xd, uff, p, &tun, P, u, K, P, &info, &w);
        if (plant_sample(x, u)) break;
        memcpy(u_prev, u, sizeof u_prev);
    }
    EXPECT(st == CRANE_OK && w.chain == CHAIN_TAG && w.chain_len == 3 && w.extrapolate != 0,
           "set-up: %s, chain %d, rule %d", crane_status_name(st), w.chain_len, w.extrapolate);
    EXPECT(plain_step(x, u_prev, P, &w, Pref, &itp) == CRANE_OK, "plain reference");
    for (pattern = 0; pattern < 4; ++pattern) {
        static const char *names[] = {"garbage", "NaN", "+0.5 %", "-0.5 %"};
        int i;
        memcpy(&c, &w, sizeof c);
        for (i = 0; i < 36; ++i) {
            switch (pattern) {
            case 0: c.P_in[i] = 1e6 * uniform(); c.P_in2[i] = 1e6 * uniform(); break;
            case 1: c.P_in[i] = c.P_in2[i] = NAN; break;
            case 2: c.P_in[i] *= 1.005; c.P_in2[i] *= 1.005; break;
            default: c.P_in[i] *= 0.995; c.P_in2[i] *= 0.995; break;
            }
        }
        st = crane_hinf_step(x, u_prev, xd, uff, p, &tun, P, u, K, Pc, &info, &c);
        EXPECT(st == CRANE_OK && rel_diff(Pc, Pref, 36) <= 1e-9,
               "history '%s': %s, P differs by %.3g", names[pattern], crane_status_name(st),
               rel_diff(Pc, Pref, 36));
    }
    /* the tuning cache: a fresh struct's P is the reference (bit for bit: the same
     * start, and a corrupted cache is recomputed, not used) */
    for (pattern = 0; pattern < 4; ++pattern) {
        static const char *names[] = {"fresh", "key", "tag", "another tuning"};
        static crane_hinf_work f;
        crane_hinf_tuning tp = tun;
        if (pattern == 3) {
            tp.rho = 8.0;
            tp.L[1] = 0.3; /* L L' and rho both differ from the cached tuning's */
        }
        memset(&f, 0, sizeof f);
        memcpy(&c, &w, sizeof c);
        c.chain = 0.0; /* the same start as the fresh struct */
        memcpy(f.M, c.M, sizeof f.M); /* and the same chord operator */
        memcpy(f.piv, c.piv, sizeof f.piv);
        f.Z[0] = c.Z[0];
        f.chord_debt = c.chord_debt;
        st = crane_hinf_step(x, u_prev, xd, uff, p, &tp, P, u, K, Pfresh, &info, &f);
        EXPECT(st == CRANE_OK, "tuning cache '%s': the fresh struct's step: %s", names[pattern],
               crane_status_name(st));
        if (pattern == 1) c.tuning_key.rho = 3.0;
        if (pattern == 2) c.tuning_tag = 0.0;
        st = crane_hinf_step(x, u_prev, xd, uff, p, &tp, P, u, K, Pc, &info, &c);
        EXPECT(st == CRANE_OK && memcmp(Pc, Pfresh, sizeof Pc) == 0,
               "tuning cache '%s': %s, P differs from a fresh struct's by %.3g", names[pattern],
               crane_status_name(st), rel_diff(Pc, Pfresh, 36));
    }
    { /* a changed tuning is validated again: r = 0 through a struct that cached tun */
        crane_hinf_tuning bad = tun;
        bad.r = 0.0;
        memcpy(&c, &w, sizeof c);
        st = crane_hinf_step(x, u_prev, xd, uff, p, &bad, P, u, K, Pc, &info, &c);
        EXPECT(st == CRANE_BAD_INPUT, "r = 0 after a cached tuning: %s", crane_status_name(st));
    }
}

/* 1 if the step factored an operator: w->M changed (M holds the inverse) */
static int factored_in(const crane_hinf_work *before, const crane_hinf_work *after)
{
    return memcmp(before->M, after->M, NS * NS * sizeof after->M[0]) != 0;
}

/* 6. the debt of a stored operator */
static void check_debt(void)
{
    static crane_hinf_work w, c, prev;
    /* uniform noise of these amplitudes: 1 mm, 1 cm/s, 1 mm, 1 cm/s, 2 mrad, 0.02 rad/s */
    static const double noise[6] = {1e-3, 1e-2, 1e-3, 1e-2, 2e-3, 2e-2};
    static const char *names[] = {"NaN", "negative", "huge"};
    crane_hinf_info info;
    double x[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0}, xh[6], P[36], Pc[36], K[12];
    double u[2], uc[2], u_prev[2], worst = 0.0, worst_bad = 0.0;
    long fact = 0, fact_spent = 0, kept = 0, n = 0;
    int k, i, pattern;
    crane_status st;

    st = cold_start_at(x, u_prev, P, &w);
    EXPECT(st == CRANE_OK, "debt: cold start: %s", crane_status_name(st));
    for (k = 0; k < 1000 && st == CRANE_OK; ++k) {
        for (i = 0; i < 6; ++i) xh[i] = x[i] + noise[i] * 2.0 * uniform();
        memcpy(&c, &w, sizeof c);
        c.chord_debt = CHORD_DEBT_MAX; /* spent: refactor at the first slow step */
        st = crane_hinf_step(xh, u_prev, xd, uff, p, &tun, P, uc, K, Pc, &info, &c);
        EXPECT(st == CRANE_OK, "debt spent, step %d: %s", k, crane_status_name(st));
        if (k % 50 == 7) { /* a corrupted debt */
            for (pattern = 0; pattern < 3; ++pattern) {
                static crane_hinf_work b;
                double Pb[36], ub[2];
                memcpy(&b, &w, sizeof b);
                b.chord_debt = pattern == 0 ? NAN : (pattern == 1 ? -1.0 : 1e300);
                st = crane_hinf_step(xh, u_prev, xd, uff, p, &tun, P, ub, K, Pb, &info, &b);
                EXPECT(st == CRANE_OK, "debt '%s', step %d: %s", names[pattern], k,
                       crane_status_name(st));
                if (rel_diff(Pb, Pc, 36) > worst_bad) worst_bad = rel_diff(Pb, Pc, 36);
            }
        }
        memcpy(&prev, &w, sizeof prev);
        st = crane_hinf_step(xh, u_prev, xd, uff, p, &tun, P, u, K, P, &info, &w);
        EXPECT(st == CRANE_OK, "debt, step %d: %s", k, crane_status_name(st));
        if (k > 0) {
            const int f = factored_in(&prev, &w), fs = factored_in(&prev, &c);
            if (rel_diff(P, Pc, 36) > worst) worst = rel_diff(P, Pc, 36);
            fact += f;
            fact_spent += fs;
            kept += fs && !f;
            ++n;
        }
        if (plant_sample(x, u)) break;
        memcpy(u_prev, u, sizeof u_prev);
    }
    EXPECT(worst <= 1e-9, "with the debt P differs from the debt-spent step's by %.3g", worst);
    EXPECT(worst_bad <= 1e-9, "a corrupted debt: P differs by %.3g", worst_bad);
    EXPECT(kept > 0 && 4 * fact < 3 * fact_spent,
           "factorisations with the debt %ld, debt spent %ld (kept %ld)", fact, fact_spent, kept);
    printf("# s1, noisy state: factorisations %ld with the debt, %ld with it spent, of %ld "
           "steps; max rel. difference of P %.2e\n", fact, fact_spent, n, worst);
}

int main(void)
{
    default_tuning(&tun);
    uff[0] = 0.0;
    uff[1] = (p[0] + p[1]) * p[3];
    check_inverse();
    check_chain();
    check_corruption();
    check_debt();
    if (failures) {
        fprintf(stderr, "%d failure(s)\n", failures);
        return 1;
    }
    printf("internals ok\n");
    return 0;
}
