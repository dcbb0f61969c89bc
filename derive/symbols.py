"""The symbols every derivation module shares, in the project's conventions.

State ``x = [x_R, xdot_R, y_R, ydot_R, theta, thetadot]`` (y up), input
``u = [F1, F2]`` (generalised forces along x and y on the cart), parameters
``p = [M, m, L3, g]``.
"""

import sympy as sp

# Time and generalised coordinates as functions of time (for Euler-Lagrange).
t = sp.Symbol("t", real=True)
xR_t = sp.Function("x_R", real=True)(t)
yR_t = sp.Function("y_R", real=True)(t)
th_t = sp.Function("theta", real=True)(t)
q_t = (xR_t, yR_t, th_t)

# Plain state symbols x1..x6 (what the generated functions take).
x1, x2, x3, x4, x5, x6 = X = sp.symbols("x1:7", real=True)
u1, u2 = U = sp.symbols("u1:3", real=True)
M, m, L3, g = P = sp.symbols("M m L3 g", positive=True)

# Accelerations, used as plain symbols when splitting M(q) qdd + C + G.
xdd, ydd, thdd = QDD = sp.symbols("xdd ydd thdd", real=True)

STATE = sp.Matrix(X)
INPUT = sp.Matrix(U)
PARAMS = sp.Matrix(P)


def to_state(expr):
    """Replace q(t), qdot(t), qddot(t) by x1..x6 and xdd, ydd, thdd."""
    subs = {}
    for q, vel, acc in zip(q_t, (x2, x4, x6), QDD):
        subs[q.diff(t, 2)] = acc
        subs[q.diff(t)] = vel
    # Derivatives first (dict order), then the coordinates themselves.
    expr = expr.subs(subs)
    return expr.subs({xR_t: x1, yR_t: x3, th_t: x5})
