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

The C library (csrc/crane_cables.c, ``crane_project_input``, used by the C loop) does
the same arithmetic in the same order; tests/test_tension.py checks both against
SciPy's bounded least squares.

**The winch torque limit** (``loop.torque_limit``, with the tension projection): motor i
must give ``tau_i = r_d T_i - (I_i / r_d) Lddot_i`` (``cables.winch_torques``), and the
cable's acceleration follows the cart's, ``Lddot_i = c_i - e_i' a``, ``c_i = (|v|^2 -
(e_i' v)^2) / L_i``, which the model makes affine in the input: ``a = a0 + G u`` (rows
x2', x4' of ``f(x) + g(x) u`` at the estimate). So in the tensions ``tau = N T + tau0``,

    N = r_d I + diag(I_i / r_d) E' G E,    tau0 = diag(I_i / r_d) (E' a0 - c),

and ``|tau_i| <= r_d hi`` (the static rated torque ``r_d T_max``, less the projection
margin's share) are four more half-planes. The feasible tensions are then a convex
polygon; the closest input in it is the minimiser on one of its eight lines or one of
their intersections, found by enumeration (:func:`_polygon_candidates`; in C the same).
Where the tension-only projection already meets the torque limit it is kept (it is then
also the optimum over the smaller set). Where no tension in the band meets the torque limit
(the model's cart acceleration needs more torque than the winch has) the tension
projection is applied and the sample counted as ``torque_infeasible`` (so too where the
model's prediction overflows, at estimates far outside any motion). The limit is
the model's prediction at the estimate: with the plant off the model the torque it
really takes differs (tests/test_tension.py measures both).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from . import model
from .errors import WorkspaceError
from .model import NX

#: |det E| below this: the cables are (nearly) aligned and E^-1 does not exist
SINGULAR_DET = 1e-9
#: relative slack of the polygon's feasibility test (a candidate on a line meets that
#: line's own constraint only to round-off)
POLYGON_TOL = 1e-12
#: bits of :meth:`TensionProjection.at_state`'s ``what`` (the C loop's flags 8, 128, 256)
PROJECTED, TORQUE_LIMITED, TORQUE_INFEASIBLE = 1, 2, 4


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

    def __init__(self, geom, margin: float = 0.0, *, torque_limit: bool = False):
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
        if not isinstance(torque_limit, bool):
            raise ValueError(f"torque_limit must be True or False; got {torque_limit!r}")
        self.torque_limit = torque_limit
        self._accel = None  # _CartAcceleration, made at the first torque-limited sample
        #: (r_d, I_a, I_b): the drums of the winch torque limit
        self.drum = (float(geom.drum_radius), float(geom.I_a), float(geom.I_b))
        #: (r_d, I_a / r_d, I_b / r_d, tau_max = r_d hi) of the winch torque limit
        self.winch = (self.drum[0], self.drum[1] / self.drum[0], self.drum[2] / self.drum[0],
                      self.drum[0] * self.hi)

    def __call__(self, x_R: float, y_R: float, u) -> tuple[np.ndarray, bool]:
        """(v (2,), projected): v = u if its tensions are in [lo, hi], else v*.

        Raises
        ------
        WorkspaceError
            If the cart is on the line through the motors (no tension map).
        """
        return project(x_R, y_R, float(u[0]), float(u[1]), self.motors, self.lo, self.hi)

    def at_state(self, x_hat, u, p) -> tuple[np.ndarray, int]:
        """(v, what) at the estimate ``x_hat`` (6,) with the model ``p`` = [M, m, L3, g]
        (the controller's, for the torque limit's cart acceleration): ``what`` is 0 (u
        kept), PROJECTED (u moved), or PROJECTED | TORQUE_LIMITED (a torque limit is
        active at v), or TORQUE_INFEASIBLE (no tension in the band meets the torque
        limit: v is the tension projection, with PROJECTED, or u itself if inside the
        band).

        Raises
        ------
        WorkspaceError
            If the cart is on the line through the motors (no tension map).
        ValueError
            If values far outside any crane's make the arithmetic overflow (the C
            library's CRANE_BAD_INPUT).
        """
        v, moved = self(float(x_hat[0]), float(x_hat[2]), u)
        if not self.torque_limit:
            out = v, PROJECTED if moved else 0
        else:
            if self._accel is None:
                self._accel = _CartAcceleration()
            a0, G = self._accel(x_hat, p)
            out = project_torque(x_hat, float(u[0]), float(u[1]), self.motors, self.lo,
                                 self.hi, self.winch, a0, G, v, moved)
        if not (math.isfinite(out[0][0]) and math.isfinite(out[0][1])):
            raise ValueError(f"cable projection: the arithmetic overflowed at x_hat = "
                             f"{np.asarray(x_hat).tolist()}, u = {np.asarray(u).tolist()} "
                             "(values far outside any crane's)")
        return out


class _CartAcceleration:
    """The cart acceleration's affine map ``a = a0 + G u`` at a state: rows x2', x4' of the
    generated ``f`` and ``g`` in one CasADi call on preallocated buffers (the two
    generated functions called one by one from Python cost ~0.2 ms a sample)."""

    def __init__(self):
        x, p = ca.SX.sym("x", NX), ca.SX.sym("p", 4)
        f, g = model.function("f")(x, p), model.function("g")(x, p)
        fn = ca.Function("cart_acceleration", [x, p],
                         [ca.vertcat(f[1], f[3], g[1, 0], g[1, 1], g[3, 0], g[3, 1])])
        self.x, self.p, self.out = np.zeros(NX), np.zeros(4), np.zeros(6)
        self._buf, self._trigger = model.bind_buffer(fn.expand(), (self.x, self.p),
                                                     (self.out,))

    def __call__(self, x_hat, p) -> tuple:
        """((a0_x, a0_y), (G11, G12, G21, G22)) at the state x_hat with the model p."""
        self.x[:] = x_hat
        self.p[:] = p
        self._trigger()
        o = self.out.tolist()
        return (o[0], o[1]), (o[2], o[3], o[4], o[5])


class ProjectsInput:
    """A controller's tension projection (mixin): ``set_tension_projection`` and
    ``project_input``, the same for the H-infinity backends and the baselines, so that
    ``loop.tension_projection`` treats every controller alike.

    The class needs a ``projected`` list (the samples k where the projection changed u),
    its model ``p`` = [M, m, L3, g] (the torque limit's cart acceleration) and a
    ``stats`` dict, set in its ``__init__``, or its own ``_count(key)``.
    """

    projection = None  # TensionProjection or None (off)

    def _count(self, key: str) -> None:
        self.stats[key] = self.stats.get(key, 0) + 1

    def set_tension_projection(self, projection) -> None:
        """Apply the closest cable-feasible input (``TensionProjection``, called as
        ``projection.at_state(x_hat, u, self.p) -> (v, what)``) wherever the
        controller's tensions leave its band (or, with its ``torque_limit``, the winch
        torques their limit); None: off. The samples where u changed are in
        ``projected`` and counted in ``stats["tension_projected"]``; those where a
        torque limit shaped v in ``torque_limited`` (``stats["torque_limited"]``), and
        those where no tension in the band met it in ``torque_infeasible``
        (``stats["torque_infeasible"]``). The loop then linearises at, and the filter
        predicts with, the applied (projected) input: the offset-free estimate sees the
        input the crane got, so it does not wind up.
        """
        self.projection = projection
        self.torque_limited, self.torque_infeasible = [], []

    def project_input(self, x_hat, u, k: int) -> np.ndarray:
        """u, or its projection at the cart position of ``x_hat`` (counted) when a
        projection is set and u's tensions leave the band."""
        if self.projection is None:
            return u
        v, what = self.projection.at_state(x_hat, u, self.p)
        if what & PROJECTED:
            self.projected.append(k)
            self._count("tension_projected")
        if what & TORQUE_LIMITED:
            self.torque_limited.append(k)
            self._count("torque_limited")
        if what & TORQUE_INFEASIBLE:
            self.torque_infeasible.append(k)
            self._count("torque_infeasible")
        return v


def project(x_R, y_R, u1, u2, motors, lo, hi) -> tuple[np.ndarray, bool]:
    """The projection of :class:`TensionProjection` on plain floats (one sample)."""
    e1x, e1y, e2x, e2y, _, _ = _unit_vectors(x_R, y_R, motors)
    det = e1x * e2y - e1y * e2x
    if not abs(det) >= SINGULAR_DET:
        raise WorkspaceError(f"tension projection: the cart ({x_R:.6g}, {y_R:.6g}) is on the "
                             "line through the motors (the cable directions are aligned)")
    t1 = (u1 * e2y - u2 * e2x) / det
    t2 = (e1x * u2 - e1y * u1) / det
    if lo <= t1 <= hi and lo <= t2 <= hi:
        return np.array([u1, u2]), False
    c = e1x * e2x + e1y * e2y  # H = [[1, c], [c, 1]] (unit columns)
    b1, b2 = _nearest(_candidates(t1, t2, c, lo, hi), t1, t2, c)
    return np.array([b1 * e1x + b2 * e2x, b1 * e1y + b2 * e2y]), True


def _nearest(candidates, t1, t2, c):
    """The candidate (s1, s2) nearest to (t1, t2) in the metric H = [[1, c], [c, 1]], the
    first of equals; None without candidates. The first one is kept whatever its cost:
    for |u| beyond ~1e150 N every cost overflows to inf, and a feasible input is still
    returned (the first of the enumeration, not necessarily the nearest)."""
    best, out = math.inf, None
    for s1, s2 in candidates:
        d1, d2 = s1 - t1, s2 - t2
        cost = d1 * d1 + 2.0 * c * d1 * d2 + d2 * d2
        if out is None or cost < best:
            best, out = cost, (s1, s2)
    return out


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


def _unit_vectors(x_R, y_R, motors):
    """(e1x, e1y, e2x, e2y, L1, L2): the unit vectors cart -> motor and the lengths.

    Raises
    ------
    WorkspaceError
        If the cart is on a motor.
    """
    xa, ya, xb, yb = motors
    dx1, dy1 = xa - x_R, ya - y_R
    dx2, dy2 = xb - x_R, yb - y_R
    L1, L2 = math.sqrt(dx1 * dx1 + dy1 * dy1), math.sqrt(dx2 * dx2 + dy2 * dy2)
    if L1 == 0.0 or L2 == 0.0:
        raise WorkspaceError(f"tension projection: the cart ({x_R:.6g}, {y_R:.6g}) is on a "
                             "motor")
    return dx1 / L1, dy1 / L1, dx2 / L2, dy2 / L2, L1, L2


def torque_map(units, x_hat, winch, a0, G) -> tuple:
    """(N11, N12, N21, N22, tau01, tau02): the winch torques ``tau = N T + tau0`` as a
    function of the tensions T at the estimate (module docstring); ``units`` = the
    :func:`_unit_vectors` of its cart, ``winch`` = (r_d, I_a / r_d, I_b / r_d, tau_max),
    ``a0`` = (x2', x4') of f, ``G`` = rows x2', x4' of g as (G11, G12, G21, G22)."""
    e1x, e1y, e2x, e2y, L1, L2 = units
    vx, vy = float(x_hat[1]), float(x_hat[3])
    vv = vx * vx + vy * vy
    ev1, ev2 = e1x * vx + e1y * vy, e2x * vx + e2y * vy
    c1, c2 = (vv - ev1 * ev1) / L1, (vv - ev2 * ev2) / L2
    r, k1, k2 = winch[0], winch[1], winch[2]
    G11, G12, G21, G22 = G
    # G E: the cart acceleration per newton of each tension
    ge11, ge12 = G11 * e1x + G12 * e1y, G11 * e2x + G12 * e2y
    ge21, ge22 = G21 * e1x + G22 * e1y, G21 * e2x + G22 * e2y
    N11 = r + k1 * (e1x * ge11 + e1y * ge21)
    N12 = k1 * (e1x * ge12 + e1y * ge22)
    N21 = k2 * (e2x * ge11 + e2y * ge21)
    N22 = r + k2 * (e2x * ge12 + e2y * ge22)
    t01 = k1 * (e1x * a0[0] + e1y * a0[1] - c1)
    t02 = k2 * (e2x * a0[0] + e2y * a0[1] - c2)
    return N11, N12, N21, N22, t01, t02


def _half_planes(lo, hi, tmax, N11, N12, N21, N22, t01, t02) -> tuple:
    """The feasible tensions as a_j' T <= b_j: the band, then the torque limits."""
    return ((-1.0, 0.0, -lo), (1.0, 0.0, hi), (0.0, -1.0, -lo), (0.0, 1.0, hi),
            (N11, N12, tmax - t01), (-N11, -N12, tmax + t01),
            (N21, N22, tmax - t02), (-N21, -N22, tmax + t02))


def _feasible(s1, s2, planes) -> bool:
    for a1, a2, b in planes:
        lhs = a1 * s1 + a2 * s2
        if lhs - b > POLYGON_TOL * (abs(b) + abs(a1 * s1) + abs(a2 * s2)):
            return False
    return True


def _polygon_candidates(t1, t2, c, planes):
    """Feasible points that can be optimal: the minimiser on each line (in the metric
    H = [[1, c], [c, 1]]: ``T = T0 + w (b - a' T0) / (a' H^-1 a (1 - c^2))``, ``w = (a1 -
    c a2, a2 - c a1)``), then each intersection of two lines (order fixed: the C code
    enumerates the same)."""
    for a1, a2, b in planes:
        w1, w2 = a1 - c * a2, a2 - c * a1
        den = a1 * w1 + a2 * w2
        if not den > 0.0:
            continue  # a zero row of N: no line
        step = (b - (a1 * t1 + a2 * t2)) / den
        s1, s2 = t1 + w1 * step, t2 + w2 * step
        if _feasible(s1, s2, planes):
            yield s1, s2
    n = len(planes)
    for i in range(n):
        a1, a2, b = planes[i]
        for j in range(i + 1, n):
            d1, d2, e = planes[j]
            det = a1 * d2 - a2 * d1
            if not abs(det) > 1e-12 * (abs(a1) + abs(a2)) * (abs(d1) + abs(d2)):
                continue  # parallel lines
            s1, s2 = (b * d2 - a2 * e) / det, (a1 * e - b * d1) / det
            if _feasible(s1, s2, planes):
                yield s1, s2


def project_torque(x_hat, u1, u2, motors, lo, hi, winch, a0, G, v, moved):
    """:meth:`TensionProjection.at_state` with the torque limit on plain floats; ``v``,
    ``moved``: the tension-only projection of (u1, u2) (:func:`project`)."""
    units = _unit_vectors(float(x_hat[0]), float(x_hat[2]), motors)
    e1x, e1y, e2x, e2y = units[:4]
    det = e1x * e2y - e1y * e2x  # nonzero: project() checked it
    N11, N12, N21, N22, t01, t02 = torque_map(units, x_hat, winch, a0, G)
    if not all(map(math.isfinite, (N11, N12, N21, N22, t01, t02))):
        # an estimate so far out that the model's prediction overflows: no torque to
        # limit by (reported as infeasible; v stays the tension projection)
        return v, (PROJECTED if moved else 0) | TORQUE_INFEASIBLE
    tmax = winch[3]
    planes = _half_planes(lo, hi, tmax, N11, N12, N21, N22, t01, t02)
    vt1 = (float(v[0]) * e2y - float(v[1]) * e2x) / det  # the tensions of v
    vt2 = (e1x * float(v[1]) - e1y * float(v[0])) / det
    tau1, tau2 = N11 * vt1 + N12 * vt2 + t01, N21 * vt1 + N22 * vt2 + t02
    if abs(tau1) <= tmax and abs(tau2) <= tmax:
        return v, PROJECTED if moved else 0
    t1 = (u1 * e2y - u2 * e2x) / det
    t2 = (e1x * u2 - e1y * u1) / det
    c = e1x * e2x + e1y * e2y
    best = _nearest(_polygon_candidates(t1, t2, c, planes), t1, t2, c)
    if best is None:  # no tension in the band meets the torque limit
        return v, (PROJECTED if moved else 0) | TORQUE_INFEASIBLE
    b1, b2 = best
    return (np.array([b1 * e1x + b2 * e2x, b1 * e1y + b2 * e2y]),
            PROJECTED | TORQUE_LIMITED)
