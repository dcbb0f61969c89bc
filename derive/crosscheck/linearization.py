"""Section 3 (Eqs 32-37, Remark 1): the linearisation and its remainder.

Remark 1 is checked on a generic model with one input, f(x) and g(x) of two
states with symbolic coefficients (all monomials up to degree 2, so the
first-order Taylor polynomial and its remainder are exact polynomials):
the printed expansion is compared with the Taylor polynomial computed
independently as the eps^0 + eps^1 part of F(x* + eps dx, u* + eps du).
Eqs 33-34 are checked on the crane's derived f, g.
"""

import itertools

import sympy as sp

from ..lagrange import derive
from ..symbols import INPUT, STATE
from .engine import _src, claim, compare, compare_free, measured_row, not_comparable
from .explanations import EXPLAIN
from .measured import remark1_terms

_EPS = sp.Symbol("eps")


def _generic_model():
    """f (2 x 1), g (2 x 1) polynomial of degree 2 in X = (X_0, X_1), symbolic coefficients."""
    X = sp.symbols("X_0 X_1", real=True)
    monos = [X[0] ** a * X[1] ** b for a, b in itertools.product(range(3), repeat=2) if a + b <= 2]
    def poly(c):
        return sp.Matrix([sum(sp.Symbol(f"{c}{i}_{k}") * mo for k, mo in enumerate(monos))
                          for i in range(2)])

    f, g = poly("cf"), poly("cg")
    return X, f, g


def remark1_ingredients(src):
    """Explicit values for the named Taylor ingredients of Remark 1, and the truths."""
    X, f, g = _generic_model()
    Xs = sp.symbols("Xs_0 Xs_1", real=True)
    U, Us = src.R1["U"], src.R1["Us"]
    at = dict(zip(X, Xs))
    Xv, Xsv = sp.Matrix(X), sp.Matrix(Xs)
    vals = {src.R1["fs"]: f.subs(at), src.R1["Jf"]: f.jacobian(X).subs(at),
            src.R1["gs"]: g.subs(at), src.R1["Jg"]: g.jacobian(X).subs(at),
            src.R1["X"]: Xv, src.R1["Xs"]: Xsv, src.R1["d1t"]: sp.zeros(2, 1)}
    F = f + g * U
    # Independent Taylor polynomial: F(x* + eps dx, u* + eps du), orders eps^0 and eps^1.
    along = {**{X[i]: Xs[i] + _EPS * (X[i] - Xs[i]) for i in range(2)}}
    Fe = (f.subs(along, simultaneous=True) + g.subs(along, simultaneous=True)
          * (Us + _EPS * (U - Us))).applyfunc(sp.expand)
    T1 = Fe.applyfunc(lambda z: z.coeff(_EPS, 0) + z.coeff(_EPS, 1))
    return vals, F, T1, Fe


def _value(expr, vals):
    e = sp.sympify(expr).xreplace(vals)
    return sp.Matrix(e.as_explicit()) if hasattr(e, "as_explicit") else sp.Matrix(e)


def section3_rows(src=None):
    src = _src(src)
    rows = []
    d = derive()
    # Eq 33: A = grad(f + g u) = grad f + grad g1 u1 + grad g2 u2; Eq 34: B = g.
    A33 = d.f.jacobian(STATE) + d.g[:, 0].jacobian(STATE) * INPUT[0] \
        + d.g[:, 1].jacobian(STATE) * INPUT[1]
    rows.append(compare("33", "A = grad f + grad g1 u1 + grad g2 u2", "grad (f + g u)",
                             A33, d.xdot.jacobian(STATE)))
    rows.append(compare("34", "B = grad_u (f + g u) = g(x)", "derived", d.g,
                             d.xdot.jacobian(INPUT)))
    rows.append(not_comparable("32", "xdot = A x + B u + d~", "form of the model; its d~ is "
                               "checked with Remark 1 (Eqs 35-37)"))

    vals, F, T1, Fe = remark1_ingredients(src)
    R = src.REMARK1
    line2, line3 = _value(R["35 line 2"], vals), _value(R["35 line 3"], vals)
    rows.append(compare_free("35", "second line (with d~1 = 0)", "first-order Taylor polynomial",
                             line2, T1, EXPLAIN[("35", "second line (with d~1 = 0)",
                                                 "first-order Taylor polynomial")]))
    rows.append(compare_free("35", "third line", "Eq 35 second line", line3, line2))
    # The remainder that the printed expansion implies: F - line 2 along x* + eps dx.
    Xs = vals[src.R1["Xs"]]
    X = sp.symbols("X_0 X_1", real=True)
    along = {X[i]: Xs[i] + _EPS * (X[i] - Xs[i]) for i in range(2)}
    U, Us = src.R1["U"], src.R1["Us"]
    rem_printed = (F - line2).subs(along, simultaneous=True).subs(U, Us + _EPS * (U - Us))
    rem_printed0 = rem_printed.applyfunc(lambda z: sp.expand(z).coeff(_EPS, 0))
    rows.append(compare_free("35", "d~1 implied by the second line, at (x*, u*)",
                             "0 (higher order)",
                             rem_printed0, sp.zeros(2, 1),
                             EXPLAIN[("35", "d~1 implied by the second line, at (x*, u*)",
                                      "0 (higher order)")]))
    true_rem = (Fe - T1).applyfunc(sp.expand)
    low = true_rem.applyfunc(lambda z: z.coeff(_EPS, 0) + z.coeff(_EPS, 1))
    rows.append(compare_free("35", "remainder F - T1 of the true expansion (orders 0 and 1)",
                             "0 (higher order)", low, sp.zeros(2, 1)))
    Adef, Bdef = _value(src.REMARK1_A, vals), _value(src.REMARK1_B, vals)
    rows.append(compare_free("36", "A x + B u - A x* + f(x*) + g(x*) u* (d~1 = 0)",
                             "Eq 35 third line", _value(R["36"], vals), line3))
    rows.append(compare_free("37", "d~ = -A x* + f(x*) + g(x*) u* + d~1 (d~1 = 0)",
                             "Taylor: T1 - A x - B u", _value(R["37 d~"], vals),
                             (T1 - Adef * vals[src.R1["X"]] - Bdef * U).applyfunc(sp.expand),
                             EXPLAIN[("37", "d~ = -A x* + f(x*) + g(x*) u* + d~1 (d~1 = 0)",
                                      "Taylor: T1 - A x - B u")]))
    # Text after Eq 37: f(x*) + g(x*) u* "almost annihilated" by -A x* (measured).
    m = remark1_terms()
    sw = [v for k, v in m.items() if k.startswith("swinging")][0]
    hv = [v for k, v in m.items() if k.startswith("hover")][0]
    num = float(sw["|f + g u* - A x*| (printed d~ - d~1)"])
    den = float(sw["|f + g u*|"])
    rows.append(measured_row(
        "37 (text)", "f(x*) + g(x*) u* almost annihilated by -A x*", "derived (measured)",
        num <= 0.1 * den, EXPLAIN[("37 (text)", "f(x*) + g(x*) u* almost annihilated by -A x*",
                                   "derived (measured)")],
        f"swinging state: |f + g u*| = {sw['|f + g u*|']}, |f + g u* - A x*| = "
        f"{sw['|f + g u* - A x*| (printed d~ - d~1)']}; hover: the true affine term "
        f"|f + g u* - A x* - B u*| = {hv['|f + g u* - A x* - B u*| (true affine term)']}"))
    rows.append(claim("3 (text)", "span of the Taylor expansion small, modelling error negligible",
                      "true of the second-order remainder d~1 over one sample (the state moves "
                      "by about xdot Ts), but the d~ of Eq 37 is order 1 (rows 35-37), and no "
                      "bound is given"))
    return rows
