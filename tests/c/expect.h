/*
 * expect.h: the check macro and the seeded generator of the C test programs in
 * tests/c (one translation unit each: the statics are the program's own).
 */
#ifndef CRANE_TESTS_EXPECT_H
#define CRANE_TESTS_EXPECT_H

#include <stdio.h>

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

#endif
