"""The H-infinity Riccati solver against closed forms and SciPy."""

import numpy as np
import pytest
import scipy.linalg as sla

from crane_ctrl import model
from crane_ctrl.errors import RiccatiError
from crane_ctrl.hinf import min_rho, solve_hinf_are
from crane_ctrl.loop import LoopConfig, Tuning, run_loop
from crane_ctrl.refs import Setpoint
from tests.conftest import random_states

Q = np.diag([20.0, 1.0, 20.0, 1.0, 5.0, 0.5])
R_SMALL = 0.05


def scipy_extended(A, B, Q, r, rho, L):
    """Eq 49 as SciPy's CARE with B -> [B L], R -> diag(r/2 I, -rho^2 I)."""
    m, k = B.shape[1], L.shape[1]
    R = sla.block_diag((r / 2) * np.eye(m), -(rho**2) * np.eye(k))
    return sla.solve_continuous_are(A, np.hstack([B, L]), Q, R)


@pytest.mark.parametrize("rho", [2.0, 1.2, 1.01])
def test_scalar_oracle(rho):
    G = 1 - 1 / rho**2
    res = solve_hinf_are([[1.0]], [[1.0]], [[1.0]], r=2, rho=rho, L=[[1.0]])
    assert res.P[0, 0] == pytest.approx((1 + np.sqrt(1 + G)) / G, rel=1e-12)
    assert res.K[0, 0] == pytest.approx(res.P[0, 0] / 2, rel=1e-15)


@pytest.mark.parametrize("rho", [1.0, 0.99, 0.5])
def test_scalar_oracle_infeasible_names_rho(rho):
    with pytest.raises(RiccatiError, match=f"rho={rho:g}") as err:
        solve_hinf_are([[1.0]], [[1.0]], [[1.0]], r=2, rho=rho, L=[[1.0]])
    assert err.value.rho == rho
    assert err.value.min_rho == pytest.approx(1.0, rel=1e-5)  # the oracle's bound
    assert isinstance(err.value, np.linalg.LinAlgError) and isinstance(err.value, ValueError)


def crane_operating_points(rng, params):
    """Random states plus states sampled along a closed-loop run."""
    pts = [(x, np.array([rng.uniform(-10, 10), rng.uniform(12, 35)]))
           for x in random_states(rng, 200, swing=0.6)]
    run = run_loop(Setpoint(0.8, 1.6, params), np.array([-0.5, 0, 0.6, 0, 0.2, 0]),
                   params=params, config=LoopConfig(state_source="true", duration=2.0,
                                                    backend="reference"))
    pts += [(run.x[k], run.u[k - 1]) for k in range(1, 200, 4)]
    return pts


def test_matches_scipy_extended_form_at_crane_points(rng, params):
    """Where rho = 10 is infeasible, SciPy's answer must fail an independent
    check too (it raises, or P is not PD, or A - SP is not Hurwitz)."""
    L = np.eye(6)
    compared = 0
    for x, u in crane_operating_points(rng, params):
        A, B = model.linearize(x, u, params)
        try:
            res = solve_hinf_are(A, B, Q, r=R_SMALL, rho=10.0, explain=False)
        except RiccatiError:
            try:
                P_bad = scipy_extended(A, B, Q, R_SMALL, 10.0, L)
            except (np.linalg.LinAlgError, ValueError):
                continue
            S = (2 / R_SMALL) * B @ B.T - L @ L.T / 100.0
            assert (np.linalg.eigvalsh(0.5 * (P_bad + P_bad.T)).min() <= 0
                    or np.linalg.eigvals(A - S @ P_bad).real.max() >= 0)
            continue
        compared += 1
        P_ref = scipy_extended(A, B, Q, R_SMALL, 10.0, L)
        assert np.abs(res.P - P_ref).max() <= 1e-9 * np.abs(P_ref).max()
        np.testing.assert_allclose(res.K, B.T @ P_ref / R_SMALL, rtol=1e-8, atol=1e-9)
    assert compared >= 200


def test_warm_start_matches_scipy(rng, params):
    x = np.array([0.2, 0.1, 1.0, -0.2, 0.3, 0.4])
    A, B = model.linearize(x, [1.0, 20.0], params)
    P0 = solve_hinf_are(A, B, Q, r=R_SMALL, rho=10.0).P
    for _ in range(30):
        x2 = x + rng.normal(scale=0.02, size=6)
        A2, B2 = model.linearize(x2, [1.2, 19.5], params)
        stats = {}
        res = solve_hinf_are(A2, B2, Q, r=R_SMALL, rho=10.0, P_warm=P0, stats=stats)
        P_ref = scipy_extended(A2, B2, Q, R_SMALL, 10.0, np.eye(6))
        assert res.solver == "newton" and stats == {"newton": 1}
        assert np.abs(res.P - P_ref).max() <= 1e-9 * np.abs(P_ref).max()


def test_gain_is_half_the_lqr_gain_and_p_tends_to_lqr(params):
    """As rho grows, P -> the LQR solution for R = r/2, and K = (1/r)B'P is
    then half of the LQR gain R^-1 B'P."""
    A, B = model.linearize([0.1, 0, 1, 0, 0.2, 0], [0.0, 20.0], params)
    r = R_SMALL
    P_lqr = sla.solve_continuous_are(A, B, Q, (r / 2) * np.eye(2))
    K_lqr = np.linalg.solve((r / 2) * np.eye(2), B.T @ P_lqr)
    gaps = []
    for rho in (5.0, 20.0, 100.0, 1e3, 1e5):
        P = solve_hinf_are(A, B, Q, r=r, rho=rho).P
        gaps.append(np.abs(P - P_lqr).max() / np.abs(P_lqr).max())
    assert all(a > b for a, b in zip(gaps, gaps[1:]))
    assert gaps[-1] < 1e-8
    K = solve_hinf_are(A, B, Q, r=r, rho=1e5).K
    np.testing.assert_allclose(K, 0.5 * K_lqr, rtol=1e-7, atol=1e-7)


def test_closed_loop_eigenvalues_are_stable(params):
    A, B = model.linearize([0.1, 0.3, 1, 0, 0.2, 0.1], [0.5, 21.0], params)
    res = solve_hinf_are(A, B, Q, r=R_SMALL, rho=10.0)
    np.testing.assert_allclose(np.sort_complex(res.closed_loop_eigs),
                               np.sort_complex(np.linalg.eigvals(A - B @ res.K)))
    assert res.closed_loop_eigs.real.max() < 0 and res.riccati_eigs.real.max() < 0


def test_min_rho_brackets_feasibility(params):
    A, B = model.linearize([0.0, 0.0, 1.0, 0.0, 0.1, 0.0], [0.0, 20.0], params)
    rho_star = min_rho(A, B, Q, r=R_SMALL)
    solve_hinf_are(A, B, Q, r=R_SMALL, rho=rho_star)  # feasible at the bound
    with pytest.raises(RiccatiError) as err:
        solve_hinf_are(A, B, Q, r=R_SMALL, rho=0.99 * rho_star)
    assert err.value.min_rho == pytest.approx(rho_star, rel=1e-5)
    assert f"{0.99 * rho_star:g}" in str(err.value)


def test_never_returns_negative_definite_solution():
    """Just below the scalar bound SciPy returns a negative P without raising."""
    G = 1 - 1 / 0.99**2
    P_scipy = scipy_extended(np.eye(1), np.eye(1), np.eye(1), 2.0, 0.99, np.eye(1))
    assert P_scipy[0, 0] < 0 and P_scipy[0, 0] == pytest.approx((1 + np.sqrt(1 + G)) / G)
    with pytest.raises(RiccatiError, match="not positive definite"):
        solve_hinf_are(np.eye(1), np.eye(1), np.eye(1), r=2.0, rho=0.99, L=np.eye(1))


@pytest.mark.parametrize("kwargs,match", [
    (dict(A=np.eye(5)), r"B must have shape \(5, m\)"),
    (dict(Q=np.triu(np.ones((6, 6)))), "Q must be symmetric"),
    (dict(Q=-np.eye(6)), "Q must be positive semi-definite"),
    (dict(r=0.0), "r must be a finite positive number; got 0.0"),
    (dict(rho=-1.0), "rho must be a finite positive number; got -1.0"),
    (dict(L=np.eye(5)), r"L must have shape \(6, k\); got \(5, 5\)"),
    (dict(A=np.full((6, 6), np.nan)), "A must be finite"),
])
def test_bad_input_names_the_argument(kwargs, match, params):
    A, B = model.linearize(np.zeros(6), [0, 20], params)
    args = dict(A=A, B=B, Q=Q, r=R_SMALL, rho=10.0, L=None)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        solve_hinf_are(args["A"], args["B"], args["Q"], r=args["r"], rho=args["rho"],
                       L=args["L"])


def test_tuning_rejects_bad_values():
    with pytest.raises(ValueError, match="Q must be symmetric"):
        Tuning(Q=np.triu(np.ones((6, 6))))
    with pytest.raises(ValueError, match="rho must be"):
        Tuning(rho=0)


def test_condition_estimate_bounds_sun_condition_and_forward_error(rng):
    """HinfResult.condition (hinf.care_condition) bounds Sun's condition number from
    above (independent formula in test_riccati_fuzz) and condition * backward_error
    bounds the actual error of a perturbed P to first order."""
    from test_riccati_fuzz import sun_condition

    from crane_ctrl import hinf
    for _ in range(10):
        n = 4
        A = rng.standard_normal((n, n))
        B = rng.standard_normal((n, 2))
        G = rng.standard_normal((n, n))
        Q = G @ G.T
        bound = hinf.feasibility_bound(A, B, Q, r=0.5)
        res = solve_hinf_are(A, B, Q, r=0.5, rho=2 * bound.rho)
        S = hinf.riccati_S(B, np.eye(n), 0.5, 2 * bound.rho)
        assert res.condition >= sun_condition(A, Q, S, res.P) * (1 - 1e-9)
        E = rng.standard_normal((n, n))
        P_off = res.P + 1e-7 * np.linalg.norm(res.P) * (E + E.T) / np.linalg.norm(E + E.T)
        err = np.linalg.norm(P_off - res.P) / np.linalg.norm(res.P)
        assert err <= 1.01 * res.condition * hinf.backward_error(A, Q, S, P_off)


def test_backward_error_is_at_rounding_level_where_old_residual_was_not():
    """The issue's reproducer: SciPy's P (within 1e-8 of the 50-digit reference) had
    an old relative residual above 1e-9 (rounding in P S P, S = (2/r) BB' with
    r = 0.0026, over ||A'P|| + ||PSP|| that cancel); its backward error divides by
    ||S|| ||P||^2, which bounds that rounding, and is at the rounding level."""
    from test_riccati_fuzz import REPRO

    from crane_ctrl import hinf
    A, B, Q, r = REPRO["A"], REPRO["B"], REPRO["Q"], REPRO["r"]
    rho = 683.9314735482936
    P = scipy_extended(A, B, Q, r, rho, np.eye(2))
    S = hinf.riccati_S(B, np.eye(2), r, rho)
    assert hinf.relative_residual(A, Q, S, P) > 1e-10
    assert hinf.backward_error(A, Q, S, P) < 1e-14
    assert hinf.backward_error(A, Q, S, P) <= hinf.relative_residual(A, Q, S, P)
