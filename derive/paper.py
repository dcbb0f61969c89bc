"""The paper's Section 2 and Appendix formulas, transcribed exactly as printed.

Data only, no logic: every formula is a SymPy expression keyed by equation
number and quantity, typos included (they are what the cross-check looks
for; see ``derive/crosscheck/`` and ``generated/crosscheck.md``).

Conventions of the transcription
--------------------------------
- State symbols as in ``derive/symbols.py``: x1 = x_R, x2 = xdot_R, x3 = y_R,
  x4 = ydot_R, x5 = theta, x6 = thetadot; u1 = F1, u2 = F2; accelerations
  xdd, ydd, thdd. Parameters M, m, L3, g.
- An equation ``lhs = rhs`` is stored as the expression ``lhs - rhs``.
- Formulas the paper writes in terms of named quantities (M_ij, C_1, C_2, G_3,
  det M, f_{2,num}, ...) are stored as *templates* in the placeholder symbols
  of ``NAMED``; a partial derivative d(name)/dx_i is the placeholder
  ``DNAMED[name]`` (one template serves i = 1..6). The printed values of the
  named quantities are in ``MINORS`` (Eq 22) and in the vectors of Eq 20, which
  the text after Eq 22 names ``C = [C1, C2, 0]^T``, ``G = [0, 0, G3]^T``
  (``C_NAMED``, ``G_NAMED``); their printed partial derivatives (Appendix,
  unnumbered) are in ``PARTIALS``.
- Sections 3-5 are matrix algebra: their formulas are stored in SymPy
  ``MatrixSymbol``s of generic sizes (``DIMS``; the identities hold for any
  sizes, the crane has n = 6, m = 2, L 6 x 6) and, for Remark 1, in the named
  Taylor ingredients ``f(x*)``, ``grad f``, ``g(x*)``, ``grad g`` (one input: the
  printed ``[g(x*) + grad g (x - x*)] u*`` only type-checks for m = 1).
- Section 6 numbers are stored as printed (strings where the print is not a
  number, e.g. Table III's "9,9991").
"""

import sympy as sp

from .symbols import L3, M, g, m, thdd, u1, u2, x1, x2, x3, x4, x5, x6, xdd, ydd

s5, c5 = sp.sin(x5), sp.cos(x5)

# Placeholders for the named quantities the paper's formulas refer to.
_NAMES = ("M11", "M12", "M13", "M21", "M22", "M23", "M31", "M32", "M33",
          "C1", "C2", "G3", "detM", "f2num", "f4num", "f6num")
NAMED = {n: sp.Symbol(n) for n in _NAMES}
DNAMED = {n: sp.Symbol(f"d{n}") for n in _NAMES}  # d(name)/dx_i
N, D = NAMED, DNAMED

# --- Eqs 2-8: energies and Lagrangian -----------------------------------------
# Text before Eq 2: payload position and velocity.
PAYLOAD_POSITION = sp.Matrix([x1 + L3 * s5,
                              x3 - L3 * c5])
PAYLOAD_VELOCITY = sp.Matrix([x2 + L3 * c5 * x6, x4 + L3 * s5 * x6])

ENERGIES = {
    "2": {"K_c": sp.Rational(1, 2) * M * (x2**2 + x4**2)},
    "3": {"K_L": sp.Rational(1, 2) * m * ((x2 + L3 * c5 * x6) ** 2 + (x4 + L3 * s5 * x6) ** 2)},
    "4": {"K": sp.Rational(1, 2) * M * (x2**2 + x4**2)
          + sp.Rational(1, 2) * m * ((x2 + L3 * c5 * x6) ** 2 + (x4 + L3 * s5 * x6) ** 2)},
    "5": {"K": sp.Rational(1, 2) * (M + m) * x2**2 + sp.Rational(1, 2) * (M + m) * x4**2
          + m * x2 * L3 * c5 * x6 + m * x4 * L3 * s5 * x6 + sp.Rational(1, 2) * m * L3**2 * x6**2},
    "7": {"P": M * g * x3 + m * g * (x3 - L3 * c5)},
}
ENERGIES["8"] = {"L": ENERGIES["5"]["K"] - ENERGIES["7"]["P"]}

# Eq 6: K = 1/2 qdot^T Mtilde qdot.
MASS_MATRIX_EQ6 = sp.Matrix([
    [M + m, 0, m * L3 * c5],
    [0, M + m, m * L3 * s5],
    [m * L3 * c5, m * L3 * s5, m * L3**2],
])
QDOT = sp.Matrix([x2, x4, x6])
ENERGIES["6"] = {"K": sp.Rational(1, 2) * (QDOT.T * MASS_MATRIX_EQ6 * QDOT)[0, 0]}

# --- Eqs 12-14, 17-19: Euler-Lagrange equations, as lhs - rhs ---------------------
EULER_LAGRANGE = {
    "12": (M + m) * xdd - m * L3 * s5 * x6**2 + m * L3 * c5 * thdd - u1,
    "13": (M + m) * ydd + m * L3 * c5 * x6**2 + m * L3 * s5 * thdd - (M + m) * g - u2,
    "14": (m * xdd * L3 * c5 + m * ydd * L3 * s5 + m * L3**2 * thdd + m * g * L3 * s5
           - m * x2 * L3 * s5 * x6 + m * x4 * L3 * c5 * x6),
    "17": (M + m) * xdd + 0 * ydd - m * L3 * s5 * x6**2 + m * L3 * c5 * thdd - u1,
    "18": 0 * xdd + (M + m) * ydd + m * L3 * c5 * x6**2 + m * L3 * s5 * thdd - (M - m) * g - u2,
    "19": m * xdd * L3 * c5 + m * ydd * L3 * s5 + m * L3**2 * thdd + m * g * L3 * s5,
}

# Unnumbered, after Eq 14: "the terms in the last row are zero".
EQ14_LAST_ROW = -m * x2 * L3 * s5 * x6 + m * x4 * L3 * c5 * x6
EQ14_LAST_ROW_FACTORED = m * L3 * x6 * (-x2 * s5 + x4 * c5)

# Eqs 15-16: load velocity in a body frame; its second component claimed 0.
ROTATION_EQ15 = sp.Matrix([[c5, s5], [-s5, c5]])
EQ16_BODY_TRANSVERSE = -s5 * (x2 + L3 * c5 * x6) + c5 * (x4 + L3 * s5 * x6)  # claimed = 0
EQ16_CONSTRAINT = -x2 * s5 + x4 * c5  # claimed = 0

# --- Eq 20: matrix form M(q) qdd + C + G = tau ------------------------------------
MASS_MATRIX_EQ20 = sp.Matrix([
    [M + m, 0, m * L3 * c5],
    [0, M + m, m * L3 * s5],
    [m * L3 * c5, m * L3 * s5, m * L3**2],
])
CORIOLIS_EQ20 = sp.Matrix([-(m * L3 * s5) * x6**2, (m * L3 * c5) * x6**2, 0])
GRAVITY_EQ20 = sp.Matrix([0, 0, m * g * L3 * c5])
TAU_EQ20 = sp.Matrix([u1, u2, 0])
QDD = sp.Matrix([xdd, ydd, thdd])

# Eqs 9-11: d/dt dL/dqdot_i - dL/dq_i = tau_i with q = [x_R, y_R, theta]; the
# paper writes the partial sign d/dt (a total time derivative is meant).
EULER_LAGRANGE_FORCES_EQ9_11 = {"9": u1, "10": u2, "11": sp.S.Zero}
EULER_LAGRANGE_LAGRANGIAN = "8"  # the equations are applied to Eq 8's L

# Text after Eq 22: "C = [C1, C2, 0]^T and G = [0, 0, G3]^T" (the named entries
# are those of the vectors printed in Eq 20).
C_NAMED = sp.Matrix([NAMED["C1"], NAMED["C2"], 0])
G_NAMED = sp.Matrix([0, 0, NAMED["G3"]])

# --- Eq 22: inverse via sub-determinants -------------------------------------------
MINORS = {
    "M11": (M + m) * m * L3**2 - (M * L3 * s5) ** 2,
    "M12": -(m * L3) ** 2 * s5 * c5,
    "M13": -(M + m) * (m * L3 * c5),
    "M21": -(m * L3) ** 2 * s5 * c5,
    "M22": (M + m) * m * L3**2 - (m * L3 * c5) ** 2,
    "M23": (M + m) * (m * L3 * c5),
    "M31": -(M + m) * (m * L3 * c5),
    "M32": (M + m) * (m * L3 * s5),
    "M33": (M + m) ** 2,
}
# Eq 22 matrix (template), to be divided by det M.
ADJUGATE_EQ22 = sp.Matrix([
    [N["M11"], -N["M12"], N["M13"]],
    [-N["M21"], N["M22"], -N["M23"]],
    [N["M31"], -N["M32"], N["M33"]],
])
DET_M_EQ22 = (M + m) * N["M11"] + (m * L3 * c5) * N["M13"]  # template

# --- Eqs 23-25 ---------------------------------------------------------------------
ADJUGATE_EQ23 = sp.Matrix([
    [N["M11"], -N["M21"], N["M31"]],
    [-N["M12"], N["M22"], -N["M32"]],
    [N["M13"], -N["M23"], N["M33"]],
])
QDD_EQ23 = (-1 / N["detM"] * ADJUGATE_EQ23 * sp.Matrix([N["C1"], N["C2"], N["G3"]])
            + 1 / N["detM"] * ADJUGATE_EQ23 * sp.Matrix([u1, u2, 0]))

DRIFT_EQ24 = sp.Matrix([
    (-N["M11"] * N["C1"] + N["M21"] * N["C2"] - N["M31"] * N["G3"]) / N["detM"],
    (N["M12"] * N["C1"] - N["M22"] * N["C2"] + N["M32"] * N["G3"]) / N["detM"],
    (-N["M13"] * N["C1"] + N["M23"] * N["C2"] - N["M33"] * N["G3"]) / N["detM"],
])
INPUT_EQ24 = 1 / N["detM"] * sp.Matrix([
    [N["M11"] / N["detM"], -N["M21"] / N["detM"]],
    [-N["M12"] / N["detM"], N["M22"] / N["detM"]],
    [N["M13"] / N["detM"], -N["M23"] / N["detM"]],
])

F_EQ25 = sp.Matrix([x2, DRIFT_EQ24[0], x4, DRIFT_EQ24[1], x6, DRIFT_EQ24[2]])
G_EQ25 = sp.Matrix([
    [0, 0],
    [N["M11"] / N["detM"], -N["M21"] / N["detM"]],
    [0, 0],
    [-N["M12"] / N["detM"], N["M22"] / N["detM"]],
    [0, 0],
    [N["M13"] / N["detM"], -N["M23"] / N["detM"]],
])
SHAPES_EQ26 = {"x": (6, 1), "f": (6, 1), "g": (6, 1), "u": (2, 1)}  # as printed

# --- Section 2.2: flatness claims (Eqs 27-31) ----------------------------------------
FLAT_OUTPUT_SEC22 = ("x1", "x3")  # Y = (x_R, y_R)
EQ27 = {"x2": "d/dt x1", "x4": "d/dt x3"}  # x2 = h2(Y, Ydot), x4 = h4(Y, Ydot)
THETA_EQ28 = sp.atan(x4 / x2)  # x5 = atan(xdot3 / xdot1) = h5(Y, Ydot)
ORDER_CLAIMED_EQ28 = {"x5": 1, "x6": 1}  # h5(Y, Ydot), h6(Y, Ydot)
ORDER_CLAIMED_EQ31 = {"u1": 1, "u2": 1}  # u = h_u(Y, Ydot)
# Eq 30: u = (Gt^T Gt)^-1 Gt^T (qdd - Ft), Gt and Ft from Eq 24 (Eq 29).
STEADY_STATE_SEC22 = sp.sin(x5)  # "Eq 14 gives sin(theta) = 0" at rest
STEADY_STATE_SOLUTIONS_SEC22 = (sp.S.Zero,)  # "which also implies theta = 0"

# --- Appendix: Jacobians ---------------------------------------------------------------
# Rows 1, 3, 5 of grad f: [df_k/dx_1 .. df_k/dx_6].
JAC_F_TRIVIAL_ROWS = {
    1: sp.Matrix([[0, 1, 0, 0, 0, 0]]),
    3: sp.Matrix([[0, 0, 0, 1, 0, 0]]),
    5: sp.Matrix([[0, 0, 0, 0, 0, 1]]),
}
# Rows 1, 3, 5 of grad g1 and grad g2: all zero.
JAC_G_ZERO_ROWS = {(k, j): sp.zeros(1, 6) for k in (1, 3, 5) for j in (1, 2)}

APPENDIX = {
    # f_k = f_{k,num} / det M
    "72": (-N["M11"] * N["C1"] + N["M21"] * N["C2"] - N["M31"] * N["G3"]) / N["detM"],
    "76": (N["M12"] * N["C1"] - N["M22"] * N["C2"] + N["M32"] * N["G3"]) / N["detM"],
    "79": (-N["M13"] * N["C1"] + N["M23"] * N["C2"] - N["M33"] * N["G3"]) / N["detM"],
    # quotient rules
    "73": (D["f2num"] * N["detM"] - N["f2num"] * D["detM"]) / N["detM"] ** 2,
    "77": (D["f4num"] * N["detM"] - N["f4num"] * D["detM"]) / N["detM"] ** 2,
    "80": (D["f6num"] * N["detM"] - N["f6num"] * D["detM"]) / N["detM"] ** 2,
    # numerators' derivatives
    "74": (-D["M11"] * N["C1"] - N["M11"] * D["C1"] + D["M11"] * N["C2"] + N["M21"] * D["C2"]
           - D["M31"] * N["G3"] - N["M31"] * D["G3"]),
    "78": (D["M12"] * N["C1"] + N["M12"] * D["C1"] - D["M22"] * N["C2"] - N["M22"] * D["C2"]
           + D["M32"] * N["G3"] + N["M32"] * D["G3"]),
    "81": (D["M13"] * N["C1"] - N["M13"] * D["C1"] + D["M23"] * N["C2"] + N["M23"] * D["C2"]
           - D["M33"] * N["G3"] - N["M33"] * D["G3"]),
    # derivative of det M (x5 written explicitly, for every i)
    "75": (M + m) * D["M11"] - (m * L3 * s5) * N["M13"] + m * L3 * c5 * D["M13"],
    # input-matrix derivatives
    "82": (D["M11"] * N["detM"] - N["M11"] * D["detM"]) / N["detM"] ** 2,
    "83": (-D["M12"] * N["detM"] + N["M12"] * D["detM"]) / N["detM"] ** 2,
    "84": (D["M13"] * N["detM"] - N["M13"] * D["detM"]) / N["detM"] ** 2,
    "85": (-D["M12"] * N["detM"] + N["M12"] * D["detM"]) / N["detM"] ** 2,
    "86": (D["M22"] * N["detM"] - N["M22"] * D["detM"]) / N["detM"] ** 2,
    "87": (-D["M32"] * N["detM"] + N["M32"] * D["detM"]) / N["detM"] ** 2,
}


def _only_x5(value):
    """Row [d/dx1 .. d/dx6] that is zero except at x5 (as the paper states them)."""
    return sp.Matrix([[0, 0, 0, 0, value, 0]])


# Appendix, unnumbered: printed partial derivatives [d/dx_1 .. d/dx_6].
PARTIALS = {
    "M11": _only_x5(-(M * L3) ** 2 * s5 * c5),
    "M12": _only_x5(-(m * L3) ** 2 * (c5**2 - s5**2)),
    "M13": _only_x5((M + m) * (m * L3) * s5),
    "M21": _only_x5(-(m * L3) ** 2 * (c5**2 - s5**2)),
    "M22": _only_x5(2 * (m * L3) ** 2 * s5 * c5),
    "M23": _only_x5((M + m) * (m * L3) * c5),
    "M31": _only_x5((M + m) * (m * L3) * s5),
    "M32": _only_x5((M + m) * (m * L3) * c5),
    "M33": sp.zeros(1, 6),
    "C1": sp.Matrix([[0, 0, 0, 0, -(m * L3 * c5) * x6**2, -2 * (m * L3 * s5) * x6]]),
    "C2": sp.Matrix([[0, 0, 0, 0, -(m * L3 * s5) * x6**2, 2 * (m * L3 * c5) * x6]]),
    "G3": _only_x5(m * g * L3 * c5),
}


# =====================================================================================
# Sections 3-6
# =====================================================================================
# Generic sizes for the matrix identities: n states, m inputs, q disturbances,
# p outputs. The identities are checked for these sizes entry by entry.
DIMS = {"n": 2, "m": 1, "q": 1, "p": 1}
_n, _m, _q, _p = DIMS["n"], DIMS["m"], DIMS["q"], DIMS["p"]
MS = {name: sp.MatrixSymbol(name, *shape) for name, shape in {
    "A": (_n, _n), "B": (_n, _m), "L": (_n, _q), "P": (_n, _n), "Q": (_n, _n),
    "C": (_p, _n), "e": (_n, 1), "x": (_n, 1), "xd": (_n, 1), "u": (_m, 1),
    "us": (_m, 1), "d": (_q, 1), "d1": (_n, 1), "d2": (_n, 1), "d3": (_n, 1),
    "Ld": (_n, 1)}.items()}
r, rho = sp.symbols("r rho", positive=True)
_A, _B, _L, _P, _Q = (MS[k] for k in "ABLPQ")
_e, _u, _d = MS["e"], MS["u"], MS["d"]
I_n = sp.Identity(_n)

# --- Section 3 / Remark 1 (Eqs 32-37), one input; Taylor ingredients at x* ------------
# fs = f(x*), Jf = grad_x f(x*), gs = g(x*), Jg = grad_x g(x*); X = x, Xs = x*, U = u, Us = u*.
R1 = {name: sp.MatrixSymbol(name, *shape) for name, shape in {
    "fs": (2, 1), "Jf": (2, 2), "gs": (2, 1), "Jg": (2, 2), "X": (2, 1), "Xs": (2, 1),
    "d1t": (2, 1)}.items()}
R1["U"], R1["Us"] = sp.symbols("U Us", real=True)  # one input: scalars
_fs, _Jf, _gs, _Jg, _X, _Xs, _U, _Us, _d1t = (R1[k] for k in (
    "fs", "Jf", "gs", "Jg", "X", "Xs", "U", "Us", "d1t"))
REMARK1 = {
    # Eq 35, second line (as printed, g(x*) u* appears twice)
    "35 line 2": ((_fs + _Jf * (_X - _Xs)) + (_gs + _Jg * (_X - _Xs)) * _Us
                  + _gs * _Us + _gs * (_U - _Us) + _d1t),
    # Eq 35, third line
    "35 line 3": ((_Jf + _Jg * _Us) * _X + _gs * _U - (_Jf + _Jg * _Us) * _Xs
                  + _fs + _gs * _Us + _d1t),
    # Eq 36 with A = grad f + grad g u*, B = g(x*)
    "36": ((_Jf + _Jg * _Us) * _X + _gs * _U - (_Jf + _Jg * _Us) * _Xs + _fs + _gs * _Us
           + _d1t),
    # d~ of Eq 37 (so that xdot = A x + B u + d~)
    "37 d~": -(_Jf + _Jg * _Us) * _Xs + _fs + _gs * _Us + _d1t,
}
REMARK1_A = _Jf + _Jg * _Us  # "A = [grad f + grad g u*]"
REMARK1_B = _gs  # "B = g(x*)"
# Text after Eq 37: "f(x*) + g(x*) u* ... is almost annihilated by -A x*".
REMARK1_ANNIHILATED = ("f(x*) + g(x*) u*", "-A x*")

# Eq 33: A = grad_x f + grad_x g1 u1 + grad_x g2 u2 at (x*, u*); Eq 34: B = g(x*).
EQ33_TERMS = ("grad f", "grad g1 u1", "grad g2 u2")

# --- Section 4.1 (Eqs 38-43) -------------------------------------------------------
_x, _xd, _us = MS["x"], MS["xd"], MS["us"]
_d1, _d2, _d3, _Ld = MS["d1"], MS["d2"], MS["d3"], MS["Ld"]
# Every equation as lhs - rhs with xdot, xd_dot as symbols of their own.
XDOT, XDDOT = sp.MatrixSymbol("xdot", _n, 1), sp.MatrixSymbol("xddot", _n, 1)
SEC41 = {
    "38": XDOT - (_A * _x + _B * _u + _d1),
    "39": XDDOT - (_A * _xd + _B * _us + _d2),
    "40": XDOT - (_A * _x + _B * _u + _B * _us - _B * _us + _d1),
    "41": XDOT - (_A * _x + _B * _u + _B * _us + _d3),
    "42": (XDOT - XDDOT) - (_A * (_x - _xd) + _B * _u + _d3 - _d2),
}
D3_DEFINITION = -_B * _us + _d1  # "d3 = -B u* + d1"
LD_DEFINITION = _d3 - _d2  # "L d~ = d3 - d2"
EQ43 = ("e = x - xd", "edot = A e + B u + L d~")
EQ38_CITES = "38"  # "the linearization error ... given previously in Eq. (38)"
U_STAR_SEC41 = "u* = u + du (the input that makes x_d a solution, Eq 39)"
U_STAR_EQ45 = "u* = u(t - Ts) (the last sampled input, the linearization point)"

# --- Section 4.2-4.3 (Eqs 47-50) ----------------------------------------------------
# Eq 47 with y = C x (Eq 46): J = 1/2 int (y'y + r u'u - rho^2 d'd) dt.
COST_EQ47 = {"y'y weight": "C'C", "u'u weight": r, "d'd weight": -rho**2,
             "factor": sp.Rational(1, 2)}
GAIN_EQ48 = (1 / r) * _B.T * _P  # K, u = -K e
RICCATI_EQ49 = (_A.T * _P + _P * _A + _Q
                - _P * ((2 / r) * _B * _B.T - (1 / rho**2) * _L * _L.T) * _P)
WORST_DIST_EQ50 = (1 / rho**2) * _L.T * _P * _e
U_TEXT_SEC43 = -(1 / r) * _B.T * _P * _e  # "gives u = -(1/r) B'P e"
Q_TEXT_EQ49 = "positive semi-definite"
Q_ASSUMPTION1 = "positive definite"

# --- Section 5.1 (Eqs 51-69) --------------------------------------------------------
EDOT_EQ51 = _A * _e + _B * _u + _L * _d
V_EQ52 = sp.Rational(1, 2) * _e.T * _P * _e
_ed = EDOT_EQ51
LYAPUNOV = {
    "53 line 1": sp.Rational(1, 2) * sp.MatrixSymbol("edot", _n, 1).T * _P * _e
                 + sp.Rational(1, 2) * _e.T * _P * sp.MatrixSymbol("edot", _n, 1),
    "53 line 2": sp.Rational(1, 2) * _ed.T * _P * _e + sp.Rational(1, 2) * _e.T * _P * _ed,
    "54": (sp.Rational(1, 2) * (_e.T * _A.T + _u.T * _B.T + _d.T * _L.T) * _P * _e
           + sp.Rational(1, 2) * _e.T * _P * (_A * _e + _B * _u + _L * _d)),
    "55": (sp.Rational(1, 2) * _e.T * _A.T * _P * _e + sp.Rational(1, 2) * _u.T * _B.T * _P * _e
           + sp.Rational(1, 2) * _d.T * _L.T * _P * _e + sp.Rational(1, 2) * _e.T * _P * _A * _e
           + sp.Rational(1, 2) * _e.T * _P * _B * _u + sp.Rational(1, 2) * _e.T * _P * _L * _d),
    "56": (sp.Rational(1, 2) * _e.T * (_A.T * _P + _P * _A) * _e
           + (sp.Rational(1, 2) * _u.T * _B.T * _P * _e + sp.Rational(1, 2) * _e.T * _P * _B * _u)
           + (sp.Rational(1, 2) * _d.T * _L.T * _P * _e + sp.Rational(1, 2) * _e.T * _P * _L * _d)),
    "59": (sp.Rational(1, 2) * _e.T * (-_Q + _P * ((2 / r) * _B * _B.T
                                                   - (1 / rho**2) * _L * _L.T) * _P) * _e
           + _e.T * _P * _B * (-(1 / r) * _B.T * _P * _e) + _e.T * _P * _L * _d),
    "60": (-sp.Rational(1, 2) * _e.T * _Q * _e + (1 / r) * _e.T * _P * _B * _B.T * _P * _e
           - (1 / (2 * rho**2)) * _e.T * _P * _L * _L.T * _P * _e
           - (1 / r) * _e.T * _P * _B * _B.T * _P * _e + _e.T * _P * _L * _d),
    "61": (-sp.Rational(1, 2) * _e.T * _Q * _e
           - (1 / (2 * rho**2)) * _e.T * _P * _L * _L.T * _P * _e + _e.T * _P * _L * _d),
    "62": (-sp.Rational(1, 2) * _e.T * _Q * _e
           - (1 / (2 * rho**2)) * _e.T * _P * _L * _L.T * _P * _e
           + sp.Rational(1, 2) * _e.T * _P * _L * _d + sp.Rational(1, 2) * _d.T * _L.T * _P * _e),
}
# Eq 57 as lhs - rhs, Eq 58's law.
RICCATI_EQ57 = (_A.T * _P + _P * _A) - (-_Q + _P * ((2 / r) * _B * _B.T
                                                   - (1 / rho**2) * _L * _L.T) * _P)
LAW_EQ58 = -(1 / r) * _B.T * _P * _e
# Lemma 1, Eq 63: lhs <= rhs.
LEMMA1_EQ63 = (sp.Rational(1, 2) * _e.T * _P * _L * _d + sp.Rational(1, 2) * _d.T * _L.T * _P * _e
               - (1 / (2 * rho**2)) * _e.T * _P * _L * _L.T * _P * _e,
               sp.Rational(1, 2) * rho**2 * _d.T * _d)
# Eq 64 (scalars a, b): each step as "lhs >= 0" (the binomial (rho a - b / rho)^2 >= 0).
a_, b_ = sp.symbols("a b", real=True)
BINOMIAL_EQ64 = (rho * a_ - b_ / rho) ** 2
EQ64_STEPS = {
    "64 step 1": rho**2 * a_**2 + b_**2 / rho**2 - 2 * a_ * b_,
    "64 step 2": sp.Rational(1, 2) * rho**2 * a_**2 + b_**2 / (2 * rho**2) - a_ * b_,
    "64 step 3": sp.Rational(1, 2) * rho**2 * a_**2 - (a_ * b_ - b_**2 / (2 * rho**2)),
    "64 step 4": sp.Rational(1, 2) * rho**2 * a_**2 - (a_ * b_ / 2 + a_ * b_ / 2
                                                       - b_**2 / (2 * rho**2)),
}
EQ65_SUBSTITUTION = {"a": "d~", "b": "e'PL"}
LEMMA1_EQ65 = LEMMA1_EQ63  # Eq 65 is Eq 63 written with the substitution
# Eq 66: Vdot <= -1/2 e'Qe + 1/2 rho^2 d'd.
BOUND_EQ66 = -sp.Rational(1, 2) * _e.T * _Q * _e + sp.Rational(1, 2) * rho**2 * _d.T * _d
# Eqs 67-69 in scalars: V0 = V(0), VT = V(T), Ie = int ||e||_Q^2, Id = int ||d||^2, Md.
V0, VT, Ie, Id, Md = sp.symbols("V0 VT I_e I_d M_d", real=True)
EQ67 = {"line 1": (VT - V0, -Ie / 2 + rho**2 * Id / 2),  # (lhs, rhs) of lhs <= rhs
        "line 2": (2 * VT + Ie, 2 * V0 + rho**2 * Id)}
EQ69 = (Ie, 2 * V0 + rho**2 * Md)  # int_0^inf ||e||_Q^2 <= 2 V(0) + rho^2 M_d
OMEGA_E = "e'Qe <= 2 V(0) + rho^2 M_d"  # the set Omega_e after Eq 69
OMEGA_E_WEIGHT = "Q"
RHO_CONDITION = "rho^2 < ||e||_Q^2 / ||d||^2"  # "then Vdot is upper bounded by 0"
L_SHAPE_SEC51 = (6, 6)

# --- Section 5.2 (Eqs 70-71): H-infinity Kalman filter ---------------------------------
HKF_DIMS = {"n": 2, "p": 1}
_hn, _hp = HKF_DIMS["n"], HKF_DIMS["p"]
HK = {name: sp.MatrixSymbol(name, *shape) for name, shape in {
    "Ak": (_hn, _hn), "Bk": (_hn, 1), "Ck": (_hp, _hn), "Pm": (_hn, _hn), "W": (_hn, _hn),
    "Rk": (_hp, _hp), "Qk": (_hn, _hn), "xm": (_hn, 1), "xh": (_hn, 1), "xk": (_hn, 1),
    "yk": (_hp, 1)}.items()}
HK["uk"] = sp.Symbol("u_k", real=True)  # one input: a scalar
thbar = sp.Symbol("thetabar", real=True)
_Ak, _Bk, _Ck, _Pm, _W, _Rk, _Qk = (HK[k] for k in ("Ak", "Bk", "Ck", "Pm", "W", "Rk", "Qk"))
_Ih = sp.Identity(_hn)
HKF_D_EQ70 = (_Ih - thbar * _W * _Pm + _Ck.T * _Rk.I * _Ck * _Pm).I
HKF_K_EQ70 = _Pm * HKF_D_EQ70 * _Ck.T * _Rk.I
HKF_XHAT_EQ70 = HK["xm"] + HKF_K_EQ70 * (HK["yk"] - _Ck * HK["xm"])
HKF_XPRED_EQ71 = _Ak * HK["xk"] + _Bk * HK["uk"]  # x(k), the true state, as printed
HKF_PPRED_EQ71 = _Ak * _Pm * HKF_D_EQ70 * _Ak.T + _Qk
HKF_CONDITION = _Pm.I - thbar * _W + _Ck.T * _Rk.I * _Ck  # "will be positive definite"
HKF_MEASURED = ("x1", "x3", "x5")  # "one can measure only ... x1, x3, x5"
HKF_THETA_ZERO_TEXT = "theta"  # "When theta = 0 ..." (the gain is called theta-bar in Eq 70)

# --- Section 6: numbers in the text and the tables ------------------------------------
SIM_PARAMETERS = {"M": 1.0, "m": 1.0, "L3": 0.5, "g": 10.0, "Ts": 0.01}
FUZZY_SETS, STATE_DIM = 5, 6
LOCAL_MODELS_PRINTED = 15635  # "5^6 = 15 635"
ITERATIONS, PERCENT_PRINTED = 1000, 6.4  # "1000 Riccati equations ... only 6.4 %"
TABLE_II_X3 = {"0%": "0.0012", "10%": "0.0088", "20%": "0.0121", "30%": "0.0131",
               "40%": "0.0126", "50%": "0.0113", "60%": "0.0004"}
TABLE_II_X1 = {"0%": "0.0012", "10%": "0.0068", "20%": "0.0099", "30%": "0.0111",
               "40%": "0.0125", "50%": "0.0128", "60%": "0.0129"}
TABLE_III_X2 = {"test1": "0.0009", "test2": "0.0010", "test3": "0.0008", "test4": "0.0001",
                "test5": "0.0003", "test6": "9,9991", "test7": "0.0002", "test8": "0.0001"}
# Statements about the tuning knobs (Section 6, second paragraph).
TUNING_CLAIMS = {
    "r": "for relatively small values of r, the state vector's tracking error is eliminated",
    "Q": "for relatively large values of the diagonal elements of Q, the speed of "
         "convergence to setpoints is increased",
    "rho": "the smallest value of rho for which the Riccati equation has a valid solution "
           "provides maximum robustness",
}
