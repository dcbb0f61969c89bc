/*
 * step_cap.c: the documented time cap of one warm crane_hinf_step call and
 * the work the calls along the recorded closed loops really did (the
 * percentile run of `make bench`, crane_ctrl/bench.py pure_c_cap).
 *
 *   step_cap TRACE [MAX_ITER]
 *
 * Built as one translation unit with the library's step (it includes
 * csrc/crane_hinf.c, with -DCRANE_OP_COUNTS: the library counts its 21x21
 * factorisations, 21x21 solves and residual evaluations), so that it can
 * time the step's own building blocks.
 *
 * 1. One pass over the trace (benchmarks/step_trace.h), P chained as in the
 *    loop: per warm step the iterations, factorisations, solves and residuals
 *    (histograms, the joint iterations x factorisations table, the heaviest
 *    steps).
 * 2. The worst-case work of one warm call at MAX_ITER = m iterations, counted
 *    from riccati_core's code paths (every iteration on its most expensive
 *    path, a loose but safe upper bound):
 *      entry (checks, linearisation, S)
 *      + (m + 1) x (2 residuals + bookkeeping)   [an undone chord step costs a
 *                                                 second residual]
 *      + m x (1 factorisation + 2 solves)        [a rejected chord step is
 *                                                 followed by a Newton step;
 *                                                 the operator's inverse]
 *      + acceptance (3 Cholesky tests, the 21x21 Lyapunov test: 1 LU
 *        factorisation + 1 LU solve, bookkeeping, K, u)
 *    where "bookkeeping" is the norms, maxima and elementwise passes over the
 *    36 entries one pass of the loop makes (4 Frobenius norms, 3 maxima, 3
 *    elementwise passes, 1 finiteness test).
 * 3. Each block's own time: the minimum over repeated calls on the operands of
 *    sampled steps of the trace, the largest such minimum over the samples.
 *    cap = the sum of 2. with these times: a bound on the step's own time
 *    (warm caches, no preemption), not on the wall clock of a shared machine.
 * 4. A work model: each step's counted operations at the blocks' own times
 *    (model_p50 ... model_max), a deterministic view of the distribution for
 *    comparing variants on a shared machine (not printed by the benchmark).
 * Output: human-readable lines, then one key=value line for the benchmark.
 */
#include "step_trace.h"

#ifndef CRANE_OP_COUNTS
#error "build step_cap.c with -DCRANE_OP_COUNTS"
#endif
#include "../csrc/crane_hinf.c"

#define MAXC 16
#define SAMPLES 16 /* sampled steps for the block timings */
#define REPS 300   /* timed calls per block and sample (minimum taken) */
#define TOPN 8

static volatile double sink;

/* one loop pass's bookkeeping besides residual/factor/solve (see the header) */
static void bookkeeping(crane_hinf_work *w, const crane_real *R)
{
    crane_real acc = 0.0;
    int i;
    acc += frob(R, 36) + frob(w->P, 36) + frob(R, 36) + frob(w->P, 36);
    acc += max_abs(w->P, 36) + max_abs(w->P, 36);
    acc += (crane_real)chord_step_sane(w->Pn, w->P);
    for (i = 0; i < 36; ++i) {
        w->Ac[i] = w->A[i] - w->T1[i];
        w->T2[i] = -R[i];
    }
    for (i = 0; i < 36; ++i) {
        crane_real d = R_FABS(w->Pn[i]);
        if (d > acc || isnan(d)) acc = d;
        w->T1[i] = w->P[i] + w->Pn[i];
    }
    acc += (crane_real)all_finite(w->T1, 36);
    sink = (double)acc;
}

/* the acceptance after the loop, without its 21x21 test (timed as factor + solve) */
static void acceptance_small(crane_hinf_work *w, const crane_hinf_tuning *t, const crane_real *R)
{
    crane_real Kl[12], acc = 0.0;
    int i, j, k;
    acc += (crane_real)is_pd(w->P) + (crane_real)is_pd(w->P) + (crane_real)is_pd(w->P);
    acc += frob(w->A, 36) + frob(t->Q, 36) + frob(w->S, 36) + frob(w->P, 36) + frob(R, 36);
    for (i = 0; i < 36; ++i) w->Pn[i] = t->Q[i] + w->T2[i] - R[i] - 2.0 * acc * w->P[i];
    mul66(w->S, w->P, w->T1, 0);
    for (j = 0; j < N; ++j) {
        for (i = 0; i < CRANE_NU; ++i) {
            crane_real s = 0.0;
            for (k = 0; k < N; ++k) s += w->B[k + N * i] * w->P[k + N * j];
            Kl[i + CRANE_NU * j] = s / t->r;
        }
    }
    acc += (crane_real)all_finite(Kl, 12) + Kl[0];
    sink = (double)acc;
}

/* B_FAC / B_SOLVE: the warm iterations' operator (the explicit inverse);
 * B_FAC_LU / B_SOLVE_LU: the LU of the acceptance's 21x21 Lyapunov test */
enum { B_ENTRY, B_RES, B_BOOK, B_FAC, B_SOLVE, B_ACCEPT, B_FAC_LU, B_SOLVE_LU, NB };
static const char *BNAME[NB] = {"entry", "residual", "bookkeeping", "factorisation", "solve",
                                "acceptance", "lu_factorisation", "lu_solve"};

/* own time (s) of each block on the operands in w (a copy is used) */
static void time_blocks(const crane_hinf_work *w0, const crane_hinf_tuning *t, const double *row,
                        const crane_real *p, double sec, double *best)
{
    crane_hinf_work w;
    crane_real R[36], in[NIN], nR;
    int b, rep, i;
    for (i = 0; i < NIN; ++i) in[i] = (crane_real)row[i];
    for (b = 0; b < NB; ++b) {
        double tmin = INFINITY;
        for (rep = 0; rep < REPS; ++rep) {
            unsigned long long c0;
            double dt;
            memcpy(&w, w0, sizeof w);
            residual_terms(w.A, t->Q, frob(t->Q, 36), w.S, w.P, R, &w, NULL, &nR);
            for (i = 0; i < 36; ++i) w.Ac[i] = w.A[i] - w.T1[i];
            if (b == B_SOLVE) lyap_factor(w.Ac, &w, LYAP_INVERSE);
            if (b == B_SOLVE_LU) lyap_factor(w.Ac, &w, LYAP_LU);
            c0 = ticks();
            switch (b) {
            case B_ENTRY: /* crane_hinf_step before riccati_core */
                sink = (double)tuning_ok(t) + (double)in_range(in + 8, N) +
                       (double)in_range(in + 14, CRANE_NU) + (double)all_finite(w.P, 36);
                sink = (double)linearize_into(in, in + 6, p, w.A, w.B);
                riccati_S(t, &w);
                break;
            case B_RES: sink = (double)residual_terms(w.A, t->Q, frob(t->Q, 36), w.S, w.P, R, &w, NULL, &nR); break;
            case B_BOOK: bookkeeping(&w, R); break;
            case B_FAC: sink = (double)lyap_factor(w.Ac, &w, LYAP_INVERSE); break;
            case B_SOLVE: lyap_solve(R, w.Pn, &w, LYAP_INVERSE); break;
            case B_FAC_LU: sink = (double)lyap_factor(w.Ac, &w, LYAP_LU); break;
            case B_SOLVE_LU: lyap_solve(R, w.Pn, &w, LYAP_LU); break;
            default: acceptance_small(&w, t, R); break;
            }
            dt = (double)(ticks() - c0) * sec;
            if (dt < tmin) tmin = dt;
        }
        if (tmin > best[b]) best[b] = tmin;
    }
}


typedef struct {
    int scen, k, it;
    long fac, sol, res;
} heavy;

int main(int argc, char **argv)
{
    step_trace tr;
    crane_hinf_tuning tun;
    crane_hinf_work work;
    crane_hinf_info info;
    crane_real P[36], K[12], u[2], A[36], B[12], in[NIN];
    long fac_hist[MAXC], joint[9][MAXC], n = 0, sum[3] = {0, 0, 0}, maxc[3] = {0, 0, 0};
    double best[NB], sec, cap, per_iter;
    heavy top[TOPN];
    int s, i, m, total = 0, every, taken = 0, ntop = 0;
    long (*ops)[4];
    double *model;

    if (argc < 2) {
        fprintf(stderr, "usage: step_cap TRACE [MAX_ITER]\n");
        return 1;
    }
    if (read_trace(argv[1], &tr)) return 1;
    tun = tr.tun;
    if (argc > 2) tun.max_iter = atoi(argv[2]);
    m = tun.max_iter > 0 ? tun.max_iter : CRANE_NEWTON_MAX_ITER;
    memset(&work, 0, sizeof work);
    memset(fac_hist, 0, sizeof fac_hist);
    memset(joint, 0, sizeof joint);
    for (i = 0; i < NB; ++i) best[i] = 0.0;
    for (s = 0; s < tr.nscen; ++s) total += tr.len[s];
    every = total / SAMPLES > 0 ? total / SAMPLES : 1;
    ops = malloc(sizeof *ops * (size_t)total);
    model = malloc(sizeof(double) * (size_t)total);
    sec = tick_seconds();
    for (s = 0; s < tr.nscen; ++s) {
        const double *d = tr.data[s];
        int k;
        for (i = 0; i < NIN; ++i) in[i] = (crane_real)d[i];
        if (crane_hinf_linearize(in, in + 6, tr.p, A, B) != CRANE_OK ||
            crane_hinf_cold_start(A, B, &tun, P, K, &info, &work) != CRANE_OK) {
            fprintf(stderr, "scenario %d: cold start failed\n", s);
            return 1;
        }
        for (k = 0; k < tr.len[s]; ++k) {
            const double *r = d + NIN * k;
            long c0[3], c[3];
            crane_status st;
            for (i = 0; i < NIN; ++i) in[i] = (crane_real)r[i];
            memcpy(c0, crane_op_counts, sizeof c0);
            st = crane_hinf_step(in, in + 6, in + 8, in + 14, tr.p, &tun, P, u, K, P, &info, &work);
            for (i = 0; i < 3; ++i) {
                c[i] = crane_op_counts[i] - c0[i];
                sum[i] += c[i];
                if (c[i] > maxc[i]) maxc[i] = c[i];
            }
            ops[n][0] = c[0];
            ops[n][1] = c[1];
            ops[n][2] = c[2];
            ops[n][3] = info.iterations;
            ++n;
            fac_hist[c[0] < MAXC ? c[0] : MAXC - 1]++;
            joint[info.iterations < 9 ? info.iterations : 8][c[0] < MAXC ? c[0] : MAXC - 1]++;
            { /* keep the TOPN heaviest by factorisations, then solves */
                heavy h = {s, k, info.iterations, c[0], c[1], c[2]};
                int j = ntop < TOPN ? ntop++ : TOPN - 1;
                if (j == TOPN - 1 && ntop == TOPN &&
                    (top[j].fac > h.fac || (top[j].fac == h.fac && top[j].sol >= h.sol)))
                    j = -1;
                if (j >= 0) {
                    top[j] = h;
                    while (j > 0 && (top[j - 1].fac < top[j].fac ||
                                     (top[j - 1].fac == top[j].fac && top[j - 1].sol < top[j].sol))) {
                        heavy t = top[j - 1];
                        top[j - 1] = top[j];
                        top[j] = t;
                        --j;
                    }
                }
            }
            if (st == CRANE_OK && (k + 1) % every == 0 && taken < SAMPLES) {
                time_blocks(&work, &tun, r, tr.p, sec, best);
                ++taken;
            }
        }
    }
    per_iter = 2.0 * best[B_RES] + best[B_BOOK] + best[B_FAC] + 2.0 * best[B_SOLVE];
    cap = best[B_ENTRY] + (double)(m + 1) * (2.0 * best[B_RES] + best[B_BOOK]) +
          (double)m * (best[B_FAC] + 2.0 * best[B_SOLVE]) +
          best[B_ACCEPT] + best[B_FAC_LU] + best[B_SOLVE_LU] + best[B_BOOK];
    /* the work model: each step's counted operations at the blocks' own times */
    for (i = 0; i < n; ++i)
        model[i] = best[B_ENTRY] + (double)ops[i][0] * best[B_FAC] + (double)ops[i][1] * best[B_SOLVE] +
                   (double)ops[i][2] * best[B_RES] + (double)(ops[i][3] + 1) * best[B_BOOK] +
                   best[B_ACCEPT];
    qsort(model, (size_t)n, sizeof(double), cmp_double);
    printf("# %ld warm steps, one pass; per step: factorisations %.3f, solves %.3f, residuals %.3f\n",
           n, (double)sum[0] / (double)n, (double)sum[1] / (double)n, (double)sum[2] / (double)n);
    printf("# factorisations per step:");
    for (i = 0; i < MAXC; ++i) if (fac_hist[i]) printf(" %d:%ld", i, fac_hist[i]);
    printf("\n# iterations x factorisations (it: f=count ...):\n");
    for (s = 0; s < 9; ++s) {
        long row = 0;
        for (i = 0; i < MAXC; ++i) row += joint[s][i];
        if (!row) continue;
        printf("#   %d:", s);
        for (i = 0; i < MAXC; ++i) if (joint[s][i]) printf(" f%d=%ld", i, joint[s][i]);
        printf("\n");
    }
    printf("# heaviest steps (scenario, sample, iterations, factorisations, solves, residuals):\n");
    for (i = 0; i < ntop; ++i)
        printf("#   %d %d %d %ld %ld %ld\n", top[i].scen, top[i].k, top[i].it, top[i].fac, top[i].sol,
               top[i].res);
    printf("# block own times (us, max over %d sampled steps of the minimum of %d calls):", taken,
           REPS);
    for (i = 0; i < NB; ++i) printf(" %s %.3f", BNAME[i], 1e6 * best[i]);
    printf("\n# cap at max_iter %d: entry + %d x (2 residuals + bookkeeping) + %d x (factorisation"
           " + 2 solves) + acceptance + LU factorisation + LU solve + bookkeeping = %.2f us\n",
           m, m + 1, m, 1e6 * cap);
    printf("pass_steps=%ld cap_max_iter=%d cap_us=%.4f per_iter_us=%.4f entry_us=%.4f residual_us=%.4f "
           "bookkeeping_us=%.4f factor_us=%.4f solve_us=%.4f acceptance_us=%.4f "
           "lu_factor_us=%.4f lu_solve_us=%.4f "
           "fac_per_step=%.4f solves_per_step=%.4f res_per_step=%.4f max_fac=%ld max_solves=%ld "
           "max_res=%ld model_p50=%.4f model_p99=%.4f model_p999=%.4f model_max=%.4f\n",
           n, m, 1e6 * cap, 1e6 * per_iter, 1e6 * best[B_ENTRY], 1e6 * best[B_RES], 1e6 * best[B_BOOK],
           1e6 * best[B_FAC], 1e6 * best[B_SOLVE], 1e6 * best[B_ACCEPT], 1e6 * best[B_FAC_LU],
           1e6 * best[B_SOLVE_LU], (double)sum[0] / (double)n,
           (double)sum[1] / (double)n, (double)sum[2] / (double)n, maxc[0], maxc[1], maxc[2],
           1e6 * model[(n - 1) / 2], 1e6 * model[(long)ceil(0.99 * (double)n) - 1],
           1e6 * model[(long)ceil(0.999 * (double)n) - 1], 1e6 * model[n - 1]);
    return 0;
}
