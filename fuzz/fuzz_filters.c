/*
 * fuzz_filters.c: libFuzzer harness over the filter steps of csrc/crane_hkf.c
 * (6 states: crane_hkf_update / _predict / _step / _expm) and csrc/crane_dhkf.c
 * (8 states: crane_dhkf_update / _predict / _expm). The input bytes give the
 * settings, the measurement, the input, the state, the covariance and the work
 * struct's content (fuzz_common.h); the contract of crane_hkf.h is checked:
 *   - the status is one of crane_hkf_status; *fallback is written (0 or 1);
 *   - CRANE_HKF_OK: x_hat, P (and x_post) finite, P exactly symmetric;
 *   - any other status: x_hat, P and x_post byte for byte untouched;
 *   - the same call twice with a differently filled work struct gives the same
 *     status and the same bytes (the work struct is pure scratch).
 */
#include <stddef.h>
#include <stdint.h>

#include "crane_dhkf.h"
#include "crane_hkf.h"
#include "fuzz_common.h"

static crane_hkf_work hkf_work;   /* static: a run starts from the previous run's scratch */
static crane_dhkf_work dhkf_work;

static void nominal_settings(crane_hkf_settings *s)
{
    const double Ts = 0.01, q = 1e-2;
    int i;
    memset(s, 0, sizeof *s);
    s->p[0] = 1.0; s->p[1] = 1.0; s->p[2] = 0.5; s->p[3] = 10.0;
    for (i = 0; i < 6; ++i) s->W[i + 6 * i] = 1.0;
    for (i = 0; i < 3; ++i) { /* white-acceleration model (hkf.FilterSettings) */
        int a = 2 * i, b = 2 * i + 1;
        s->Q[a + 6 * a] = q * Ts * Ts * Ts / 3.0;
        s->Q[a + 6 * b] = s->Q[b + 6 * a] = q * Ts * Ts / 2.0;
        s->Q[b + 6 * b] = q * Ts;
        s->R[i + 3 * i] = 1e-6;
    }
    s->theta_bar = 0.5;
    s->Ts = Ts;
    s->substeps = 4;
    s->hold = 0;
}

static void read_settings(fz_reader *r, crane_hkf_settings *s)
{
    crane_hkf_settings nom;
    nominal_settings(&nom);
    *s = nom;
    fz_doubles(r, s->p, nom.p, 4);
    fz_doubles(r, s->W, nom.W, 36);
    fz_doubles(r, s->Q, nom.Q, 36);
    fz_doubles(r, s->R, nom.R, 9);
    s->theta_bar = fz_double(r, nom.theta_bar);
    s->Ts = fz_double(r, nom.Ts);
    s->substeps = fz_int(r, nom.substeps);
    if (s->substeps > 64 && s->substeps <= CRANE_HKF_MAX_SUBSTEPS) s->substeps = 64; /* speed */
    s->hold = fz_int(r, nom.hold);
}

static int valid_status(crane_hkf_status st)
{
    return st == CRANE_HKF_OK || st == CRANE_HKF_FILTER_CONDITION || st == CRANE_HKF_NOT_PD ||
           st == CRANE_HKF_BAD_INPUT || st == CRANE_HKF_DIVERGED;
}

static int symmetric(const double *P, int n)
{
    int i, j;
    for (j = 0; j < n; ++j) {
        for (i = 0; i < j; ++i) {
            if (memcmp(&P[i + n * j], &P[j + n * i], sizeof(double)) != 0) return 0;
        }
    }
    return 1;
}

/* one 6-state call; op 0 update, 1 predict, 2 step */
static crane_hkf_status hkf_call(int op, const crane_hkf_settings *s, const double *y,
                                 const double *u, double *x, double *P, double *xp, int *fb)
{
    switch (op) {
    case 0: return crane_hkf_update(s, y, x, P, fb, &hkf_work);
    case 1: *fb = 0; return crane_hkf_predict(s, u, x, P, &hkf_work);
    default: return crane_hkf_step(s, y, u, x, P, xp, fb, &hkf_work);
    }
}

static void check_hkf(fz_reader *r, int op)
{
    static const double x_nom[6] = {0.1, 0.0, 1.0, 0.0, 0.05, 0.0};
    static const double y_nom[3] = {0.1, 1.0, 0.05};
    static const double u_nom[2] = {0.0, 20.0};
    double P_nom[36] = {0}, y[3], u[2], x[6], P[36], xp[6];
    double x0[6], P0[36], xp0[6], x1[6], P1[36], xp1[6];
    crane_hkf_settings s;
    crane_hkf_status st, st1;
    int i, fb, fb1, k, nsteps;
    uint8_t b = 0;
    for (i = 0; i < 6; ++i) P_nom[i + 6 * i] = (i % 2 == 0) ? 0.01 : 0.25;
    read_settings(r, &s);
    fz_doubles(r, y, y_nom, 3);
    fz_doubles(r, u, u_nom, 2);
    fz_doubles(r, x, x_nom, 6);
    fz_doubles(r, P, P_nom, 36);
    (void)fz_byte(r, &b);
    nsteps = 1 + b % 4;
    for (k = 0; k < nsteps; ++k) {
        memcpy(x0, x, sizeof x); memcpy(P0, P, sizeof P);
        for (i = 0; i < 6; ++i) xp[i] = -7.0;
        memcpy(xp0, xp, sizeof xp);
        memcpy(x1, x, sizeof x); memcpy(P1, P, sizeof P); memcpy(xp1, xp, sizeof xp);
        fz_fill(r, &hkf_work, sizeof hkf_work);
        fb = 7;
        st = hkf_call(op, &s, y, u, x, P, xp, &fb);
        if (getenv("FUZZ_TRACE")) fprintf(stderr, "hkf op %d step %d: status %d\n", op, k, st);
        FZ_REQUIRE(valid_status(st), "hkf status is a crane_hkf_status");
        FZ_REQUIRE(fb == 0 || fb == 1, "hkf *fallback written (0 or 1) on every return");
        if (st == CRANE_HKF_OK) {
            FZ_REQUIRE(fz_all_finite(x, 6) && fz_all_finite(P, 36), "hkf OK outputs finite");
            FZ_REQUIRE(symmetric(P, 6), "hkf OK P symmetric");
            if (op == 2) FZ_REQUIRE(fz_all_finite(xp, 6), "hkf OK x_post finite");
        } else {
            FZ_REQUIRE(memcmp(x, x0, sizeof x) == 0 && memcmp(P, P0, sizeof P) == 0 &&
                       memcmp(xp, xp0, sizeof xp) == 0, "hkf failure leaves outputs untouched");
        }
        /* the same call with the work struct refilled: same status, same bytes */
        memset(&hkf_work, 0xA5, sizeof hkf_work);
        fb1 = 7;
        st1 = hkf_call(op, &s, y, u, x1, P1, xp1, &fb1);
        FZ_REQUIRE(st1 == st && fb1 == fb && memcmp(x1, x, sizeof x) == 0 &&
                   memcmp(P1, P, sizeof P) == 0 && memcmp(xp1, xp, sizeof xp) == 0,
                   "hkf result independent of the work struct's content");
        if (st != CRANE_HKF_OK) break;
    }
}

static void check_expm(fz_reader *r, int n)
{
    double A[64] = {0}, A_nom[64] = {0}, Ad[64], Ad0[64], Ts;
    int i, sq = -1;
    crane_hkf_status st;
    for (i = 0; i < n; ++i) A_nom[i + n * ((i + 1) % n)] = 1.0;
    fz_doubles(r, A, A_nom, n * n);
    Ts = fz_double(r, 0.01);
    for (i = 0; i < 64; ++i) Ad[i] = -3.0;
    memcpy(Ad0, Ad, sizeof Ad);
    st = (n == 6) ? crane_hkf_expm(A, Ts, Ad, &sq) : crane_dhkf_expm(A, Ts, Ad, &sq);
    if (getenv("FUZZ_TRACE")) fprintf(stderr, "expm %d: status %d\n", n, st);
    FZ_REQUIRE(st == CRANE_HKF_OK || st == CRANE_HKF_BAD_INPUT, "expm status OK or BAD_INPUT");
    if (st == CRANE_HKF_OK) {
        FZ_REQUIRE(fz_all_finite(Ad, n * n) && sq >= CRANE_HKF_EXPM_SQUARINGS, "expm OK output");
    } else {
        FZ_REQUIRE(memcmp(Ad, Ad0, sizeof Ad) == 0, "expm failure leaves Ad untouched");
    }
}

static void check_dhkf(fz_reader *r, int op)
{
    static const double z_nom[8] = {0.1, 0.0, 1.0, 0.0, 0.05, 0.0, 0.0, 0.0};
    static const double y_nom[3] = {0.1, 1.0, 0.05};
    static const double u_nom[2] = {0.0, 20.0};
    double P_nom[64] = {0}, y[3], u[2], z[8], P[64], z0[8], P0[64], z1[8], P1[64];
    crane_dhkf_settings ds;
    crane_hkf_status st, st1;
    int i, fb = 7, fb1 = 7;
    for (i = 0; i < 6; ++i) P_nom[i + 8 * i] = (i % 2 == 0) ? 0.01 : 0.25;
    P_nom[6 + 8 * 6] = 0.01;
    P_nom[7 + 8 * 7] = 25.0;
    read_settings(r, &ds.base);
    ds.q[0] = fz_double(r, 2.0);
    ds.q[1] = fz_double(r, 2.0);
    ds.q_x_rest = fz_double(r, 0.02);
    ds.motion_speed = fz_double(r, 0.1);
    ds.motion_rate = fz_double(r, 0.5);
    fz_doubles(r, y, y_nom, 3);
    fz_doubles(r, u, u_nom, 2);
    fz_doubles(r, z, z_nom, 8);
    fz_doubles(r, P, P_nom, 64);
    memcpy(z0, z, sizeof z); memcpy(P0, P, sizeof P);
    memcpy(z1, z, sizeof z); memcpy(P1, P, sizeof P);
    fz_fill(r, &dhkf_work, sizeof dhkf_work);
    if (op == 0) {
        st = crane_dhkf_update(&ds, y, z, P, &fb, &dhkf_work);
    } else {
        fb = 0;
        st = crane_dhkf_predict(&ds, u, z, P, &dhkf_work);
    }
    if (getenv("FUZZ_TRACE")) fprintf(stderr, "dhkf op %d: status %d\n", op, st);
    FZ_REQUIRE(valid_status(st), "dhkf status is a crane_hkf_status");
    FZ_REQUIRE(fb == 0 || fb == 1, "dhkf *fallback written (0 or 1) on every return");
    if (st == CRANE_HKF_OK) {
        FZ_REQUIRE(fz_all_finite(z, 8) && fz_all_finite(P, 64), "dhkf OK outputs finite");
        FZ_REQUIRE(symmetric(P, 8), "dhkf OK P symmetric");
    } else {
        FZ_REQUIRE(memcmp(z, z0, sizeof z) == 0 && memcmp(P, P0, sizeof P) == 0,
                   "dhkf failure leaves outputs untouched");
    }
    memset(&dhkf_work, 0x5A, sizeof dhkf_work);
    if (op == 0) {
        st1 = crane_dhkf_update(&ds, y, z1, P1, &fb1, &dhkf_work);
    } else {
        fb1 = 0;
        st1 = crane_dhkf_predict(&ds, u, z1, P1, &dhkf_work);
    }
    FZ_REQUIRE(st1 == st && fb1 == fb && memcmp(z1, z, sizeof z) == 0 &&
               memcmp(P1, P, sizeof P) == 0, "dhkf result independent of the work struct");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_reader r = {data, size, 0};
    uint8_t op = 0;
    (void)fz_byte(&r, &op);
    switch (op % 7) {
    case 0: case 1: case 2: check_hkf(&r, op % 7); break;
    case 3: check_expm(&r, 6); break;
    case 4: check_dhkf(&r, 0); break;
    case 5: check_dhkf(&r, 1); break;
    default: check_expm(&r, 8); break;
    }
    return 0;
}
