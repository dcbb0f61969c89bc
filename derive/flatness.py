"""A correct flat output for the crane: the payload position.

The paper (Section 2.2) claims the cart position (x_R, y_R) is a flat output
with theta = atan(ydot_R / xdot_R); that relation comes from its false
constraint Eq 16 and does not hold for the derived model (see the
cross-check report). The cart is fully actuated in the plane, so the payload
is a pendulum hung from a point we can move at will: the link force is the
only force on the payload besides gravity, hence

    m (xpdd, ypdd + g) = T (-sin(theta), cos(theta)),
    theta = atan2(-xpdd, ypdd + g),

and the cart position, its velocity, theta and thetadot follow from the payload
position Y = (x_p, y_p) and its derivatives up to order 3; the input needs
order 4 (u = M(q) qdd + C + G, rows 1-2). Valid while the link is in tension
(ypdd + g > 0), which holds for any transfer that does not throw the payload.
"""

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from .lagrange import derive
from .symbols import L3, g

ORDER = 4  # highest derivative of the flat output the input needs

# Jet of the flat output: XP[k], YP[k] is the k-th time derivative.
XP = sp.symbols(f"xp0:{ORDER + 1}", real=True)
YP = sp.symbols(f"yp0:{ORDER + 1}", real=True)


def total_derivative(expr):
    """d/dt of a function of the jet (XP, YP up to ORDER - 1)."""
    out = sp.S.Zero
    for k in range(ORDER):
        out += sp.diff(expr, XP[k]) * XP[k + 1] + sp.diff(expr, YP[k]) * YP[k + 1]
    return out


@dataclass(frozen=True)
class FlatMaps:
    jet: sp.Matrix  # 2 x (ORDER+1): row 0 x_p derivatives, row 1 y_p derivatives
    state: sp.Matrix  # 6x1, needs derivatives up to order 3
    input: sp.Matrix  # 2x1, needs derivatives up to order 4
    theta_residual: sp.Expr  # third Euler-Lagrange row along the map (identically 0)


@lru_cache(maxsize=1)
def flat_maps() -> FlatMaps:
    d = derive()
    theta = sp.atan2(-XP[2], YP[2] + g)
    xR = XP[0] - L3 * sp.sin(theta)
    yR = YP[0] + L3 * sp.cos(theta)
    xRd, yRd, thd = total_derivative(xR), total_derivative(yR), total_derivative(theta)
    state = sp.Matrix([xR, xRd, yR, yRd, theta, thd])
    qdd = [total_derivative(xRd), total_derivative(yRd), total_derivative(thd)]

    from .symbols import QDD, X
    subs = dict(zip(X, state))
    subs.update(dict(zip(QDD, qdd)))
    el = [e.subs(subs) for e in d.euler_lagrange]
    jet = sp.Matrix(2, ORDER + 1, lambda i, k: (XP, YP)[i][k])
    return FlatMaps(jet=jet, state=state, input=sp.Matrix(el[:2]), theta_residual=el[2])
