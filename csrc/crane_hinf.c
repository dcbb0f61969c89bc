/*
 * crane_hinf.c: the H-infinity control step (see crane_hinf.h). Hand-written
 * C99; the model (crane_linearize) comes from generated/c/crane_model.c.
 * Same math as crane_ctrl/hinf.py (newton_kleinman, check_solution).
 */
#include "crane_hinf.h"

#include <float.h>
#include <math.h>
#include <string.h>

#include "crane_precision.h" /* R_FABS, ...; before crane_model.h: casadi_real */
#include "crane_model.h"

/* The warm step (step_body) compiled twice on x86-64 with GCC >= 6 and an ELF loader
 * (ifunc): for AVX2 and for the baseline, chosen once at load time by the CPU;
 * everything it calls in this file is inlined into it (flatten). AVX2 without FMA:
 * every operation and its order are the same, so both give bit for bit the same
 * results (tests/test_step_internals.py builds both); only the vector width differs
 * (s1_right: 1.11 -> 0.90 us a step, docs/speed.md). -DCRANE_NO_CLONES builds the
 * baseline only, as do other compilers: clang refuses target_clones with flatten, and
 * without flatten the clone would call the baseline's helpers. */
#if !defined(CRANE_NO_CLONES) && defined(__x86_64__) && defined(__ELF__) && \
    defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 6
#define CRANE_CLONES __attribute__((target_clones("avx2", "default"), flatten))
#else
#define CRANE_CLONES
#endif

#define N 6
#define NS CRANE_NSYM

/* Position of (i, j), i >= j, among the lower-triangle unknowns, column by
 * column (the order of hinf._duplication); symmetric, so (j, i) too. */
static const int SIDX[36] = {
    0, 1, 2, 3, 4, 5,
    1, 6, 7, 8, 9, 10,
    2, 7, 11, 12, 13, 14,
    3, 8, 12, 15, 16, 17,
    4, 9, 13, 16, 18, 19,
    5, 10, 14, 17, 19, 20,
};

size_t crane_hinf_work_size(void) { return sizeof(crane_hinf_work); }

/* Operation counts for the benchmarks' analysis builds (benchmarks/step_cap.c,
 * -DCRANE_OP_COUNTS): 21x21 factorisations, 21x21 solves, residual evaluations.
 * Compiled out of the library. */
#ifdef CRANE_OP_COUNTS
extern long crane_op_counts[3];
long crane_op_counts[3];
#define COUNT_OP(i) (++crane_op_counts[i])
#else
#define COUNT_OP(i) ((void)0)
#endif

const char *crane_status_name(crane_status status)
{
    switch (status) {
    case CRANE_OK: return "ok";
    case CRANE_NOT_CONVERGED: return "not converged";
    case CRANE_NO_SOLUTION: return "no solution";
    case CRANE_BAD_INPUT: return "bad input";
    case CRANE_BUDGET_EXHAUSTED: return "budget exhausted";
    }
    return "unknown status";
}

const char *crane_check_name(int failed_check)
{
    switch (failed_check) { /* the names of hinf.judge where it has the same check */
    case 0: return "none";
    case 1: return "not finite";
    case 2: return "P not positive definite";
    case 3: return "backward error too large";
    case 4: return "A - S P not Hurwitz";
    case 5: return "singular Lyapunov system";
    case 6: return "iteration cap";
    case 7: return "bad input";
    }
    return "unknown check";
}

/* The largest finite crane_real: |x| <= it is false for inf and NaN. */
#ifdef CRANE_FLOAT32
#define R_FINITE_MAX FLT_MAX
#else
#define R_FINITE_MAX DBL_MAX
#endif

/* 1 if every v[i] is finite: one comparison per entry, combined with &, so no
 * chain of dependent additions (valid without -ffast-math, which this library must
 * not be built with). */
static int all_finite(const crane_real *v, int n)
{
    int i, ok = 1;
    for (i = 0; i < n; ++i) ok &= R_FABS(v[i]) <= R_FINITE_MAX;
    return ok;
}

/* 1 if a and b hold the same n bytes: memcmp without libc's string functions (the
 * library calls only <math.h>, memcpy and memset), as an OR of the words' XORs */
static int same_bytes(const void *a, const void *b, size_t n)
{
    const unsigned char *p = (const unsigned char *)a, *q = (const unsigned char *)b;
    unsigned long long x, y, diff = 0;
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
        memcpy(&x, p + i, 8);
        memcpy(&y, q + i, 8);
        diff |= x ^ y;
    }
    for (; i < n; ++i) diff |= (unsigned long long)(p[i] ^ q[i]);
    return diff == 0;
}

/* frob(v, 36) and max_abs(v, 36) in one pass: the same sums, and the same maximum
 * (four partial maxima, each ignoring NaN as max_abs does) */
static crane_real frob_max36(const crane_real *v, crane_real *mx)
{
    crane_real s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, m0 = 0.0, m1 = 0.0, m2 = 0.0, m3 = 0.0;
    int i;
    for (i = 0; i < 36; i += 4) {
        const crane_real a0 = R_FABS(v[i]), a1 = R_FABS(v[i + 1]);
        const crane_real a2 = R_FABS(v[i + 2]), a3 = R_FABS(v[i + 3]);
        s0 += v[i] * v[i];
        s1 += v[i + 1] * v[i + 1];
        s2 += v[i + 2] * v[i + 2];
        s3 += v[i + 3] * v[i + 3];
        m0 = a0 > m0 ? a0 : m0;
        m1 = a1 > m1 ? a1 : m1;
        m2 = a2 > m2 ? a2 : m2;
        m3 = a3 > m3 ? a3 : m3;
    }
    m0 = m1 > m0 ? m1 : m0;
    m2 = m3 > m2 ? m3 : m2;
    *mx = m2 > m0 ? m2 : m0;
    return R_SQRT((s0 + s1) + (s2 + s3));
}

static crane_real max_abs(const crane_real *v, int n)
{
    crane_real m = 0.0;
    int i;
    for (i = 0; i < n; ++i) {
        crane_real a = R_FABS(v[i]);
        if (a > m) m = a;
    }
    return m;
}

/* Frobenius norm; n a multiple of 4 (36 here): four accumulators, so the sum is
 * not one serial chain of dependent adds. */
static crane_real frob(const crane_real *v, int n)
{
    crane_real s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i;
    for (i = 0; i < n; i += 4) {
        s0 += v[i] * v[i];
        s1 += v[i + 1] * v[i + 1];
        s2 += v[i + 2] * v[i + 2];
        s3 += v[i + 3] * v[i + 3];
    }
    return R_SQRT((s0 + s1) + (s2 + s3));
}

/* C = A B for 6x6 column-major matrices (C must not alias A or B). Column
 * by column, C(:,j) = sum_k A(:,k) B(k,j) in six register accumulators: the
 * same summation order as the textbook triple loop, without its strided
 * loads or store-reload chains. With skip_zeros, zero entries of B are
 * skipped: the crane's A has 9 and S = (2/r) B B' - L L'/rho^2 (L = I) 12
 * nonzeros of 36, so P A and P S cost a quarter and a third of a dense product
 * (docs/speed.md); for a dense B the test costs more than it saves. For finite A
 * the result is bitwise the same as without the skip (c + a * 0 = c; the callers
 * check finiteness first). */
static void mul66(const crane_real *A, const crane_real *B, crane_real *C, int skip_zeros)
{
    int j, k;
    for (j = 0; j < N; ++j) {
        crane_real c0 = 0.0, c1 = 0.0, c2 = 0.0, c3 = 0.0, c4 = 0.0, c5 = 0.0;
        for (k = 0; k < N; ++k) {
            const crane_real b = B[k + N * j];
            const crane_real *a = A + N * k;
            if (skip_zeros && b == 0.0) continue;
            c0 += a[0] * b;
            c1 += a[1] * b;
            c2 += a[2] * b;
            c3 += a[3] * b;
            c4 += a[4] * b;
            c5 += a[5] * b;
        }
        C[N * j] = c0;
        C[N * j + 1] = c1;
        C[N * j + 2] = c2;
        C[N * j + 3] = c3;
        C[N * j + 4] = c4;
        C[N * j + 5] = c5;
    }
}

/* In-place LU with partial pivoting of the n x n column-major M (leading
 * dimension n). Returns 0, or 1 on a zero / non-finite pivot. */
static int lu_factor(crane_real *M, int n, int *piv)
{
    int i, j, k;
    for (k = 0; k < n; ++k) {
        int p = k;
        crane_real best = R_FABS(M[k + n * k]);
        for (i = k + 1; i < n; ++i) {
            crane_real a = R_FABS(M[i + n * k]);
            if (a > best) { best = a; p = i; }
        }
        piv[k] = p;
        if (!(best > 0.0) || !isfinite(best)) return 1;
        if (p != k) {
            for (j = 0; j < n; ++j) {
                crane_real t = M[k + n * j];
                M[k + n * j] = M[p + n * j];
                M[p + n * j] = t;
            }
        }
        for (i = k + 1; i < n; ++i) M[i + n * k] /= M[k + n * k];
        for (j = k + 1; j < n; ++j) {
            crane_real mkj = M[k + n * j];
            if (mkj != 0.0) {
                for (i = k + 1; i < n; ++i) M[i + n * j] -= M[i + n * k] * mkj;
            }
        }
    }
    return 0;
}

static void lu_solve(const crane_real *M, int n, const int *piv, crane_real *b)
{
    int i, k;
    for (k = 0; k < n; ++k) {
        if (piv[k] != k) {
            crane_real t = b[k];
            b[k] = b[piv[k]];
            b[piv[k]] = t;
        }
    }
    for (k = 0; k < n; ++k) {
        for (i = k + 1; i < n; ++i) b[i] -= M[i + n * k] * b[k];
    }
    for (k = n - 1; k >= 0; --k) {
        b[k] /= M[k + n * k];
        for (i = 0; i < k; ++i) b[i] -= M[i + n * k] * b[k];
    }
}

/* Unrolling hint for the short inner loops (GCC >= 8 and clang know it; -O2
 * does not unroll them otherwise); a no-op elsewhere. */
#if (defined(__GNUC__) && __GNUC__ >= 8) || defined(__clang__)
#define UNROLL4 _Pragma("GCC unroll 4")
#else
#define UNROLL4
#endif

/* lu_factor / lu_solve for the 21x21 Lyapunov system with the size known at
 * compile time (unrolled / vectorised inner loops). The reciprocals of the
 * pivots go to dinv: the solves multiply instead of divide (a division's
 * latency on the back-substitution's critical path was its largest cost). */
static int lu_factor_ns(crane_real *M, int *piv, crane_real *dinv)
{
    int i, j, k;
    for (k = 0; k < NS; ++k) {
        int p = k;
        crane_real best = R_FABS(M[k + NS * k]), inv;
        for (i = k + 1; i < NS; ++i) {
            crane_real a = R_FABS(M[i + NS * k]);
            if (a > best) { best = a; p = i; }
        }
        piv[k] = p;
        if (!(best > 0.0) || !isfinite(best)) return 1;
        if (p != k) {
            for (j = 0; j < NS; ++j) {
                crane_real t = M[k + NS * j];
                M[k + NS * j] = M[p + NS * j];
                M[p + NS * j] = t;
            }
        }
        inv = 1.0 / M[k + NS * k];
        dinv[k] = inv;
        for (i = k + 1; i < NS; ++i) M[i + NS * k] *= inv;
        for (j = k + 1; j < NS; ++j) {
            const crane_real mkj = M[k + NS * j];
            /* distinct columns of M: restrict spares the vectoriser's run-time
             * overlap test (one per column, a third of the factorisation's
             * instructions at these lengths) */
            crane_real *restrict col = M + NS * j;
            const crane_real *restrict lk = M + NS * k;
            UNROLL4
            for (i = k + 1; i < NS; ++i) col[i] -= lk[i] * mkj;
        }
    }
    return 0;
}

static void lu_solve_ns(const crane_real *restrict M, const int *restrict piv,
                        const crane_real *restrict dinv, crane_real *restrict b)
{
    int i, k;
    for (k = 0; k < NS; ++k) {
        if (piv[k] != k) {
            crane_real t = b[k];
            b[k] = b[piv[k]];
            b[piv[k]] = t;
        }
    }
    for (k = 0; k < NS; ++k) {
        const crane_real bk = b[k];
        UNROLL4
        for (i = k + 1; i < NS; ++i) b[i] -= M[i + NS * k] * bk;
    }
    for (k = NS - 1; k >= 0; --k) {
        crane_real bk = b[k] * dinv[k];
        b[k] = bk;
        UNROLL4
        for (i = 0; i < k; ++i) b[i] -= M[i + NS * k] * bk;
    }
}

static void swap_rows_ns(crane_real *T, int a, int b)
{
    int j;
    for (j = 0; j < NS; ++j) {
        crane_real t = T[NS * a + j];
        T[NS * a + j] = T[NS * b + j];
        T[NS * b + j] = t;
    }
}

/* the row of the largest |col[i]|, i = k .. NS - 1, at stride `stride` (first on ties) */
static int pivot_ns(const crane_real *col, int stride, int k, crane_real *best_out)
{
    int i, p = k;
    crane_real best = R_FABS(col[stride * k]);
    for (i = k + 1; i < NS; ++i) { /* branch-free: the pivot rows are data-dependent */
        const crane_real a = R_FABS(col[stride * i]);
        p = a > best ? i : p;
        best = a > best ? a : best;
    }
    *best_out = best;
    return p;
}

/* row k of T divided by its pivot, with the pivot's own entry set to 1 / pivot (the
 * in-place Gauss-Jordan convention), into T and into the copy pr */
static void scale_row_ns(crane_real *T, int k, crane_real *pr)
{
    crane_real *rk = T + NS * k;
    const crane_real inv = 1.0 / rk[k];
    int j;
    rk[k] = 1.0;
    for (j = 0; j < NS; ++j) rk[j] *= inv;
    crane_copy_real(pr, rk, NS);
}

/* row r of T eliminated by the scaled pivot row pr of step k (f = the row's entry k):
 * r - f pr, and entry k = 0 - f pr[k]. The entry is written after the row's update
 * (which computes garbage there): written before, a scalar store under the update's
 * vector loads stalls the store forwarding. */
static void eliminate_ns(crane_real *r, crane_real f, const crane_real *pr, int k)
{
    int j;
    for (j = 0; j < NS; ++j) r[j] -= f * pr[j];
    r[k] = 0.0 - f * pr[k];
}

/* The explicit inverse of the 21x21 column-major M, in place, by Gauss-Jordan
 * elimination with partial pivoting on M' (the buffer read row-major is M', and
 * inv(M') read row-major is inv(M) column-major), so that every elimination runs
 * over a contiguous row. The warm steps' operator: a solve is then one 21x21
 * matrix-vector product whose 21 sums are independent (inv_apply_ns), against
 * the two triangular substitutions of an LU, each a chain of 21 dependent steps;
 * the inverse costs about 1.5 LU factorisations (docs/speed.md). Returns 0, or 1
 * on a zero / non-finite pivot; the row exchanges go to perm (inv_apply_ns). */
static int gj_inverse_ns(crane_real *T, int *perm)
{
    crane_real pr1[NS], pr2[NS], c[NS], best;
    int i, j, k, p;
    /* Two pivot steps k, k + 1 per sweep over the rows: each row is loaded and stored
     * once for both (the elimination is bound by its loads and stores). Every entry
     * sees the same operations in the same order as in two sweeps: the same result,
     * bit for bit, and the same pivots. */
    for (k = 0; k + 1 < NS; k += 2) {
        p = pivot_ns(T + k, NS, k, &best);
        perm[k] = p;
        if (!(best > 0.0) || !isfinite(best)) return 1;
        if (p != k) swap_rows_ns(T, k, p);
        scale_row_ns(T, k, pr1);
        /* column k + 1 after step k (rows k + 1 ...): the pivot of step k + 1 */
        for (i = k + 1; i < NS; ++i) {
            const crane_real f1 = T[NS * i + k];
            c[i] = f1 == 0.0 ? T[NS * i + k + 1] : T[NS * i + k + 1] - f1 * pr1[k + 1];
        }
        p = pivot_ns(c, 1, k + 1, &best);
        perm[k + 1] = p;
        if (!(best > 0.0) || !isfinite(best)) return 1;
        if (p != k + 1) swap_rows_ns(T, k + 1, p); /* rows before step k: it is row-local */
        {
            crane_real *r = T + NS * (k + 1);
            if (r[k] != 0.0) eliminate_ns(r, r[k], pr1, k);
        }
        scale_row_ns(T, k + 1, pr2);
        if (pr1[k + 1] != 0.0) eliminate_ns(T + NS * k, pr1[k + 1], pr2, k + 1);
        for (i = 0; i < NS; ++i) {
            crane_real *ri = T + NS * i;
            const crane_real f1 = ri[k];
            crane_real f2;
            if (i == k || i == k + 1) continue;
            f2 = f1 == 0.0 ? ri[k + 1] : ri[k + 1] - f1 * pr1[k + 1];
            if (f1 != 0.0 && f2 != 0.0) {
                for (j = 0; j < NS; ++j) ri[j] = (ri[j] - f1 * pr1[j]) - f2 * pr2[j];
                ri[k] = (0.0 - f1 * pr1[k]) - f2 * pr2[k];
                ri[k + 1] = 0.0 - f2 * pr2[k + 1];
            } else if (f1 != 0.0) {
                eliminate_ns(ri, f1, pr1, k);
            } else if (f2 != 0.0) {
                eliminate_ns(ri, f2, pr2, k + 1);
            }
        }
    }
    if (k < NS) { /* NS odd: the last step alone */
        p = pivot_ns(T + k, NS, k, &best);
        perm[k] = p;
        if (!(best > 0.0) || !isfinite(best)) return 1;
        if (p != k) swap_rows_ns(T, k, p);
        scale_row_ns(T, k, pr1);
        for (i = 0; i < k; ++i) {
            crane_real *ri = T + NS * i;
            if (ri[k] != 0.0) eliminate_ns(ri, ri[k], pr1, k);
        }
    }
    /* The row exchanges are not undone here (as column exchanges of T, 441 strided
     * swaps): inv_apply_ns applies them to each solution instead, exactly. */
    return 0;
}

/* x = inv(M) b from gj_inverse_ns's Z and row exchanges perm: inv(M) = Q' Z with Z
 * the buffer read column-major and Q' = S_0 S_1 ... S_20 (S_k exchanges entries k and
 * perm[k]), so x = Z b as 21 column axpys, then the exchanges from k = 20 down: the
 * same sums as with the exchanges undone in the matrix. */
static void inv_apply_ns(const crane_real *restrict Mi, const int *restrict perm,
                         const crane_real *restrict b, crane_real *restrict x)
{
    int i, c, k;
    for (i = 0; i < NS; ++i) x[i] = 0.0;
    for (c = 0; c < NS; ++c) {
        const crane_real bc = b[c];
        const crane_real *restrict col = Mi + NS * c;
        for (i = 0; i < NS; ++i) x[i] += col[i] * bc;
    }
    for (k = NS - 1; k >= 0; --k) {
        const crane_real t = x[k];
        x[k] = x[perm[k]];
        x[perm[k]] = t;
    }
}

/* The two forms of a factored Lyapunov operator in w->M: the LU (w->piv, w->dinv)
 * for the cold polish and the Hurwitz test, where the iterative refinement near the
 * feasibility bound (condition numbers to 1e8) wants the LU's backward stability;
 * the explicit inverse for the warm steps, whose solves it makes about three times
 * faster (a warm step's accuracy comes from its residual, not from the solve). */
enum { LYAP_LU = 0, LYAP_INVERSE = 1 };

/* is_pd of two matrices at once: the two Cholesky factorisations interleaved, so
 * that their chains of square roots and divisions (the test's latency) overlap.
 * Each verdict is is_pd's: the same operations; a failed one continues on d = 1. */
static void is_pd2(const crane_real *P1, const crane_real *P2, int *pd1, int *pd2)
{
    crane_real L1[36], L2[36];
    int i, j, k, ok1 = 1, ok2 = 1;
    for (j = 0; j < N; ++j) {
        crane_real d1 = P1[j + N * j], d2 = P2[j + N * j];
        for (k = 0; k < j; ++k) {
            d1 -= L1[j + N * k] * L1[j + N * k];
            d2 -= L2[j + N * k] * L2[j + N * k];
        }
        if (!(d1 > 0.0) || !isfinite(d1)) { ok1 = 0; d1 = 1.0; }
        if (!(d2 > 0.0) || !isfinite(d2)) { ok2 = 0; d2 = 1.0; }
        d1 = 1.0 / R_SQRT(d1);
        d2 = 1.0 / R_SQRT(d2);
        for (i = j + 1; i < N; ++i) {
            crane_real s1 = P1[i + N * j], s2 = P2[i + N * j];
            for (k = 0; k < j; ++k) {
                s1 -= L1[i + N * k] * L1[j + N * k];
                s2 -= L2[i + N * k] * L2[j + N * k];
            }
            L1[i + N * j] = s1 * d1;
            L2[i + N * j] = s2 * d2;
        }
    }
    *pd1 = ok1;
    *pd2 = ok2;
}

/* Cholesky test of a symmetric 6x6 (lower triangle read). 1 if PD. (Only the
 * acceptance's rare 21x21 Lyapunov fallback tests one matrix alone.) */
static int is_pd(const crane_real *P)
{
    int pd, same;
    is_pd2(P, P, &pd, &same);
    return pd;
}

/* E (I kron Ac' + Ac' kron I) D, the matrix of X -> Ac'X + X Ac on the 21
 * lower-triangle unknowns of symmetric X, into M (21x21, column-major); lyap_factor
 * builds it into w->M and factors it in `form`, returning 0, or 1 if singular. */
static void lyap_operator(const crane_real *Ac, crane_real *M)
{
    int i, j, k, c;
    memset(M, 0, sizeof(crane_real) * NS * NS);
    for (j = 0; j < N; ++j) {
        for (i = j; i < N; ++i) {
            c = SIDX[i + N * j];
            /* (Ac'X)_ij = sum_k Ac_ki X_kj;  (X Ac)_ij = sum_k X_ik Ac_kj */
            for (k = 0; k < N; ++k) {
                M[c + NS * SIDX[k + N * j]] += Ac[k + N * i];
                M[c + NS * SIDX[i + N * k]] += Ac[k + N * j];
            }
        }
    }
}

static int lyap_factor(const crane_real *Ac, crane_hinf_work *w, int form)
{
    COUNT_OP(0);
    lyap_operator(Ac, w->M);
    return form == LYAP_INVERSE ? gj_inverse_ns(w->M, w->piv) : lu_factor_ns(w->M, w->piv, w->dinv);
}

/* X (symmetric, full) from the operator factored in `form` in w->M and R (lower
 * triangle read). */
static void lyap_solve(const crane_real *R, crane_real *X, crane_hinf_work *w, int form)
{
    crane_real b[NS];
    const crane_real *sol = w->rhs;
    int i, j;
    COUNT_OP(1);
    for (j = 0; j < N; ++j) {
        for (i = j; i < N; ++i) w->rhs[SIDX[i + N * j]] = R[i + N * j];
    }
    if (form == LYAP_INVERSE) {
        inv_apply_ns(w->M, w->piv, w->rhs, b);
        sol = b;
    } else {
        lu_solve_ns(w->M, w->piv, w->dinv, w->rhs);
    }
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) X[i + N * j] = sol[SIDX[i + N * j]];
    }
}

/* Solve Ac'X + X Ac = R (R symmetric) for symmetric X, as the 21x21 system
 * E (I kron Ac' + Ac' kron I) D p = E vec(R). Returns 0, or 1 if singular. */
static int lyap_sym(const crane_real *Ac, const crane_real *R, crane_real *X, crane_hinf_work *w)
{
    if (lyap_factor(Ac, w, LYAP_LU)) return 1;
    lyap_solve(R, X, w, LYAP_LU);
    return 0;
}

/* Reuse of the last Newton operator across calls (chord steps, see riccati_core).
 * w->Z[0] holds chord_tag(form) while w->M holds a Newton-Kleinman operator
 * factored in that form (set by riccati_core, cleared by everything else that
 * writes M or Z); a call reuses only its own form (warm steps the inverse, the
 * cold polish the LU). Correctness never depends on it: a chord step is only a
 * cheaper way to propose the next iterate, which is tested like any other; a
 * stale or garbage operator (uninitialised work) only costs an iteration. The
 * pivot indices of either form (the LU's, the inverse's row exchanges) are
 * range-checked before use so that garbage cannot index out of bounds. */
#define CHORD_TAG_LU ((crane_real)1.2345678e+30) /* representable in float and crane_real */
#define CHORD_TAG_INVERSE ((crane_real)2.3456789e+30)
#ifndef CHORD_RATE
/* Slower chord contraction than this: refactor at the next step, unless the
 * operator may still serve (CHORD_DEBT_MAX). Of the rates 1e-2, 2e-2 and 3e-2,
 * 1e-2 gave the fastest median step with the true state in the loop (s1: 1.10
 * against 1.27 and 1.38 us), where a fresh operator serves many samples
 * (2026-12-18, docs/speed.md). */
#define CHORD_RATE 1e-2
#endif
#ifndef CHORD_RATE_AGAIN
/* Once this call has factored an operator of its own, a slower contraction than
 * CHORD_RATE refactors only if it is slower than this or would not reach the stop
 * rule within the iteration budget (chord_will_finish): a second factorisation in
 * one call (0.7 % of the steps with CHORD_RATE alone) is the tail of the step's
 * time (docs/speed.md). */
#define CHORD_RATE_AGAIN 3e-2
#endif
#ifndef CHORD_DEBT_MAX
/* A stored operator (factored at an earlier sample) that contracts slower than
 * CHORD_RATE is kept while it has taken fewer than CHORD_DEBT_MAX slow steps since
 * it was factored (w->chord_debt, counted at the call's start), contracts by
 * CHORD_RATE_STALE and would reach the stop rule within the budget; never along a
 * smooth trajectory (crane_hinf_step's `smooth`), where a slow operator is stale
 * for good and a fresh one serves the next samples. A factorisation costs about ten
 * chord steps (30 k against 2.7 k instructions), and with a noisy estimate in the
 * loop a fresh operator contracts no faster at the next samples than an older one
 * (the first chord step's median rate 0.0095 one sample after a factorisation,
 * 0.009 five samples after): refactoring there bought one iteration at the price of
 * ten. Estimate traces: 0.51 -> 0.34 factorisations a step, own-time p50 3.07 ->
 * 2.10 us; true-state traces unchanged (2026-12-18, docs/speed.md). */
#define CHORD_DEBT_MAX 4
#endif
#ifndef CHORD_RATE_STALE
#define CHORD_RATE_STALE 5e-2 /* the slowest contraction a stored operator is kept at */
#endif
#define CHORD_UNDO 0.5  /* a chord step that does not halve the residual is undone */

/* 1 if chord steps contracting as the last one did (residual / res_prev) are at
 * most q_max and reach NEWTON_STOP within the `left` iterations of the budget:
 * then the operator is kept (CHORD_RATE_AGAIN, CHORD_DEBT_MAX) */
static int chord_will_finish(crane_real residual, crane_real res_prev, int left,
                             crane_real q_max)
{
    const crane_real q = residual / res_prev;
    if (!(q <= q_max)) return 0;
    if (residual <= CRANE_NEWTON_STOP) return 1;
    return R_LOG(CRANE_NEWTON_STOP / residual) / R_LOG(q) <= (crane_real)left;
}

static crane_real chord_tag(int form)
{
    return form == LYAP_INVERSE ? CHORD_TAG_INVERSE : CHORD_TAG_LU;
}

static int chord_ready(const crane_hinf_work *w, int form)
{
    int k;
    if (!(w->Z[0] == chord_tag(form))) return 0;
    for (k = 0; k < NS; ++k) {
        if (w->piv[k] < k || w->piv[k] >= NS) return 0;
    }
    return 1;
}

/* 1 if a chord step D is finite and no larger than max(1, max|P|): a warm
 * correction is a small fraction of P, so a larger one comes from a stale or
 * garbage operator (it is replaced by a Newton step, never applied). */
static int chord_step_sane(const crane_real *D, const crane_real *P)
{
    crane_real pmax = max_abs(P, 36);
    int i, ok = 1;
    if (pmax < 1.0) pmax = 1.0;
    for (i = 0; i < 36; ++i) ok &= R_FABS(D[i]) <= pmax; /* false for NaN */
    return ok;
}

/* ---- the cold polish's residual in double-double arithmetic ----
 * Near the feasibility bound the CARE's condition number reaches 1e7-1e8, and the
 * residual of P computed in double is dominated by the rounding of P A and P S P
 * (about eps (2||A|| ||P|| + ||S|| ||P||^2)): a Newton step on it moves P along the
 * ill-conditioned directions by up to kappa eps. With R computed to ~1e-32 relative
 * (each product and sum an error-free transformation, rounded to double once at the
 * end) the polish is iterative refinement with an exact residual, which converges to
 * P to about eps relative whenever kappa eps < 1 (Higham, Accuracy and Stability of
 * Numerical Algorithms, 2nd ed., Sec. 12.1). Only the cold start uses it; a warm step
 * never does. Double builds only, and only where double arithmetic is evaluated in
 * double (FLT_EVAL_METHOD 0 or 1: x87 excess precision would break the error-free
 * sums); elsewhere, and in the float32 build, the polish keeps its double residual
 * and the rounding-level stop (CRANE_REFINE_FLOOR). */
#if !defined(CRANE_FLOAT32) && defined(FLT_EVAL_METHOD) && (FLT_EVAL_METHOD == 0 || FLT_EVAL_METHOD == 1)
#define CRANE_EXT_RESIDUAL 1

typedef struct {
    double hi, lo; /* value hi + lo, |lo| <= ulp(hi) / 2 */
} ddouble;

/* a + b exactly (Knuth's TwoSum: no assumption on |a| vs |b|) */
static ddouble two_sum(double a, double b)
{
    ddouble r;
    double bb;
    r.hi = a + b;
    bb = r.hi - a;
    r.lo = (a - (r.hi - bb)) + (b - bb);
    return r;
}

/* a + b exactly for |a| >= |b| (Dekker's FastTwoSum) */
static ddouble fast_two_sum(double a, double b)
{
    ddouble r;
    r.hi = a + b;
    r.lo = b - (r.hi - a);
    return r;
}

/* a b exactly: with a hardware FMA its rounding error is fma(a, b, -ab); without one,
 * Dekker's product on Veltkamp halves (no FMA instruction, so the compiler cannot
 * contract these products either) */
static ddouble two_prod(double a, double b)
{
    ddouble r;
    r.hi = a * b;
#if defined(FP_FAST_FMA) || defined(__FP_FAST_FMA)
    r.lo = fma(a, b, -r.hi);
#else
    {
        const double split = 134217729.0; /* 2^27 + 1 */
        double ca = split * a, cb = split * b;
        double ah = ca - (ca - a), al = a - ah, bh = cb - (cb - b), bl = b - bh;
        r.lo = ((ah * bh - r.hi) + ah * bl + al * bh) + al * bl;
    }
#endif
    return r;
}

static ddouble dd_add(ddouble x, ddouble y)
{
    ddouble s = two_sum(x.hi, y.hi), t = two_sum(x.lo, y.lo);
    s = fast_two_sum(s.hi, s.lo + t.hi);
    return fast_two_sum(s.hi, s.lo + t.lo);
}

/* x + a b */
static ddouble dd_fma(ddouble x, double a, double b) { return dd_add(x, two_prod(a, b)); }

/* x + a y */
static ddouble dd_fma_dd(ddouble x, double a, ddouble y)
{
    ddouble p = two_prod(a, y.hi);
    p = fast_two_sum(p.hi, p.lo + a * y.lo);
    return dd_add(x, p);
}

/* x / y, x double-double, y double (one correction of the rounded quotient) */
static ddouble dd_div_d(ddouble x, double y)
{
    double q1 = x.hi / y;
    ddouble p = two_prod(q1, y), r = two_sum(x.hi, -p.hi);
    r.lo += x.lo - p.lo;
    return fast_two_sum(q1, (r.hi + r.lo) / y);
}

/* R = A'P + PA + Q - P (S + S_lo) P for symmetric P, Q, S, S_lo (full storage) in
 * double-double, rounded to double once; R exactly symmetric (lower triangle,
 * mirrored). S_lo is the rounding error of S (riccati_S_dd), |S_lo| <= ulp(S) / 2: its
 * product with P is needed to double precision only. */
static void residual_dd(const double *A, const double *Q, const double *S,
                        const double *S_lo, const double *P, double *R)
{
    ddouble SPj[N]; /* column j of (S + S_lo) P: one column at a time (stack: firmware) */
    int i, j, k;
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            ddouble s = {0.0, 0.0}, l;
            double lo = 0.0;
            for (k = 0; k < N; ++k) {
                s = dd_fma(s, S[i + N * k], P[k + N * j]);
                lo += S_lo[i + N * k] * P[k + N * j];
            }
            l.hi = lo;
            l.lo = 0.0;
            SPj[i] = dd_add(s, l);
        }
        for (i = j; i < N; ++i) {
            ddouble s = {Q[i + N * j], 0.0};
            for (k = 0; k < N; ++k) {
                s = dd_fma(s, P[i + N * k], A[k + N * j]);     /* (PA)_ij */
                s = dd_fma(s, P[j + N * k], A[k + N * i]);     /* (A'P)_ij = (PA)_ji */
                s = dd_fma_dd(s, -P[i + N * k], SPj[k]);       /* -(P (SP))_ij */
            }
            R[i + N * j] = R[j + N * i] = s.hi + s.lo;
        }
    }
}
#endif

/* The residual terms of P (exactly symmetric, full storage): w->T1 = S P,
 * w->T2 = P S P, R = A'P + PA + Q - PSP (into R, full, symmetric), ||R||_F (into
 * *nR) and the relative residual of hinf.relative_residual,
 * ||R||_F / (2||A'P||_F + ||Q||_F + ||PSP||_F), with nQ = ||Q||_F. */
static crane_real residual_terms(const crane_real *A, const crane_real *Q, crane_real nQ,
                             const crane_real *S, const crane_real *P, crane_real *R,
                             crane_hinf_work *w, const crane_real *S_lo, crane_real *nR)
{
    crane_real PA[36];
    int i, j;
    COUNT_OP(2);
    /* PA = (A'P)' exactly (P is exactly symmetric, same summation order); column
     * axpys vectorise where the dot products of A'P do not */
    mul66(P, A, PA, 1);
    mul66(P, S, w->T2, 1); /* P S: S's zeros skipped; S P = (P S)' (P, S symmetric) */
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) w->T1[i + N * j] = w->T2[j + N * i];
    }
    mul66(P, w->T1, w->T2, 0); /* S P is dense */
    for (j = 0; j < N; ++j) { /* PSP symmetric by construction: mirror its lower triangle */
        for (i = j + 1; i < N; ++i) w->T2[j + N * i] = w->T2[i + N * j];
    }
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            R[i + N * j] = PA[j + N * i] + PA[i + N * j] + Q[i + N * j] - w->T2[i + N * j];
        }
    }
#ifdef CRANE_EXT_RESIDUAL
    /* the cold polish: the same R, without the rounding of its terms and of S */
    if (S_lo != NULL) residual_dd(A, Q, S, S_lo, P, R);
#else
    (void)S_lo;
#endif
    {
        crane_real scale = 2.0 * frob(PA, 36) + nQ + frob(w->T2, 36);
        if (scale < CRANE_REAL_MIN) scale = CRANE_REAL_MIN;
        *nR = frob(R, 36);
        return *nR / scale;
    }
}

static int tuning_ok(const crane_hinf_tuning *t)
{
    int i, j;
    crane_real qmax;
    if (t == NULL) return 0;
    if (t->nL < 1 || t->nL > N) return 0;
    if (!all_finite(t->Q, 36) || !all_finite(t->L, N * t->nL)) return 0;
    if (!(isfinite(t->r) && t->r > 0.0 && isfinite(t->rho) && t->rho > 0.0)) return 0;
    if (!isfinite(t->tol)) return 0;
    if (t->max_iter > CRANE_MAX_ITER_LIMIT) return 0;
    qmax = max_abs(t->Q, 36);
    for (j = 0; j < N; ++j) {
        for (i = 0; i < j; ++i) {
            if (R_FABS(t->Q[i + N * j] - t->Q[j + N * i]) > CRANE_SYMMETRY_TOL * (qmax > 1.0 ? qmax : 1.0))
                return 0;
        }
    }
    return 1;
}

/* tuning_ok(t), and (1/rho^2) L L' into w->LLt, unless t is bit for bit the tuning
 * the work struct last found valid: a controller's tuning rarely changes, and both
 * cost about as much as a 21x21 solve (each pass over 36 entries is a few per cent
 * of a warm step). The stored L L' belongs to the stored tuning: a stale struct's
 * (another problem's) is used only for that same tuning, and a garbage or
 * NaN-filled struct has no tag. L L' is a sum of outer products over k, k
 * ascending: every entry the same sum in the same order as its dot product (so the
 * S of riccati_S is bit for bit that of the dot products), and exactly symmetric. */
#define TUNING_TAG ((crane_real)4.5678912e+30) /* representable in float and crane_real */

static int tuning_checked(const crane_hinf_tuning *t, crane_hinf_work *w)
{
    crane_real sl[36];
    int i, j, k;
    if (t != NULL && w->tuning_tag == TUNING_TAG && same_bytes(t, &w->tuning_key, sizeof *t))
        return 1;
    w->tuning_tag = 0.0;
    if (!tuning_ok(t)) return 0;
    for (i = 0; i < 36; ++i) sl[i] = 0.0;
    for (k = 0; k < t->nL; ++k) {
        const crane_real *c = t->L + N * k;
        for (j = 0; j < N; ++j) {
            for (i = 0; i < N; ++i) sl[i + N * j] += c[i] * c[j];
        }
    }
    {
        const crane_real b = 1.0 / (t->rho * t->rho);
        for (i = 0; i < 36; ++i) w->LLt[i] = b * sl[i];
    }
    w->Q_norm = frob(t->Q, 36);
    memcpy(&w->tuning_key, t, sizeof *t);
    w->tuning_tag = TUNING_TAG;
    return 1;
}

/* S = (2/r) B B' - (1/rho^2) L L' (Eq 49) into w->S, with w->LLt of tuning_checked(t)
 * (which also leaves ||Q||_F in w->Q_norm: riccati_core's callers call it first). */
static void riccati_S(const crane_hinf_tuning *t, crane_hinf_work *w)
{
    crane_real sb[36];
    int i, j, k;
    const crane_real a = 2.0 / t->r;
    for (i = 0; i < 36; ++i) sb[i] = 0.0;
    for (k = 0; k < CRANE_NU; ++k) { /* B B' as outer products, as L L' above */
        const crane_real *c = w->B + N * k;
        for (j = 0; j < N; ++j) {
            for (i = 0; i < N; ++i) sb[i + N * j] += c[i] * c[j];
        }
    }
    for (i = 0; i < 36; ++i) w->S[i] = a * sb[i] - w->LLt[i];
}

#ifdef CRANE_EXT_RESIDUAL
/* S = (2/r) B B' - (1/rho^2) L L' in double-double, for the cold start: S (rounded,
 * into w->S) for the sign function and the Newton operators, and its rounding error
 * S_lo[36] for the residual. S is data of the CARE: riccati_S's few roundings per
 * entry perturb it and move P by up to kappa times their size (measured on a fuzz case
 * at 1.001 x the bound, kappa = 5.7e7: 7.8e-10 from the 50-digit solution with
 * riccati_S's S and an exact residual; tests/test_riccati_fuzz.py). */
static void riccati_S_dd(const crane_hinf_tuning *t, crane_hinf_work *w, double *S_lo)
{
    int i, j, k;
    for (j = 0; j < N; ++j) {
        for (i = j; i < N; ++i) {
            ddouble sb = {0.0, 0.0}, sl = {0.0, 0.0};
            for (k = 0; k < CRANE_NU; ++k) sb = dd_fma(sb, w->B[i + N * k], w->B[j + N * k]);
            for (k = 0; k < t->nL; ++k) sl = dd_fma(sl, t->L[i + N * k], t->L[j + N * k]);
            sb.hi *= 2.0; /* exact */
            sb.lo *= 2.0;
            sb = dd_div_d(sb, t->r);
            sl = dd_div_d(dd_div_d(sl, t->rho), t->rho);
            sl.hi = -sl.hi;
            sl.lo = -sl.lo;
            sb = dd_add(sb, sl); /* normalised: hi is the rounded S, lo its error */
            w->S[i + N * j] = w->S[j + N * i] = sb.hi;
            S_lo[i + N * j] = S_lo[j + N * i] = sb.lo;
        }
    }
}
#endif

static void set_info(crane_hinf_info *info, const crane_hinf_work *w, crane_real residual,
                     crane_real step, int iterations, int failed)
{
    if (info == NULL) return;
    crane_copy_real(info->A, w->A, 36);
    crane_copy_real(info->B, w->B, 12);
    info->residual = residual;
    info->step = step;
    info->iterations = iterations;
    info->failed_check = failed;
    info->backward_error = NAN;
    info->margin = NAN;
}

static void set_acceptance(crane_hinf_info *info, crane_real backward_error, crane_real margin)
{
    if (info == NULL) return;
    info->backward_error = backward_error;
    info->margin = margin;
}

/* info on CRANE_BAD_INPUT (the header's "written on every return"); returns the status */
static crane_status bad_input(crane_hinf_info *info)
{
    int i;
    if (info != NULL) {
        for (i = 0; i < 36; ++i) info->A[i] = NAN;
        for (i = 0; i < 12; ++i) info->B[i] = NAN;
        info->residual = info->step = info->backward_error = info->margin = NAN;
        info->iterations = 0;
        info->failed_check = 7;
    }
    return CRANE_BAD_INPUT;
}

/* 1 if every |v[i]| <= CRANE_INPUT_MAX (false for NaN): the documented input range */
static int in_range(const crane_real *v, int n)
{
    int i, ok = 1;
    for (i = 0; i < n; ++i) ok &= R_FABS(v[i]) <= CRANE_INPUT_MAX;
    return ok;
}

/* Newton-Kleinman from w->P on (w->A, w->B, w->S) and every check; the
 * solution is left in w->P and K in Kout[12] (local to the caller).
 *
 * Correction form (same iterates as hinf.newton_kleinman up to rounding):
 * with R(P) = A'P + PA + Q - PSP and Ac = A - SP, solve Ac'D + D Ac = -R(P)
 * and set P <- P + D. The residual terms of every iterate are computed
 * anyway (R is the right-hand side), so the iteration stops as soon as the
 * relative residual is below NEWTON_STOP (or the step below tol, the old
 * test): a warm start close to the solution costs one or two 21x21 solves
 * instead of one more iteration only to measure a tiny step. */
#define NEWTON_STOP CRANE_NEWTON_STOP /* fast.NEWTON_STOP: far below CRANE_RESIDUAL_TOL */
#define RELAXED_BACKWARD (0.1 * CRANE_BACKWARD_TOL) /* relaxed stop: 10x margin */
#ifdef CRANE_EXT_RESIDUAL
#define EXT_POLISH 1 /* the cold polish refines on the exact residual (residual_dd) */
#else
#define EXT_POLISH 0
#endif

/* The Riccati iteration from w->P. cold: the cold start's polish (LU, its stop
 * rules); smooth: along a smooth trajectory (crane_hinf_step), where a slow stored
 * operator is refactored at once (no CHORD_DEBT_MAX). */
static crane_status riccati_core(const crane_hinf_tuning *t, crane_real *Kout,
                                 crane_hinf_info *info, crane_hinf_work *w, int cold,
                                 int smooth, const crane_real *S_lo, int *iterations)
{
    const int max_iter = t->max_iter > 0 ? t->max_iter : CRANE_NEWTON_MAX_ITER;
    const crane_real tol = t->tol > 0.0 ? t->tol : CRANE_NEWTON_TOL;
    crane_real step = 0.0, residual, res_prev = 0.0, pmax, sigma, backward, R[36];
    crane_real rn = INFINITY, rn_prev = INFINITY; /* ||R||_F of this and of the last iterate */
    crane_real nP = 0.0, pmax_P = 0.0; /* ||P||_F and max|P| of iterate nP_it */
    int nP_it = -1;
    /* terms of the backward error's scale that do not change along the iteration */
    const crane_real nA0 = frob(w->A, 36), nQ0 = w->Q_norm, nS0 = frob(w->S, 36);
    /* warm steps solve with the operator's inverse, the cold polish with its LU */
    const int form = cold ? LYAP_LU : LYAP_INVERSE;
    int it = 0, i, j, k, converged = 0, chord = chord_ready(w, form), last_chord = 0, contracting;
    int pd_P, pd_W, factored = 0; /* this call has factored an operator */
    /* a stored operator may serve this call's slow steps (CHORD_DEBT_MAX; NaN: no) */
    const int debt_left = chord && !smooth && w->chord_debt >= 0.0 &&
                          w->chord_debt < CHORD_DEBT_MAX;

    /* P symmetric from its lower triangle (the iterates stay exactly symmetric) */
    for (j = 0; j < N; ++j) {
        for (i = j + 1; i < N; ++i) w->P[j + N * i] = w->P[i + N * j];
    }
    for (;;) {
        residual = residual_terms(w->A, t->Q, nQ0, w->S, w->P, R, w, S_lo, &rn); /* T1 = SP, T2 = PSP */
        if (last_chord && !(residual <= CHORD_UNDO * res_prev)) {
            /* the chord step did not contract: undo it, continue with Newton */
            for (i = 0; i < 36; ++i) w->P[i] -= w->Pn[i];
            residual = residual_terms(w->A, t->Q, nQ0, w->S, w->P, R, w, S_lo, &rn);
            chord = 0;
            step = INFINITY; /* no step was taken: not a convergence test */
        } else if (last_chord && !(residual <= CHORD_RATE * res_prev)) {
            /* slow contraction: refactor, unless this call's own operator will
             * finish, or a stored one with debt left will (NaN debt: refactor) */
            const int keep = factored
                ? chord_will_finish(residual, res_prev, max_iter - it, CHORD_RATE_AGAIN)
                : (debt_left &&
                   chord_will_finish(residual, res_prev, max_iter - it, CHORD_RATE_STALE));
            if (!keep) chord = 0;
            else w->chord_debt += 1.0;
        }
        last_chord = 0;
        if (!isfinite(residual)) {
            set_info(info, w, residual, step, it, 1);
            return CRANE_NOT_CONVERGED;
        }
        if (residual <= NEWTON_STOP && !(cold && EXT_POLISH)) {
            converged = 1;
            break;
        }
        if (!cold && it > 0 && step < INFINITY) {
            /* Relaxed stop (warm steps only), verified twice: the backward error
             * of this iterate is 10x below the acceptance bound, and its forward
             * error, estimated from the last correction and the contraction
             * q = ||R_k|| / ||R_k-1|| as step q / (1 - q) (linear convergence of
             * the chord / Newton steps), is below CRANE_FORWARD_TOL max(1, |P|).
             * It saves about one 21x21 solve + residual of the four a warm step
             * needed to reach NEWTON_STOP (measured along the 8 scenarios). */
            crane_real q = rn / rn_prev;
            nP = frob_max36(w->P, &pmax_P);
            nP_it = it;
            if (rn <= RELAXED_BACKWARD * (nQ0 + 2.0 * nA0 * nP + nS0 * nP * nP) && q < 0.5) {
                pmax = pmax_P;
                if (step * q / (1.0 - q) <= CRANE_FORWARD_TOL * (pmax > 1.0 ? pmax : 1.0)) {
                    converged = 1;
                    break;
                }
            }
        }
#ifdef CRANE_EXT_RESIDUAL
        if (cold && it > 0 && step < INFINITY) {
            /* cold polish with the exact residual: iterative refinement until the
             * correction is at the rounding level of P (relative to max|P| itself,
             * not max(1, max|P|): a small P keeps its relative accuracy) */
            if (step <= CRANE_NEWTON_TOL * max_abs(w->P, 36)) {
                converged = 1;
                break;
            }
        }
#else
        if (cold) {
            /* cold polish: stop once the backward error is at the rounding level
             * (hinf.REFINE_FLOOR). Below it the computed R is rounding noise and a
             * Newton step only moves P along the CARE's ill-conditioned directions:
             * near the bound that costs digits the Hamiltonian start had. */
            crane_real nP = frob(w->P, 36);
            crane_real sc = frob(t->Q, 36) + 2.0 * frob(w->A, 36) * nP + frob(w->S, 36) * nP * nP;
            if (rn <= CRANE_REFINE_FLOOR * sc) {
                converged = 1;
                break;
            }
        }
#endif
        if (it > 0 && !(cold && EXT_POLISH)) {
            pmax = nP_it == it ? pmax_P : max_abs(w->P, 36);
            if (step <= tol * (pmax > 1.0 ? pmax : 1.0)) {
                converged = 1;
                break;
            }
        }
        if (it == max_iter) break;
        ++it;
        rn_prev = rn;
        for (i = 0; i < 36; ++i) w->Pn[i] = -R[i]; /* the right-hand side (T2 keeps P S P) */
        /* Ac'D + D Ac = -R(P): Newton (operator of this iterate, Ac = A - S P), or a
         * chord step with the last factored operator (a previous iterate or sample) */
        if (chord) {
            last_chord = 1;
            res_prev = residual;
        } else {
            for (i = 0; i < 36; ++i) w->Ac[i] = w->A[i] - w->T1[i];
            if (lyap_factor(w->Ac, w, form)) {
                w->Z[0] = 0.0;
                set_info(info, w, NAN, step, it, 5);
                return CRANE_NOT_CONVERGED;
            }
            w->Z[0] = chord_tag(form);
            w->chord_debt = 0.0;
            factored = 1;
            chord = 1; /* the next steps reuse this operator while it contracts */
        }
        lyap_solve(w->Pn, w->Pn, w, form);
        if (last_chord && !chord_step_sane(w->Pn, w->P)) {
            /* a garbage / NaN-filled stored operator: refactor this iterate's operator
             * and take a Newton step instead (same iteration). Checked before P is
             * updated, since undoing a huge step by subtraction would lose P. */
            last_chord = 0;
            for (i = 0; i < 36; ++i) w->Ac[i] = w->A[i] - w->T1[i];
            if (lyap_factor(w->Ac, w, form)) {
                w->Z[0] = 0.0;
                set_info(info, w, NAN, step, it, 5);
                return CRANE_NOT_CONVERGED;
            }
            w->Z[0] = chord_tag(form);
            w->chord_debt = 0.0;
            for (i = 0; i < 36; ++i) w->Pn[i] = -R[i];
            lyap_solve(w->Pn, w->Pn, w, form);
        }
        step = 0.0;
        {
            int fin = 1; /* all_finite's test, in the same pass */
            for (i = 0; i < 36; ++i) {
                const crane_real d = R_FABS(w->Pn[i]);
                step = d > step ? d : step;
                w->P[i] += w->Pn[i];
                fin &= R_FABS(w->P[i]) <= R_FINITE_MAX;
            }
            if (!fin) { /* info's step is NaN if a correction is (as max_abs) */
                for (i = 0; i < 36; ++i) {
                    if (isnan(w->Pn[i])) step = NAN;
                }
                set_info(info, w, NAN, step, it, 1);
                return CRANE_NOT_CONVERGED;
            }
        }
    }
    /* stopped by the cap while the last step still contracted (halved ||R||): more
     * budget would have helped, "budget exhausted"; otherwise "not converged" */
    contracting = !converged && it > 0 && rn < CHORD_UNDO * rn_prev;
    if (!converged && !(residual < CRANE_RESIDUAL_TOL)) {
        set_info(info, w, residual, step, it, 6);
        return contracting ? CRANE_BUDGET_EXHAUSTED : CRANE_NOT_CONVERGED;
    }
    /* hinf.judge: PD, backward error, A - S P Hurwitz with margin. The margin
     * sigma = rel (||A|| + R_SQRT(||S|| ||Q||)) (Frobenius norms, hinf.hurwitz_margin)
     * first: the Cholesky tests of P and of the certificate W below run together */
    sigma = CRANE_HURWITZ_REL_MARGIN * (nA0 + R_SQRT(nS0 * nQ0));
    /* Hurwitz certificate (as hinf.judge): with Ac = A - SP and R the
     * residual just computed, (Ac + sigma I)'P + P (Ac + sigma I) = -W with
     * W = Q + PSP - R - 2 sigma P holds identically. P > 0 and W > 0 (Cholesky)
     * give, by Lyapunov's theorem, Re eig(Ac) < -sigma: the same condition as the
     * Lyapunov test below, decided without a 21x21 solve. It is sufficient only;
     * when W is not PD, the test below decides. */
    for (i = 0; i < 36; ++i) w->Pn[i] = t->Q[i] + w->T2[i] - R[i] - 2.0 * sigma * w->P[i];
    is_pd2(w->P, w->Pn, &pd_P, &pd_W);
    if (!pd_P) {
        set_info(info, w, residual, step, it, 2);
        return CRANE_NO_SOLUTION;
    }
    {
        /* backward error ||R|| / (||Q|| + 2||A|| ||P|| + ||S|| ||P||^2) (hinf.backward_error) */
        crane_real scale;
        if (nP_it != it) nP = frob(w->P, 36); /* the relaxed stop's, if it measured this P */
        scale = nQ0 + 2.0 * nA0 * nP + nS0 * nP * nP;
        if (scale < CRANE_REAL_MIN) scale = CRANE_REAL_MIN;
        backward = rn / scale;
    }
    if (!(backward < CRANE_BACKWARD_TOL)) {
        /* stopped by the cap, not by the stop rule: the budget, not the problem */
        set_info(info, w, residual, step, it, converged ? 3 : 6);
        set_acceptance(info, backward, sigma);
        return converged ? CRANE_NO_SOLUTION
                         : (contracting ? CRANE_BUDGET_EXHAUSTED : CRANE_NOT_CONVERGED);
    }
    if (!pd_W) {
        mul66(w->S, w->P, w->T1, 0);
        for (i = 0; i < 36; ++i) w->Ac[i] = w->A[i] - w->T1[i];
        for (i = 0; i < N; ++i) w->Ac[i + N * i] += sigma;
        for (i = 0; i < 36; ++i) w->T2[i] = 0.0;
        for (i = 0; i < N; ++i) w->T2[i + N * i] = -1.0;
        /* Lyapunov: Ac + sigma I Hurwitz <=> (.)'X + X(.) = -I has X > 0 */
        w->Z[0] = 0.0; /* M no longer holds a Newton operator */
        if (lyap_sym(w->Ac, w->T2, w->Pn, w) || !is_pd(w->Pn)) {
            set_info(info, w, residual, step, it, 4);
            set_acceptance(info, backward, sigma);
            return CRANE_NO_SOLUTION;
        }
    }
    for (j = 0; j < N; ++j) { /* K = (1/r) B'P, Eq 48 */
        for (i = 0; i < CRANE_NU; ++i) {
            crane_real s = 0.0;
            for (k = 0; k < N; ++k) s += w->B[k + N * i] * w->P[k + N * j];
            Kout[i + CRANE_NU * j] = s / t->r;
        }
    }
    if (!all_finite(Kout, 12)) {
        set_info(info, w, residual, step, it, 1);
        return CRANE_NO_SOLUTION;
    }
    set_info(info, w, residual, step, it, 0);
    set_acceptance(info, backward, sigma);
    if (iterations != NULL) *iterations = it;
    return CRANE_OK;
}

static crane_status linearize_into(const crane_real *x, const crane_real *u, const crane_real *p,
                                   crane_real *A, crane_real *B)
{
    const crane_real *arg[3];
    crane_real *res[2];
    int i;
    if (x == NULL || u == NULL || p == NULL) return CRANE_BAD_INPUT;
    if (!in_range(x, N) || !in_range(u, CRANE_NU) || !in_range(p, CRANE_NP))
        return CRANE_BAD_INPUT;
    for (i = 0; i < CRANE_NP; ++i) {
        if (!(p[i] > 0.0)) return CRANE_BAD_INPUT;
    }
    arg[0] = x;
    arg[1] = u;
    arg[2] = p;
    res[0] = A;
    res[1] = B;
    /* crane_linearize needs no iw / w (SZ_IW = SZ_W = 0) and no memory slot */
    if (crane_linearize(arg, res, NULL, NULL, 0) != 0) return CRANE_BAD_INPUT;
    if (!all_finite(A, 36) || !all_finite(B, 12)) return CRANE_BAD_INPUT;
    return CRANE_OK;
}

crane_status crane_hinf_linearize(const crane_real x[6], const crane_real u[2], const crane_real p[4],
                                  crane_real A[36], crane_real B[12])
{
    crane_real At[36], Bt[12];
    crane_status s;
    if (A == NULL || B == NULL) return CRANE_BAD_INPUT;
    s = linearize_into(x, u, p, At, Bt);
    if (s != CRANE_OK) return s;
    memcpy(A, At, sizeof At);
    memcpy(B, Bt, sizeof Bt);
    return CRANE_OK;
}

crane_status crane_hinf_riccati(const crane_real A[36], const crane_real B[12],
                                const crane_hinf_tuning *tuning, const crane_real P_warm[36],
                                crane_real P[36], crane_real K[12], crane_hinf_info *info,
                                crane_hinf_work *work)
{
    crane_real Kl[12];
    crane_status s;
    if (work == NULL || A == NULL || B == NULL || P_warm == NULL || P == NULL)
        return bad_input(info);
    if (!tuning_checked(tuning, work) || !all_finite(A, 36) || !all_finite(B, 12) ||
        !all_finite(P_warm, 36))
        return bad_input(info);
    memcpy(work->A, A, sizeof work->A);
    memcpy(work->B, B, sizeof work->B);
    memcpy(work->P, P_warm, sizeof work->P);
    riccati_S(tuning, work);
    s = riccati_core(tuning, Kl, info, work, 0, 0, NULL, NULL);
    if (s != CRANE_OK) return s;
    memcpy(P, work->P, sizeof work->P);
    if (K != NULL) memcpy(K, Kl, sizeof Kl);
    return CRANE_OK;
}

/* The warm start of crane_hinf_step. Along a smooth closed loop P(k) is a smooth
 * sequence, so extrapolating the last accepted solutions starts Newton closer to
 * P(k) than P(k-1) does: fewer chord steps on the settling part of a move
 * (docs/speed.md). Three rules: P_warm = P(k-1) itself, the linear extrapolation
 * 2 P(k-1) - P(k-2) and the quadratic 3 P(k-1) - 3 P(k-2) + P(k-3). After each
 * accepted step every rule's distance (max norm) to the new P is measured and the
 * next step uses the nearest, but an extrapolation only
 *  - while the chain of calls is intact: P_warm is bit for bit the P the last
 *    accepted step returned through this work struct (P_out), and the steps it
 *    extrapolates are accepted steps of the same chain (chain_len);
 *  - in steady tracking: the last step converged within EXTRAP_MAX_ITER
 *    iterations. After a jump of the operating point (a move start, a new setpoint)
 *    the differences of P carry no trend, and an extrapolation could start farther
 *    away than P_warm; with a noisy estimate in the loop (3-4 iterations a step) it
 *    is never used.
 * Like the chord operator it only chooses the first iterate, which is tested like
 * any other. */
#define CHAIN_TAG ((crane_real)3.4567891e+30) /* representable in float and crane_real */
#ifndef EXTRAP_MAX_ITER
#define EXTRAP_MAX_ITER 2
#endif
#define EXTRAP_MAX_OFFSET 1e-2 /* an extrapolation moves P_warm by at most this, relative */

static crane_real extrapolated(const crane_real *P_warm, const crane_hinf_work *w, int rule, int i)
{
    if (rule == 1) return 2.0 * P_warm[i] - w->P_in[i];
    return 3.0 * (P_warm[i] - w->P_in[i]) + w->P_in2[i];
}

static void warm_start(const crane_real *P_warm, crane_hinf_work *w, int chain_ok)
{
    const int rule = chain_ok ? w->extrapolate : 0;
    int i;
    if (rule == 1 || rule == 2) {
        /* steady tracking moves P by far less a sample than extrap_bound
         * (EXTRAP_MAX_OFFSET max(1, max|P_warm|), stored with P_out); a larger offset,
         * or a non-finite one (the comparison is false), is not a trend but a
         * corrupted history: P_warm then */
        const crane_real bound = w->extrap_bound;
        int near = 1;
        if (rule == 1) {
            for (i = 0; i < 36; ++i) w->P[i] = extrapolated(P_warm, w, 1, i);
        } else {
            for (i = 0; i < 36; ++i) w->P[i] = extrapolated(P_warm, w, 2, i);
        }
        for (i = 0; i < 36; ++i) near &= R_FABS(w->P[i] - P_warm[i]) <= bound;
        if (!near) crane_copy_real(w->P, P_warm, 36);
    } else {
        crane_copy_real(w->P, P_warm, 36);
    }
    w->chain = 0.0; /* set again only by an accepted step */
}

/* after an accepted step of `iterations` iterations (its P in w->P): the next step's
 * start rule and the chain */
static void warm_start_update(const crane_real *P_warm, crane_hinf_work *w, int chain_ok,
                              int iterations)
{
    const int len = chain_ok && w->chain_len >= 1 && w->chain_len <= 3 ? w->chain_len : 0;
    int i, rule = 0, smooth = 0;
    if (len >= 1) {
        /* max-norm distances of the three rules (branch-free maxima: vectorised) */
        crane_real e0 = 0.0, e1 = 0.0, e2 = 0.0, pmax = 0.0;
        for (i = 0; i < 36; ++i) {
            const crane_real d0 = R_FABS(w->P[i] - P_warm[i]);
            const crane_real d1 = R_FABS(w->P[i] - extrapolated(P_warm, w, 1, i));
            const crane_real d2 = R_FABS(w->P[i] - extrapolated(P_warm, w, 2, i));
            const crane_real a = R_FABS(w->P[i]);
            e0 = d0 > e0 ? d0 : e0;
            e1 = d1 > e1 ? d1 : e1;
            e2 = d2 > e2 ? d2 : e2;
            pmax = a > pmax ? a : pmax;
        }
        smooth = e1 < e0;
        if (iterations <= EXTRAP_MAX_ITER) { /* steady tracking: extrapolate */
            if (smooth) rule = 1;
            if (len >= 2 && e2 < (rule == 1 ? e1 : e0)) rule = 2; /* P_in2 is of this chain */
            w->extrap_bound = EXTRAP_MAX_OFFSET * (pmax > 1.0 ? pmax : 1.0);
        }
    }
    w->extrapolate = rule;
    w->smooth = smooth;
    w->chain_len = chain_ok ? (len < 3 ? len + 1 : 3) : 1;
    crane_copy_real(w->P_in2, w->P_in, 36);
    crane_copy_real(w->P_in, P_warm, 36);
    crane_copy_real(w->P_out, w->P, 36);
    w->chain = CHAIN_TAG;
}

/* crane_hinf_step's body: the function the CPU-specific clones are made of */
CRANE_CLONES static crane_status step_body(const crane_real *xhat, const crane_real *u_prev,
                                           const crane_real *x_d, const crane_real *u_ff,
                                           const crane_real *p, const crane_hinf_tuning *tuning,
                                           const crane_real *P_warm, crane_real *u, crane_real *K,
                                           crane_real *P, crane_hinf_info *info,
                                           crane_hinf_work *work)
{
    crane_real Kl[12], ul[2], e[N];
    crane_status s;
    int i, j, chain_ok, smooth, iters = 0;
    if (work == NULL || x_d == NULL || u_ff == NULL || P_warm == NULL || u == NULL ||
        K == NULL || P == NULL)
        return bad_input(info);
    if (!tuning_checked(tuning, work) || !in_range(x_d, N) || !in_range(u_ff, CRANE_NU) ||
        !all_finite(P_warm, 36))
        return bad_input(info);
    /* Eqs 33-34 at (x*, u*) = (xhat(k), u(k-1)) */
    s = linearize_into(xhat, u_prev, p, work->A, work->B);
    if (s != CRANE_OK) return bad_input(info);
    chain_ok = work->chain == CHAIN_TAG && same_bytes(P_warm, work->P_out, sizeof work->P_out);
    /* along a smooth trajectory (the last step's P was nearer its linear extrapolation
     * than the plain start) a slow stored operator is stale for good: no debt */
    smooth = chain_ok && work->smooth == 1;
    warm_start(P_warm, work, chain_ok);
    riccati_S(tuning, work);
    s = riccati_core(tuning, Kl, info, work, 0, smooth, NULL, &iters);
    if (s != CRANE_OK) return s;
    for (i = 0; i < N; ++i) e[i] = xhat[i] - x_d[i];
    for (i = 0; i < CRANE_NU; ++i) { /* u = u_ff - K (xhat - x_d), Eq 48 + feedforward */
        crane_real v = u_ff[i];
        for (j = 0; j < N; ++j) v -= Kl[i + CRANE_NU * j] * e[j];
        ul[i] = v;
    }
    if (!all_finite(ul, CRANE_NU)) {
        if (info != NULL) info->failed_check = 1; /* the rest of info is this call's */
        return CRANE_NO_SOLUTION;
    }
    warm_start_update(P_warm, work, chain_ok, iters);
    crane_copy_real(P, work->P, 36);
    crane_copy_real(K, Kl, 12);
    crane_copy_real(u, ul, CRANE_NU);
    return CRANE_OK;
}

crane_status crane_hinf_step(const crane_real xhat[6], const crane_real u_prev[2],
                             const crane_real x_d[6], const crane_real u_ff[2], const crane_real p[4],
                             const crane_hinf_tuning *tuning, const crane_real P_warm[36],
                             crane_real u[2], crane_real K[12], crane_real P[36],
                             crane_hinf_info *info, crane_hinf_work *work)
{
    return step_body(xhat, u_prev, x_d, u_ff, p, tuning, P_warm, u, K, P, info, work);
}

crane_status crane_hinf_step_block(const crane_hinf_block *b)
{
    if (b == NULL) return CRANE_BAD_INPUT;
    return crane_hinf_step(b->xhat, b->u_prev, b->x_d, b->u_ff, b->p, b->tuning, b->P_warm,
                           b->u, b->K, b->P, b->info, b->work);
}

/* ---- cold start: matrix sign function of the Hamiltonian ---- */

#define NH 12

crane_status crane_hinf_cold_start(const crane_real A[36], const crane_real B[12],
                                   const crane_hinf_tuning *tuning, crane_real P[36],
                                   crane_real K[12], crane_hinf_info *info,
                                   crane_hinf_work *work)
{
    crane_real *Z = work ? work->Z : NULL;
    crane_real *LU, *Zi;
    crane_real G[NH * N], Hr[NH * N], GtG[36], Kl[12];
#ifdef CRANE_EXT_RESIDUAL
    double S_lo[36]; /* S's rounding error (riccati_S_dd) */
#endif
    crane_hinf_tuning polish;
    int i, j, k, it, converged = 0;
    crane_status s;
    if (work == NULL || A == NULL || B == NULL || P == NULL) return bad_input(info);
    /* a cold start begins a new problem: no state of the work struct is read before
     * it is written (so a fresh struct needs no memset here) */
    work->tuning_tag = 0.0;
    work->chain = 0.0;
    if (!tuning_checked(tuning, work) || !all_finite(A, 36) || !all_finite(B, 12)) return bad_input(info);
    LU = work->M;
    Zi = work->M + NH * NH;
    memcpy(work->A, A, sizeof work->A);
    memcpy(work->B, B, sizeof work->B);
#ifdef CRANE_EXT_RESIDUAL
    riccati_S_dd(tuning, work, S_lo);
#else
    riccati_S(tuning, work);
#endif
    /* H = [A, -S; -Q, -A'] (stable invariant subspace = span [I; P]) */
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            Z[i + NH * j] = A[i + N * j];
            Z[i + NH * (j + N)] = -work->S[i + N * j];
            Z[(i + N) + NH * j] = -tuning->Q[i + N * j];
            Z[(i + N) + NH * (j + N)] = -A[j + N * i];
        }
    }
    for (it = 0; it < 100; ++it) {
        crane_real logdet = 0.0, c, diff = 0.0, znorm = 0.0;
        memcpy(LU, Z, sizeof(crane_real) * NH * NH);
        if (lu_factor(LU, NH, work->piv)) break;
        for (i = 0; i < NH; ++i) logdet += R_LOG(R_FABS(LU[i + NH * i]));
        c = R_EXP(-logdet / NH); /* determinant scaling */
        for (j = 0; j < NH; ++j) {
            crane_real *col = Zi + NH * j;
            for (i = 0; i < NH; ++i) col[i] = (i == j) ? 1.0 : 0.0;
            lu_solve(LU, NH, work->piv, col);
        }
        for (j = 0; j < NH; ++j) { /* 1-norm of the change and of Z */
            crane_real cd = 0.0, cz = 0.0;
            for (i = 0; i < NH; ++i) {
                crane_real zn = 0.5 * (c * Z[i + NH * j] + Zi[i + NH * j] / c);
                cd += R_FABS(zn - Z[i + NH * j]);
                cz += R_FABS(zn);
                Z[i + NH * j] = zn;
            }
            if (cd > diff) diff = cd;
            if (cz > znorm) znorm = cz;
        }
        if (!all_finite(Z, NH * NH)) break;
        if (converged) break; /* one more (quadratically convergent) step was taken */
        if (diff <= CRANE_SIGN_TOL * znorm) converged = 1;
    }
    if (!converged) {
        set_info(info, work, NAN, NAN, it, 5);
        return CRANE_NO_SOLUTION;
    }
    /* (W + I)[I; P] = 0:  [W12; W22 + I] P = -[W11 + I; W21], least squares */
    for (j = 0; j < N; ++j) {
        for (i = 0; i < NH; ++i) {
            G[i + NH * j] = Z[i + NH * (j + N)] + (i == j + N ? 1.0 : 0.0);
            Hr[i + NH * j] = -(Z[i + NH * j] + (i == j ? 1.0 : 0.0));
        }
    }
    /* Householder QR of G (12x6), applied to Hr, then R P = (Q'Hr)[0:6]: the normal
     * equations G'G P = G'Hr would square G's condition number and cost digits
     * near the bound (measured: 1.3e-9 from the 50-digit reference vs 3e-13 for
     * SciPy's Schur solve at 1.001 x the bound of a crane linearisation). */
    for (k = 0; k < N; ++k) {
        crane_real nrm = 0.0, alpha, vtv;
        for (i = k; i < NH; ++i) nrm += G[i + NH * k] * G[i + NH * k];
        nrm = R_SQRT(nrm);
        if (!(nrm > 0.0) || !isfinite(nrm)) {
            set_info(info, work, NAN, NAN, it, 5);
            return CRANE_NO_SOLUTION;
        }
        alpha = G[k + NH * k] > 0.0 ? -nrm : nrm; /* v = x - alpha e1, no cancellation */
        G[k + NH * k] -= alpha;
        vtv = 0.0;
        for (i = k; i < NH; ++i) vtv += G[i + NH * k] * G[i + NH * k];
        for (j = k + 1; j < N + N; ++j) { /* columns k+1..5 of G, then the 6 of Hr */
            crane_real *col = j < N ? G + NH * j : Hr + NH * (j - N), d = 0.0;
            for (i = k; i < NH; ++i) d += G[i + NH * k] * col[i];
            d = 2.0 * d / vtv;
            for (i = k; i < NH; ++i) col[i] -= d * G[i + NH * k];
        }
        GtG[k + N * k] = alpha; /* R's diagonal; its upper part stays in G */
    }
    for (j = 0; j < N; ++j) { /* back substitution R P(:, j) = (Q'Hr)(0:6, j) */
        for (i = N - 1; i >= 0; --i) {
            crane_real v = Hr[i + NH * j];
            for (k = i + 1; k < N; ++k) v -= G[i + NH * k] * work->Pn[k + N * j];
            work->Pn[i + N * j] = v / GtG[i + N * i];
        }
    }
    for (j = 0; j < N; ++j) {
        for (i = 0; i < N; ++i) {
            work->P[i + N * j] = 0.5 * (work->Pn[i + N * j] + work->Pn[j + N * i]);
        }
    }
    if (!all_finite(work->P, 36)) {
        set_info(info, work, NAN, NAN, it, 1);
        return CRANE_NO_SOLUTION;
    }
    /* Newton polish to the warm step's stopping rule (not just under the
     * acceptance threshold: up to CRANE_COLD_POLISH_ITER iterations, so that P is
     * as accurate as the Schur solve) + the acceptance test (Z and M no longer
     * hold a Newton operator) */
    work->Z[0] = 0.0;
    polish = *tuning;
    if (polish.max_iter < CRANE_COLD_POLISH_ITER) polish.max_iter = CRANE_COLD_POLISH_ITER;
#ifdef CRANE_EXT_RESIDUAL
    s = riccati_core(&polish, Kl, info, work, 1, 0, S_lo, NULL);
#else
    s = riccati_core(&polish, Kl, info, work, 1, 0, NULL, NULL);
#endif
    if (s != CRANE_OK)
        return (s == CRANE_NOT_CONVERGED || s == CRANE_BUDGET_EXHAUSTED) ? CRANE_NO_SOLUTION : s;
    memcpy(P, work->P, sizeof work->P);
    if (K != NULL) memcpy(K, Kl, sizeof Kl);
    return CRANE_OK;
}
