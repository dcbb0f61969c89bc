/*
 * crane_real.h: the library's floating-point type. The default build is double;
 * -DCRANE_FLOAT32 builds the control step (crane_hinf.h) and the two filters
 * (crane_hkf.h, crane_dhkf.h) in single precision for FPUs such as the Cortex-M4F's,
 * with the generated model compiled alike (-Dcasadi_real=float -include
 * crane_model_float32.h; benchmarks/float32.py), and the cable limits (crane_cables.h)
 * too. The closed loop in C (crane_sim.h) is double only. Measured accuracy of the
 * float build and its limits: docs/c-library.md, "Single precision".
 */
#ifndef CRANE_REAL_H
#define CRANE_REAL_H

#ifdef CRANE_FLOAT32
typedef float crane_real;
#else
typedef double crane_real;
#endif

#endif /* CRANE_REAL_H */
