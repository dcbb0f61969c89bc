/*
 * step_timing.c: the time distribution of crane_hinf_step along recorded
 * closed loops (the percentile run of `make bench`, crane_ctrl/bench.py
 * pure_c_percentiles).
 *
 *   step_timing TRACE [MIN_STEPS [MAX_ITER [DUMP|- [REPEATS]]]]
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
 * With REPEATS = K > 1 every input is stepped K times, P and the work struct
 * (which carries the last factored Newton operator) restored to their
 * pre-step contents before each repeat, so all K calls do the same work
 * (checked: their u and P must be bitwise equal). Reported apart: the first
 * call's time (the loop's view, "raw"; keys p50 ...), the minimum over the K
 * back-to-back calls of one pass (keys rep_p50 ...), and the step's own time
 * on that input (keys own_p50 ...): the minimum over every call made with it,
 * the K repeats of each of the passes over the trace (13 passes at the default
 * 100000 steps). Interference (the other CPU's load, host interrupts) lasts
 * longer than K back-to-back calls but is rarely there for the same input in
 * every pass, so the minimum over passes filters it where the back-to-back
 * minimum cannot; it is a slight underestimate of the loop's cost, since the
 * repeats find the caches and the branch predictor trained on that input.
 *
 * Between scenarios the program sleeps (untimed) for a fifth of the last
 * scenario's time, so that a run under `chrt -f` stays below the kernel's
 * real-time throttling limit (95 % of each second).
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
#include "step_trace.h"

int main(int argc, char **argv)
{
    step_trace tr;
    int nscen, s, i;
    int *len;
    double **data;
    long min_steps = argc > 2 ? atol(argv[2]) : 100000L;
    crane_hinf_tuning tun;
    crane_hinf_work work;
    crane_hinf_info info;
    crane_real p[4], P[36], K[12], u[2], A[36], B[12], in[NIN];
    double *t_step, *t_cold, sec;
    FILE *dump = NULL;
    long n_steps = 0, cap_steps, n_cold = 0, cap_cold, counts[8] = {0, 0, 0, 0, 0, 0, 0, 0}, above10 = 0;
    long iters_hist[64], fails = 0, iters_sum = 0, mismatch = 0;
    int max_iters = 0, repeats = argc > 5 ? atoi(argv[5]) : 1;
    double *t_own, *t_rep, *best;
    long *input_of, n_inputs = 0, *first_input;
    crane_hinf_work work0;
    crane_real P0[36], u1[2], P1[36];
    double s_start = 0.0;

    if (argc < 2) {
        fprintf(stderr, "usage: step_timing TRACE [MIN_STEPS [MAX_ITER [DUMP|- [REPEATS]]]]\n");
        return 1;
    }
    if (read_trace(argv[1], &tr)) return 1;
    tun = tr.tun;
    for (i = 0; i < 4; ++i) p[i] = tr.p[i];
    nscen = tr.nscen;
    len = tr.len;
    data = tr.data;
    if (argc > 3) tun.max_iter = atoi(argv[3]);
    if (repeats < 1 || repeats > 100) {
        fprintf(stderr, "REPEATS must be 1..100, got %s\n", argv[5]);
        return 1;
    }
    if (argc > 4 && strcmp(argv[4], "-") != 0 && (dump = fopen(argv[4], "wb")) == NULL) {
        fprintf(stderr, "cannot write %s\n", argv[4]);
        return 1;
    }
    cap_steps = min_steps + 100000L;
    cap_cold = cap_steps / 10 + nscen;
    t_step = malloc(sizeof(double) * (size_t)cap_steps);
    t_own = malloc(sizeof(double) * (size_t)cap_steps);
    t_rep = malloc(sizeof(double) * (size_t)cap_steps);
    input_of = malloc(sizeof(long) * (size_t)cap_steps);
    first_input = malloc(sizeof(long) * (size_t)nscen);
    if (first_input == NULL) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }
    for (s = 0; s < nscen; ++s) {
        first_input[s] = n_inputs;
        n_inputs += len[s];
    }
    best = malloc(sizeof(double) * (size_t)n_inputs);
    t_cold = malloc(sizeof(double) * (size_t)cap_cold);
    if (t_step == NULL || t_own == NULL || t_rep == NULL || input_of == NULL || best == NULL ||
        t_cold == NULL) {
        fprintf(stderr, "out of memory\n");
        return 1;
    }
    for (i = 0; i < n_inputs; ++i) best[i] = INFINITY;
    memset(iters_hist, 0, sizeof iters_hist);
    sec = tick_seconds();
    while (n_steps < min_steps || (dump != NULL && n_steps == 0)) {
        for (s = 0; s < nscen && n_steps < cap_steps - len[s]; ++s) {
            const double *d = data[s];
            unsigned long long c0;
            crane_status st;
            /* off the CPU between scenarios (untimed) for a fifth of the last
             * scenario's time: under a real-time priority (chrt -f) the kernel's
             * RT throttling would otherwise stop the program for 50 ms of every
             * second (sched_rt_runtime_us = 95 %) */
            if (s_start != 0.0) {
                const double idle = 0.2 * (mono_s() - s_start) + 1e-3;
                struct timespec pause;
                pause.tv_sec = (time_t)idle;
                pause.tv_nsec = (long)(1e9 * (idle - (double)pause.tv_sec));
                nanosleep(&pause, NULL);
            }
            s_start = mono_s();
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
                int m, rep;
                double own = INFINITY;
                for (m = 0; m < NIN; ++m) in[m] = (crane_real)r[m];
                if (repeats > 1) {
                    memcpy(&work0, &work, sizeof work);
                    memcpy(P0, P, sizeof P);
                }
                st = CRANE_OK;
                for (rep = 0; rep < repeats; ++rep) {
                    double dt;
                    crane_status st_rep;
                    if (rep > 0) { /* the same call again: the pre-step P and work */
                        memcpy(u1, u, sizeof u);
                        memcpy(P1, P, sizeof P);
                        memcpy(&work, &work0, sizeof work);
                        memcpy(P, P0, sizeof P);
                    }
                    c0 = ticks();
                    st_rep = crane_hinf_step(in, in + 6, in + 8, in + 14, p, &tun, P, u, K, P,
                                             &info, &work);
                    dt = (double)(ticks() - c0) * sec;
                    if (rep == 0) {
                        st = st_rep;
                        t_step[n_steps] = dt;
                    } else if (st_rep != st || memcmp(u1, u, sizeof u) != 0 ||
                               memcmp(P1, P, sizeof P) != 0) {
                        ++mismatch;
                    }
                    if (dt < own) own = dt;
                }
                t_rep[n_steps] = own;
                input_of[n_steps++] = first_input[s] + i;
                if (own < best[first_input[s] + i]) best[first_input[s] + i] = own;
                if (dump != NULL) {
                    double row[39];
                    row[0] = (double)st;
                    for (m = 0; m < 2; ++m) row[1 + m] = st == CRANE_OK ? (double)u[m] : NAN;
                    for (m = 0; m < 36; ++m) row[3 + m] = (double)P[m];
                    fwrite(row, sizeof row, 1, dump);
                }
                if ((unsigned)st < 8u) counts[st]++; /* st may be a 1-byte enum (ARM EABI) */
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
        long k; /* every timed step at its input's own time (the minimum over all its calls) */
        for (k = 0; k < n_steps; ++k) t_own[k] = best[input_of[k]];
    }
    qsort(t_own, (size_t)n_steps, sizeof(double), cmp_double);
    qsort(t_rep, (size_t)n_steps, sizeof(double), cmp_double);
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
               "cold_n=%ld cold_p50=%.4f cold_max=%.4f "
               "repeats=%d rep_p50=%.4f rep_p99=%.4f rep_p999=%.4f rep_max=%.4f "
               "inputs=%ld own_p50=%.4f own_p99=%.4f own_p999=%.4f own_max=%.4f mismatch=%ld\n",
               n_steps, 1e6 * med, 1e6 * quantile(t_step, (size_t)n_steps, 0.99),
               1e6 * quantile(t_step, (size_t)n_steps, 0.999), 1e6 * t_step[n_steps - 1],
               (double)iters_sum / (double)n_steps, above10, counts[0], counts[1], counts[2], counts[3], fails, n_cold,
               1e6 * quantile(t_cold, (size_t)n_cold, 0.5), 1e6 * t_cold[n_cold - 1], repeats,
               1e6 * quantile(t_rep, (size_t)n_steps, 0.5), 1e6 * quantile(t_rep, (size_t)n_steps, 0.99),
               1e6 * quantile(t_rep, (size_t)n_steps, 0.999), 1e6 * t_rep[n_steps - 1], n_inputs,
               1e6 * quantile(t_own, (size_t)n_steps, 0.5), 1e6 * quantile(t_own, (size_t)n_steps, 0.99),
               1e6 * quantile(t_own, (size_t)n_steps, 0.999), 1e6 * t_own[n_steps - 1], mismatch);
    }
    return 0;
}
