/* The Cortex-M start file's clock as an instruction counter (tests/test_firmware.py):
 * under qemu-system-arm -icount shift=0 a loop of exactly 2 000 000 instructions
 * (1 000 000 times subs + bne) must read 2 000 000 ns, plus the few instructions of
 * the clock reads themselves. Prints "<ns> ns". */
#include <stdio.h>
#include <time.h>

int main(void)
{
    struct timespec a, b;
    unsigned int n = 1000000u;
    clock_gettime(CLOCK_MONOTONIC, &a);
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%lld ns\n", (long long)(b.tv_sec - a.tv_sec) * 1000000000LL +
                            (long long)(b.tv_nsec - a.tv_nsec));
    return 0;
}
