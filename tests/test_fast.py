"""The fast Python path (crane_ctrl.fast) against independent references, and the
project's Riccati solvers on SciPy's CAREX benchmark cases.

References: scipy.linalg.solve_continuous_are (extended form of Eq 49, and
standard form for CAREX), plant.Plant / model.linearize (the DM path), and the
reference controller loop.HinfController. No timing assertions.
"""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.linalg as sla

from crane_ctrl import fast, hinf, model, scenarios
from crane_ctrl.errors import RiccatiError
from crane_ctrl.loop import HinfController, LoopConfig, Tuning, run_loop
from crane_ctrl.model import Params
from crane_ctrl.plant import Plant
from crane_ctrl.refs import Setpoint

SEED = 20261213
PARAMS = Params()
TUNING = Tuning()


def extended_care(A, B, tuning=TUNING, rho=None):
    """Eq 49 by SciPy in the extended form: B -> [B L], R -> diag(r/2 I, -rho^2 I)."""
    rho = tuning.rho if rho is None else rho
    k = tuning.L.shape[1]
    R = sla.block_diag((tuning.r / 2.0) * np.eye(B.shape[1]), -(rho**2) * np.eye(k))
    return sla.solve_continuous_are(A, np.hstack([B, tuning.L]), tuning.Q, R)


# -- CAREX (scipy/linalg/tests/test_solvers.py, TestSolveContinuousAre) ----------------
_DATA = Path(scipy.linalg.__file__).parent / "tests" / "data"


def _load(name):
    path = _DATA / name
    if not path.exists():
        return None
    with np.load(path) as d:
        return {k: d[k].copy() for k in d.files}


def _carex_cases():
    """(A, B, Q, R, min_decimal, knownfailure) as in SciPy's test suite (real cases)."""
    m6, m15, m18 = _load("carex_6_data.npz"), _load("carex_15_data.npz"), _load(
        "carex_18_data.npz")
    m19, m20 = _load("carex_19_data.npz"), _load("carex_20_data.npz")
    bad = "Bad residual accuracy (SciPy's own knownfailure)"
    cases = [
        (np.diag([1.], 1), np.array([[0], [1.]]), sla.block_diag(1., 2.), 1, 14, None),
        (np.array([[4, 3], [-4.5, -3.5]]), np.array([[1], [-1.]]),
         np.array([[9, 6], [6, 4.]]), 1, 12, None),
        (np.array([[0, 1, 0, 0], [0, -1.89, 0.39, -5.53], [0, -0.034, -2.98, 2.43],
                   [0.034, -0.0011, -0.99, -0.21]]),
         np.array([[0, 0], [0.36, -1.6], [-0.95, -0.032], [0.03, 0]]),
         np.array([[2.313, 2.727, 0.688, 0.023], [2.727, 4.271, 1.148, 0.323],
                   [0.688, 1.148, 0.313, 0.102], [0.023, 0.323, 0.102, 0.083]]),
         np.eye(2), 13, None),
        (np.array([[-0.991, 0.529, 0, 0, 0, 0, 0, 0], [0.522, -1.051, 0.596, 0, 0, 0, 0, 0],
                   [0, 0.522, -1.118, 0.596, 0, 0, 0, 0], [0, 0, 0.522, -1.548, 0.718, 0, 0, 0],
                   [0, 0, 0, 0.922, -1.64, 0.799, 0, 0], [0, 0, 0, 0, 0.922, -1.721, 0.901, 0],
                   [0, 0, 0, 0, 0, 0.922, -1.823, 1.021], [0, 0, 0, 0, 0, 0, 0.922, -1.943]]),
         np.array([[3.84, 4.00, 37.60, 3.08, 2.36, 2.88, 3.08, 3.00],
                   [-2.88, -3.04, -2.80, -2.32, -3.32, -3.82, -4.12, -3.96]]).T * 0.001,
         np.array([[1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.1],
                   [0.0, 1.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0],
                   [0.0, 0.0, 1.0, 0.0, 0.0, 0.5, 0.0, 0.0],
                   [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
                   [0.5, 0.1, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0],
                   [0.0, 0.0, 0.5, 0.0, 0.0, 0.1, 0.0, 0.0],
                   [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0],
                   [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1]]), np.eye(2), 14, None),
        (np.array([[-4.019, 5.120, 0., 0., -2.082, 0., 0., 0., 0.870],
                   [-0.346, 0.986, 0., 0., -2.340, 0., 0., 0., 0.970],
                   [-7.909, 15.407, -4.069, 0., -6.450, 0., 0., 0., 2.680],
                   [-21.816, 35.606, -0.339, -3.870, -17.800, 0., 0., 0., 7.390],
                   [-60.196, 98.188, -7.907, 0.340, -53.008, 0., 0., 0., 20.400],
                   [0, 0, 0, 0, 94.000, -147.200, 0., 53.200, 0.],
                   [0, 0, 0, 0, 0, 94.000, -147.200, 0, 0],
                   [0, 0, 0, 0, 0, 12.800, 0.000, -31.600, 0],
                   [0, 0, 0, 0, 12.800, 0.000, 0.000, 18.800, -31.600]]),
         np.array([[0.010, -0.011, -0.151], [0.003, -0.021, 0.000], [0.009, -0.059, 0.000],
                   [0.024, -0.162, 0.000], [0.068, -0.445, 0.000], [0.000, 0.000, 0.000],
                   [0.000, 0.000, 0.000], [0.000, 0.000, 0.000], [0.000, 0.000, 0.000]]),
         np.eye(9), np.eye(3), 11, None),
        None if m6 is None else (m6["A"], m6["B"], m6["Q"], m6["R"], 6, None),
        (np.array([[1, 0], [0, -2.]]), np.array([[1e-6], [0]]), np.ones((2, 2)), 1.,
         None, bad),
        (sla.block_diag(-0.1, -0.02), np.array([[0.100, 0.000], [0.001, 0.010]]),
         np.array([[100, 1000], [1000, 10000.]]), np.ones((2, 2)) + sla.block_diag(1e-6, 0),
         5, None),
        (np.array([[0, 1e6], [0, 0]]), np.array([[0], [1.]]), np.eye(2), 1., 7, None),
        (np.array([[1.0000001, 1], [1., 1.0000001]]), np.eye(2), np.eye(2), np.eye(2), 14,
         None),
        (np.array([[3, 1.], [4, 2]]), np.array([[1], [1.]]), np.array([[-11, -5], [-5, -2.]]),
         1., 14, None),
        (np.array([[7000000., 2000000., -0.], [2000000., 6000000., -2000000.],
                   [0., -2000000., 5000000.]]) / 3, np.eye(3),
         np.array([[1., -2., -2.], [-2., 1., -2.], [-2., -2., 1.]]).dot(
             np.diag([1e-6, 1, 1e6])).dot(
             np.array([[1., -2., -2.], [-2., 1., -2.], [-2., -2., 1.]])) / 9,
         np.eye(3) * 1e6, None, bad),
        (np.array([[0, 0.4, 0, 0], [0, 0, 0.345, 0], [0, -0.524e6, -0.465e6, 0.262e6],
                   [0, 0, 0, -1e6]]), np.array([[0, 0, 0, 1e6]]).T, np.diag([1, 0, 1, 0.]),
         1., 9, None),
        (np.array([[-1e-6, 1, 0, 0], [-1, -1e-6, 0, 0], [0, 0, 1e-6, 1], [0, 0, -1, 1e-6]]),
         np.ones((4, 1)), np.ones((4, 4)), 1., 14, None),
        None if m15 is None else (m15["A"], m15["B"], m15["Q"], m15["R"], 13, None),
        (np.eye(64, 64, k=-1) + np.eye(64, 64) * (-2.) + np.rot90(
            sla.block_diag(1, np.zeros((62, 62)), 1)) + np.eye(64, 64, k=1),
         np.eye(64), np.eye(64), np.eye(64), 14, None),
        (np.diag(np.ones((20,)), 1), np.flipud(np.eye(21, 1)), np.eye(21, 1) * np.eye(21, 1).T,
         1, None, bad),
        None if m18 is None else (m18["A"], m18["B"], m18["Q"], m18["R"], 12, None),
        None if m19 is None else (m19["A"], m19["B"], m19["Q"], m19["R"], None, bad),
        None if m20 is None else (m20["A"], m20["B"], m20["Q"], m20["R"], None, bad),
    ]
    out = []
    for j, case in enumerate(cases):
        if case is None:
            out.append(pytest.param(None, id=f"carex{j + 1}",
                                    marks=pytest.mark.skip(reason="SciPy test data not found")))
        elif case[5] is not None:  # not run when large (carex 20: n = 421), for speed
            out.append(pytest.param(case, id=f"carex{j + 1}", marks=pytest.mark.xfail(
                reason=case[5], run=case[0].shape[0] <= 64)))
        else:
            out.append(pytest.param(case, id=f"carex{j + 1}"))
    return out


def _standard_to_eq49(B, R):
    """Map B R^-1 B' onto S = (2/r) Bt Bt' - (1/rho^2) L L' with r = 2, L = 0, rho = 1."""
    C = np.linalg.cholesky(np.atleast_2d(np.asarray(R, dtype=float)))
    Bt = sla.solve_triangular(C, B.T, lower=True).T  # Bt Bt' = B R^-1 B'
    return Bt, 2.0, 1.0, np.zeros((B.shape[0], 1))


def _scipy_residual(A, B, Q, R, X):
    """SciPy's test residual: X A + A'X + Q - X B R^-1 B'X."""
    res = X @ A + A.T @ X + Q
    out = X @ B
    return res - out @ sla.solve(np.atleast_2d(R), out.T)


def _independently_valid(A, B, Q, R, dec):
    """Whether SciPy's standard-form X clearly meets Eq 49's contract, judged here
    independently: SciPy's residual test, X positive definite with condition below
    1e6, A - B R^-1 B'X Hurwitz with the margin 1e-6 max(1, ||A||_F). Near-degenerate
    cases (carex 11: closed-loop eigenvalues -4e-8 +- 1j; carex 13: cond(X) ~ 1e9)
    may go either way at the solvers' 1e-9 margins, so only "accept or raise" holds."""
    try:
        X = sla.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return False
    if dec is None or np.abs(_scipy_residual(A, B, Q, R, X)).max() >= 1.5 * 10.0**-dec:
        return False
    eig = np.linalg.eigvalsh(0.5 * (X + X.T))
    if eig.min() <= 1e-6 * eig.max():
        return False
    closed = A - B @ sla.solve(np.atleast_2d(R), B.T @ X)
    return np.linalg.eigvals(closed).real.max() < -1e-6 * max(1.0, np.linalg.norm(A))


@pytest.mark.parametrize("case", _carex_cases())
def test_carex_project_solvers(case):
    """The project's SciPy path and its warm-started Newton either return a solution
    that passes SciPy's own residual test (same decimals) or raise RiccatiError; where
    an independent check finds a valid solution, they must return it."""
    A, B, Q, R, dec, _ = case
    A, B, Q = (np.asarray(a, dtype=float) for a in (A, B, Q))
    Bt, r, rho, L = _standard_to_eq49(B, R)
    n = A.shape[0]
    outcomes = {}
    # 1. the SciPy path of hinf.solve_hinf_are (Hamiltonian solve + every check)
    try:
        try:
            P = hinf._scipy_solve(A, Bt, Q, r, rho, L)
        except (np.linalg.LinAlgError, ValueError) as exc:  # solve_hinf_are's mapping
            raise RiccatiError(str(exc), rho=rho, condition="no stabilising solution") from None
        outcomes["scipy"] = hinf.check_solution(A, Bt, Q, r, rho, L, P).P
    except RiccatiError:
        outcomes["scipy"] = None
    # 2. Newton-Kleinman warm-started near the solution, then every check
    if n <= 21:  # the dense n(n+1)/2-unknown Newton step is meant for small n
        X_ref = sla.solve_continuous_are(A, B, Q, R)
        E = np.random.default_rng(SEED + n).standard_normal((n, n))
        P0 = X_ref + 1e-6 * np.abs(X_ref).max() * (E + E.T) / 2
        P, _, ok = hinf.newton_kleinman(A, Q, hinf.riccati_S(Bt, L, r, rho), P0)
        try:
            if not ok:
                raise RiccatiError("Newton did not converge", rho=rho, condition="newton")
            outcomes["newton"] = hinf.check_solution(A, Bt, Q, r, rho, L, P).P
        except RiccatiError:
            outcomes["newton"] = None
    for name, P in outcomes.items():
        if P is not None:
            resid = _scipy_residual(A, B, Q, R, P)
            assert dec is not None, f"{name}: accepted a case SciPy itself cannot solve"
            np.testing.assert_array_almost_equal(resid, np.zeros_like(resid), decimal=dec,
                                                 err_msg=f"{name} solver")
    if _independently_valid(A, B, Q, R, dec):
        assert outcomes["scipy"] is not None, "valid solution rejected by the SciPy path"
        if "newton" in outcomes:
            assert outcomes["newton"] is not None, "valid solution rejected after Newton"


# -- the fast path -------------------------------------------------------------------
def _scenario_runs(duration=0.3):
    cfg = LoopConfig(duration=duration, state_source="true", riccati_policy="hold")
    for sc in scenarios.get():
        ref = Setpoint(*sc.target, PARAMS)
        yield sc.name, ref, sc.x0(), cfg


class Recording:
    """Wraps a controller and records (A, B, P, stats) after every step."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.log = []

    @property
    def K(self):
        return self.inner.K

    @property
    def failures(self):
        return self.inner.failures

    @property
    def stats(self):
        return self.inner.stats

    @property
    def projected(self):
        return self.inner.projected

    def set_tension_projection(self, projection):
        self.inner.set_tension_projection(projection)

    def step(self, x_hat, u_prev, x_d, u_ff, k, t=0.0):
        u = self.inner.step(x_hat, u_prev, x_d, u_ff, k, t)
        self.log.append((np.array(x_hat), np.array(u_prev), self.inner.P.copy(),
                         dict(self.inner.stats)))
        return u


def test_fast_controller_matches_reference_along_scenarios():
    P_checked = 0
    for name, ref, x0, cfg in _scenario_runs():
        r_ref = run_loop(ref, x0, params=PARAMS, config=cfg, name=name)
        fc = Recording(fast.FastHinfController(PARAMS, TUNING, policy="hold"))
        r_fast = run_loop(ref, x0, params=PARAMS, config=cfg, name=name, controller=fc)
        np.testing.assert_allclose(r_fast.u, r_ref.u, rtol=0, atol=1e-9, err_msg=name)
        assert len(r_fast.riccati_failures) == len(r_ref.riccati_failures), name
        assert r_fast.settings["controller"] == "hinf-fast"
        # P against SciPy's extended CARE at every sample where a solution was found
        prev_fail = 0
        for x, u, P, stats in fc.log:
            n_fail = len(fc.failures)
            if stats.get("newton", 0) + stats.get("scipy", 0) == 0 or n_fail > prev_fail:
                prev_fail = n_fail
                continue
            A, B = model.linearize(x, u, PARAMS)
            try:
                P_ref = extended_care(A, B)
            except (np.linalg.LinAlgError, ValueError):
                continue
            if np.linalg.eigvalsh(P_ref).min() <= 0:
                continue  # no valid solution here: the controller held its gain
            np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-9 * np.abs(P_ref).max(),
                                       err_msg=name)
            P_checked += 1
    assert P_checked >= 200


def test_fast_riccati_equals_scipy_at_random_operating_points():
    rng = np.random.default_rng(SEED)
    ric = fast.FastRiccati(TUNING.Q, TUNING.r, TUNING.L)
    n_ok = 0
    for _ in range(60):
        x = np.array([rng.uniform(-1, 1), rng.normal(0, 0.5), rng.uniform(-1, 1),
                      rng.normal(0, 0.5), rng.uniform(-0.4, 0.4), rng.normal(0, 1)])
        u = np.array([rng.normal(0, 3), 20 + rng.normal(0, 3)])
        A, B = model.linearize(x, u, PARAMS)
        P_ref = extended_care(A, B)
        if np.linalg.eigvalsh(P_ref).min() <= 0:
            continue
        warm = P_ref * (1 + 0.01 * rng.standard_normal()) + 0.001 * np.eye(6)
        sol = ric.solve(A, B, warm, TUNING.rho)
        assert sol is not None, ric.last_failure
        np.testing.assert_allclose(sol[0], P_ref, rtol=0, atol=1e-9 * np.abs(P_ref).max())
        n_ok += 1
    assert n_ok >= 30


def test_fast_linearizer_and_plant_equal_dm_path():
    rng = np.random.default_rng(SEED + 1)
    lin = fast.FastLinearizer(PARAMS)
    fp = fast.FastPlant(PARAMS, 0.01, 10)
    pl = Plant(PARAMS, Ts=0.01, substeps=10)
    for _ in range(50):
        x = rng.normal(0, 0.5, 6)
        u = np.array([rng.normal(0, 5), 20 + rng.normal(0, 5)])
        A, B = lin(x, u)
        A0, B0 = model.linearize(x, u, PARAMS)
        np.testing.assert_array_equal(A, A0)
        np.testing.assert_array_equal(B, B0)
        np.testing.assert_allclose(fp.step(x, u), pl.step(x, u), rtol=0, atol=1e-12)


def test_fast_plant_bad_input():
    fp = fast.FastPlant(PARAMS)
    with pytest.raises(ValueError, match=r"x must have shape \(6,\); got \(5,\)"):
        fp.step(np.zeros(5), np.zeros(2))
    with pytest.raises(ValueError, match="u must be finite"):
        fp.step(np.zeros(6), np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="Ts"):
        fast.FastPlant(PARAMS, Ts=-1.0)


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_fast_plant_and_linearizer_take_finite_inputs_whose_sum_overflows():
    """Their finiteness test is a sum (a dot with ones): for finite entries whose sum
    overflows they decide by np.isfinite (they used to call the finite u non-finite)."""
    big = np.finfo(float).max
    x = np.array([big, 0.0, big, 0.0, 0.0, 0.0])  # a cart parked at rest far away
    u = np.array([0.0, 20.0])
    np.testing.assert_array_equal(fast.FastPlant(PARAMS).step(x, u), x)
    fast.FastLinearizer(PARAMS)(x, u)
    for call in (fast.FastPlant(PARAMS).step, fast.FastLinearizer(PARAMS)):
        with pytest.raises(ValueError, match="u must be finite"):
            call(x, np.array([0.0, np.nan]))
        with pytest.raises(ValueError, match="x must be finite"):
            call(np.r_[x[:5], np.inf], u)


def test_fast_controller_bad_input():
    fc = fast.FastHinfController(PARAMS, TUNING)
    x = np.zeros(6)
    u = np.array([0.0, 20.0])
    with pytest.raises(ValueError, match="x_hat must be finite"):
        fc.step(np.array([0, 0, np.inf, 0, 0, 0.]), u, x, u, 0)
    with pytest.raises(ValueError, match=r"u_prev must have shape \(2,\)"):
        fc.step(x, np.zeros(3), x, u, 0)
    with pytest.raises(ValueError, match="policy"):
        fast.FastHinfController(PARAMS, TUNING, policy="ignore")


def _anti_stabilising(A, B):
    """A solution of Eq 49 with A - SP anti-Hurwitz: P = -X, X the stabilising one of -A."""
    return -extended_care(-A, B)


@pytest.mark.parametrize("bad", ["nan", "anti"])
def test_fallback_is_counted_and_gives_reference_answer(bad):
    x = np.array([0.1, 0.0, 0.2, 0.0, 0.05, 0.0])
    u = np.array([0.0, 20.0])
    x_d = np.zeros(6)
    fc = fast.FastHinfController(PARAMS, TUNING)
    fc.step(x, u, x_d, u, 0)
    assert fc.stats == {"scipy": 1}
    A, B = model.linearize(x, u, PARAMS)
    fc.P = np.full((6, 6), np.nan) if bad == "nan" else _anti_stabilising(A, B)
    u1 = fc.step(x, u, x_d, u, 1)
    assert fc.stats == {"scipy": 2, "fallback": 1}
    P_ref = extended_care(A, B)
    np.testing.assert_allclose(fc.P, P_ref, rtol=0, atol=1e-9 * np.abs(P_ref).max())
    K_ref = B.T @ P_ref / TUNING.r
    np.testing.assert_allclose(u1, u - K_ref @ (x - x_d), rtol=0, atol=1e-8)
    fc.step(x, u, x_d, u, 2)  # a good warm start again: Newton, no fallback
    assert fc.stats == {"scipy": 2, "fallback": 1, "newton": 1}


def test_hurwitz_check_rejects_anti_stabilising_solution():
    """FastRiccati.check: the stabilising solution passes, the anti-stabilising one fails."""
    ric = fast.FastRiccati(TUNING.Q, TUNING.r, TUNING.L)
    x = np.array([0.0, 0.1, 0.0, 0.0, 0.1, 0.0])
    A, B = model.linearize(x, np.array([0.0, 20.0]), PARAMS)
    S = ric.S_matrix(B, TUNING.rho)
    for P, ok in ((extended_care(A, B), True), (_anti_stabilising(A, B), False)):
        R, res, PSP, PS = ric.residual(A, S, P)
        assert res < hinf.RESIDUAL_TOL  # both solve Eq 49
        failed = ric.check(A, P, res, R, PSP, PS)
        assert (failed is None) == ok, failed


def test_infeasible_rho_raises_like_reference():
    x = np.zeros(6)
    u = np.array([0.0, 20.0])
    tun = Tuning(rho=0.05)
    with pytest.raises(RiccatiError) as e_ref:
        HinfController(PARAMS, tun).step(x, u, x, u, 0)
    with pytest.raises(RiccatiError) as e_fast:
        fast.FastHinfController(PARAMS, tun).step(x, u, x, u, 0)
    assert e_fast.value.condition == e_ref.value.condition
    assert str(e_fast.value) == str(e_ref.value)


def test_benchmark_baseline_does_the_same_work():
    """The naive baseline of the benchmark (benchmarks/naive.py: SymPy lambdify + SciPy
    CARE) gives the same A, B and u as the generated model and the reference controller."""
    pytest.importorskip("sympy")
    from benchmarks.naive import naive_linearizer
    from crane_ctrl import bench

    rng = np.random.default_rng(SEED + 2)
    lin = naive_linearizer()
    naive = bench.NaiveController(PARAMS, TUNING, lin)
    for _ in range(5):
        x = rng.normal(0, 0.3, 6)
        u = np.array([rng.normal(0, 2), 20 + rng.normal(0, 2)])
        A, B = lin(x, u, PARAMS.vector())
        A0, B0 = model.linearize(x, u, PARAMS)
        np.testing.assert_allclose(A, A0, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(B, B0, rtol=1e-12, atol=1e-12)
        ref = HinfController(PARAMS, TUNING)
        x_d = np.zeros(6)
        np.testing.assert_allclose(naive.step(x, u, x_d, u), ref.step(x, u, x_d, u, 0),
                                   rtol=0, atol=1e-8)


def test_benchmark_header_names_cpu_governor_and_load(monkeypatch):
    """The header states the CPU model, clock, governor and load; a machine without
    cpufreq says 'unavailable' instead of guessing."""
    from crane_ctrl import bench

    info = bench.machine_info()
    text = "\n".join(bench.machine_lines(info))
    assert info["cpu"] in text and "frequency governor" in text and "load average" in text
    assert info["cpus"] == os.cpu_count()
    monkeypatch.setattr(bench, "_read", lambda path: None)  # no /proc, no /sys
    assert bench.cpu_info() == {"cpu": "unknown", "cpus": os.cpu_count(), "cpu_mhz": [],
                                "governor": "unavailable"}


@pytest.mark.needs_cc
@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_benchmark_times_the_pure_c_example(monkeypatch):
    """The bench builds examples/closed_loop.c with the library's flags and reads the
    example's own timing, with a paired measurement right before each run; a failed
    build is reported, not raised."""
    from crane_ctrl import bench, cbackend
    calls = []
    res = bench.pure_c_example(cbackend, runs=2, before_each=lambda: calls.append(1) or 7.0)
    assert "error" not in res, res
    assert res["median_us"][0] > 0 and res["max_us"][0] >= res["median_us"][0]
    assert res["before"] == [7.0, 7.0] and len(calls) == len(res["median_us"]) == 2
    monkeypatch.setenv("CC", "false")  # a "compiler" that always fails
    assert "failed" in bench.pure_c_example(cbackend, runs=1)["error"]


def test_fused_step_margin_is_hinf_hurwitz_margin():
    """The fused step's Lyapunov certificate W = Q + PSP - R - 2cP uses
    c = hinf.hurwitz_margin(A, Q, S) (the judge's margin), recomputed here in NumPy
    from the step's own A, B and P."""
    tun = Tuning()
    f = fast.fused_step_function(tun.Q, tun.r, tun.L)
    x = np.array([0.2, 0.1, 1.0, -0.1, 0.1, 0.2])
    u = model.holding_input(x, Params())
    A0, B0 = model.linearize(x, u, Params())
    P0 = hinf.solve_hinf_are(A0, B0, tun.Q, r=tun.r, rho=tun.rho).P
    out = f(x, u, Params().vector(), x, u, P0, tun.rho)
    P, W, A, B = (np.array(out[i]) for i in (0, 4, 6, 7))
    S = hinf.riccati_S(B, tun.L, tun.r, tun.rho)
    AtP = A.T @ P
    R = AtP + AtP.T + tun.Q - P @ S @ P
    c = hinf.hurwitz_margin(A, tun.Q, S)
    W_np = tun.Q + P @ S @ P - R - 2 * c * P
    assert np.abs(W - W_np).max() <= 1e-9 * np.abs(W_np).max()
    # the margin term is resolved: a different c would not match
    assert np.abs(2 * c * P).max() > 100 * np.abs(W - W_np).max()
