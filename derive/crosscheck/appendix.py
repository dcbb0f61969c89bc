"""Appendix (Eqs 72-87 and the unnumbered partials): the Jacobians of Eq 25."""


import numpy as np
import sympy as sp

from ..lagrange import derive
from ..symbols import (
    INPUT,
    L3,
    STATE,
    M,
    g,
    m,
    u1,
    u2,
)
from .engine import (
    P_NOMINAL,
    PARTIAL_NAMES,
    _points,
    _row_of_partials,
    _src,
    compare,
    compare_free,
    defined_values,
    derived_values,
    fill,
    fmt,
    fmt_signed,
    printed_values,
)
from .explanations import _APPENDIX_EXPLAIN, _INHERITS, _PARTIAL_EXPLAIN, EXPLAIN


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



def appendix_checks(src=None):
    """Rows of the Appendix (Eqs 72-87 and the printed partials)."""
    src = _src(src)
    pv, dv, pts = printed_values(src), defined_values(src), _points()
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
        rows.append(compare(eq, what[eq] + " (calculus, definitions of Eqs 20-22)",
                            "exact derivative",
                            calculus[eq], grad(parents_calc[eq]), own, pts))
        if eq in ("74", "75", "78", "81"):
            rows.append(compare(eq, what[eq], "derivative of printed parent", as_printed[eq],
                                grad(parents_printed[eq]),
                                "the printed partials do not differentiate the printed M_ij, "
                                "G3" + (f"; and: {own}" if own else ""), pts))
    return rows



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




_DX = sp.symbols("dx1:7", real=True)  # dx_j/dx_i, for the explicit x5 in Eq 75's parent
_G_POS = {"82": (1, 0), "83": (3, 0), "84": (5, 0), "85": (1, 1), "86": (3, 1), "87": (5, 1)}


def _chain(src, T):
    """d T / dx_i by the chain rule with every named quantity an independent function
    (its derivative the placeholder d<name>) and explicit states through dx_j/dx_i."""
    out = sp.S.Zero
    for name, sym in src.NAMED.items():
        if T.has(sym):
            out += sp.diff(T, sym) * src.DNAMED[name]
    for j, s in enumerate(STATE):
        if T.has(s):
            out += sp.diff(T, s) * _DX[j]
    return out


def template_rows(src=None):
    """Each Appendix formula against the chain-rule derivative of its parent *template*
    (Eqs 22, 25, 72, 76, 79 as printed, named quantities independent): a transposed
    index (M12 for M21, M32 for M23) is visible here even where the true minors are
    equal, and a missing inner derivative (Eq 75) too."""
    src = _src(src)
    rows = []
    N, D = src.NAMED, src.DNAMED
    nums = {k: _numerator(src, k) for k in _NUM_PARENT}
    sub_num = {N[k]: v for k, v in nums.items()}
    sub_dnum = {D[k]: _chain(src, v) for k, v in nums.items()}
    what = {"73": "d f2/dx", "77": "d f4/dx", "80": "d f6/dx", "74": "d f2num/dx",
            "78": "d f4num/dx", "81": "d f6num/dx", "75": "d det M/dx", "82": "d g21/dx",
            "83": "d g41/dx", "84": "d g61/dx", "85": "d g22/dx", "86": "d g42/dx",
            "87": "d g62/dx"}
    for eq in sorted(what, key=int):
        printed = src.APPENDIX[eq]
        if eq in _F_ROWS:
            parent, pname = src.APPENDIX[_F_ROWS[eq][0]], f"Eq {_F_ROWS[eq][0]}"
        elif eq in _NUM_EQ:
            parent, pname = nums[_NUM_EQ[eq]], f"numerator of Eq {_NUM_PARENT[_NUM_EQ[eq]]}"
        elif eq == "75":
            parent, pname = src.DET_M_EQ22, "det M of Eq 22"
        else:
            r, c = _G_POS[eq]
            parent, pname = src.G_EQ25[r, c], f"Eq 25 g[{r + 1},{c + 1}]"
        p = sp.sympify(printed).subs(sub_dnum).subs(sub_num)
        ref = _chain(src, sp.sympify(parent).subs(sub_num))
        rows.append(compare_free(eq, what[eq] + " (template, named quantities independent)",
                                 f"chain rule on {pname}", p, ref,
                                 _TEMPLATE_EXPLAIN.get(eq, "")))
    return rows


_TEMPLATE_EXPLAIN = {
    "74": "dM11/dx_i C2 where Eq 72's M21 C2 needs dM21/dx_i",
    "75": "-(m L3 sin x5) M13 lacks dx5/dx_i",
    "81": "+dM13/dx_i C1 where Eq 79's -M13 C1 needs -dM13/dx_i",
    "85": "differentiates M12 where Eq 25's g22 = -M21/det M has M21 (equal only because the "
          "true minors are symmetric)",
    "87": "differentiates M32 where Eq 25's g62 = -M23/det M has M23 (the printed M23 and M32 "
          "differ, Eq 22)",
}
