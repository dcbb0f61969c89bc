"""The paper's H-infinity Riccati equation (Eq 49 / 57), solved and checked.

    A'P + PA + Q - P S P = 0,   S = (2/r) B B' - (1/rho^2) L L',   K = (1/r) B'P.

Two solvers give the same P: the reference maps the equation onto
``scipy.linalg.solve_continuous_are(A, [B L], Q, diag(r/2 I, -rho^2 I))``
(Hamiltonian/Schur method; SciPy accepts the indefinite R), and the fast path
(`solve_hinf_are(..., P_warm=P)`) runs Newton-Kleinman iterations on the 21
symmetric unknowns from the previous sample's solution, falling back to the
reference when they do not converge. Every solution, whichever solver made
it, goes through the same checks before it is returned (`check_solution`).

Note on the gain: the paper's K = (1/r) B'P is half the LQR gain for
R = r/2, whose Riccati equation is the rho -> infinity limit of Eq 49. The
closed loop A - B K is nevertheless Hurwitz: (A - BK)'P + P(A - BK) =
-Q - (1/rho^2) P L L' P < 0 with P > 0.
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .errors import RiccatiError

RESIDUAL_TOL = 1e-9  # relative residual every returned solution must meet
HURWITZ_MARGIN = 1e-9  # max Re(eig) must be below -margin * max(1, ||A||)
NEWTON_MAX_ITER = 8


@dataclass(frozen=True)
class HinfResult:
    """A validated solution of Eq 49.

    P : (n, n) symmetric positive definite; K : (m, n) = (1/r) B'P (Eq 48);
    residual : relative residual; closed_loop_eigs : eig(A - B K) (the loop the
    controller runs); riccati_eigs : eig(A - S P) (stabilising-solution test);
    solver : "scipy" or "newton"; iterations : Newton iterations (0 for scipy).
    """

    P: np.ndarray
    K: np.ndarray
    residual: float
    closed_loop_eigs: np.ndarray
    riccati_eigs: np.ndarray
    solver: str = "scipy"
    iterations: int = 0


def _matrix(value, name, shape=None):
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or (shape is not None and arr.shape != shape):
        want = f"({shape[0]}, {shape[1]})" if shape else "a 2-D shape"
        raise ValueError(f"{name} must have shape {want}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got non-finite entries")
    return arr


def _positive(value, name):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number; got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite positive number; got {value!r}")
    return v


def validate_problem(A, B, Q, r, rho, L):
    """asarray + shape/finiteness/PSD checks, scipy.linalg style. Returns arrays."""
    A = _matrix(A, "A")
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square; got {A.shape}")
    B = _matrix(B, "B")
    if B.shape[0] != n:
        raise ValueError(f"B must have shape ({n}, m); got {B.shape}")
    Q = _matrix(Q, "Q", (n, n))
    if not np.allclose(Q, Q.T, rtol=0, atol=1e-12 * max(1.0, np.abs(Q).max())):
        raise ValueError("Q must be symmetric; got Q - Q' with max |entry| "
                         f"{np.abs(Q - Q.T).max():.3g}")
    if np.linalg.eigvalsh(Q).min() < -1e-12 * max(1.0, np.abs(Q).max()):
        raise ValueError(f"Q must be positive semi-definite; got min eigenvalue "
                         f"{np.linalg.eigvalsh(Q).min():.3g}")
    r = _positive(r, "r")
    rho = _positive(rho, "rho")
    L = np.eye(n) if L is None else _matrix(L, "L")
    if L.shape[0] != n:
        raise ValueError(f"L must have shape ({n}, k); got {L.shape}")
    return A, B, Q, r, rho, L


def riccati_S(B, L, r, rho):
    """S = (2/r) B B' - (1/rho^2) L L' (Eq 49)."""
    return (2.0 / r) * B @ B.T - (1.0 / rho**2) * L @ L.T


def relative_residual(A, Q, S, P):
    """||A'P + PA + Q - PSP||_F over the sum of the terms' norms."""
    AtP = A.T @ P
    PSP = P @ S @ P
    res = AtP + AtP.T + Q - PSP
    scale = 2 * np.linalg.norm(AtP) + np.linalg.norm(Q) + np.linalg.norm(PSP)
    return float(np.linalg.norm(res) / max(scale, np.finfo(float).tiny))


def check_solution(A, B, Q, r, rho, L, P, *, solver="scipy", iterations=0) -> HinfResult:
    """Run every check on a candidate P; raise RiccatiError naming the failed one."""
    def fail(condition, detail):
        raise RiccatiError(f"no valid H-infinity Riccati solution for rho={rho:g}: "
                           f"{condition} ({detail})", rho=rho, condition=condition)

    if not np.all(np.isfinite(P)):
        fail("P not finite", "solver returned inf/nan")
    asym = np.abs(P - P.T).max()
    if asym > 1e-10 * max(1.0, np.abs(P).max()):
        fail("P not symmetric", f"max |P - P'| = {asym:.3g}")
    P = 0.5 * (P + P.T)
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        fail("P not positive definite", f"min eigenvalue {np.linalg.eigvalsh(P).min():.3g}")
    S = riccati_S(B, L, r, rho)
    residual = relative_residual(A, Q, S, P)
    if not residual < RESIDUAL_TOL:
        fail("residual too large", f"relative residual {residual:.3g} >= {RESIDUAL_TOL:g}")
    riccati_eigs = np.linalg.eigvals(A - S @ P)
    margin = HURWITZ_MARGIN * max(1.0, np.linalg.norm(A))
    if riccati_eigs.real.max() >= -margin:
        fail("A - S P not Hurwitz", f"max Re(eig) = {riccati_eigs.real.max():.3g}")
    K = (B.T @ P) / r  # Eq 48
    closed = np.linalg.eigvals(A - B @ K)
    return HinfResult(P=P, K=K, residual=residual, closed_loop_eigs=closed,
                      riccati_eigs=riccati_eigs, solver=solver, iterations=iterations)


def _scipy_solve(A, B, Q, r, rho, L):
    n, m = B.shape
    k = L.shape[1]
    R = np.zeros((m + k, m + k))
    R[:m, :m] = (r / 2.0) * np.eye(m)
    R[m:, m:] = -(rho**2) * np.eye(k)
    return sla.solve_continuous_are(A, np.hstack([B, L]), Q, R)


# Newton-Kleinman on the symmetric unknowns: vec(P) = D p, p the n(n+1)/2
# entries of the lower triangle; E picks them back out of vec(.).
def _duplication(n):
    idx = [(i, j) for j in range(n) for i in range(j, n)]
    D = np.zeros((n * n, len(idx)))
    E = np.zeros((len(idx), n * n))
    for c, (i, j) in enumerate(idx):
        D[i + n * j, c] = 1.0
        D[j + n * i, c] = 1.0
        E[c, i + n * j] = 1.0
    return D, E


_DUP_CACHE = {}


def newton_kleinman(A, Q, S, P0, *, max_iter=NEWTON_MAX_ITER, tol=1e-13):
    """Newton iterations for A'P + PA + Q - PSP = 0 from P0.

    Each step solves the Lyapunov equation Ac'X + X Ac = -(Q + P S P),
    Ac = A - S P, as a linear system in the n(n+1)/2 symmetric unknowns.
    Returns (P, iterations, converged).
    """
    n = A.shape[0]
    if n not in _DUP_CACHE:
        _DUP_CACHE[n] = _duplication(n)
    D, E = _DUP_CACHE[n]
    eye = np.eye(n)
    P = P0
    for it in range(1, max_iter + 1):
        Ac = A - S @ P
        # vec(Ac' X + X Ac) = (I kron Ac' + Ac' kron I) vec(X)
        lyap = np.kron(eye, Ac.T) + np.kron(Ac.T, eye)
        rhs = -(Q + P @ S @ P)
        try:
            p = np.linalg.solve(E @ lyap @ D, E @ rhs.reshape(-1, order="F"))
        except np.linalg.LinAlgError:
            return P, it, False
        P_new = (D @ p).reshape(n, n, order="F")
        step = np.abs(P_new - P).max()
        P = P_new
        if not np.all(np.isfinite(P)):
            return P, it, False
        if step <= tol * max(1.0, np.abs(P).max()):
            return P, it, True
    return P, max_iter, relative_residual(A, Q, S, P) < RESIDUAL_TOL


def solve_hinf_are(A, B, Q, *, r, rho, L=None, P_warm=None, explain=True,
                   stats=None) -> HinfResult:
    """Symmetric stabilising solution of Eq 49 with the gain K = (1/r) B'P.

    Parameters
    ----------
    A : (n, n) array_like;  B : (n, m) array_like;  Q : (n, n) symmetric PSD
    r, rho : float > 0
    L : (n, k) array_like, default identity (disturbance input matrix)
    P_warm : (n, n) array_like or None
        Previous sample's P: Newton-Kleinman from it (fast path), with the
        SciPy solve as fallback. None: SciPy's Hamiltonian solve directly.
    explain : bool
        On failure, search the smallest feasible rho to name it in the error.
    stats : dict or None
        If given, counts ``newton``, ``fallback`` and ``scipy`` solves.

    Returns
    -------
    HinfResult

    Raises
    ------
    RiccatiError
        No valid solution: names rho, the failed condition and (explain=True)
        the smallest feasible rho.
    ValueError
        Bad shapes, non-finite entries, Q not symmetric PSD, r or rho <= 0.

    Notes
    -----
    Paper Eqs 48-49 (and 57-58).
    """
    A, B, Q, r, rho, L = validate_problem(A, B, Q, r, rho, L)
    if P_warm is not None:
        P_warm = _matrix(P_warm, "P_warm", A.shape)
        S = riccati_S(B, L, r, rho)
        P, iters, ok = newton_kleinman(A, Q, S, P_warm)
        if ok:
            try:
                result = check_solution(A, B, Q, r, rho, L, P, solver="newton",
                                        iterations=iters)
                if stats is not None:
                    stats["newton"] = stats.get("newton", 0) + 1
                return result
            except RiccatiError:
                pass  # Newton can land on a non-stabilising root: use the reference
        if stats is not None:
            stats["fallback"] = stats.get("fallback", 0) + 1
    try:
        try:
            P = _scipy_solve(A, B, Q, r, rho, L)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise RiccatiError(
                f"no valid H-infinity Riccati solution for rho={rho:g}: Hamiltonian has "
                f"eigenvalues on the imaginary axis ({exc})", rho=rho,
                condition="no stabilising solution") from None
        result = check_solution(A, B, Q, r, rho, L, P)
        if stats is not None:
            stats["scipy"] = stats.get("scipy", 0) + 1
        return result
    except RiccatiError as exc:
        if explain:
            try:
                exc.min_rho = min_rho(A, B, Q, r=r, L=L)
                exc.args = (f"{exc.args[0]}; smallest feasible rho here is about "
                            f"{exc.min_rho:.6g}",)
            except RiccatiError:
                exc.args = (f"{exc.args[0]}; no feasible rho found up to 1e6",)
        raise


def is_feasible(A, B, Q, *, r, rho, L=None) -> bool:
    try:
        solve_hinf_are(A, B, Q, r=r, rho=rho, L=L, explain=False)
        return True
    except RiccatiError:
        return False


def min_rho(A, B, Q, *, r, L=None, rtol=1e-6, rho_max=1e6) -> float:
    """Smallest rho with a valid solution at this operating point (bisection).

    Feasibility is monotone in rho (a larger rho penalises the disturbance
    more). Returns the feasible end of the final bracket, so
    ``solve_hinf_are(..., rho=min_rho(...))`` succeeds.

    Raises RiccatiError if even rho_max is infeasible (e.g. (A, B) not
    stabilisable).
    """
    A, B, Q, r, _, L = validate_problem(A, B, Q, r, 1.0, L)
    hi = 1.0
    while not is_feasible(A, B, Q, r=r, rho=hi, L=L):
        hi *= 4.0
        if hi > rho_max:
            raise RiccatiError(f"no feasible rho up to {rho_max:g}", rho=hi,
                               condition="infeasible for every rho")
    lo = hi / 4.0 if hi > 1.0 else 1.0
    while is_feasible(A, B, Q, r=r, rho=lo, L=L):
        hi = lo
        lo /= 4.0
        if lo < 1e-12:
            return hi
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if is_feasible(A, B, Q, r=r, rho=mid, L=L):
            hi = mid
        else:
            lo = mid
    return hi
