/*
 * crane_plant.c: the nonlinear two-cable 3-DOF crane (the generated model
 * generated/c/crane_model.c) as an FMI 2.0 co-simulation FMU, so any FMI
 * master can close the loop with crane_hinf_controller.fmu without Python.
 * Built by fmu/build_fmu.py (make fmu); variables in crane_plant_vars.h and
 * modelDescription.xml.
 *
 * State x = [x_R, xdot_R, y_R, ydot_R, theta, thetadot] (outputs, SI units),
 * x(0) from the parameters x0_*. fmi2DoStep(t, h) integrates h with the input
 * u = [F1, F2] held (zero-order hold) by `substeps` classical RK4 steps of
 * h / substeps (crane_rk4_step): the arithmetic of crane_ctrl/plant.py Plant
 * for h = Ts. Outputs do not depend on the inputs (no direct feedthrough).
 */
#include "crane_model.h"

typedef struct {
    double p[4];
    double x[6];
} model_state;

#include "crane_plant_vars.h"

#include "fmi2_frame.h"

static void publish(fmu *c)
{
    int i;
    for (i = 0; i < 6; ++i) c->r[VR_x_R + i] = c->m.x[i];
}

static fmi2Status model_init(fmu *c)
{
    int i;
    for (i = 0; i < 4; ++i) c->m.p[i] = c->r[VR_M + i];
    for (i = 0; i < 6; ++i) c->m.x[i] = c->r[VR_x0_x_R + i];
    for (i = 0; i < 4; ++i) {
        if (!(isfinite(c->m.p[i]) && c->m.p[i] > 0.0))
            return fmu_fail(c, "parameters out of range: %s", "M, m, L3, g must be > 0");
    }
    if (c->i[VRI_substeps] < 1 || c->i[VRI_substeps] > 100000)
        return fmu_fail(c, "parameters out of range: %s", "1 <= substeps <= 100000");
    publish(c);
    return fmi2OK;
}

static fmi2Status model_outputs(fmu *c)
{
    publish(c);
    return fmi2OK;
}

static fmi2Status model_step(fmu *c, fmi2Real h)
{
    model_state *m = &c->m;
    const double u[2] = {c->r[VR_F1], c->r[VR_F2]};
    const double hs = h / c->i[VRI_substeps];
    double xn[6];
    const double *arg[crane_rk4_step_SZ_ARG];
    double *res[crane_rk4_step_SZ_RES];
    int s, i;
    arg[1] = u;
    arg[2] = m->p;
    arg[3] = &hs;
    res[0] = xn;
    for (s = 0; s < c->i[VRI_substeps]; ++s) {
        arg[0] = m->x;
        /* crane_rk4_step needs no iw / w and no memory slot */
        if (crane_rk4_step(arg, res, NULL, NULL, 0) != 0)
            return fmu_fail(c, "plant step failed: %s", "crane_rk4_step returned nonzero");
        memcpy(m->x, xn, sizeof xn);
    }
    for (i = 0; i < 6; ++i) {
        if (!isfinite(m->x[i]))
            return fmu_fail(c, "plant state became non-finite: %s", "the loop diverged");
    }
    publish(c);
    return fmi2OK;
}
