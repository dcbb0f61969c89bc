"""References: setpoints and flatness-based anti-sway transfers with feedforward.

A reference is anything with ``at(t) -> (x_d (6,), u_d (2,))``.

The flat output is the payload position ``(x_p, y_p)`` (see ``derive/flatness.py``;
the paper's Section 2.2 choice, the cart position with
``theta = atan(ydot_R / xdot_R)``, is wrong). At rest with ``theta = 0`` it is
``(x_R, y_R - L3)``. :class:`FlatTransfer` moves it along the straight line
from start to end with the degree-9 rest-to-rest polynomial

    s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9,

whose derivatives of orders 1..4 vanish at tau = 0 and tau = 1, so the state
(needs order 3) and the feedforward input (needs order 4) are continuous and
start and end at rest: no residual swing (in the nominal model).

:class:`CartPolynomialTransfer` is the *naive* comparison baseline: the same
polynomial applied to the cart position, ``theta_d = 0`` and
``u_d = (M + m) a_cart + [0, (M + m) g]``, ignoring the payload. Applied open
loop it leaves the payload swinging; the flat transfer does not (measured in
``tests/test_refs.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Protocol

import casadi as ca
import numpy as np

from . import model
from .errors import CraneError, WorkspaceError
from .model import Params

ORDER = 4  # highest flat-output derivative the input needs

# s(tau) = sum_k c_k tau^k, the degree-9 rest-to-rest polynomial.
_S_COEFFS = np.zeros(10)
_S_COEFFS[5:] = [126.0, -420.0, 540.0, -315.0, 70.0]


class Reference(Protocol):
    """Anything that gives the desired state and feedforward input at time t."""

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:  # (x_d (6,), u_d (2,))
        ...


class TransferTooShortError(CraneError):
    """A transfer time T violates an input limit. Attributes: ``T``, ``limit``
    (which limit), ``t`` (first violating time) and ``min_T`` (smallest feasible
    T found by bisection, or None)."""

    def __init__(self, message, *, T=None, limit=None, t=None, min_T=None):
        super().__init__(message)
        self.T = T
        self.limit = limit
        self.t = t
        self.min_T = min_T


def rest_to_rest(tau, order: int = ORDER) -> np.ndarray:
    """The rest-to-rest polynomial and its tau-derivatives.

    Parameters
    ----------
    tau : float or (N,) array_like
        Normalised time; clipped to [0, 1] (constant outside).
    order : int
        Highest derivative returned.

    Returns
    -------
    (order + 1,) or (order + 1, N) array
        Row k is ``d^k s / d tau^k``; derivatives are 0 outside (0, 1).
    """
    tau = np.asarray(tau, dtype=float)
    tc = np.clip(tau, 0.0, 1.0)
    inside = (tau > 0.0) & (tau < 1.0)
    c = np.polynomial.Polynomial(_S_COEFFS)
    out = [c(tc)]
    for _ in range(order):
        c = c.deriv()
        out.append(np.where(inside, c(tc), 0.0))
    return np.array(out)


def _params(params) -> Params:
    if not isinstance(params, Params):
        raise ValueError(f"params must be a crane_ctrl.model.Params; got {type(params).__name__}")
    return params


def _point(value, name) -> np.ndarray:
    return model.as_vector(value, 2, name)


@lru_cache(maxsize=1)
def _generated_jet_transposed() -> bool:
    """Which layout the generated ``flat_state`` really reads.

    The documented layout is Y (2, 5), row 0 = x_p jet. A generator that
    flattens SymPy's jet column-major but the CasADi input row-major reads
    ``Y.T.reshape(2, 5)`` instead. Probe once with a pure x_p velocity: in the
    documented layout it is the cart's x velocity (state[1]).
    """
    Y = np.zeros((2, 5))
    Y[0, 1] = 1.0
    xs = np.asarray(model.function("flat_state")(Y, Params().vector())).ravel()
    if abs(xs[1] - 1.0) < 1e-12 and abs(xs[2] - Params().L3) < 1e-12:
        return False
    return True


def _to_generated(Y: np.ndarray) -> np.ndarray:
    """Documented jet (2, 5) -> what the generated Function reads."""
    return Y.T.reshape(2, 5) if _generated_jet_transposed() else Y


@lru_cache(maxsize=None)
def _mapped(name: str, n: int) -> ca.Function:
    return model.function(name).map(n)


def flat_batch(Ys, params: Params):
    """Flat maps on many jets at once.

    Parameters
    ----------
    Ys : (N, 2, 5) array_like
        Jets in the documented layout (row 0 x_p, row 1 y_p; column k = order k).

    Returns
    -------
    X : (N, 6), U : (N, 2)
    """
    Ys = np.asarray(Ys, dtype=float)
    if Ys.ndim != 3 or Ys.shape[1:] != (2, 5):
        raise ValueError(f"Ys must have shape (N, 2, 5); got {Ys.shape}")
    n = Ys.shape[0]
    G = np.array([_to_generated(Y) for Y in Ys])  # (N, 2, 5)
    # Horizontal concatenation of N 2x5 blocks, as Function.map expects.
    H = np.concatenate(list(G), axis=1) if n else np.zeros((2, 0))
    P = np.tile(params.vector()[:, None], (1, n))
    X = np.asarray(_mapped("flat_state", n)(H, P)).T
    U = np.asarray(_mapped("flat_input", n)(H, P)).T
    return X.reshape(n, 6), U.reshape(n, 2)


@dataclass(frozen=True)
class Setpoint:
    """Constant target: ``x_d = [x_R, 0, y_R, 0, 0, 0]``, ``u_d = [0, (M + m) g]``."""

    x_R: float
    y_R: float
    params: Params

    def __post_init__(self):
        x = _point([self.x_R, self.y_R], "setpoint (x_R, y_R)")
        object.__setattr__(self, "x_R", float(x[0]))
        object.__setattr__(self, "y_R", float(x[1]))
        _params(self.params)
        # built once: at() is called every sample of a closed loop
        x_d = np.array([self.x_R, 0.0, self.y_R, 0.0, 0.0, 0.0])
        object.__setattr__(self, "_x_d", x_d)
        object.__setattr__(self, "_u_d", model.holding_input(x_d, self.params))

    def at(self, t: float):
        """(x_d (6,), u_d (2,)), the same for every t (fresh copies)."""
        return self._x_d.copy(), self._u_d.copy()


@dataclass(frozen=True, eq=False)  # array fields: identity equality
class FlatTransfer:
    """Rest-to-rest anti-sway transfer of the cart from ``start`` to ``end``.

    The payload (flat output) follows ``p(t) = p0 + (p1 - p0) s((t - t0) / T)``
    with ``p = cart - (0, L3)`` at rest; ``x_d``, ``u_d`` come from the generated
    flat maps. Build it with :func:`flat_transfer` (which checks the limits).

    Attributes
    ----------
    start, end : (2,) arrays, cart rest positions (m)
    T : float, duration (s); t0 : float, start time (s); params : Params
    """

    start: np.ndarray
    end: np.ndarray
    T: float
    params: Params
    t0: float = 0.0
    _p0: np.ndarray = field(init=False, repr=False, compare=False)
    _dp: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        _params(self.params)
        s, e = _point(self.start, "start"), _point(self.end, "end")
        T, t0 = float(self.T), float(self.t0)
        if not (np.isfinite(T) and T > 0):
            raise ValueError(f"T must be a finite positive duration; got {self.T!r}")
        if not np.isfinite(t0):
            raise ValueError(f"t0 must be finite; got {self.t0!r}")
        object.__setattr__(self, "start", s)
        object.__setattr__(self, "end", e)
        object.__setattr__(self, "T", T)
        object.__setattr__(self, "t0", t0)
        p0 = s - np.array([0.0, self.params.L3])
        object.__setattr__(self, "_p0", p0)
        object.__setattr__(self, "_dp", e - s)

    @property
    def t_end(self) -> float:
        return self.t0 + self.T

    def payload_jet(self, t: float) -> np.ndarray:
        """Flat-output jet at t: (2, 5); row 0 ``x_p``, row 1 ``y_p``, column k = order k."""
        return self._jets(np.array([float(t)]))[0]

    def _jets(self, t: np.ndarray) -> np.ndarray:
        S = rest_to_rest((t - self.t0) / self.T)  # (5, N)
        scale = self.T ** -np.arange(ORDER + 1.0)
        Y = self._dp[None, :, None] * (S * scale[:, None]).T[:, None, :]  # (N, 2, 5)
        Y[:, :, 0] += self._p0
        return Y

    def at(self, t: float):
        """(x_d (6,), u_d (2,)) at time t; the start/end rest state outside [t0, t0 + T]."""
        Y = self.payload_jet(t)
        return model.flat_state(_to_generated(Y), self.params), model.flat_input(
            _to_generated(Y), self.params)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised :meth:`at`: t (N,) -> (X_d (N, 6), U_d (N, 2))."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return flat_batch(self._jets(t), self.params)


@dataclass(frozen=True, eq=False)  # array fields: identity equality
class CartPolynomialTransfer:
    """NAIVE baseline (for comparison only): rest-to-rest polynomial in the cart position.

    ``x_d`` = cart on the polynomial, ``theta_d = thetadot_d = 0``;
    ``u_d = (M + m) a_cart + [0, (M + m) g]``. The payload's reaction is ignored,
    so open loop the payload swings after arrival.
    """

    start: np.ndarray
    end: np.ndarray
    T: float
    params: Params
    t0: float = 0.0

    def __post_init__(self):
        _params(self.params)
        object.__setattr__(self, "start", _point(self.start, "start"))
        object.__setattr__(self, "end", _point(self.end, "end"))
        if not (np.isfinite(float(self.T)) and float(self.T) > 0):
            raise ValueError(f"T must be a finite positive duration; got {self.T!r}")
        object.__setattr__(self, "T", float(self.T))
        object.__setattr__(self, "t0", float(self.t0))

    def at(self, t: float):
        S = rest_to_rest((float(t) - self.t0) / self.T, order=2)
        d = self.end - self.start
        pos = self.start + d * S[0]
        vel = d * S[1] / self.T
        acc = d * S[2] / self.T**2
        p = self.params
        x_d = np.array([pos[0], vel[0], pos[1], vel[1], 0.0, 0.0])
        u_d = (p.M + p.m) * acc + np.array([0.0, (p.M + p.m) * p.g])
        return x_d, u_d


def _limit_check(ref: FlatTransfer, u_max, cables, n_grid):
    """First violation on the grid as (limit description, t) or None."""
    t = ref.t0 + ref.T * np.linspace(0.0, 1.0, n_grid)
    Y = ref._jets(t)
    # The flat maps need the link in tension: ypdd + g > 0 (payload not thrown).
    sag = Y[:, 1, 2] + ref.params.g
    if np.any(sag <= 0):
        k = int(np.argmax(sag <= 0))
        return "link tension (payload vertical acceleration > -g)", t[k]
    X, U = flat_batch(Y, ref.params)
    if u_max is not None:
        over = np.abs(U) > u_max
        if np.any(over):
            k, i = np.argwhere(over)[0]
            return f"|u_{i + 1}| <= u_max = {u_max[i]:.4g} N (reached {abs(U[k, i]):.4g} N)", t[k]
    if cables is not None:
        from .cables import tensions

        try:
            T1, T2 = tensions(X[:, 0], X[:, 2], U, cables)
        except WorkspaceError as exc:
            return f"cable geometry ({exc})", t[0]
        Tc = np.column_stack([T1, T2])
        for k in range(t.size):
            for c in range(2):
                if Tc[k, c] < cables.T_min:
                    return (f"cable {c + 1} tension >= T_min = {cables.T_min:.4g} N "
                            f"(slack: {Tc[k, c]:.4g} N)"), t[k]
                if Tc[k, c] > cables.T_max:
                    return (f"cable {c + 1} tension <= T_max = {cables.T_max:.4g} N "
                            f"(reached {Tc[k, c]:.4g} N)"), t[k]
    return None


def flat_transfer(start, end, T, params: Params, *, t0: float = 0.0, cables=None,
                  u_max=None, n_grid: int = 2001) -> FlatTransfer:
    """Build a :class:`FlatTransfer`, refusing T too short for the input limits.

    Parameters
    ----------
    start, end : (2,) array_like
        Cart rest positions ``(x_R, y_R)`` (m).
    T : float
        Transfer time (s), > 0.
    params : Params
    t0 : float
        Start time (s).
    cables : CableGeometry, optional
        If given: start and end must be in the static workspace, and the
        tensions of ``u_d`` must satisfy ``T_min <= T_i <= T_max`` along the transfer.
    u_max : float or (2,) array_like, optional
        Bound on ``|u_i|`` (N).
    n_grid : int
        Number of grid points over [t0, t0 + T] for the checks.

    Raises
    ------
    TransferTooShortError (a ValueError)
        Naming T and the violated limit, with the smallest feasible T found by
        bisection (``min_T``).
    WorkspaceError
        If start or end is outside the cable workspace (no T helps).
    """
    params = _params(params)
    if u_max is not None:
        u_max = np.broadcast_to(np.asarray(u_max, dtype=float), (2,)).copy()
        if not np.all(np.isfinite(u_max)) or np.any(u_max <= 0):
            raise ValueError(f"u_max must be finite and positive; got {u_max.tolist()}")
    if isinstance(n_grid, bool) or not isinstance(n_grid, int) or n_grid < 2:
        raise ValueError(f"n_grid must be an int >= 2; got {n_grid!r}")
    ref = FlatTransfer(start, end, T, params, t0=t0)
    if cables is not None:
        from .cables import check_point

        check_point(*ref.start, params, cables, what="transfer start")
        check_point(*ref.end, params, cables, what="transfer end")
    bad = _limit_check(ref, u_max, cables, n_grid)
    if bad is None:
        return ref
    limit, t_bad = bad
    min_T = _min_feasible_T(ref, u_max, cables, n_grid)
    hint = (f"; the smallest feasible T found is about {min_T:.4g} s" if min_T is not None
            else "; no T up to 1000 s is feasible")
    raise TransferTooShortError(
        f"transfer time T = {ref.T:.4g} s is too short: violates {limit} "
        f"at t = {t_bad:.4g} s{hint}",
        T=ref.T, limit=limit, t=t_bad, min_T=min_T,
    )


def _min_feasible_T(ref: FlatTransfer, u_max, cables, n_grid, rel_tol=1e-3):
    """Bisection for the smallest feasible T (assumes feasibility is monotone in T)."""
    def ok(T):
        r = FlatTransfer(ref.start, ref.end, T, ref.params, t0=ref.t0)
        return _limit_check(r, u_max, cables, min(n_grid, 1001)) is None

    lo, hi = ref.T, ref.T
    while not ok(hi):
        lo, hi = hi, 2.0 * hi
        if hi > 1000.0:
            return None
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi
