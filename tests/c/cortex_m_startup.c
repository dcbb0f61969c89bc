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
 * newlib has no clock on these boards: clock_gettime counts the core clock with
 * SysTick (25 MHz on MPS2; a 64-bit count from the 24-bit counter and its wraps).
 * Under `qemu-system-arm -icount shift=0` one instruction takes one ns of virtual
 * time, so a program's "us" are thousands of instructions executed (tests/firmware.py).
 * nanosleep returns at once. The heap lies in the boards' 16 MB PSRAM (_sbrk).
 *
 * Harness code, not part of the library: built without -pedantic (a vector table
 * holds function addresses as words). */
#include <errno.h>
#include <stddef.h>
#include <time.h>

extern void _start(void);

static unsigned long long boot_stack[16384]; /* 128 KB until crt0 sets its own */

#define SYST_CSR (*(volatile unsigned int *)0xE000E010u)
#define SYST_RVR (*(volatile unsigned int *)0xE000E014u)
#define SYST_CVR (*(volatile unsigned int *)0xE000E018u)
#define SCB_ICSR (*(volatile unsigned int *)0xE000ED04u)
#define SYSCLK_HZ 25000000u /* the MPS2 boards' core clock */

static volatile unsigned long long systick_wraps;

static void systick(void)
{
    ++systick_wraps;
}

static void reset(void)
{
    *(volatile unsigned int *)0xE000ED88u |= 0xFu << 20; /* CP10, CP11: full access */
    __asm volatile("dsb\n\tisb");
    SYST_RVR = 0xFFFFFFu; /* the full 24 bits */
    SYST_CVR = 0u;
    SYST_CSR = 7u; /* core clock, wrap interrupt, on */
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
    (void *)fault, (void *)fault, 0, (void *)fault, (void *)systick};

int clock_gettime(clockid_t clock_id, struct timespec *tp)
{
    unsigned long long wraps, ticks, ns;
    unsigned int count, pending;
    (void)clock_id;
    do { /* the handler ran between the reads: read again */
        wraps = systick_wraps;
        count = SYST_CVR;
        pending = SCB_ICSR & (1u << 26); /* PENDSTSET: a wrap not yet counted */
    } while (wraps != systick_wraps);
    /* a pending wrap before the count was read left it in the upper half (reloaded) */
    if (pending && count > 0x7FFFFFu) ++wraps;
    ticks = wraps * 0x1000000ull + (0xFFFFFFu - count);
    ns = ticks * (1000000000ull / SYSCLK_HZ);
    tp->tv_sec = (time_t)(ns / 1000000000ull);
    tp->tv_nsec = (long)(ns % 1000000000ull);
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
