/*
 * expect.h: the check macro, the seeded generator and the default tuning of the C
 * test programs in tests/c (one translation unit each: the statics are the
 * program's own).
 */
#ifndef CRANE_TESTS_EXPECT_H
#define CRANE_TESTS_EXPECT_H

#include <stdio.h>
#include <string.h>

#include "crane_hinf.h"

static int failures = 0;

/* count and name a broken promise, and go on */
#define EXPECT(cond, ...)                                        \
    do {                                                         \
        if (!(cond)) {                                           \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                        \
            fprintf(stderr, "\n");                               \
            ++failures;                                          \
        }                                                        \
    } while (0)

/* xorshift64* (the program seeds rng_state before its first use, or keeps this) */
static unsigned long long rng_state = 0x9E3779B97F4A7C15ULL;

static unsigned long long next_u64(void)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 2685821657736338717ULL;
}

/* the loop's default tuning (crane_ctrl/loop.py Tuning): Q = diag(20, 1, 20, 1, 5,
 * 0.5), L = I, r = 0.05, rho = 10; default tolerance and iteration cap */
static void default_tuning(crane_hinf_tuning *t)
{
    int i;
    memset(t, 0, sizeof *t);
    for (i = 0; i < 6; ++i) t->L[i + 6 * i] = 1.0;
    t->Q[0] = t->Q[14] = 20.0;
    t->Q[7] = t->Q[21] = 1.0;
    t->Q[28] = 5.0;
    t->Q[35] = 0.5;
    t->nL = 6;
    t->r = 0.05;
    t->rho = 10.0;
}

#endif
