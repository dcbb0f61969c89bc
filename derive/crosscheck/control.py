"""Sections 4 and 5.1 (Eqs 38-69): the error model, the game, the gain, the Lyapunov proof.

The matrix identities are checked with explicit matrices of symbols (sizes
``paper.DIMS``; P and Q symmetric). The min-max solution of the game cost
(Eq 47) is derived here independently: with the value V = 1/2 e'Pe the
Hamiltonian H = 1/2 (e'Qe + r u'u - rho^2 d'd) + e'P (A e + B u + L d) is
stationary at u = -(1/r) B'P e, d = (1/rho^2) L'P e, and H = 0 there for all e
gives the Riccati equation A'P + PA + Q - P ((1/r) BB' - (1/rho^2) LL') P = 0.
"""

import sympy as sp

from .engine import (
    AGREES,
    DISAGREES,
    Row,
    _src,
    claim,
    compare_free,
    explicit,
    fmt,
    measured_row,
    not_comparable,
)
from .explanations import EXPLAIN
from .measured import gain_readings, omega_e, q_scaling, ranks_at_hover, sag


def _sym_quadratic_matrix(expr, e):
    """The symmetric matrix S with expr = e'Se (expr a quadratic form in the symbols e)."""
    n = len(e)
    return sp.Matrix(n, n, lambda i, j: sp.diff(expr, e[i], e[j]) / 2)


def game_solution(src):
    """(u*, d*, Riccati matrix) of min_u max_d of Eq 47 with V = 1/2 e'Pe, derived."""
    A, B, L, P, Q = (explicit(src.MS[k]) for k in "ABLPQ")
    e, u, d = (explicit(src.MS[k]) for k in ("e", "u", "d"))
    r, rho = src.r, src.rho
    H = (sp.Rational(1, 2) * ((e.T * Q * e)[0] + r * (u.T * u)[0] - rho**2 * (d.T * d)[0])
         + (e.T * P * (A * e + B * u + L * d))[0])
    us = sp.solve([sp.diff(H, s) for s in u], list(u), dict=True)[0]
    ds = sp.solve([sp.diff(H, s) for s in d], list(d), dict=True)[0]
    u_star = u.subs(us)
    d_star = d.subs(ds)
    H0 = sp.expand(H.subs({**us, **ds}))
    ric = _sym_quadratic_matrix(H0, list(e))  # = 1/2 (A'P + PA + Q - P(..)P) symmetrised
    return u_star, d_star, (2 * ric).applyfunc(sp.expand), (A, B, L, P, Q, e)


def section4_rows(src=None):
    src = _src(src)
    rows = []
    E = explicit
    S = src.SEC41
    # Eqs 38-42: each step from the one before (lhs - rhs forms, d3 and L d~ substituted).
    d3 = E(src.D3_DEFINITION)
    sub_d3 = lambda z: E(z).subs(dict(zip(E(src.MS["d3"]), d3)))  # noqa: E731
    rows.append(compare_free("40", "xdot = A x + B u + B u* - B u* + d1", "Eq 38", E(S["40"]),
                             E(S["38"])))
    rows.append(compare_free("41", "xdot = A x + B u + B u* + d3 (d3 = -B u* + d1)", "Eq 40",
                             sub_d3(S["41"]), E(S["40"])))
    rows.append(compare_free("42", "xdot - xd_dot = A (x - xd) + B u + d3 - d2", "Eq 41 - Eq 39",
                             E(S["42"]), E(S["41"]) - E(S["39"])))
    Ld = sub_d3(src.LD_DEFINITION)
    rows.append(compare_free("43", "L d~ = d3 - d2", "d1 - d2 - B u*", Ld,
                             E(src.MS["d1"]) - E(src.MS["d2"]) - E(src.MS["B"]) * E(src.MS["us"]),
                             EXPLAIN[("43", "L d~ = d3 - d2", "d1 - d2 - B u*")]))
    rows.append(cites_row(src))
    rows.append(measured_row(
        "4.1", "u* of Sec 4.1 (u* = u + du) vs u* of Eq 45 (u(t - Ts))", "Eq 45",
        src.U_STAR_SEC41 == src.U_STAR_EQ45,
        EXPLAIN[("4.1", "u* of Sec 4.1 (u* = u + du) vs u* of Eq 45 (u(t - Ts))", "Eq 45")],
        f"Sec 4.1: {src.U_STAR_SEC41}; Eq 45: {src.U_STAR_EQ45}"))
    sg = sag()
    rows.append(measured_row(
        "4.3 (i)", "int d~'d~ dt < inf for the d~ of Eq 43", "derived (measured)", False,
        EXPLAIN[("4.3 (i)", "int d~'d~ dt < inf for the d~ of Eq 43", "derived (measured)")],
        f"at hover L d~ contains -B u* with |B u*| = {sg['|B u*| at hover (m/s^2)']} m/s^2 "
        f"for all t; u = -K e then sags y_R by {sg['r = 0.05']['y_R error (m)']} m (r = 0.05)"))
    rk = ranks_at_hover()
    rows.append(measured_row(
        "4.3 (ii)", "[A, B] stabilizable", "derived at hover (measured)",
        rk["rank ctrb(A, B) at hover"] == 6, EXPLAIN[("4.3 (ii)", "[A, B] stabilizable",
                                                      "derived at hover (measured)")],
        f"rank ctrb = {rk['rank ctrb(A, B) at hover']} at hover, "
        f"{rk['rank ctrb(A, B) at u = 0']} at u = 0 (what u = -K e commands at e = 0)"))
    for eq, what in (("44", "xdot = f(x, u)"), ("45", "(x*, u*) = (x(t), u(t - Ts)), Eq 45 form"),
                     ("46", "y = C x"), ("47", "game cost J")):
        rows.append(not_comparable(eq, what, "definition; used by the rows that follow"))

    # The game (Eq 47) solved here; gain and Riccati compared with Eqs 48-50.
    u_star, d_star, ric, (A, B, L, P, Q, e) = game_solution(src)
    rows.append(compare_free("48", "u = -K e, K = (1/r) B'P", "min-max of Eq 47",
                             -E(src.GAIN_EQ48) * e, u_star))
    rows.append(compare_free("4.3 (text)", "u = -(1/r) B'P e", "min-max of Eq 47",
                             E(src.U_TEXT_SEC43), u_star))
    rows.append(compare_free("50", "worst-case d~ = (1/rho^2) L'P e", "min-max of Eq 47",
                             E(src.WORST_DIST_EQ50), d_star))
    rows.append(compare_free("49", "Riccati equation", "min-max of Eq 47", E(src.RICCATI_EQ49), ric,
                             EXPLAIN[("49", "Riccati equation", "min-max of Eq 47")]))
    gr = gain_readings()
    paper, game = gr["paper: Eq 49 (2/r) with K = (1/r) B'P"], gr[
        "min-max of Eq 47: 1/r Riccati, K = (1/r) B'P"]
    sad = gr["Eq 49 (2/r) with its saddle gain (2/r) B'P"]
    rows.append(measured_row(
        "48-49", "K = (1/r) B'P with P of Eq 49", "saddle gain of Eq 49's game (measured)",
        gr["ratio K_paper / K_saddle49"] == fmt(1.0),
        EXPLAIN[("48-49", "K = (1/r) B'P with P of Eq 49",
                 "saddle gain of Eq 49's game (measured)")],
        f"K / K_saddle = {gr['ratio K_paper / K_saddle49']}; slowest closed-loop eigenvalue at "
        f"hover: paper {paper['slowest_real']}, saddle {sad['slowest_real']}, min-max of Eq 47 "
        f"{game['slowest_real']}"))
    rows.append(measured_row(
        "49 vs Assumption 1", "Q positive semi-definite (text after Eq 49)", "Q positive definite "
        "(Assumption 1)", src.Q_TEXT_EQ49 == src.Q_ASSUMPTION1,
        EXPLAIN[("49 vs Assumption 1", "Q positive semi-definite (text after Eq 49)",
                 "Q positive definite (Assumption 1)")],
        f"text after Eq 49: {src.Q_TEXT_EQ49}; Assumption 1: {src.Q_ASSUMPTION1}"))
    rows.append(claim("4.3 (text)", "\"as it will be proven in Section 5\", P solves Eq 49",
                      "Section 5 assumes P (Assumption 1) and proves the H-infinity inequality "
                      "for it; it never derives Eq 49 from Eq 47 (whose min-max gives 1/r, "
                      "row 49)"))
    return rows


def cites_row(src):
    """Text after Eq 38: which equation it cites for the linearisation error."""
    ok = src.EQ38_CITES != "38"
    return Row("38 (text)", "\"the linearization error ... given previously in Eq. (38)\"", "-",
               AGREES if ok else DISAGREES,
               "" if ok else EXPLAIN[("38 (text)", "cites Eq 38", "-")],
               f"cites Eq {src.EQ38_CITES}")


def section5_rows(src=None):
    src = _src(src)
    rows = []
    E = explicit
    Ly = src.LYAPUNOV
    e = E(src.MS["e"])
    P = E(src.MS["P"])
    edot = E(sp.MatrixSymbol("edot", *src.MS["e"].shape))
    ed51 = E(src.EDOT_EQ51)
    V = E(src.V_EQ52)[0]
    # Eq 53, first line: d/dt of 1/2 e'Pe with P constant (e(t) along a symbol direction).
    tt = sp.Symbol("t")
    et = sp.Matrix([sp.Function(f"e{i}")(tt) for i in range(len(e))])
    Vt = V.subs(dict(zip(e, et)))
    dV = sp.diff(Vt, tt).subs({sp.Derivative(et[i], tt): edot[i] for i in range(len(e))}) \
        .subs(dict(zip(et, e)))
    rows.append(compare_free("53", "Vdot = 1/2 edot'Pe + 1/2 e'P edot",
                             "d/dt of Eq 52 (P constant)",
                             E(Ly["53 line 1"]), sp.Matrix([dV])))
    sub51 = dict(zip(edot, ed51))
    rows.append(compare_free("53", "second line", "first line with Eq 51", E(Ly["53 line 2"]),
                             E(Ly["53 line 1"]).subs(sub51)))
    for eq, prev in (("54", "53 line 2"), ("55", "54"), ("56", "55")):
        rows.append(compare_free(eq, "Vdot", f"Eq {prev.split()[0]}", E(Ly[eq]), E(Ly[prev])))
    rows.append(compare_free("57", "Riccati equation", "Eq 49", E(src.RICCATI_EQ57),
                             E(src.RICCATI_EQ49)))
    rows.append(compare_free("58", "u = -(1/r) B'P e", "Eq 48", E(src.LAW_EQ58),
                             -E(src.GAIN_EQ48) * e))
    # Eq 59: Eq 56 with A'P + PA from Eq 57 and u from Eq 58.
    ric = E(src.RICCATI_EQ57)  # = (A'P + PA) - rhs
    u58 = E(src.LAW_EQ58)
    s56 = E(Ly["56"]).subs(dict(zip(E(src.MS["u"]), u58)))
    s56 = s56 - (sp.Rational(1, 2) * e.T * ric * e)  # replace A'P + PA by the rhs of Eq 57
    rows.append(compare_free("59", "Vdot", "Eq 56 with Eqs 57, 58", E(Ly["59"]), s56))
    for eq, prev in (("60", "59"), ("61", "60"), ("62", "61")):
        rows.append(compare_free(eq, "Vdot", f"Eq {prev}", E(Ly[eq]), E(Ly[prev])))
    # Lemma 1: lhs - rhs = -1/2 |rho d - L'Pe / rho|^2 <= 0.
    d = E(src.MS["d"])
    L = E(src.MS["L"])
    w = src.rho * d - (L.T * P * e) / src.rho
    lhs, rhs = src.LEMMA1_EQ63
    rows.append(compare_free("63", "lhs - rhs of Lemma 1", "-1/2 |rho d - L'Pe/rho|^2",
                             E(lhs) - E(rhs), -sp.Rational(1, 2) * (w.T * w)))
    sq = sp.expand(src.BINOMIAL_EQ64)
    for k, step in src.EQ64_STEPS.items():
        factor = 1 if k.endswith("1") else sp.Rational(1, 2)
        rows.append(compare_free("64", f"{k.split(' ', 1)[1]} (>= 0)", "(rho a - b/rho)^2 times "
                                 f"{factor}", step, factor * sq))
    lhs65, rhs65 = src.LEMMA1_EQ65
    rows.append(compare_free("65", "Eq 64 with a = d~, b = e'PL", "-1/2 |rho d - L'Pe/rho|^2",
                             E(lhs65) - E(rhs65), -sp.Rational(1, 2) * (w.T * w),
                             "holds as the vector identity; the scalar proof of Eq 64 is applied "
                             "to a column a and a row b"))
    rows.append(compare_free("66", "Vdot (Eq 62) - bound", "-1/2 |rho d - L'Pe/rho|^2",
                             E(Ly["62"]) - E(src.BOUND_EQ66), -sp.Rational(1, 2) * (w.T * w)))
    VT, Ie, Id, Md, rho = src.VT, src.Ie, src.Id, src.Md, src.rho
    (l1, r1), (l2, r2) = src.EQ67["line 1"], src.EQ67["line 2"]
    rows.append(compare_free("67", "line 2 (rhs - lhs)", "2 x line 1 (rhs - lhs)", r2 - l2,
                             2 * (r1 - l1)))
    # Eq 69 from line 2 with V(T) >= 0 and I_d <= M_d.
    l69, r69 = src.EQ69
    rows.append(compare_free("69", "rhs - lhs", "(Eq 67 slack) + 2 V(T) + rho^2 (M_d - I_d)",
                             r69 - l69, (r2 - l2) + 2 * VT + rho**2 * (Md - Id)))
    om = omega_e()
    ok = src.OMEGA_E_WEIGHT == "P" or om["_lam"] <= 1
    rows.append(measured_row(
        "69 (text)", f"Omega_e = {{e | {src.OMEGA_E}}}", "Eq 67 (bounds e'Pe, measured)", ok,
        EXPLAIN[("69 (text)", "Omega_e", "Eq 67")],
        f"Eq 67 gives e(T)'P e(T) <= 2 V(0) + rho^2 M_d; at hover lambda_max(P^-1 Q) = "
        f"{om['lambda_max(P^-1 Q)']}, so e'Qe reaches {om['lambda_max(P^-1 Q)']} times the bound"))
    rows.append(compare_free("5.1 (text)", f"{src.RHO_CONDITION} => Vdot < 0",
                             "Eq 66: bound = 1/2 |d|^2 (rho^2 - |e|_Q^2/|d|^2)",
                             -Ie / 2 + rho**2 * Id / 2, Id / 2 * (rho**2 - Ie / Id)))
    rows.append(claim("5.1 (text)", "Barbalat's Lemma gives lim e(t) = 0",
                      "needs e'Qe uniformly continuous (edot bounded, i.e. d~ bounded), which "
                      "the proof does not show; d~ of Eq 43 contains -B u* (row 4.3 (i))"))
    rows.append(claim("5.1 (text)", "rho small enough, rho^2 < |e|_Q^2/|d|^2, at each sample => "
                      "global stability",
                      "rho is bounded below by the Riccati's solvability, and the condition "
                      "fails as e -> 0 with d~ != 0; no argument covers the recomputed "
                      "linearisation globally"))
    rows.append(claim("52-66", "A, B, P constant in Vdot",
                      "the method recomputes A, B and P at every sample, so Vdot lacks "
                      "1/2 e'Pdot e; the argument covers one frozen linearisation"))
    rows.append(not_comparable("51", "L in R^{6 x 6}", "dimension of the disturbance gain; the "
                               "identities above hold for any size"))
    qs = q_scaling()
    return rows, qs


def section45_rows(src=None):
    rows = section4_rows(src)
    r5, _ = section5_rows(src)
    return rows + r5
