/*
 * crane_precision.h: library-internal. libm in the precision of crane_real
 * (crane_real.h), and the generated model's casadi_real to match: <tgmath.h>
 * would do the first, but newlib's cannot be used; and the copies and zero fills of
 * small crane_real arrays. Included by the sources that do arithmetic in crane_real
 * (crane_hinf.c, crane_kf_core.h); not part of the API.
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

/* d[0 .. n) = s[0 .. n) and v[0 .. n) = 0 for the small arrays of the step and the
 * filters (6x6, 8x8 and smaller; d and s do not overlap). Not memcpy / memset: GCC
 * expands those of a known size of a few hundred bytes as `rep movsq` / `rep stosq`
 * on x86-64, whose start-up costs tens of cycles. A warm step made about ten such
 * copies: 5-10 % of its time, the filter's zero fills 3 % (docs/speed.md). Loads
 * before stores in groups of four: a loop GCC does not turn back into memcpy. Large
 * fills keep memset (the 21x21 operator's: unrolled, it slowed the step down). */
static inline void crane_copy_real(crane_real *d, const crane_real *s, int n)
{
    const int n4 = n - n % 4;
    int i;
    for (i = 0; i < n4; i += 4) {
        const crane_real a = s[i], b = s[i + 1], c = s[i + 2], e = s[i + 3];
        d[i] = a;
        d[i + 1] = b;
        d[i + 2] = c;
        d[i + 3] = e;
    }
    for (; i < n; ++i) d[i] = s[i];
}

static inline void crane_zero_real(crane_real *v, int n)
{
    const int n4 = n - n % 4;
    int i;
    for (i = 0; i < n4; i += 4) {
        v[i] = 0.0;
        v[i + 1] = 0.0;
        v[i + 2] = 0.0;
        v[i + 3] = 0.0;
    }
    for (; i < n; ++i) v[i] = 0.0;
}

#endif /* CRANE_PRECISION_H */
