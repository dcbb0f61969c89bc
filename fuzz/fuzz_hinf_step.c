/*
 * fuzz_hinf_step.c: libFuzzer harness over crane_hinf_step (csrc/crane_hinf.c),
 * treated as a black box: the input bytes give xhat, u_prev, x_d, u_ff, p, the
 * tuning, P_warm and the work struct's content (fuzz_common.h; nominal values:
 * the crane at rest at (0, 1) m, the paper's tuning Q = diag(20, 1, 20, 1, 5, 0.5),
 * r = 0.05, rho = 10, L = I, and P_warm = the cold-start solution there). The
 * contract of crane_hinf.h is checked:
 *   - the status is one of crane_status;
 *   - info is written on every return (every field differs from a fill pattern);
 *   - CRANE_OK: u, K, P finite;
 *   - any other status: u, K and P byte for byte untouched.
 */
#include <stddef.h>
#include <stdint.h>

#include "crane_hinf.h"
#include "fuzz_common.h"

static crane_hinf_work work; /* static: a run starts from the previous run's scratch */
static double P_nominal[36];
static int have_nominal = 0;

static const double x_nom[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
static const double p_nom[4] = {1.0, 1.0, 0.5, 10.0};

static void nominal_tuning(crane_hinf_tuning *t)
{
    static const double q[6] = {20.0, 1.0, 20.0, 1.0, 5.0, 0.5};
    int i;
    memset(t, 0, sizeof *t);
    for (i = 0; i < 6; ++i) {
        t->Q[i + 6 * i] = q[i];
        t->L[i + 6 * i] = 1.0;
    }
    t->r = 0.05;
    t->rho = 10.0;
    t->tol = 0.0;
    t->nL = 6;
    t->max_iter = 0;
}

static void init_nominal(void)
{
    double A[36], B[12], K[12];
    const double u0[2] = {0.0, 20.0};
    crane_hinf_tuning t;
    crane_hinf_info info;
    nominal_tuning(&t);
    memset(P_nominal, 0, sizeof P_nominal);
    if (crane_hinf_linearize(x_nom, u0, p_nom, A, B) == CRANE_OK &&
        crane_hinf_cold_start(A, B, &t, P_nominal, K, &info, &work) == CRANE_OK)
        have_nominal = 1;
}

static int info_written(const crane_hinf_info *info, const crane_hinf_info *fill)
{
    /* each field compared with the fill pattern it held before the call */
    return memcmp(&info->residual, &fill->residual, sizeof info->residual) != 0 &&
           memcmp(&info->step, &fill->step, sizeof info->step) != 0 &&
           info->iterations != fill->iterations && info->failed_check != fill->failed_check &&
           memcmp(&info->backward_error, &fill->backward_error, sizeof(double)) != 0 &&
           memcmp(&info->margin, &fill->margin, sizeof(double)) != 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const double u_prev_nom[2] = {0.0, 20.0};
    static const double u_ff_nom[2] = {0.0, 20.0};
    fz_reader r = {data, size, 0};
    double xhat[6], u_prev[2], x_d[6], u_ff[2], p[4], P_warm[36];
    double u[2], K[12], P[36], u0[2], K0[12], P0[36];
    crane_hinf_tuning t, t_nom;
    crane_hinf_info info, fill;
    crane_status st;
    int i;
    if (!have_nominal) init_nominal();
    nominal_tuning(&t_nom);
    fz_doubles(&r, xhat, x_nom, 6);
    fz_doubles(&r, u_prev, u_prev_nom, 2);
    fz_doubles(&r, x_d, x_nom, 6);
    fz_doubles(&r, u_ff, u_ff_nom, 2);
    fz_doubles(&r, p, p_nom, 4);
    t = t_nom;
    fz_doubles(&r, t.Q, t_nom.Q, 36);
    fz_doubles(&r, t.L, t_nom.L, 36);
    t.r = fz_double(&r, t_nom.r);
    t.rho = fz_double(&r, t_nom.rho);
    t.tol = fz_double(&r, t_nom.tol);
    t.nL = fz_int(&r, t_nom.nL);
    t.max_iter = fz_int(&r, t_nom.max_iter);
    if (t.max_iter > 64) t.max_iter = 64; /* a bounded run time per input */
    fz_doubles(&r, P_warm, P_nominal, 36);
    fz_fill(&r, &work, sizeof work);
    for (i = 0; i < 2; ++i) u[i] = -1.25;
    for (i = 0; i < 12; ++i) K[i] = -2.5;
    for (i = 0; i < 36; ++i) P[i] = -5.0;
    memcpy(u0, u, sizeof u); memcpy(K0, K, sizeof K); memcpy(P0, P, sizeof P);
    memset(&fill, 0xA5, sizeof fill);
    info = fill;
    st = crane_hinf_step(xhat, u_prev, x_d, u_ff, p, &t, P_warm, u, K, P, &info, &work);
    if (getenv("FUZZ_TRACE"))
        fprintf(stderr, "hinf_step: status %d (nominal P %d)\n", st, have_nominal);
    FZ_REQUIRE(st == CRANE_OK || st == CRANE_NOT_CONVERGED || st == CRANE_NO_SOLUTION ||
               st == CRANE_BAD_INPUT || st == CRANE_BUDGET_EXHAUSTED, "status is a crane_status");
    /* FUZZ_SKIP_INFO_CHECK=1: explore past a known unwritten-info bug (issue 18) */
    if (!getenv("FUZZ_SKIP_INFO_CHECK"))
        FZ_REQUIRE(info_written(&info, &fill), "info written on every return");
    if (st == CRANE_OK) {
        FZ_REQUIRE(fz_all_finite(u, 2) && fz_all_finite(K, 12) && fz_all_finite(P, 36),
                   "CRANE_OK outputs finite");
    } else {
        FZ_REQUIRE(memcmp(u, u0, sizeof u) == 0 && memcmp(K, K0, sizeof K) == 0 &&
                   memcmp(P, P0, sizeof P) == 0, "failure leaves u, K, P untouched");
    }
    return 0;
}
