"""The paper's Section 2 and Appendix formulas, transcribed exactly as printed.

Data only, no logic: every formula is a SymPy expression keyed by equation
number and quantity, typos included (they are what the cross-check looks
for; see ``derive/crosscheck.py`` and ``generated/crosscheck.md``).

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
  named quantities are in ``MINORS``, ``CORIOLIS``, ``GRAVITY``; their printed
  partial derivatives (Appendix, unnumbered) in ``PARTIALS``.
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

# Text after Eq 22: C = [C1, C2, 0]^T, G = [0, 0, G3]^T.
CORIOLIS = {"C1": CORIOLIS_EQ20[0], "C2": CORIOLIS_EQ20[1]}
GRAVITY = {"G3": GRAVITY_EQ20[2]}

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
