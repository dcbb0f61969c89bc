"""The cable layer: lengths, tensions, workspace, winch torques (paper Eq 1, Fig 1).

The cart at ``(x_R, y_R)`` hangs from two massless inelastic cables wound on
drums at the motors ``A = (x_a, y_a)`` (left) and ``B = (x_b, y_b)`` (right).
The model's input ``u = [F1, F2]`` is the net cable force on the cart, so the
cable tensions ``T1, T2`` solve the 2x2 system

    u = T1 e1 + T2 e2,    e_i = (motor_i - cart) / L_i   (unit vector cart -> motor i)

Cables can only pull: a state/input pair is feasible when
``T_min <= T_i <= T_max`` for both cables. The *static workspace* is the set
of cart positions below the motor line whose gravity-holding tensions
(``u = [0, (M + m) g]``) are feasible.

Winch sign convention: the drum angle ``phi_i`` is positive when the drum winds
the cable in, so ``omega_i = -Ldot_i / r_d``; a positive motor torque winds the
cable in (pulls). The drum balance ``I_i omega_i' = tau_i - r_d T_i`` gives

    tau_i = r_d T_i - (I_i / r_d) Lddot_i,

i.e. a static cable needs ``tau_i = r_d T_i``, and accelerating the winding-in
(``Lddot_i < 0``) needs extra torque. Mechanical power delivered by motor i is
``tau_i omega_i`` (positive: motor drives, negative: motor brakes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .errors import WorkspaceError
from .model import NX, Params, xdot_rows

# |det [e1 e2]| below this: cables (anti)parallel, tensions undefined.
_SINGULAR_TOL = 1e-9


@dataclass(frozen=True)
class CableGeometry:
    """Motor positions, tension limits and drum data of the two-cable crane.

    Defaults: motors at (-2, 3) and (2, 3) (the motor line at height h = 3 m),
    tensions in [0.5, 100] N, drums of radius 0.05 m and inertia 0.01 kg m^2.

    Raises
    ------
    ValueError
        Naming the field, for a non-finite value, ``T_max <= T_min``,
        ``T_min < 0``, ``drum_radius <= 0``, a negative inertia, or coincident motors.
    """

    x_a: float = -2.0
    y_a: float = 3.0
    x_b: float = 2.0
    y_b: float = 3.0
    T_min: float = 0.5
    T_max: float = 100.0
    drum_radius: float = 0.05
    I_a: float = 0.01
    I_b: float = 0.01

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            try:
                v = float(value)
                ok = math.isfinite(v)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"CableGeometry.{f.name} must be a finite number; got {value!r}")
            object.__setattr__(self, f.name, v)
        if self.T_min < 0:
            raise ValueError(
                f"CableGeometry.T_min must be >= 0 (cables only pull); got {self.T_min}"
            )
        if not self.T_max > self.T_min:
            raise ValueError(
                f"CableGeometry.T_max must exceed T_min = {self.T_min}; got {self.T_max}"
            )
        if self.drum_radius <= 0:
            raise ValueError(f"CableGeometry.drum_radius must be > 0; got {self.drum_radius}")
        for name in ("I_a", "I_b"):
            if getattr(self, name) < 0:
                raise ValueError(f"CableGeometry.{name} must be >= 0; got {getattr(self, name)}")
        if math.hypot(self.x_b - self.x_a, self.y_b - self.y_a) < 1e-9:
            raise ValueError(
                "CableGeometry motors must be distinct; got (x_a, y_a) = (x_b, y_b) = "
                f"({self.x_a}, {self.y_a})"
            )

    @property
    def motors(self) -> np.ndarray:
        """(2, 2) array: row i is the position of motor i (A then B)."""
        return np.array([[self.x_a, self.y_a], [self.x_b, self.y_b]])

    @property
    def inertias(self) -> np.ndarray:
        """Drum inertias (I_a, I_b) in kg m^2."""
        return np.array([self.I_a, self.I_b])

    def motor_line_height(self, x_R):
        """Height of the straight line through both motors at abscissa x_R (vectorised).

        For vertically aligned motors (x_a == x_b) the line is vertical and the
        height is undefined: returns +inf (no "below the line" constraint)."""
        x_R = np.asarray(x_R, dtype=float)
        if abs(self.x_b - self.x_a) < 1e-12:
            return np.full_like(x_R, np.inf)
        slope = (self.y_b - self.y_a) / (self.x_b - self.x_a)
        return self.y_a + slope * (x_R - self.x_a)


def _finite(name, value):
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    return arr


def _geom(geom):
    if geom is None:
        return CableGeometry()
    if not isinstance(geom, CableGeometry):
        raise ValueError(f"geom must be a CableGeometry; got {type(geom).__name__}")
    return geom


def cable_lengths(x_R, y_R, geom: CableGeometry | None = None):
    """Cable lengths (Eq 1): ``L_i = |motor_i - cart|``.

    Parameters
    ----------
    x_R, y_R : float or (N,) array_like
        Cart position (m); broadcast together.
    geom : CableGeometry

    Returns
    -------
    L1, L2 : float or (N,) arrays (m)
    """
    g = _geom(geom)
    x_R, y_R = _finite("x_R", x_R), _finite("y_R", y_R)
    L1 = np.hypot(g.x_a - x_R, g.y_a - y_R)
    L2 = np.hypot(g.x_b - x_R, g.y_b - y_R)
    return L1, L2


def _states(x, name="x"):
    X = _finite(name, x)
    if X.ndim not in (1, 2) or X.shape[-1] != NX:
        raise ValueError(f"{name} must have shape (6,) or (N, 6); got {X.shape}")
    return X


def cable_rates(x, geom: CableGeometry | None = None):
    """Cable length rates from the state: ``Ldot_i = (cart - motor_i) . v / L_i``.

    Parameters
    ----------
    x : (6,) or (N, 6) array_like
        State(s) ``[x_R, xdot_R, y_R, ydot_R, theta, thetadot]``.

    Returns
    -------
    L1dot, L2dot : float or (N,) arrays (m/s); positive means paying out.
    """
    g = _geom(geom)
    X = _states(x)
    xr, vx, yr, vy = X[..., 0], X[..., 1], X[..., 2], X[..., 3]
    L1, L2 = cable_lengths(xr, yr, g)
    _nonzero_lengths(L1, L2, xr, yr)
    L1dot = ((xr - g.x_a) * vx + (yr - g.y_a) * vy) / L1
    L2dot = ((xr - g.x_b) * vx + (yr - g.y_b) * vy) / L2
    return L1dot, L2dot


def cable_accelerations(x, a_cart, geom: CableGeometry | None = None):
    """Cable length accelerations from the state and the cart acceleration.

    With ``r_i = cart - motor_i``: ``Lddot_i = (|v|^2 + r_i . a) / L_i - (r_i . v)^2 / L_i^3``.

    Parameters
    ----------
    x : (6,) or (N, 6) array_like
    a_cart : (2,) or (N, 2) array_like
        Cart acceleration ``(xddot_R, yddot_R)`` (m/s^2).

    Returns
    -------
    L1ddot, L2ddot : float or (N,) arrays (m/s^2)
    """
    g = _geom(geom)
    X = _states(x)
    A = _finite("a_cart", a_cart)
    if A.shape != X.shape[:-1] + (2,):
        raise ValueError(f"a_cart must have shape {X.shape[:-1] + (2,)}; got {A.shape}")
    xr, vx, yr, vy = X[..., 0], X[..., 1], X[..., 2], X[..., 3]
    out = []
    for mx, my in g.motors:
        rx, ry = xr - mx, yr - my
        L = np.hypot(rx, ry)
        _nonzero_lengths(L, L, xr, yr)
        rv = rx * vx + ry * vy
        out.append((vx**2 + vy**2 + rx * A[..., 0] + ry * A[..., 1]) / L - rv**2 / L**3)
    return out[0], out[1]


def _nonzero_lengths(L1, L2, x_R, y_R):
    bad = (np.asarray(L1) < 1e-12) | (np.asarray(L2) < 1e-12)
    if np.any(bad):
        i = np.flatnonzero(np.atleast_1d(bad))[0]
        xs, ys = np.atleast_1d(x_R), np.atleast_1d(y_R)
        raise WorkspaceError(
            f"cart at ({float(xs[min(i, xs.size - 1)]):.6g}, "
            f"{float(ys[min(i, ys.size - 1)]):.6g}) is on a motor: cable direction undefined"
        )


def tensions(x_R, y_R, u, geom: CableGeometry | None = None):
    """Cable tensions producing the cart force ``u`` (2x2 solve, Cramer's rule).

    Solves ``u = T1 e1 + T2 e2`` with ``e_i`` the unit vector from the cart to motor i.

    Parameters
    ----------
    x_R, y_R : float or (N,) array_like
        Cart position (m).
    u : (2,) or (N, 2) array_like
        Force on the cart ``[F1, F2]`` (N).
    geom : CableGeometry

    Returns
    -------
    T1, T2 : float or (N,) arrays (N). Negative values mean the cable would
        have to push (infeasible); see :func:`tension_violations`.

    Raises
    ------
    WorkspaceError
        If the two cables are aligned (cart on the line through the motors, or
        on a motor), where the map is singular; the message names the point.
    """
    g = _geom(geom)
    x_R, y_R = _finite("x_R", x_R), _finite("y_R", y_R)
    U = _finite("u", u)
    if U.shape[-1:] != (2,):
        raise ValueError(f"u must have shape (2,) or (N, 2); got {U.shape}")
    x_R, y_R = np.broadcast_arrays(x_R, y_R)
    if U.shape[:-1] != x_R.shape:
        if U.ndim == 1:
            U = np.broadcast_to(U, x_R.shape + (2,))
        else:
            raise ValueError(f"u must have shape {x_R.shape + (2,)}; got {U.shape}")
    L1, L2 = cable_lengths(x_R, y_R, g)
    _nonzero_lengths(L1, L2, x_R, y_R)
    e1x, e1y = (g.x_a - x_R) / L1, (g.y_a - y_R) / L1
    e2x, e2y = (g.x_b - x_R) / L2, (g.y_b - y_R) / L2
    det = e1x * e2y - e1y * e2x
    bad = np.abs(det) < _SINGULAR_TOL
    if np.any(bad):
        i = np.flatnonzero(np.atleast_1d(bad))[0]
        px, py = np.atleast_1d(x_R)[i], np.atleast_1d(y_R)[i]
        raise WorkspaceError(
            f"cart at ({px:.6g}, {py:.6g}) is on the line through the motors: the cables are "
            f"aligned (|det [e1 e2]| = {abs(np.atleast_1d(det)[i]):.3g}) and the tensions "
            "are undefined"
        )
    ux, uy = U[..., 0], U[..., 1]
    T1 = (ux * e2y - uy * e2x) / det
    T2 = (e1x * uy - e1y * ux) / det
    if T1.ndim == 0:
        return float(T1), float(T2)
    return T1, T2


def tension_violations(t, T, geom: CableGeometry | None = None) -> list[dict]:
    """Every sample where a cable is slack (``T_i < T_min``) or over ``T_max``.

    Parameters
    ----------
    t : (N,) array_like
        Sample times (s).
    T : (N, 2) array_like
        Tensions ``[T1, T2]`` per sample (N).

    Returns
    -------
    list of dict
        One per violating (sample, cable), in time order, with keys ``t``,
        ``cable`` (1 or 2), ``tension`` and ``limit`` (``"slack"`` or ``"max"``).
    """
    g = _geom(geom)
    t = _finite("t", t)
    T = np.asarray(T, dtype=float)
    if t.ndim != 1 or T.shape != (t.size, 2):
        raise ValueError(f"t must be (N,) and T (N, 2); got t {t.shape}, T {T.shape}")
    if np.any(np.isnan(T)):
        raise ValueError("T must not contain NaN")
    out = []
    for k in range(t.size):
        for c in range(2):
            v = T[k, c]
            limit = "slack" if v < g.T_min else "max" if v > g.T_max else None
            if limit is not None:
                out.append({"t": float(t[k]), "cable": c + 1, "tension": float(v),
                            "limit": limit})
    return out


def _holding(params) -> np.ndarray:
    p = params if isinstance(params, Params) else Params(*np.asarray(params, dtype=float))
    return np.array([0.0, (p.M + p.m) * p.g])


def static_tensions(x_R, y_R, params: Params, geom: CableGeometry | None = None):
    """Tensions holding the crane at rest (theta = 0): ``u = [0, (M + m) g]``.

    Returns ``(T1, T2)`` like :func:`tensions`; raises WorkspaceError where it does.
    """
    return tensions(x_R, y_R, _holding(params), geom)


def _point_reason(x_R, y_R, T1, T2, g, what) -> str:
    """'' if feasible, else a message naming the point and the violated limit."""
    pt = f"{what} (x_R, y_R) = ({x_R:.6g}, {y_R:.6g})"
    for i, Ti in ((1, T1), (2, T2)):
        if Ti < g.T_min:
            return (f"{pt} needs cable {i} tension {Ti:.4g} N < T_min = {g.T_min:.4g} N "
                    "(slack: cables can only pull)")
        if Ti > g.T_max:
            return f"{pt} needs cable {i} tension {Ti:.4g} N > T_max = {g.T_max:.4g} N"
    return ""


def in_workspace(x_R, y_R, params: Params, geom: CableGeometry | None = None):
    """Is the cart position statically wrench-feasible?

    Feasible means: strictly below the motor line, and the gravity-holding
    tensions satisfy ``T_min <= T_i <= T_max``.

    Returns
    -------
    (ok, reason) : (bool, str)
        ``reason`` is ``""`` when ``ok``, else names the point and the violated limit.
    """
    g = _geom(geom)
    x_R, y_R = float(_finite("x_R", x_R)), float(_finite("y_R", y_R))
    pt = f"(x_R, y_R) = ({x_R:.6g}, {y_R:.6g})"
    line = float(g.motor_line_height(x_R))
    if not y_R < line:
        return False, f"{pt} is not below the motor line (height {line:.6g} m there)"
    try:
        T1, T2 = static_tensions(x_R, y_R, params, g)
    except WorkspaceError as exc:
        return False, str(exc)
    reason = _point_reason(x_R, y_R, T1, T2, g, "point")
    return (reason == ""), reason


def check_point(x_R, y_R, params: Params, geom: CableGeometry | None = None, what="setpoint"):
    """Raise WorkspaceError naming ``what`` and the point if it is outside the workspace."""
    ok, reason = in_workspace(x_R, y_R, params, geom)
    if not ok:
        raise WorkspaceError(f"{what} outside the cable workspace: {reason}")


def check_trajectory(ref, t_grid, params: Params, geom: CableGeometry | None = None) -> dict:
    """Check a reference on a time grid: positions below the motor line, tensions of u_d in limits.

    Parameters
    ----------
    ref : Reference
        Anything with ``at(t) -> (x_d (6,), u_d (2,))``.
    t_grid : (N,) array_like
        Times to check (s).

    Returns
    -------
    dict
        ``T`` (N, 2) tensions, ``T_min_seen``, ``T_max_seen``.

    Raises
    ------
    WorkspaceError
        At the first bad sample, naming its time, the point, the cable and the limit.
    """
    g = _geom(geom)
    t_grid = _finite("t_grid", t_grid)
    if t_grid.ndim != 1 or t_grid.size == 0:
        raise ValueError(f"t_grid must be a non-empty 1-D array; got shape {t_grid.shape}")
    X = np.empty((t_grid.size, NX))
    U = np.empty((t_grid.size, 2))
    for k, tk in enumerate(t_grid):
        X[k], U[k] = ref.at(float(tk))
    xr, yr = X[:, 0], X[:, 2]
    below = yr < g.motor_line_height(xr)
    if not np.all(below):
        k = int(np.flatnonzero(~below)[0])
        raise WorkspaceError(
            f"trajectory at t = {t_grid[k]:.6g} s: (x_R, y_R) = ({xr[k]:.6g}, {yr[k]:.6g}) "
            "is not below the motor line"
        )
    T1, T2 = tensions(xr, yr, U, g)
    T = np.column_stack([T1, T2])
    for k in range(t_grid.size):
        reason = _point_reason(xr[k], yr[k], T[k, 0], T[k, 1], g,
                               f"trajectory at t = {t_grid[k]:.6g} s:")
        if reason:
            raise WorkspaceError(reason)
    return {"T": T, "T_min_seen": float(T.min()), "T_max_seen": float(T.max())}


def workspace_grid(params: Params, geom: CableGeometry | None, xs, ys) -> np.ndarray:
    """Static-workspace mask on a grid, for plotting.

    Parameters
    ----------
    xs : (nx,) array_like, ys : (ny,) array_like

    Returns
    -------
    (ny, nx) bool array
        ``mask[j, i]`` is True when ``(xs[i], ys[j])`` is in the workspace
        (``meshgrid(xs, ys)`` / ``imshow`` layout).
    """
    g = _geom(geom)
    xs, ys = _finite("xs", xs).ravel(), _finite("ys", ys).ravel()
    XX, YY = np.meshgrid(xs, ys)
    u = _holding(params)
    L1, L2 = cable_lengths(XX, YY, g)
    with np.errstate(divide="ignore", invalid="ignore"):
        e1x, e1y = (g.x_a - XX) / L1, (g.y_a - YY) / L1
        e2x, e2y = (g.x_b - XX) / L2, (g.y_b - YY) / L2
        det = e1x * e2y - e1y * e2x
        T1 = (u[0] * e2y - u[1] * e2x) / det
        T2 = (e1x * u[1] - e1y * u[0]) / det
    ok = (YY < g.motor_line_height(XX)) & (np.abs(det) >= _SINGULAR_TOL)
    ok &= (T1 >= g.T_min) & (T1 <= g.T_max) & (T2 >= g.T_min) & (T2 <= g.T_max)
    return ok & np.isfinite(T1) & np.isfinite(T2)


def winch_torques(x, a_cart, T, geom: CableGeometry | None = None) -> np.ndarray:
    """Motor torques ``tau_i = r_d T_i - (I_i / r_d) Lddot_i`` (positive winds the cable in).

    Parameters
    ----------
    x : (6,) or (N, 6) array_like
        State(s).
    a_cart : (2,) or (N, 2) array_like
        Cart acceleration (m/s^2).
    T : (2,) or (N, 2) array_like
        Cable tensions (N).

    Returns
    -------
    (2,) or (N, 2) array of torques (N m).
    """
    g = _geom(geom)
    L1dd, L2dd = cable_accelerations(x, a_cart, g)
    T = _finite("T", T)
    Ldd = np.stack([L1dd, L2dd], axis=-1)
    if T.shape != Ldd.shape:
        raise ValueError(f"T must have shape {Ldd.shape}; got {T.shape}")
    return g.drum_radius * T - (g.inertias / g.drum_radius) * Ldd


def winch_series(t, X, U, geom: CableGeometry | None = None, *,
                 params: Params | None = None) -> dict:
    """Cable and winch quantities along a simulated run.

    Parameters
    ----------
    t : (N,) array_like
        Sample times (s), increasing.
    X : (N, 6) array_like
        States.
    U : (N, 2) array_like
        Inputs (cart forces) applied from each sample.
    params : Params, optional
        If given, the cart accelerations come analytically from the model
        ``xdot(X[k], U[k])``; otherwise from ``np.gradient`` of the velocities
        (second-order finite differences).

    Returns
    -------
    dict
        ``L``, ``Ldot``, ``Lddot``, ``T``, ``tau``, ``omega`` (= -Ldot / r_d),
        ``power`` (= tau * omega), all (N, 2); ``energy`` (2,) (J, trapezoid
        integral of the power); ``peaks``: dict of ``tau_abs``, ``power_abs``,
        ``T_max``, ``T_min`` (each (2,)) and ``violations`` from
        :func:`tension_violations`.
    """
    g = _geom(geom)
    t = _finite("t", t)
    X = _states(X, "X")
    U = _finite("U", U)
    if t.ndim != 1 or t.size < 2 or X.shape != (t.size, NX) or U.shape != (t.size, 2):
        raise ValueError(
            f"need t (N,), X (N, 6), U (N, 2) with N >= 2; got {t.shape}, {X.shape}, {U.shape}"
        )
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if params is not None:
        A = xdot_rows(X, U, params)[:, [1, 3]]  # one CasADi call for all rows
    else:
        A = np.column_stack([np.gradient(X[:, 1], t), np.gradient(X[:, 3], t)])
    L = np.column_stack(cable_lengths(X[:, 0], X[:, 2], g))
    Ldot = np.column_stack(cable_rates(X, g))
    Lddot = np.column_stack(cable_accelerations(X, A, g))
    T = np.column_stack(tensions(X[:, 0], X[:, 2], U, g))
    tau = g.drum_radius * T - (g.inertias / g.drum_radius) * Lddot
    omega = -Ldot / g.drum_radius
    power = tau * omega
    energy = np.trapezoid(power, t, axis=0)
    peaks = {
        "tau_abs": np.abs(tau).max(axis=0),
        "power_abs": np.abs(power).max(axis=0),
        "T_max": T.max(axis=0),
        "T_min": T.min(axis=0),
    }
    return {"L": L, "Ldot": Ldot, "Lddot": Lddot, "T": T, "tau": tau, "omega": omega,
            "power": power, "energy": energy, "peaks": peaks,
            "violations": tension_violations(t, T, g)}
