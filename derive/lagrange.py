"""Euler-Lagrange derivation of the crane model from its energies (paper Eqs 2-8).

Every intermediate quantity the paper names is kept here by name (``K``,
``P``, ``L``, the Euler-Lagrange left-hand sides, ``M(q)``, ``C``, ``G``, the
minors ``M_ij`` of Eq 22 and ``det M``) because the cross-check compares the
paper at that level. Nothing is retyped from the paper: only the geometry of
the cart and payload positions goes in.
"""

from dataclasses import dataclass, field
from functools import lru_cache

import sympy as sp

from .symbols import (
    INPUT,
    L3,
    QDD,
    STATE,
    M,
    g,
    m,
    q_t,
    t,
    th_t,
    to_state,
    x2,
    x4,
    x6,
    xR_t,
    yR_t,
)


@dataclass(frozen=True)
class DerivedModel:
    """Named symbolic quantities of the derived model (state symbols x1..x6)."""

    K_cart: sp.Expr
    K_load: sp.Expr
    K: sp.Expr
    P: sp.Expr
    L: sp.Expr
    euler_lagrange: tuple  # lhs_i of d/dt dL/dqdot_i - dL/dq_i = tau_i, in xdd, ydd, thdd
    mass_matrix: sp.Matrix  # M(q), 3x3
    coriolis: sp.Matrix  # C(q, qdot), 3x1
    gravity: sp.Matrix  # G(q), 3x1
    minors: dict = field(default_factory=dict)  # "M11".."M33": sub-determinants (Eq 22)
    det_M: sp.Expr = sp.S.Zero
    qdd: sp.Matrix = None  # accelerations as functions of (x, u)
    f: sp.Matrix = None  # 6x1 drift
    g: sp.Matrix = None  # 6x2 input matrix
    xdot: sp.Matrix = None  # f + g u
    A: sp.Matrix = None  # d(f + g u)/dx
    B: sp.Matrix = None  # = g
    energy: sp.Expr = None  # K + P in state symbols


def payload_position():
    """Payload position in the plane: hung below the cart at angle theta (Fig 1)."""
    return (xR_t + L3 * sp.sin(th_t), yR_t - L3 * sp.cos(th_t))


@lru_cache(maxsize=1)
def derive() -> DerivedModel:
    """Derive the model. Cached: the derivation takes about a second."""
    xp, yp = payload_position()
    K_cart = sp.Rational(1, 2) * M * (xR_t.diff(t) ** 2 + yR_t.diff(t) ** 2)  # Eq 2
    K_load = sp.Rational(1, 2) * m * (xp.diff(t) ** 2 + yp.diff(t) ** 2)  # Eq 3
    K = K_cart + K_load  # Eq 4
    P = M * g * yR_t + m * g * yp  # Eq 7 (y up)
    L = K - P  # Eq 8

    qdot = [q.diff(t) for q in q_t]
    el = []
    for q, qd in zip(q_t, qdot):
        lhs = sp.diff(L, qd).diff(t) - sp.diff(L, q)  # Eqs 9-11
        el.append(sp.expand(to_state(lhs)))

    # M(q) qdd + C(q, qdot) + G(q) = tau (Eq 21): M from the accelerations,
    # G from the potential, C is what remains.
    Mq = sp.Matrix(3, 3, lambda i, j: sp.diff(el[i], QDD[j]))
    Gq = sp.Matrix([sp.expand(to_state(sp.diff(P, q))) for q in q_t])
    Cq = sp.Matrix([
        sp.simplify(el[i] - sum(Mq[i, j] * QDD[j] for j in range(3)) - Gq[i])
        for i in range(3)
    ])
    Mq = Mq.applyfunc(sp.simplify)

    # Minors M_ij (delete row i, column j), as the paper names them in Eq 22.
    minors = {
        f"M{i + 1}{j + 1}": sp.simplify(Mq.minor(i, j)) for i in range(3) for j in range(3)
    }
    det_M = sp.factor(sp.simplify(Mq.det()))
    adj = sp.Matrix(3, 3, lambda i, j: (-1) ** (i + j) * minors[f"M{j + 1}{i + 1}"])
    Minv = adj / det_M

    tau = sp.Matrix([INPUT[0], INPUT[1], 0])  # F1, F2 on the cart; no torque on theta
    qdd = (Minv * (tau - Cq - Gq)).applyfunc(lambda e: sp.simplify(sp.expand(e)))

    vel = (x2, x4, x6)
    xdot = sp.Matrix([vel[0], qdd[0], vel[1], qdd[1], vel[2], qdd[2]])
    gmat = xdot.jacobian(INPUT).applyfunc(sp.simplify)
    fvec = xdot.subs({INPUT[0]: 0, INPUT[1]: 0}).applyfunc(sp.simplify)
    A = xdot.jacobian(STATE).applyfunc(sp.simplify)  # Eq 33, includes grad g(x) u
    B = gmat  # Eq 34

    energy = sp.simplify(to_state(K + P))
    return DerivedModel(
        K_cart=to_state(K_cart), K_load=to_state(K_load), K=to_state(K), P=to_state(P),
        L=to_state(L), euler_lagrange=tuple(el), mass_matrix=Mq, coriolis=Cq,
        gravity=Gq, minors=minors, det_M=det_M, qdd=qdd, f=fvec, g=gmat, xdot=xdot,
        A=A, B=B, energy=energy,
    )
