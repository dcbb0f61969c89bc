"""The fast Python path: the same controller and plant as loop/plant, cheaper.

Three sources of cost in the reference path (``loop.HinfController``,
``plant.Plant``) are removed here without changing a single check:

1. CasADi calls. ``f(x, u, p)`` converts every argument and result to and from
   ``DM`` (tens to hundreds of microseconds of Python overhead). Here each
   generated function is bound once to preallocated NumPy arrays through
   CasADi's zero-copy ``FunctionBuffer`` (``buf, trigger = f.buffer();
   buf.set_arg(i, memoryview(a)); buf.set_res(i, memoryview(out))``) and a
   call is ``trigger()`` (well under a microsecond of overhead).
2. The Riccati solve (Eq 49). :class:`FastRiccati` runs Newton-Kleinman in
   correction form on the n(n+1)/2 = 21 symmetric unknowns, warm-started
   from the previous sample's P: with ``R(P) = A'P + PA + Q - PSP`` and
   ``Ac = A - SP``, solve ``Ac' D + D Ac = -R(P)``, ``P <- P + D``. The
   21 x 21 Lyapunov operator is one precomputed (441, 36) tensor times
   ``vec(Ac)``; the solve is LAPACK ``dgesv``. The iteration stops on the
   relative residual, which is also the check's residual. When it does not
   converge, or its P fails a check, the full SciPy solve
   (``hinf.solve_hinf_are`` without warm start) is used and counted in
   ``stats["fallback"]``. ``FastHinfController`` runs the warm step as ONE
   CasADi call (:func:`fused_step_function`: linearisation, three Newton
   corrections with a LAPACK LU inside CasADi, residual, check terms, K, u),
   continuing in NumPy when three corrections are not enough.
3. Validation repeated on already-validated data (``validate_problem`` on a
   constant Q every sample): done once in ``__init__``.
4. CasADi's virtual machine. The fused step is compiled to C once per machine
   (``crane_ctrl.compiled``, cached, keyed by a hash of the generated code) and
   loaded as an external Function, still called through the buffer; LAPACK's LU
   (``ca.solve(.., "lapacklu")``) cannot be code-generated, so the compiled step
   solves its Lyapunov systems with an inlined C LU with partial pivoting
   (``_LU_BODY``), equal to round-off. Without a working C compiler (or with
   ``compiled=False``) the VM evaluates the same step with LAPACK's LU;
   ``FastHinfController.evaluation`` says which ran.

Every returned P passes the same acceptance test, ``hinf.judge`` (finite,
symmetric to 1e-10 relative, positive definite, backward error below
``hinf.BACKWARD_TOL``, ``A - S P`` Hurwitz with the margin
``c = hinf.hurwitz_margin(A, Q, S)``): :meth:`FastRiccati.check` calls it with the
residual terms Newton already has. The fused step computes the same terms in its
graph (Lyapunov certificate ``W = Q + PSP - R - 2cP`` with the same c; its P is
taken only when the relative residual is <= NEWTON_STOP = 1e-13, which bounds the
backward error from above, so the backward-error test holds there by construction);
when the certificate is inconclusive the eigenvalues of Ac decide, as in ``judge``.
The step's tests on its own P (residual, finite, symmetric, positive definite,
certificate) are one output of the graph, ``verdict``, read once per sample.
"""

import math
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import lapack

from . import compiled as compiled_c
from . import model
from .checks import all_finite, real_array
from .controller import HinfControllerBase, usable_rho
from .errors import CBackendError, InputError
from .hinf import (
    HURWITZ_REL_MARGIN,
    NEWTON_MAX_ITER,
    hurwitz_margin,
    judge,
    validate_problem,
)
from .model import NU, NX, Params, bind_buffer, casadi_finite, split_views
from .plant import DivergenceError, sample_function

# Newton stops once the relative residual is below this (far below the
# acceptance threshold RESIDUAL_TOL so that P matches the Schur solution to
# ~1e-12 relative).
NEWTON_STOP = 1e-13


def _check_vector(value, n, name):
    if value.__class__ is np.ndarray and value.dtype == np.float64 and value.shape == (n,):
        return value  # what np.asarray(value, dtype=float) returns, without the call
    arr = real_array(value, name)  # complex / bool refused (checks.py), not cast
    if arr.shape != (n,):
        raise InputError(f"{name} must have shape ({n},); got {arr.shape}")
    return arr


def _not_finite(name, arr):
    return ValueError(f"{name} must be finite; got {np.asarray(arr).tolist()}")


class FastLinearizer:
    """``model.linearize`` through a zero-copy CasADi buffer.

    ``lin(x, u)`` returns views ``A (6, 6)`` and ``B (6, 2)`` of internal
    buffers, overwritten by the next call (copy them to keep them).
    """

    def __init__(self, params):
        p = params.vector() if isinstance(params, Params) else model.as_vector(params, 4,
                                                                                 "params")
        self._f = model.function("linearize")
        self.x = np.zeros(NX)
        self.u = np.zeros(NU)
        self.p = np.array(p, dtype=float)
        self._a = np.zeros(NX * NX)
        self._b = np.zeros(NX * NU)
        # CasADi outputs are dense column-major: Fortran-order views of flat buffers.
        self.A = self._a.reshape((NX, NX), order="F")
        self.B = self._b.reshape((NX, NU), order="F")
        self._buf, self._trigger = bind_buffer(self._f, (self.x, self.u, self.p),
                                               (self._a, self._b))

    def __call__(self, x, u):
        """A = d(f + g u)/dx, B = g(x) at (x, u) (Eqs 33-34); x (6,), u (2,)."""
        self.x[:] = _check_vector(x, NX, "x")
        self.u[:] = _check_vector(u, NU, "u")
        for name, arr in (("x", self.x), ("u", self.u)):
            if not all_finite(arr):
                raise _not_finite(name, arr)
        self._trigger()
        return self.A, self.B


@lru_cache(maxsize=None)
def _plant_function(Ts: float, substeps: int) -> ca.Function:
    """The plant sample as one SX function with common subexpressions merged.

    ``ca.cse`` only merges structurally identical operations on identical operands
    (e.g. the parameter-only terms of the 4 x substeps model evaluations), so the
    result is bit-identical to ``plant.Plant``; ~30 % fewer instructions.
    """
    f = sample_function(Ts, substeps).expand()  # validates Ts, substeps
    args = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    outs = [ca.cse(o) for o in f.call(args)]
    return ca.Function(f.name(), args, outs, f.name_in(), f.name_out())


class FastPlant:
    """``plant.Plant`` through a zero-copy CasADi buffer (same function, same result).

    Parameters
    ----------
    params : Params
        The true crane.
    Ts : float, default 0.01;  substeps : int, default 10
        Sample period and RK4 substeps per sample (zero-order hold on u).
    """

    def __init__(self, params: Params, Ts: float = 0.01, substeps: int = 10):
        self.params = params
        self.Ts = float(Ts)
        self.substeps = int(substeps)
        self._p = params.vector()
        # The same RK4 graph as plant.Plant, expanded to one SX function (identical
        # arithmetic, no MX call overhead per substep); cached per (Ts, substeps).
        self._f = _plant_function(self.Ts, self.substeps)
        self._xu = np.zeros(NX + NU)
        self._x = self._xu[:NX]
        self._u = self._xu[NX:]
        self._out = np.zeros(NX)
        self._buf, self._trigger = bind_buffer(self._f, (self._x, self._u, self._p), (self._out,))

    def step(self, x, u) -> np.ndarray:
        """State after one sample with u held (zero-order hold); x (6,), u (2,) -> (6,)."""
        try:  # the common case in one concatenation + one copy
            if len(x) != NX or len(u) != NU:
                raise ValueError
            self._xu[:] = np.concatenate((x, u))
        except (ValueError, TypeError):  # say which input is wrong
            self._x[:] = _check_vector(x, NX, "x")
            self._u[:] = _check_vector(u, NU, "u")
        if not all_finite(self._xu):
            bad_x = not np.all(np.isfinite(self._x))
            raise _not_finite("x" if bad_x else "u", self._x if bad_x else self._u)
        self._trigger()
        out = self._out.copy()
        if not all_finite(out):
            raise DivergenceError(f"plant state became non-finite from x={self._x.tolist()}, "
                                  f"u={self._u.tolist()}")
        return out


@lru_cache(maxsize=None)
def _lyapunov_tensor(n):
    """T (N*N, n*n) with N = n(n+1)/2: reshape(T @ Ac.ravel(), (N, N), order="F") is
    the matrix of X -> Ac'X + X Ac on the lower-triangle coordinates of symmetric X.

    Also returns ``sel`` (positions of the coordinates in a C-order ravel) and
    ``unpack`` (coordinate index of every entry of X, C order)."""
    pairs = [(i, j) for j in range(n) for i in range(j, n)]
    N = len(pairs)
    index = {pair: c for c, pair in enumerate(pairs)}
    T = np.zeros((N, N, n * n))  # T[row, col, a*n + b]: coefficient of Ac[a, b]
    for col, (i, j) in enumerate(pairs):
        # X = E_ij + E_ji (or E_ii): (Ac'X + X Ac)[r, s] = sum_a Ac[a, r] X[a, s] + X[r, a] Ac[a, s]
        X_entries = {(i, j), (j, i)}
        for row, (r, s) in enumerate(pairs):
            for (a, b) in X_entries:
                if b == s:  # Ac[a, r] X[a, s]
                    T[row, col, a * n + r] += 1.0
                if a == r:  # X[r, b] Ac[b, s]
                    T[row, col, b * n + s] += 1.0
    T = T.transpose(1, 0, 2).reshape(N * N, n * n)  # Fortran order of (row, col)
    sel = np.array([i * n + j for (i, j) in pairs])
    unpack = np.array([index[(max(i, j), min(i, j))] for i in range(n) for j in range(n)])
    for arr in (T, sel, unpack):
        arr.flags.writeable = False  # shared by every solver (cached)
    return np.ascontiguousarray(T), sel, unpack


class FastRiccati:
    """Warm-started solver of Eq 49 for fixed Q, r, L (rho may change).

    ``solve(A, B, P_warm, rho)`` returns ``(P, iterations)`` with P a fresh
    (n, n) array passing every check of ``hinf.check_solution``, or ``None``
    when Newton did not converge or a check failed (the caller then falls
    back to the reference solve). ``last_failure`` names the reason.
    """

    def __init__(self, Q, r, L, n=NX):
        A0 = np.zeros((n, n))
        B0 = np.zeros((n, 1))
        _, _, Q, r, _, L = validate_problem(A0, B0, Q, r, 1.0, L)  # once, not per sample
        self.n = n
        self.Q = np.array(Q)
        self.r = r
        self.LLt = L @ L.T
        self.q_norm = float(np.linalg.norm(Q))
        self._rho = None
        self._Sl = None
        self.T, self.sel, self.unpack = _lyapunov_tensor(n)
        self.S = np.empty((n, n))
        self.last_failure = None

    def S_matrix(self, B, rho):
        """S = (2/r) B B' - (1/rho^2) L L' (Eq 49) into a preallocated array."""
        if rho != self._rho:
            self._Sl = self.LLt / (rho * rho)
            self._rho = rho
        S = self.S
        np.dot(B, B.T, out=S)
        S *= 2.0 / self.r
        S -= self._Sl
        return S

    def residual(self, A, S, P):
        """(R, relative residual, PSP, PS) with R = A'P + PA + Q - PSP."""
        AtP = A.T @ P
        PS = P @ S
        PSP = PS @ P
        R = AtP + AtP.T
        R += self.Q
        R -= PSP
        scale = 2.0 * math.sqrt(np.vdot(AtP, AtP)) + self.q_norm + math.sqrt(np.vdot(PSP, PSP))
        res = math.sqrt(np.vdot(R, R)) / max(scale, np.finfo(float).tiny)
        return R, res, PSP, PS

    def newton(self, A, S, P0, *, max_iter=NEWTON_MAX_ITER, stop=NEWTON_STOP):
        """Newton-Kleinman in correction form from P0.

        Returns (P, iterations, relative residual, R, PSP, PS, usable) with the
        residual terms of the returned P. ``usable`` is False only when an iterate
        is not finite or a Lyapunov system is singular; whether P is accepted is
        for ``check`` (``hinf.judge``, the backward error) to say, not for the
        relative residual, whose rounding floor can exceed any fixed threshold on
        an ill-conditioned problem (it stagnated at 0.5-1.3e-9 on the issue's 2x2
        reproducer, whose backward error is at the rounding level).
        """
        n = self.n
        N = n * (n + 1) // 2
        P = np.array(P0, dtype=float)
        it = 0
        while True:
            R, res, PSP, PS = self.residual(A, S, P)
            if not math.isfinite(res):
                return P, it, res, R, PSP, PS, False
            if res <= stop or it == max_iter:
                return P, it, res, R, PSP, PS, True
            it += 1
            Ac = A - PS.T  # A - S P  (S, P symmetric)
            M = (self.T @ Ac.ravel()).reshape((N, N), order="F")
            _, _, d, info = lapack.dgesv(M, R.ravel()[self.sel], overwrite_a=1, overwrite_b=1)
            if info != 0:
                return P, it, res, R, PSP, PS, False
            P -= d[self.unpack].reshape(n, n)  # Ac' D + D Ac = -R(P)

    def check(self, A, P, res, R, PSP, PS):
        """``hinf.judge`` on P; returns None or the failed condition.

        ``R``, ``PSP`` are the residual terms of this P (from ``newton``; ``res`` and
        ``PS`` are not needed by the judge), ``self.S`` the S they were made with.
        """
        return judge(A, self.Q, self.S, P, R, PSP)[0]

    def solve(self, A, B, P_warm, rho):
        S = self.S_matrix(B, rho)
        P, its, res, R, PSP, PS, ok = self.newton(A, S, P_warm)
        if not ok:
            self.last_failure = "Newton iterate not finite or singular Lyapunov system"
            return None
        failed = self.check(A, P, res, R, PSP, PS)
        if failed is not None:
            self.last_failure = failed
            return None
        return P, its


FUSED_ITERATIONS = 3  # Newton steps inside the fused CasADi step (continued in NumPy if needed)

#: The fused step's "verdict" output: its P passes every check; the residual is above
#: NEWTON_STOP (continue Newton in NumPy); P fails a check (not finite, not symmetric,
#: not positive definite); the Lyapunov certificate is inconclusive (eig decides).
VERDICT_ACCEPT, VERDICT_CONTINUE, VERDICT_REJECT, VERDICT_EIG = 0.0, 1.0, 2.0, 3.0

#: What evaluates the fused step (``FastHinfController.evaluation``): the step compiled
#: to C (crane_ctrl.compiled, cached per machine), or CasADi's MX virtual machine.
EVAL_COMPILED = "compiled C"
EVAL_VM = "CasADi VM"

_FUSED_CACHE = {}


def _fused_cached(Q, r, L, compiled: bool = True):
    """(fused step Function, evaluation) once per (Q, r, L, compiled): the step compiled
    to C when ``compiled`` and a C compiler works, else CasADi's VM with the reason
    (graph construction costs ~50 ms, a first compile a few seconds; then cached)."""
    key = (Q.shape, Q.tobytes(), float(r), L.shape, L.tobytes(), bool(compiled))
    if key not in _FUSED_CACHE:
        _FUSED_CACHE[key] = _fused_build(Q, r, L, compiled)
    return _FUSED_CACHE[key]


def _fused_build(Q, r, L, compiled):
    if compiled:
        try:
            (f,) = compiled_c.compiled_functions(
                [fused_step_function(Q, r, L, solver=LU_SOLVER_C)], "hinf_fast_step",
                compiled_c.FAST_OPT_FLAGS)
            return f, EVAL_COMPILED
        except CBackendError as e:  # no compiler, a failed build: the same step in the VM
            return fused_step_function(Q, r, L), f"{EVAL_VM} (not compiled: {e})"
    return fused_step_function(Q, r, L), EVAL_VM


#: The Newton step's 21 x 21 Lyapunov system in the compiled step: LAPACK's LU (what
#: ``ca.solve(.., "lapacklu")`` runs in the VM) cannot be code-generated, so the
#: compiled step solves it with this C body (LU with partial pivoting, the algorithm
#: of LAPACK dgetf2 + dgetrs, unblocked) inlined by CasADi's code generator. An exactly
#: zero pivot (singular system) gives NaN, which the residual test then rejects.
LU_SOLVER_C = "crane_lu_solve"
_LU_BODY = """{
  casadi_real a[%(nn)d], x[%(n)d], t, piv, *ck, *cj;
  int i, j, k, p, singular = 0;
  for (i = 0; i < %(nn)d; ++i) a[i] = M[i];
  for (i = 0; i < %(n)d; ++i) x[i] = b[i];
  for (k = 0; k < %(n)d; ++k) {
    ck = a + k * %(n)d; /* column k */
    p = k; /* pivot row: the first largest |a_ik|, i >= k (idamax) */
    for (i = k + 1; i < %(n)d; ++i) if (fabs(ck[i]) > fabs(ck[p])) p = i;
    piv = ck[p];
    if (piv == 0.0) singular = 1;
    if (p != k) { /* swap rows k and p (dlaswp) */
      for (j = 0; j < %(nn)d; j += %(n)d) { t = a[k + j]; a[k + j] = a[p + j]; a[p + j] = t; }
      t = x[k]; x[k] = x[p]; x[p] = t;
    }
    for (i = k + 1; i < %(n)d; ++i) ck[i] /= piv;
    for (j = k + 1; j < %(n)d; ++j) { /* rank-1 update of the trailing columns */
      cj = a + j * %(n)d;
      t = cj[k];
      for (i = k + 1; i < %(n)d; ++i) cj[i] -= ck[i] * t;
    }
  }
  for (k = 0; k < %(n)d; ++k) /* L y = P b, L unit lower triangular */
    for (i = k + 1; i < %(n)d; ++i) x[i] -= a[i + k * %(n)d] * x[k];
  for (k = %(n)d - 1; k >= 0; --k) { /* U d = y */
    x[k] /= a[k + k * %(n)d];
    for (i = 0; i < k; ++i) x[i] -= x[k] * a[i + k * %(n)d];
  }
  for (i = 0; i < %(n)d; ++i) d[i] = singular ? NAN : x[i];
}"""


@lru_cache(maxsize=None)
def _lu_solve_function(n: int) -> ca.Function:
    """(M (n, n) dense, b (n,)) -> d = M^-1 b as C code for CasADi's code generator only
    (``jit=False``: it is never compiled or evaluated on its own)."""
    return ca.Function.jit(LU_SOLVER_C, _LU_BODY % {"n": n, "nn": n * n}, ["M", "b"], ["d"],
                           [ca.Sparsity.dense(n, n), ca.Sparsity.dense(n, 1)],
                           [ca.Sparsity.dense(n, 1)], {"jit": False})


@lru_cache(maxsize=None)
def _min_pivot_function(n: int) -> ca.Function:
    """SX Function (n x n) -> the smallest pivot d_j of its LDL' factorisation without
    pivoting, read from the lower triangle. d_j is the ratio of consecutive leading
    principal minors, so min d_j > 0 iff the matrix is positive definite: the test of
    a Cholesky factorisation (LAPACK dpotrf), without its square roots, inside the
    fused step (one SX call instead of a Python LAPACK call per matrix)."""
    A = ca.SX.sym("A", n, n)
    L = [[None] * n for _ in range(n)]
    d = []
    for j in range(n):
        d.append(A[j, j] - sum((L[j][k] ** 2 * d[k] for k in range(j)), ca.SX(0)))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)),
                                     ca.SX(0))) / d[j]
    low = d[0]
    for dj in d[1:]:  # once a pivot is <= 0 the minimum is too, whatever follows
        low = ca.fmin(low, dj)
    return ca.Function("min_ldl_pivot", [A], [low])


def fused_step_function(Q, r, L, n_iter=FUSED_ITERATIONS, solver="lapacklu") -> ca.Function:
    """One CasADi Function for the whole warm-started control step.

    (x, u_prev, p, x_d, u_ff, P0, rho) -> (P, K, u, res, W, Ac, A, B, asym, pabs,
    pivot_P, pivot_W, verdict): linearise
    (generated ``linearize``, Eqs 33-34), S of Eq 49, ``n_iter`` Newton-Kleinman
    corrections from P0 (the 21 x 21 Lyapunov system solved by LAPACK LU inside
    CasADi), the relative residual ``res`` of the final P, the Lyapunov
    certificate ``W = Q + PSP - R - 2cP`` and ``Ac = A - SP`` for the Hurwitz
    check, K = (1/r) B'P (Eq 48) and u = u_ff - K (x - x_d); the check terms of P
    (max(P - P'), max|P|, the smallest LDL' pivots of P and W) and ``verdict``, the
    outcome of the checks of :meth:`FastHinfController._warm` on them (one of the
    ``VERDICT_*`` values), which Python reads and acts on.

    ``solver``: "lapacklu" (CasADi's LAPACK LU, VM only) or ``LU_SOLVER_C`` (the C LU
    of ``_lu_solve_function``, for code generation only: that Function cannot be
    evaluated by the VM).
    """
    n = NX
    N = n * (n + 1) // 2
    T, sel, unpack = _lyapunov_tensor(n)
    Td = ca.sparsify(ca.DM(T))
    sel, unpack = [int(i) for i in sel], [int(i) for i in unpack]
    Qd, LLt = ca.DM(Q), ca.DM(L @ L.T)
    q_norm = float(np.linalg.norm(Q))
    x, u, p = ca.MX.sym("x", n), ca.MX.sym("u_prev", NU), ca.MX.sym("p", 4)
    xd, uff = ca.MX.sym("x_d", n), ca.MX.sym("u_ff", NU)
    P0, rho = ca.MX.sym("P0", n, n), ca.MX.sym("rho")
    A, B = model.function("linearize")(x, u, p)
    S = (2.0 / r) * ca.mtimes(B, B.T) - LLt / (rho * rho)  # Eq 49

    def residual(P):
        AtP = ca.mtimes(A.T, P)
        PS = ca.mtimes(P, S)
        PSP = ca.mtimes(PS, P)
        R = AtP + AtP.T + Qd - PSP
        res = ca.norm_fro(R) / (2 * ca.norm_fro(AtP) + q_norm + ca.norm_fro(PSP))
        return R, res, PSP, PS

    P = P0
    for _ in range(n_iter):
        R, _, _, PS = residual(P)
        Ac = A - PS.T
        M = ca.reshape(ca.mtimes(Td, ca.vec(Ac.T)), N, N)  # Ac'D + D Ac on 21 unknowns
        if solver == LU_SOLVER_C:
            d = _lu_solve_function(N)(ca.densify(M), ca.vec(R)[sel])
        else:
            d = ca.solve(M, ca.vec(R)[sel], solver)
        P = P - ca.reshape(d[unpack], n, n)
    R, res, PSP, PS = residual(P)
    # hinf.hurwitz_margin (same formula)
    c = HURWITZ_REL_MARGIN * (ca.norm_fro(A) + ca.sqrt(ca.norm_fro(S) * q_norm))
    W = Qd + PSP - R - 2 * c * P
    K = ca.mtimes(B.T, P) / r  # Eq 48
    u_out = uff - ca.mtimes(K, x - xd)
    asym = ca.mmax(P - P.T)  # symmetry check terms (exact max on a finite P)
    pabs = ca.mmax(ca.fabs(P))
    piv = _min_pivot_function(n)
    piv_P, piv_W = piv(P), piv(W)
    # The checks of FastHinfController._warm as one number (one read in Python instead
    # of six): residual converged; P finite (its sum, as checks.all_finite's dot), symmetric to
    # 1e-10 relative, positive definite; then the certificate, else the eig test.
    p_ok = ca.logic_and(ca.logic_and(casadi_finite(ca.sum1(ca.sum2(P))),
                                     asym <= 1e-10 * ca.fmax(1.0, pabs)), piv_P > 0)
    verdict = ca.if_else(res <= NEWTON_STOP,
                         ca.if_else(p_ok, ca.if_else(piv_W > 0, VERDICT_ACCEPT, VERDICT_EIG),
                                    VERDICT_REJECT), VERDICT_CONTINUE)
    return ca.Function("hinf_fast_step", [x, u, p, xd, uff, P0, rho],
                       [P, K, u_out, res, W, A - PS.T, A, B, asym, pabs, piv_P, piv_W,
                        verdict],
                       ["x", "u_prev", "p", "x_d", "u_ff", "P0", "rho"],
                       ["P", "K", "u", "res", "W", "Ac", "A", "B", "asym", "pabs",
                        "pivot_P", "pivot_W", "verdict"])


class FastHinfController(HinfControllerBase):
    """``loop.HinfController`` with the fused CasADi step and full checks in Python.

    Same interface and semantics: ``step(x_hat, u_prev, x_d, u_ff, k, t) -> u``
    linearises at (x_hat, u_prev) (Eqs 33-34), solves Eq 49 (Newton warm start
    from the previous P when ``warm_start``, else SciPy), sets
    ``K = (1/r) B'P`` (Eq 48) and returns ``u = u_ff - K (x_hat - x_d)``.
    ``stats`` counts ``newton``, ``fallback`` and ``scipy`` solves like
    ``hinf.solve_hinf_are``; ``failures`` lists held-gain samples
    (``policy="hold"``). The policy, counts and schedule are
    ``controller.HinfControllerBase``'s; this class supplies the numbers.

    A warm step is one call of :func:`fused_step_function` through a zero-copy
    buffer (``FUSED_ITERATIONS`` = 3 Newton corrections); if its residual is above ``NEWTON_STOP``
    the Newton iteration continues in NumPy (:class:`FastRiccati`). The P is
    then checked exactly as ``hinf.check_solution`` does (finite, symmetric,
    Cholesky, residual, Hurwitz margin); on any failure the SciPy solve is used
    and ``stats["fallback"]`` counted.

    ``compiled`` (default True): evaluate the fused step compiled to C
    (``crane_ctrl.compiled``: built once per machine, cached; its Lyapunov systems
    solved by the C LU ``LU_SOLVER_C`` instead of LAPACK's, equal to round-off). When
    no C compiler works, or with ``compiled=False``, CasADi's VM evaluates it.
    ``evaluation`` says which: ``EVAL_COMPILED``, or ``EVAL_VM`` (with the reason
    when compiling failed).
    """

    name = "hinf-fast"

    def __init__(self, params: Params, tuning, *, policy: str = "raise",
                 warm_start: bool = True, rho_schedule=None, compiled: bool = True):
        super().__init__(params, tuning, policy=policy, warm_start=warm_start,
                         rho_schedule=rho_schedule)
        if not isinstance(compiled, bool):
            raise InputError(f"compiled must be True or False; got {compiled!r}")
        self._lin = FastLinearizer(params)
        self._ric = FastRiccati(tuning.Q, tuning.r, tuning.L)
        self._inv_r = 1.0 / tuning.r
        # One flat input and one flat output array, bound once (views below).
        self._f, self.evaluation = _fused_cached(self._ric.Q, self._ric.r,
                                                 np.asarray(tuning.L, dtype=float), compiled)
        # Memory order x, u_prev, x_d, u_ff, p, P0, rho (the function's argument order
        # is x, u_prev, p, x_d, u_ff, P0, rho): the four per-sample vectors are one
        # contiguous head, written by one concatenation per step.
        self._in = np.zeros(NX + NU + NX + NU + NX * NX + 1 + 4)
        self._x, self._u, self._xd, self._uff, self._pv, self._P0, self._rho = \
            split_views(self._in, (NX, NU, NX, NU, 4, NX * NX, 1))
        inputs = (self._x, self._u, self._pv, self._xd, self._uff, self._P0, self._rho)
        self._pv[:] = self.p
        self._in_head = self._in[:2 * (NX + NU)]  # x, u_prev, x_d, u_ff
        self._out = np.zeros(NX * NX + NU * NX + NU + 1 + 2 * NX * NX + NX * NX + NX * NU + 5)
        outs = split_views(self._out, (NX * NX, NU * NX, NU, 1, NX * NX, NX * NX, NX * NX,
                                       NX * NU, 1, 1, 1, 1, 1))
        (self._Pf, self._Kf, self._uf, self._res, self._W, self._Ac, self._A, self._B,
         self._asym, self._pabs, self._pivP, self._pivW, self._verdict) = outs
        self._buf, self._trigger = bind_buffer(self._f, inputs, outs)
        self._PKu = self._out[:NX * NX + NU * NX + NU]  # P, K, u: contiguous outputs
        self._Pm = self._Pf.reshape(NX, NX)  # symmetric: order irrelevant
        self._Wm = self._W.reshape(NX, NX)
        self._Am = self._A.reshape((NX, NX), order="F")
        self._Bm = self._B.reshape((NX, NU), order="F")
        self._Acm = self._Ac.reshape((NX, NX), order="F")

    def step(self, x_hat, u_prev, x_d, u_ff, k: int = 0, t: float = 0.0) -> np.ndarray:
        """``controller.HinfControllerBase.step`` (same contract), with the common case
        (warm start, no rho schedule, no probe of rho itself, the fused step accepted,
        then the tension projection if set) without the base class's dispatch. Any other
        case runs the base class's step, which repeats the (deterministic, side-effect
        free) warm step before its fallback."""
        if self.P is not None and self.warm_start and not self.probes_nominal \
                and self.rho_schedule is None:  # (a schedule is called once per sample)
            rho = self.tuning.rho
            if usable_rho(rho):
                self._load(x_hat, u_prev, x_d, u_ff)  # raises on bad input, as the base
                sol = self._warm(float(rho))
                if sol is not None:
                    self._n_newton += 1
                    self.P, self.K, u = sol
                    return u if self.projection is None else self.project_input(x_hat, u, k)
        return super().step(x_hat, u_prev, x_d, u_ff, k, t)

    def _params_changed(self) -> None:
        self._pv[:] = self.p  # the fused step's and the fallback linearisation's p
        self._lin.p[:] = self.p

    def _load(self, x_hat, u_prev, x_d, u_ff):
        """Validate and copy the four per-sample vectors into the fused step's input."""
        try:  # the common case: four 1-D float64 vectors, one concatenation into place
            if len(x_hat) != NX or len(u_prev) != NU or len(x_d) != NX or len(u_ff) != NU:
                raise ValueError
            # casting="no": anything but float64 (complex, bool, int, object, float32)
            # raises TypeError and is checked one by one below
            np.concatenate((x_hat, u_prev, x_d, u_ff), out=self._in_head, casting="no")
        except (ValueError, TypeError):  # say which input is wrong
            self._x[:] = _check_vector(x_hat, NX, "x_hat")
            self._u[:] = _check_vector(u_prev, NU, "u_prev")
            self._xd[:] = _check_vector(x_d, NX, "x_d")
            self._uff[:] = _check_vector(u_ff, NU, "u_ff")
        if not all_finite(self._in_head):
            for name, arr in (("x_hat", self._x), ("u_prev", self._u), ("x_d", self._xd),
                              ("u_ff", self._uff)):
                if not np.all(np.isfinite(arr)):
                    raise _not_finite(name, arr)

    def _warm(self, rho):
        """Fused Newton step + every check; returns (P, K, u) or None."""
        self._P0[:] = self.P.ravel()
        self._rho[0] = rho
        try:
            self._trigger()
        except RuntimeError:  # the VM's LAPACK LU refuses a singular Lyapunov system
            return None
        verdict = self._verdict[0]
        if verdict == VERDICT_ACCEPT:
            return self._accepted()
        if verdict == VERDICT_CONTINUE:  # continue the Newton iteration in NumPy
            ric = self._ric
            A, B = self._Am, self._Bm
            S = ric.S_matrix(B, rho)
            P, _, res, R, PSP, PS, ok = ric.newton(A, S, self._Pm, max_iter=NEWTON_MAX_ITER
                                                   - FUSED_ITERATIONS)
            if not ok or ric.check(A, P, res, R, PSP, PS) is not None:
                return None
            K = (B.T @ P) * self._inv_r  # Eq 48
            return P, K, self._uff - K @ (self._x - self._xd)
        # The checks of hinf.check_solution on the fused step's P, made in its graph
        # (see fused_step_function): finite, symmetric (max(P - P') against max|P|),
        # positive definite (smallest LDL' pivot); the backward error < hinf.BACKWARD_TOL
        # is implied by res <= NEWTON_STOP (backward error <= relative residual: its
        # denominator is the larger one).
        if verdict == VERDICT_REJECT:
            return None
        # VERDICT_EIG: the Lyapunov certificate is inconclusive; the eigenvalues decide
        c = hurwitz_margin(self._Am, self._ric.Q, self._ric.S_matrix(self._Bm, rho))
        wr, _, _, _, info = lapack.dgeev(self._Acm, compute_vl=0, compute_vr=0)
        if info != 0 or not wr.max() < -c:
            return None
        return self._accepted()

    def _accepted(self):
        """(P, K, u) of the fused step: views of one fresh array (one copy, not three)."""
        PKu = self._PKu.copy()
        return (PKu[:NX * NX].reshape(NX, NX), PKu[NX * NX:-NU].reshape((NU, NX), order="F"),
                PKu[-NU:])

    def _solve(self, rho, k: int) -> np.ndarray:
        """The warm fused step if it passes every check, else the SciPy solve."""
        if self.warm_start and self.P is not None and usable_rho(rho):
            sol = self._warm(float(rho))
            if sol is not None:
                self._n_newton += 1
                self.P, self.K, u = sol
                return u
            self._count("fallback")
        A, B = self._lin(self._x, self._u)  # (x*, u*) = (xhat(k), u(k-1)), Eqs 33-34
        self._scipy_solve(A, B, rho)
        return self._law()

    def _law(self) -> np.ndarray:
        return self._uff - self.K @ (self._x - self._xd)


__all__ = ["FastHinfController", "FastLinearizer", "FastPlant", "FastRiccati"]
