"""Section 6: the numbers printed in the text and the tables, and the tuning statements."""

from .engine import AGREES, CLAIM, DISAGREES, NOMINAL, Row, _src, claim, fmt_signed, not_comparable
from .explanations import EXPLAIN
from .measured import q_scaling, sag


def _row(eq, quantity, against, ok, key, evidence):
    return Row(eq, quantity, against, AGREES if ok else DISAGREES,
               "" if ok else EXPLAIN[key], evidence)


def section6_rows(src=None):
    src = _src(src)
    rows = []
    sp_ = src.SIM_PARAMETERS
    same = all(float(NOMINAL[s]) == sp_[str(s)] for s in NOMINAL)
    rows.append(Row("6 (text)", "M = 1 kg, m = 1 kg, L3 = 0.5 m, g = 10 m/s^2, Ts = 0.01 s",
                    "this report's nominal crane", AGREES if same else DISAGREES,
                    "" if same else "the report's nominal crane differs from the paper's",
                    "the measured consequences use these values"))
    n = src.FUZZY_SETS ** src.STATE_DIM
    rows.append(_row("6 (text)", f"{src.FUZZY_SETS}^{src.STATE_DIM} = {src.LOCAL_MODELS_PRINTED}",
                     "arithmetic", n == src.LOCAL_MODELS_PRINTED, ("6 (text)", "5^6"),
                     f"{src.FUZZY_SETS}^{src.STATE_DIM} = {n}"))
    pct = 100.0 * src.ITERATIONS / n
    rows.append(_row("6 (text)", f"{src.ITERATIONS} is {src.PERCENT_PRINTED} % of the local models",
                     "arithmetic", round(pct, 1) == src.PERCENT_PRINTED, ("6 (text)", "6.4 %"),
                     f"100 x {src.ITERATIONS} / {n} = {pct:.3f} %"))
    col = src.TABLE_III_X2
    bad = {k: v for k, v in col.items() if not _is_decimal(v)}
    others = [float(v) for v in col.values() if _is_decimal(v)]
    rows.append(_row("Table III", "RMSE of xhat2 (column)", "number format and the column",
                     not bad, ("Table III", "9,9991"),
                     "; ".join(f"{k}: {v!r}" for k, v in sorted(bad.items()))
                     + f" (the other entries are {min(others):.4f}-{max(others):.4f})"))
    x3 = [float(v) for v in src.TABLE_II_X3.values()]
    jump = x3[-2] / x3[-1]
    rows.append(claim("Table II", f"RMSE x3 at 60 % = {src.TABLE_II_X3['60%']}",
                      f"cannot be recomputed without the paper's runs; it is {jump:.0f} times "
                      f"below the 50 % entry while RMSE x1 keeps rising "
                      f"({src.TABLE_II_X1['50%']} -> {src.TABLE_II_X1['60%']}): a likely typo"))
    rows.append(not_comparable("Tables I-IV", "RMSE and convergence times of the runs",
                               "the paper gives neither the setpoints' timing nor Q, r, rho, so "
                               "its runs cannot be repeated"))
    sg = sag()
    rows.append(Row("6 (text)", "small r eliminates the tracking error", "derived at hover "
                    "(measured, u = -K e)", DISAGREES,
                    EXPLAIN[("6 (text)", "small r", "derived")],
                    f"y_R error {sg['r = 0.05']['y_R error (m)']} m at r = 0.05, "
                    f"{sg['r = 0.005']['y_R error (m)']} m at r = 0.005"))
    qs = q_scaling()
    faster = qs["10 Q"] < qs["1 Q"]
    rows.append(Row("6 (text)", "larger Q speeds up convergence", "derived at hover (measured)",
                    AGREES if faster else DISAGREES,
                    "" if faster else "the slowest eigenvalue does not move left with Q",
                    f"slowest closed-loop eigenvalue {fmt_signed(qs['1 Q'])} (Q) -> "
                    f"{fmt_signed(qs['10 Q'])} "
                    "(10 Q), paper's K and Eq 49"))
    rows.append(claim("6 (text)", src.TUNING_CLAIMS["rho"],
                      "the smallest feasible rho is the best attenuation level the Riccati "
                      "admits; robustness of the nonlinear loop is not measured by it"))
    rows.append(claim("6 (text)", "global stability confirmed through simulation",
                      "simulations of 8 setpoints can illustrate, not confirm, a global property"))
    rows.append(claim("6 (text)", "Riccati solved in the order of msec",
                      "hardware dependent; the project's `make bench` measures its own solver"))
    _ = CLAIM
    return rows


def _is_decimal(s):
    try:
        float(s)
    except ValueError:
        return False
    return "," not in s
