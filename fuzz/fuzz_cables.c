/*
 * fuzz_cables.c: libFuzzer harness over crane_project_input and
 * crane_cable_limits_check (csrc/crane_cables.c). The input bytes give the limits
 * (motors, tension band, torque_limit, drums), the estimate, the model and the input
 * (fuzz_common.h); the contract of crane_cables.h is checked:
 *   - the status is CRANE_OK, CRANE_BAD_INPUT or CRANE_NO_SOLUTION, and
 *     crane_cable_limits_check's verdict on the limits agrees with it (bad limits:
 *     CRANE_BAD_INPUT);
 *   - any other status than CRANE_OK: u byte for byte untouched, *what = 0;
 *   - CRANE_OK: u finite; *what a combination of the CRANE_PROJECT_* bits with
 *     TORQUE_LIMITED and TORQUE_INFEASIBLE not both set, TORQUE_* only with
 *     torque_limit, and without MOVED u byte for byte untouched;
 *   - with moderate values (|.| <= 1e6), without TORQUE_INFEASIBLE: the tensions of u
 *     at the cart, recomputed here, are in the band to 1e-6 (relative to the band's
 *     top);
 *   - the same call twice gives the same bytes.
 */
#include <stddef.h>
#include <stdint.h>

#include "crane_cables.h"
#include "fuzz_common.h"

static const double x_nom[6] = {0.3, 0.5, 1.2, -0.4, 0.1, 0.2};
static const double p_nom[4] = {1.0, 1.0, 0.5, 9.81};
static const double u_nom[2] = {40.0, -30.0};
static const double motors_nom[4] = {-2.0, 3.0, 2.0, 3.0};
static const double band_nom[2] = {0.55, 99.95};
static const double drum_nom[3] = {0.05, 0.01, 0.01};

static int moderate(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!(fabs(v[i]) <= 1e6)) return 0;
    }
    return 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fz_reader r = {data, size, 0};
    crane_cable_limits lim;
    double x[6], p[4], u0[2], u[2], u2[2];
    int what = -1, what2 = -1, bits;
    crane_status st, st2, chk;
    fz_doubles(&r, lim.motors, motors_nom, 4);
    fz_doubles(&r, lim.tension_band, band_nom, 2);
    lim.torque_limit = fz_int(&r, 1);
    fz_doubles(&r, lim.drum, drum_nom, 3);
    fz_doubles(&r, x, x_nom, 6);
    fz_doubles(&r, p, p_nom, 4);
    fz_doubles(&r, u0, u_nom, 2);
    memcpy(u, u0, sizeof u);
    chk = crane_cable_limits_check(&lim);
    FZ_REQUIRE(chk == CRANE_OK || chk == CRANE_BAD_INPUT, "check returns OK or BAD_INPUT");
    st = crane_project_input(&lim, x, p, u, &what);
    if (getenv("FUZZ_TRACE")) fprintf(stderr, "project_input: status %d what %d\n", st, what);
    FZ_REQUIRE(st == CRANE_OK || st == CRANE_BAD_INPUT || st == CRANE_NO_SOLUTION,
               "status is OK, BAD_INPUT or NO_SOLUTION");
    if (chk != CRANE_OK) FZ_REQUIRE(st == CRANE_BAD_INPUT, "bad limits are BAD_INPUT");
    if (st != CRANE_OK) {
        FZ_REQUIRE(memcmp(u, u0, sizeof u) == 0 && what == 0,
                   "an error leaves u untouched and what = 0");
        return 0;
    }
    FZ_REQUIRE(fz_all_finite(u, 2), "CRANE_OK: u finite");
    bits = CRANE_PROJECT_MOVED | CRANE_PROJECT_TORQUE_LIMITED | CRANE_PROJECT_TORQUE_INFEASIBLE;
    FZ_REQUIRE((what & ~bits) == 0, "what holds only CRANE_PROJECT_* bits");
    FZ_REQUIRE(!((what & CRANE_PROJECT_TORQUE_LIMITED) &&
                 (what & CRANE_PROJECT_TORQUE_INFEASIBLE)), "limited and infeasible exclusive");
    if (!lim.torque_limit) FZ_REQUIRE((what & ~CRANE_PROJECT_MOVED) == 0,
                                      "torque bits only with torque_limit");
    if (!(what & CRANE_PROJECT_MOVED))
        FZ_REQUIRE(memcmp(u, u0, sizeof u) == 0, "not MOVED: u untouched");
    if (!(what & CRANE_PROJECT_TORQUE_INFEASIBLE) && moderate(lim.motors, 4) &&
        moderate(lim.tension_band, 2) && moderate(x, 6) && moderate(u0, 2)) {
        const double dx1 = lim.motors[0] - x[0], dy1 = lim.motors[1] - x[2];
        const double dx2 = lim.motors[2] - x[0], dy2 = lim.motors[3] - x[2];
        const double L1 = hypot(dx1, dy1), L2 = hypot(dx2, dy2);
        const double e1x = dx1 / L1, e1y = dy1 / L1, e2x = dx2 / L2, e2y = dy2 / L2;
        const double det = e1x * e2y - e1y * e2x;
        const double T1 = (u[0] * e2y - u[1] * e2x) / det, T2 = (e1x * u[1] - e1y * u[0]) / det;
        const double tol = 1e-6 * (1.0 + fabs(lim.tension_band[1]) + fabs(lim.tension_band[0]));
        /* a nearly aligned pair of cables amplifies round-off by 1 / |det| */
        if (fabs(det) > 1e-3)
            FZ_REQUIRE(T1 >= lim.tension_band[0] - tol && T1 <= lim.tension_band[1] + tol &&
                       T2 >= lim.tension_band[0] - tol && T2 <= lim.tension_band[1] + tol,
                       "tensions of u in the band");
    }
    memcpy(u2, u0, sizeof u2);
    st2 = crane_project_input(&lim, x, p, u2, &what2);
    FZ_REQUIRE(st2 == st && what2 == what && memcmp(u2, u, sizeof u) == 0,
               "the same call gives the same bytes");
    return 0;
}
