"""Tests of derive/crosscheck.py: verdicts recomputed, planted errors, flat output."""

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from crane_ctrl import model
from derive import crosscheck as cc
from derive.symbols import L3, M, m, x5

SEED = 7


def _verdict(rows, eq, quantity, against):
    hits = [r for r in rows if (r.eq, r.quantity, r.against) == (eq, quantity, against)]
    assert len(hits) == 1, (eq, quantity, against, len(hits))
    return hits[0]


def _check(src, eq, quantity, against):
    """Recompute one comparison on the (possibly perturbed) printed data."""
    pv = cc.printed_values(src)
    from derive.lagrange import derive
    d = derive()
    if quantity.startswith("M") and len(quantity) == 3:
        return cc.compare(eq, quantity, against, src.MINORS[quantity], d.minors[quantity])
    if quantity == "f(x)":
        return cc.compare(eq, quantity, against, cc.fill(src.F_EQ25, src, pv), d.f)
    el = {"12": 0, "13": 1, "19": 2}[eq]
    tau = [sp.Symbol("u1", real=True), sp.Symbol("u2", real=True), 0][el]
    return cc.compare(eq, quantity, against, src.EULER_LAGRANGE[eq],
                      d.euler_lagrange[el] - tau)


def _numpy_minors(Mq):
    return np.array([[np.linalg.det(np.delete(np.delete(Mq, i, 0), j, 1)) for j in range(3)]
                     for i in range(3)])


def test_printed_minors_verdicts_match_an_independent_numpy_minor():
    # Independent truth: the minors of the mass matrix (written here) by numpy.
    rng = np.random.default_rng(SEED)
    src = cc.paper_copy()
    for _ in range(3):
        th = rng.uniform(-np.pi, np.pi)
        Mv, mv, Lv = rng.uniform(0.5, 2.0, 3)
        Mq = np.array([[Mv + mv, 0, mv * Lv * np.cos(th)], [0, Mv + mv, mv * Lv * np.sin(th)],
                       [mv * Lv * np.cos(th), mv * Lv * np.sin(th), mv * Lv**2]])
        true = _numpy_minors(Mq)
        for i in range(3):
            for j in range(3):
                name = f"M{i + 1}{j + 1}"
                printed = float(src.MINORS[name].subs({x5: th, M: Mv, m: mv, L3: Lv}))
                row = _check(src, "22", name, "derived")
                assert (row.verdict == cc.AGREES) == np.isclose(printed, true[i, j]), name


def test_planted_errors_are_caught_and_equivalent_forms_agree():
    src = cc.paper_copy()
    c5, s5 = sp.cos(x5), sp.sin(x5)
    # A factor 2 in M22 and a sign in Eq 12 are reported.
    src.MINORS["M22"] = 2 * src.MINORS["M22"]
    row = _check(src, "22", "M22", "derived")
    assert row.verdict == cc.DISAGREES and "factor 2" in row.diagnosis
    src.EULER_LAGRANGE["12"] = -src.EULER_LAGRANGE["12"]
    row = _check(src, "12", "Euler-Lagrange x equation", "derived")
    assert row.verdict == cc.DISAGREES and "opposite sign" in row.diagnosis
    # Equivalent rewrites still agree.
    src = cc.paper_copy()
    src.MINORS["M12"] = -(m * L3) ** 2 * sp.sin(2 * x5) / 2
    src.MINORS["M22"] = (M + m) * m * L3**2 - (m * L3) ** 2 * (1 - s5**2)
    assert _check(src, "22", "M12", "derived").verdict == cc.AGREES
    assert _check(src, "22", "M22", "derived").verdict == cc.AGREES
    # Fixing the M11 typo makes M11 agree.
    src.MINORS["M11"] = (M + m) * m * L3**2 - (m * L3 * s5) ** 2 + 0 * c5
    assert _check(src, "22", "M11", "derived").verdict == cc.AGREES


def _jet(t, k_max=5):
    """Payload trajectory x_p = 0.3 sin(1.1 t) + 0.1 t^2, y_p = -1 + 0.2 cos(0.7 t)
    and its analytic derivatives of orders 0..k_max: shape (2, k_max + 1)."""
    a, w1, b, w2 = 0.3, 1.1, 0.2, 0.7
    xs, ys = [], []
    for k in range(k_max + 1):
        xk = a * w1**k * np.sin(w1 * t + k * np.pi / 2)
        xk += {0: 0.1 * t**2, 1: 0.2 * t, 2: 0.2}.get(k, 0.0)
        yk = b * w2**k * np.cos(w2 * t + k * np.pi / 2) + (-1.0 if k == 0 else 0.0)
        xs.append(xk)
        ys.append(yk)
    return np.array([xs, ys])


@pytest.mark.parametrize("t", [0.0, 0.7, 1.9, 3.3])
def test_flat_maps_reproduce_the_dynamics(t):
    params = model.Params()
    p = params.vector()
    Y6 = _jet(t)
    Y = Y6[:, :5]
    x = model.flat_state(Y, params)
    u = model.flat_input(Y, params)
    # d/dt flat_state from the next derivative order: J_Y(flat_state) vec(Ydot).
    Ys = ca.SX.sym("Y", 2, 5)
    fs = model.function("flat_state")
    J = ca.Function("J", [Ys], [ca.jacobian(fs(Ys, p), ca.vec(Ys))])
    Ydot = Y6[:, 1:6]
    dxdt = np.asarray(J(Y)).reshape(6, 10) @ Ydot.reshape(-1, order="F")
    np.testing.assert_allclose(model.xdot(x, u, params), dxdt, atol=1e-9, rtol=1e-9)
    # The payload of the state is the flat output.
    np.testing.assert_allclose([x[0] + 0.5 * np.sin(x[4]), x[2] - 0.5 * np.cos(x[4])],
                               Y[:, 0], atol=1e-12)


def test_flat_maps_finite_difference_agrees():
    # Second, independent truth: central differences of flat_state along time.
    params, t, h = model.Params(), 1.3, 1e-4
    xp = model.flat_state(_jet(t + h)[:, :5], params)
    xm = model.flat_state(_jet(t - h)[:, :5], params)
    Y = _jet(t)[:, :5]
    fd = (xp - xm) / (2 * h)
    rhs = model.xdot(model.flat_state(Y, params), model.flat_input(Y, params), params)
    np.testing.assert_allclose(rhs, fd, atol=1e-6)
