"""Fuzzing the H-infinity Riccati solvers (Eq 49) against a 50-digit reference.

Reference (independent of crane_ctrl.hinf): a double-precision start from the
ordered Schur form of the Hamiltonian H = [A, -S; -Q, -A'] (SciPy, here), refined
by Newton's method in mpmath at 50 digits to a residual below 1e-40; it is the
stabilising solution if A - SP is Hurwitz (Lyapunov test at 50 digits: the
solution X of Ac'X + X Ac = -I is PD), and the problem is feasible when that
stabilising P is also PD. A problem is certified infeasible when the stabilising
solution exists but is not PD, or when H has an eigenvalue within 1e-30 ||H|| of
the imaginary axis (mpmath's eigenvalues at 50 digits). Anything else is
"undecided" and not scored (counted). The 50-digit problem's S is computed at 50
digits from (B, L, r, rho) (``exact_S``): the double S each solver forms is its own
rounding of the data (before, the reference took NumPy's double S, which is the
Python solver's own, and scored the C library's differently rounded S as its error:
up to 1e-9 at kappa ~ 5e7). The reference feasibility bound is found
by bisection on that test, started from a bracket checked at 50 digits.

Outcomes per solver (Python ``solve_hinf_are``, ``fast.FastRiccati`` warm, C cold
start, C warm step), with err = ||P - P_ref||_F / ||P_ref||_F:
  correct          returned, err <= 1e-8 (or, for the C cold start's target, 1e-9)
  inaccurate       returned, 1e-8 < err <= 10 kappa BACKWARD_TOL (kappa: Sun's
                   condition number at P_ref): as accurate as the data allow
  wrong-returned   returned, and infeasible or err beyond that
  correct refusal  refused an infeasible problem
  wrong refusal    refused a feasible problem
and, where the Python solve is within 1e-9, whether the C cold start is too.
The suite runs a small set (a few seconds); ``pytest -m fuzz`` runs the large one
and prints the classification table.
"""

import math
from collections import Counter

import mpmath as mp
import numpy as np
import pytest
import scipy.linalg as sla
from conftest import SEED

from crane_ctrl import hinf, model
from crane_ctrl.errors import RiccatiError
from crane_ctrl.fast import FastRiccati
from crane_ctrl.loop import Tuning

DPS = 50
OUTCOMES = ("correct", "inaccurate", "wrong-returned", "correct refusal", "wrong refusal")
SOLVERS = ("python", "fast", "c-cold", "c-warm", "fused")

# The issue's 2x2 reproducer (bound 172.85): refused at 3.96x and 74x the bound before.
REPRO = dict(
    A=np.array([[-0.16126357126513996, -0.20278328184639885],
                [0.4332037498566982, 0.5412822018285841]]),
    B=np.array([[1.0842165738071323], [-1.5589867846601075]]),
    Q=np.array([[111.50654031189997, -36.68478322344755],
                [-36.68478322344755, 12.113648242809006]]),
    r=0.002580882261184216, L=np.eye(2))


# -- the 50-digit reference --------------------------------------------------------
def _mp(M):
    return mp.matrix(np.asarray(M, dtype=float).tolist())


def _np(M):
    return np.array([[float(M[i, j]) for j in range(M.cols)] for i in range(M.rows)])


def _sym_pairs(n):
    return [(i, j) for j in range(n) for i in range(j, n)]


def _mp_lyap(Ac, C, n):
    """Symmetric X with Ac'X + X Ac = C (mpmath, on the n(n+1)/2 unknowns)."""
    pairs = _sym_pairs(n)
    N = len(pairs)
    M = mp.zeros(N, N)
    for col, (i, j) in enumerate(pairs):
        F = mp.zeros(n, n)  # Ac'E + E Ac for E = e_i e_j' + e_j e_i' (E = e_i e_i' if i == j)
        for (p, q) in ({(i, j), (j, i)} if i != j else {(i, i)}):
            for a in range(n):  # E = e_p e_q': Ac'E = Ac[p, :]' e_q', E Ac = e_p Ac[q, :]
                F[a, q] += Ac[p, a]
                F[p, a] += Ac[q, a]
        for row, (a, b) in enumerate(pairs):
            M[row, col] = F[a, b]
    x = mp.lu_solve(M, mp.matrix([C[i, j] for (i, j) in pairs]))
    X = mp.zeros(n, n)
    for k, (i, j) in enumerate(pairs):
        X[i, j] = X[j, i] = x[k]
    return X


def _mp_is_pd(M):
    try:
        mp.cholesky(M)
        return True
    except (ValueError, ZeroDivisionError):
        return False


def _double_start(A, Q, S):
    n = A.shape[0]
    H = np.block([[A, -S], [-Q, -A.T]])
    try:
        _, Z, sdim = sla.schur(H, output="real", sort="lhp")
        if sdim != n:
            return None
        P = np.linalg.solve(Z[:n, :n].T, Z[n:, :n].T).T
    except (np.linalg.LinAlgError, ValueError):
        return None
    return 0.5 * (P + P.T) if np.all(np.isfinite(P)) else None


def exact_S(B, L, r, rho):
    """S = (2/r) B B' - (1/rho)^2 L L' (Eq 49) at 50 digits from the problem's data."""
    with mp.workdps(DPS):
        Bm, Lm = _mp(B), _mp(L)
        return (mp.mpf(2) / mp.mpf(r)) * Bm * Bm.T - (1 / mp.mpf(rho)) ** 2 * Lm * Lm.T


def reference(A, Q, S, S_exact=None):
    """('feasible', P_ref (float), kappa) | ('infeasible', why, None) | ('undecided', ., None).

    S (double) gives the double-precision start; the 50-digit problem uses S_exact
    (``exact_S``: the S of the data, not a solver's rounding of it) when given, else
    the symmetric part of S."""
    n = A.shape[0]
    with mp.workdps(DPS):
        Am, Qm = _mp(A), _mp(Q)
        # B B' from BLAS can be asymmetric by an ulp: the symmetric parts (a backward
        # perturbation of 1e-16, far below every tolerance here)
        Sm = _mp(S) if S_exact is None else S_exact
        Qm, Sm = (Qm + Qm.T) / 2, (Sm + Sm.T) / 2
        P0 = _double_start(A, Q, S)
        if P0 is not None:
            P = _mp(P0)
            scale = mp.norm(Qm) + 2 * mp.norm(Am) * mp.norm(P) + mp.norm(Sm) * mp.norm(P) ** 2
            ok = False
            for _ in range(40):
                R = Am.T * P + P * Am + Qm - P * Sm * P
                if mp.norm(R) <= mp.mpf(10) ** -40 * scale:
                    ok = True
                    break
                try:
                    D = _mp_lyap(Am - Sm * P, -R, n)
                except ZeroDivisionError:
                    break
                P = P + D
                if not mp.isfinite(mp.norm(P)):
                    break
            if ok:
                Ac = Am - Sm * P
                try:
                    X = _mp_lyap(Ac, -mp.eye(n), n)
                    stabilising = _mp_is_pd(X)
                except ZeroDivisionError:
                    stabilising = False
                if stabilising:
                    if not _mp_is_pd(P):
                        return "infeasible", "stabilising P not PD", None
                    Pf = _np(P)
                    return "feasible", Pf, sun_condition(A, Q, S, Pf)
        Hm = mp.matrix(2 * n, 2 * n)
        for i in range(n):
            for j in range(n):
                Hm[i, j], Hm[i, j + n] = Am[i, j], -Sm[i, j]
                Hm[i + n, j], Hm[i + n, j + n] = -Qm[i, j], -Am[j, i]
        ev = mp.eig(Hm, left=False, right=False)
        if min(abs(mp.re(e)) for e in ev) <= mp.mpf(10) ** -30 * mp.norm(Hm):
            return "infeasible", "imaginary-axis eigenvalue of H", None
        return "undecided", "no stabilising solution found from the double start", None


def sun_condition(A, Q, S, P):
    """Sun's relative condition number of the CARE at P (Frobenius norms)."""
    n = A.shape[0]
    eye = np.eye(n)
    Ac = A - S @ P
    omega = np.kron(eye, Ac.T) + np.kron(Ac.T, eye)
    perm = np.zeros((n * n, n * n))
    for i in range(n):
        for j in range(n):
            perm[i * n + j, j * n + i] = 1.0  # vec(E') = perm vec(E)
    theta = np.kron(P, eye) @ perm + np.kron(eye, P)  # vec(E'P + PE)
    pi = np.kron(P, P)  # vec(PEP)
    try:
        inv = np.linalg.inv(omega)
    except np.linalg.LinAlgError:
        return math.inf
    return float((np.linalg.norm(inv, 2) * np.linalg.norm(Q)
                  + np.linalg.norm(inv @ theta, 2) * np.linalg.norm(A)
                  + np.linalg.norm(inv @ pi, 2) * np.linalg.norm(S)) / np.linalg.norm(P))


def _ref_feasible(A, B, Q, r, L, rho):
    return reference(A, Q, hinf.riccati_S(B, L, r, rho), exact_S(B, L, r, rho))[0] == "feasible"


def reference_bound(A, B, Q, r, L, guess, *, rtol=1e-4, bisect_to=None):
    """The reference bound near guess: None unless the 50-digit test certifies
    infeasible at guess (1 - rtol) and feasible at guess (1 + rtol); then guess,
    or (bisect_to given) the bisection of that bracket to bisect_to relative."""
    lo, hi = guess * (1 - rtol), guess * (1 + rtol)
    if not _ref_feasible(A, B, Q, r, L, hi) or _ref_feasible(A, B, Q, r, L, lo):
        return None
    if bisect_to is None:
        return guess
    while hi / lo - 1 > bisect_to:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if _ref_feasible(A, B, Q, r, L, mid) else (mid, hi)
    return hi


# -- problems -------------------------------------------------------------------
def _random_problem(rng, n, *, spread=False, weak=False):
    m = int(rng.integers(1, 3))
    if spread:  # eigenvalues over 1e6, both half-planes
        lam = rng.choice([-1, 1], n) * 10.0 ** rng.uniform(-3, 3, n)
        V = rng.standard_normal((n, n)) + 2 * np.eye(n)
        A = V @ np.diag(lam) @ np.linalg.inv(V)
    else:
        A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    if weak:  # nearly uncontrollable: one left direction barely reaches B
        w = rng.standard_normal(n)
        w /= np.linalg.norm(w)
        B = B - np.outer(w, w @ B) * (1 - 1e-5)
    G = rng.standard_normal((n, n))
    Q = G @ G.T
    if rng.random() < 0.3:  # singular Q
        lam_q, U = np.linalg.eigh(Q)
        lam_q[0] = 0.0
        Q = U @ np.diag(lam_q) @ U.T
        Q = 0.5 * (Q + Q.T)
    L = np.eye(n) if rng.random() < 0.5 else rng.standard_normal((n, int(rng.integers(1, n + 1))))
    r = 10.0 ** rng.uniform(-3, 1)
    return dict(A=A, B=B, Q=Q, r=r, L=L)


def _crane_problem(rng):
    from conftest import random_states
    x = random_states(rng, 1, swing=0.6)[0]
    u = np.array([rng.uniform(-10, 10), rng.uniform(12, 35)])
    A, B = model.linearize(x, u, model.Params())
    tun = Tuning()
    return dict(A=A, B=B, Q=tun.Q, r=tun.r, L=tun.L, x=x, u=u)


def problems(rng, count, sizes=(2, 4, 6), crane=0):
    out = [dict(REPRO, name="repro")]
    kinds = ("plain", "spread", "weak")
    for i in range(count):
        n = sizes[i % len(sizes)]
        kind = kinds[(i // len(sizes)) % len(kinds)]
        out.append(dict(_random_problem(rng, n, spread=kind == "spread", weak=kind == "weak"),
                        name=f"{kind}-n{n}-{i}"))
    for i in range(crane):
        out.append(dict(_crane_problem(rng), name=f"crane-{i}"))
    return out


def rho_factors(rng, full):
    if not full:
        return [1 - 1e-3, 1 + 1e-3, float(rng.uniform(1.01, 10)), float(rng.uniform(10, 100))]
    return [1 - 1e-6, 1 + 1e-6, 1 - 1e-3, 1 + 1e-3, float(rng.uniform(1.01, 10)),
            float(rng.uniform(10, 100))]


# -- solvers --------------------------------------------------------------------
def _python(pb, rho, P_warm):
    return hinf.solve_hinf_are(pb["A"], pb["B"], pb["Q"], r=pb["r"], rho=rho, L=pb["L"],
                               explain=False).P


def _fast(pb, rho, P_warm):
    ric = FastRiccati(pb["Q"], pb["r"], pb["L"], n=pb["A"].shape[0])
    out = ric.solve(pb["A"], pb["B"], P_warm, rho)
    if out is None:
        raise RiccatiError(ric.last_failure)
    return out[0]


def _c(pb, rho, P_warm, lib, cold):
    from crane_ctrl import cbackend
    tun = Tuning(Q=pb["Q"], r=pb["r"], rho=rho, L=pb["L"])
    ric = cbackend.CRiccati(tun, lib=lib)
    status, P, _, info = ric.cold(pb["A"], pb["B"]) if cold else ric.solve(pb["A"], pb["B"],
                                                                          P_warm)
    if status != cbackend.CRANE_OK:
        raise RiccatiError(info["failed_check"])
    return P


def _fused(pb, rho, P_warm):
    """The fused CasADi control step (fast.FastHinfController) at the problem's own
    crane operating point, warm from P_warm: its P, or RiccatiError when it falls
    back to SciPy (the fused step's checks refused its P)."""
    from crane_ctrl.fast import FastHinfController
    ctrl = FastHinfController(model.Params(), Tuning(Q=pb["Q"], r=pb["r"], rho=rho, L=pb["L"]))
    ctrl.P, ctrl.K = P_warm.copy(), (pb["B"].T @ P_warm) / pb["r"]
    ctrl.step(pb["x"], pb["u"], pb["x"], pb["u"], 1)
    if ctrl.stats.get("fallback", 0):
        raise RiccatiError("fused step refused")
    return ctrl.P


def classify(P, ref, kappa, tol=1e-8):
    if P is None:
        return "correct refusal" if ref[0] == "infeasible" else "wrong refusal"
    if ref[0] == "infeasible":
        return "wrong-returned"
    err = np.linalg.norm(P - ref[1]) / np.linalg.norm(ref[1])
    if err <= tol:
        return "correct"
    if err <= 10 * kappa * hinf.BACKWARD_TOL:
        return "inaccurate"
    return "wrong-returned"


def run_fuzz(rng, pbs, full, lib=None):
    """Score every solver on every (problem, rho); returns (table, records, bounds)."""
    table = {s: Counter() for s in SOLVERS}
    records, bounds = [], []
    for pb in pbs:
        A, B, Q, r, L = pb["A"], pb["B"], pb["Q"], pb["r"], pb["L"]
        try:
            bnd = hinf.feasibility_bound(A, B, Q, r=r, L=L)
        except RiccatiError:
            continue  # infeasible for every rho: checked by its own test
        # suite: the 50-digit test certifies |bound / reference - 1| <= 1e-4; full
        # run: the reference bound itself (to 1e-7), for the factors 1 +- 1e-6
        ref_bound = reference_bound(A, B, Q, r, L, bnd.rho, bisect_to=1e-7 if full else None)
        bounds.append((pb["name"], bnd, ref_bound))
        if ref_bound is None:
            records.append(dict(name=pb["name"], f=math.nan, solver="bound",
                                outcome="bound not certified within 1e-4"))
            continue
        is_c = lib is not None and A.shape == (6, 6) and B.shape[1] == 2 and L.shape[1] <= 6
        for f in rho_factors(rng, full):
            rho = ref_bound * f
            S = hinf.riccati_S(B, L, r, rho)
            ref = reference(A, Q, S, exact_S(B, L, r, rho))
            if ref[0] == "undecided":
                records.append(dict(name=pb["name"], f=f, solver="-", outcome="undecided"))
                continue
            kappa = ref[2] if ref[0] == "feasible" else math.inf
            # warm start: the reference-side double solution at a feasible rho above
            warm_rho = max(rho, ref_bound) * 1.05
            P_warm = _double_start(A, Q, hinf.riccati_S(B, L, r, warm_rho))
            solvers = {"python": _python, "fast": _fast}
            if "x" in pb:  # a crane linearisation: the fused step solves it at (x, u)
                solvers["fused"] = _fused
            if is_c:
                solvers["c-cold"] = lambda pb, rho, Pw: _c(pb, rho, Pw, lib, True)
                solvers["c-warm"] = lambda pb, rho, Pw: _c(pb, rho, Pw, lib, False)
            errs = {}
            for name, solve in solvers.items():
                if name in ("fast", "c-warm", "fused") and P_warm is None:
                    continue
                try:
                    P = solve(pb, rho, P_warm)
                except RiccatiError:
                    P = None
                out = classify(P, ref, kappa)
                table[name][out] += 1
                if P is not None and ref[0] == "feasible":
                    errs[name] = float(np.linalg.norm(P - ref[1]) / np.linalg.norm(ref[1]))
                records.append(dict(name=pb["name"], f=f, solver=name, outcome=out,
                                    kappa=kappa, err=errs.get(name)))
            if "python" in errs and errs["python"] <= 1e-9 and "c-cold" in errs:
                # the issue's target: the C cold start within 1e-9 where Python is;
                # "loose" beyond 1e-9 and beyond 10 kappa eps (the rounding-level
                # spread of any double-precision solve), "over 1e-9" counted apart
                c_err = errs["c-cold"]
                outcome = ("ok" if c_err <= 1e-9 else "over 1e-9"
                           if c_err <= 10 * kappa * np.finfo(float).eps else "loose")
                records.append(dict(name=pb["name"], f=f, solver="c-cold-vs-python",
                                    outcome=outcome, err=c_err, kappa=kappa))
    return table, records, bounds


def format_table(table, records, bounds, full):
    lines = [f"{'solver':10s}" + "".join(f"{o:>17s}" for o in OUTCOMES)]
    for s in SOLVERS:
        lines.append(f"{s:10s}" + "".join(f"{table[s][o]:17d}" for o in OUTCOMES))
    und = sum(1 for r in records if r["outcome"] == "undecided")
    ok = sum(1 for *_, rb in bounds if rb)
    if full:
        worst = max((abs(b.rho / rb - 1) for _, b, rb in bounds if rb), default=0.0)
        tail = f"worst |bound / reference bound - 1| = {worst:.2g}"
    else:
        tail = "each certified within 1e-4 by the 50-digit test"
    lines.append(f"undecided reference cases: {und}; bounds: {ok} of {len(bounds)} ({tail})")
    cc = Counter(r["outcome"] for r in records if r["solver"] == "c-cold-vs-python")
    lines.append(f"C cold start where Python is within 1e-9: {cc['ok']} within 1e-9, "
                 f"{cc['over 1e-9']} over 1e-9 but within 10 kappa eps, {cc['loose']} beyond")
    return "\n".join(lines)


def assert_targets(table, records, bounds):
    for s in SOLVERS:
        assert table[s]["wrong-returned"] == 0, (s, [r for r in records if r["solver"] == s
                                                     and r["outcome"] == "wrong-returned"])
    bad = [r for r in records if r["outcome"] == "wrong refusal" and r["f"] >= 1.01
           and r["kappa"] < 1e8]
    assert not bad, bad
    for name, b, rb in bounds:  # rb None: the 50-digit test refuted |b / rb - 1| <= 1e-4
        assert rb is not None and abs(b.rho / rb - 1) <= max(1e-4, b.rel_accuracy), (name, b)
    # the issue's target: the C cold start within 1e-9 wherever solve_hinf_are is
    vs_python = [r for r in records if r["solver"] == "c-cold-vs-python"]
    assert all(r["outcome"] == "ok" for r in vs_python), [r for r in vs_python
                                                          if r["outcome"] != "ok"]
    return len(vs_python)


@pytest.fixture(scope="module")
def clib():
    import shutil

    from crane_ctrl import cbackend
    if shutil.which("gcc") is None:
        return None  # the C solvers are then not scored
    return cbackend.build_library()  # build/ (rebuilt when a source is newer)


def test_small_fuzz_meets_targets(clib):
    """A small fuzz set (a few seconds): 0 wrong-returned, no wrong refusal at
    rho >= 1.01 x bound for kappa < 1e8, bounds within 1e-4, C cold as accurate."""
    rng = np.random.default_rng(SEED)
    pbs = problems(rng, 4, sizes=(2,), crane=1)
    table, records, bounds = run_fuzz(rng, pbs, full=False, lib=clib)
    print("\n" + format_table(table, records, bounds, False))
    assert assert_targets(table, records, bounds) >= 3  # C cold-vs-Python comparisons
    assert sum(table["python"].values()) >= 20


@pytest.mark.fuzz
def test_large_fuzz_meets_targets(clib, request):
    """``pytest -m fuzz -s``: the large run; prints the classification table."""
    if "fuzz" not in (request.config.getoption("-m") or ""):
        pytest.skip("the large fuzz run: select it with -m fuzz")
    rng = np.random.default_rng(SEED + 1)
    pbs = problems(rng, 36, sizes=(2, 4, 6), crane=6)
    table, records, bounds = run_fuzz(rng, pbs, full=True, lib=clib)
    print("\n" + format_table(table, records, bounds, True))
    for r in records:
        if r["outcome"] in ("wrong refusal", "wrong-returned", "undecided", "loose",
                            "over 1e-9"):
            print(r)
    print(f"C cold start within 1e-9 where Python is: {assert_targets(table, records, bounds)}")


def test_c_cold_start_exact_near_the_bound(clib):
    """The large run's one C cold start beyond 1e-9 before its residual and S were
    double-double (1.29e-9 from the 50-digit solution; kappa = 5.7e7 at 1.001 x the
    bound of the large set's "spread-n6-5"): now the correctly rounded solution."""
    if clib is None:
        pytest.skip("no C compiler")
    rng = np.random.default_rng(SEED + 1)
    pb = {p["name"]: p for p in problems(rng, 36, sizes=(2, 4, 6), crane=6)}["spread-n6-5"]
    rho = 1.001 * 35.96364713681636  # the 50-digit bisection's bound (to 1e-7)
    A, B, Q, r, L = pb["A"], pb["B"], pb["Q"], pb["r"], pb["L"]
    ref = reference(A, Q, hinf.riccati_S(B, L, r, rho), exact_S(B, L, r, rho))
    assert ref[0] == "feasible" and ref[2] > 1e7  # the ill-conditioned case it was
    P = _c(pb, rho, None, clib, True)
    assert np.linalg.norm(P - ref[1]) <= 1e-12 * np.linalg.norm(ref[1])


def _cpu_has_fma():
    try:
        flags = next(ln for ln in open("/proc/cpuinfo") if ln.startswith("flags"))
    except (OSError, StopIteration):
        return False
    return " fma" in flags


def test_c_cold_start_fma_and_dekker_products_agree(clib, tmp_path):
    """The exact products of the cold polish come from fma() where the target has an FMA
    (aarch64, x86-64 with -mfma) and from Dekker's split otherwise (the default x86-64
    build): both are error-free, so the two builds give bitwise the same P."""
    import platform

    from crane_ctrl import cbuild
    if clib is None or platform.machine() != "x86_64" or not _cpu_has_fma():
        pytest.skip("needs gcc and an x86-64 CPU with FMA")
    fma_lib = cbuild.build_library(tmp_path, opt=" ".join(cbuild.flags()["opt"] + ["-mfma"]))
    rng = np.random.default_rng(SEED + 1)
    pbs = problems(rng, 36, sizes=(2, 4, 6), crane=6)
    pbs = [pb for pb in pbs if pb["name"] in ("spread-n6-5", "plain-n6-11", "crane-0")]
    compared = 0
    for pb in pbs:
        bound = hinf.feasibility_bound(pb["A"], pb["B"], pb["Q"], r=pb["r"], L=pb["L"]).rho
        for f in (1.001, 1.1, 10.0):
            P_default = _c(pb, f * bound, None, clib, True)
            P_fma = _c(pb, f * bound, None, fma_lib, True)
            np.testing.assert_array_equal(P_default, P_fma)
            compared += 1
    assert compared == 9


# -- regressions from the issue ----------------------------------------------------
@pytest.mark.parametrize("factor", [3.96, 74.0])
def test_issue_reproducer_is_solved(factor):
    """Refused before ("residual too large") although SciPy's P was within 1e-8."""
    A, B, Q, r = REPRO["A"], REPRO["B"], REPRO["Q"], REPRO["r"]
    rho = 172.85 * factor
    res = hinf.solve_hinf_are(A, B, Q, r=r, rho=rho)
    ref = reference(A, Q, hinf.riccati_S(B, np.eye(2), r, rho), exact_S(B, np.eye(2), r, rho))
    assert ref[0] == "feasible"
    assert np.linalg.norm(res.P - ref[1]) <= 1e-8 * np.linalg.norm(ref[1])
    assert res.backward_error < hinf.BACKWARD_TOL


def test_issue_reproducer_bound_matches_reference():
    A, B, Q, r = REPRO["A"], REPRO["B"], REPRO["Q"], REPRO["r"]
    b = hinf.feasibility_bound(A, B, Q, r=r)
    rb = reference_bound(A, B, Q, r, np.eye(2), b.rho, bisect_to=1e-7)
    assert abs(b.rho / rb - 1) <= 1e-6 and b.rel_accuracy <= 1e-6
    with pytest.raises(RiccatiError) as err:
        hinf.solve_hinf_are(A, B, Q, r=r, rho=0.99 * rb)
    assert err.value.min_rho == pytest.approx(rb, rel=1e-4)


@pytest.mark.parametrize("rho", [1e8, 1e10, 1e12])
def test_large_rho_solved_and_tends_to_lqr(rho):
    """SciPy's unscaled R = diag(r/2, -rho^2) is 'numerically singular' above
    ~5e7 sqrt(r); the scaled form solves it, and P tends to the LQR solution."""
    A, B, Q, r = REPRO["A"], REPRO["B"], REPRO["Q"], REPRO["r"]
    P = hinf.solve_hinf_are(A, B, Q, r=r, rho=rho).P
    P_lqr = sla.solve_continuous_are(A, B, Q, np.array([[r / 2]]))
    assert np.linalg.norm(P - P_lqr) <= 1e-9 * np.linalg.norm(P_lqr)


def test_bound_up_to_1e8_found():
    """A feasible system whose bound is about 1e7 (weak disturbance coupling
    scaled down): min_rho finds it (it used to stop at 1e6)."""
    A, B, Q, r = REPRO["A"], REPRO["B"], REPRO["Q"], REPRO["r"]
    b0 = hinf.feasibility_bound(A, B, Q, r=r).rho
    # rho enters only as L / rho: scaling L by s scales the bound by s
    s = 1e7 / b0
    b = hinf.feasibility_bound(A, B, Q, r=r, L=s * np.eye(2))
    assert b.rho == pytest.approx(s * b0, rel=1e-5)
    hinf.solve_hinf_are(A, B, Q, r=r, rho=1.01 * b.rho, L=s * np.eye(2))


def test_structural_imaginary_mode_named_at_every_rho():
    """Crane at hover with a rank-1 Q: the unweighted position integrators are
    unobservable modes at 0, eigenvalues of the Hamiltonian for every rho."""
    A, B = model.linearize(np.array([0.0, 0, 1.0, 0, 0, 0]), np.array([0.0, 20.0]),
                           model.Params())
    Q = np.zeros((6, 6))
    Q[0, 0] = 20.0
    # independent certificate: A e3 = 0 and Q e3 = 0 exactly (y_R enters nothing), so
    # H [e3; 0] = 0 for every S: an exact eigenvalue 0 of the Hamiltonian
    assert not np.any(A[:, 2]) and not np.any(Q[:, 2])
    for rho in (1.0, 10.0, 1e3, 1e6, 1e12):
        with pytest.raises(RiccatiError, match="unobservable from Q") as err:
            hinf.solve_hinf_are(A, B, Q, r=0.05, rho=rho)
        assert err.value.condition == "infeasible for every rho"
    with pytest.raises(RiccatiError, match="infeasible for every rho"):
        hinf.min_rho(A, B, Q, r=0.05)
