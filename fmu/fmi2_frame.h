/*
 * fmi2_frame.h: the FMI 2.0 co-simulation interface shared by the crane-hinf
 * FMUs (crane_hinf_controller.c, crane_plant.c). Included once, by one model
 * file, after the generated variable header (<model>_vars.h, written by
 * fmu/build_fmu.py with the value references, start values and kinds) and after
 * the model defines:
 *
 *   model_state                               its per-instance state (a struct)
 *   static fmi2Status model_init(fmu *c)      at fmi2ExitInitializationMode:
 *                                             read the parameters, set up the state
 *   static fmi2Status model_outputs(fmu *c)   compute the outputs at c->time from
 *                                             the inputs (direct feedthrough); no
 *                                             state change (may run several times)
 *   static fmi2Status model_step(fmu *c, fmi2Real h)
 *                                             advance the state over [time, time + h]
 *
 * Value references are per type: Real 0 .. FMU_NR-1, Integer 0 .. FMU_NI-1,
 * Boolean 0 .. FMU_NB-1. Parameters can be set only before
 * fmi2ExitInitializationMode, inputs at any time, outputs never. Reading an
 * output after an input changed recomputes it (model_outputs), so a master can
 * set the sampled inputs at t_k, read u(t_k) and then call fmi2DoStep(t_k, h).
 *
 * Memory: one block per instance from the environment's allocateMemory; the
 * crane-hinf library calls allocate nothing. Not supported (fmi2Error, logged):
 * FMU state get/set/serialise, directional derivatives, input derivatives,
 * asynchronous steps, strings.
 */
#ifndef FMI2_FRAME_H
#define FMI2_FRAME_H

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"

#define FMU_ARRAY(n) ((n) > 0 ? (n) : 1) /* C99 has no zero-length arrays */

enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED, PHASE_ERROR };
enum { KIND_PARAMETER = 0, KIND_INPUT = 1, KIND_OUTPUT = 2 };

typedef struct fmu {
    fmi2CallbackFunctions cb;
    char name[128];
    int logging;
    int phase;
    int dirty;        /* an input changed since the outputs were computed */
    fmi2Real time;    /* current communication point */
    fmi2Real r[FMU_ARRAY(FMU_NR)];
    fmi2Integer i[FMU_ARRAY(FMU_NI)];
    fmi2Boolean b[FMU_ARRAY(FMU_NB)];
    model_state m;
} fmu;

/* the model's hooks (defined after this header by the model file) */
static fmi2Status model_init(fmu *c);
static fmi2Status model_outputs(fmu *c);
static fmi2Status model_step(fmu *c, fmi2Real h);

static void fmu_log(fmu *c, fmi2Status status, const char *category, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    if (c == NULL || c->cb.logger == NULL) return;
    if (status == fmi2OK && !c->logging) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->cb.logger(c->cb.componentEnvironment, c->name, status, category, "%s", msg);
}

static fmi2Status fmu_fail(fmu *c, const char *fmt, const char *detail)
{
    fmu_log(c, fmi2Error, "logStatusError", fmt, detail);
    return fmi2Error;
}

/* vr < n, as a function: n may be 0 (no variables of a type) */
static int fmu_in_range(fmi2ValueReference vr, size_t n) { return (size_t)vr < n; }

static void fmu_defaults(fmu *c)
{
    int k;
    for (k = 0; k < FMU_NR; ++k) c->r[k] = fmu_real_start[k];
    for (k = 0; k < FMU_NI; ++k) c->i[k] = fmu_int_start[k];
    for (k = 0; k < FMU_NB; ++k) c->b[k] = fmu_bool_start[k];
    c->dirty = 1;
    c->time = 0.0;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t n,
                               const fmi2String categories[])
{
    (void)n;
    (void)categories;
    if (comp == NULL) return fmi2Error;
    ((fmu *)comp)->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String resourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    fmu *c;
    (void)resourceLocation;
    (void)visible;
    if (functions == NULL || functions->allocateMemory == NULL || functions->freeMemory == NULL)
        return NULL;
    if (fmuType != fmi2CoSimulation || fmuGUID == NULL || strcmp(fmuGUID, FMU_GUID) != 0) {
        if (functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "%s",
                              fmuType != fmi2CoSimulation
                                  ? "this FMU supports co-simulation only"
                                  : "GUID does not match this FMU's modelDescription.xml");
        return NULL;
    }
    c = (fmu *)functions->allocateMemory(1, sizeof(fmu));
    if (c == NULL) return NULL;
    memset(c, 0, sizeof *c);
    c->cb = *functions;
    snprintf(c->name, sizeof c->name, "%s", instanceName != NULL ? instanceName : "");
    c->logging = loggingOn ? 1 : 0;
    c->phase = PHASE_INSTANTIATED;
    fmu_defaults(c);
    return c;
}

void fmi2FreeInstance(fmi2Component comp)
{
    fmu *c = (fmu *)comp;
    if (c != NULL) c->cb.freeMemory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    fmu *c = (fmu *)comp;
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (c == NULL || c->phase != PHASE_INSTANTIATED) return fmi2Error;
    c->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp)
{
    fmu *c = (fmu *)comp;
    if (c == NULL || c->phase != PHASE_INSTANTIATED) return fmi2Error;
    c->phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp)
{
    fmu *c = (fmu *)comp;
    fmi2Status s;
    if (c == NULL || c->phase != PHASE_INIT) return fmi2Error;
    s = model_init(c);
    c->phase = (s == fmi2OK) ? PHASE_STEP : PHASE_ERROR;
    c->dirty = 1;
    return s;
}

fmi2Status fmi2Terminate(fmi2Component comp)
{
    fmu *c = (fmu *)comp;
    if (c == NULL) return fmi2Error;
    c->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp)
{
    fmu *c = (fmu *)comp;
    if (c == NULL) return fmi2Error;
    c->phase = PHASE_INSTANTIATED;
    memset(&c->m, 0, sizeof c->m);
    fmu_defaults(c);
    return fmi2OK;
}

/* Outputs up to date for the current inputs (step mode only). */
static fmi2Status fmu_refresh(fmu *c)
{
    fmi2Status s;
    if (c->phase != PHASE_STEP || !c->dirty) return fmi2OK;
    s = model_outputs(c);
    if (s != fmi2OK) {
        c->phase = PHASE_ERROR;
        return s;
    }
    c->dirty = 0;
    return fmi2OK;
}

/* May value reference vr of `kind` be set now? */
static fmi2Status fmu_settable(fmu *c, int kind, const char *type, fmi2ValueReference vr)
{
    char what[64];
    snprintf(what, sizeof what, "%s value reference %u", type, (unsigned)vr);
    if (kind == KIND_OUTPUT) return fmu_fail(c, "%s is an output: it cannot be set", what);
    if (kind == KIND_PARAMETER && c->phase != PHASE_INSTANTIATED && c->phase != PHASE_INIT)
        return fmu_fail(c, "%s is a fixed parameter: set it before "
                           "fmi2ExitInitializationMode", what);
    if (c->phase == PHASE_ERROR || c->phase == PHASE_TERMINATED)
        return fmu_fail(c, "%s: the FMU is in an error or terminated state", what);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    fmu *c = (fmu *)comp;
    size_t k;
    if (c == NULL || (nvr > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    if (fmu_refresh(c) != fmi2OK) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        if (!fmu_in_range(vr[k], FMU_NR)) return fmu_fail(c, "no Real with value reference %s",
                                                        "out of range");
        value[k] = c->r[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    fmu *c = (fmu *)comp;
    size_t k;
    if (c == NULL || (nvr > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    if (fmu_refresh(c) != fmi2OK) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        if (!fmu_in_range(vr[k], FMU_NI)) return fmu_fail(c, "no Integer with value reference %s",
                                                        "out of range");
        value[k] = c->i[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    fmu *c = (fmu *)comp;
    size_t k;
    if (c == NULL || (nvr > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        if (!fmu_in_range(vr[k], FMU_NB)) return fmu_fail(c, "no Boolean with value reference %s",
                                                        "out of range");
        value[k] = c->b[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : fmu_fail((fmu *)comp, "this FMU has no %s variables", "String");
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    fmu *c = (fmu *)comp;
    size_t k;
    if (c == NULL || (nvr > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        if (!fmu_in_range(vr[k], FMU_NR)) return fmu_fail(c, "no Real with value reference %s",
                                                        "out of range");
        if (fmu_settable(c, fmu_real_kind[vr[k]], "Real", vr[k]) != fmi2OK) return fmi2Error;
        if (c->r[vr[k]] != value[k]) c->dirty = 1;
        c->r[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    fmu *c = (fmu *)comp;
    size_t k;
    if (c == NULL || (nvr > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        if (!fmu_in_range(vr[k], FMU_NI)) return fmu_fail(c, "no Integer with value reference %s",
                                                        "out of range");
        if (fmu_settable(c, fmu_int_kind[vr[k]], "Integer", vr[k]) != fmi2OK) return fmi2Error;
        c->i[vr[k]] = value[k];
        c->dirty = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    fmu *c = (fmu *)comp;
    size_t k;
    if (c == NULL || (nvr > 0 && (vr == NULL || value == NULL))) return fmi2Error;
    for (k = 0; k < nvr; ++k) {
        if (!fmu_in_range(vr[k], FMU_NB)) return fmu_fail(c, "no Boolean with value reference %s",
                                                        "out of range");
        if (fmu_settable(c, KIND_PARAMETER, "Boolean", vr[k]) != fmi2OK) return fmi2Error;
        c->b[vr[k]] = value[k] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    (void)vr;
    (void)value;
    return nvr == 0 ? fmi2OK : fmu_fail((fmu *)comp, "this FMU has no %s variables", "String");
}

static fmi2Status fmu_unsupported(fmi2Component comp, const char *what)
{
    return fmu_fail((fmu *)comp, "%s is not supported by this FMU", what);
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *s)
{
    (void)s;
    return fmu_unsupported(comp, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate s)
{
    (void)s;
    return fmu_unsupported(comp, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *s)
{
    (void)s;
    return fmu_unsupported(comp, "fmi2FreeFMUstate");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate s, size_t *n)
{
    (void)s;
    (void)n;
    return fmu_unsupported(comp, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    (void)s;
    (void)b;
    (void)n;
    return fmu_unsupported(comp, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s)
{
    (void)b;
    (void)n;
    (void)s;
    return fmu_unsupported(comp, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[])
{
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)dv;
    (void)dz;
    return fmu_unsupported(comp, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fmu_unsupported(comp, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return fmu_unsupported(comp, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    fmu *c = (fmu *)comp;
    fmi2Status s;
    char detail[160];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (c == NULL) return fmi2Error;
    if (c->phase != PHASE_STEP) return fmu_fail(c, "fmi2DoStep %s", "outside step mode");
    if (fabs(currentCommunicationPoint - c->time) > 1e-9 * (1.0 + fabs(c->time))) {
        snprintf(detail, sizeof detail, "at t = %.17g, but the FMU is at t = %.17g",
                 currentCommunicationPoint, c->time);
        return fmu_fail(c, "fmi2DoStep %s", detail);
    }
    if (!(communicationStepSize > 0.0)) {
        snprintf(detail, sizeof detail, "with step size %.17g (expected > 0)",
                 communicationStepSize);
        return fmu_fail(c, "fmi2DoStep %s", detail);
    }
    if (fmu_refresh(c) != fmi2OK) return fmi2Error; /* the outputs held over the step */
    s = model_step(c, communicationStepSize);
    if (s != fmi2OK) {
        c->phase = PHASE_ERROR;
        return s;
    }
    c->time = currentCommunicationPoint + communicationStepSize;
    c->dirty = 1;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) { return fmu_unsupported(comp, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind k, fmi2Status *v)
{
    (void)k;
    (void)v;
    return fmu_unsupported(comp, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind k, fmi2Real *v)
{
    fmu *c = (fmu *)comp;
    if (c != NULL && k == fmi2LastSuccessfulTime && v != NULL) {
        *v = c->time;
        return fmi2OK;
    }
    return fmu_unsupported(comp, "fmi2GetRealStatus (other than fmi2LastSuccessfulTime)");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind k, fmi2Integer *v)
{
    (void)k;
    (void)v;
    return fmu_unsupported(comp, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind k, fmi2Boolean *v)
{
    (void)k;
    (void)v;
    return fmu_unsupported(comp, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind k, fmi2String *v)
{
    (void)k;
    (void)v;
    return fmu_unsupported(comp, "fmi2GetStringStatus");
}

#endif /* FMI2_FRAME_H */
