/*
 * one_step.c: the smallest program using the installed crane-hinf library.
 * One control sample of the H-infinity controller (crane_hinf.h) for the
 * nominal crane p = [M, m, L3, g] = [1, 1, 0.5, 10] at rest at (x_R, y_R) =
 * (0, 1) m with the setpoint (0.5, 1.2) m, the default tuning of
 * crane_ctrl/loop.py (Q = diag(20, 1, 20, 1, 5, 0.5), r = 0.05, rho = 10,
 * L = I) and the holding input u_ff = u_prev = [0, (M + m) g]:
 *   1. A, B = crane_hinf_linearize(x, u_prev, p)
 *   2. P = crane_hinf_cold_start(A, B, tuning)   (no previous P)
 *   3. u = crane_hinf_step(x, u_prev, x_d, u_ff, p, tuning, P)
 * Prints the library version, then "u F1 F2" with 17 significant digits.
 * Exit status 0 on success, 1 on a failed call or a header/library version
 * mismatch.
 *
 * Build with pkg-config:  cc one_step.c $(pkg-config --cflags --libs crane-hinf)
 * or with CMake:          find_package(crane_hinf) and link crane_hinf::crane_hinf
 * (examples/find_package/CMakeLists.txt). The numbers are crane_real: against the
 * single-precision library (CMake's CRANE_HINF_FLOAT32, whose flags carry
 * -DCRANE_FLOAT32) the same program runs in float.
 */
#include <stdio.h>
#include <string.h>

#include "crane_hinf.h"

int main(void)
{
    static const crane_real qd[6] = {20.0, 1.0, 20.0, 1.0, 5.0, 0.5};
    const crane_real p[4] = {1.0, 1.0, 0.5, 10.0};
    const crane_real x[6] = {0.0, 0.0, 1.0, 0.0, 0.0, 0.0};
    const crane_real x_d[6] = {0.5, 0.0, 1.2, 0.0, 0.0, 0.0};
    const crane_real u_ff[2] = {0.0, 20.0}; /* (M + m) g */
    crane_real A[36], B[12], P[36], K[12], u[2];
    crane_hinf_tuning tun;
    crane_hinf_work work;
    crane_hinf_info info;
    crane_status st;
    int i;

    if (strcmp(crane_hinf_version(), CRANE_HINF_VERSION_STRING) != 0) {
        fprintf(stderr, "library version %s, header version %s\n", crane_hinf_version(),
                CRANE_HINF_VERSION_STRING);
        return 1;
    }
    printf("crane-hinf %s\n", crane_hinf_version());
    memset(&tun, 0, sizeof tun); /* max_iter = 0, tol = 0: library defaults */
    for (i = 0; i < 6; ++i) {
        tun.Q[i + 6 * i] = qd[i];
        tun.L[i + 6 * i] = 1.0;
    }
    tun.nL = 6;
    tun.r = 0.05;
    tun.rho = 10.0;

    st = crane_hinf_linearize(x, u_ff, p, A, B);
    if (st == CRANE_OK) st = crane_hinf_cold_start(A, B, &tun, P, K, &info, &work);
    if (st == CRANE_OK)
        st = crane_hinf_step(x, u_ff, x_d, u_ff, p, &tun, P, u, K, P, &info, &work);
    if (st != CRANE_OK) {
        fprintf(stderr, "control step failed: %s\n", crane_status_name(st));
        return 1;
    }
    printf("u %.17g %.17g\n", (double)u[0], (double)u[1]);
    return 0;
}
