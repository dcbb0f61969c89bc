/*
 * filter_timing.c: the offset-free filter (crane_dhkf_update + crane_dhkf_predict)
 * along recorded measurements and inputs, timed per sample; built in double or with
 * -DCRANE_FLOAT32 in float (benchmarks/float32.py filter_trace_replay; on the emulated
 * Cortex-M4, tests/firmware.py).
 *
 *   filter_timing TRACE DUMP
 *
 * TRACE (written by benchmarks/float32.py write_filter_trace), all doubles but the
 * counts: the filter settings as crane_dhkf_settings lists them (p 4, W 36, Q 36,
 * R 9, theta_bar, Ts, substeps, hold, q 2, q_x_rest, motion_speed, motion_rate:
 * 94), P^-(0) (64), the int32 number of scenarios, then per scenario its int32
 * length n, z^-(0) (8) and n rows of y (3), u (2). Each scenario starts from
 * z^-(0) and P^-(0).
 *
 * DUMP: per sample the status, the fallback flag, the corrected z (8) and the
 * posterior P (64), as doubles. A failed sample ends its scenario (counted).
 * Output: one line of key=value pairs: samples, failed, fallback, and the time of
 * update + predict per sample (p50, p99, max, mean) in microseconds; on the
 * emulated boards these are thousands of instructions (tests/firmware.py).
 */
#include "step_trace.h"

#include "crane_dhkf.h"

#define NSET 94

static int read_doubles(FILE *f, double *v, size_t n)
{
    return fread(v, sizeof(double), n, f) == n;
}

int main(int argc, char **argv)
{
    FILE *f, *dump;
    double set[NSET], P0[64], z0[8], row[5], *t_sample;
    crane_dhkf_settings s;
    crane_dhkf_work work;
    crane_real z[8], P[64], y[3], u[2];
    int nscen, sc, i, n, k, fb;
    long samples = 0, failed = 0, fallback = 0, cap = 0;
    double sec, mean = 0.0;
    if (argc != 3) {
        fprintf(stderr, "usage: filter_timing TRACE DUMP\n");
        return 2;
    }
    f = fopen(argv[1], "rb");
    if (f == NULL || !read_doubles(f, set, NSET) || !read_doubles(f, P0, 64) ||
        fread(&nscen, sizeof nscen, 1, f) != 1 || nscen < 1 || nscen > 1000) {
        fprintf(stderr, "%s: not a filter trace\n", argv[1]);
        return 1;
    }
    dump = fopen(argv[2], "wb");
    if (dump == NULL) {
        fprintf(stderr, "%s: cannot write\n", argv[2]);
        return 1;
    }
    for (i = 0; i < 4; ++i) s.base.p[i] = (crane_real)set[i];
    for (i = 0; i < 36; ++i) {
        s.base.W[i] = (crane_real)set[4 + i];
        s.base.Q[i] = (crane_real)set[40 + i];
    }
    for (i = 0; i < 9; ++i) s.base.R[i] = (crane_real)set[76 + i];
    s.base.theta_bar = (crane_real)set[85];
    s.base.Ts = (crane_real)set[86];
    s.base.substeps = (int)set[87];
    s.base.hold = (int)set[88];
    s.q[0] = (crane_real)set[89];
    s.q[1] = (crane_real)set[90];
    s.q_x_rest = (crane_real)set[91];
    s.motion_speed = (crane_real)set[92];
    s.motion_rate = (crane_real)set[93];
    sec = tick_seconds();
    t_sample = NULL;
    for (sc = 0; sc < nscen; ++sc) {
        if (fread(&n, sizeof n, 1, f) != 1 || n < 1 || !read_doubles(f, z0, 8)) {
            fprintf(stderr, "%s: truncated\n", argv[1]);
            return 1;
        }
        if (samples + n > cap) {
            cap = samples + n;
            t_sample = realloc(t_sample, sizeof(double) * (size_t)cap);
            if (t_sample == NULL) {
                fprintf(stderr, "out of memory\n");
                return 1;
            }
        }
        for (i = 0; i < 8; ++i) z[i] = (crane_real)z0[i];
        for (i = 0; i < 64; ++i) P[i] = (crane_real)P0[i];
        for (k = 0; k < n; ++k) {
            double out[2 + 8 + 64];
            unsigned long long t0;
            crane_hkf_status st;
            if (!read_doubles(f, row, 5)) {
                fprintf(stderr, "%s: truncated\n", argv[1]);
                return 1;
            }
            for (i = 0; i < 3; ++i) y[i] = (crane_real)row[i];
            u[0] = (crane_real)row[3];
            u[1] = (crane_real)row[4];
            t0 = ticks();
            st = crane_dhkf_update(&s, y, z, P, &fb, &work);
            /* z and P of the update: what the controller uses */
            for (i = 0; i < 8; ++i) out[2 + i] = (double)z[i];
            for (i = 0; i < 64; ++i) out[10 + i] = (double)P[i];
            if (st == CRANE_HKF_OK) st = crane_dhkf_predict(&s, u, z, P, &work);
            t_sample[samples++] = (double)(ticks() - t0) * sec * 1e6;
            out[0] = (double)st;
            out[1] = (double)fb;
            fallback += fb;
            fwrite(out, sizeof(double), 2 + 8 + 64, dump);
            if (st != CRANE_HKF_OK) {
                ++failed;
                break;
            }
        }
        for (++k; k < n; ++k) { /* past the samples a failure left unread */
            if (!read_doubles(f, row, 5)) {
                fprintf(stderr, "%s: truncated\n", argv[1]);
                return 1;
            }
        }
    }
    fclose(f);
    fclose(dump);
    for (k = 0; k < samples; ++k) mean += t_sample[k] / (double)samples;
    qsort(t_sample, (size_t)samples, sizeof(double), cmp_double);
    printf("samples=%ld failed=%ld fallback=%ld p50=%.3f p99=%.3f max=%.3f mean=%.3f\n",
           samples, failed, fallback, quantile(t_sample, (size_t)samples, 0.5),
           quantile(t_sample, (size_t)samples, 0.99), t_sample[samples - 1], mean);
    free(t_sample);
    return 0;
}
