"""Input shaping for the swing mode: the industry's anti-sway baseline (issue #20).

A shaper is a sequence of impulses ``(A_i, t_i)`` with ``sum A_i = 1``; a
command convolved with it leaves no residual vibration at the design
frequency. For an undamped mode of natural frequency ``omega``
(half period ``t_h = pi / omega``):

- ZV  (zero vibration):            A = [1/2, 1/2],       t = [0, t_h]
- ZVD (zero vibration and derivative): A = [1/4, 1/2, 1/4], t = [0, t_h, 2 t_h]

(Singer & Seering 1990; with damping ratio zeta, ``K = exp(-zeta pi /
sqrt(1 - zeta^2))`` and the damped half period.) ZVD's zero derivative makes
it robust to a frequency error: the standard answer to an uncertain rope length.

The swing mode of the payload hung from a cart that follows a prescribed
motion is the pendulum ``L3 theta'' + xdd_R cos(theta) + (ydd_R + g) sin(theta)
= 0`` (from the Lagrangian of ``derive/``, cart coordinates prescribed), with
``omega = sqrt(g / L3)`` at constant height.

:func:`residual_swing` integrates that pendulum for a prescribed cart motion
with a possibly wrong link length (``scipy.integrate.solve_ivp``, tight
tolerances) and returns the swing amplitude left after the move: the measure
used to compare a planned move with a ZVD-shaped one (``docs/planner.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .model import Params
from .refs import rest_to_rest


@dataclass(frozen=True)
class Shaper:
    """Impulse amplitudes (sum 1) and times (s, increasing, first 0)."""

    amplitudes: tuple
    times: tuple

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def shape(self, f, t, order: int = 0):
        """``sum_i A_i f(t - t_i)`` for a callable f(t, order) (vectorised in t)."""
        t = np.asarray(t, dtype=float)
        return sum(a * f(t - ti, order) for a, ti in zip(self.amplitudes, self.times))


def swing_frequency(params: Params) -> float:
    """Natural frequency ``sqrt(g / L3)`` (rad/s) of the swing with the cart at constant height."""
    if not isinstance(params, Params):
        raise ValueError(f"params must be a crane_ctrl.model.Params; got {type(params).__name__}")
    return math.sqrt(params.g / params.L3)


def _k_th(omega, zeta):
    if not (math.isfinite(omega) and omega > 0):
        raise ValueError(f"omega must be a finite positive frequency (rad/s); got {omega!r}")
    if not (math.isfinite(zeta) and 0 <= zeta < 1):
        raise ValueError(f"zeta must be in [0, 1); got {zeta!r}")
    K = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    t_h = math.pi / (omega * math.sqrt(1 - zeta**2))
    return K, t_h


def zv(omega: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration shaper for the mode (omega rad/s, damping ratio zeta)."""
    K, t_h = _k_th(omega, zeta)
    return Shaper((1 / (1 + K), K / (1 + K)), (0.0, t_h))


def zvd(omega: float, zeta: float = 0.0) -> Shaper:
    """Zero-vibration-and-derivative shaper (robust to a frequency error)."""
    K, t_h = _k_th(omega, zeta)
    d = (1 + K) ** 2
    return Shaper((1 / d, 2 * K / d, K**2 / d), (0.0, t_h, 2 * t_h))


@dataclass(frozen=True)
class ShapedCartMove:
    """A cart move from ``start`` to ``end`` (m): the rest-to-rest polynomial of duration
    ``base_T`` (``base_T = 0``: a step) convolved with ``shaper``.

    ``cart(t, order)`` -> (N, 2) position (order 0), velocity (1), acceleration (2).
    A step shaped is a staircase (velocity impulses), usable only for order 0.
    """

    start: np.ndarray
    end: np.ndarray
    base_T: float
    shaper: Shaper

    @property
    def duration(self) -> float:
        return self.base_T + self.shaper.duration

    def _base(self, t, order):
        d = np.asarray(self.end, dtype=float) - np.asarray(self.start, dtype=float)
        if self.base_T == 0:
            if order:
                raise ValueError("a shaped step has no finite velocity or acceleration; "
                                 "use base_T > 0")
            s = (t >= 0).astype(float)
        else:
            s = rest_to_rest(t / self.base_T, order=order)[order] / self.base_T**order
        out = s[:, None] * d[None, :]
        if order == 0:
            out = out + np.asarray(self.start, dtype=float)[None, :]
        return out

    def cart(self, t, order: int = 0) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return self.shaper.shape(self._base, t, order)


def residual_swing(cart_acc, t_end: float, L3: float, g: float, *, theta0: float = 0.0,
                   horizon: float = 5.0) -> float:
    """Swing amplitude (rad) left after a prescribed cart motion.

    Integrates ``L3 theta'' + a_x cos(theta) + (a_y + g) sin(theta) = 0`` from rest at
    ``theta0`` over ``[0, t_end + horizon]`` (``solve_ivp`` DOP853, rtol 1e-10, atol 1e-12) and
    returns ``max |theta|`` over the last ``horizon`` seconds (the cart at rest).

    Parameters
    ----------
    cart_acc : callable t (float) -> (2,) cart acceleration (m/s^2), 0 after t_end
    t_end : float, end of the cart motion (s)
    L3, g : the TRUE link length (m) and gravity (m/s^2)
    """
    def rhs(t, y):
        a = cart_acc(t) if t < t_end else (0.0, 0.0)
        return [y[1], -(a[0] * math.cos(y[0]) + (a[1] + g) * math.sin(y[0])) / L3]

    sol = solve_ivp(rhs, (0.0, t_end), [theta0, 0.0], method="DOP853", rtol=1e-10,
                    atol=1e-12)
    y_end = sol.y[:, -1]
    # after the move: free pendulum; its amplitude from a fine sampling of the horizon
    tail = solve_ivp(rhs, (t_end, t_end + horizon), y_end, method="DOP853", rtol=1e-10,
                     atol=1e-12, dense_output=True)
    ts = np.linspace(t_end, t_end + horizon, 2001)
    return float(np.abs(tail.sol(ts)[0]).max())


def swing_path(cart_acc, t, L3: float, g: float, *, theta0: float = 0.0) -> np.ndarray:
    """The swing (theta, theta') (2, N) at times t (N,) (increasing, from 0) of the pendulum
    of :func:`residual_swing` (same equation and integrator) under a prescribed cart
    acceleration: e.g. the payload path ``cart + L3 (sin theta, -cos theta)`` of a
    shaped move, to start a planner from it."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or t[0] != 0 or np.any(np.diff(t) <= 0):
        raise ValueError(f"t must be increasing times (N,) from 0; got shape {t.shape}")

    def rhs(s, y):
        a = cart_acc(s)
        return [y[1], -(a[0] * math.cos(y[0]) + (a[1] + g) * math.sin(y[0])) / L3]

    sol = solve_ivp(rhs, (0.0, float(t[-1])), [theta0, 0.0], method="DOP853", rtol=1e-10,
                    atol=1e-12, t_eval=t)
    return sol.y
