"""Cross-check the paper's printed formulas (derive/paper.py) against the derivation.

Each check compares a printed formula with its derived counterpart
(``derive.lagrange.derive()``, ``derive.flatness.flat_maps()``) or with another
printed formula that states the same quantity. A check *agrees* only when

1. the difference reduces to zero symbolically (a decision procedure for
   rational functions of sin(x5), cos(x5): the numerator is reduced modulo
   sin^2 + cos^2 - 1; otherwise ``sympy.simplify``), and
2. it vanishes numerically at seeded random points of state, input,
   accelerations and parameters.

A nonzero numerical difference is a disagreement; a symbolic "cannot decide"
with a numerical zero is reported as *undecided*, never as agreement.

``write_report(out_dir)`` (called by ``python -m derive``) writes
``crosscheck.md`` and ``crosscheck.json``; ``run_checks()`` returns the rows
for tests; ``paper_copy()`` gives a mutable copy of the printed data so a test
can plant an error.
"""

import copy
import json
import math
import types
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import sympy as sp

from . import paper
from .flatness import ORDER, XP, YP, flat_maps, total_derivative
from .lagrange import derive, payload_position
from .symbols import (
    INPUT,
    L3,
    QDD,
    STATE,
    M,
    g,
    m,
    t,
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
    ydd,
)

SEED = 20240531
N_POINTS = 4
RTOL = 1e-9
NOMINAL = {M: 1.0, m: 1.0, L3: 0.5, g: 10.0}
VARIABLES = (x1, x2, x3, x4, x5, x6, u1, u2, xdd, ydd, thdd, M, m, L3, g)
MINOR_NAMES = tuple(f"M{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
PARTIAL_NAMES = MINOR_NAMES + ("C1", "C2", "G3")

AGREES, DISAGREES, NOT_COMPARABLE, UNDECIDED = "agrees", "disagrees", "not comparable", "undecided"


# ----------------------------------------------------------------------------------
# Comparison machinery
# ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Row:
    """One cross-check result (one printed formula against one reference)."""

    eq: str
    quantity: str
    against: str
    verdict: str
    explanation: str = ""
    diagnosis: str = ""
    printed: str = ""
    reference: str = ""
    entries: tuple = field(default_factory=tuple)  # differing entries: (index, p, r, diag)
    max_abs_diff: float = 0.0

    def as_dict(self):
        return {
            "eq": self.eq, "quantity": self.quantity, "against": self.against,
            "verdict": self.verdict, "explanation": self.explanation,
            "diagnosis": self.diagnosis, "printed": self.printed,
            "reference": self.reference, "max_abs_diff": fmt(self.max_abs_diff),
            "entries": [list(e) for e in self.entries],
        }


# Measured numbers are written into generated/, which must be byte-identical on any
# machine. Digits below this floor are round-off whose value follows the CPU, BLAS
# and numpy's SIMD dispatch, so such a value is written as a bound, never as digits.
# Every quantity reported here is O(1e-2) .. O(1e2) or a residual that should be 0.
ROUNDOFF_FLOOR = 1e-12


def fmt(v: float) -> str:
    """A measured magnitude for the report: 3 significant digits, or ``< 1e-12``.

    Three digits are far above round-off (about 1e-16 relative here), so the
    text does not depend on the machine; a value below ``ROUNDOFF_FLOOR`` is
    round-off itself and is written as the bound.
    """
    if v == 0:
        return "0"
    if abs(v) < ROUNDOFF_FLOOR:
        return f"< {ROUNDOFF_FLOOR:.0e}"
    return f"{v:.2e}"


_S, _C = sp.symbols("S_x5 C_x5", real=True)


def _canon(expr):
    """(numerator reduced mod S^2 + C^2 - 1, denominator) with S, C = sin x5, cos x5,
    or None when ``expr`` is not a rational function of sin x5, cos x5 and symbols."""
    e = sp.expand_trig(sp.sympify(expr)).subs({sp.sin(x5): _S, sp.cos(x5): _C})
    if e.has(x5) or e.atoms(sp.Function):
        return None
    num, den = sp.fraction(sp.together(e))
    num = sp.expand(num)
    if num == 0:
        return sp.S.Zero, den
    gens = [_S, _C] + sorted(num.free_symbols - {_S, _C}, key=str)
    _, rem = sp.reduced(num, [_S**2 + _C**2 - 1], *gens, order="lex")
    return sp.expand(rem), den


def symbolic_zero(expr):
    """True if ``expr`` is identically 0, False if provably not, None if undecided.

    For rational functions of sin(x5), cos(x5) and polynomial symbols the test
    is complete: the numerator is reduced modulo sin^2 + cos^2 - 1 (a Groebner
    basis of one element, so the remainder is canonical).
    """
    if sp.sympify(expr) == 0:
        return True
    c = _canon(expr)
    if c is not None:
        return c[0] == 0
    if sp.simplify(expr) == 0:
        return True
    return None


def _points(n=N_POINTS, seed=SEED):
    rng = np.random.default_rng(seed)
    pts = []
    for _ in range(n):
        vals = list(rng.uniform(-1.5, 1.5, 11))
        vals[4] = rng.uniform(-math.pi, math.pi)  # theta anywhere
        vals += list(rng.uniform(0.5, 2.0, 4))  # M, m, L3, g > 0
        pts.append(dict(zip(VARIABLES, vals)))
    return pts


def numeric_diff(p, r, points):
    """Largest |p - r| / (1 + |r|) and |p - r| over the points (entrywise)."""
    diff = sp.Matrix([p - r]) if not isinstance(p, sp.MatrixBase) else p - r
    ref = sp.Matrix([r]) if not isinstance(r, sp.MatrixBase) else r
    free = diff.free_symbols | ref.free_symbols
    bad = sorted(str(s) for s in free - set(VARIABLES))
    if bad:
        raise ValueError(f"cross-check expression has unsubstituted symbols {bad}")
    fd = sp.lambdify(VARIABLES, diff, "numpy")
    fr = sp.lambdify(VARIABLES, ref, "numpy")
    worst_rel, worst_abs = 0.0, 0.0
    for pt in points:
        args = [pt[v] for v in VARIABLES]
        d = np.abs(np.asarray(fd(*args), dtype=float))
        rr = np.abs(np.asarray(fr(*args), dtype=float))
        worst_abs = max(worst_abs, float(np.max(d)))
        worst_rel = max(worst_rel, float(np.max(d / (1.0 + rr))))
    return worst_rel, worst_abs


def _short(expr, limit=160):
    s = sp.sstr(expr)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _nice(expr):
    """A compact form of a scalar expression for display (canonical, factored)."""
    c = _canon(expr)
    if c is None:
        return sp.sympify(expr)
    back = {_S: sp.sin(x5), _C: sp.cos(x5)}
    return (sp.factor(c[0]) / sp.factor(c[1])).subs(back)


# A rational point on the unit circle and rational state values, to evaluate a
# state-independent ratio exactly.
_RATIONAL_POINT = {_S: sp.Rational(3, 5), _C: sp.Rational(4, 5),
                   **{s: sp.Rational(k + 2, 7) for k, s in enumerate(
                       (x1, x2, x3, x4, x6, u1, u2, xdd, ydd, thdd))}}


def diagnose(p, r, points=None):
    """One-line automatic description of how scalar p differs from r."""
    points = _points(3) if points is None else points
    if symbolic_zero(r) is True:
        return f"printed has terms where the reference is 0: {_short(_nice(p))}"
    if symbolic_zero(p) is True:
        return f"printed is 0, the reference is {_short(_nice(r))}"
    if symbolic_zero(p + r) is True:
        return "opposite sign"
    # Ratio independent of state, input and accelerations? Test numerically at
    # points sharing the parameters, then confirm symbolically.
    fr = sp.lambdify(VARIABLES, p / r, "numpy")
    base = points[0]
    vals = [complex(fr(*[(pt if v not in (M, m, L3, g) else base)[v] for v in VARIABLES]))
            for pt in points]
    if all(abs(v - vals[0]) <= 1e-9 * (1 + abs(vals[0])) for v in vals):
        cp, cr = _canon(p), _canon(r)
        if cp is not None and cr is not None:
            k = sp.factor(sp.cancel((cp[0] / cp[1]).subs(_RATIONAL_POINT)
                                    / (cr[0] / cr[1]).subs(_RATIONAL_POINT)))
            if symbolic_zero(p - k * r) is True:
                return f"differs by the factor {_short(k)}"
    return f"printed - reference = {_short(_nice(p - r))}"


def compare(eq, quantity, against, printed, reference, explanation="", points=None):
    """Compare two SymPy expressions or matrices of the same shape; return a Row."""
    points = _points() if points is None else points
    pm = printed if isinstance(printed, sp.MatrixBase) else sp.Matrix([printed])
    rm = reference if isinstance(reference, sp.MatrixBase) else sp.Matrix([reference])
    if pm.shape != rm.shape:
        return Row(eq, quantity, against, DISAGREES, explanation,
                   f"shape {pm.shape} printed, {rm.shape} derived")
    rel, worst_abs = numeric_diff(pm, rm, points)
    entries, decided = [], True
    for k in range(len(pm)):
        dk = pm[k] - rm[k]
        z = symbolic_zero(dk)
        idx = str(k) if pm.shape == (1, 1) else str(tuple(divmod(k, pm.cols)))
        if z is None:
            decided = False
        elif z is False:
            entries.append((idx, _short(pm[k]), _short(rm[k]), diagnose(pm[k], rm[k], points)))
    numerically_equal = rel <= RTOL
    if entries and not numerically_equal:
        verdict = DISAGREES
    elif not entries and decided and numerically_equal:
        verdict = AGREES
    elif entries and numerically_equal:
        verdict = UNDECIDED  # symbolic says nonzero, numbers say zero: look at it
    elif not numerically_equal:
        verdict = DISAGREES
    else:
        verdict = UNDECIDED
    if verdict != DISAGREES:
        return Row(eq, quantity, against, verdict, max_abs_diff=worst_abs)
    single = pm.shape == (1, 1)
    diag = entries[0][3] if single and entries else "; ".join(
        f"[{e[0]}] {e[3]}" for e in entries[:3]) + (" ..." if len(entries) > 3 else "")
    return Row(
        eq, quantity, against, verdict, explanation, diag,
        printed=entries[0][1] if single and entries else "",
        reference=entries[0][2] if single and entries else "",
        entries=() if single else tuple(entries), max_abs_diff=worst_abs,
    )


def not_comparable(eq, quantity, reason):
    return Row(eq, quantity, "-", NOT_COMPARABLE, reason)


# ----------------------------------------------------------------------------------
# Ingredients: printed and derived values of the named quantities
# ----------------------------------------------------------------------------------

def paper_copy():
    """A mutable deep copy of the printed data (module attributes in upper case)."""
    return types.SimpleNamespace(**{
        k: copy.deepcopy(getattr(paper, k)) for k in dir(paper) if k.isupper()
    })


def _src(src):
    return paper if src is None else src


def printed_values(src):
    """Printed values of M_ij, C1, C2, G3 and det M (Eq 22 det with printed minors)."""
    vals = dict(src.MINORS)
    vals.update(src.CORIOLIS)
    vals.update(src.GRAVITY)
    vals["detM"] = src.DET_M_EQ22.subs({src.NAMED[k]: v for k, v in src.MINORS.items()})
    return vals


def derived_values(as_c_plus_g=False):
    """Derived M_ij, C1, C2, G3, det M. With ``as_c_plus_g`` the paper's
    vector [C1, C2, G3] is read as the rows of C + G (so the y gravity fits in)."""
    d = derive()
    vals = dict(d.minors)
    if as_c_plus_g:
        cg = d.coriolis + d.gravity
        vals.update({"C1": cg[0], "C2": cg[1], "G3": cg[2]})
    else:
        vals.update({"C1": d.coriolis[0], "C2": d.coriolis[1], "G3": d.gravity[2]})
    vals["detM"] = d.det_M
    return vals


def fill(template, src, values, partials=None):
    """Substitute placeholder symbols of ``template`` by values (and partials)."""
    subs = {src.NAMED[k]: v for k, v in values.items() if k in src.NAMED}
    if partials:
        subs.update({src.DNAMED[k]: v for k, v in partials.items()})
    return template.subs(subs)


def _row_of_partials(src, values, printed_partials, i):
    """Partials d(name)/dx_i: printed (from src.PARTIALS) or exact of ``values``."""
    if printed_partials:
        return {k: src.PARTIALS[k][i] for k in PARTIAL_NAMES}
    return {k: sp.diff(values[k], STATE[i]) for k in PARTIAL_NAMES if k in values}


# ----------------------------------------------------------------------------------
# The checks
# ----------------------------------------------------------------------------------

# One-line explanations of the disagreements, keyed by (eq, quantity, against).
EXPLAIN = {
    ("13", "Euler-Lagrange y equation", "derived"):
        "gravity sign: with y up dP/dy_R = +(M + m) g, the paper writes -(M + m) g",
    ("18", "Euler-Lagrange y equation", "derived"):
        "gravity term -(M - m) g: wrong sign and M - m for M + m (should be +(M + m) g)",
    ("18", "Euler-Lagrange y equation", "Eq 13"):
        "Eq 18 restates Eq 13 with (M - m) g in place of (M + m) g",
    ("14", "Euler-Lagrange theta equation", "derived"):
        "extra terms m L3 thd (-xdot sin + ydot cos): they occur in d/dt dL/dthd and in "
        "dL/dth and cancel; the paper keeps them",
    ("14", "Euler-Lagrange theta equation", "Eq 19"):
        "Eq 14 = Eq 19 + m L3 thd (-xdot sin + ydot cos); the paper drops these via Eq 16",
    ("14 (text)", "last row of Eq 14 claimed = 0", "derived"):
        "not zero in general: it is m L3 thd times the cart velocity across the link; "
        "it is zero in the derived Eq 14 only because it cancels, not because it vanishes",
    ("16", "constraint -xdot_R sin th + ydot_R cos th = 0", "derived"):
        "false constraint: the rigid link fixes the payload velocity along the link to the "
        "cart's, not to 0; the derived model has no such constraint (3 free DOF)",
    ("16", "body-frame transverse load velocity = 0", "derived"):
        "the load velocity along the link (the body frame's second axis) equals the cart's "
        "velocity along the link, which is not 0 in general",
    ("20", "G(q)", "derived"):
        "G2 = (M + m) g missing (gravity dropped from the y equation) and G3 = m g L3 cos(th) "
        "instead of m g L3 sin(th)",
    ("20", "M qdd + C + G - tau", "derived"):
        "inherits G: no (M + m) g in row 2, cos for sin in row 3",
    ("20", "M qdd + C + G - tau", "Eqs 17-19"):
        "inconsistent with Eqs 17-19: row 2 has no -(M - m) g, row 3 has cos(th) where Eq 19 "
        "has sin(th)",
    ("20", "G3", "Eq 19"):
        "Eq 19's gravity term is m g L3 sin(th), Eq 20's G3 is m g L3 cos(th)",
    ("22", "M11", "derived"):
        "typo (M L3 sin th)^2 for (m L3 sin th)^2",
    ("22", "M23", "derived"):
        "cos(th) for sin(th): the minor deleting row 2, column 3 is (M + m) m L3 sin(th)",
    ("22", "M_ij (all nine)", "minors of Eq 20 matrix"):
        "M11 and M23 are not the sub-determinants of the Eq 20 matrix (M11 typo, M23 cos)",
    ("22", "M23 vs M32", "Eq 22"):
        "M(q) is symmetric so M23 = M32; the printed M23 has cos where M32 has sin",
    ("22", "det M", "derived"):
        "inherits the M11 typo: (M + m) M11 + m L3 cos M13 is right with the true minors",
    ("22", "det M", "det of Eq 20 matrix"):
        "inherits the M11 typo; the expansion formula itself is right",
    ("22", "M(q)^-1", "derived"):
        "inherits the M11 and M23 typos and det M",
    ("23", "qdd", "derived"):
        "inherits M11, M23, det M, the missing G2 and G3 = m g L3 cos",
    ("24", "drift", "derived"):
        "inherits M11, M23, det M, the missing G2 and G3 = m g L3 cos",
    ("24", "input matrix", "derived"):
        "extra 1/det M factor (printed twice: in front and in every entry) plus the "
        "inherited M11, M23, det M",
    ("24", "input matrix (structure, derived ingredients)", "derived"):
        "extra factor 1/det M: the 1/det M in front and in every entry is applied twice",
    ("24", "input matrix", "Eq 23"):
        "Eq 24's input matrix is Eq 23's divided once more by det M",
    ("24", "input matrix", "Eq 25"):
        "Eq 25 drops Eq 24's extra 1/det M (Eq 25 is the right one)",
    ("25", "f(x)", "derived"):
        "inherits M11, M23, det M, the missing G2 and G3 = m g L3 cos",
    ("25", "g(x)", "derived"):
        "inherits the M11, M23 typos and det M",
    ("26", "shape of g(x)", "derived"):
        "g(x) is printed as 6 x 1; with two inputs it is 6 x 2",
    ("28", "theta = atan(ydot_R / xdot_R)", "derived"):
        "follows from the false Eq 16; the derived model allows any theta at any cart "
        "velocity (counterexample: cart at rest, payload swinging)",
    ("28", "order of h6 in Y", "Eq 28"):
        "x6 = d/dt atan(ydot/xdot) needs the second derivatives of Y, not h6(Y, Ydot)",
    ("31", "order of u in Y", "Eqs 28-30"):
        "u needs thdd = d^2/dt^2 atan(ydot/xdot), i.e. Y up to order 3, not (Y, Ydot)",
    ("2.2", "flat output Y = (x_R, y_R)", "derived"):
        "not a flat output: Y(t) = const is compatible with a payload swinging at any "
        "amplitude, so theta is not a function of Y and its derivatives",
    ("30", "u from pseudo-inverse", "Eq 25"):
        "Eq 30 with Eq 24's G-tilde applied to Eq 25's accelerations returns det M * u: "
        "the extra 1/det M of Eq 24",
    ("72", "f2", "derived"): "inherits Eq 25 (M11, det M, missing G2, G3 cos)",
    ("76", "f4", "derived"): "inherits Eq 25 (M23, det M, missing G2, G3 cos)",
    ("79", "f6", "derived"): "inherits Eq 25 (M23, det M, G3 cos)",
}

_PARTIAL_EXPLAIN = {
    ("M11", "derived"): "-(M L3)^2 sin cos: the derivative of the true M11 is "
                        "-2 (m L3)^2 sin cos (factor 2 and M for m)",
    ("M11", "printed"): "missing factor 2: d/dth of -(M L3 sin)^2 is -2 (M L3)^2 sin cos",
    ("M23", "printed"): "derivative of (M + m) m L3 sin (the true M23), not of the printed "
                        "(M + m) m L3 cos",
    ("G3", "printed"): "derivative of m g L3 sin (the true G3), not of the printed "
                       "m g L3 cos",
}

_APPENDIX_EXPLAIN = {
    "74": "dM11/dx_i multiplies C2 where dM21/dx_i belongs",
    "75": "the -(m L3 sin x5) M13 term lacks the factor dx5/dx_i: it appears for every i, "
          "not only i = 5",
    "81": "sign of dM13/dx_i C1: f6num = -M13 C1 + ..., so its derivative has -dM13 C1",
}
_INHERITS = ("inherits the printed model's errors (M11, M23, det M, G) and the printed "
             "partials")


def _derived_jacobians():
    d = derive()
    jf = d.f.jacobian(STATE)
    jg = [d.g[:, j].jacobian(STATE) for j in (0, 1)]
    return jf, jg


# Parents: the Appendix's formulas differentiate these quantities of Eq 25.
_F_ROWS = {"73": ("72", "f2num", 1), "77": ("76", "f4num", 3), "80": ("79", "f6num", 5)}
_NUM_EQ = {"74": "f2num", "78": "f4num", "81": "f6num"}
_NUM_PARENT = {"f2num": "72", "f4num": "76", "f6num": "79"}
_G_ROWS = {  # eq: (row of g, column, parent template in terms of placeholders)
    "82": (1, 0, lambda N: N["M11"] / N["detM"]),
    "83": (3, 0, lambda N: -N["M12"] / N["detM"]),
    "84": (5, 0, lambda N: N["M13"] / N["detM"]),
    "85": (1, 1, lambda N: -N["M21"] / N["detM"]),
    "86": (3, 1, lambda N: N["M22"] / N["detM"]),
    "87": (5, 1, lambda N: -N["M23"] / N["detM"]),
}


def _numerator(src, key):
    """f_{k,num} of Eqs 72, 76, 79 (the printed f_k times det M)."""
    return sp.expand(src.APPENDIX[_NUM_PARENT[key]] * src.NAMED["detM"])


def appendix_rows(src, values, printed_partials):
    """The Appendix formulas as 1x6 rows [d/dx_1 .. d/dx_6], from the given
    ingredient values; partials printed (``printed_partials``) or exact."""
    out = {}
    nums = {k: sp.expand(fill(_numerator(src, k), src, values)) for k in _NUM_PARENT}
    for eq in ("74", "78", "81", "75", "73", "77", "80", "82", "83", "84", "85", "86", "87"):
        out[eq] = sp.zeros(1, 6)
    for i in range(6):
        part = _row_of_partials(src, values, printed_partials, i)
        vals = dict(values, **nums)
        ddet = fill(src.APPENDIX["75"], src, vals, part)
        out["75"][i] = ddet
        dnum = {}
        for eq, key in _NUM_EQ.items():
            dnum[key] = fill(src.APPENDIX[eq], src, vals, part)
            out[eq][i] = dnum[key]
        if not printed_partials:  # calculus check: each formula on exact inner derivatives
            ddet = sp.diff(values["detM"], STATE[i])
            dnum = {k: sp.diff(v, STATE[i]) for k, v in nums.items()}
        allpart = dict(part, detM=ddet, **dnum)
        for eq in ("73", "77", "80", "82", "83", "84", "85", "86", "87"):
            out[eq][i] = fill(src.APPENDIX[eq], src, vals, allpart)
    return out


def run_checks(src=None):
    """All checks; ``src`` is the printed data (default: derive.paper)."""
    src = _src(src)
    d = derive()
    pts = _points()
    rows = []

    def cmp(eq, quantity, against, p, r):
        rows.append(compare(eq, quantity, against, p, r,
                            EXPLAIN.get((eq, quantity, against), ""), pts))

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
    for eq in ("9", "10", "11"):
        rows.append(not_comparable(eq, "Euler-Lagrange equation (definition)",
                                   "the method itself; derive() applies it"))

    # Eqs 12-19
    tau = [u1, u2, sp.S.Zero]
    names = ["Euler-Lagrange x equation", "Euler-Lagrange y equation",
             "Euler-Lagrange theta equation"]
    el = src.EULER_LAGRANGE
    for k, (a, b) in enumerate((("12", "17"), ("13", "18"), ("14", "19"))):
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
    pv = printed_values(src)
    dv = derived_values()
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
    cmp("22", "det M (structure, derived minors)", "derived", fill(src.DET_M_EQ22, src, dv),
        d.det_M)
    minv = d.mass_matrix.adjugate() / d.mass_matrix.det()
    cmp("22", "M(q)^-1", "derived", fill(src.ADJUGATE_EQ22, src, pv) / pv["detM"], minv)
    cmp("22", "M(q)^-1 (structure, derived minors)", "derived",
        fill(src.ADJUGATE_EQ22, src, dv) / d.det_M, minv)

    # Eqs 23-25
    dcg = derived_values(as_c_plus_g=True)
    cmp("23", "qdd", "derived", fill(src.QDD_EQ23, src, pv), d.qdd)
    cmp("23", "qdd (structure, derived ingredients)", "derived",
        fill(src.QDD_EQ23, src, dcg), d.qdd)
    qdd0 = d.qdd.subs({u1: 0, u2: 0})
    gq = d.qdd.jacobian(INPUT)
    cmp("24", "drift", "derived", fill(src.DRIFT_EQ24, src, pv), qdd0)
    cmp("24", "drift (structure, derived ingredients)", "derived",
        fill(src.DRIFT_EQ24, src, dcg), qdd0)
    cmp("24", "input matrix", "derived", fill(src.INPUT_EQ24, src, pv), gq)
    cmp("24", "input matrix (structure, derived ingredients)", "derived",
        fill(src.INPUT_EQ24, src, dcg), gq)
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
    cmp("25", "f(x) (structure, derived ingredients)", "derived", fill(f25, src, dcg), d.f)
    cmp("25", "g(x)", "derived", fill(g25, src, pv), d.g)
    cmp("25", "g(x) (structure, derived ingredients)", "derived", fill(g25, src, dcg), d.g)
    shape_g = tuple(src.SHAPES_EQ26["g"])
    rows.append(Row("26", "shape of g(x)", "derived",
                    AGREES if shape_g == d.g.shape else DISAGREES,
                    "" if shape_g == d.g.shape else EXPLAIN[("26", "shape of g(x)", "derived")],
                    f"printed {shape_g}, derived {d.g.shape}"))

    # Section 2.2, Eqs 27-31 (claims; evidence in flatness_claims())
    cmp("27", "x2 = d/dt x1", "derived", x2, d.xdot[0])
    cmp("27", "x4 = d/dt x3", "derived", x4, d.xdot[2])
    rows.extend(flatness_claim_rows(src))
    rows.extend(eq30_rows(src, pv))
    rows.append(not_comparable("29", "qdd = F~(q, qdot) + G~(q) u", "notation for Eq 24"))
    at_rest = {x2: 0, x4: 0, x6: 0, xdd: 0, ydd: 0, thdd: 0}
    cmp("2.2 (text)", "steady state: Eq 14 at rest / (m g L3) = sin(theta)", "derived",
        src.STEADY_STATE_SEC22, (d.euler_lagrange[2] / (m * g * L3)).subs(at_rest))

    # Appendix
    rows.extend(_appendix_checks(src, pv, dv, pts))
    return rows


def _appendix_checks(src, pv, dv, pts):
    rows = []
    d = derive()
    jf, jg = _derived_jacobians()
    for k, row in src.JAC_F_TRIVIAL_ROWS.items():
        rows.append(compare("App (1)-(5)", f"row {k} of grad f", "derived", row,
                            jf[k - 1, :], "", pts))
    for (k, j), row in src.JAC_G_ZERO_ROWS.items():
        rows.append(compare("App 82-87", f"row {k} of grad g{j}", "derived", row,
                            jg[j - 1][k - 1, :], "", pts))
    for eq, name, k in (("72", "f2", 1), ("76", "f4", 3), ("79", "f6", 5)):
        rows.append(compare(eq, name, "derived", fill(src.APPENDIX[eq], src, pv), d.f[k],
                            EXPLAIN.get((eq, name, "derived"), ""), pts))
        rows.append(compare(eq, name, "Eq 25", fill(src.APPENDIX[eq], src, pv),
                            fill(src.F_EQ25[k], src, pv), "", pts))

    # Partials of M_ij, C1, C2, G3: against the derived quantity and the printed one.
    dvals = derived_values()
    for name in PARTIAL_NAMES:
        printed = src.PARTIALS[name]
        for against, base in (("derived", dvals[name]), ("printed", pv[name])):
            exact = sp.Matrix([[sp.diff(base, s) for s in STATE]])
            label = "derived" if against == "derived" else (
                "Eq 22" if name.startswith("M") else "Eq 20")
            rows.append(compare("App (partials)", f"d{name}/dx", label, printed, exact,
                                _PARTIAL_EXPLAIN.get((name, against), ""), pts))

    # Eqs 73-75, 77-78, 80-87.
    as_printed = appendix_rows(src, pv, printed_partials=True)
    calculus = appendix_rows(src, dv, printed_partials=False)
    jac = {"73": jf[1, :], "77": jf[3, :], "80": jf[5, :]}
    for eq, (r, c, _) in _G_ROWS.items():
        jac[eq] = jg[c][r, :]
    # Parents for the calculus and internal-consistency checks.
    parents_printed, parents_calc = {}, {}
    for eq, (peq, _key, _) in _F_ROWS.items():
        parents_printed[eq] = fill(src.APPENDIX[peq], src, pv)
        parents_calc[eq] = fill(src.APPENDIX[peq], src, dv)
    for eq, key in _NUM_EQ.items():
        parents_printed[eq] = fill(_numerator(src, key), src, pv)
        parents_calc[eq] = fill(_numerator(src, key), src, dv)
    parents_printed["75"] = pv["detM"]
    parents_calc["75"] = fill(src.DET_M_EQ22, src, dv)
    for eq, (_, _, tmpl) in _G_ROWS.items():
        parents_printed[eq] = fill(tmpl(src.NAMED), src, pv)
        parents_calc[eq] = fill(tmpl(src.NAMED), src, dv)
    what = {"73": "d f2/dx", "77": "d f4/dx", "80": "d f6/dx", "74": "d f2num/dx",
            "78": "d f4num/dx", "81": "d f6num/dx", "75": "d det M/dx",
            "82": "d g21/dx", "83": "d g41/dx", "84": "d g61/dx", "85": "d g22/dx",
            "86": "d g42/dx", "87": "d g62/dx"}
    for eq in sorted(what, key=int):
        grad = lambda e: sp.Matrix([[sp.diff(e, s) for s in STATE]])  # noqa: E731
        own = _APPENDIX_EXPLAIN.get(eq, "")
        if eq in jac:
            rows.append(compare(eq, what[eq], "derived", as_printed[eq], jac[eq],
                                _INHERITS + (f"; and: {own}" if own else ""), pts))
        rows.append(compare(eq, what[eq] + " (calculus, derived ingredients)", "exact derivative",
                            calculus[eq], grad(parents_calc[eq]), own, pts))
        if eq in ("74", "75", "78", "81"):
            rows.append(compare(eq, what[eq], "derivative of printed parent", as_printed[eq],
                                grad(parents_printed[eq]),
                                "the printed partials do not differentiate the printed M_ij, "
                                "G3" + (f"; and: {own}" if own else ""), pts))
    return rows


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


P_NOMINAL = np.array([1.0, 1.0, 0.5, 10.0])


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


def consequences(src=None):
    """The paper's f, g (Eq 25 as printed) and Appendix Jacobians vs derived A, B."""
    src = _src(src)
    d = derive()
    pv = printed_values(src)
    fp = fill(src.F_EQ25, src, pv)
    gp = fill(src.G_EQ25, src, pv)
    rows = appendix_rows(src, pv, printed_partials=True)
    jf = sp.zeros(6, 6)
    for k, r in src.JAC_F_TRIVIAL_ROWS.items():
        jf[k - 1, :] = r
    jf[1, :], jf[3, :], jf[5, :] = rows["73"], rows["77"], rows["80"]
    jg1, jg2 = sp.zeros(6, 6), sp.zeros(6, 6)
    for eq, (r, c, _) in _G_ROWS.items():
        (jg1 if c == 0 else jg2)[r, :] = rows[eq]
    A_paper = jf + jg1 * u1 + jg2 * u2  # Eq 33
    xdot_paper = fp + gp * INPUT
    A_exact_paper = xdot_paper.jacobian(STATE)
    args = (STATE, INPUT, sp.Matrix([M, m, L3, g]))
    fns = {k: sp.lambdify(args, v, "numpy", cse=True) for k, v in {
        "A_paper": A_paper, "B_paper": gp, "xdot_paper": xdot_paper,
        "A_exact_paper": A_exact_paper, "A": d.A, "B": d.B, "xdot": d.xdot}.items()}
    cases = {
        "rest, theta = 0, u = [0, (M + m) g]": (np.zeros(6), np.array([0.0, 20.0])),
        "swinging: x = [0.2, 0.5, -0.3, -0.4, 0.6, 1.2], u = [1.5, 22]":
            (np.array([0.2, 0.5, -0.3, -0.4, 0.6, 1.2]), np.array([1.5, 22.0])),
    }
    out = {}
    for name, (xv, uv) in cases.items():
        ev = {k: np.asarray(f(xv, uv, P_NOMINAL), dtype=float) for k, f in fns.items()}

        def worst(a, b, ev=ev):
            diff = np.abs(ev[a] - ev[b])
            idx = np.unravel_index(int(np.argmax(diff)), diff.shape)
            return {"max_abs_diff": fmt(float(diff.max())),
                    "at": [int(i) for i in idx][: 2 if diff.ndim == 2 and diff.shape[1] > 1
                                               else 1],
                    "paper": fmt_signed(float(ev[a][idx])),
                    "derived": fmt_signed(float(ev[b][idx]))}

        out[name] = {
            "A (Appendix, as printed) vs derived A": worst("A_paper", "A"),
            "B = g(x) (Eq 25) vs derived B": worst("B_paper", "B"),
            "xdot = f + g u (Eq 25) vs derived": worst("xdot_paper", "xdot"),
            "A (Appendix) vs exact Jacobian of Eq 25": worst("A_paper", "A_exact_paper"),
            "xdot paper": [fmt_signed(v) for v in ev["xdot_paper"].ravel()],
            "xdot derived": [fmt_signed(v) for v in ev["xdot"].ravel()],
        }
    return out


def _relation(text: str) -> str:
    """'= 2.55e-01' for a formatted value, '< 1e-12' for a bound."""
    return text if text.startswith("<") else f"= {text}"


def fmt_signed(v: float) -> str:
    """A measured signed value: 4 significant digits, or a bound below the floor."""
    if v == 0:
        return "0"
    if abs(v) < ROUNDOFF_FLOOR:
        return f"|v| < {ROUNDOFF_FLOOR:.0e}"
    return f"{v:+.3e}"


# ----------------------------------------------------------------------------------
# Report
# ----------------------------------------------------------------------------------

def summary(rows):
    counts = {v: 0 for v in (AGREES, DISAGREES, NOT_COMPARABLE, UNDECIDED)}
    for r in rows:
        counts[r.verdict] += 1
    return counts


def _eq_sort_key(eq):
    head = eq.split()[0]
    if head.startswith("App"):
        return (2, 0.0, eq)
    try:
        return (0 if float(head) < 70 else 1, float(head), eq)
    except ValueError:
        return (1, 999.0, eq)


def build_report():
    rows = sorted(run_checks(), key=lambda r: (_eq_sort_key(r.eq), r.quantity, r.against))
    return {
        "title": "Paper (Section 2 and Appendix) cross-checked against the derived model",
        "method": (f"symbolic reduction of printed - reference (rational in sin x5, cos x5, "
                   f"reduced mod sin^2 + cos^2 - 1), confirmed at {N_POINTS} seeded random "
                   f"points (seed {SEED}, rtol {RTOL:g}); 'undecided' is not agreement"),
        "summary": summary(rows),
        "rows": [r.as_dict() for r in rows],
        "minor_conventions": minor_conventions(),
        "consequences": consequences(),
        "flatness_evidence": _json_clean(flatness_evidence()),
        "payload_flat_output": payload_flat_output_checks(),
    }


def _json_clean(obj):
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items() if k != "theta_span"}
    return obj


def _md_cell(s):
    return str(s).replace("|", "\\|").replace("\n", " ")


def render_markdown(rep):
    L = ["<!-- GENERATED FILE - DO NOT EDIT. Made by `python -m derive` (make derive) from "
         "derive/crosscheck.py and derive/paper.py. -->", "", f"# {rep['title']}", "",
         rep["method"] + ".", "", "## Summary", ""]
    for k, v in rep["summary"].items():
        L.append(f"- {k}: {v}")
    L += ["", "## Formulas", "",
          "| Eq | quantity | against | verdict | explanation | printed | reference |",
          "|---|---|---|---|---|---|---|"]
    for r in rep["rows"]:
        expl = r["explanation"]
        if r["diagnosis"]:
            expl = (expl + " — " if expl else "") + f"({r['diagnosis']})"
        printed, ref = r["printed"], r["reference"]
        if r["entries"]:
            printed = "; ".join(f"[{e[0]}] {e[1]}" for e in r["entries"][:3])
            ref = "; ".join(f"[{e[0]}] {e[2]}" for e in r["entries"][:3])
        L.append("| " + " | ".join(_md_cell(c) for c in (
            r["eq"], r["quantity"], r["against"], r["verdict"], expl, printed, ref)) + " |")
    mc = rep["minor_conventions"]
    L += ["", "## Convention of the M_ij in Eq 22", ""]
    for k, v in mc.items():
        L.append(f"- {k}: {v if isinstance(v, bool) else ', '.join(v) or '(none)'}")
    L += ["", "The printed M_ij are the unsigned minors (delete row i, column j); Eq 22 puts "
          "the cofactor signs in the matrix. Eq 22 writes M_ij where the adjugate has M_ji, "
          "which is harmless because M(q) is symmetric (M_ij = M_ji for the true minors).", ""]
    L += ["## Consequences (nominal M = 1, m = 1, L3 = 0.5, g = 10)", ""]
    for case, res in rep["consequences"].items():
        L.append(f"### {case}")
        L.append("")
        for k, v in res.items():
            if isinstance(v, dict):
                L.append(f"- {k}: max |diff| {_relation(v['max_abs_diff'])} at {v['at']} "
                         f"(paper {v['paper']}, derived {v['derived']})")
            else:
                L.append(f"- {k}: [{', '.join(v)}]")
        L.append("")
    fe = rep["flatness_evidence"]
    L += ["## Eq 16 along a trajectory of the derived model", ""]
    for k, v in fe["eq16_trajectory"].items():
        L.append(f"- {k}: {v}")
    L += ["", "## Section 2.2 flat output (x_R, y_R): counterexample", ""]
    for k, v in fe["rest_with_swing"].items():
        L.append(f"- {k}: {v}")
    L += ["", "The cart stays at rest (Y(t) constant) while theta swings: the same Y(t) "
          "belongs to the motion with theta = 0, so theta is not a function of Y and its "
          "derivatives, and atan(ydot/xdot) is 0/0.", "",
          "## Correct flat output: payload position (derive/flatness.py)", ""]
    for k, v in rep["payload_flat_output"].items():
        L.append(f"- {k}: {v}")
    L.append("")
    return "\n".join(L)


def write_report(out_dir: Path):
    """Write crosscheck.md and crosscheck.json into ``out_dir`` (deterministic)."""
    out_dir = Path(out_dir)
    rep = build_report()
    (out_dir / "crosscheck.json").write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n")
    (out_dir / "crosscheck.md").write_text(render_markdown(rep))
