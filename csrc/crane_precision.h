/*
 * crane_precision.h: library-internal. libm in the precision of crane_real
 * (crane_real.h), and the generated model's casadi_real to match: <tgmath.h>
 * would do the first, but newlib's cannot be used. Included by the sources that do
 * arithmetic in crane_real (crane_hinf.c, crane_kf_core.h); not part of the API.
 */
#ifndef CRANE_PRECISION_H
#define CRANE_PRECISION_H

#include <math.h>

#include "crane_real.h"

#ifdef CRANE_FLOAT32
#define R_FABS fabsf
#define R_SQRT sqrtf
#define R_LOG logf
#define R_EXP expf
#define R_LDEXP ldexpf
#else
#define R_FABS fabs
#define R_SQRT sqrt
#define R_LOG log
#define R_EXP exp
#define R_LDEXP ldexp
#endif

#if defined(CRANE_FLOAT32) && !defined(casadi_real)
#define casadi_real float /* the generated model in the library's precision (build it alike) */
#endif

#endif /* CRANE_PRECISION_H */
