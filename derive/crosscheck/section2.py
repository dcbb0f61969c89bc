"""Section 2 (Eqs 1-31 and the text around them): the model and its flatness."""

import math
from functools import lru_cache

import numpy as np
import sympy as sp

from ..flatness import ORDER, XP, YP, flat_maps, total_derivative
from ..lagrange import derive, payload_position
from ..symbols import (
    INPUT,
    L3,
    QDD,
    STATE,
    M,
    g,
    m,
    t,
    th_t,
    thdd,
    to_state,
    u1,
    u2,
    x1,
    x2,
    x3,
    x4,
    x5,
    x6,
    xdd,
    xR_t,
    ydd,
    yR_t,
)
from .engine import (
    AGREES,
    DISAGREES,
    MINOR_NAMES,
    N_POINTS,
    P_NOMINAL,
    SEED,
    Row,
    _points,
    _relation,
    _src,
    compare,
    defined_values,
    derived_values,
    fill,
    fmt,
    not_comparable,
    printed_values,
    symbolic_zero,
)
from .explanations import EXPLAIN


def euler_lagrange_of_printed_L(src):
    """Eqs 9-11 applied to the printed Lagrangian (Eq 8): lhs - tau_i in state symbols."""
    L8 = src.ENERGIES[src.EULER_LAGRANGE_LAGRANGIAN]["L"]
    to_t = {x1: xR_t, x3: yR_t, x5: th_t, x2: xR_t.diff(t), x4: yR_t.diff(t), x6: th_t.diff(t)}
    Lt = L8.subs(to_t, simultaneous=True)
    forces = [src.EULER_LAGRANGE_FORCES_EQ9_11[k] for k in ("9", "10", "11")]
    out = []
    for q, f in zip((xR_t, yR_t, th_t), forces):
        lhs = sp.diff(Lt, q.diff(t)).diff(t) - sp.diff(Lt, q)
        out.append(sp.expand(to_state(lhs)) - f)
    return out


def section2_rows(src=None):
    """Rows of Section 2 (Eqs 1-31 and text), in the paper's order; ``src`` is the
    printed data."""
    src = _src(src)
    d = derive()
    pts = _points()
    rows = []

    def cmp(eq, quantity, against, p, r):
        rows.append(compare(eq, quantity, against, p, r,
                            EXPLAIN.get((eq, quantity, against), ""), pts))

    pv = printed_values(src)
    _eqs_1_to_19(src, d, cmp, rows)
    _eqs_20_to_22(src, d, cmp, rows, pv)
    _eqs_23_to_26(src, d, cmp, rows, pv)
    _section_2_2(src, d, cmp, rows, pv)
    return rows


def _eqs_1_to_19(src, d, cmp, rows) -> None:
    """Section 2.1: the geometry, the energies (Eqs 1-8), the Euler-Lagrange
    equations as printed (Eqs 9-19) and the body-frame constraint (Eqs 15-16)."""
    # Section 2.1 text and Eqs 1-8
    rows.append(not_comparable("1", "cable geometry", "cable lengths L1, L2 are not states of "
                               "the derived model (cables only transmit F1, F2)"))
    xp, yp = payload_position()
    cmp("2.1 (text)", "payload position", "derived", src.PAYLOAD_POSITION,
        to_state(sp.Matrix([xp, yp])))
    cmp("2.1 (text)", "payload velocity", "derived", src.PAYLOAD_VELOCITY,
        to_state(sp.Matrix([xp.diff(t), yp.diff(t)])))
    derived_energy = {"K_c": d.K_cart, "K_L": d.K_load, "K": d.K, "P": d.P, "L": d.L}
    for eq in sorted(src.ENERGIES, key=int):
        for q, expr in src.ENERGIES[eq].items():
            cmp(eq, q, "derived", expr, derived_energy[q])
    cmp("6", "mass matrix M~", "derived", src.MASS_MATRIX_EQ6, d.mass_matrix)
    # Eqs 9-11 as printed: d/dt dL/dqdot_i - dL/dq_i - tau_i applied to Eq 8's L.
    el_printed = euler_lagrange_of_printed_L(src)
    for k, eq in enumerate(("9", "10", "11")):
        cmp(eq, "Euler-Lagrange equation applied to Eq 8", "derived",
            el_printed[k], d.euler_lagrange[k] - [u1, u2, 0][k])

    # Eqs 12-19
    tau = [u1, u2, sp.S.Zero]
    names = ["Euler-Lagrange x equation", "Euler-Lagrange y equation",
             "Euler-Lagrange theta equation"]
    el = src.EULER_LAGRANGE
    for k, (a, b) in enumerate((("12", "17"), ("13", "18"), ("14", "19"))):
        cmp(a, names[k], f"Eq {9 + k} applied to Eq 8", el[a], el_printed[k])
        for eq in (a, b):
            cmp(eq, names[k], "derived", el[eq], d.euler_lagrange[k] - tau[k])
        cmp(b if k < 2 else a, names[k], f"Eq {a}" if k < 2 else f"Eq {b}",
            el[b] if k < 2 else el[a], el[a] if k < 2 else el[b])
    cmp("14 (text)", "last row of Eq 14 claimed = 0", "derived", src.EQ14_LAST_ROW, 0)
    cmp("14 (text)", "factored form of the last row", "Eq 14", src.EQ14_LAST_ROW_FACTORED,
        src.EQ14_LAST_ROW)
    cmp("15", "load velocity (inertial frame)", "derived", src.PAYLOAD_VELOCITY,
        to_state(sp.Matrix([xp.diff(t), yp.diff(t)])))
    body = src.ROTATION_EQ15 * src.PAYLOAD_VELOCITY
    cmp("16", "body-frame transverse velocity, first line", "Eq 15", src.EQ16_BODY_TRANSVERSE,
        body[1])
    cmp("16", "implication (first line => second line)", "Eq 16", src.EQ16_CONSTRAINT,
        src.EQ16_BODY_TRANSVERSE)
    cmp("16", "body-frame transverse load velocity = 0", "derived", src.EQ16_BODY_TRANSVERSE, 0)
    cmp("16", "constraint -xdot_R sin th + ydot_R cos th = 0", "derived", src.EQ16_CONSTRAINT, 0)


def _eqs_20_to_22(src, d, cmp, rows, pv) -> None:
    """Eqs 20-22: M, C, G, the minors M_ij, det M and M^-1."""
    tau = [u1, u2, sp.S.Zero]
    el = src.EULER_LAGRANGE
    # Eq 20-21
    cmp("20", "M(q)", "derived", src.MASS_MATRIX_EQ20, d.mass_matrix)
    cmp("20", "C(q, qdot)", "derived", src.CORIOLIS_EQ20, d.coriolis)
    cmp("20", "G(q)", "derived", src.GRAVITY_EQ20, d.gravity)
    lhs20 = src.MASS_MATRIX_EQ20 * src.QDD + src.CORIOLIS_EQ20 + src.GRAVITY_EQ20 - src.TAU_EQ20
    cmp("20", "M qdd + C + G - tau", "derived", lhs20,
        sp.Matrix([d.euler_lagrange[k] - tau[k] for k in range(3)]))
    cmp("20", "M qdd + C + G - tau", "Eqs 17-19", lhs20,
        sp.Matrix([el["17"], el["18"], el["19"]]))
    cmp("20", "G3", "Eq 19", src.GRAVITY_EQ20[2], el["19"].subs({xdd: 0, ydd: 0, thdd: 0}))
    rows.append(not_comparable("21", "M(q) qdd + C + G = tau", "notation for Eq 20"))

    # Eq 22
    dv = defined_values(src)  # the definitions: minors of Eq 20's M(q)
    for name in MINOR_NAMES:
        cmp("22", name, "derived", src.MINORS[name], d.minors[name])
    minors20 = {f"M{i + 1}{j + 1}": src.MASS_MATRIX_EQ20.minor(i, j)
                for i in range(3) for j in range(3)}
    cmp("22", "M_ij (all nine)", "minors of Eq 20 matrix",
        sp.Matrix(3, 3, [src.MINORS[k] for k in MINOR_NAMES]),
        sp.Matrix(3, 3, [minors20[k] for k in MINOR_NAMES]))
    cmp("22", "M12 vs M21", "Eq 22", src.MINORS["M12"], src.MINORS["M21"])
    cmp("22", "M13 vs M31", "Eq 22", src.MINORS["M13"], src.MINORS["M31"])
    cmp("22", "M23 vs M32", "Eq 22", src.MINORS["M23"], src.MINORS["M32"])
    cmp("22", "det M", "derived", pv["detM"], d.det_M)
    cmp("22", "det M", "det of Eq 20 matrix", pv["detM"], src.MASS_MATRIX_EQ20.det())
    cmp("22", "det M (structure, minors of Eq 20's M)", "derived", fill(src.DET_M_EQ22, src, dv),
        d.det_M)
    minv = d.mass_matrix.adjugate() / d.mass_matrix.det()
    cmp("22", "M(q)^-1", "derived", fill(src.ADJUGATE_EQ22, src, pv) / pv["detM"], minv)
    cmp("22", "M(q)^-1 (structure, minors of Eq 20's M)", "derived",
        fill(src.ADJUGATE_EQ22, src, dv) / dv["detM"], minv)


def _eqs_23_to_26(src, d, cmp, rows, pv) -> None:
    """Eqs 23-26: qdd, drift and input matrix, f(x) and g(x), the shape of g."""
    # Eqs 23-25
    # Structural rows: the printed template read with the paper's own definitions
    # (minors of Eq 20's M, C and G of Eq 20 named as in the text after Eq 22).
    dfn = defined_values(src)
    cmp("22 (text)", "G = [0, 0, G3]^T", "derived G", fill(src.G_NAMED, src, dfn), d.gravity)
    cmp("22 (text)", "C = [C1, C2, 0]^T", "derived C", fill(src.C_NAMED, src, dfn), d.coriolis)
    cmp("23", "qdd", "derived", fill(src.QDD_EQ23, src, pv), d.qdd)
    cmp("23", "qdd (structure, definitions of Eqs 20-22)", "derived",
        fill(src.QDD_EQ23, src, dfn), d.qdd)
    qdd0 = d.qdd.subs({u1: 0, u2: 0})
    gq = d.qdd.jacobian(INPUT)
    cmp("24", "drift", "derived", fill(src.DRIFT_EQ24, src, pv), qdd0)
    cmp("24", "drift (structure, definitions of Eqs 20-22)", "derived",
        fill(src.DRIFT_EQ24, src, dfn), qdd0)
    cmp("24", "input matrix", "derived", fill(src.INPUT_EQ24, src, pv), gq)
    cmp("24", "input matrix (structure, definitions of Eqs 20-22)", "derived",
        fill(src.INPUT_EQ24, src, dfn), gq)
    # Printed against printed: templates filled with the printed values.
    q23 = fill(src.QDD_EQ23, src, pv)
    d24, i24 = fill(src.DRIFT_EQ24, src, pv), fill(src.INPUT_EQ24, src, pv)
    f25, g25 = src.F_EQ25, src.G_EQ25
    f25p, g25p = fill(f25, src, pv), fill(g25, src, pv)
    cmp("24", "drift", "Eq 23", d24, q23.subs({u1: 0, u2: 0}))
    cmp("24", "input matrix", "Eq 23", i24, q23.jacobian(INPUT))
    cmp("24", "drift", "Eq 25", d24, sp.Matrix([f25p[1], f25p[3], f25p[5]]))
    cmp("24", "input matrix", "Eq 25", i24, g25p.extract([1, 3, 5], [0, 1]))
    cmp("25", "f(x) + g(x) u", "Eq 23",
        sp.Matrix([(f25p + g25p * INPUT)[k] for k in (1, 3, 5)]), q23)
    cmp("25", "f(x)", "derived", fill(f25, src, pv), d.f)
    cmp("25", "f(x) (structure, definitions of Eqs 20-22)", "derived", fill(f25, src, dfn), d.f)
    cmp("25", "g(x)", "derived", fill(g25, src, pv), d.g)
    cmp("25", "g(x) (structure, definitions of Eqs 20-22)", "derived", fill(g25, src, dfn), d.g)
    shape_g = tuple(src.SHAPES_EQ26["g"])
    rows.append(Row("26", "shape of g(x)", "derived",
                    AGREES if shape_g == d.g.shape else DISAGREES,
                    "" if shape_g == d.g.shape else EXPLAIN[("26", "shape of g(x)", "derived")],
                    f"printed {shape_g}, derived {d.g.shape}"))


def _section_2_2(src, d, cmp, rows, pv) -> None:
    """Section 2.2, Eqs 27-31 and the text (flatness claims, the steady state)."""
    # Section 2.2, Eqs 27-31 (claims; evidence in flatness_claims())
    cmp("27", "x2 = d/dt x1", "derived", x2, d.xdot[0])
    cmp("27", "x4 = d/dt x3", "derived", x4, d.xdot[2])
    rows.extend(flatness_claim_rows(src))
    rows.extend(eq30_rows(src, pv))
    rows.append(not_comparable("29", "qdd = F~(q, qdot) + G~(q) u", "notation for Eq 24"))
    at_rest = {x2: 0, x4: 0, x6: 0, xdd: 0, ydd: 0, thdd: 0}
    cmp("2.2 (text)", "steady state: Eq 14 at rest / (m g L3) = sin(theta)", "derived",
        src.STEADY_STATE_SEC22, (d.euler_lagrange[2] / (m * g * L3)).subs(at_rest))
    # "which also implies theta = 0": the solutions of sin(theta) = 0 in (-pi, pi].
    sols = sorted(sp.solveset(src.STEADY_STATE_SEC22, x5, sp.Interval.Lopen(-sp.pi, sp.pi)),
                  key=float)
    claimed = sorted(src.STEADY_STATE_SOLUTIONS_SEC22, key=float)
    ok = sols == claimed
    key = ("2.2 (text)", "sin(theta) = 0 implies theta = 0", "solutions in (-pi, pi]")
    rows.append(Row(*key, AGREES if ok else DISAGREES, "" if ok else EXPLAIN[key],
                    f"claimed {claimed}, solutions {sols}"))



# ----------------------------------------------------------------------------------
# Section 2.2: flatness claims and Eq 30
# ----------------------------------------------------------------------------------

def _jet_time_derivative(expr, xs, ys):
    out = sp.S.Zero
    for k in range(len(xs) - 1):
        out += sp.diff(expr, xs[k]) * xs[k + 1] + sp.diff(expr, ys[k]) * ys[k + 1]
    return out


def _order(expr, xs, ys):
    return max([k for k in range(len(xs)) if expr.has(xs[k]) or expr.has(ys[k])], default=0)


def flatness_claim_rows(src):
    """Eq 28's theta, Eq 28's h6 and Eq 31's u orders, the Sec 2.2 flat output."""
    rows = []
    # Jet of the claimed flat output Y = (x_R, y_R).
    xs = sp.symbols("xR0:5", real=True)
    ys = sp.symbols("yR0:5", real=True)
    theta = src.THETA_EQ28.subs({x2: xs[1], x4: ys[1]})
    thd = _jet_time_derivative(theta, xs, ys)
    thdd_ = _jet_time_derivative(thd, xs, ys)
    o6, ou = _order(thd, xs, ys), _order(thdd_, xs, ys)
    claimed6, claimedu = src.ORDER_CLAIMED_EQ28["x6"], src.ORDER_CLAIMED_EQ31["u1"]
    rows.append(Row("28", "order of h6 in Y", "Eq 28", AGREES if o6 == claimed6 else DISAGREES,
                    "" if o6 == claimed6 else EXPLAIN[("28", "order of h6 in Y", "Eq 28")],
                    f"claimed order {claimed6}, d/dt atan(ydot/xdot) has order {o6}"))
    rows.append(Row("31", "order of u in Y", "Eqs 28-30",
                    AGREES if ou == claimedu else DISAGREES,
                    "" if ou == claimedu else EXPLAIN[("31", "order of u in Y", "Eqs 28-30")],
                    f"claimed order {claimedu}, thdd needs order {ou}"))
    ev = flatness_evidence()
    ok = ev["rest_with_swing"]["theta_span"] <= 1e-6
    rows.append(Row("28", "theta = atan(ydot_R / xdot_R)", "derived",
                    AGREES if ok else DISAGREES,
                    "" if ok else EXPLAIN[("28", "theta = atan(ydot_R / xdot_R)", "derived")],
                    "along a simulated trajectory max |theta - atan(ydot/xdot)| = "
                    f"{ev['eq16_trajectory']['max_theta_minus_atan']}"))
    rest = ev["rest_with_swing"]
    rows.append(Row("2.2", "flat output Y = (x_R, y_R)", "derived",
                    AGREES if ok else DISAGREES,
                    "" if ok else EXPLAIN[("2.2", "flat output Y = (x_R, y_R)", "derived")],
                    f"cart held still (max |Y - Y(0)| {_relation(rest['max_cart_motion'])})"
                    f", theta spans {rest['theta_span_str']} rad"))
    return rows


def eq30_rows(src, pv):
    """Eq 30 (pseudo-inverse) with derived F~, G~ and with the paper's Eq 24."""
    rows = []
    Gp = src.INPUT_EQ24
    Fp = src.DRIFT_EQ24
    qdd25 = sp.Matrix([(src.F_EQ25 + src.G_EQ25 * INPUT)[k] for k in (1, 3, 5)])
    u_p = ((Gp.T * Gp).inv() * Gp.T * (qdd25 - Fp)).applyfunc(sp.cancel)  # in placeholders
    u_p = fill(u_p, src, pv)
    rows.append(compare("30", "u from pseudo-inverse", "Eq 25", u_p, INPUT,
                        EXPLAIN[("30", "u from pseudo-inverse", "Eq 25")], _points()))
    return rows


# ----------------------------------------------------------------------------------
# Numerical consequences
# ----------------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _numeric_model():
    d = derive()
    args = (STATE, INPUT, sp.Matrix([M, m, L3, g]))
    xdot = sp.lambdify(args, d.xdot, "numpy", cse=True)
    return xdot




def _simulate(rhs, x0, t_end):
    from scipy.integrate import solve_ivp
    ts = np.linspace(0.0, t_end, 401)
    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", t_eval=ts, rtol=1e-11, atol=1e-12)
    if not sol.success:
        raise RuntimeError(f"crosscheck simulation failed: {sol.message}")
    return sol.t, sol.y


def _eq16_input(t_):
    return np.array([0.8 * math.sin(2.0 * t_), 20.0 + 1.5 * math.cos(3.0 * t_)])


@lru_cache(maxsize=1)
def flatness_evidence():
    """Measured evidence against Eq 16 and the Sec 2.2 flat output."""
    xdot = _numeric_model()
    p = P_NOMINAL
    # (a) Eq 16 along a trajectory of the derived model, from rest, theta = 0.
    rhs = lambda t_, x: np.asarray(xdot(x, _eq16_input(t_), p), dtype=float).ravel()  # noqa
    ts, xs = _simulate(rhs, np.zeros(6), 5.0)
    c16 = -xs[1] * np.sin(xs[4]) + xs[3] * np.cos(xs[4])
    k = int(np.argmax(np.abs(c16)))
    speed = np.hypot(xs[1], xs[3])
    moving = speed > 1e-3
    th_atan = np.arctan(xs[3][moving] / xs[1][moving])
    dth = np.abs(np.angle(np.exp(2j * (xs[4][moving] - th_atan)))) / 2  # atan is mod pi
    eq16 = {
        "input": "u(t) = [0.8 sin 2t, 20 + 1.5 cos 3t] N, x(0) = 0, t in [0, 5] s, "
                 "DOP853 rtol 1e-11 atol 1e-12",
        "max_abs_constraint": fmt(float(np.max(np.abs(c16)))),
        "at_time": f"{ts[k]:.4f}",
        "max_theta_minus_atan": fmt(float(np.max(dth))),
        "max_abs_theta": fmt(float(np.max(np.abs(xs[4])))),
    }

    # (b) rest-with-swing: cart held still by u = rows 1-2 of M qdd + C + G with
    # xdd = ydd = 0 and thdd = -(g / L3) sin(theta) (Eq 19).
    Mc, mc, Lc, gc = p

    def hold(x):
        th, w = x[4], x[5]
        a = -(gc / Lc) * math.sin(th)
        return np.array([mc * Lc * math.cos(th) * a - mc * Lc * math.sin(th) * w**2,
                         mc * Lc * math.sin(th) * a + mc * Lc * math.cos(th) * w**2
                         + (Mc + mc) * gc])

    rhs2 = lambda t_, x: np.asarray(xdot(x, hold(x), p), dtype=float).ravel()  # noqa
    _, ys = _simulate(rhs2, np.array([0.0, 0.0, 0.0, 0.0, 0.3, 0.0]), 4.0)
    cart = float(np.max(np.abs(ys[[0, 1, 2, 3]])))
    span = float(np.max(ys[4]) - np.min(ys[4]))
    rest = {
        "setup": "x(0) = [0, 0, 0, 0, 0.3, 0], u = holding feedback (xdd = ydd = 0), "
                 "t in [0, 4] s; the trajectory x(0) = 0 has the same Y(t) = 0",
        "max_cart_motion": fmt(cart),
        "theta_span": span,
        "theta_span_str": f"{span:.4f}",
        "theta_min": f"{float(np.min(ys[4])):.4f}",
        "theta_max": f"{float(np.max(ys[4])):.4f}",
    }
    return {"eq16_trajectory": eq16, "rest_with_swing": rest}


def payload_flat_output_checks():
    """Symbolic checks of the payload-position flat output (derive/flatness.py)."""
    fm = flat_maps()
    d = derive()
    jet_syms = lambda k: set(XP[: k + 1]) | set(YP[: k + 1])  # noqa: E731
    params = {M, m, L3, g}
    res = {}
    res["state_uses_orders_up_to_3"] = fm.state.free_symbols <= jet_syms(3) | params
    res["input_uses_orders_up_to_4"] = fm.input.free_symbols <= jet_syms(4) | params
    res["state_order"] = _order(fm.state, XP, YP)
    res["input_order"] = _order(fm.input, XP, YP)
    res["theta_residual_is_zero"] = bool(sp.simplify(fm.theta_residual) == 0)
    # Rows 1-2 of the Euler-Lagrange equations with tau = u along the maps.
    subs = dict(zip(STATE, fm.state))
    subs.update(dict(zip(QDD, [total_derivative(fm.state[k]) for k in (1, 3, 5)])))
    el = [e.subs(subs) for e in d.euler_lagrange]
    res["el_rows_1_2_minus_input_zero"] = all(
        sp.expand(el[k] - fm.input[k]) == 0 for k in (0, 1))
    res["el_row_3_zero"] = bool(sp.simplify(el[2]) == 0)
    res["det_M_positive"] = bool(d.det_M.is_positive)
    # The flat output is a function of the state: the payload position.
    xp = fm.state[0] + L3 * sp.sin(fm.state[4])
    yp = fm.state[2] - L3 * sp.cos(fm.state[4])
    res["payload_of_state_is_Y"] = bool(sp.simplify(xp - XP[0]) == 0
                                        and sp.simplify(yp - YP[0]) == 0)
    # Numerical confirmation: xdot(state(Y), input(Y)) = d/dt state(Y) at random jets.
    rng = np.random.default_rng(SEED)
    jet = list(XP) + list(YP)
    lhs = d.xdot.subs(dict(zip(INPUT, fm.input))).subs(dict(zip(STATE, fm.state)))
    rhs = fm.state.applyfunc(total_derivative)
    fn = sp.lambdify([jet, [M, m, L3, g]], lhs - rhs, "numpy", cse=True)
    worst = 0.0
    for _ in range(N_POINTS):
        xv = rng.uniform(-1.0, 1.0, ORDER + 1)
        yv = rng.uniform(-1.0, 1.0, ORDER + 1)
        pv = rng.uniform(0.5, 2.0, 4)
        pv[3] = rng.uniform(5.0, 12.0)  # keep the link in tension: ypdd + g > 0
        worst = max(worst, float(np.max(np.abs(np.asarray(fn(list(xv) + list(yv), pv),
                                                          dtype=float)))))
    res["max_abs_xdot_residual_random_jets"] = fmt(worst)
    res["ok"] = all(res[k] for k in ("state_uses_orders_up_to_3", "input_uses_orders_up_to_4",
                                     "theta_residual_is_zero", "el_rows_1_2_minus_input_zero",
                                     "el_row_3_zero", "det_M_positive",
                                     "payload_of_state_is_Y")) and worst < 1e-8
    return res


def minor_conventions(src=None):
    """Which convention for M_ij makes the printed entries of Eq 22 right.

    Candidates: the minor (delete row i, column j), the cofactor (-1)^(i+j)
    minor, and the minor of the transpose (row j, column i).
    """
    src = _src(src)
    d = derive()
    Mq = d.mass_matrix
    conv = {
        "minor (delete row i, col j)": lambda i, j: Mq.minor(i, j),
        "cofactor (-1)^(i+j) minor": lambda i, j: (-1) ** (i + j) * Mq.minor(i, j),
        "minor of the transpose (row j, col i)": lambda i, j: Mq.minor(j, i),
    }
    out = {}
    for name, fn in conv.items():
        match = [f"M{i + 1}{j + 1}" for i in range(3) for j in range(3)
                 if symbolic_zero(src.MINORS[f"M{i + 1}{j + 1}"] - fn(i, j)) is True]
        out[name] = sorted(match)
    # Is Eq 22 (M_ij at position (i, j), signs in the matrix) the inverse with true minors?
    dv = derived_values()
    inv22 = fill(src.ADJUGATE_EQ22, src, dv) / d.det_M
    out["eq22_inverse_with_true_minors"] = all(
        symbolic_zero(e) is True for e in (inv22 * Mq - sp.eye(3)))
    out["mass_matrix_symmetric"] = all(symbolic_zero(e) is True for e in (Mq - Mq.T))
    return out


