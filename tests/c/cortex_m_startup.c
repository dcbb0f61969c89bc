/* Bare-metal start of a Cortex-M program under qemu-system-arm (ARM's MPS2 boards:
 * mps2-an386 = Cortex-M4, mps2-an500 = Cortex-M7), for tests/firmware.py.
 *
 * The core reads its initial stack pointer and reset handler from address 0 (the
 * vector table, placed there with -Wl,--section-start=.vectors=0x0). The reset
 * handler enables the FPU, which is off at reset (CPACR), and enters newlib's crt0
 * (_start, --specs=rdimon.specs), which takes its heap and stack from semihosting,
 * clears .bss, reads argv from the semihosting command line, calls main and exits
 * with its status through semihosting. A fault traps inside its handler, which
 * locks the core up: qemu then stops with "Lockup" and a non-zero exit.
 *
 * newlib has no clock on these boards: clock_gettime reports time 0, so the
 * programs' timings read 0 here (their results are what is compared), and
 * nanosleep returns at once. The heap lies in the boards' 16 MB PSRAM (_sbrk).
 *
 * Harness code, not part of the library: built without -pedantic (a vector table
 * holds function addresses as words). */
#include <errno.h>
#include <stddef.h>
#include <time.h>

extern void _start(void);

static unsigned long long boot_stack[16384]; /* 128 KB until crt0 sets its own */

static void reset(void)
{
    *(volatile unsigned int *)0xE000ED88u |= 0xFu << 20; /* CP10, CP11: full access */
    __asm volatile("dsb\n\tisb");
    _start();
}

static void fault(void)
{
    __builtin_trap(); /* a fault at HardFault priority: lockup, qemu exits non-zero */
}

/* initial SP, reset, NMI, HardFault, MemManage, BusFault, UsageFault, 4 reserved,
 * SVCall, DebugMonitor, reserved, PendSV, SysTick */
__attribute__((section(".vectors"), used))
void *const cortex_m_vectors[16] = {
    (void *)(boot_stack + 16384), (void *)reset, (void *)fault, (void *)fault,
    (void *)fault, (void *)fault, (void *)fault, 0, 0, 0, 0,
    (void *)fault, (void *)fault, 0, (void *)fault, (void *)fault};

int clock_gettime(clockid_t clock_id, struct timespec *tp)
{
    (void)clock_id;
    tp->tv_sec = 0;
    tp->tv_nsec = 0;
    return 0;
}

int nanosleep(const struct timespec *req, struct timespec *rem)
{
    (void)req;
    if (rem != 0) {
        rem->tv_sec = 0;
        rem->tv_nsec = 0;
    }
    return 0;
}

/* The heap: the boards' 16 MB PSRAM, below the stack that newlib's crt0 puts at its
 * top (0x21000000 on mps2-an386, 0x60000000 on mps2-an500: found from the stack
 * pointer), the stack keeping its upper 1 MB. newlib's default heap starts after
 * .bss in the 4 MB SSRAM at 0x0 and would grow past that memory's end, where qemu
 * aliases it: a 3 MB heap (benchmarks/step_timing.c) overwrote the program. */
void *_sbrk(ptrdiff_t incr)
{
    static char *brk, *limit;
    char *prev;
    if (brk == 0) {
        char here;
        brk = (char *)((unsigned long)&here & ~0xFFFFFFul); /* the PSRAM's base */
        limit = brk + 0xF00000;
    }
    if (incr > limit - brk) {
        errno = ENOMEM;
        return (void *)-1;
    }
    prev = brk;
    brk += incr;
    return prev;
}
