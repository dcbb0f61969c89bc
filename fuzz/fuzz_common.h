/*
 * fuzz_common.h: the byte decoder shared by the libFuzzer harnesses in fuzz/.
 *
 * Each value a harness needs is drawn from the input with a nominal value as
 * the fallback, so that short or empty inputs exercise the nominal path and
 * libFuzzer can mutate one field at a time. One tag byte per value:
 *   tag % 4 == 0  the next 8 bytes as a raw double (any bits: NaN, inf, subnormal)
 *   tag % 4 == 1  the nominal value
 *   tag % 4 == 2  nominal * (1 + b / 64), b the next byte as int8 (small change)
 *   tag % 4 == 3  nominal + b * 2^(e - 40), b int8, e the next byte (0..255):
 *                 offsets from 1e-12 to far beyond the double range's middle
 * The input running out gives the nominal value for every remaining field.
 * Integers: tag % 4 == 0 -> the next 4 bytes as a raw int, else the nominal value.
 */
#ifndef FUZZ_COMMON_H
#define FUZZ_COMMON_H

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    const uint8_t *d;
    size_t n, i;
} fz_reader;

static int fz_byte(fz_reader *r, uint8_t *b)
{
    if (r->i >= r->n) return 0;
    *b = r->d[r->i++];
    return 1;
}

static double fz_double(fz_reader *r, double nominal)
{
    uint8_t tag, b, e;
    double v;
    if (!fz_byte(r, &tag)) return nominal;
    switch (tag % 4) {
    case 0:
        if (r->i + 8 > r->n) return nominal;
        memcpy(&v, r->d + r->i, 8);
        r->i += 8;
        return v;
    case 1:
        return nominal;
    case 2:
        if (!fz_byte(r, &b)) return nominal;
        return nominal * (1.0 + (double)(int8_t)b / 64.0);
    default:
        if (!fz_byte(r, &b) || !fz_byte(r, &e)) return nominal;
        return nominal + ldexp((double)(int8_t)b, (int)e - 40);
    }
}

static void fz_doubles(fz_reader *r, double *out, const double *nominal, int n)
{
    int i;
    for (i = 0; i < n; ++i) out[i] = fz_double(r, nominal[i]);
}

static int fz_int(fz_reader *r, int nominal)
{
    uint8_t tag;
    int32_t v;
    if (!fz_byte(r, &tag) || tag % 4 != 0 || r->i + 4 > r->n) return nominal;
    memcpy(&v, r->d + r->i, 4);
    r->i += 4;
    return (int)v;
}

/* Fill n bytes of scratch memory as the input's next byte says: keep (stale
 * from the previous run), zeros, 0xFF, NaN doubles, or bytes of the input. */
static inline void fz_fill(fz_reader *r, void *mem, size_t n) /* inline: unused by some */
{
    uint8_t how = 0;
    size_t i;
    unsigned char *m = (unsigned char *)mem;
    (void)fz_byte(r, &how);
    switch (how % 5) {
    case 0: break;
    case 1: memset(m, 0, n); break;
    case 2: memset(m, 0xFF, n); break;
    case 3: {
        const double nan = NAN;
        for (i = 0; i + sizeof nan <= n; i += sizeof nan) memcpy(m + i, &nan, sizeof nan);
        break;
    }
    default:
        for (i = 0; i < n; ++i) m[i] = (r->i < r->n) ? r->d[r->i++] : (unsigned char)(i * 37u);
    }
}

static int fz_all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

/* A broken contract: say which and abort (libFuzzer saves the input as a crash). */
#define FZ_REQUIRE(cond, what)                                                         \
    do {                                                                               \
        if (!(cond)) {                                                                 \
            fprintf(stderr, "contract violated: %s (%s:%d)\n", what, __FILE__, __LINE__); \
            abort();                                                                   \
        }                                                                              \
    } while (0)

#endif /* FUZZ_COMMON_H */
