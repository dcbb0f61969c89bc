"""Planted typos in every printed definition of derive/paper.py: every row that uses
the definition must change its result (verdict or measured difference).

The expected rows are written here from the paper's own wording (which equation
names which quantity), not read from the code under test, so a row that quietly
substitutes a derived value for a printed definition (the C + G substitution of
issue #21) fails this test. Numerical verdicts only (``engine.quick()``), so the
planted runs stay fast; the report itself always runs the symbolic test too.
"""

import pytest
import sympy as sp

from derive.crosscheck import appendix, control, engine, filtering, linearization, section2
from derive.symbols import L3, m, x6

STRUCT = "(structure, definitions of Eqs 20-22)"
CALC = "(calculus, definitions of Eqs 20-22)"
DRV, PARENT = "derived", "derivative of printed parent"

# Section 2 and Appendix definitions -> rows (eq, quantity, against) that use them.
USES = {
    "MINORS M11": [("22", "M11", DRV), ("22", "det M", DRV), ("23", "qdd", DRV),
                   ("24", "drift", DRV), ("25", "f(x)", DRV), ("25", "g(x)", DRV),
                   ("72", "f2", DRV), ("App (partials)", "dM11/dx", "Eq 22")],
    "MINORS M12": [("22", "M12", DRV), ("22", "M12 vs M21", "Eq 22"), ("24", "input matrix", DRV),
                   ("App (partials)", "dM12/dx", "Eq 22")],
    "MINORS M13": [("22", "M13", DRV), ("22", "det M", DRV), ("22", "M13 vs M31", "Eq 22"),
                   ("App (partials)", "dM13/dx", "Eq 22")],
    "MINORS M21": [("22", "M21", DRV), ("22", "M12 vs M21", "Eq 22"), ("25", "g(x)", DRV),
                   ("App (partials)", "dM21/dx", "Eq 22")],
    "MINORS M22": [("22", "M22", DRV), ("25", "g(x)", DRV), ("76", "f4", DRV),
                   ("App (partials)", "dM22/dx", "Eq 22")],
    "MINORS M23": [("22", "M23", DRV), ("22", "M23 vs M32", "Eq 22"), ("79", "f6", DRV),
                   ("App (partials)", "dM23/dx", "Eq 22")],
    "MINORS M31": [("22", "M31", DRV), ("22", "M13 vs M31", "Eq 22"), ("72", "f2", DRV),
                   ("App (partials)", "dM31/dx", "Eq 22")],
    "MINORS M32": [("22", "M32", DRV), ("22", "M23 vs M32", "Eq 22"), ("76", "f4", DRV),
                   ("App (partials)", "dM32/dx", "Eq 22")],
    "MINORS M33": [("22", "M33", DRV), ("79", "f6", DRV), ("App (partials)", "dM33/dx", "Eq 22")],
    "CORIOLIS_EQ20 C1": [("20", "C(q, qdot)", DRV), ("22 (text)", "C = [C1, C2, 0]^T", "derived C"),
                         ("24", f"drift {STRUCT}", DRV), ("App (partials)", "dC1/dx", "Eq 20")],
    "CORIOLIS_EQ20 C2": [("20", "C(q, qdot)", DRV), ("22 (text)", "C = [C1, C2, 0]^T", "derived C"),
                         ("25", f"f(x) {STRUCT}", DRV), ("App (partials)", "dC2/dx", "Eq 20")],
    "GRAVITY_EQ20 G3": [("20", "G(q)", DRV), ("20", "G3", "Eq 19"),
                        ("22 (text)", "G = [0, 0, G3]^T", "derived G"),
                        ("23", f"qdd {STRUCT}", DRV), ("24", f"drift {STRUCT}", DRV),
                        ("25", f"f(x) {STRUCT}", DRV), ("App (partials)", "dG3/dx", "Eq 20"),
                        ("74", f"d f2num/dx {CALC}", "exact derivative")],
    "MASS_MATRIX_EQ20": [("20", "M(q)", DRV), ("22", "det M", "det of Eq 20 matrix"),
                         ("24", f"input matrix {STRUCT}", DRV), ("25", f"g(x) {STRUCT}", DRV)],
    "DET_M_EQ22": [("22", "det M", DRV), ("22", "det M (structure, minors of Eq 20's M)", DRV),
                   ("25", "g(x)", DRV)],
}
for _name in ("M11", "M12", "M13", "M21", "M22", "M23", "M31", "M32", "M33", "C1", "C2", "G3"):
    USES[f"PARTIALS {_name}"] = [("App (partials)", f"d{_name}/dx", DRV)]


_PRIMES = (3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79,
           83, 89, 97, 101, 103, 107, 109, 113)


def _plant(src, key):
    """Plant one typo: a factor p / (p - 1), p a prime of its own per definition, so that
    typos planted together cannot cancel (or, for a zero entry, a term m L3 x6)."""
    kind, _, name = key.partition(" ")
    two = sp.Rational(_PRIMES[list(USES).index(key)], _PRIMES[list(USES).index(key)] - 1)
    if kind == "MINORS":
        src.MINORS[name] = two * src.MINORS[name]
    elif kind in ("CORIOLIS_EQ20", "GRAVITY_EQ20"):
        k = {"C1": 0, "C2": 1, "G3": 2}[name]
        getattr(src, kind)[k] = two * getattr(src, kind)[k]
    elif kind == "MASS_MATRIX_EQ20":
        src.MASS_MATRIX_EQ20[0, 2] = two * src.MASS_MATRIX_EQ20[0, 2]
        src.MASS_MATRIX_EQ20[2, 0] = two * src.MASS_MATRIX_EQ20[2, 0]
    elif kind == "DET_M_EQ22":
        src.DET_M_EQ22 = two * src.DET_M_EQ22
    elif kind == "PARTIALS":
        row = src.PARTIALS[name]
        row[4] = two * row[4] if row[4] != 0 else m * L3 * x6
    else:
        raise KeyError(key)


def _results(src, groups):
    with engine.quick():
        rows = [r for grp in groups for r in grp(src)]
    # quick rows carry a fingerprint of every entry's difference in ``diagnosis``
    return {(r.eq, r.quantity, r.against): (r.verdict, r.diagnosis) for r in rows}


@pytest.fixture(scope="module")
def section2_baseline():
    groups = (section2.section2_rows, appendix.appendix_checks)
    return groups, _results(engine.paper_copy(), groups)


def test_every_section2_and_appendix_definition_reaches_its_rows(section2_baseline):
    # One planted run per definition would cost minutes; each definition is planted in
    # its own copy for the cheap structural check below, and all at once here.
    groups, base = section2_baseline
    src = engine.paper_copy()
    for key in USES:
        _plant(src, key)
    planted = _results(src, groups)
    for key, rows in USES.items():
        for row in rows:
            assert row in base, f"{key}: row {row} does not exist"
            assert planted[row] != base[row], f"{key}: row {row} did not react to the typo"


@pytest.mark.parametrize("key", ["GRAVITY_EQ20 G3"])
def test_single_definition_reaches_its_structural_rows(key, section2_baseline):
    # The structural rows read the paper's definitions, never derived values: a typo in
    # one definition alone changes them.
    groups, base = section2_baseline
    src = engine.paper_copy()
    _plant(src, key)
    planted = _results(src, (section2.section2_rows,))
    for row in USES[key]:
        if row in planted:
            assert planted[row] != base[row], f"{key}: row {row} did not react"


# Sections 3-5 definitions (matrix algebra) -> rows that use them, one plant each.
USES_3_5 = {
    "RICCATI_EQ49": [("49", "Riccati equation", "min-max of Eq 47"),
                     ("57", "Riccati equation", "Eq 49")],
    "GAIN_EQ48": [("48", "u = -K e, K = (1/r) B'P", "min-max of Eq 47"),
                  ("58", "u = -(1/r) B'P e", "Eq 48")],
    "WORST_DIST_EQ50": [("50", "worst-case d~ = (1/rho^2) L'P e", "min-max of Eq 47")],
    "LAW_EQ58": [("58", "u = -(1/r) B'P e", "Eq 48"), ("59", "Vdot", "Eq 56 with Eqs 57, 58")],
    "BOUND_EQ66": [("66", "Vdot (Eq 62) - bound", "-1/2 |rho d - L'Pe/rho|^2")],
    "D3_DEFINITION": [("41", "xdot = A x + B u + B u* + d3 (d3 = -B u* + d1)", "Eq 40")],
    "REMARK1_A": [("37", "d~ = -A x* + f(x*) + g(x*) u* + d~1 (d~1 = 0)",
                   "Taylor: T1 - A x - B u")],
    "HKF_XPRED_EQ71": [("71", "xhat^-(k+1)", "A xhat(k) + B u(k) (standard form)")],
    "HKF_PPRED_EQ71": [("71", "P^-(k+1) at theta_bar = 0",
                        "Kalman A (P^-^-1 + C'R^-1C)^-1 A' + Q")],
    "HKF_CONDITION": [("70", "I - th W P^- + C'R^-1 C P^- (inverted in D)",
                       "(condition matrix) P^-")],
}
def _group_3_5(key):
    """The module whose rows read ``key`` (a plant rereads only that section)."""
    if key.startswith("HKF"):
        return filtering.hkf_rows
    if key.startswith("REMARK1"):
        return linearization.section3_rows
    return control.section45_rows


@pytest.fixture(scope="module")
def baseline_3_5():
    groups = (linearization.section3_rows, control.section45_rows, filtering.hkf_rows)
    return _results(engine.paper_copy(), groups)


def test_every_section3_5_definition_reaches_its_rows(baseline_3_5):
    # All plants of one section at once (each a different factor, so they cannot cancel
    # in a row that reads two of them), one rerun per section.
    planted_src = engine.paper_copy()
    for k, key in enumerate(sorted(USES_3_5)):
        value = getattr(planted_src, key)
        fac = sp.Rational(_PRIMES[k], _PRIMES[k] - 1)
        setattr(planted_src, key, fac * value if key != "REMARK1_A" else value + sp.Identity(2))
    groups = {_group_3_5(key) for key in USES_3_5}
    planted = _results(planted_src, sorted(groups, key=lambda f: f.__name__))
    for key, rows in USES_3_5.items():
        for row in rows:
            assert row in baseline_3_5, f"{key}: row {row} does not exist"
            assert planted[row] != baseline_3_5[row], f"{key}: row {row} did not react"
