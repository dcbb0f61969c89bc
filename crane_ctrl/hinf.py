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

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from .checks import finite_matrix, positive, symmetric
from .errors import InputError, RiccatiError

# Acceptance (one judge for every solver: check_solution here, FastRiccati.check and
# the fused step in fast.py, riccati_core in csrc/crane_hinf.c):
BACKWARD_TOL = 1e-12  # backward error of every returned P (see backward_error)
HURWITZ_REL_MARGIN = 1e-8  # Re eig(A - SP) < -c, c = this * (||A|| + sqrt(||S|| ||Q||))
# Newton's own stopping rule (not an acceptance test): at the iteration cap an
# iterate whose relative_residual is below this is handed to the judge.
RESIDUAL_TOL = 1e-9
NEWTON_MAX_ITER = 8
REFINE_MAX_STEPS = 3  # Newton refinement steps of a cold solve, while they help
# ... and only while the backward error is above this (rounding level, ~ 10 n eps):
# below it the computed residual is rounding noise, and a Newton step moves P along
# the CARE's ill-conditioned directions (measured near the bound: Schur's P 1e-11
# from the 50-digit reference, one Newton step later 5e-9).
REFINE_FLOOR = 1e-14
STRUCTURAL_TOL = 1e-10  # relative singular value of a PBH test matrix taken as 0
WEIGHT_MIN = 1e-150  # smallest r and rho accepted: 2/r, 1/rho^2 <= 1e300 (no overflow)
AXIS_TOL = 1e-8  # |Re lambda| <= this * max(1, ||A||): a mode of A on the imaginary axis


@dataclass(frozen=True)
class HinfResult:
    """A validated solution of Eq 49.

    P : (n, n) symmetric positive definite; K : (m, n) = (1/r) B'P (Eq 48);
    residual : relative residual (`relative_residual`); closed_loop_eigs :
    eig(A - B K) (the loop the controller runs); riccati_eigs : eig(A - S P)
    (stabilising-solution test); solver : "scipy", "hamiltonian" or "newton";
    iterations : Newton iterations (0 for a cold solve); backward_error : the
    acceptance measure (`backward_error`, < BACKWARD_TOL); condition : an upper
    estimate of the relative condition number of the CARE at P (`care_condition`;
    cold solves only, NaN for the warm Newton path, where it would cost more than
    the solve), so that ||P - P_exact|| / ||P|| <~ condition * backward_error; margin : the
    Hurwitz margin c the closed loop A - S P was held to.
    """

    P: np.ndarray
    K: np.ndarray
    residual: float
    closed_loop_eigs: np.ndarray
    riccati_eigs: np.ndarray
    solver: str = "scipy"
    iterations: int = 0
    backward_error: float = float("nan")
    condition: float = float("nan")
    margin: float = float("nan")


@dataclass(frozen=True)
class FeasibilityBound:
    """The smallest feasible rho (Eq 49), bracketed: ``lower < rho* <= rho``.

    rho : smallest rho that passed the feasibility test; lower : largest rho that
    failed it (0.0 if every rho tried down to 1e-12 * rho passed); rel_accuracy :
    (rho - lower) / rho, the bracket's relative width; tests : test evaluations.
    """

    rho: float
    lower: float
    rel_accuracy: float
    tests: int


def validate_problem(A, B, Q, r, rho, L):
    """asarray + shape/finiteness/PSD checks, scipy.linalg style. Returns arrays.

    Real-valued matrices only (`checks.real_array`); Q under the one symmetry
    rule (`checks.symmetric`: accepted and symmetrised within ``SYM_RTOL``,
    refused beyond) and PSD; r and rho real numbers >= WEIGHT_MIN (not bool;
    rho may be as large as 1e308: the LQR limit).
    Raises InputError (a ValueError) naming the value.
    """
    A = finite_matrix(A, "A")
    n = A.shape[0]
    if A.shape != (n, n):
        raise InputError(f"A must be square; got {A.shape}")
    B = finite_matrix(B, "B")
    if B.shape[0] != n:
        raise InputError(f"B must have shape ({n}, m); got {B.shape}")
    Q = symmetric(finite_matrix(Q, "Q", (n, n)), "Q", definite="psd")
    r, rho = positive(r, "r"), positive(rho, "rho")
    for name, v in (("r", r), ("rho", rho)):
        if v < WEIGHT_MIN:
            raise InputError(f"{name} must be >= {WEIGHT_MIN:g} (2/r and 1/rho^2 must stay "
                             f"representable); got {v!r}")
    L = np.eye(n) if L is None else finite_matrix(L, "L")
    if L.shape[0] != n:
        raise InputError(f"L must have shape ({n}, k); got {L.shape}")
    return A, B, Q, r, rho, L


def riccati_S(B, L, r, rho):
    """S = (2/r) B B' - (1/rho^2) L L' (Eq 49); rho = inf gives the LQR limit.

    (1/rho)^2, not 1/rho^2: rho^2 overflows (OverflowError) above rho ~ 1e154,
    where the term simply underflows to the LQR limit.
    """
    return (2.0 / r) * B @ B.T - (1.0 / rho) ** 2 * L @ L.T


def relative_residual(A, Q, S, P):
    """||A'P + PA + Q - PSP||_F over the sum of the terms' norms (Newton's stop rule)."""
    AtP = A.T @ P
    PSP = P @ S @ P
    res = AtP + AtP.T + Q - PSP
    scale = 2 * np.linalg.norm(AtP) + np.linalg.norm(Q) + np.linalg.norm(PSP)
    return float(np.linalg.norm(res) / max(scale, np.finfo(float).tiny))


def backward_error(A, Q, S, P, R=None):
    """Normwise backward error of P as a solution of A'P + PA + Q - PSP = 0 (Eq 49).

    ``||R||_F / (||Q||_F + 2 ||A||_F ||P||_F + ||S||_F ||P||_F^2)`` with
    R = A'P + PA + Q - PSP (computed if not given). P solves exactly a CARE whose
    A, Q, S are perturbed by about this relative amount. The denominator bounds
    every term of R by the norms of its factors, so the rounding made computing R
    (in P S P, in S itself) is at most a few n * eps of it and cannot pass for a
    residual; and a large P cannot hide a residual behind ||A'P|| + ||PSP|| that
    cancel (the old relative residual's weakness).
    """
    if R is None:
        AtP = A.T @ P
        R = AtP + AtP.T + Q - P @ S @ P
    nP = math.sqrt(np.vdot(P, P))
    scale = (math.sqrt(np.vdot(Q, Q)) + 2.0 * math.sqrt(np.vdot(A, A)) * nP
             + math.sqrt(np.vdot(S, S)) * nP * nP)
    return math.sqrt(np.vdot(R, R)) / max(scale, np.finfo(float).tiny)


def hurwitz_margin(A, Q, S):
    """c = HURWITZ_REL_MARGIN * (||A||_F + sqrt(||S||_F ||Q||_F)): A - S P must have
    every eigenvalue left of -c.

    ||A|| + sqrt(||S|| ||Q||) is the size of the Hamiltonian [A, -S; -Q, -A'] after
    the similarity diag(I, a I) that balances its off-diagonal blocks (its
    eigenvalues, among them eig(A - SP), do not depend on a): the margin scales
    with the problem, not with ||A|| alone.
    """
    return HURWITZ_REL_MARGIN * (math.sqrt(np.vdot(A, A))
                                 + math.sqrt(math.sqrt(np.vdot(S, S)) * math.sqrt(np.vdot(Q, Q))))


def judge(A, Q, S, P, R=None, PSP=None):
    """THE acceptance test of a candidate P (every solver uses it; C mirrors it).

    Returns ``(failed, detail, backward_error, margin)``; ``failed`` is None when P
    is accepted, else the name of the failed condition ("P not finite", "P not
    symmetric", "P not positive definite", "backward error too large",
    "A - S P not Hurwitz"). R = A'P + PA + Q - PSP and PSP may be passed when
    already computed. Order: finite, symmetric (1e-10 relative), positive
    definite (Cholesky), backward error < BACKWARD_TOL, A - SP Hurwitz with
    margin c (`hurwitz_margin`).

    Hurwitz test: the identity (Ac + cI)'P + P(Ac + cI) = -(Q + PSP - R - 2cP),
    Ac = A - SP, holds exactly, so if W = Q + PSP - R - 2cP is positive definite
    (Cholesky), then P > 0 and Lyapunov's theorem put every eigenvalue of Ac
    left of -c. The certificate is sufficient only; when it fails, the
    eigenvalues of Ac (LAPACK dgeev) decide.
    """
    if not np.all(np.isfinite(P)):
        return "P not finite", "solver returned inf/nan", math.nan, math.nan
    asym = float(np.abs(P - P.T).max())
    if asym > 1e-10 * max(1.0, float(np.abs(P).max())):
        return "P not symmetric", f"max |P - P'| = {asym:.3g}", math.nan, math.nan
    _, info = lapack.dpotrf(P)
    if info != 0:
        return ("P not positive definite",
                f"min eigenvalue {np.linalg.eigvalsh(0.5 * (P + P.T)).min():.3g}",
                math.nan, math.nan)
    if PSP is None:
        PSP = P @ S @ P
    if R is None:
        AtP = A.T @ P
        R = AtP + AtP.T + Q - PSP
    be = backward_error(A, Q, S, P, R)
    c = hurwitz_margin(A, Q, S)
    if not be < BACKWARD_TOL:
        return ("backward error too large", f"backward error {be:.3g} >= {BACKWARD_TOL:g}",
                be, c)
    W = Q + PSP - R - (2.0 * c) * P
    _, info = lapack.dpotrf(W)
    if info == 0:
        return None, "", be, c
    wr, _, _, _, info = lapack.dgeev(A - S @ P, compute_vl=0, compute_vr=0)
    if info != 0 or not wr.max() < -c:
        return ("A - S P not Hurwitz",
                f"max Re(eig) = {wr.max():.3g}, margin {c:.3g}", be, c)
    return None, "", be, c


def care_condition(A, Q, S, P):
    """Estimated relative condition number of the CARE A'P + PA + Q - PSP = 0 at P.

    ``||Omega^-1||_2 (||Q|| + 2||A|| ||P|| + ||S|| ||P||^2) / ||P||`` (Frobenius
    norms), Omega the Lyapunov operator X -> Ac'X + X Ac, Ac = A - SP, as an
    n^2 x n^2 Kronecker matrix (its smallest singular value: exact for n <= 8; for
    larger n estimated by 8 power-iteration steps of Bartels-Stewart solves).
    First-order: a backward error e in (A, Q, S) moves P by at most about
    condition * e relative. It bounds Sun's condition number
    (||Omega^-1|| ||Q|| + ||Omega^-1 Theta|| ||A|| + ||Omega^-1 Pi|| ||S||) / ||P||,
    Theta(E) = E'P + PE, Pi(E) = PEP, from above (||Theta|| <= 2||P||,
    ||Pi|| <= ||P||^2) at the cost of one SVD instead of three.
    """
    n = A.shape[0]
    Ac = A - S @ P
    nP = float(np.linalg.norm(P))
    scale = (np.linalg.norm(Q) + 2 * np.linalg.norm(A) * nP + np.linalg.norm(S) * nP**2)
    if n <= 8:  # exact: smallest singular value of the n^2 x n^2 Kronecker matrix
        eye = np.eye(n)
        smin = float(sla.svdvals(np.kron(eye, Ac.T) + np.kron(Ac.T, eye))[-1])
        inv_norm = math.inf if smin == 0.0 else 1.0 / smin
    else:  # power iteration on Omega^-T Omega^-1 (Bartels-Stewart solves), a lower estimate
        X = np.ones((n, n)) / n
        inv_norm = 0.0
        try:
            for _ in range(8):
                Y = sla.solve_continuous_lyapunov(Ac.T, X)  # Omega^-1: Ac'Y + Y Ac = X
                X = sla.solve_continuous_lyapunov(Ac, Y)  # Omega^-T: Ac X + X Ac' = Y
                inv_norm = math.sqrt(np.linalg.norm(X) / np.linalg.norm(Y)) if np.any(Y) else 0.0
                X = X / max(np.linalg.norm(X), np.finfo(float).tiny)
        except (np.linalg.LinAlgError, ValueError):
            inv_norm = math.inf
    if nP == 0.0 or not math.isfinite(inv_norm):
        return math.inf
    return float(inv_norm * scale / nP)


def _fail(rho, condition, detail):
    return RiccatiError(f"no valid H-infinity Riccati solution for rho={rho:g}: "
                        f"{condition} ({detail})", rho=rho, condition=condition)


def check_solution(A, B, Q, r, rho, L, P, *, solver="scipy", iterations=0) -> HinfResult:
    """`judge` a candidate P; raise RiccatiError naming the failed check, else HinfResult."""
    S = riccati_S(B, L, r, rho)
    failed, detail, be, c = judge(A, Q, S, P)
    if failed is not None:
        raise _fail(rho, failed, detail)
    P = 0.5 * (P + P.T)
    K = (B.T @ P) / r  # Eq 48
    return HinfResult(P=P, K=K, residual=relative_residual(A, Q, S, P),
                      closed_loop_eigs=np.linalg.eigvals(A - B @ K),
                      riccati_eigs=np.linalg.eigvals(A - S @ P), solver=solver,
                      iterations=iterations, backward_error=be,
                      condition=(math.nan if solver == "newton"
                                 else care_condition(A, Q, S, P)), margin=c)


def _scipy_solve(A, B, Q, r, rho, L):
    """Eq 49 by SciPy's CARE with B -> [sqrt(2/r) B, L/rho], R -> diag(I, -I).

    The same equation as B -> [B, L], R -> diag(r/2 I, -rho^2 I) (STYLE.md), scaled
    so that R is +-I: SciPy's conditioning test of R then never fails (unscaled it
    rejects every rho above about 5e7 sqrt(r), where Eq 49 tends to LQR).
    """
    m, k = B.shape[1], L.shape[1]
    BL = np.hstack([math.sqrt(2.0 / r) * B, L / rho])
    return sla.solve_continuous_are(A, BL, Q, np.diag(np.r_[np.ones(m), -np.ones(k)]))


def _safe_norm(M):
    """||M||_F without overflow (np.linalg.norm overflows above ~1e154 entries)."""
    big = float(np.abs(M).max()) if M.size else 0.0
    return big * float(np.linalg.norm(M / big)) if big > 0 and math.isfinite(big) else big


def hamiltonian_solution(A, Q, S):
    """P from the stable invariant subspace of H = [A, -S; -Q, -A'] (Eq 49).

    Ordered real Schur form of H after the similarity diag(I, a I),
    a = sqrt(||Q|| / ||S||), that balances its off-diagonal blocks; [X1; X2] spans
    the stable subspace and P = a X2 X1^-1 (symmetrised). Returns ``(P, None)``, or
    ``(None, reason)`` when some eigenvalue of H lies within `hurwitz_margin` of
    the imaginary axis (no stabilising solution within the margin) or X1 is
    numerically singular (P unbounded).
    """
    n = A.shape[0]
    nq, ns = _safe_norm(Q), _safe_norm(S)
    a = math.sqrt(nq / ns) if nq > 0 and ns > 0 else 1.0
    H = np.block([[A, -a * S], [-Q / a, -A.T]])
    if not np.all(np.isfinite(H)):
        return None, "the Hamiltonian's entries overflow (S or Q beyond the double range)"
    try:
        T, Z, sdim = sla.schur(H, output="real", sort="lhp")
    except np.linalg.LinAlgError:  # reordering moved eigenvalues across the axis
        return None, "Hamiltonian eigenvalues too close to the imaginary axis to separate"
    dist = float(np.abs(np.linalg.eigvals(T).real).min())
    c = hurwitz_margin(A, Q, S)
    if sdim != n or not dist > c:
        return None, (f"Hamiltonian has an eigenvalue {dist:.3g} from the imaginary axis "
                      f"(margin {c:.3g})")
    X1, X2 = Z[:n, :n], Z[n:, :n]
    if np.linalg.cond(X1) > 1.0 / np.finfo(float).eps:
        return None, "X1 singular: P unbounded (rho at or below the bound)"
    P = a * np.linalg.solve(X1.T, X2.T).T
    return 0.5 * (P + P.T), None


def refine(A, Q, S, P, *, max_steps=REFINE_MAX_STEPS):
    """Newton refinement of P (correction form, same precision): solve
    Ac'D + D Ac = -R(P), Ac = A - SP (Bartels-Stewart), P <- P + D, while a step
    lowers the backward error (at most ``max_steps``) and the backward error is
    above REFINE_FLOOR. Returns (P, steps kept)."""
    be = backward_error(A, Q, S, P)
    kept = 0
    for _ in range(max_steps):
        if not be > REFINE_FLOOR:
            break
        AtP = A.T @ P
        R = AtP + AtP.T + Q - P @ S @ P
        try:
            D = sla.solve_continuous_lyapunov((A - S @ P).T, -R)
        except (np.linalg.LinAlgError, ValueError):
            break
        P_new = P + 0.5 * (D + D.T)
        be_new = backward_error(A, Q, S, P_new)
        if not be_new < be:
            break
        P, be, kept = P_new, be_new, kept + 1
    return P, kept


def imaginary_axis_defect(A, B, Q, L):
    """Name a mode that makes Eq 49 unsolvable at every rho, or return None.

    A mode A v = lambda v on the imaginary axis (|Re lambda| <= AXIS_TOL max(1, ||A||))
    that is (1) unobservable from Q (Q v = 0) is an eigenvalue of the Hamiltonian
    for every S (H [v; 0] = lambda [v; 0]); (2) uncontrollable from B (w'A =
    lambda w', w'B = 0) stays an eigenvalue of the loop A - BK for every
    K = (1/r) B'P. Both contradict the paper's assumptions ((ii) [A, B]
    stabilisable, (iii) detectability). The PBH matrices [A - lambda I; Q] and
    [A - lambda I, B] count as rank deficient when their smallest singular value is
    below STRUCTURAL_TOL times their norm.
    """
    n = A.shape[0]
    nA = float(np.linalg.norm(A))
    eye = np.eye(n)
    for lam in np.linalg.eigvals(A):
        if abs(lam.real) > AXIS_TOL * max(1.0, nA):
            continue
        obs = np.vstack([A - lam * eye, Q])
        if sla.svdvals(obs)[-1] <= STRUCTURAL_TOL * max(np.linalg.norm(obs), np.finfo(float).tiny):
            return (f"the mode lambda = {lam:.3g} of A is on the imaginary axis and "
                    f"unobservable from Q (Q v = 0 for A v = lambda v): it is an eigenvalue "
                    f"of the Hamiltonian for every rho (paper assumption (iii))")
        ctr = np.hstack([A - lam * eye, B])
        if sla.svdvals(ctr)[-1] <= STRUCTURAL_TOL * max(np.linalg.norm(ctr), np.finfo(float).tiny):
            return (f"the mode lambda = {lam:.3g} of A is on the imaginary axis and "
                    f"uncontrollable from B (w'A = lambda w', w'B = 0): no gain "
                    f"K = (1/r) B'P moves it (paper assumption (ii))")
    return None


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


def _cold_solve(A, B, Q, r, rho, L, S):
    """SciPy's solve (scaled), else the Hamiltonian Schur solve; refined; judged.
    Returns HinfResult or raises RiccatiError (the first candidate's failure)."""
    first = None
    for solver in ("scipy", "hamiltonian"):
        if solver == "scipy":
            try:
                P = _scipy_solve(A, B, Q, r, rho, L)
            except (np.linalg.LinAlgError, ValueError) as exc:
                first = first or _fail(rho, "no stabilising solution",
                                       f"SciPy's Schur solve failed: {exc}")
                continue
        else:
            P, reason = hamiltonian_solution(A, Q, S)
            if P is None:
                first = first or _fail(rho, "no stabilising solution", reason)
                continue
        if np.all(np.isfinite(P)):
            P, _ = refine(A, Q, S, 0.5 * (P + P.T))
        try:
            return check_solution(A, B, Q, r, rho, L, P, solver=solver)
        except RiccatiError as exc:
            first = first or exc
    raise first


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
        cold solve as fallback. None: the cold solve directly: SciPy's
        Hamiltonian solve (scaled, `_scipy_solve`), else the ordered-Schur
        solve (`hamiltonian_solution`), refined by Newton steps (`refine`).
    explain : bool
        On failure, compute the feasibility bound (`feasibility_bound`) to name
        it in the error.
    stats : dict or None
        If given, counts ``newton``, ``fallback`` and ``scipy`` solves.

    Returns
    -------
    HinfResult
        P passed `judge`: PD, backward error < BACKWARD_TOL, A - SP Hurwitz with
        margin `hurwitz_margin`; ``condition`` says how many digits P has.

    Raises
    ------
    RiccatiError
        No valid solution: names rho, the failed condition and (explain=True)
        the smallest feasible rho with the bound's accuracy (``min_rho``), or
        the mode that makes every rho infeasible (`imaginary_axis_defect`).
    ValueError
        Bad shapes, non-finite entries, Q not symmetric PSD, r or rho <= 0.

    Notes
    -----
    Paper Eqs 48-49 (and 57-58).
    """
    A, B, Q, r, rho, L = validate_problem(A, B, Q, r, rho, L)
    S = riccati_S(B, L, r, rho)
    if P_warm is not None:
        P_warm = finite_matrix(P_warm, "P_warm", A.shape)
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
        defect = imaginary_axis_defect(A, B, Q, L)
        if defect is not None:
            raise RiccatiError(f"no valid H-infinity Riccati solution for rho={rho:g}: "
                               f"infeasible for every rho: {defect}", rho=rho,
                               condition="infeasible for every rho")
        result = _cold_solve(A, B, Q, r, rho, L, S)
        if stats is not None:
            stats["scipy"] = stats.get("scipy", 0) + 1
        return result
    except RiccatiError as exc:
        if explain and exc.condition != "infeasible for every rho":
            try:
                bound = feasibility_bound(A, B, Q, r=r, L=L)
            except RiccatiError as why:
                exc.args = (f"{exc.args[0]}; {why.args[0]}",)
            else:
                exc.min_rho = bound.rho
                near = (f"; rho is within the accuracy of the bound (rho / bound - 1 = "
                        f"{rho / bound.rho - 1:.2g}), where the problem is ill-conditioned"
                        if rho > bound.lower else "")
                exc.args = (f"{exc.args[0]}; smallest feasible rho here is about "
                            f"{bound.rho:.6g} (bound to {bound.rel_accuracy:.1g} relative)"
                            f"{near}",)
        raise


def hamiltonian_feasible(A, Q, S):
    """The feasibility test of Eq 49 at one S: (ok, reason).

    ok when the Hamiltonian has no eigenvalue within `hurwitz_margin` of the
    imaginary axis and the P of its stable subspace is positive definite
    (Cholesky) - the conditions for a stabilising P > 0. Monotone in rho: a larger
    rho can only shrink P (Eq 49's solution decreases as 1/rho^2 does).
    """
    P, reason = hamiltonian_solution(A, Q, S)
    if P is None:
        return False, reason
    if lapack.dpotrf(P)[1] != 0:
        return False, "stable-subspace P not positive definite"
    return True, None


def feasibility_bound(A, B, Q, *, r, L=None, rtol=1e-6) -> FeasibilityBound:
    """The smallest rho for which Eq 49 has a stabilising P > 0, by bisection.

    The test (`hamiltonian_feasible`) is evaluated at rho = inf (the LQR limit,
    S = (2/r) BB'); if it fails no rho is feasible. Otherwise rho is bracketed by
    factors of 10 from 1 and the bracket halved geometrically until
    rho / lower - 1 <= rtol. Valid up to any rho: S's L L' / rho^2 term simply
    vanishes (no SciPy R matrix to become singular).

    Raises
    ------
    RiccatiError
        (condition "infeasible for every rho") if even the LQR limit fails; the
        message names the structural mode (`imaginary_axis_defect`) if there is one.
    """
    A, B, Q, r, _, L = validate_problem(A, B, Q, r, 1.0, L)
    rtol = positive(rtol, "rtol")
    SB, LLt = (2.0 / r) * B @ B.T, L @ L.T
    count = [0]

    def test(rho):
        count[0] += 1
        return hamiltonian_feasible(A, Q, SB - (1.0 / rho) ** 2 * LLt)[0]

    if not test(math.inf):
        why = imaginary_axis_defect(A, B, Q, L) or (
            "even the LQR limit rho = inf has no stabilising P > 0 "
            f"({hamiltonian_feasible(A, Q, SB)[1]})")
        raise RiccatiError(f"infeasible for every rho: {why}", rho=math.inf,
                           condition="infeasible for every rho")
    hi = 1.0
    while not test(hi):
        hi *= 10.0
        if hi > 1e300:  # unreachable: LL'/rho^2 underflows long before
            raise RiccatiError("no feasible rho below 1e300 although rho = inf is feasible",
                               rho=hi, condition="infeasible for every rho")
    lo = hi / 10.0
    if hi == 1.0:
        while test(lo):
            hi, lo = lo, lo / 10.0
            if lo < 1e-12:
                return FeasibilityBound(hi, 0.0, 1.0, count[0])
    while hi / lo - 1.0 > rtol:
        mid = math.sqrt(lo * hi)
        if test(mid):
            hi = mid
        else:
            lo = mid
    return FeasibilityBound(hi, lo, (hi - lo) / hi, count[0])


def min_rho(A, B, Q, *, r, L=None, rtol=1e-6, rho_max=None) -> float:
    """Smallest feasible rho at this operating point: ``feasibility_bound(...).rho``.

    The feasible end of the final bracket. Raises RiccatiError if no rho is
    feasible, or (rho_max given) if the bound exceeds rho_max.
    """
    bound = feasibility_bound(A, B, Q, r=r, L=L, rtol=rtol)
    if rho_max is not None and bound.rho > rho_max:
        raise RiccatiError(f"no feasible rho up to {rho_max:g} (bound {bound.rho:.6g})",
                           rho=bound.rho, condition="infeasible up to rho_max")
    return bound.rho

