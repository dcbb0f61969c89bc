/*
 * crane_hinf: one sample of the paper's nonlinear H-infinity controller for
 * the two-cable 3-DOF crane, as dependency-free C99 (libm only).
 *
 * Per sample (paper Sections 3-4, Eqs 33-34, 48-49):
 *   1. linearise the generated model at (x*, u*) = (xhat(k), u(k-1)):
 *      A = d(f + g u)/dx, B = g(x)            (crane_linearize, generated)
 *   2. solve the H-infinity Riccati equation (Eq 49)
 *      A'P + PA + Q - P S P = 0,  S = (2/r) B B' - (1/rho^2) L L'
 *      by Newton-Kleinman warm-started from the previous sample's P (or, in
 *      steady tracking, from its extrapolation from the last accepted samples),
 *      in correction form: each step solves Ac'D + D Ac = -R(P), Ac = A - S P,
 *      R the Riccati residual, as a 21x21 linear system in the symmetric
 *      unknowns (its explicit inverse by Gauss-Jordan elimination with partial
 *      pivoting; the cold start's polish uses its LU), sets P += D, and stops at a
 *      relative residual <= 1e-13, or earlier (relaxed stop) once the backward
 *      error is below 1e-13 and the forward error estimated from the last step
 *      and the contraction, |D| q / (1 - q), is below CRANE_FORWARD_TOL
 *      max(1, max|P|); at most tuning.max_iter steps (bounded time, worst case
 *      about 24 kflop per iteration + 13.5 kflop: docs/speed.md). The last factored
 *      operator may be reused from the work struct (chord steps; refactored when
 *      it contracts slower than 1e-2, except for a few slow steps at up to 5e-2
 *      off a smooth trajectory, where a noisy estimate moves the operating point;
 *      a step that does not halve the residual is undone and refactored); the
 *      work struct's contents never affect correctness, every iterate is checked;
 *   3. accept the solution exactly as crane_ctrl/hinf.py judge does:
 *      finite, positive definite (Cholesky), backward error
 *      ||R||_F / (||Q||_F + 2 ||A||_F ||P||_F + ||S||_F ||P||_F^2) < 1e-12,
 *      A - S P Hurwitz with margin
 *      sigma = 1e-8 (||A||_F + sqrt(||S||_F ||Q||_F));
 *   4. K = (1/r) B'P (Eq 48) and u = u_ff - K (xhat - x_d).
 *
 * Hurwitz test (no eigen solver): first the Lyapunov certificate
 * W = Q + P S P - R - 2 sigma P: (Ac + sigma I)'P + P (Ac + sigma I) = -W holds
 * exactly, so P > 0 and W > 0 (Cholesky) prove max Re eig(A - S P) < -sigma.
 * When W is not positive definite (inconclusive), Lyapunov's theorem decides:
 * Ac + sigma I is Hurwitz iff (Ac + sigma I)'X + X (Ac + sigma I) = -I has a
 * positive definite solution X (a 21x21 solve and a Cholesky on X).
 *
 * Cold start: Newton-Kleinman needs a stabilising P to start from. Either
 * pass the P of `solve_hinf_are` (Python; crane_ctrl/cbackend.py does this at
 * the first sample), or call crane_hinf_cold_start(), which computes it in C
 * with the matrix sign function of the 12x12 Hamiltonian and Newton polish
 * (up to CRANE_COLD_POLISH_ITER iterations). In the double build the polish is
 * iterative refinement on an exact residual: R(P) and S in double-double
 * arithmetic (error-free sums and products, rounded once), Newton corrections
 * in double, until a correction is below CRANE_NEWTON_TOL max|P|; P is then
 * the solution of the CARE of the given A, B, Q, L, r, rho to about eps
 * whenever its condition number is well below 1/eps (docs/controller.md). The
 * float32 build (and a double build with x87 excess precision,
 * FLT_EVAL_METHOD 2) keeps the rounded residual and stops at the rounding level
 * CRANE_REFINE_FLOOR.
 *
 * Conventions: all arrays are crane_real (double; float in the CRANE_FLOAT32
 * build), dense, matrices COLUMN-MAJOR
 * (element (i, j) of an n-row matrix is M[i + n*j]). SI units.
 *   x (xhat, x_d)  6: [x_R m, xdot_R m/s, y_R m (up), ydot_R m/s, theta rad, thetadot rad/s]
 *   u (u_prev, u_ff, u) 2: [F1 N (on the cart along x), F2 N (along y)]
 *   p  4: [M kg (cart), m kg (payload), L3 m (link), g m/s^2]
 *   A 6x6 (36), B 6x2 (12), Q 6x6 (36), L 6xnL (6*nL, up to 36),
 *   P 6x6 (36, symmetric), K 2x6 (12, K[i + 2*j] = K_ij).
 *
 * Memory: no heap allocation, no global or static mutable state. All scratch
 * lives in a caller-owned crane_hinf_work (sizeof about 10 KB, see
 * crane_hinf_work_size()), so two controllers with two work structs can run
 * interleaved or in separate threads. Stack use (locals only, no
 * recursion): about 2-2.5 KB for crane_hinf_step / crane_hinf_riccati (6x6 and
 * 21-vector temporaries; docs/c-library.md), about 3 KB for crane_hinf_cold_start
 * (12x6 least-squares blocks); the 21x21 and 12x12 systems live in the work struct.
 *
 * CPU clones: on x86-64 with GCC >= 6 and an ELF loader, the warm step is compiled
 * twice, for AVX2 and for the baseline, and the loader picks one by the CPU (ifunc).
 * AVX2 without FMA: both give bit for bit the same results. Clang and other compilers
 * build the baseline (clang refuses target_clones together with flatten).
 * -DCRANE_NO_CLONES builds the baseline only (valgrind 3.19 does not decode every
 * AVX instruction of the clone).
 *
 * Failure: every entry point returns a crane_status. On anything but
 * CRANE_OK the caller's output arrays (u, K, P) are left untouched - no NaN
 * is ever written into u; only the diagnostic `info` (if non-NULL) is set.
 */
#ifndef CRANE_HINF_H
#define CRANE_HINF_H

#include <stddef.h>

#include "crane_real.h"
#include "crane_version.h"

#ifdef __cplusplus
extern "C" {
#endif

/* crane_real: double, or float in the CRANE_FLOAT32 build (crane_real.h); the float
 * build's own tolerances are below (measured accuracy and limits: docs/c-library.md). */

#define CRANE_NX 6
#define CRANE_NU 2
#define CRANE_NP 4
#define CRANE_NSYM 21            /* n (n + 1) / 2 symmetric unknowns, n = 6 */
#define CRANE_NEWTON_MAX_ITER 8  /* default iteration cap (hinf.NEWTON_MAX_ITER, loop.max_iter) */
#define CRANE_MAX_ITER_LIMIT 100 /* largest accepted tuning.max_iter (CRANE_BAD_INPUT above) */
#define CRANE_INPUT_MAX 1e6      /* documented input range: |xhat_i|, |x_d_i|, |u_prev_i|, |u_ff_i|
                                    <= CRANE_INPUT_MAX (SI units) and 0 < p_i <= CRANE_INPUT_MAX;
                                    CRANE_BAD_INPUT outside it */
#ifndef CRANE_FLOAT32
#define CRANE_NEWTON_TOL 1e-13   /* default step tolerance (hinf.newton_kleinman) */
#define CRANE_NEWTON_STOP 1e-13  /* relative residual that ends the iteration (fast.NEWTON_STOP) */
#define CRANE_RESIDUAL_TOL 1e-9  /* hinf.RESIDUAL_TOL: Newton's stop rule at the cap */
#define CRANE_BACKWARD_TOL 1e-12 /* hinf.BACKWARD_TOL: acceptance */
#define CRANE_FORWARD_TOL 1e-11  /* warm step's relaxed stop: estimated forward error of P
                                    relative to max(1, max|P|) (see crane_hinf_step) */
#define CRANE_HURWITZ_REL_MARGIN 1e-8 /* hinf.HURWITZ_REL_MARGIN: acceptance */
#define CRANE_REFINE_FLOOR 1e-14 /* hinf.REFINE_FLOOR: the cold polish stops at this
                                    backward error (rounding level) */
#define CRANE_SYMMETRY_TOL 1e-12 /* Q symmetric to this, relative to max(1, max|Q|) */
#define CRANE_SIGN_TOL 1e-10     /* cold start: sign-function iteration converged */
#define CRANE_REAL_MIN 2.2250738585072014e-308 /* DBL_MIN: floor of a norm denominator */
#else
/* single precision (eps = 1.2e-7): the same rules, scaled to its rounding level */
#define CRANE_NEWTON_TOL 1e-6f
#define CRANE_NEWTON_STOP 1e-6f
#define CRANE_RESIDUAL_TOL 1e-3f
#define CRANE_BACKWARD_TOL 1e-5f
#define CRANE_FORWARD_TOL 1e-4f
#define CRANE_HURWITZ_REL_MARGIN 1e-5f
#define CRANE_REFINE_FLOOR 1e-7f
#define CRANE_SYMMETRY_TOL 1e-6f
#define CRANE_SIGN_TOL 1e-4f
#define CRANE_REAL_MIN 1.17549435e-38f /* FLT_MIN */
#endif
#define CRANE_COLD_POLISH_ITER 50 /* Newton polish cap of crane_hinf_cold_start */
typedef enum {
    CRANE_OK = 0,            /* converged; solution passed every check */
    CRANE_NOT_CONVERGED = 1, /* no convergence: iteration cap hit while the iteration no longer
                                contracted (e.g. rho below the bound), or a singular /
                                non-finite Newton step */
    CRANE_NO_SOLUTION = 2,   /* converged P failed a check: not PD, backward error, not Hurwitz */
    CRANE_BAD_INPUT = 3,     /* NULL pointer, non-finite entry, input outside the documented range,
                                r/rho/p <= 0, bad nL or max_iter, Q not symmetric */
    CRANE_BUDGET_EXHAUSTED = 4 /* the iteration cap (tuning.max_iter) was reached before the stop
                                  rule while the last step still contracted (halved the
                                  residual), and the last iterate does not pass acceptance:
                                  outputs untouched; the caller holds the last gain (counted) */
} crane_status;

/* Controller weights (paper Eq 49). Fill every field; zero max_iter / tol
 * select the defaults above. */
typedef struct {
    crane_real Q[36];   /* 6x6 symmetric PSD state weight, column-major */
    crane_real L[36];   /* 6 x nL disturbance input matrix, column-major (first 6*nL used) */
    crane_real r;       /* input weight, > 0 */
    crane_real rho;     /* disturbance attenuation level, > 0 */
    crane_real tol;     /* Newton step tolerance (relative to max(1, max|P|)); <= 0: default */
    int nL;         /* columns of L, 1..6 */
    int max_iter;   /* hard cap on Newton/chord iterations per call, 1..CRANE_MAX_ITER_LIMIT;
                       <= 0: CRANE_NEWTON_MAX_ITER (Python: LoopConfig.max_iter) */
} crane_hinf_tuning;

/* Diagnostics of one call: every field is written on every return whenever
 * info != NULL (on CRANE_BAD_INPUT: A, B, residual, step, backward_error and
 * margin NaN, iterations 0, failed_check 7). */
typedef struct {
    crane_real A[36];       /* linearisation at (xhat, u_prev), 6x6 column-major */
    crane_real B[12];       /* 6x2 column-major */
    crane_real residual;    /* relative residual of the last iterate (hinf.relative_residual) */
    crane_real step;        /* max |P_new - P| of the last Newton step */
    int iterations;     /* Newton iterations run */
    int failed_check;   /* 0 none, 1 not finite, 2 not PD, 3 backward error, 4 not Hurwitz,
                           5 singular Lyapunov system, 6 iteration cap, 7 bad input */
    crane_real backward_error; /* acceptance measure of the last iterate (hinf.backward_error);
                              NaN if not reached */
    crane_real margin;      /* Hurwitz margin sigma it was held to (hinf.hurwitz_margin) */
} crane_hinf_info;

/* Scratch space, owned by the caller (one per controller). Any content is
 * safe: stale (another problem's), garbage or NaN-filled contents never change
 * a result beyond round-off and never cause a failure a fresh struct would not
 * have. Three kinds of state are read before they are written, each behind a tag:
 * - the last Newton operator (chord steps): its tag, its pivot indices
 *   (range-checked), its debt (slow steps; NaN or out of range: refactored) and
 *   its factors or inverse, whose every step is tested (a
 *   non-finite chord step, or one larger than max(1, max|P|), is replaced by a
 *   Newton step before P changes; a non-contracting one is undone), so garbage
 *   costs at most one iteration of the max_iter budget;
 * - crane_hinf_step's warm-start history (P_in, P_in2, P_out): used only while
 *   P_warm equals P_out bit for bit, and an extrapolation only if it moves P_warm
 *   by at most 1 % of max(1, max|P_warm|); it only chooses the first iterate;
 * - the last valid tuning and its (1/rho^2) L L': used only if the tuning passed
 *   equals the stored one bit for bit (a stale struct's L L' is that tuning's).
 * No initialisation is needed (crane_hinf_cold_start writes the tags before it
 * reads them); memcheck reports the tag compares of a never-written struct in
 * crane_hinf_step / crane_hinf_riccati as reads of uninitialised memory, so zero
 * it once (memset) when running those first under valgrind. */
typedef struct {
    crane_real M[24 * 24];      /* 21x21 Lyapunov system / 12x12 sign-function matrix */
    crane_real Z[12 * 12];      /* sign-function iterate */
    crane_real rhs[24];
    crane_real dinv[24];        /* reciprocal pivots of the factored 21x21 system */
    int piv[24];
    crane_real A[36], B[12], S[36], P[36], Pn[36], Ac[36], T1[36], T2[36];
    /* crane_hinf_step's warm start (read only while `chain` holds its tag and P_warm
       equals P_out bit for bit): the P returned by the last accepted step (P_out) and
       by the two before it (P_in, P_in2), the number of such steps in a row (up to 3)
       and the start rule of the next step (0 P_warm, 1 linear, 2 quadratic
       extrapolation), with the largest offset it may apply (1 % of max(1, max|P_out|)),
       and whether P_out was nearer the linear extrapolation than P_warm (1: smooth) */
    crane_real P_in[36], P_in2[36], P_out[36], chain, extrap_bound;
    int chain_len, extrapolate, smooth;
    /* the last tuning found valid, bit for bit, its (1/rho^2) L L' and ||Q||_F (read
       only while tuning_tag holds its tag): a call with the same tuning skips them */
    crane_hinf_tuning tuning_key;
    crane_real LLt[36], Q_norm, tuning_tag;
    /* slow chord steps taken with the stored operator since it was factored (read
       only while Z[0] holds the operator's tag; garbage or NaN: it is refactored) */
    crane_real chord_debt;
} crane_hinf_work;

/* sizeof(crane_hinf_work), for callers (e.g. ctypes) that allocate it opaquely. */
CRANE_API size_t crane_hinf_work_size(void);

/*
 * One control sample.
 *   xhat[6]    state estimate x(k) (linearisation point x*)
 *   u_prev[2]  previous input u(k-1) (linearisation point u*), N
 *   x_d[6]     reference state x_d(k)
 *   u_ff[2]    feedforward input u_ff(k), N
 *   p[4]       model parameters [M, m, L3, g], all > 0
 *   tuning     Q, L, r, rho, iteration cap, tolerance
 *   P_warm[36] previous sample's P (6x6 symmetric, stabilising), the Newton start
 *   u[2]       out: u = u_ff - K (xhat - x_d), N          (only written on CRANE_OK)
 *   K[12]      out: K = (1/r) B'P, 2x6 column-major      (only written on CRANE_OK)
 *   P[36]      out: the validated Riccati solution      (only written on CRANE_OK)
 *   info       out, may be NULL: diagnostics (always written)
 *   work       scratch, not NULL
 * P may alias P_warm (update in place). Returns a crane_status.
 */
CRANE_API crane_status crane_hinf_step(const crane_real xhat[6], const crane_real u_prev[2],
                                       const crane_real x_d[6], const crane_real u_ff[2], const crane_real p[4],
                                       const crane_hinf_tuning *tuning, const crane_real P_warm[36],
                                       crane_real u[2], crane_real K[12], crane_real P[36],
                                       crane_hinf_info *info, crane_hinf_work *work);

/*
 * The arguments of crane_hinf_step as one block, for callers whose cost per call
 * grows with the number of arguments (Python's ctypes marshals each of the 12
 * pointers separately; crane_ctrl/cbackend.py binds one block per controller,
 * fills it once and then passes one pointer). Fields are the crane_hinf_step
 * arguments of the same names, with the same rules (NULL info allowed, P may
 * alias P_warm); the pointed-to arrays are read and written at each call, so a
 * block can stay bound to buffers that change between calls. Layout exported
 * through crane_abi.h.
 */
typedef struct {
    const crane_real *xhat;    /* [6] */
    const crane_real *u_prev;  /* [2] */
    const crane_real *x_d;     /* [6] */
    const crane_real *u_ff;    /* [2] */
    const crane_real *p;       /* [4] */
    const crane_hinf_tuning *tuning;
    const crane_real *P_warm;  /* [36] */
    crane_real *u;             /* [2] out */
    crane_real *K;             /* [12] out */
    crane_real *P;             /* [36] out */
    crane_hinf_info *info;     /* out, may be NULL */
    crane_hinf_work *work;
} crane_hinf_block;

/*
 * crane_hinf_step(b->xhat, b->u_prev, ..., b->work): the same call (a thin
 * wrapper, bitwise the same results), with its arguments from one block.
 * CRANE_BAD_INPUT if b is NULL (nothing written).
 */
CRANE_API crane_status crane_hinf_step_block(const crane_hinf_block *b);

/*
 * The Riccati part alone, for given A (6x6) and B (6x2): Newton-Kleinman
 * from P_warm plus all checks. Writes P[36] and K[12] only on CRANE_OK
 * (P may alias P_warm; K may be NULL). info (may be NULL) gets residual,
 * step, iterations, failed_check; its A and B are copied from the arguments.
 */
CRANE_API crane_status crane_hinf_riccati(const crane_real A[36], const crane_real B[12],
                                          const crane_hinf_tuning *tuning, const crane_real P_warm[36],
                                          crane_real P[36], crane_real K[12], crane_hinf_info *info,
                                          crane_hinf_work *work);

/*
 * Cold start without a previous P: matrix sign function of the Hamiltonian
 * H = [A, -S; -Q, -A'] (determinant-scaled Newton iteration, at most 100
 * steps), P from the stable invariant subspace, then Newton-Kleinman polish
 * and the same checks as crane_hinf_riccati. Writes P[36] (and K[12] if not
 * NULL) only on CRANE_OK. CRANE_NO_SOLUTION also covers a Hamiltonian with
 * eigenvalues on the imaginary axis (e.g. rho below the feasible bound).
 */
CRANE_API crane_status crane_hinf_cold_start(const crane_real A[36], const crane_real B[12],
                                             const crane_hinf_tuning *tuning, crane_real P[36],
                                             crane_real K[12], crane_hinf_info *info,
                                             crane_hinf_work *work);

/*
 * Linearisation only (the generated crane_linearize with checks):
 * A[36], B[12] out (written only on CRANE_OK; CRANE_BAD_INPUT for
 * non-finite inputs or outputs, or p <= 0).
 */
CRANE_API crane_status crane_hinf_linearize(const crane_real x[6], const crane_real u[2], const crane_real p[4],
                                            crane_real A[36], crane_real B[12]);

/* Short English name of a status ("ok", "not converged", ...). */
CRANE_API const char *crane_status_name(crane_status status);

/* Short English name of crane_hinf_info.failed_check (0 "none", 1 "not finite",
 * 2 "P not positive definite", ...); "unknown check" outside 0..7. */
CRANE_API const char *crane_check_name(int failed_check);

#ifdef __cplusplus
}
#endif

#endif /* CRANE_HINF_H */
