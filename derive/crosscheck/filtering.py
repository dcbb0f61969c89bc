"""Section 5.2 (Eqs 70-71): the H-infinity Kalman filter.

Checked with explicit 2 x 2 symbolic matrices (one output) against the standard
Kalman filter (theta_bar = 0) and against the form of the H-infinity filter in
which the estimate, not the true state, is propagated (Simon, Optimal State
Estimation, 2006, Sec 11.3); the dropped affine term of the linearisation is
measured on the crane (``measured.hkf_readings``).
"""

import sympy as sp

from .engine import AGREES, DISAGREES, Row, _src, compare_free, explicit, measured_row
from .explanations import EXPLAIN
from .measured import hkf_readings, ranks_at_hover


def hkf_rows(src=None):
    src = _src(src)
    rows = []
    E = explicit
    H = src.HK
    Pm, C, R = E(H["Pm"]), E(H["Ck"]), E(H["Rk"])
    th = src.thbar
    inner = E(src.HKF_D_EQ70.arg)  # the matrix Eq 70 inverts
    rows.append(compare_free("70", "I - th W P^- + C'R^-1 C P^- (inverted in D)",
                             "(condition matrix) P^-", inner, E(src.HKF_CONDITION) * Pm))
    K0 = E(src.HKF_K_EQ70).subs(th, 0)
    rows.append(compare_free("70", "K at theta_bar = 0", "Kalman gain P^-C'(C P^- C' + R)^-1",
                             K0, Pm * C.T * (C * Pm * C.T + R).inv()))
    A = E(H["Ak"])
    rows.append(compare_free("71", "P^-(k+1) at theta_bar = 0",
                             "Kalman A (P^-^-1 + C'R^-1C)^-1 A' + Q",
                             E(src.HKF_PPRED_EQ71).subs(th, 0),
                             A * (Pm.inv() + C.T * R.inv() * C).inv() * A.T + E(H["Qk"])))
    rows.append(compare_free("71", "P^- D", "(P^-^-1 - th W + C'R^-1 C)^-1 (H-inf posterior)",
                             Pm * E(src.HKF_D_EQ70), E(src.HKF_CONDITION).inv()))
    # Time update of the estimate: printed A x(k) + B u(k) vs A xhat(k) + B u(k).
    xh = E(H["xh"])  # xhat(k), the output of Eq 70's measurement update
    rows.append(compare_free("71", "xhat^-(k+1)", "A xhat(k) + B u(k) (standard form)",
                             E(src.HKF_XPRED_EQ71), A * xh + E(H["Bk"]) * H["uk"],
                             EXPLAIN[("71", "xhat^-(k+1)", "A xhat(k) + B u(k) (standard form)")]))
    hk = hkf_readings()
    pr = hk["printed Eq 71 (xhat for x(k), no affine term)"]
    co = hk["Eq 71 with the affine term of the linearisation"]
    rows.append(measured_row(
        "71", "A(k) xhat + B(k) u as the prediction", "linearisation with its affine term "
        "(measured)", False, EXPLAIN[("71", "A(k) xhat + B(k) u as the prediction",
                                      "linearisation with its affine term (measured)")],
        f"hover, {hk['setup'].split(', ')[2]}: RMSE ydot_R {pr['RMSE ydot_R (m/s)']} m/s as "
        f"printed vs {co['RMSE ydot_R (m/s)']} m/s with the affine term; RMSE y_R "
        f"{pr['RMSE y_R (m)']} vs {co['RMSE y_R (m)']} m"))
    ok = src.HKF_THETA_ZERO_TEXT == "thetabar"
    rows.append(Row("5.2 (text)", "\"when theta = 0\" the filter is the Kalman filter", "Eq 70",
                    AGREES if ok else DISAGREES,
                    "" if ok else EXPLAIN[("5.2 (text)", "when theta = 0", "Eq 70")],
                    f"text: {src.HKF_THETA_ZERO_TEXT}; Eq 70: theta-bar"))
    rk = ranks_at_hover()
    rows.append(measured_row(
        "5.2 (text)", f"measure {', '.join(src.HKF_MEASURED)}, estimate the velocities",
        "observability at hover (measured)",
        rk["rank obsv(A, C) at hover, C = rows x1, x3, x5"] == 6, "",
        f"rank obsv(A, C) = {rk['rank obsv(A, C) at hover, C = rows x1, x3, x5']} of 6"))
    _ = sp
    return rows
