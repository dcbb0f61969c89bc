"""Tension-aware feedback (issue #20, item 2): the closest cable-feasible input.

The cart force is ``u = T1 e1 + T2 e2`` with ``e_i`` the unit vector from the cart
to motor i (Eq 1 geometry; ``cables.tensions``). Cables only pull and have a rated
maximum, so the feasible inputs at a cart position are the parallelogram
``{E T : lo <= T_i <= hi}``, ``E = [e1 e2]``, ``[lo, hi] = [T_min + margin,
T_max - margin]``. Where the H-infinity feedback asks for a u outside it, the
controller applies instead

    v* = argmin (v - u)' R (v - u)  over the parallelogram,

with ``R = r I`` the input weight of the Riccati cost (Eq 49): the input whose
cost-to-go penalty differs least from the feedback's. (For ``R = r I`` the metric
is Euclidean; r drops out.) In tensions, ``v = E T`` and the problem is the box QP
``min (T - T0)' H (T - T0)``, ``H = E'E`` (2 x 2, SPD off the motor line),
``T0 = E^-1 u``, solved exactly by enumeration: the optimum is on the box boundary
(T0 is outside), either inside one edge (one tension at its bound, the other at its
unconstrained optimum ``T_j = T0_j - H_ij / H_jj (b - T0_i)``) or at a corner.

The C loop (csrc/crane_sim.c, ``project_tensions``) does the same arithmetic in the
same order; tests/test_tension.py checks both against SciPy's bounded least squares.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import WorkspaceError

#: |det E| below this: the cables are (nearly) aligned and E^-1 does not exist
SINGULAR_DET = 1e-9


class TensionProjection:
    """The closest feasible input at a cart position (see module docstring).

    Parameters
    ----------
    geom : cables.CableGeometry (motors, T_min, T_max)
    margin : float >= 0, N kept free on both sides of [T_min, T_max]

    Attributes
    ----------
    lo, hi : float, the tension band (N)

    Raises
    ------
    ValueError
        For a margin that is negative, not finite, or leaves no band.
    """

    def __init__(self, geom, margin: float = 0.0):
        if isinstance(margin, bool) or not isinstance(margin, (int, float)) \
                or not math.isfinite(margin) or margin < 0:
            raise ValueError(f"tension margin must be a finite number >= 0 N; got {margin!r}")
        self.lo = float(geom.T_min + margin)
        self.hi = float(geom.T_max - margin)
        if not self.lo < self.hi:
            raise ValueError(f"tension margin {margin:g} N leaves no band in [T_min, T_max] = "
                             f"[{geom.T_min:g}, {geom.T_max:g}] N")
        self.motors = (float(geom.x_a), float(geom.y_a), float(geom.x_b), float(geom.y_b))
        self.margin = float(margin)

    def __call__(self, x_R: float, y_R: float, u) -> tuple[np.ndarray, bool]:
        """(v (2,), projected): v = u if its tensions are in [lo, hi], else v*.

        Raises
        ------
        WorkspaceError
            If the cart is on the line through the motors (no tension map).
        """
        return project(x_R, y_R, float(u[0]), float(u[1]), self.motors, self.lo, self.hi)


class ProjectsInput:
    """A controller's tension projection (mixin): ``set_tension_projection`` and
    ``project_input``, the same for the H-infinity backends and the baselines, so that
    ``loop.tension_projection`` treats every controller alike.

    The class needs a ``projected`` list (the samples k where the projection changed u)
    and a ``stats`` dict, set in its ``__init__``, or its own ``_count(key)``.
    """

    projection = None  # TensionProjection or None (off)

    def _count(self, key: str) -> None:
        self.stats[key] = self.stats.get(key, 0) + 1

    def set_tension_projection(self, projection) -> None:
        """Apply the closest cable-feasible input (``TensionProjection``, called as
        ``projection(x_R, y_R, u) -> (v, moved)`` at the cart position of x_hat)
        wherever the controller's tensions leave its band; None: off. The samples where
        it acted are in ``projected`` and counted in ``stats["tension_projected"]``.
        The loop then linearises at, and the filter predicts with, the applied
        (projected) input: the offset-free estimate sees the input the crane got, so it
        does not wind up.
        """
        self.projection = projection

    def project_input(self, x_hat, u, k: int) -> np.ndarray:
        """u, or its projection at the cart position of ``x_hat`` (counted) when a
        projection is set and u's tensions leave the band."""
        if self.projection is None:
            return u
        v, moved = self.projection(float(x_hat[0]), float(x_hat[2]), u)
        if moved:
            self.projected.append(k)
            self._count("tension_projected")
        return v


def project(x_R, y_R, u1, u2, motors, lo, hi) -> tuple[np.ndarray, bool]:
    """The projection of :class:`TensionProjection` on plain floats (one sample)."""
    xa, ya, xb, yb = motors
    dx1, dy1 = xa - x_R, ya - y_R
    dx2, dy2 = xb - x_R, yb - y_R
    L1, L2 = math.sqrt(dx1 * dx1 + dy1 * dy1), math.sqrt(dx2 * dx2 + dy2 * dy2)
    if L1 == 0.0 or L2 == 0.0:
        raise WorkspaceError(f"tension projection: the cart ({x_R:.6g}, {y_R:.6g}) is on a "
                             "motor")
    e1x, e1y, e2x, e2y = dx1 / L1, dy1 / L1, dx2 / L2, dy2 / L2
    det = e1x * e2y - e1y * e2x
    if not abs(det) >= SINGULAR_DET:
        raise WorkspaceError(f"tension projection: the cart ({x_R:.6g}, {y_R:.6g}) is on the "
                             "line through the motors (the cable directions are aligned)")
    t1 = (u1 * e2y - u2 * e2x) / det
    t2 = (e1x * u2 - e1y * u1) / det
    if lo <= t1 <= hi and lo <= t2 <= hi:
        return np.array([u1, u2]), False
    c = e1x * e2x + e1y * e2y  # H = [[1, c], [c, 1]] (unit columns)
    best, b1, b2 = math.inf, 0.0, 0.0
    for s1, s2 in _candidates(t1, t2, c, lo, hi):
        d1, d2 = s1 - t1, s2 - t2
        cost = d1 * d1 + 2.0 * c * d1 * d2 + d2 * d2
        if cost < best:
            best, b1, b2 = cost, s1, s2
    return np.array([b1 * e1x + b2 * e2x, b1 * e1y + b2 * e2y]), True


def _candidates(t1, t2, c, lo, hi):
    """Feasible boundary points that can be optimal: edge minimisers inside their edge,
    then the four corners (order fixed: the C code enumerates the same)."""
    for b in (lo, hi):  # T1 = b, T2 free
        s2 = t2 - c * (b - t1)
        if lo <= s2 <= hi:
            yield b, s2
    for b in (lo, hi):  # T2 = b, T1 free
        s1 = t1 - c * (b - t2)
        if lo <= s1 <= hi:
            yield s1, b
    for s1 in (lo, hi):
        for s2 in (lo, hi):
            yield s1, s2
