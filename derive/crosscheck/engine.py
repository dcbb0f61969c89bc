"""Comparison machinery of the cross-check: symbolic zero test, numeric confirmation,
verdicts, rows, machine-independent number formatting, printed/derived ingredients."""

import copy
import math
import types
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

from .. import paper
from ..lagrange import derive
from ..symbols import (
    L3,
    STATE,
    M,
    g,
    m,
    thdd,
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
P_NOMINAL = np.array([1.0, 1.0, 0.5, 10.0])  # the same crane as a vector p = [M, m, L3, g]
VARIABLES = (x1, x2, x3, x4, x5, x6, u1, u2, xdd, ydd, thdd, M, m, L3, g)
MINOR_NAMES = tuple(f"M{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))
PARTIAL_NAMES = MINOR_NAMES + ("C1", "C2", "G3")

AGREES, DISAGREES, NOT_COMPARABLE, UNDECIDED = "agrees", "disagrees", "not comparable", "undecided"
# A statement no computation here can settle (stability, "global"): never "agrees".
CLAIM = "claim, not checked mechanically"
VERDICTS = (AGREES, DISAGREES, CLAIM, NOT_COMPARABLE, UNDECIDED)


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

# Tests set QUICK (through ``quick()``) to get numerical verdicts only, for the many
# planted-error runs; the report never uses it.
QUICK = False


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
    if QUICK:  # tests only: the numerical verdict and a fingerprint of every entry's diff
        return Row(eq, quantity, against, AGREES if rel <= RTOL else DISAGREES, explanation,
                   _fingerprint(pm, rm, points), max_abs_diff=worst_abs)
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


def _fingerprint(pm, rm, points):
    """Entrywise |printed - reference| at the points, summed with distinct weights
    (3 digits): changes when any entry changes, unlike the maximum."""
    fd = sp.lambdify(VARIABLES, pm - rm, "numpy")
    w = np.arange(1, len(pm) + 1, dtype=float).reshape(pm.shape)
    tot = sum(float(np.sum(w * np.abs(np.asarray(fd(*[pt[v] for v in VARIABLES]), dtype=float))))
              for pt in points)
    return fmt(tot)


class quick:
    """Context manager: numerical verdicts only (``QUICK``), for planted-error tests."""

    def __enter__(self):
        global QUICK
        self._old, QUICK = QUICK, True
        return self

    def __exit__(self, *exc):
        global QUICK
        QUICK = self._old
        return False


def not_comparable(eq, quantity, reason):
    """A definition or notation: nothing to compare; ``reason`` says why."""
    return Row(eq, quantity, "-", NOT_COMPARABLE, reason)


def claim(eq, quantity, reason):
    """A statement no computation here settles; ``reason`` is the one-line argument."""
    return Row(eq, quantity, "-", CLAIM, reason)


# ----------------------------------------------------------------------------------
# Ingredients: printed and derived values of the named quantities
# ----------------------------------------------------------------------------------

def paper_copy():
    """A mutable deep copy of the printed data (every data attribute of derive.paper)."""
    data = {k: getattr(paper, k) for k in dir(paper) if not k.startswith("__")}
    return types.SimpleNamespace(**{
        k: copy.deepcopy(v) for k, v in data.items()
        if not isinstance(v, types.ModuleType) and not callable(v) or isinstance(v, sp.Basic)
    })


def _src(src):
    return paper if src is None else src


def _named_vectors(src):
    """C1, C2, G3 as the text after Eq 22 defines them: entries of Eq 20's C and G."""
    vals = {}
    for named, printed in ((src.C_NAMED, src.CORIOLIS_EQ20), (src.G_NAMED, src.GRAVITY_EQ20)):
        for k in range(3):
            if isinstance(named[k], sp.Symbol) and named[k] in src.NAMED.values():
                vals[str(named[k])] = printed[k]
    return vals


def printed_values(src):
    """Printed values of M_ij (Eq 22), C1, C2, G3 (Eq 20 via the text after Eq 22) and
    det M (Eq 22's formula with the printed minors)."""
    vals = dict(src.MINORS)
    vals.update(_named_vectors(src))
    vals["detM"] = src.DET_M_EQ22.subs({src.NAMED[k]: v for k, v in src.MINORS.items()})
    return vals


def defined_values(src):
    """The named quantities as the paper *defines* them, not as it prints their formulas:
    M_ij the sub-determinants (minor: delete row i, column j) of Eq 20's M(q), det M the
    determinant of that matrix, C1, C2, G3 the entries of Eq 20's C and G. Used by the
    structural rows: the printed template read with the paper's own definitions."""
    Mq = src.MASS_MATRIX_EQ20
    vals = {f"M{i + 1}{j + 1}": Mq.minor(i, j) for i in range(3) for j in range(3)}
    vals.update(_named_vectors(src))
    vals["detM"] = Mq.det()
    return vals


def derived_values():
    """Derived M_ij, C1, C2, G3, det M (the reference side of a comparison only)."""
    d = derive()
    vals = dict(d.minors)
    vals.update({"C1": d.coriolis[0], "C2": d.coriolis[1], "G3": d.gravity[2]})
    vals["detM"] = d.det_M
    return vals


def fill(template, src, values, partials=None):
    """Substitute placeholder symbols of ``template`` by values (and partials)."""
    subs = {src.NAMED[k]: v for k, v in values.items() if k in src.NAMED}
    if partials:
        subs.update({src.DNAMED[k]: v for k, v in partials.items()})
    return template.xreplace(subs)  # placeholders are plain symbols: exact and fast


def _row_of_partials(src, values, printed_partials, i):
    """Partials d(name)/dx_i: printed (from src.PARTIALS) or exact of ``values``."""
    if printed_partials:
        return {k: src.PARTIALS[k][i] for k in PARTIAL_NAMES}
    return {k: sp.diff(values[k], STATE[i]) for k in PARTIAL_NAMES if k in values}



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
# Matrix algebra of Sections 3-5: MatrixSymbols made explicit, generic comparison
# ----------------------------------------------------------------------------------

SYMMETRIC = ("P", "Q", "Pm", "W", "Rk", "Qk")  # the paper's symmetric matrices


def explicit(expr, symmetric=SYMMETRIC):
    """Replace every MatrixSymbol of ``expr`` by a matrix of scalar symbols
    (symmetric for the names in ``symmetric``) and return the explicit matrix."""
    expr = sp.sympify(expr)
    subs = {}
    for ms in sorted(expr.atoms(sp.MatrixSymbol), key=str):
        rows, cols = ms.shape
        sym = ms.name in symmetric
        ent = sp.Matrix(rows, cols, [
            sp.Symbol(f"{ms.name}_{min(i, j)}{max(i, j)}" if sym else f"{ms.name}_{i}{j}",
                      real=True) for i in range(rows) for j in range(cols)])
        subs[ms] = ent
    out = expr.xreplace(subs).doit() if subs else expr  # doit: explicit products, not Sums
    out = sp.Matrix(out.as_explicit()) if hasattr(out, "as_explicit") else out
    return sp.Matrix(out) if isinstance(out, sp.MatrixBase) else sp.Matrix([out])


def _generic_points(symbols, n=N_POINTS, seed=SEED):
    """Seeded values for arbitrary symbols: positive ones in [0.5, 2], others in [-1.5, 1.5]."""
    rng = np.random.default_rng(seed)
    pts = []
    for _ in range(n):
        pts.append({s: (rng.uniform(0.5, 2.0) if s.is_positive else rng.uniform(-1.5, 1.5))
                    for s in symbols})
    return pts


def compare_free(eq, quantity, against, printed, reference, explanation=""):
    """Compare rational expressions (or matrices) in arbitrary symbols: ``sympy.cancel``
    of the difference (a decision procedure for rational functions) confirmed at seeded
    points. The counterpart of ``compare`` for the matrix algebra of Sections 3-5."""
    pm = printed if isinstance(printed, sp.MatrixBase) else sp.Matrix([printed])
    rm = reference if isinstance(reference, sp.MatrixBase) else sp.Matrix([reference])
    if pm.shape != rm.shape:
        return Row(eq, quantity, against, DISAGREES, explanation,
                   f"shape {pm.shape} printed, {rm.shape} reference")
    diff = pm - rm if QUICK else (pm - rm).applyfunc(sp.cancel)
    syms = sorted(diff.free_symbols | rm.free_symbols, key=str)
    worst = 0.0
    fd = sp.lambdify(syms, diff, "numpy")
    for pt in _generic_points(syms):
        worst = max(worst, float(np.max(np.abs(np.asarray(fd(*[pt[s] for s in syms]),
                                                          dtype=float)))))
    if QUICK:
        tot = sum(float(np.sum(np.arange(1, len(diff) + 1).reshape(diff.shape) * np.abs(
            np.asarray(fd(*[pt[s] for s in syms]), dtype=float))))
            for pt in _generic_points(syms))
        return Row(eq, quantity, against, AGREES if worst <= RTOL else DISAGREES, explanation,
                   fmt(tot), max_abs_diff=worst)
    nonzero = [k for k in range(len(diff)) if diff[k] != 0]
    if not nonzero and worst <= RTOL:
        return Row(eq, quantity, against, AGREES, explanation, max_abs_diff=worst)
    if nonzero and worst > RTOL:
        k = nonzero[0]
        idx = "" if pm.shape == (1, 1) else f"[{tuple(divmod(k, pm.cols))}] "
        return Row(eq, quantity, against, DISAGREES, explanation,
                   f"{idx}printed - reference = {_short(sp.factor(diff[k]))}"
                   + (f" ({len(nonzero)} entries differ)" if len(nonzero) > 1 else ""),
                   max_abs_diff=worst)
    return Row(eq, quantity, against, UNDECIDED, explanation, max_abs_diff=worst)


def measured_row(eq, quantity, against, ok, explanation, evidence):
    """A row decided by a measurement on the derived model (``ok``: the statement holds)."""
    return Row(eq, quantity, against, AGREES if ok else DISAGREES, explanation, evidence)
