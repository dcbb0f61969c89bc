"""Library input checks (crane_ctrl/checks.py) and their use by every validator:
real-valued arrays only, no bool for a number, one symmetry rule, one-line
InputError messages naming the value (issue 18)."""

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from crane_ctrl import checks, model
from crane_ctrl.errors import InputError
from crane_ctrl.hinf import solve_hinf_are
from crane_ctrl.hkf import Y_MAX, FilterSettings, HInfKalmanFilter, check_measurement
from crane_ctrl.model import Params
from crane_ctrl.offsetfree import DisturbanceFilter
from crane_ctrl.settings import Tuning

X0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
Q_PAPER = np.diag([20.0, 1.0, 20.0, 1.0, 5.0, 0.5])


def crane_AB():
    return model.linearize(X0, model.holding_input(X0, Params()), Params())


def one_line_error(excinfo, *words):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


# ------------------------------------------------------------------ real-valued only

@pytest.mark.parametrize("which", ["A", "B", "Q", "L", "P_warm"])
def test_complex_matrix_refused_by_solve_hinf_are(which):
    A, B = crane_AB()
    args = dict(A=A, B=B, Q=Q_PAPER, L=np.eye(6),
                P_warm=solve_hinf_are(A, B, Q_PAPER, r=0.05, rho=10).P)
    args[which] = args[which] + 1e-3j  # a nonzero imaginary part would be silently dropped
    with pytest.raises(InputError) as exc:
        solve_hinf_are(args["A"], args["B"], args["Q"], r=0.05, rho=10, L=args["L"],
                       P_warm=args["P_warm"])
    one_line_error(exc, which, "real-valued", "0.001")


def test_complex_with_zero_imaginary_part_also_refused():
    A, B = crane_AB()
    with pytest.raises(InputError, match="A must be real-valued"):
        solve_hinf_are(A.astype(complex), B, Q_PAPER, r=0.05, rho=10)


@pytest.mark.parametrize("call, name", [
    (lambda: model.xdot(X0 + 0j, [0, 20], Params()), "x"),
    (lambda: model.linearize(X0, np.array([0, 20]) + 1j, Params()), "u"),
    (lambda: model.xdot(X0, [0, 20], np.array([1, 1, 0.5, 10]) + 0j), "params"),
    (lambda: FilterSettings(P0=np.eye(6) * (0.01 + 0j)), "P0"),
    (lambda: FilterSettings(Rf=np.eye(3) * (1e-6 + 1e-9j)), "Rf"),
    (lambda: HInfKalmanFilter(Params(), X0).update(np.array([0, 1, 0]) + 1e-9j, 0), "y"),
    (lambda: DisturbanceFilter(Params(), X0).update(np.array([0, 1, 0]) + 1e-9j, 0), "y"),
])
def test_complex_refused_everywhere(call, name):
    with pytest.raises(InputError) as exc:
        call()
    one_line_error(exc, name, "real-valued")


@pytest.mark.parametrize("value", [True, np.bool_(True), "1", None, 1 + 0j, [1.0]])
def test_r_must_be_a_real_number(value):
    A, B = crane_AB()
    with pytest.raises(InputError) as exc:
        solve_hinf_are(A, B, Q_PAPER, r=value, rho=10)
    one_line_error(exc, "r must be a real number")


@pytest.mark.parametrize("field", ["M", "m", "L3", "g"])
@pytest.mark.parametrize("value", [True, "1.0", 1j])
def test_params_refuse_bool_str_complex(field, value):
    with pytest.raises(InputError) as exc:
        Params(**{field: value})
    one_line_error(exc, f"Params.{field}")


def test_bool_array_refused():
    with pytest.raises(InputError, match="x must hold numbers; got a boolean array"):
        model.xdot(np.ones(6, dtype=bool), [0, 20], Params())


def test_numpy_and_0d_real_scalars_accepted():
    A, B = crane_AB()
    ref = solve_hinf_are(A, B, Q_PAPER, r=0.05, rho=10).P
    for r in (np.float64(0.05), np.array(0.05)):
        assert np.array_equal(solve_hinf_are(A, B, Q_PAPER, r=r, rho=np.int64(10)).P, ref)
    assert solve_hinf_are(A, B, Q_PAPER, r=np.float32(0.05), rho=10).P.shape == (6, 6)
    assert Params(M=np.int64(2), m=np.float32(0.5)).M == 2.0
    assert checks.real_array([1, 2.5], "v").dtype == np.float64


# ------------------------------------------------------------------ one symmetry rule

def test_q_asymmetric_by_1e11_is_solved_as_its_symmetric_part():
    """Within the rule: accepted, and the result is that of (Q + Q')/2, compared with
    SciPy's CARE (the independent reference) on the exactly symmetric Q."""
    A, B = crane_AB()
    Q = Q_PAPER.copy()
    Q[0, 1] += 1e-11
    res = solve_hinf_are(A, B, Q, r=0.05, rho=10)
    Qs = 0.5 * (Q + Q.T)
    BL = np.hstack([np.sqrt(2 / 0.05) * B, np.eye(6) / 10])
    P_ref = sla.solve_continuous_are(A, BL, Qs, np.diag([1, 1, -1, -1, -1, -1, -1, -1.0]))
    assert np.linalg.norm(res.P - P_ref) < 1e-9 * np.linalg.norm(P_ref)
    assert np.array_equal(res.P, res.P.T)


def test_q_asymmetric_beyond_the_rule_refused_with_a_symmetry_message():
    A, B = crane_AB()
    Q = Q_PAPER.copy()
    Q[0, 1] += 1e-6
    with pytest.raises(InputError) as exc:
        solve_hinf_are(A, B, Q, r=0.05, rho=10)
    msg = one_line_error(exc, "Q must be symmetric", "1e-06")
    assert "Hamiltonian" not in msg and "rho" not in msg


@pytest.mark.parametrize("make, name", [
    (lambda M: Tuning(Q=M), "Q"),
    (lambda M: FilterSettings(P0=M), "P0"),
    (lambda M: FilterSettings(Qf=M), "Qf"),
    (lambda M: FilterSettings(W=M), "W"),
])
def test_same_symmetry_rule_in_every_validator(make, name):
    base = np.diag([0.04, 0.25, 0.04, 0.25, 0.04, 0.25])
    scale = np.linalg.norm(base)
    inside, outside = base.copy(), base.copy()
    inside[0, 1] += 0.5 * checks.SYM_RTOL * scale  # ||M - M'||_F = 0.5 sqrt(2) rtol ||M||_F
    outside[0, 1] += 2.0 * checks.SYM_RTOL * scale
    made = make(inside)
    stored = made.Q if name == "Q" else getattr(made, name)
    assert np.array_equal(stored, stored.T)  # stored symmetrised
    with pytest.raises(InputError, match=f"{name} must be symmetric"):
        make(outside)


def test_symmetric_returns_the_symmetric_part():
    M = np.array([[2.0, 1.0], [1.0 + 1e-12, 3.0]])
    S = checks.symmetric(M, "M", definite="pd")
    assert S[0, 1] == S[1, 0] == 0.5 * (1.0 + 1.0 + 1e-12)
    with pytest.raises(InputError, match="M must be positive definite"):
        checks.symmetric(-M, "M", definite="pd")


# ------------------------------------------------------------------ huge rho

@pytest.mark.parametrize("rho", [1e154, 1e200, 1e308])
def test_huge_rho_is_the_lqr_limit(rho):
    """(1/rho)^2 underflows: Eq 49 is then the LQR CARE with R = r/2 (SciPy, reference)."""
    A, B = crane_AB()
    res = solve_hinf_are(A, B, Q_PAPER, r=0.05, rho=rho)
    P_lqr = sla.solve_continuous_are(A, B, Q_PAPER, 0.025 * np.eye(2))
    assert np.linalg.norm(res.P - P_lqr) < 1e-9 * np.linalg.norm(P_lqr)


# ------------------------------------------------------------------ all_finite

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None)
@given(st.lists(FLOATS, min_size=1, max_size=12))
def test_all_finite_is_np_isfinite(values):
    arr = np.array(values)
    with np.errstate(over="ignore", invalid="ignore"):
        got = checks.all_finite(arr)
    assert got == bool(np.all(np.isfinite(arr)))


def test_all_finite_on_entries_whose_sum_overflows():
    big = np.finfo(float).max
    with np.errstate(over="ignore", invalid="ignore"):
        assert checks.all_finite(np.array([big, big, -0.0, 5e-324]))
        assert not checks.all_finite(np.array([big, big, np.nan]))
        assert not checks.all_finite(np.array([np.inf, -np.inf]))


# ------------------------------------------------------------------ measurements

@pytest.mark.parametrize("filt", [HInfKalmanFilter, DisturbanceFilter])
@pytest.mark.parametrize("bad", [1e300, 2 * Y_MAX, -np.inf, np.inf, np.nan])
def test_filters_refuse_out_of_range_measurements(filt, bad):
    f = filt(Params(), X0)
    y = np.array([0.0, 1.0, bad])
    before = f.x_hat.copy(), np.array(f.P)
    with pytest.raises(InputError) as exc:
        f.update(y, 0)
    one_line_error(exc, "y must")
    assert np.array_equal(f.x_hat, before[0]) and np.array_equal(f.P, before[1])


def test_measurement_at_the_bound_accepted():
    y = np.array([Y_MAX, -Y_MAX, 0.0])
    assert np.array_equal(check_measurement(y), y)


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_controller_step_refuses_complex_state(backend):
    from crane_ctrl.backends import CONTROLLERS

    ctrl = CONTROLLERS[backend](Params(), Tuning())
    u0 = model.holding_input(X0, Params())
    with pytest.raises(InputError, match="x_hat must be real-valued"):
        ctrl.step(X0 + 1e-3j, u0, X0, u0)
