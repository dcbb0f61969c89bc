"""Minimum-time rest-to-rest transfers of the payload (issue #20).

The flat output is the payload position ``p = (x_p, y_p)`` (``derive/flatness.py``);
the state needs its derivatives up to order 3 and the input up to order 4. The
planner works in two stages.

1. **Continuous plan.** ``p(t) = sum_j C_j N_j(t / T)``, a clamped B-spline of
   degree 5 (C^4: the input is continuous) on ``[0, 1]`` with uniform knots, and
   the free final time ``T``. Time derivatives are ``d^k p / dt^k =
   (1/T^k) d^k p / d tau^k``, linear in the control points ``C``. IPOPT (through
   CasADi) minimises ``T`` subject to, on a dense grid of ``N_GRID`` points in
   ``tau`` (not only at knots):

   - cable tensions ``T_min + margin <= T_i <= T_max - margin`` (Eq 1 geometry,
     2x2 solve of ``u = T1 e1 + T2 e2``);
   - swing ``|theta| <= max(theta_max, |theta(0)|)`` (an initial swing larger than
     the limit is allowed to decay, never to grow);
   - winch torque ``|tau_i| <= tau_max`` and power ``|tau_i omega_i| <= power_max``
     with ``tau_i = r T_i - (I_i / r) Lddot_i``, ``omega_i = -Ldot_i / r``
     (the drum balance of ``crane_ctrl.cables``);
   - optional cart speed ``|v| <= v_max`` and acceleration ``|a| <= a_max``;
   - a ceiling ``y_R <= motor line - ceiling_clearance``;
   - the link in tension ``ypdd + g >= 0.05 g`` (where the flat maps are valid);
   - the cart's acceleration plus gravity along the link ``(r'' + g e_y) . n >=
     cart_link_floor g`` (0.1 g; where it is zero the controller's linearisation is
     not stabilisable: ``PlannerLimits.cart_link_floor``).

   The start jet reproduces the initial state exactly (``flat_state(Y(0)) = x0``,
   so an initial swing is allowed); the end state is the target at rest, and only
   that: the payload's ``p, p'`` and horizontal ``p'', p'''`` at ``T``
   (:func:`_end_rest_mask`). Its vertical ``p'', p'''`` and ``p''''`` at ``T`` are
   free, so the input may jump to the holding input at the end as it may at the
   start (the direct OCP's piecewise-constant tensions may too).
   Tension-feasibility at the start and end points (the static workspace with
   the margin) is checked before solving.

2. **Exact zero-order hold.** The loop holds ``u`` over each sample, so the
   continuous feedforward sampled at ``t_k`` misses the target (by 25-117 mm on
   the 8 default moves, measured 2026-12-17; ``stats["naive_zoh_error"]``). The
   plan is padded to ``N Ts`` (``N = ceil(T / Ts)``; it holds at rest after
   ``T``), its input averaged over each sample (Simpson), and corrected by
   Gauss-Newton steps on the exact sampled plant (the same RK4 with the same
   substeps as ``crane_ctrl.plant``) to the minimum-norm change that ends exactly
   at rest at the target. The resulting :class:`PlannedTransfer` holds the
   per-sample inputs ``U`` and the states ``X`` they produce: open loop on the
   nominal plant it is exact to round-off.

The tension check of the final per-sample plan uses the sampled states and
inputs (``stats["tension_range"]``); the hard limits ``[T_min, T_max]`` are
enforced (:class:`PlannerError` otherwise), the margin is reported.

``python -m crane_ctrl.planner --evaluate`` runs the built-in scenarios in
closed loop (nominal and with plant mass errors) and prints the figures quoted
in ``docs/planner.md``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from . import compiled, model, settings
from .cables import CableGeometry, cable_rates, in_workspace, tensions, winch_torques
from .errors import CBackendError, CraneError, PlannerError
from .model import NU, NX, Params
from .settings import STATE_SOURCES

DEGREE = 5  # C^4 spline: the input (order 4) is continuous
# 30 control points on 81 grid points: 3x faster than 40 on 161 (measured, docs/planner.md)
# and within 2 % of its minimum time; fewer than ~2.5 grid points per knot span let the
# tensions swing between the grid points (40 on 81 left the sampled plan slack)
N_CTRL = 30  # control points per coordinate
N_GRID = 81  # constraint points in tau, including both ends
N_CTRL_FINE, N_GRID_FINE = 40, 161  # the accurate setting (tests against a direct OCP)
COARSE = (16, 49)  # (n_ctrl, n_grid) of the fallback start when IPOPT stalls
# when both starts stall: fixed-duration moves at these multiples of the straight-line
# guess's duration (a feasibility problem, ~10 iterations) start the minimum-time solve
# in turn; on a 4 kg crane (M = m = 2 kg) s3_down_left's minimum-time solve stalled from
# the guess and the coarse start (600 iterations) and from a 2 s move, and converged from
# a 3 s one
FEASIBLE_START_FACTORS = (1.25, 1.6, 2.0, 2.5)
# if it stalls from each: bisection on the fixed duration, to this fraction of the
# duration (from an x_hat with the cart moving, on a crane weighed at m = 2.96 kg,
# M = 1 kg, it stalled from every fixed-duration start)
DURATION_BISECTION_TOL = 0.01
#: plan_transfer: re-plans below a lowered ceiling when the sampled plan passes it (each
#: lowers it by the excess plus this margin, m)
CEILING_REPLANS, CEILING_REPLAN_MARGIN = 3, 1e-3
# IPOPT iterations of one bisection solve: the feasible ones took 7-20 on the weighed
# cranes measured (one 111, which the cap then counts as infeasible: that s3 move ended at
# 1.91 s instead of 1.39 s), an infeasible one runs to the cap (150: ~1.7 s each)
BISECTION_MAX_ITER = 40
N_INSENSITIVE = 2  # equalities of PlannerLimits.swing_insensitive
# PlannerLimits.swing_robust_L3: at least this many RK4 steps of each perturbed pendulum
# over the move, a whole number per knot span (the cart velocity is smooth within a span);
# on the default 30 points, 2, 3, 4 steps per span missed shaping.residual_swing by up to
# 6e-4, 1e-4, 2e-5 rad (a robust plan at D = 1.705 s on s1_right). And the factor the
# residual energy rows are multiplied by (0.01 rad -> a row of order 1).
N_ROBUST_STEPS = 75
ROBUST_SCALE = 1e4
# dense check per grid interval and its re-solves (_tighten_dips); 32 samples, not 8: the
# winch torque peaks within an eighth of an interval near the throws (s7_damp_swing: 5.013
# N m at 8 samples, 5.032 N m at 100); 6 rounds, not 3: with the knots checked too
# (_interval_excess) the 6 kg crane's s7_damp_swing needs 4, and a violation left after
# the last round sends the move to the accurate grid (~2 s; that s7 stalled there, 7 s)
DIP_SAMPLES, DIP_ROUNDS = 32, 6
MAX_ITER = 150  # a stalled solve goes to the coarse start early (s7 stalled 227 iterations)
MINMAX_MAX_ITER = 500  # PlannerLimits.swing_robust_minmax
LINK_TENSION_FLOOR = 0.05  # ypdd + g >= this * g (the flat maps need ypdd + g > 0)
T_BOUNDS = (0.05, 100.0)  # s, search range of the final time
# IPOPT options of every plan. The adaptive barrier update (Nocedal, Waechter and Waltz
# 2009) instead of the default monotone one: measured 2026-12-17 on the 8 default moves
# 440 -> 284 iterations, 6.1 -> 4.8 s CPU, the same T_min to 5 digits; on 21 moves of
# 4 kg and split cranes every solve converged from the straight-line guess (monotone: 7
# needed the fixed-duration fallback), and on 3 weighed moves from a moving start, where
# monotone stalled from every start (bisection: 1.57-1.91 s), it found 1.39-1.57 s
# without the fixed-duration fallback (two in 0.3-1.2 s; s3's after a stall from the
# guess and the coarse restart, 10-21 s). Not for the swing_robust_L3 problems (their
# shooting rows and the min-max epigraph), which keep IPOPT's monotone default: with
# adaptive the min-max plan on s5 at 2 s ended at a worst ratio of 7.5 instead of below 1
# (tests/test_planner.py -m shaping)
# A solve that needs more than MAX_RESTO_ITER successive iterations of IPOPT's
# feasibility restoration has stalled: it ends there and the coarse start follows. Measured
# 2026-12-17 on weighed split-robust moves (sweep_planned_both): s2_up at payload -50 %,
# cart +100 %, seed 0 spent 9.4 s in 150 iterations from the straight-line guess, most in
# restoration (about 0.1 s each), before the coarse start solved it in 0.5 s; with the cap
# 0.49 s. The 8 default moves never reach it (make sim's 55 CSV files byte-identical).
MAX_RESTO_ITER = 5
# IPOPT's filter never accepts a trial point whose constraint violation exceeds
# THETA_MAX_FACT x max(1, the start's violation) (ipopt.theta_max_fact; IPOPT's default
# 1e4 let a solve that had reached a feasible motion step to an infeasibility of 1e3 and
# stall there). Chosen on IPOPT's iteration counts over 32 weighed split-robust and 24
# plain requests (docs/planner.md, "A bound on the infeasibility IPOPT's filter
# accepts"): 2775 + 2923 with 1e4, 2539 + 1104 with 20, flat from 20 to 50, the stall
# back at 100; the minimum times the same to 1e-4 s in sum.
THETA_MAX_FACT = 20.0
_EXTRA = (("ipopt.mu_strategy", "adaptive"), ("ipopt.max_resto_iter", MAX_RESTO_ITER),
          ("ipopt.theta_max_fact", THETA_MAX_FACT))
# IPOPT's gradient-based scaling of the split-robust plans (PlannerLimits.split_cart_mass)
# scales down every row whose gradient at the start exceeds this (IPOPT's default 100).
# Measured 2026-12-17 over 32 weighed planning requests (100: two runs, 20: three):
# summed 27.0 / 29.2 -> 20.5-23.3 s, median 0.64 -> 0.48-0.54 s, p90 1.8-2.2 -> 0.9-1.1
# s, the minimum times 0.13 % shorter in sum; the longest plan longer, 3.3-4.2 -> 4.1-5.1
# s (s4 at 1.5 kg, 1.7 s before).
# Without PlannerLimits.cart_link_floor it had moved a grid run's plan onto a sample where
# Eq 49 had no solution at any rung (docs/planner.md)
SPLIT_SCALING_MAX_GRADIENT = 20.0


@dataclass(frozen=True)
class PlannerLimits:
    """Limits of a planned move (defaults: the issue's acceptance setting).

    Attributes
    ----------
    tension_margin : float
        N kept free on both sides of ``[T_min, T_max]`` for the feedback.
    theta_max : float
        Swing limit (rad), in (0, pi/2).
    tau_max : float or None
        Winch motor torque limit (N m) per drum; None: ``drum_radius * T_max``,
        the torque that holds ``T_max`` statically (5 N m on the default geometry).
    torque_margin : float
        N m of ``tau_max`` kept free for the feedback: the plan holds ``|tau_i| <=
        tau_max - torque_margin``. On the default moves the loop's feedback adds up to
        0.23 N m to the planned torque (``make sim``, 2026-12-17): with no margin their
        closed loops peaked at 4.99-5.19 N m, with 0.25 N m at 4.79-4.98 N m, for 0.4-0.9 %
        more time (docs/planner.md, "A torque margin for the feedback").
    power_max : float or None
        Winch mechanical power limit ``|tau_i omega_i|`` (W) per drum; None: none.
    v_max, a_max : float or None
        Optional cart speed (m/s) and acceleration (m/s^2) limits (Euclidean norm).
    ceiling_clearance : float
        The cart stays this far (m) below the motor line.
    swing_insensitive : bool
        Also make the final swing insensitive to the link length to first order: the
        ZVD derivative condition on the cart's horizontal acceleration a_x,
        ``int_0^T t a_x(t) exp(i omega t) dt = 0`` with ``omega = sqrt(g / L3)`` (the
        linear swing mode ``L theta'' + g theta = -a_x``; its residual amplitude at
        ``omega`` is ``|int a_x exp(i omega t) dt| / L``, whose omega-derivative this
        zeroes). Costs time: the move is no longer minimum-time.
    swing_robust_L3 : tuple of float
        Factors ``f`` of the link length (e.g. ``(0.8, 0.9, 1.1, 1.2)``; empty: off) at
        which the plan must leave at most ``swing_robust_residual`` of swing: the cart
        motion of the plan (nominal model) drives the exact planar pendulum
        ``f L3 theta'' + a_x cos(theta) + (a_y + g) sin(theta) = 0`` (both components of
        the cart acceleration; integrated in the NLP, ``_robust_pendulums``, from the
        start's theta, theta'), and its free-swing energy at the end,
        ``2 (1 - cos theta) + theta'^2 f L3 / g = 2 (1 - cos A)`` with A the residual
        amplitude, is bounded. The nominal length keeps its exact rest-to-rest end. With
        a free duration the move is the fastest that meets the bound; the NLP is larger
        (built in ~7 s CPU on the default grid against ~3 s).
    swing_robust_residual : float or tuple of float
        The bound A (rad) on the residual swing amplitude at each factor, in (0, pi/2); a
        tuple gives one bound per factor of ``swing_robust_L3``.
    swing_robust_minmax : bool
        Instead of bounding the residuals (infeasible when the duration leaves no
        freedom), minimise the worst ratio over the factors: the epigraph variable s with
        ``E_k <= s 2 (1 - cos A_k)`` (E_k the free-swing energy at factor k, A_k its
        ``swing_robust_residual``), all the other constraints kept. Needs a fixed
        ``duration`` (``plan_transfer``). With equal bounds it minimises the worst-case
        residual; with per-factor bounds (a reference's residuals, e.g. a ZVD move's)
        s <= 1 means at most the reference at every factor.
    split_cart_mass : tuple of float
        ``(M_lo, M_hi)`` kg (empty: off): the tension band (with ``tension_margin``) also
        holds for every split ``(M', M + m - M')`` of the planned model's total with the
        cart mass M' in this interval, for a crane whose weight is known but not its
        split (``planner.weigh_mass = "both"``). Exact, not sampled: the motion is the
        same for every split and the tensions are linear in M', so the two ends of the
        interval are the worst cases. Needs ``0 < M_lo <= M_hi < M + m``.
    cart_link_floor : float or None
        The cart's acceleration plus gravity along the link, ``(r'' + g e_y) . n``, stays
        at least this fraction of g (in [0, 1); None: no bound). Why: where it is zero,
        the linearisation the controller solves Eq 49 on has the cart's zero-frequency
        mode uncontrollable (``det [B | dA/dtheta]`` on the acceleration rows is
        proportional to it), so Eq 49 has no stabilising solution at any rho, and near
        it the bound grows without limit (1.7e7 at c = 0, 30-58 at 0.01 g, 5-8 at 0.1 g at
        a test state). Minimum-time throws come close to it and the closed loop crossed
        it; with 0.1 the default moves' closed loops raise rho on no sample (before: 33,
        39, 11 on s4, s5, s7, up to rho = 1000, 10000, 1000), at up to 0.8 % more time
        (s5; four moves unchanged; docs/planner.md).
    """

    tension_margin: float = 2.0
    theta_max: float = 0.2
    tau_max: float | None = None
    torque_margin: float = 0.25
    power_max: float | None = 300.0
    v_max: float | None = None
    a_max: float | None = None
    ceiling_clearance: float = 0.1
    swing_insensitive: bool = False
    swing_robust_L3: tuple = ()
    swing_robust_residual: float | tuple = 0.01
    swing_robust_minmax: bool = False
    split_cart_mass: tuple = ()
    cart_link_floor: float | None = 0.1

    def __post_init__(self):
        def number(name, value, *, positive, optional=False):
            if optional and value is None:
                return
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value) and (value > 0 if positive else value >= 0)
            if not ok:
                want = "a finite number > 0" if positive else "a finite number >= 0"
                raise ValueError(f"PlannerLimits.{name} must be {want}"
                                 f"{' or None' if optional else ''}; got {value!r}")
            object.__setattr__(self, name, float(value))

        number("tension_margin", self.tension_margin, positive=False)
        number("torque_margin", self.torque_margin, positive=False)
        number("ceiling_clearance", self.ceiling_clearance, positive=False)
        number("theta_max", self.theta_max, positive=True)
        if not self.theta_max < math.pi / 2:
            raise ValueError(f"PlannerLimits.theta_max must be < pi/2 rad; got {self.theta_max}")
        for name in ("tau_max", "power_max", "v_max", "a_max"):
            number(name, getattr(self, name), positive=True, optional=True)
        if not isinstance(self.swing_insensitive, bool):
            raise ValueError(f"PlannerLimits.swing_insensitive must be True or False; got "
                             f"{self.swing_insensitive!r}")
        self._check_robust()
        split = self.split_cart_mass
        if not (isinstance(split, (tuple, list)) and len(split) in (0, 2) and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                and v > 0 for v in split) and (not split or split[0] <= split[1])):
            raise ValueError("PlannerLimits.split_cart_mass must be () or (M_lo, M_hi) kg with "
                             f"0 < M_lo <= M_hi; got {split!r}")
        object.__setattr__(self, "split_cart_mass", tuple(float(v) for v in split))
        number("cart_link_floor", self.cart_link_floor, positive=False, optional=True)
        if self.cart_link_floor is not None and not self.cart_link_floor < 1.0:
            raise ValueError("PlannerLimits.cart_link_floor must be below 1 (a fraction of g; "
                             f"the cart at rest has g cos(theta)); got {self.cart_link_floor}")

    def _check_robust(self):
        factors = self.swing_robust_L3
        ok = isinstance(factors, (tuple, list)) and all(
            isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f)
            and 0 < f for f in factors)
        if not ok:
            raise ValueError("PlannerLimits.swing_robust_L3 must be a tuple of finite link-"
                             f"length factors > 0 (e.g. (0.8, 1.2)); got {factors!r}")
        object.__setattr__(self, "swing_robust_L3", tuple(float(f) for f in factors))
        A = self.swing_robust_residual

        def amplitude(a):
            return isinstance(a, (int, float)) and not isinstance(a, bool) \
                and math.isfinite(a) and 0 < a < math.pi / 2

        if isinstance(A, (tuple, list)):
            if not (len(A) == len(factors) and all(amplitude(a) for a in A)):
                raise ValueError("PlannerLimits.swing_robust_residual must be one residual "
                                 "swing amplitude in (0, pi/2) rad per factor of "
                                 f"swing_robust_L3 ({len(factors)}); got {A!r}")
            object.__setattr__(self, "swing_robust_residual", tuple(float(a) for a in A))
        elif amplitude(A):
            object.__setattr__(self, "swing_robust_residual", float(A))
        else:
            raise ValueError("PlannerLimits.swing_robust_residual must be a residual swing "
                             f"amplitude in (0, pi/2) rad (or one per factor); got {A!r}")
        if not isinstance(self.swing_robust_minmax, bool):
            raise ValueError(f"PlannerLimits.swing_robust_minmax must be True or False; got "
                             f"{self.swing_robust_minmax!r}")
        if self.swing_robust_minmax and not factors:
            raise ValueError("PlannerLimits.swing_robust_minmax needs the link-length factors "
                             "swing_robust_L3 (e.g. (0.8, 1.2)); got ()")

    def robust_bounds(self) -> tuple:
        """The residual bound A_k (rad) per factor of ``swing_robust_L3``."""
        A = self.swing_robust_residual
        return A if isinstance(A, tuple) else (A,) * len(self.swing_robust_L3)

    def torque_limit(self, geom: CableGeometry) -> float:
        """The winch motor's torque limit (N m): ``tau_max``, or ``r T_max``."""
        return self.tau_max if self.tau_max is not None else geom.drum_radius * geom.T_max

    def torque_bound(self, geom: CableGeometry) -> float:
        """The plan's bound on ``|tau_i|`` (N m): the limit less ``torque_margin``."""
        bound = self.torque_limit(geom) - self.torque_margin
        if not bound > 0:
            raise PlannerError(
                f"torque_margin = {self.torque_margin:g} N m leaves no torque below the "
                f"winch torque limit {self.torque_limit(geom):g} N m", constraint="margin")
        return bound

    def tension_band(self, geom: CableGeometry) -> tuple[float, float]:
        lo, hi = geom.T_min + self.tension_margin, geom.T_max - self.tension_margin
        if not lo < hi:
            raise PlannerError(
                f"tension_margin = {self.tension_margin:g} N leaves no tension band in "
                f"[T_min, T_max] = [{geom.T_min:g}, {geom.T_max:g}] N", constraint="margin")
        return lo, hi


# ---------------------------------------------------------------- the B-spline
@lru_cache(maxsize=None)
def _knots(n_ctrl: int) -> np.ndarray:
    interior = np.linspace(0.0, 1.0, n_ctrl - DEGREE + 1)[1:-1]
    return np.concatenate([np.zeros(DEGREE + 1), interior, np.ones(DEGREE + 1)])


def _end_rest_mask(n_ctrl: int) -> np.ndarray:
    """(n_ctrl, 2) bool: the control-point coordinates pinned to the end point ``p_end``.

    At rest at the target (cart at rest, theta = theta' = 0) the payload has
    ``p = p_end``, ``p' = 0`` and, with ``theta = atan2(-x_p'', y_p'' + g)`` and
    ``theta' = 0``, ``x_p'' = x_p''' = 0``; nothing else. On a clamped spline the k-th
    derivative at the end vanishes, given the lower ones do, iff ``C[n-1-k] = C[n-1]``:
    so the last two points are pinned and the x coordinate of the two before. Pinning
    all five last points (``p^(1..4)(T) = 0``, the input arriving continuously at the
    holding input) cost 1-6 % of the minimum time on the 8 default moves, against the
    direct OCP's free last interval (docs/planner.md).
    """
    mask = np.zeros((n_ctrl, 2), dtype=bool)
    mask[n_ctrl - 2:] = True
    mask[n_ctrl - 4:n_ctrl - 2, 0] = True
    return mask


@lru_cache(maxsize=None)
def _basis_function(n_ctrl: int) -> ca.Function:
    """tau -> the basis of :func:`_knots` (n_ctrl,) and its first four derivatives in
    tau at one point, by CasADi's B-spline (de Boor; its derivatives are B-splines of
    lower degree). CasADi instead of ``scipy.interpolate.BSpline``: that package takes
    ~0.4 s to import, a third of a fresh process's first plan; the two agree to
    round-off (tests/test_planner.py::test_the_spline_basis_equals_scipys)."""
    tau = ca.MX.sym("tau")
    b = ca.bspline(tau, ca.DM(np.eye(n_ctrl).ravel(order="F")),
                   [[float(k) for k in _knots(n_ctrl)]], [DEGREE], n_ctrl, {})
    out = [b]
    for _ in range(4):
        out.append(ca.jacobian(out[-1], tau))
    return ca.Function("plan_basis", [tau], out)


def _basis_at(n_ctrl: int, tau) -> tuple:
    """(B_0..B_4), each (len(tau), n_ctrl): d^k/dtau^k of the basis at tau in [0, 1]."""
    tau = np.atleast_1d(np.asarray(tau, dtype=float))
    out = _basis_function(n_ctrl).map(tau.size)(tau.reshape(1, -1))
    return tuple(np.array(o).T for o in out)


@lru_cache(maxsize=None)
def _basis(n_ctrl: int, n_grid: int) -> tuple:
    """(B_0..B_4), each (n_grid, n_ctrl): d^k/dtau^k of the basis on the uniform tau grid."""
    return _basis_at(n_ctrl, np.linspace(0.0, 1.0, n_grid))


def _jets(C: np.ndarray, T: float, t: np.ndarray, basis: tuple | None = None) -> np.ndarray:
    """Flat-output jets (N, 2, 5) of the spline C (2, n_ctrl) with duration T at times t
    (before 0 the start's jet; after T at rest: the end's accelerations may be nonzero,
    :func:`_end_rest_mask`). ``basis``: :func:`_basis_at` at t / T in [0, 1], if the
    caller has it (the dense check's fixed points, :func:`_check_basis`)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    B = _basis_at(C.shape[1], np.clip(t / T, 0.0, 1.0)) if basis is None else basis
    out = np.empty((t.size, 2, 5))
    for k in range(5):
        out[:, :, k] = (B[k] @ C.T) / T**k
    out[t > T * (1 + 1e-12), :, 1:] = 0.0  # (round-off at t = T: the left limit)
    return out


# ------------------------------------------------------ pointwise constraint map
# geometry vector: [x_a, y_a, x_b, y_b, r, I_a, I_b, ceil0, ceil1, dM_lo, dM_hi]; ceiling
# y = ceil0 + ceil1 x; dM: the cart-mass shifts of the extreme splits (M + dM, m - dM) of
# PlannerLimits.split_cart_mass (0, 0 when off)
N_GEO = 11
G_NAMES = ("T1", "T2", "theta", "tau1", "tau2", "P1", "P2", "ceiling", "speed2", "accel2",
           "link", "T1_split_lo", "T2_split_lo", "T1_split_hi", "T2_split_hi", "cart_link")
#: the rows that are cable tensions: the planned split's, then the extreme splits' of
#: PlannerLimits.split_cart_mass (the dense dip check tightens each of them)
TENSION_ROWS = (0, 1, 11, 12, 13, 14)
#: the winch torque and power rows, which the dense dip check tightens too (their limits
#: have no margin: the plan may pass them between grid points by DIP_LIMIT_TOL of the
#: limit; before the check it passed the torque limit by up to 6.1 % on the default moves)
WINCH_ROWS = (3, 4, 5, 6)
DIP_LIMIT_TOL = 5e-3
# the NLP's constraint rows are divided by these typical magnitudes (N, rad, N m, W, m,
# m^2/s^2, m^2/s^4, m/s^2, N, m/s^2) so that IPOPT sees rows of order 1
G_SCALE = np.array([10.0, 10.0, 0.2, 1.0, 1.0, 100.0, 100.0, 1.0, 1.0, 100.0, 10.0,
                    10.0, 10.0, 10.0, 10.0, 10.0])


@lru_cache(maxsize=1)
def _point_function() -> ca.Function:
    """SX function (Y (2, 5), p (4), geo (11)) -> (x (6), u (2), g (15)) at one instant.

    The flat maps written out compactly (the generated ``flat_state`` and
    ``flat_input`` take ~3x the instructions, and the NLP's Hessian cost grows
    with them; ``tests/test_planner.py`` checks these against the generated
    maps). With ``a = p'' + g e_y`` the link direction is ``n = a / |a|``
    (payload to cart), so

        cart r = p + L3 n,   theta = atan2(-a_x, a_y),
        u = M r'' + M g e_y + m a        (cart: M r'' = u - M g e_y - m a),

    and ``n'``, ``n''`` follow from ``a' = p^(3)``, ``a'' = p^(4)``. The motion is the
    same for every split of the total ``M + m`` (it follows from the payload path and
    L3 alone) and u is linear in the masses, so the tensions at the split
    ``(M + dM, m - dM)`` are those of ``u + dM (r'' + g e_y - a)`` (rows ``T*_split_*``,
    ``PlannerLimits.split_cart_mass``).
    """
    Y = ca.SX.sym("Y", 2, 5)
    p = ca.SX.sym("p", 4)
    geo = ca.SX.sym("geo", N_GEO)
    M, m, L3, grav = ca.vertsplit(p)
    xa, ya, xb, yb, r, Ia, Ib, c0, c1, dM_lo, dM_hi = ca.vertsplit(geo)
    a = Y[:, 2] + ca.vertcat(0, grav)
    a1, a2 = Y[:, 3], Y[:, 4]
    s = ca.norm_2(a)
    n = a / s
    s1 = ca.dot(n, a1)
    n1 = (a1 - s1 * n) / s
    s2 = (ca.dot(a1, a1) - s1**2) / s + ca.dot(n, a2)
    n2 = (a2 - s2 * n - 2 * s1 * n1) / s
    pos = Y[:, 0] + L3 * n
    vel = Y[:, 1] + L3 * n1
    acc = Y[:, 2] + L3 * n2
    theta = ca.atan2(-a[0], a[1])
    thetadot = n1[1] * n[0] - n1[0] * n[1]
    x = ca.vertcat(pos[0], vel[0], pos[1], vel[1], theta, thetadot)
    u = M * acc + ca.vertcat(0, M * grav) + m * a
    e, Ldot, Lddot = [], [], []
    for mx, my in ((xa, ya), (xb, yb)):
        rv = pos - ca.vertcat(mx, my)  # motor -> cart
        L = ca.norm_2(rv)
        e.append(-rv / L)
        rdv = ca.dot(rv, vel)
        Ldot.append(rdv / L)
        Lddot.append((ca.dot(vel, vel) + ca.dot(rv, acc)) / L - rdv**2 / L**3)
    det = e[0][0] * e[1][1] - e[0][1] * e[1][0]

    def cable_tensions(f):
        return ((f[0] * e[1][1] - f[1] * e[1][0]) / det, (e[0][0] * f[1] - e[0][1] * f[0]) / det)

    T1, T2 = cable_tensions(u)
    d1, d2 = cable_tensions(acc + ca.vertcat(0, grav) - a)  # d T / d M along M + m fixed
    tau1 = r * T1 - Ia / r * Lddot[0]
    tau2 = r * T2 - Ib / r * Lddot[1]
    g = ca.vertcat(T1, T2, theta, tau1, tau2, tau1 * (-Ldot[0] / r), tau2 * (-Ldot[1] / r),
                   pos[1] - (c0 + c1 * pos[0]), ca.dot(vel, vel), ca.dot(acc, acc), a[1],
                   T1 + dM_lo * d1, T2 + dM_lo * d2, T1 + dM_hi * d1, T2 + dM_hi * d2,
                   ca.dot(acc + ca.vertcat(0, grav), n))
    return ca.Function("plan_point", [Y, p, geo], [x, u, g], ["Y", "p", "geo"],
                       ["x", "u", "g"])


@lru_cache(maxsize=1)
def _point_tau_function() -> ca.Function:
    """SX function (Z (10,) tau-jet stacked by order, T, p, geo) -> (x (6), g (15))."""
    Z = ca.SX.sym("Z", 10)
    T = ca.SX.sym("T")
    p = ca.SX.sym("p", 4)
    geo = ca.SX.sym("geo", N_GEO)
    Y = ca.horzcat(*[Z[2 * k:2 * k + 2] / T**k for k in range(5)])
    x, _, g = _point_function()(Y, p, geo)
    return ca.Function("plan_point_tau", [Z, T, p, geo], [x, g])


def _robust_substeps(n_ctrl: int) -> int:
    """RK4 steps per knot span of the perturbed pendulums (>= N_ROBUST_STEPS in all)."""
    return math.ceil(N_ROBUST_STEPS / (n_ctrl - DEGREE))


@lru_cache(maxsize=None)
def _robust_span_function(sub: int) -> ca.Function:
    """SX function (state (theta, w), V (2, 2 sub + 1) cart velocities at the nodes and
    midpoints, h, length l, g) -> the state after ``sub`` RK4 steps of h (see
    :func:`_robust_pendulums`)."""
    state = ca.SX.sym("state", 2)
    V = ca.SX.sym("V", 2, 2 * sub + 1)
    h, length, grav = ca.SX.sym("h"), ca.SX.sym("l"), ca.SX.sym("g")

    def rhs(x, v):
        c, s = ca.cos(x[0]), ca.sin(x[0])
        thd = (x[1] - v[0] * c - v[1] * s) / length
        return ca.vertcat(thd, -grav * s + thd * (v[1] * c - v[0] * s))

    x = state
    for k in range(sub):
        v0, vm, v1 = V[:, 2 * k], V[:, 2 * k + 1], V[:, 2 * k + 2]
        k1 = rhs(x, v0)
        k2 = rhs(x + 0.5 * h * k1, vm)
        k3 = rhs(x + 0.5 * h * k2, vm)
        k4 = rhs(x + h * k3, v1)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("robust_span", [state, V, h, length, grav], [x])


def _robust_pendulums(C, T, par, n_ctrl: int, factors: tuple, starts=None):
    """The exact pendulums of length ``f L3`` hung from the plan's cart
    (``PlannerLimits.swing_robust_L3``), from the start's (theta, theta'), span by span.

    The pendulum ``l theta'' + a_x cos(theta) + (a_y + g) sin(theta) = 0`` is integrated
    in the payload's tangential velocity ``w = l theta' + v . t`` (``t = (cos theta,
    sin theta)``, v the cart velocity):

        theta' = (w - v . t) / l,   w' = -g sin(theta) + theta' v . (-sin theta, cos theta),

    which needs the cart velocity only (smooth within a knot span, against the
    acceleration's kinks that a fixed-step integrator of the theta'' form let the optimum
    exploit: with that form and 75 RK4 steps a plan met 0.0094 rad in the NLP and left
    0.018 rad by ``shaping.residual_swing``). RK4 with ``_robust_substeps`` steps per
    knot span. The cart ends at rest, so ``w = l theta'`` at the end.

    ``starts``: None (single shooting from the start), or (2, (spans - 1) len(factors))
    states (theta, w) at the start of spans 1.. of each factor (multiple shooting: the
    NLP's auxiliary variables, so that its derivatives stay sparse).

    Returns (ends (2, spans len(factors)) at the end of each span, energies: one
    ``2 (1 - cos theta) + w^2 / (g l)`` per factor at the end of the move).
    """
    spans, sub = n_ctrl - DEGREE, _robust_substeps(n_ctrl)
    n_pts = 2 * spans * sub + 1
    B = [ca.sparsify(ca.DM(b)) for b in _basis(n_ctrl, n_pts)]
    Z = ca.vertcat(*[ca.mtimes(C, B[k].T) for k in range(5)])
    x0, p, geo = par[:NX], par[NX:NX + 4], par[NX + 4:]
    X = _point_tau_function().map(n_pts)(Z, T, p, geo)[0]
    V = X[[1, 3], :]  # cart velocity at the nodes and midpoints
    span = _robust_span_function(sub)
    ends, energies = [], []
    for i, f in enumerate(factors):
        length = f * p[2]
        th = x0[4]
        state = ca.vertcat(th, length * x0[5] + x0[1] * ca.cos(th) + x0[3] * ca.sin(th))
        for k in range(spans):
            if starts is not None and k > 0:
                state = starts[:, i * (spans - 1) + k - 1]
            state = span(state, V[:, 2 * sub * k:2 * sub * (k + 1) + 1], T / (spans * sub),
                         length, p[3])
            ends.append(state)
        energies.append(2 * (1 - ca.cos(state[0])) + state[1]**2 / (p[3] * length))
    return ca.horzcat(*ends), energies


def _ceiling_line(geom: CableGeometry, limits: PlannerLimits) -> tuple:
    """(c0, c1): the ceiling ``y_R <= c0 + c1 x_R``, ``ceiling_clearance`` below the motor
    line (none for a vertical motor line)."""
    if abs(geom.x_b - geom.x_a) < 1e-12:
        return 1e6, 0.0
    c1 = (geom.y_b - geom.y_a) / (geom.x_b - geom.x_a)
    return geom.y_a - c1 * geom.x_a - limits.ceiling_clearance, c1


def _geo_vector(geom: CableGeometry, limits: PlannerLimits,
                params: Params | None = None) -> np.ndarray:
    """The point function's fixed parameters (N_GEO); ``params`` (the planned model)
    only with ``limits.split_cart_mass``."""
    c0, c1 = _ceiling_line(geom, limits)
    dM = (0.0, 0.0)
    if limits.split_cart_mass:
        dM = tuple(M - params.M for M in limits.split_cart_mass)
    return np.array([geom.x_a, geom.y_a, geom.x_b, geom.y_b, geom.drum_radius, geom.I_a,
                     geom.I_b, c0, c1, *dM])


@dataclass(frozen=True)
class _Nlp:
    solver: ca.Function
    n_ctrl: int
    n_grid: int
    rows: tuple
    g_fun: ca.Function  # (w, par) -> g at the grid (len(rows), n_grid) for diagnosis
    derivatives: str  # how the grid points' derivatives are evaluated (_point_kernels)
    # PlannerLimits.swing_robust_L3 (None: off): (w, par) -> (span-end states (2, spans nf),
    # free-swing energies (nf,)), single shooting; the solver's variables are w followed by
    # n_aux multiple-shooting states (the span starts), which _Problem.solve adds and strips
    robust_fun: ca.Function | None = None
    n_aux: int = 0


@lru_cache(maxsize=8)
def _nlp(n_ctrl: int, n_grid: int, rows: tuple, extra_opts: tuple = (),
         insensitive: bool = False, robust: tuple = ()) -> _Nlp:
    """Build the IPOPT problem once; every move only changes its parameters and bounds.

    ``rows``: the indices into G_NAMES of the constraints with a finite bound.
    ``insensitive``: two more equalities after the start jet (N_INSENSITIVE), the
    ZVD derivative condition on the cart's x acceleration (``PlannerLimits``).

    The constraint vector is ``g = (g_global, vec(G))``: ``g_global`` the equalities
    (start jet, then optional terms), ``G`` the pointwise rows (len(rows), n_grid).
    IPOPT gets the Hessian of the Lagrangian and the constraint Jacobian assembled
    from one grid point's derivatives in (Z, T), instead of CasADi's symbolic
    derivatives of the whole graph (1.6x and 1.4x the instructions, and most of the
    build time): compiled and mapped over the grid (:func:`_mapped_derivatives`), or,
    without a C compiler, inlined in SX (:func:`_hess_lag`, :func:`_jac_g`).

    ``robust``: the link-length factors of ``PlannerLimits.swing_robust_L3``: after the
    grid rows, the multiple-shooting defects (equalities, 2 (spans - 1) per factor) and
    one row per factor, the end energy of the perturbed pendulum times ROBUST_SCALE.
    The robust rows and their auxiliary variables make CasADi derive the whole graph
    (the assembled derivatives cover the grid rows and the global equalities only).
    """
    # sparse: each basis function lives on DEGREE + 1 knot spans, so each grid point
    # depends on few control points (a dense DM would couple all of them)
    B = [ca.sparsify(ca.DM(b)) for b in _basis(n_ctrl, n_grid)]
    C = ca.SX.sym("C", 2, n_ctrl)
    T = ca.SX.sym("T")
    par = ca.SX.sym("par", NX + 4 + N_GEO)
    x0, p, geo = par[:NX], par[NX:NX + 4], par[NX + 4:]
    Z = ca.vertcat(*[ca.mtimes(C, B[k].T) for k in range(5)])  # (10, n_grid) tau-jets
    point = _point_tau_function()
    gs = []
    x_start = None
    # quadrature weights in tau (t = T tau): Simpson on an even number of intervals (the
    # default 80), else trapezoid; omega of the linear swing mode
    wq = _quadrature_weights(n_grid)
    omega = ca.sqrt(p[3] / p[2])
    sens = [0, 0]
    for j in range(n_grid):
        xj, gj = point(Z[:, j], T, p, geo)
        if j == 0:
            x_start = xj
        gs.append(gj[list(rows)] / G_SCALE[list(rows)])
        if insensitive:
            tj = T * (j / (n_grid - 1))
            # by parts, int t a_x e^(i w t) dt = -int (1 + i w t) e^(i w t) v_x dt (v_x(T) =
            # 0): the cart velocity is smoother than its acceleration, which the optimum made
            # vary fast between the grid points once the end accelerations were free
            c, s = ca.cos(omega * tj), ca.sin(omega * tj)
            sens[0] -= wq[j] * (c - omega * tj * s) * xj[1]
            sens[1] -= wq[j] * (s + omega * tj * c) * xj[1]
    G = ca.horzcat(*gs)  # (len(rows), n_grid), scaled by G_SCALE
    # tiny smoothing term: the optimum in T is not unique in C; 1e-6 does not move T
    d2 = C[:, 2:] - 2 * C[:, 1:-1] + C[:, :-2]
    f = T + 1e-6 * ca.sumsqr(d2)
    w = ca.vertcat(ca.vec(C), T)
    robust_rows, aux, robust_fun, p_all = [], ca.SX(0, 1), None, par
    if robust:
        spans = n_ctrl - DEGREE
        starts = ca.SX.sym("robust_starts", 2, (spans - 1) * len(robust))
        ends, energies = _robust_pendulums(C, T, par, n_ctrl, robust, starts)
        keep = [i * spans + s for i in range(len(robust)) for s in range(spans - 1)]
        # E_k <= s e_k, e_k = 2 (1 - cos A_k) a parameter, s the epigraph variable: fixed
        # at 1 for the hard bound, minimised by swing_robust_minmax (at a fixed T: f = s)
        ratio = ca.SX.sym("robust_ratio")
        e_ref = ca.SX.sym("robust_energy", len(robust))
        robust_rows = [ca.vec(ends[:, keep] - starts),
                       *[ROBUST_SCALE * (e - ratio * e_ref[k]) for k, e in enumerate(energies)]]
        aux = ca.vertcat(ca.vec(starts), ratio)
        p_all = ca.vertcat(par, e_ref)
        f = f + ratio
        ends1, energies1 = _robust_pendulums(C, T, par, n_ctrl, robust)
        robust_fun = ca.Function("plan_robust", [w, par],
                                 [ends1[:, keep], ca.vertcat(*energies1)])
    g_global = ca.vertcat(x_start - x0, *(sens if insensitive else []))
    g = ca.vertcat(g_global, ca.vec(G), *robust_rows)
    derivative_opts = {}
    if robust:  # rows after the grid and variables after w: CasADi's own derivatives
        derivatives = "casadi (swing_robust_L3)"
    else:
        hess_c, jac_c, derivatives = _point_kernels(rows)
        if hess_c is None:
            hess, jac = (_hess_lag(w, par, f, g_global, n_ctrl, n_grid, rows),
                         _jac_g(w, par, g_global, n_ctrl, n_grid, rows))
        else:
            hess, jac = _mapped_derivatives(w, par, f, g_global, n_ctrl, n_grid, hess_c,
                                            jac_c)
        derivative_opts = {"hess_lag": hess, "jac_g": jac}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": MAX_ITER, "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-6,
            **derivative_opts}
    opts.update(dict(extra_opts))
    solver = ca.nlpsol("min_time_plan", "ipopt",
                       {"x": ca.vertcat(w, aux), "p": p_all, "f": f, "g": g}, opts)
    return _Nlp(solver=solver, n_ctrl=n_ctrl, n_grid=n_grid, rows=rows,
                g_fun=ca.Function("plan_g", [w, par], [G * G_SCALE[list(rows)]]),
                derivatives=derivatives, robust_fun=robust_fun, n_aux=aux.numel())


def _quadrature_weights(n_grid: int) -> np.ndarray:
    """Weights (n_grid,) of int_0^1 f(tau) dtau on the uniform grid: composite Simpson if
    the number of intervals is even, else the trapezoid rule (``swing_insensitive``: on
    the default grid the condition is met to 2e-4 of its scale with Simpson, 9e-4 with
    the trapezoid rule, measured on s1_right at D = 1.7 s against a 1201-point rule)."""
    n_int = n_grid - 1
    if n_int % 2:
        wq = np.full(n_grid, 1.0 / n_int)
        wq[[0, -1]] *= 0.5
        return wq
    wq = np.where(np.arange(n_grid) % 2 == 1, 4.0, 2.0)
    wq[[0, -1]] = 1.0
    return wq / (3.0 * n_int)


@lru_cache(maxsize=8)
def _point_hessian(rows: tuple) -> ca.Function:
    """SX function (Z (10,), T, p, geo, mu (len(rows),)) -> the Hessian (11, 11) in
    (Z, T) of ``mu' g[rows] / G_SCALE[rows]``: one grid point's share of the
    Lagrangian (its constraints depend only on its jet Z and on T)."""
    Z, T = ca.SX.sym("Z", 10), ca.SX.sym("T")
    p, geo = ca.SX.sym("p", 4), ca.SX.sym("geo", N_GEO)
    mu = ca.SX.sym("mu", len(rows))
    _, g = _point_tau_function()(Z, T, p, geo)
    H = ca.hessian(ca.dot(mu, g[list(rows)] / G_SCALE[list(rows)]), ca.vertcat(Z, T))[0]
    return ca.Function("plan_point_hess", [Z, T, p, geo, mu], [H])


def _jet_maps(n_ctrl: int, n_grid: int) -> list:
    """P_j (11, 2 n_ctrl + 1) sparse, (Z_j, T) = P_j w for w = (vec(C), T):
    Z_j[2 k + c] = sum_i B_k[j, i] C[c, i], and vec(C)[2 i + c] = C[c, i]."""
    basis = _basis(n_ctrl, n_grid)
    n_w = 2 * n_ctrl + 1
    maps = []
    for j in range(n_grid):
        r, c, v = [10], [n_w - 1], [1.0]
        for k in range(5):
            for i in np.flatnonzero(basis[k][j]):
                for xy in (0, 1):
                    r.append(2 * k + xy)
                    c.append(2 * int(i) + xy)
                    v.append(float(basis[k][j, i]))
        maps.append(ca.DM.triplet(r, c, ca.DM(v), 11, n_w))
    return maps


@lru_cache(maxsize=8)
def _point_jacobian(rows: tuple) -> ca.Function:
    """SX function (Z (10,), T, p, geo) -> (g[rows] / G_SCALE[rows], its Jacobian
    (len(rows), 11) in (Z, T)): one grid point's constraint rows."""
    Z, T = ca.SX.sym("Z", 10), ca.SX.sym("T")
    p, geo = ca.SX.sym("p", 4), ca.SX.sym("geo", N_GEO)
    _, g = _point_tau_function()(Z, T, p, geo)
    gr = g[list(rows)] / G_SCALE[list(rows)]
    return ca.Function("plan_point_jac", [Z, T, p, geo], [gr, ca.jacobian(gr, ca.vertcat(Z, T))])


def _jac_g(w, par, g_global, n_ctrl: int, n_grid: int, rows: tuple) -> ca.Function:
    """IPOPT's constraint Jacobian, (x, p) -> (g, dg/dx): the global rows differentiated
    symbolically, each grid point's rows as ``J_j P_j`` (:func:`_point_jacobian`,
    :func:`_jet_maps`)."""
    p, geo = par[NX:NX + 4], par[NX + 4:]
    jp = _point_jacobian(rows)
    gs, Js = [g_global], [ca.jacobian(g_global, w)]
    for Pj in _jet_maps(n_ctrl, n_grid):
        zt = ca.mtimes(Pj, w)
        gj, Jj = jp(zt[:10], zt[10], p, geo)
        gs.append(gj)
        Js.append(ca.mtimes(Jj, Pj))
    return ca.Function("plan_jac_g", [w, par], [ca.vertcat(*gs), ca.vertcat(*Js)],
                       ["x", "p"], ["g", "jac_g_x"])


def _hess_lag(w, par, f, g_global, n_ctrl: int, n_grid: int, rows: tuple) -> ca.Function:
    """IPOPT's Hessian of the Lagrangian, (x, p, lam_f, lam_g) -> triu(H) (n_w, n_w).

    ``lam_f f + lam_global' g_global`` (the objective, the start jet and any other
    global rows: few terms) is differentiated symbolically; the pointwise rows add
    ``sum_j P_j' H_j P_j`` with ``H_j`` from :func:`_point_hessian` (the jets are
    linear in w, so this is exact)."""
    n_glob, nr = g_global.shape[0], len(rows)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", n_glob + nr * n_grid)
    p, geo = par[NX:NX + 4], par[NX + 4:]
    H = ca.hessian(lam_f * f + ca.dot(lam_g[:n_glob], g_global), w)[0]
    hp = _point_hessian(rows)
    for j, Pj in enumerate(_jet_maps(n_ctrl, n_grid)):
        zt = ca.mtimes(Pj, w)
        mu = lam_g[n_glob + j * nr:n_glob + (j + 1) * nr]
        H += ca.mtimes([Pj.T, hp(zt[:10], zt[10], p, geo, mu), Pj])
    return ca.Function("plan_hess_lag", [w, par, lam_f, lam_g], [ca.triu(H)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


@lru_cache(maxsize=8)
def _point_kernels(rows: tuple) -> tuple:
    """(hessian, jacobian, description): :func:`_point_hessian` and
    :func:`_point_jacobian` compiled to C (``crane_ctrl.compiled``, cached per user;
    ~4x faster than CasADi's SX virtual machine), or (None, None, why) when they
    cannot be compiled: the NLP then inlines them in SX (slower, same values)."""
    try:
        hess, jac = compiled.compiled_functions([_point_hessian(rows), _point_jacobian(rows)],
                                                "plan_point_derivatives")
    except CBackendError as exc:
        return None, None, f"SX, not compiled: {exc}"
    return hess, jac, "compiled C"


def _mapped_derivatives(w, par, f, g_global, n_ctrl: int, n_grid: int, hess_point: ca.Function,
                        jac_point: ca.Function) -> tuple:
    """IPOPT's Hessian of the Lagrangian (x, p, lam_f, lam_g) -> triu(H) and constraint
    Jacobian (x, p) -> (g, dg/dx), with the grid points' parts from the (compiled)
    point functions mapped over the grid and assembled with the jet maps:
    ``H = sum_j P_j' H_j P_j``, rows ``J_j P_j`` (exact: the jets are linear in w).
    The global rows (``g_global``, the objective: few terms) are differentiated
    symbolically."""
    n_w, n_glob = w.shape[0], g_global.shape[0]
    nr = jac_point.size1_out(0)
    lam_f_s, lam_glob_s = ca.SX.sym("lam_f"), ca.SX.sym("lam_glob", n_glob)
    glob_jac = ca.Function("plan_global_jac", [w, par], [g_global, ca.jacobian(g_global, w)])
    lagrangian = lam_f_s * f + ca.dot(lam_glob_s, g_global)
    glob_hess = ca.Function("plan_global_hess", [w, par, lam_f_s, lam_glob_s],
                            [ca.triu(ca.hessian(lagrangian, w)[0])])
    x, p = ca.MX.sym("x", n_w), ca.MX.sym("p", par.shape[0])
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_glob + nr * n_grid)
    P = ca.vertcat(*_jet_maps(n_ctrl, n_grid))  # (11 n_grid, n_w)
    zt = ca.reshape(ca.mtimes(P, x), 11, n_grid)
    model_p = ca.repmat(p[NX:NX + 4], 1, n_grid)
    geo = ca.repmat(p[NX + 4:], 1, n_grid)
    H_pts = hess_point.map(n_grid)(zt[:10, :], zt[10, :], model_p, geo,
                                   ca.reshape(lam_g[n_glob:], nr, n_grid))  # (11, 11 n_grid)
    H = glob_hess(x, p, lam_f, lam_g[:n_glob]) + ca.triu(
        ca.mtimes(P.T, ca.mtimes(ca.diagcat(*ca.horzsplit(H_pts, 11)), P)))
    g_pts, J_pts = jac_point.map(n_grid)(zt[:10, :], zt[10, :], model_p, geo)
    g0, J0 = glob_jac(x, p)
    J = ca.vertcat(J0, ca.mtimes(ca.diagcat(*ca.horzsplit(J_pts, 11)), P))
    hess = ca.Function("plan_hess_lag", [x, p, lam_f, lam_g], [H],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    jac = ca.Function("plan_jac_g", [x, p], [ca.vertcat(g0, ca.vec(g_pts)), J], ["x", "p"],
                      ["g", "jac_g_x"])
    return hess, jac


def _g_bounds(limits: PlannerLimits, geom: CableGeometry, params: Params, theta_env: float):
    lo_T, hi_T = limits.tension_band(geom)
    tau = limits.torque_bound(geom)
    P = limits.power_max if limits.power_max is not None else np.inf
    v2 = limits.v_max**2 if limits.v_max is not None else np.inf
    a2 = limits.a_max**2 if limits.a_max is not None else np.inf
    lo_s, hi_s = (lo_T, hi_T) if limits.split_cart_mass else (-np.inf, np.inf)
    cart = -np.inf if limits.cart_link_floor is None else limits.cart_link_floor * params.g
    lo = [lo_T, lo_T, -theta_env, -tau, -tau, -P, -P, -np.inf, -np.inf, -np.inf,
          LINK_TENSION_FLOOR * params.g, *(lo_s,) * 4, cart]
    hi = [hi_T, hi_T, theta_env, tau, tau, P, P, 0.0, v2, a2, np.inf, *(hi_s,) * 4, np.inf]
    return np.array(lo), np.array(hi)


def _describe(name: str, lo: float, hi: float) -> str:
    what = {"T1": "cable 1 tension", "T2": "cable 2 tension", "theta": "swing theta",
            "tau1": "winch 1 torque", "tau2": "winch 2 torque", "P1": "winch 1 power",
            "P2": "winch 2 power", "ceiling": "cart height below the ceiling",
            "speed2": "cart speed^2", "accel2": "cart acceleration^2",
            "link": "payload ypdd + g (link in tension)",
            "T1_split_lo": "cable 1 tension at the lightest cart of split_cart_mass",
            "T2_split_lo": "cable 2 tension at the lightest cart of split_cart_mass",
            "T1_split_hi": "cable 1 tension at the heaviest cart of split_cart_mass",
            "T2_split_hi": "cable 2 tension at the heaviest cart of split_cart_mass",
            "cart_link": "cart acceleration + g along the link"}[name]
    return f"{what} in [{lo:.4g}, {hi:.4g}]"


# --------------------------------------------------------------- the reference
@dataclass(frozen=True, eq=False)
class PlannedTransfer:
    """A planned move as a Reference: ``at(t) -> (x_d (6,), u_d (2,))``.

    Under the loop's zero-order hold (period ``Ts``) the input ``U[k]`` applied over
    ``[t0 + k Ts, t0 + (k+1) Ts)`` takes the nominal plant exactly through ``X[k]``
    to ``X[N]``, at rest at the target. Before ``t0`` it returns ``X[0]`` with the
    holding input, from ``t0 + N Ts`` on the target at rest with the holding input.

    Attributes
    ----------
    X : (N + 1, 6) array, states at the samples;  U : (N, 2) array, held inputs
    Ts : float;  t0 : float;  params : Params (the model planned for)
    T_min_time : float, the continuous minimum time of stage 1 (s)
    duration : float, ``N Ts`` (s)
    stats : dict, solver and check figures (see :func:`plan_transfer`)
    """

    X: np.ndarray
    U: np.ndarray
    Ts: float
    t0: float
    params: Params
    T_min_time: float
    stats: dict
    spline: np.ndarray  # (2, n_ctrl) control points of the continuous plan (duration T_min_time)

    @property
    def duration(self) -> float:
        return self.U.shape[0] * self.Ts

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def interval(self, t: float) -> int | None:
        """The sample k whose input ``U[k]`` is held at time t, None before ``t0`` and
        from ``t0 + N Ts`` on."""
        k = math.floor((float(t) - self.t0) / self.Ts + 1e-9)
        return int(k) if 0 <= k < self.U.shape[0] else None

    def at(self, t: float):
        """(x_d (6,), u_d (2,)) at time t (exact at the samples; between samples the
        state is integrated from the last sample with its held input)."""
        t = float(t)
        s = (t - self.t0) / self.Ts
        if s < 0:
            return self.X[0].copy(), model.holding_input(self.X[0], self.params)
        k = self.interval(t)
        if k is None:
            return self.X[-1].copy(), model.holding_input(self.X[-1], self.params)
        frac = s - k
        if frac < 1e-9:
            return self.X[k].copy(), self.U[k].copy()
        x = _integrate(self.X[k], self.U[k], self.params, frac * self.Ts)
        return x, self.U[k].copy()

    def save(self, path) -> None:
        """Write the plan to ``path`` atomically (NumPy .npz: ``X``, ``U`` and ``spline``
        bit for bit; ``Ts``, ``t0``, the model, ``T_min_time`` and the stats as JSON, the
        stats' non-finite numbers as null): :meth:`load` returns the same reference."""
        import json
        import os

        from .report import _jsonable

        path = Path(path)
        meta = {"Ts": self.Ts, "t0": self.t0, "params": asdict(self.params),
                "T_min_time": self.T_min_time, "stats": _jsonable(self.stats)}
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as fh:
                np.savez(fh, X=self.X, U=self.U, spline=self.spline,
                         meta=np.array(json.dumps(meta, allow_nan=False)))
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)  # nothing left behind by a failed write

    @classmethod
    def load(cls, path) -> PlannedTransfer:
        """The plan :meth:`save` wrote to ``path``."""
        import json

        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            return cls(X=z["X"], U=z["U"], Ts=meta["Ts"], t0=meta["t0"],
                       params=Params(**meta["params"]), T_min_time=meta["T_min_time"],
                       stats=meta["stats"], spline=z["spline"])

    def continuous_at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The stage-1 continuous plan (duration ``T_min_time``) at times t (N,):
        (X (N, 6), U (N, 2))."""
        from .refs import flat_batch

        t = np.atleast_1d(np.asarray(t, dtype=float)) - self.t0
        return flat_batch(_jets(self.spline, self.T_min_time, t), self.params)


def _integrate(x, u, params: Params, h: float, steps: int = 10) -> np.ndarray:
    rk4 = model.function("rk4_step")
    p = params.vector()
    for _ in range(steps):
        x = rk4(x, u, p, h / steps)
    return np.asarray(x).ravel()


@lru_cache(maxsize=4)
def _sample_jac(Ts: float, substeps: int) -> ca.Function:
    """(x, u, p) -> (x_next, d x_next / dx, d x_next / du) of the plant's sample."""
    from .plant import sample_function

    F = sample_function(Ts, substeps).expand()
    x, u, p = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("p", 4)
    xn = F(x, u, p)
    return ca.Function("sample_jac", [x, u, p], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])


@lru_cache(maxsize=16)
def _simulator(Ts: float, substeps: int, N: int) -> tuple:
    """(sim: (x0, U (2, N), p) -> X (6, N) after each sample, jac: mapped sample_jac)."""
    from .plant import sample_function

    F = sample_function(Ts, substeps).expand()
    return F.mapaccum("plan_sim", N, [0], [0]), _sample_jac(Ts, substeps).map(N)


def _simulate(x0, U, params: Params, Ts: float, substeps: int) -> np.ndarray:
    """States (N + 1, 6) of the sampled plant from x0 under the held inputs U (N, 2)."""
    sim, _ = _simulator(float(Ts), int(substeps), U.shape[0])
    X = np.asarray(sim(x0, U.T, params.vector())).T
    return np.vstack([x0, X])


def _exact_zoh(x0, x_target, U0, params: Params, Ts: float, substeps: int,
               max_iter: int = 10, tol: float = 1e-11):
    """Minimum-norm change of U0 (N, 2) that ends exactly at x_target (Gauss-Newton)."""
    N = U0.shape[0]
    _, jac = _simulator(float(Ts), int(substeps), N)
    p = params.vector()
    P = np.tile(p[:, None], (1, N))
    U = U0.copy()
    for it in range(max_iter + 1):
        X = _simulate(x0, U, params, Ts, substeps)
        e = X[N] - x_target
        if np.max(np.abs(e)) < tol:
            return X, U, it
        if it == max_iter:
            break
        _, A, B = jac(X[:-1].T, U.T, P)
        A = np.asarray(A).reshape(NX, N, NX).transpose(1, 0, 2)  # A[k] (6, 6)
        B = np.asarray(B).reshape(NX, N, NU).transpose(1, 0, 2)  # B[k] (6, 2)
        S = np.eye(NX)
        J = np.empty((NX, N, NU))
        for k in range(N - 1, -1, -1):  # d x_N / d u_k = A_{N-1} ... A_{k+1} B_k
            J[:, k, :] = S @ B[k]
            S = S @ A[k]
        Jm = J.reshape(NX, N * NU)
        dU = -Jm.T @ np.linalg.solve(Jm @ Jm.T, e)
        U = U + dU.reshape(N, NU)
    raise PlannerError(f"the zero-order-hold correction did not reach the target: terminal "
                       f"error {np.max(np.abs(e)):.3g} after {max_iter} Gauss-Newton steps",
                       constraint="zoh")


# ------------------------------------------------------------------ the planner
def plan_transfer(x0, target, params: Params, geom: CableGeometry | None = None,
                  limits: PlannerLimits | None = None, *, Ts: float = 0.01,
                  substeps: int = 10, t0: float = 0.0, duration: float | None = None,
                  n_ctrl: int = N_CTRL, n_grid: int = N_GRID,
                  guess_path: tuple | None = None) -> PlannedTransfer:
    """The fastest rest-to-rest transfer from the state x0 to rest at the cart position target.

    Parameters
    ----------
    x0 : (6,) array_like
        Initial state ``[x_R, xdot_R, y_R, ydot_R, theta, thetadot]`` (an initial
        swing is allowed; the cart may move).
    target : (2,) array_like
        Cart rest position ``(x_R, y_R)`` at the end (payload hanging, theta = 0).
    params : Params
        The model planned for (the controller's model).
    geom : CableGeometry, optional (default geometry)
    limits : PlannerLimits, optional (defaults)
    Ts, substeps : the loop's sample period and the plant's RK4 substeps per
        sample (the zero-order-hold stage uses exactly this discretisation).
    t0 : float, start time (s).
    duration : float, optional
        Fix the move's duration (s) instead of minimising it (a feasibility
        problem; for comparisons at equal duration).
    n_ctrl, n_grid : spline control points and constraint grid size. On any grid,
        tension dips between the grid points are tightened and re-solved on the same
        NLP (``stats["dip_rounds"]``). With the defaults (``N_CTRL``, ``N_GRID``) a
        plan whose sampled tensions still leave ``[T_min, T_max]``, or whose winch
        torque or power the re-solves left above its limit by more than DIP_LIMIT_TOL
        of it, is re-planned with ``N_CTRL_FINE``, ``N_GRID_FINE`` started from it, one
        that IPOPT does not solve from scratch (``stats["refined"]``).
    guess_path : (t (N,), path (N, 2)), optional
        With ``limits.swing_robust_minmax``: a payload path (m) at times t in [0,
        duration] (e.g. a ZVD-shaped move's) that the min-max solve also starts from;
        it always starts from the plain plan at ``duration`` (or, if none exists, the
        straight-line guess) and keeps the start with the lower worst ratio.

    Returns
    -------
    PlannedTransfer
        ``stats``: ``solve_time`` (s, stage 1 IPOPT), ``zoh_time`` (s),
        ``iterations`` (all IPOPT solves of the final grid), ``dip_rounds``,
        ``dip_resolve_failed``, ``dip_violations`` (the tension rows the dense check
        left more than half the margin outside the band, name -> excess in N; the winch
        rows are never left above their limit: PlannerError "winch"), ``warm_started``,
        ``n_ctrl``, ``n_grid``,
        ``retried_from_coarse``, ``first_solve`` (IPOPT's ``iterations`` and
        ``status`` from the first start: a stall ends at MAX_ITER iterations or
        MAX_RESTO_ITER successive restoration iterations), ``feasible_start`` (the fixed
        duration, s, the
        minimum-time solve was started from, None if not needed),
        ``duration_bisection`` (fixed-duration solves of the bisection that found the
        duration when the minimum-time solve stalled from every start; 0 if none: then
        the plan is the shortest feasible fixed-duration move to 1 %), ``status``,
        ``zoh_iterations``, ``derivatives``
        (how the NLP's Hessian and Jacobian were evaluated: "compiled C", or SX with
        the reason it was not compiled),
        ``naive_zoh_error`` (m, the
        payload miss at the end of sampling the continuous input at ``t_k``),
        ``tension_range`` (min, max over the samples of the per-sample plan),
        ``peaks`` (|theta|, |tau|, |power| of the continuous plan on a fine grid),
        ``ceiling_replans`` (m: by how much each sampled plan before the returned one
        passed the ceiling, re-planned below a ceiling lowered by that much plus
        CEILING_REPLAN_MARGIN; [] if none; PlannerError "ceiling" after
        CEILING_REPLANS);
        with ``limits.swing_robust_L3``, ``robust_residuals`` (rad, the NLP's residual
        swing amplitude per factor, of the continuous plan) and ``robust_ratio`` (the
        epigraph variable s: max_k E_k / (2 (1 - cos A_k))); with
        ``swing_robust_minmax``, ``robust_starts`` (start -> its optimum's s, or why it
        failed) and ``robust_start`` (the start kept).

    Raises
    ------
    PlannerError (a ValueError)
        When no transfer satisfies the limits, naming the constraint (``constraint``
        "winch": the dense check could not bring a winch torque or power back within
        DIP_LIMIT_TOL of its limit between the grid points, on either grid).
    ValueError
        For malformed inputs.
    """
    if not isinstance(params, Params):
        raise ValueError(f"params must be a crane_ctrl.model.Params; got {type(params).__name__}")
    geom = geom if geom is not None else CableGeometry()
    if not isinstance(geom, CableGeometry):
        raise ValueError(f"geom must be a CableGeometry; got {type(geom).__name__}")
    limits = limits if limits is not None else PlannerLimits()
    if not isinstance(limits, PlannerLimits):
        raise ValueError(f"limits must be a PlannerLimits; got {type(limits).__name__}")
    x0 = model.as_vector(x0, NX, "x0")
    target = model.as_vector(target, 2, "target")
    if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a finite positive number; got {Ts!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer; got {substeps!r}")
    if not abs(x0[4]) < math.pi / 2:
        raise ValueError(f"x0 theta must be in (-pi/2, pi/2) rad; got {x0[4]!r}")
    if duration is not None and not (isinstance(duration, (int, float))
                                     and T_BOUNDS[0] <= duration <= T_BOUNDS[1]):
        raise ValueError(f"duration must be a number in [{T_BOUNDS[0]}, {T_BOUNDS[1]}] s; "
                         f"got {duration!r}")
    if limits.swing_robust_minmax and duration is None:
        raise ValueError("PlannerLimits.swing_robust_minmax minimises the residual swing at "
                         "a fixed duration: pass duration= (s); got duration=None")
    if guess_path is not None:
        guess_path = _check_guess_path(guess_path, duration)
    _check_endpoints(x0, target, params, geom, limits)
    move = _Move(x0, target, params, geom, limits, None if duration is None else float(duration))
    sampling, sizes = (float(Ts), substeps, float(t0)), (int(n_ctrl), int(n_grid))
    plan = _plan_move(move, sampling, *sizes, guess_path)
    # the continuous plan keeps the ceiling on its grid, but between its grid points and
    # after the zero-order-hold stage's correction the samples can pass it (up to 0.6 mm
    # on weighed split-robust moves since stage 2 pads the plan; 17 mm when it stretched
    # it): re-plan below a ceiling lowered by the excess until the samples keep it
    excesses = []
    while (excess := _ceiling_excess(plan.X, geom, limits)) > 0.0:
        excesses.append(excess)
        if len(excesses) > CEILING_REPLANS:
            raise PlannerError(f"the sampled plan passes the ceiling by {excess:.3g} m after "
                               f"{CEILING_REPLANS} re-plans below a lowered ceiling",
                               constraint="ceiling")
        move = replace(move, limits=replace(
            move.limits, ceiling_clearance=move.limits.ceiling_clearance + excess
            + CEILING_REPLAN_MARGIN))
        # from the plan it corrects (mm off the lowered ceiling), not the straight line
        plan = _plan_move(move, sampling, *sizes, guess_path, start=plan)
    plan.stats["ceiling_replans"] = excesses  # each re-plan's excess (m); [] if none
    return plan


def _ceiling_excess(X: np.ndarray, geom: CableGeometry, limits: PlannerLimits) -> float:
    """m by which the samples X (N + 1, 6) of a plan pass the ceiling (<= 0: below it)."""
    c0, c1 = _ceiling_line(geom, limits)
    return float(np.max(X[:, 2] - (c0 + c1 * X[:, 0])))


def _plan_move(move: _Move, sampling: tuple, n_ctrl: int, n_grid: int,
               guess_path, start: PlannedTransfer | None = None) -> PlannedTransfer:
    """Stages 1 and 2 of :func:`plan_transfer` for a checked request; stage 1 from the
    continuous plan of ``start`` (a plan of a nearby request) if given."""
    cont = None if start is None else _Continuous(C=start.spline, T=start.T_min_time,
                                                  stats={})
    if (n_ctrl, n_grid) != (N_CTRL, N_GRID):
        return _sampled_plan(move, _stage1(move, n_ctrl, n_grid, guess_path, cont),
                             *sampling)
    try:
        plan = _stage1(move, N_CTRL, N_GRID, guess_path, cont)
    except PlannerError as exc:
        if exc.constraint is not None:
            raise
        plan = None  # IPOPT found nothing: the accurate setting decides, from scratch
    if plan is not None:
        try:
            return _sampled_plan(move, plan, *sampling)
        except PlannerError as exc:
            if exc.constraint not in ("tension", "winch"):
                raise
    # the dense check of the sampled plan failed (the tensions dip between the grid
    # points, or a winch row is left above its limit between them): re-plan with the
    # accurate setting, started from the default solution (or,
    # without one, as on the default grid: the min-max plan from its starts)
    fine = _stage1(move, N_CTRL_FINE, N_GRID_FINE, guess_path, cont) if plan is None else \
        _continuous_plan(move, N_CTRL_FINE, N_GRID_FINE, start=plan)
    for key in ("robust_start", "robust_starts"):  # the min-max start that led here
        if plan is not None and key in plan.stats:
            fine.stats[key] = plan.stats[key]
    ref = _sampled_plan(move, fine, *sampling)
    ref.stats["refined"] = True
    return ref


def _check_guess_path(guess_path, duration) -> tuple:
    try:
        t, path = (np.asarray(a, dtype=float) for a in guess_path)
    except (TypeError, ValueError):
        raise ValueError("guess_path must be (t (N,), path (N, 2)) arrays; got "
                         f"{type(guess_path).__name__}") from None
    if duration is None or t.ndim != 1 or t.size < 2 or path.shape != (t.size, 2) or \
            not (np.all(np.isfinite(t)) and np.all(np.isfinite(path))):
        raise ValueError("guess_path must be finite (t (N,), path (N, 2)) arrays with a fixed "
                         f"duration; got t {t.shape}, path {path.shape}, duration {duration!r}")
    return t, path


def _stage1(move: _Move, n_ctrl: int, n_grid: int, guess_path=None,
            start: _Continuous | None = None) -> _Continuous:
    """The continuous plan: :func:`_continuous_plan` (from ``start`` if given), or with
    ``swing_robust_minmax`` the best of its solves from the plain plan at the same
    duration (or the straight-line guess if there is none) and from ``guess_path``
    (PlannerError if all fail)."""
    limits = move.limits
    if not limits.swing_robust_minmax:
        return _continuous_plan(move, n_ctrl, n_grid, start=start)
    plain_limits = PlannerLimits(**{**asdict(limits), "swing_robust_L3": (),
                                    "swing_robust_residual": 0.01,
                                    "swing_robust_minmax": False})
    starts, tried = [], {}
    try:
        starts.append(("plain plan", _continuous_plan(
            _Move(move.x0, move.target, move.params, move.geom, plain_limits, move.duration),
            n_ctrl, n_grid)))
    except PlannerError as exc:
        tried["plain plan"] = f"no plain plan: {exc}"
        starts.append(("straight line", None))
    if guess_path is not None:
        t, path = guess_path
        w = _fit_path(move, n_ctrl, t / move.duration, path.T, move.duration)
        starts.append(("guess_path", _Continuous(C=w[:-1].reshape(n_ctrl, 2).T.copy(),
                                                 T=move.duration, stats={})))
    best, error = None, None
    for label, start in starts:
        try:
            plan = _continuous_plan(move, n_ctrl, n_grid, start=start)
        except PlannerError as exc:
            tried[label], error = f"failed: {exc}", exc
            continue
        tried[label] = plan.stats["robust_ratio"]
        if best is None or plan.stats["robust_ratio"] < best[1].stats["robust_ratio"]:
            best = (label, plan)
    if best is None:
        raise error
    best[1].stats.update(robust_start=best[0], robust_starts=tried)
    return best[1]


@dataclass(frozen=True)
class _Move:
    """A checked planning request (the arguments of :func:`plan_transfer`)."""

    x0: np.ndarray
    target: np.ndarray
    params: Params
    geom: CableGeometry
    limits: PlannerLimits
    duration: float | None

    @property
    def theta_envelope(self) -> float:
        return max(self.limits.theta_max, abs(float(self.x0[4])))

    @property
    def p_start(self) -> np.ndarray:
        th = float(self.x0[4])
        return self.x0[[0, 2]] + self.params.L3 * np.array([math.sin(th), -math.cos(th)])

    @property
    def p_end(self) -> np.ndarray:
        return self.target - np.array([0.0, self.params.L3])

    @property
    def x_target(self) -> np.ndarray:
        return np.array([self.target[0], 0.0, self.target[1], 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class _Continuous:
    """Stage 1's solution: control points C (2, n_ctrl), duration T, IPOPT figures."""

    C: np.ndarray
    T: float
    stats: dict


class _Problem:
    """One NLP instance of a move on (n_ctrl, n_grid): parameters and bounds."""

    def __init__(self, move: _Move, n_ctrl: int, n_grid: int, max_iter: int | None = None):
        lbg_pt, ubg_pt = _g_bounds(move.limits, move.geom, move.params, move.theta_envelope)
        rows = tuple(int(i) for i in np.flatnonzero(np.isfinite(lbg_pt) | np.isfinite(ubg_pt)))
        split = move.limits.split_cart_mass
        if split and split[0] <= move.params.M <= split[1]:
            # the planned split lies between the extreme ones, and the tensions are linear
            # in the cart mass with the same band on both: the extreme splits' rows bound
            # the planned split's, so its rows T1, T2 leave the NLP (1134 -> 972 rows; over
            # 32 weighed plans 8 % fewer IPOPT iterations and 25-30 % less CPU)
            rows = tuple(i for i in rows if G_NAMES[i] not in ("T1", "T2"))
        self.lbg_pt, self.ubg_pt = lbg_pt[list(rows)], ubg_pt[list(rows)]
        ins = bool(move.limits.swing_insensitive)
        robust = move.limits.swing_robust_L3
        extra = () if robust else _EXTRA
        if move.limits.split_cart_mass:
            extra = (*extra, ("ipopt.nlp_scaling_max_gradient", SPLIT_SCALING_MAX_GRADIENT))
        if move.limits.swing_robust_minmax:  # an optimum inside a narrow feasible set
            extra = (*extra, ("ipopt.max_iter", MINMAX_MAX_ITER))
        if max_iter is not None:
            extra = (*extra, ("ipopt.max_iter", int(max_iter)))
        self.nlp = _nlp(n_ctrl, n_grid, rows, extra, ins, robust)
        self.move, self.n = move, n_ctrl
        self.par = np.concatenate([move.x0, move.params.vector(),
                                   _geo_vector(move.geom, move.limits, move.params)])
        self.n_eq = n_eq = NX + N_INSENSITIVE * ins
        scale = G_SCALE[list(rows)]
        self.lbg = np.concatenate([np.zeros(n_eq), np.tile(self.lbg_pt / scale, n_grid)])
        self.ubg = np.concatenate([np.zeros(n_eq), np.tile(self.ubg_pt / scale, n_grid)])
        self.p_solver = self.par
        if robust:  # shooting defects = 0; end energy <= s 2 (1 - cos A_k) (amplitude A_k)
            self.e_ref = np.array([2 * (1 - math.cos(a)) for a in move.limits.robust_bounds()])
            self.p_solver = np.concatenate([self.par, self.e_ref])
            n_def = self.nlp.n_aux - 1
            self.lbg = np.concatenate([self.lbg, np.zeros(n_def), np.full(len(robust), -np.inf)])
            self.ubg = np.concatenate([self.ubg, np.zeros(n_def), np.zeros(len(robust))])
        self.lbx = np.full(2 * n_ctrl + 1, -np.inf)
        self.ubx = np.full(2 * n_ctrl + 1, np.inf)
        self.lbx[-1], self.ubx[-1] = T_BOUNDS
        if move.duration is not None:
            self.lbx[-1] = self.ubx[-1] = move.duration
        # rest at the end; w[2 i + c] = C[c, i] is the row-major order of the (n_ctrl, 2) mask
        self.end_mask = _end_rest_mask(n_ctrl)
        pinned = np.flatnonzero(self.end_mask.ravel())
        self.lbx[pinned] = self.ubx[pinned] = np.tile(move.p_end, n_ctrl)[pinned]

    def solve(self, w0: np.ndarray) -> tuple[np.ndarray, dict]:
        if self.move.duration is not None:
            w0 = w0.copy()
            w0[-1] = self.move.duration
        lbx, ubx, n_aux = self.lbx, self.ubx, self.nlp.n_aux
        if n_aux:  # the multiple-shooting states, started on the pendulums of w0, and s
            ends, _ = self.nlp.robust_fun(w0, self.par)
            minmax = self.move.limits.swing_robust_minmax
            s0 = self.robust_ratio(w0) if minmax else 1.0
            w0 = np.concatenate([w0, np.asarray(ends).ravel(order="F"), [s0]])
            lbx = np.concatenate([lbx, np.full(n_aux - 1, -np.inf), [0.0 if minmax else 1.0]])
            ubx = np.concatenate([ubx, np.full(n_aux - 1, np.inf), [np.inf if minmax else 1.0]])
        sol = self.nlp.solver(x0=w0, p=self.p_solver, lbx=lbx, ubx=ubx, lbg=self.lbg,
                              ubg=self.ubg)
        return np.asarray(sol["x"]).ravel()[:self.lbx.size], dict(self.nlp.solver.stats())

    def guess(self) -> np.ndarray:
        return _initial_guess(self.move, self.n)

    def refit(self, C: np.ndarray, T: float) -> np.ndarray:
        """The start w (C, T) on this problem's spline closest (least squares) to C."""
        n = self.n
        tau = np.linspace(0.0, 1.0, 8 * n)
        path = _basis_at(C.shape[1], tau)[0] @ C.T
        Cf = np.linalg.lstsq(_basis_at(n, tau)[0], path, rcond=None)[0]
        Cf[self.end_mask] = np.broadcast_to(self.move.p_end, Cf.shape)[self.end_mask]
        return np.concatenate([Cf.ravel(), [T]])

    def robust_residuals(self, w) -> np.ndarray:
        """Residual amplitudes (rad) at the factors of swing_robust_L3 (the NLP's RK4)."""
        E = np.asarray(self.nlp.robust_fun(w, self.par)[1]).ravel()
        return np.arccos(np.clip(1 - 0.5 * E, -1.0, 1.0))

    def robust_ratio(self, w) -> float:
        """max_k E_k / (2 (1 - cos A_k)): the epigraph variable s that w needs."""
        E = np.asarray(self.nlp.robust_fun(w, self.par)[1]).ravel()
        return float(np.max(E / self.e_ref))

    def result(self, w, st, **extra) -> _Continuous:
        limits = self.move.limits
        robust = self.nlp.robust_fun is not None
        if not st["success"]:
            A = self.robust_residuals(w) if robust else None
            if robust and not limits.swing_robust_minmax and \
                    np.any(A > 1.001 * np.array(limits.robust_bounds())):
                raise PlannerError(
                    f"no transfer found (IPOPT: {st['return_status']}): the closest motion "
                    f"leaves residual swings {np.array2string(A, precision=4)} rad at link "
                    f"lengths L3 x {limits.swing_robust_L3}, above swing_robust_residual = "
                    f"{limits.swing_robust_residual} rad", constraint="swing_robust")
            raise _infeasible(self.nlp, w, self.par, self.lbg_pt, self.ubg_pt,
                              st["return_status"])
        if robust:
            extra["robust_residuals"] = tuple(float(a) for a in self.robust_residuals(w))
            extra["robust_ratio"] = self.robust_ratio(w)
        Ct = w[:-1].reshape(self.n, 2).copy()
        Ct[self.end_mask] = np.broadcast_to(self.move.p_end, Ct.shape)[self.end_mask]
        C = Ct.T.copy()
        stats = {"iterations": st["iter_count"], "status": st["return_status"],
                 "n_ctrl": self.n, "n_grid": self.nlp.n_grid, "retried_from_coarse": False,
                 "derivatives": self.nlp.derivatives,
                 **extra}
        return _Continuous(C=C, T=float(w[-1]), stats=stats)


def _continuous_plan(move: _Move, n_ctrl: int, n_grid: int,
                     start: _Continuous | None = None) -> _Continuous:
    """Stage 1: the minimum-time spline on (n_ctrl, n_grid), from ``start`` (a solution
    on another grid, refitted) or the straight-line guess. When IPOPT stalls from it
    (:func:`_from_feasible_moves`): the minimum-time solve from fixed-duration moves, then
    from the coarse solution, then from the shortest fixed duration a bisection finds.
    PlannerError naming the constraint when none is found.

    Why that order: on weighed moves the solve from the coarse solution was the one that
    stalled for long (s5_long_left at 4 kg: 150 iterations, 6.2 s, after which the first
    fixed-duration start solved it in 0.2 s). Over 32 weighed plans (2026-12-17, two
    interleaved runs each) the coarse-first order took 36.9 / 32.4 s, the longest plan
    6.2 / 6.5 s; this order 24.8 / 24.8 s, the longest 3.1 s, with the same minimum
    times. The robust problems (``swing_robust_L3``) and the fixed-duration ones keep the
    coarse restart only."""
    prob = _Problem(move, n_ctrl, n_grid)
    tic = time.perf_counter()
    w0 = prob.guess() if start is None else prob.refit(start.C, start.T)
    w, st = prob.solve(w0)
    retried, first = False, {"iterations": st["iter_count"], "status": st["return_status"]}
    how = None
    min_time = move.duration is None and not move.limits.swing_robust_L3

    def coarse_restart():
        # solve the coarse problem and start this one from its motion (None: the coarse
        # solve stalled too)
        nonlocal retried
        coarse = _Problem(move, *COARSE)
        wc, stc = coarse.solve(coarse.guess())
        if not stc["success"]:
            return None
        retried = True
        return prob.solve(prob.refit(wc[:-1].reshape(COARSE[0], 2).T, float(wc[-1])))

    restart = coarse_restart if (n_ctrl, n_grid) != COARSE else None
    if not st["success"] and min_time:
        w, st, how = _from_feasible_moves(prob, w, st, restart)
    elif not st["success"] and restart is not None:
        w, st = restart() or (w, st)
    plan = prob.result(w, st, warm_started=start is not None)
    plan = _tighten_dips(prob, plan)
    plan.stats["retried_from_coarse"] = retried
    plan.stats["first_solve"] = first  # IPOPT's iterations and status from the first start
    plan.stats.update(how or {"feasible_start": None, "duration_bisection": 0})
    plan.stats["solve_time"] = time.perf_counter() - tic
    return plan


def _from_feasible_moves(prob: _Problem, w: np.ndarray, st: dict,
                         before_bisection=None) -> tuple:
    """(w, st, how) when the minimum-time solve stalled from the guess: the minimum-time
    solve started from a move of fixed duration D, for D the
    FEASIBLE_START_FACTORS times the straight-line guess's duration in turn (a
    fixed-duration move is an easy feasibility problem); if it stalls from each,
    ``before_bisection()`` if given (the coarse restart: (w, st), or None); if that does
    not converge either, the shortest fixed duration found by bisection (to
    DURATION_BISECTION_TOL) below the
    first D that converged, each solve started from the last feasible motion (the spline
    is in tau = t / T, so a motion at one duration starts another), and the minimum-time
    solve from it if that converges shorter. ``how`` (a dict for the plan's stats:
    ``feasible_start``, the duration started from, and ``duration_bisection``, the number
    of bisection solves, 0 if none), or None with the stalled (w, st) when no
    fixed-duration move converges either. IPOPT's stall is not a proof that no
    transfer exists."""
    move = prob.move

    def fixed(D, w_start=None, max_iter=None):
        fp = _Problem(_Move(move.x0, move.target, move.params, move.geom, move.limits, D),
                      prob.n, prob.nlp.n_grid, max_iter)
        return fp.solve(fp.guess() if w_start is None else w_start)

    T_guess = float(prob.guess()[-1])
    first = None  # the first fixed-duration move that converged: the bisection's top
    for factor in FEASIBLE_START_FACTORS:
        D = factor * T_guess
        wf, stf = fixed(D)
        if not stf["success"]:
            continue
        w_try, st_try = prob.solve(wf)
        if st_try["success"]:
            return w_try, st_try, {"feasible_start": D, "duration_bisection": 0}
        first = first or (D, wf, stf)
    if before_bisection is not None:
        restarted = before_bisection()
        if restarted is not None:
            w, st = restarted
            if st["success"]:
                return w, st, None
    if first is None:
        return w, st, None
    D_hi, w_hi, st_hi = first
    lo, solves = 0.25 * D_hi, 0
    while D_hi - lo > DURATION_BISECTION_TOL * D_hi:
        D = 0.5 * (lo + D_hi)
        wf, stf = fixed(D, np.concatenate([w_hi[:-1], [D]]), BISECTION_MAX_ITER)
        solves += 1
        if stf["success"]:
            D_hi, w_hi, st_hi = D, wf, stf
        else:
            lo = D
    how = {"feasible_start": D_hi, "duration_bisection": solves}
    w_try, st_try = prob.solve(w_hi)
    if st_try["success"] and w_try[-1] <= D_hi:
        return w_try, st_try, how
    return w_hi, st_hi, how


def _check_points(n_ctrl: int, n_grid: int) -> tuple[np.ndarray, np.ndarray]:
    """The dense check's points in tau: DIP_SAMPLES per interval of the constraint grid
    (its points among them), and the spline's interior knots."""
    return (np.linspace(0.0, 1.0, DIP_SAMPLES * (n_grid - 1) + 1),
            np.unique(_knots(n_ctrl))[1:-1])


@lru_cache(maxsize=8)
def _check_basis(n_ctrl: int, n_grid: int) -> tuple:
    """:func:`_basis_at` at the dense check's points (:func:`_check_points`, in order):
    the same for every plan on this grid."""
    return _basis_at(n_ctrl, np.concatenate(_check_points(n_ctrl, n_grid)))


def _check_g(C, T, params, geom, limits, n_ctrl: int, n_grid: int) -> np.ndarray:
    """:func:`_dense_g` at the dense check's points (:func:`_check_points`, in order:
    the samples, then the knots) of the plan (C, T) on the spline of n_ctrl points."""
    return _dense_g(C, T, params, geom, limits,
                    np.concatenate(_check_points(n_ctrl, n_grid)) * T,
                    _check_basis(n_ctrl, n_grid))


def _interval_excess(move: _Move, plan: _Continuous, names: list, lo, hi, n_ctrl: int,
                     n_grid: int) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), each (len(names), n_grid - 1): by how much the rows G_NAMES[names] of
    the continuous plan leave [lo, hi] (columns (len(names), 1)) below and above in each
    interval of the constraint grid (<= 0: inside). Sampled at DIP_SAMPLES points per
    interval and at the spline's interior knots: the plan's fifth derivative jumps there,
    so the torque has a corner, where the optimum puts its peaks (a 2.5 kg split-robust
    s5_long_left: 5.383 N m at the knot 13/25, about 5.36 N m at the nearest sample)."""
    nt = len(names)
    t, knots = _check_points(n_ctrl, n_grid)
    span = np.minimum((knots * (n_grid - 1)).astype(int), n_grid - 2)
    G = _check_g(plan.C, plan.T, move.params, move.geom, move.limits, n_ctrl, n_grid)[names]
    Gu, Gk = G[:, :t.size], G[:, t.size:]
    low = (lo - Gu)[:, :-1].reshape(nt, n_grid - 1, DIP_SAMPLES).max(2)
    high = (Gu - hi)[:, :-1].reshape(nt, n_grid - 1, DIP_SAMPLES).max(2)
    rows = np.arange(nt)[:, None]
    np.maximum.at(low, (rows, span[None, :]), lo - Gk)
    np.maximum.at(high, (rows, span[None, :]), Gk - hi)
    return low, high


def _tighten_dips(prob: _Problem, plan: _Continuous) -> _Continuous:
    """Where the tensions of the continuous plan leave the band between two grid points
    by more than half the margin (the winch torques and powers their limit by more than
    DIP_LIMIT_TOL of it), tighten the bound at those two points by the excess and re-solve
    from the plan (same NLP: only bounds change); up to DIP_ROUNDS times. The optimum
    exploits the gaps between the grid points (s8_swing_and_move dipped to -3.9 N between
    points held at 2.5 N; s7_damp_swing's winch torque reached 5.30 N m between points
    held at 5 N m); re-solving on a finer grid costs ~5x. ``stats["dip_violations"]``:
    the rows still beyond their tolerance when it stops (rounds used up, bounds crossed,
    or a failed re-solve, which keeps the last solution), name -> excess over the band
    or limit (N, N m, W); {} if none. The tensions' samples are checked afterwards
    (_sampled_plan), the winch rows by that entry."""
    move = prob.move
    n_grid = prob.nlp.n_grid
    rows = list(prob.nlp.rows)
    names = [i for i in (*TENSION_ROWS, *WINCH_ROWS) if i in rows]
    k_G = [rows.index(i) for i in names]  # their rows in the NLP
    lo, hi = prob.lbg_pt[k_G][:, None], prob.ubg_pt[k_G][:, None]  # their bands, untightened
    tol = np.array([0.5 * move.limits.tension_margin if i in TENSION_ROWS
                    else DIP_LIMIT_TOL * min(abs(prob.lbg_pt[k]), abs(prob.ubg_pt[k]))
                    for i, k in zip(names, k_G)])[:, None]

    def done(plan, low, high, **flags):
        excess = np.maximum(low, high).max(1)  # per row, over the intervals
        plan.stats.update(flags, dip_violations={
            G_NAMES[i]: float(e) for i, e, t in zip(names, excess, tol[:, 0]) if e > t})
        return plan

    rounds = 0
    while True:
        low, high = _interval_excess(move, plan, names, lo, hi, prob.n, n_grid)
        if (np.all(low <= tol) and np.all(high <= tol)) or rounds == DIP_ROUNDS:
            return done(plan, low, high, dip_rounds=rounds, dip_resolve_failed=False)
        rounds += 1
        nr = len(rows)
        lbg, ubg = prob.lbg.copy(), prob.ubg.copy()
        for i, k in enumerate(k_G):
            scale = G_SCALE[names[i]]
            for j in np.flatnonzero(low[i] > tol[i]):
                for q in (j, j + 1):
                    lbg[prob.n_eq + q * nr + k] += low[i, j] / scale
            for j in np.flatnonzero(high[i] > tol[i]):
                for q in (j, j + 1):
                    ubg[prob.n_eq + q * nr + k] -= high[i, j] / scale
        if np.any(lbg > ubg):  # a row dips below the band on one side of a grid point and
            # rises above it on the other: no band is left to tighten (IPOPT would refuse
            # the bounds); keep the last solution
            return done(plan, low, high, dip_rounds=rounds - 1, dip_resolve_failed=True,
                        dip_bounds_crossed=True)
        prob.lbg[:], prob.ubg[:] = lbg, ubg
        w, st = prob.solve(np.concatenate([plan.C.T.ravel(), [plan.T]]))
        iters = plan.stats["iterations"] + st["iter_count"]
        if not st["success"]:  # keep the last solution
            plan.stats["iterations"] = iters
            return done(plan, low, high, dip_rounds=rounds, dip_resolve_failed=True)
        plan = prob.result(w, st, warm_started=plan.stats["warm_started"])
        plan.stats["iterations"] = iters


def _sampled_plan(move: _Move, plan: _Continuous, Ts: float, substeps: int,
                  t0: float) -> PlannedTransfer:
    """Stage 2: the per-sample inputs that are exact under the zero-order hold, checked
    against [T_min, T_max] at every sample (PlannerError "tension" otherwise)."""
    params, geom, limits = move.params, move.geom, move.limits
    C, T_opt = plan.C, plan.T
    winch = {k: v for k, v in plan.stats.get("dip_violations", {}).items()
             if G_NAMES.index(k) in WINCH_ROWS}
    if winch:  # the dense check's re-solves left a torque or power above its limit

        def limit(name):
            return limits.torque_bound(geom) if name.startswith("tau") else limits.power_max

        name, excess = max(winch.items(), key=lambda kv: kv[1] / limit(kv[0]))
        how = ("its re-solve failed" if plan.stats["dip_resolve_failed"] else
               f"{plan.stats['dip_rounds']} re-solves")
        row = _describe(name, -limit(name), limit(name))
        raise PlannerError(f"the continuous plan passes the {row} "
                           f"by {excess:.3g} between its grid points ({how}, grid "
                           f"{plan.stats['n_ctrl']}/{plan.stats['n_grid']})",
                           constraint="winch")
    tic = time.perf_counter()
    U0, naive = _held_inputs(move, C, T_opt, Ts, substeps)
    X, U, zoh_iter = _exact_zoh(move.x0, move.x_target, U0, params, Ts, substeps)
    zoh_time = time.perf_counter() - tic
    Tk = np.column_stack(tensions(X[:-1, 0], X[:-1, 2], U, geom))
    Tk_end = np.column_stack(tensions(X[1:, 0], X[1:, 2], U, geom))
    T_lo, T_hi = float(min(Tk.min(), Tk_end.min())), float(max(Tk.max(), Tk_end.max()))
    if T_lo < geom.T_min or T_hi > geom.T_max:
        raise PlannerError(f"the sampled plan leaves [T_min, T_max] = [{geom.T_min:g}, "
                           f"{geom.T_max:g}] N (tensions {T_lo:.4g} .. {T_hi:.4g} N); "
                           "raise tension_margin", constraint="tension")
    # on the dense check's points, the knots (the torque's corners) among them
    Gf = _check_g(C, T_opt, params, geom, limits, C.shape[1], plan.stats["n_grid"])
    peaks = {"theta_abs": float(np.abs(Gf[2]).max()),
             "tau_abs": float(np.abs(Gf[3:5]).max()),
             "power_abs": float(np.abs(Gf[5:7]).max()),
             "T_lo": float(Gf[0:2].min()), "T_hi": float(Gf[0:2].max())}
    if limits.split_cart_mass:  # the continuous plan's tensions at the extreme splits
        split_rows = list(TENSION_ROWS[2:])
        peaks.update(T_split_lo=float(Gf[split_rows].min()),
                     T_split_hi=float(Gf[split_rows].max()))
    stats = {**plan.stats, "zoh_time": zoh_time, "refined": False, "zoh_iterations": zoh_iter,
             "naive_zoh_error": naive, "tension_range": (T_lo, T_hi), "peaks": peaks,
             "limits": asdict(limits), "theta_envelope": move.theta_envelope}
    return PlannedTransfer(X=X, U=U, Ts=float(Ts), t0=float(t0), params=params,
                           T_min_time=T_opt, stats=stats, spline=C)


def _held_inputs(move: _Move, C, T_opt, Ts, substeps) -> tuple[np.ndarray, float]:
    """The plan's input averaged over each of the N = ceil(T / Ts) samples (Simpson),
    (N, 2), the plan holding at rest after T (the last sample's part after T: the holding
    input); and the payload miss (m) of naively holding the continuous input sampled at
    t_k (why stage 2 corrects).

    The plan is padded to N Ts, not stretched: a time-stretched flat output is not a
    motion of the crane (gravity does not scale with it). Stretching by 0.4 % left the
    held inputs of a weighed split-robust plan (s4_long_diagonal, 1.5 kg) 17 mm off the
    target, and the correction moved the path by as much, above the ceiling; padded, 0.8
    mm (docs/planner.md, "The zero-order hold pads the plan")."""
    from .refs import flat_batch

    params = move.params
    N = max(1, int(math.ceil(T_opt / Ts - 1e-9)))
    tk = np.arange(N) * Ts
    te = np.minimum(tk + Ts, T_opt)  # the end of each sample's part inside the plan
    inside = ((te - tk) / Ts)[:, None]
    _, Ua = flat_batch(_jets(C, T_opt, tk), params)
    _, Um = flat_batch(_jets(C, T_opt, 0.5 * (tk + te)), params)
    _, Ub = flat_batch(_jets(C, T_opt, te), params)
    U0 = inside * (Ua + 4 * Um + Ub) / 6 + (1 - inside) * model.holding_input(
        move.x_target, params)
    Nn = max(1, int(round(T_opt / Ts)))
    _, Un = flat_batch(_jets(C, T_opt, np.arange(Nn) * Ts), params)
    xn = _simulate(move.x0, Un, params, Ts, substeps)[-1]
    naive = float(np.hypot(*(xn[[0, 2]] - move.x_target[[0, 2]])))
    return U0, naive


@lru_cache(maxsize=8)
def _point_map(n: int) -> ca.Function:
    return _point_function().map(n)  # built once per length (the checks reuse two)


def _dense_g(C, T, params, geom, limits, t, basis: tuple | None = None) -> np.ndarray:
    """Constraint values (11, len(t)) of the continuous plan at times t (for checks);
    ``basis`` as for :func:`_jets`."""
    point = _point_map(len(t))
    Y = _jets(C, T, t, basis)
    H = np.concatenate(list(Y), axis=1)
    P = np.tile(params.vector()[:, None], (1, len(t)))
    Gv = np.tile(_geo_vector(geom, limits, params)[:, None], (1, len(t)))
    return np.asarray(point(H, P, Gv)[2])


def _initial_guess(move: _Move, n: int) -> np.ndarray:
    """Control points (least squares) and T of a guess: the cart on the straight
    rest-to-rest polynomial, the payload hanging below it with the initial swing
    decaying as ``theta(t) = theta0 cos(omega t) (1 - s(t / T))`` (the free linear
    pendulum at the start, so that the guess meets the start state; starting an
    initial swing from a payload at rest stalled IPOPT on s7_damp_swing). T from
    the distance."""
    from .refs import rest_to_rest

    x0, L3 = move.x0, move.params.L3
    dist = float(np.hypot(*(move.p_end - move.p_start)))
    T0 = 1.0 + dist + abs(float(x0[4]))
    tau = np.linspace(0.0, 1.0, 4 * n)
    s = rest_to_rest(tau, order=0)[0]
    cart = x0[[0, 2]][:, None] + (move.target - x0[[0, 2]])[:, None] * s[None, :]
    omega = math.sqrt(move.params.g / L3)
    theta = float(x0[4]) * np.cos(omega * T0 * tau) * (1.0 - s)
    path = cart + L3 * np.array([np.sin(theta), -np.cos(theta)])
    return _fit_path(move, n, tau, path, T0)


def _fit_path(move: _Move, n: int, tau: np.ndarray, path: np.ndarray, T: float) -> np.ndarray:
    """w (C, T) of the spline on n control points closest (least squares) to the payload
    path (2, len(tau)) at tau = t / T, with the start's position and velocity met and the
    last DEGREE control points at the target (the end conditions of _end_rest_mask)."""
    Bm = _basis_at(n, tau)[0]
    jet0 = np.array([move.p_start, np.zeros(2)])  # start: position and velocity
    B0 = _basis_at(n, 0.0)
    E = np.array([B0[1][0], B0[0][0]])[::-1]
    free = n - DEGREE  # the last DEGREE control points at p_end: a smooth stop (meets
    # the end conditions of _end_rest_mask)
    fixed = np.tile(move.p_end, (DEGREE, 1))
    A, Eq = Bm[:, :free], E[:, :free]
    K = np.block([[A.T @ A, Eq.T], [Eq, np.zeros((2, 2))]])
    rhs = np.vstack([A.T @ (path.T - Bm[:, free:] @ fixed), jet0 - E[:, free:] @ fixed])
    sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    C = np.vstack([sol[:free], fixed])  # (n, 2)
    return np.concatenate([C.ravel(), [T]])


def _check_endpoints(x0, target, params, geom, limits):
    lo, hi = limits.tension_band(geom)
    split = limits.split_cart_mass
    if split and not split[1] < params.M + params.m:
        raise ValueError(f"PlannerLimits.split_cart_mass = {split} kg leaves no payload: the "
                         f"cart mass must stay below the model's M + m = "
                         f"{params.M + params.m:.4g} kg")
    geo = _geo_vector(geom, limits, params)
    for what, (xr, yr) in (("start", x0[[0, 2]]), ("target", target)):
        ok, reason = in_workspace(xr, yr, params, geom)
        if not ok:
            raise PlannerError(f"no transfer: the {what} is outside the cable workspace: "
                               f"{reason}", constraint="workspace")
        ceiling = float(geo[7] + geo[8] * xr)
        if yr > ceiling:
            raise PlannerError(f"no transfer: the {what} height y_R = {yr:.4g} m is above the "
                               f"ceiling {ceiling:.4g} m (ceiling_clearance = "
                               f"{limits.ceiling_clearance:g} m below the motor line)",
                               constraint="ceiling")
        T1, T2 = tensions(xr, yr, model.holding_input(None, params), geom)
        tau = limits.torque_bound(geom)
        for i, Ti in ((1, T1), (2, T2)):
            if geom.drum_radius * Ti > tau:
                raise PlannerError(
                    f"no transfer: holding the cart at the {what} (x_R, y_R) = ({xr:.4g}, "
                    f"{yr:.4g}) needs winch {i} torque r T_{i} = {geom.drum_radius * Ti:.4g} "
                    f"N m > tau_max - torque_margin = {tau:.4g} N m", constraint=f"tau{i}")
            if not lo <= Ti <= hi:
                raise PlannerError(
                    f"no transfer: at the {what} (x_R, y_R) = ({xr:.4g}, {yr:.4g}) cable {i} "
                    f"holds {Ti:.4g} N at rest, outside [T_min + margin, T_max - margin] = "
                    f"[{lo:.4g}, {hi:.4g}] N", constraint=f"T{i}")


def _infeasible(nlp, w, par, lbg_pt, ubg_pt, status) -> PlannerError:
    """Name the constraint the solver's last point violates most (scaled by its band)."""
    G = np.asarray(nlp.g_fun(w, par))
    scale = np.where(np.isfinite(ubg_pt - lbg_pt), ubg_pt - lbg_pt, 1.0)
    scale = np.where(scale > 0, scale, 1.0)
    viol = np.maximum(lbg_pt[:, None] - G, G - ubg_pt[:, None]) / scale[:, None]
    i, j = np.unravel_index(np.argmax(viol), viol.shape)
    if viol[i, j] <= 1e-6:
        return PlannerError(f"no transfer found: IPOPT ended with {status!r} without a "
                            "violated path constraint (start state unreachable?)",
                            constraint=None)
    name = G_NAMES[nlp.rows[i]]
    T = float(w[-1])
    return PlannerError(
        f"no transfer found (IPOPT: {status}): the closest motion violates "
        f"{_describe(name, lbg_pt[i], ubg_pt[i])} (value {G[i, j]:.4g} at t = "
        f"{T * j / (nlp.n_grid - 1):.3g} s of {T:.3g} s)", constraint=name)


# ------------------------------------------------------------------ evaluation
MASS_ERRORS = (("payload -50 %", "m", 0.5), ("payload +100 %", "m", 2.0),
               ("cart -50 %", "M", 0.5), ("cart +100 %", "M", 2.0))


def _closed_loop(ref, sc, params, plant_params, state_source, geom, extra=4.0,
                 rho_fallback=None, rho_backoff=None, duration=None, **loop_kw):
    from .backends import make_controller
    from .loop import LoopConfig, run_loop
    from .settings import Tuning
    from .settling import settling_time

    duration = ref.duration if duration is None else duration
    # None: LoopConfig's defaults (the settings' rho ladder and back-off)
    if rho_fallback is not None:
        loop_kw["rho_fallback"] = rho_fallback
    if rho_backoff is not None:
        loop_kw["rho_backoff"] = rho_backoff
    cfg = LoopConfig(duration=round(duration + extra, 2), state_source=state_source,
                     backend="fast", riccati_policy="hold", **loop_kw)
    ctrl = make_controller(params, Tuning(), cfg)
    res = run_loop(ref, sc.x0(), params=params, plant_params=plant_params, config=cfg,
                   name=sc.name, geom=geom, controller=ctrl)
    T = np.column_stack(tensions(res.x[:, 0], res.x[:, 2], res.u, geom))
    slack = int(np.sum(np.any((T < geom.T_min) | (T > geom.T_max), axis=1)))
    weighing = res.extra.get("weighing")
    t_move = weighing["t"] if weighing else 0.0  # the move starts after the weighing
    return {"settling_time": settling_time(res.t, res.x, sc.target),
            "T_lo": float(T.min()), "T_hi": float(T.max()), "out_of_range_samples": slack,
            "peak_theta": float(np.abs(res.x[:, 4]).max()),
            "peak_theta_move": float(np.abs(res.x[res.t >= t_move - 1e-12, 4]).max()),
            "riccati_held": len(res.riccati_failures),
            "rho_raised": len(ctrl.rho_raised),
            "rho_peak": max((r for _, r in ctrl.rho_raised), default=ctrl.tuning.rho),
            "projected": int(res.extra.get("tension_projected", np.zeros(0)).size),
            "torque_limited": int(res.extra.get("torque_limited", np.zeros(0)).size),
            "weighing": weighing}


def timing(names=None, *, out=print) -> list:
    """CPU and wall time of ``plan_transfer`` per scenario with the default NLP built
    beforehand (its build time printed on its own), IPOPT iterations and which
    fallbacks ran. Rows: (name, cpu, wall, PlannedTransfer)."""
    from . import scenarios

    params, geom = Params(), CableGeometry()
    move = _Move(np.zeros(NX), np.zeros(2), params, geom, PlannerLimits(), None)
    cpu = time.process_time()
    _Problem(move, N_CTRL, N_GRID)
    out(f"building the default NLP ({N_CTRL} control points, {N_GRID} grid points): CPU "
        f"{time.process_time() - cpu:.2f} s")
    rows = []
    for sc in scenarios.get(names):
        cpu, wall = time.process_time(), time.perf_counter()
        ref = plan_transfer(sc.x0(), sc.target, params, geom)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        s = ref.stats
        rows.append((sc.name, cpu, wall, ref))
        out(f"{sc.name:18s} CPU {cpu:.2f} s  wall {wall:.2f} s  T_min {ref.T_min_time:.4f} s  "
            f"IPOPT iterations {s['iterations']}  dip re-solves {s['dip_rounds']}  coarse "
            f"restart {s['retried_from_coarse']}  refined {s['refined']}  grid "
            f"{s['n_ctrl']}/{s['n_grid']}")
    cpus = [r[1] for r in rows]
    out(f"CPU per move: median {np.median(cpus):.2f} s, max {np.max(cpus):.2f} s")
    return rows


def nominal(names=None, *, out=print, rho_fallback=None) -> list:
    """Plan every scenario (CPU and wall time of ``plan_transfer``, the first including
    the NLP build) and run it on the nominal plant (estimate, offset-free) without and
    with the tension projection: the figures of docs/planner.md. ``rho_fallback`` None:
    the default ladder (``loop.rho_fallback``); () off."""
    from . import scenarios

    params, geom = Params(), CableGeometry()
    rows = []
    for sc in scenarios.get(names):
        cpu, wall = time.process_time(), time.perf_counter()
        ref = plan_transfer(sc.x0(), sc.target, params, geom)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        for proj in (False, True):
            r = _closed_loop(ref, sc, params, params, "estimate", geom,
                             tension_projection=proj, rho_fallback=rho_fallback)
            rows.append((sc.name, cpu, wall, ref, proj, r))
            out(f"{sc.name:18s} plan CPU {cpu:.2f} s wall {wall:.2f} s (refined "
                f"{ref.stats['refined']}, coarse restart {ref.stats['retried_from_coarse']}) "
                f"T_min {ref.T_min_time:.3f} s  projection {proj!s:5s} settle "
                f"{r['settling_time']:.2f} s = {r['settling_time'] / ref.T_min_time:.2f} x "
                f"T_min  T {r['T_lo']:.3f}..{r['T_hi']:.1f} N  outside {r['out_of_range_samples']}"
                f"  held {r['riccati_held']}  rho raised {r['rho_raised']} (max "
                f"{r['rho_peak']:g})  projected {r['projected']}  peak |theta| "
                f"{r['peak_theta']:.3f}")
    cpus = [r[1] for r in rows[::2]]
    out(f"planning CPU time: median {np.median(cpus):.2f} s, max {np.max(cpus):.2f} s")
    return rows


def robustness(names=None, *, out=print, projection=True, rho_fallback=None,
               rho_backoff=None, weigh_time=0.0, true_model=False,
               torque_limit=False) -> list:
    """Planned moves on plants with the payload or cart mass at -50 % / +100 %, filter
    estimate, offset-free, with and without the mass estimate of the mis-modelled mass
    (``LoopConfig.mass_estimate``), with the tension projection (``projection``):
    settling (+-1 cm, +-0.01 rad), held Riccati samples, peak |theta| (over the run, and
    against ``max(|theta(0)|, theta_max) + 0.05``: s7/s8 start above 0.25 rad), samples
    outside [T_min, T_max] (true tensions), projected samples; with ``rho_fallback``
    (factors of rho, ``LoopConfig.rho_fallback``) the samples solved at a raised rho and
    the largest rho used; ``rho_backoff`` (``LoopConfig.rho_backoff``) the margin a raised
    rho keeps above the point's feasibility bound. None (both): the settings' defaults
    (``loop.rho_fallback``, ``loop.rho_backoff``), as on the CLI; ``rho_fallback=()``
    turns rho scheduling off.

    ``weigh_time`` 0: the moves are planned on the nominal model. > 0
    (``planner.weigh_time``): every run first holds the start that long and plans on the
    weighed mis-modelled mass (``weighing.WeighedMove``; the run is then ``weigh_time``
    plus the nominal plan's duration plus 4 s); the weighed mass and its error against
    the true plant's are printed and summarised. ``true_model`` (an oracle, without a
    weighing): the move is planned on the true plant's masses and the controller and
    filter use them from the start. ``torque_limit`` (``LoopConfig.torque_limit``, with
    the projection): the loop also keeps the winch torques the model predicts within
    their limit."""
    from . import scenarios
    from .weighing import WeighedMove

    params, geom, limits = Params(), CableGeometry(), PlannerLimits()
    rows = []
    plans = {sc.name: (sc, plan_transfer(sc.x0(), sc.target, params, geom))
             for sc in scenarios.get(names)}
    for label, field, factor in MASS_ERRORS:
        plant = params.replace(**{field: getattr(params, field) * factor})
        mass = "payload" if field == "m" else "cart"
        for est in ("none", mass):
            for name, (sc, ref) in plans.items():
                run_ref, duration, model = ref, ref.duration, params
                if true_model:
                    model = plant
                    run_ref = plan_transfer(sc.x0(), sc.target, plant, geom)
                    duration = run_ref.duration
                elif weigh_time > 0:
                    # default limits (None: this module may run as __main__, whose
                    # PlannerLimits is not crane_ctrl.planner's)
                    run_ref = WeighedMove(sc.x0(), sc.target, params, geom, None,
                                          weigh_time=weigh_time, mass=mass)
                    duration = weigh_time + ref.duration
                try:
                    r = _closed_loop(run_ref, sc, model, plant, "estimate", geom,
                                     mass_estimate=est, tension_projection=projection,
                                     torque_limit=torque_limit, rho_fallback=rho_fallback,
                                     rho_backoff=rho_backoff, duration=duration)
                except CraneError as exc:
                    r = {"error": f"{type(exc).__name__}: {exc}"}
                r["theta_bound"] = max(abs(float(sc.x0()[4])), limits.theta_max) + 0.05
                rows.append((name, label, est, r))
                if "error" in r:
                    out(f"{name:18s} {label:14s} mass_estimate={est:8s} FAILED {r['error']}")
                    continue
                w = r["weighing"]
                if w:
                    true = getattr(plant, field)
                    r["weigh_error_pct"] = 100 * (w["params"][1 if mass == "payload" else 0]
                                                  - true) / true
                weighed = "" if not w else (
                    f"  weighed {mass} {w['params'][0 if mass == 'cart' else 1]:.4f} kg "
                    f"(true {getattr(plant, field):.4f}, {r['weigh_error_pct']:+.2f} %) at "
                    f"{w['t']:.2f} s, T_min "
                    f"{w['T_min_time']:.3f} s (nominal {ref.T_min_time:.3f} s), peak |theta| "
                    f"in the move {r['peak_theta_move']:.3f}")
                out(f"{name:18s} {label:14s} mass_estimate={est:8s} settle "
                    f"{r['settling_time']:.2f} s  held {r['riccati_held']}  peak |theta| "
                    f"{r['peak_theta']:.3f}  outside [T_min, T_max] "
                    f"{r['out_of_range_samples']}  projected {r['projected']}"
                    + (f" (torque-limited {r['torque_limited']})" if torque_limit else "")
                    + f"  rho raised {r['rho_raised']} (max {r['rho_peak']:g}){weighed}")
    ok = [r for *_, r in rows if "error" not in r]
    conv = [r for r in ok if np.isfinite(r["settling_time"])]
    out(f"runs {len(rows)}: converged {len(conv)}, failed {len(rows) - len(ok)}; with 0 held "
        f"{sum(r['riccati_held'] == 0 for r in ok)}, peak |theta| <= 0.25 "
        f"{sum(r['peak_theta'] <= 0.25 for r in ok)}, peak |theta| <= max(|theta(0)|, "
        f"theta_max) + 0.05 {sum(r['peak_theta'] <= r['theta_bound'] for r in ok)}, 0 outside "
        f"{sum(r['out_of_range_samples'] == 0 for r in ok)}, rho raised on "
        f"{sum(r['rho_raised'] > 0 for r in ok)} runs")
    if weigh_time > 0 and ok:
        errs = [r["weigh_error_pct"] for r in ok]
        out(f"weighing ({weigh_time:g} s): weighed mass error {min(errs):+.2f} ... "
            f"{max(errs):+.2f} % (mean |error| {np.mean(np.abs(errs)):.2f} %); peak |theta| "
            f"in the move <= 0.25 on {sum(r['peak_theta_move'] <= 0.25 for r in ok)} runs")
    return rows


def evaluate(names=None, *, out=print) -> dict:
    """Plan every scenario, run it in closed loop (true state and estimate; nominal and
    with plant mass errors) and print the figures of ``docs/planner.md``."""
    from . import scenarios

    params, geom = Params(), CableGeometry()
    rows, times = {}, []
    plan = {}
    for sc in scenarios.get(names):
        tic = time.perf_counter()
        ref = plan_transfer(sc.x0(), sc.target, params, geom)
        times.append(time.perf_counter() - tic)
        plan[sc.name] = ref
        out(f"{sc.name:18s} T_min = {ref.T_min_time:.3f} s  N Ts = {ref.duration:.2f} s  "
            f"plan {times[-1]:.2f} s (IPOPT {ref.stats['solve_time']:.2f} s, "
            f"{ref.stats['iterations']} it; ZOH {ref.stats['zoh_time']:.2f} s)  "
            f"naive ZOH miss {1e3 * ref.stats['naive_zoh_error']:.1f} mm  "
            f"T {ref.stats['tension_range'][0]:.2f}..{ref.stats['tension_range'][1]:.1f} N  "
            f"peaks |theta| {ref.stats['peaks']['theta_abs']:.3f} "
            f"|tau| {ref.stats['peaks']['tau_abs']:.2f} |P| {ref.stats['peaks']['power_abs']:.0f}")
    out(f"planning time (first includes building the NLP): median {np.median(times):.2f} s, "
        f"max {np.max(times):.2f} s, median without the first "
        f"{np.median(times[1:]) if len(times) > 1 else float('nan'):.2f} s")
    for sc in scenarios.get(names):
        ref = plan[sc.name]
        for src in STATE_SOURCES:
            r = _closed_loop(ref, sc, params, params, src, geom)
            r["ratio"] = r["settling_time"] / ref.T_min_time
            rows[(sc.name, "nominal", src)] = r
            out(f"{sc.name:18s} nominal {src:8s} settle {r['settling_time']:.2f} s = "
                f"{r['ratio']:.2f} x T_min  T {r['T_lo']:.2f}..{r['T_hi']:.1f} N "
                f"(outside [T_min, T_max]: {r['out_of_range_samples']})  peak |theta| "
                f"{r['peak_theta']:.3f}  held Riccati {r['riccati_held']}")
    for label, field, factor in MASS_ERRORS:
        plant = params.replace(**{field: getattr(params, field) * factor})
        for sc in scenarios.get(names):
            r = _closed_loop(plan[sc.name], sc, params, plant, "estimate", geom)
            rows[(sc.name, label, "estimate")] = r
            out(f"{sc.name:18s} {label:14s} settle {r['settling_time']:.2f} s  T "
                f"{r['T_lo']:.2f}..{r['T_hi']:.1f} N (outside: {r['out_of_range_samples']})  "
                f"peak |theta| {r['peak_theta']:.3f}  held Riccati {r['riccati_held']}")
    return {"plans": plan, "runs": rows, "plan_times": times}


# the robust plan of compare_shaping (--shaping): residual swing <= 0.01 rad at -20, -10,
# +10, +20 % link length, evaluated in between too (SHAPING_ERRORS)
SHAPING_ROBUST = PlannerLimits(swing_robust_L3=(0.8, 0.9, 1.1, 1.2), swing_robust_residual=0.01)
SHAPING_ERRORS = tuple(round(0.05 * k, 2) for k in range(-4, 5))  # -20 ... +20 % in 5 % steps


#: Samples of a plan's cart acceleration behind :func:`plan_cart_acceleration`: with the
#: free end input the accelerations vary fast between grid points; on s7_damp_swing the
#: spline's residual swing at the exact length was 1.2e-3 rad with 3001 points, 7.7e-5
#: with 30001 (2.6e-9 evaluating the plan at every solver step, 15 s per evaluation).
CART_ACC_SAMPLES = 30001


def plan_cart_acceleration(ref, params: Params, n: int = CART_ACC_SAMPLES):
    """The cart acceleration (x, y) of a plan's continuous motion, t -> (2,) m/s^2: a cubic
    spline through ``model.xdot`` on n points of [0, duration] (the input of
    ``shaping.residual_swing``)."""
    from scipy.interpolate import CubicSpline

    tt = np.linspace(0.0, ref.duration, n)
    X, U = ref.continuous_at(tt)
    return CubicSpline(tt, model.xdot_rows(X, U, params)[:, [1, 3]])


def _cart_motion_g(r, v, a, theta, thetadot, params: Params, geom: CableGeometry,
                   limits: PlannerLimits) -> np.ndarray:
    """The planner's constraint rows (len(G_NAMES), N) along a prescribed cart motion
    (position r, velocity v, acceleration a, (N, 2)) with its swing (theta, theta', (N,)).

    The same quantities as :func:`_point_function`, written from the cart side: the
    pendulum ``L3 theta'' = -a_x cos(theta) - (a_y + g) sin(theta)``, the payload
    acceleration ``p'' = a + L3 (theta'' (cos, sin) + theta'^2 (-sin, cos))``, the input
    ``u = M a + M g e_y + m (p'' + g e_y)``, the tensions of ``u = T1 e1 + T2 e2``, and the
    drum balance ``tau_i = r T_i - (I_i / r) L_i''`` (``cables.winch_torques``),
    ``omega_i = -L_i' / r`` (``cables.cable_rates``)."""
    M, m, L3, grav = params.vector()
    c, s = np.cos(theta), np.sin(theta)
    thdd = -(a[:, 0] * c + (a[:, 1] + grav) * s) / L3
    pdd = a + L3 * (thdd[:, None] * np.column_stack([c, s])
                    + (thetadot**2)[:, None] * np.column_stack([-s, c]))
    ey = np.array([0.0, 1.0])
    u = M * a + M * grav * ey + m * (pdd + grav * ey)
    T = np.column_stack(tensions(r[:, 0], r[:, 1], u, geom))
    X = np.column_stack([r[:, 0], v[:, 0], r[:, 1], v[:, 1], theta, thetadot])
    tau = winch_torques(X, a, T, geom)
    power = tau * (-np.column_stack(cable_rates(X, geom)) / geom.drum_radius)
    geo = _geo_vector(geom, limits, params)
    T_split = [np.column_stack(tensions(r[:, 0], r[:, 1], u + dM * (a - pdd), geom))
               for dM in geo[9:11]]  # (M + dM, m - dM): u moves by dM (r'' - p'')
    return np.array([T[:, 0], T[:, 1], theta, tau[:, 0], tau[:, 1], power[:, 0], power[:, 1],
                     r[:, 1] - (geo[7] + geo[8] * r[:, 0]), np.sum(v * v, axis=1),
                     np.sum(a * a, axis=1), pdd[:, 1] + grav, *T_split[0].T, *T_split[1].T,
                     -a[:, 0] * s + (a[:, 1] + grav) * c])


def shaped_move_check(move, params: Params, geom: CableGeometry | None = None,
                      limits: PlannerLimits | None = None, *, theta0: float = 0.0,
                      n: int = 4001) -> dict:
    """Does a shaped cart move (``shaping.ShapedCartMove``) satisfy the planner's
    constraints (``PlannerLimits``: tension band with margin, swing, winch torque and
    power, ceiling, ...)? On n points of its duration, swing from ``theta0`` at rest.

    Returns a dict: ``t`` (n,), ``theta`` (2, n) (theta, theta'), ``payload`` (n, 2) (the
    payload path, a start for the planner), ``G`` (len(G_NAMES), n) (the rows of
    :func:`_cart_motion_g`), ``violations``: {name: worst excess beyond its band} for
    every violated constraint (empty: the move is one the planner could return, apart
    from its exact rest at the end).
    """
    from scipy.interpolate import CubicSpline

    from . import shaping

    geom = geom if geom is not None else CableGeometry()
    limits = limits if limits is not None else PlannerLimits()

    t = np.linspace(0.0, move.duration, n)
    r, v, a = (move.cart(t, k) for k in range(3))
    # the cart acceleration through a spline of the n samples: one evaluation of the
    # shaped polynomial per solver step cost ~5 s per check
    th = shaping.swing_path(CubicSpline(t, a), t, params.L3, params.g, theta0=theta0)
    G = _cart_motion_g(r, v, a, th[0], th[1], params, geom, limits)
    lo, hi = _g_bounds(limits, geom, params, max(limits.theta_max, abs(theta0)))
    excess = np.maximum(lo[:, None] - G, G - hi[:, None]).max(axis=1)
    violations = {G_NAMES[i]: float(excess[i]) for i in np.flatnonzero(excess > 1e-9)}
    payload = r + params.L3 * np.column_stack([np.sin(th[0]), -np.cos(th[0])])
    return {"t": t, "theta": th, "payload": payload, "G": G, "violations": violations}


#: Floor and cap (rad) of the ZVD residuals used as the min-max plan's per-factor bounds:
#: a vertical move leaves ~0 (the ratio needs a positive reference); a ZVD move that
#: throws the payload over leaves more than pi/2 (s4, s8), where the free-swing energy is
#: no longer a measure of the amplitude: the bound is then the cap (stricter than ZVD).
SHAPING_MINMAX_BOUNDS = (1e-3, 1.5)


def zvd_feasible_duration(start, target, params: Params, geom: CableGeometry | None = None,
                          limits: PlannerLimits | None = None, *, theta0: float = 0.0,
                          tol: float = 0.01) -> float:
    """The shortest duration (s, to ``tol``) of a ZVD-shaped rest-to-rest cart move from
    ``start`` to ``target`` (base polynomial ``D - ZVD length``, at least 0.05 s) that meets
    the planner's constraints (:func:`shaped_move_check`), by bisection on [ZVD length +
    0.05 s, T_BOUNDS[1]]; inf if even the longest violates them. Assumes that a longer move
    violates less (checked at both ends only)."""
    from . import shaping

    Z = shaping.zvd(shaping.swing_frequency(params))

    def ok(D):
        mv = shaping.ShapedCartMove(np.asarray(start, dtype=float),
                                    np.asarray(target, dtype=float), D - Z.duration, Z)
        return not shaped_move_check(mv, params, geom, limits, theta0=theta0,
                                     n=1001)["violations"]

    lo, hi = Z.duration + 0.05, T_BOUNDS[1]
    if ok(lo):
        return lo
    if not ok(hi):
        return math.inf
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


#: s: the shortest base polynomial of the ZVD-shaped moves compared (a ZVD move of
#: duration D is the shaper's length plus a rest-to-rest polynomial of D minus it)
SHAPING_MIN_BASE = 0.3


def _check_shaping_duration(duration, Z) -> None:
    """ValueError unless ``duration`` (s) allows a ZVD move (shaper ``Z``) with at least
    SHAPING_MIN_BASE of base polynomial, within the planner's duration bounds."""
    if not (isinstance(duration, (int, float)) and math.isfinite(duration)
            and Z.duration + SHAPING_MIN_BASE <= duration <= T_BOUNDS[1]):
        raise ValueError(f"duration must be a number in [{Z.duration + SHAPING_MIN_BASE:.4g}, "
                         f"{T_BOUNDS[1]:g}] s (ZVD length + {SHAPING_MIN_BASE:g} s); got "
                         f"{duration!r}")


#: The plans of :func:`compare_shaping`, in its columns' order.
SHAPING_LABELS = ("planned", "insensitive", "robust", "min-max")


def _shaping_moves(sc, move, params: Params, robust: PlannerLimits, labels, *, out=print,
                   feasible_duration: bool = True) -> tuple:
    """The moves that :func:`compare_shaping` compares on scenario ``sc`` at the duration
    D of the ZVD-shaped cart move ``move``: the plans named in ``labels`` (of
    SHAPING_LABELS) re-planned at D, and the ZVD move. Prints whether the ZVD move meets
    the planner's constraints (with ``feasible_duration``, also the shortest ZVD move that
    does, a bisection of its own) and the min-max plan's ratio, or why a plan does not
    exist.

    Returns (refs, zvd_residual): {label: the PlannedTransfer, None where no plan
    exists}, and L3 (m) -> the ZVD move's residual swing (rad, ``shaping.residual_swing``
    from the scenario's swing).
    """
    from . import shaping

    D = move.duration

    def zvd_residual(L3):
        return shaping.residual_swing(lambda t: move.cart(t, 2)[0], D, L3, params.g,
                                      theta0=sc.theta0)

    check = shaped_move_check(move, params, theta0=sc.theta0)
    bad = ", ".join(f"{k} by {v:.3g}" for k, v in check["violations"].items())
    if bad:
        shortest = ""
        if feasible_duration:
            D_ok = zvd_feasible_duration(sc.start, sc.target, params, theta0=sc.theta0)
            shortest = f" (the shortest ZVD move that meets them: {D_ok:.2f} s)"
        out(f"{sc.name:18s} D = {D:.3f} s: the ZVD move violates the planner's "
            f"constraints: {bad}{shortest}")
    else:
        out(f"{sc.name:18s} D = {D:.3f} s: the ZVD move meets the planner's constraints")
    plans = {"planned": (PlannerLimits(), {}),
             "insensitive": (PlannerLimits(swing_insensitive=True), {}),
             "robust": (robust, {})}
    if "min-max" in labels:
        ref_bounds = tuple(float(np.clip(zvd_residual(f * params.L3), *SHAPING_MINMAX_BOUNDS))
                           for f in robust.swing_robust_L3)
        plans["min-max"] = (PlannerLimits(**{
            **asdict(robust), "swing_robust_residual": ref_bounds,
            "swing_robust_minmax": True}), {"guess_path": (check["t"], check["payload"])})
    refs = {}
    for label in labels:
        lim, kw = plans[label]
        try:
            ref = plan_transfer(sc.x0(), sc.target, params, limits=lim, duration=D, **kw)
        except PlannerError as exc:
            out(f"{sc.name:18s} D = {D:.3f} s: no {label} plan: {exc}")
            refs[label] = None
            continue
        if label == "min-max":
            out(f"{sc.name:18s} D = {D:.3f} s: min-max plan: worst energy ratio to ZVD "
                f"s = {ref.stats['robust_ratio']:.4g} (from the {ref.stats.get('robust_start')}"
                f"; starts: {ref.stats.get('robust_starts')}; refined on "
                f"{N_CTRL_FINE}/{N_GRID_FINE}: {ref.stats['refined']})")
        refs[label] = ref
    return refs, zvd_residual



def compare_shaping(names=("s1_right", "s5_long_left"), errors=SHAPING_ERRORS, *,
                    robust: PlannerLimits = SHAPING_ROBUST, duration: float | None = None,
                    minmax: bool = True, out=print) -> list:
    """Open-loop residual swing (cart motion prescribed, true link length L3 (1 + err)):
    the planned move, the planned move with ``swing_insensitive``, the planned move with
    ``robust`` (``swing_robust_L3``, the hard bound), the min-max plan, and a ZVD-shaped
    rest-to-rest cart move, all of the same duration ``D = max(T_min, ZVD length + 0.3
    s)``, or ``duration`` (s, at least the ZVD length + 0.3 s: the ZVD move's base
    polynomial D - ZVD length) (the planned moves re-planned at duration D; their stage-1
    continuous motion). The residual swing is that of ``shaping.residual_swing`` (DOP853),
    independent of the planner's own integrator.

    The min-max plan (``minmax``): ``robust`` with ``swing_robust_minmax`` and the ZVD
    move's own residuals at the factors as the per-factor bounds (clipped to
    SHAPING_MINMAX_BOUNDS), so that it minimises the worst ratio to ZVD (s <= 1: at most
    ZVD at every factor, by the NLP's integrator); started from the plain plan and from
    the ZVD move's payload path. The ZVD move's own violations of the planner's
    constraints (``shaped_move_check``, default ``PlannerLimits``) are printed: where it
    has any, it is a move the planner may not make.

    Rows: (scenario, D, err, planned, planned insensitive, planned robust, ZVD, min-max)
    residual swings (rad); NaN for a plan that does not exist at D (the reason printed).
    """
    from . import scenarios, shaping

    if not isinstance(robust, PlannerLimits) or not robust.swing_robust_L3:
        raise ValueError(f"robust must be a PlannerLimits with swing_robust_L3; got {robust!r}")
    params = Params()
    Z = shaping.zvd(shaping.swing_frequency(params))
    if duration is not None:
        _check_shaping_duration(duration, Z)
    rows = []
    labels = ("planned", "insensitive", "robust") + (("min-max",) if minmax else ())
    for sc in scenarios.get(list(names)):
        fastest = plan_transfer(sc.x0(), sc.target, params)
        base = max(SHAPING_MIN_BASE, fastest.T_min_time - Z.duration) if duration is None \
            else duration - Z.duration
        move = shaping.ShapedCartMove(np.array(sc.start), np.array(sc.target), base, Z)
        D = move.duration
        refs, zvd_residual = _shaping_moves(sc, move, params, robust, labels, out=out)
        accs = {label: None if ref is None else plan_cart_acceleration(ref, params)
                for label, ref in refs.items()}
        for err in errors:
            L3 = params.L3 * (1 + err)
            # every move starts from the scenario's swing (s7, s8: 0.3, -0.4 rad at rest)
            rp, ri, rr, rm = (np.nan if a is None else
                              shaping.residual_swing(a, D, L3, params.g, theta0=sc.theta0)
                              for a in (accs.get(label) for label in SHAPING_LABELS))
            rz = zvd_residual(L3)
            rows.append((sc.name, D, err, rp, ri, rr, rz, rm))
            out(f"{sc.name:18s} D = {D:.3f} s (T_min {fastest.T_min_time:.3f} s)  L3 error "
                f"{100 * err:+.0f} %  residual swing planned {rp:.4f} rad, insensitive "
                f"{ri:.4f} rad, robust {rr:.4f} rad, min-max {rm:.4f} rad, ZVD {rz:.4f} rad")
    return rows


@dataclass(frozen=True)
class ShapingDuration:
    """The result of :func:`robust_shaping_duration`.

    Attributes
    ----------
    name : str, the scenario
    T_min : float, its minimum time (s, the plain plan's)
    bounds : (lo, hi), the durations searched (s)
    D_star : float, the shortest duration found (s, to ``tol``) at which the min-max
        plan's residual swing is at most the ZVD move's at every error; inf if none in
        ``bounds`` (not even ``hi``)
    ratio : float, ``D_star / T_min`` (inf if none)
    residuals : dict, {L3 error: (min-max, ZVD) residual swing (rad)} at ``D_star``
        (empty if none)
    evaluations : tuple of (D (s), ok (bool), {error: (min-max, ZVD)} or the reason no
        min-max plan exists (str)), in the order evaluated (bisection, then ``check``)
    monotone : bool, every evaluation agrees with one threshold at ``D_star`` (fails
        below, passes from it on); False: a checked duration contradicts the bisection
    """

    name: str
    T_min: float
    bounds: tuple
    D_star: float
    ratio: float
    residuals: dict
    evaluations: tuple
    monotone: bool


#: The link-length errors of the issue's criterion ("at +-20 % link-length error").
SHAPING_SEARCH_ERRORS = (-0.2, 0.2)
#: rad: "at most ZVD" to this. The vertical moves (s2, s6) leave no swing, and both
#: residuals are then DOP853 round-off (its atol 1e-12 on theta) that decides nothing.
SHAPING_SEARCH_ATOL = 1e-6


def _minmax_vs_zvd(sc, D: float, params: Params, robust: PlannerLimits, errors, *,
                   atol: float = 0.0, out=print):
    """One step of :func:`robust_shaping_duration`: the min-max plan and the ZVD move of
    duration D (as :func:`compare_shaping` makes them) and their residual swings at the
    errors. Returns (ok, {error: (min-max, ZVD)}), ok when the min-max residual is at
    most ZVD's plus ``atol`` (rad) at every error; (False, reason) when no min-max plan
    exists at D."""
    from . import shaping

    Z = shaping.zvd(shaping.swing_frequency(params))
    move = shaping.ShapedCartMove(np.array(sc.start), np.array(sc.target), D - Z.duration, Z)
    refs, zvd_residual = _shaping_moves(sc, move, params, robust, ("min-max",), out=out,
                                        feasible_duration=False)
    if refs["min-max"] is None:
        return False, "no min-max plan"
    acc = plan_cart_acceleration(refs["min-max"], params)
    res = {}
    for err in errors:
        L3 = params.L3 * (1 + err)
        res[err] = (shaping.residual_swing(acc, move.duration, L3, params.g,
                                           theta0=sc.theta0), zvd_residual(L3))
    return all(m <= z + atol for m, z in res.values()), res


def robust_shaping_duration(name: str, *, hi: float = 2.0, tol: float = 0.01,
                            errors=SHAPING_SEARCH_ERRORS,
                            robust: PlannerLimits = SHAPING_ROBUST, check=(),
                            atol: float = SHAPING_SEARCH_ATOL, out=print) -> ShapingDuration:
    """The shortest duration D* of scenario ``name`` at which the min-max plan (the one of
    :func:`compare_shaping`: ``robust`` with ``swing_robust_minmax``, ZVD's own residuals
    as the bounds) leaves at most the residual swing of a ZVD-shaped move of the same
    duration at every link-length error in ``errors`` (default -20 % and +20 %), both by
    ``shaping.residual_swing`` from the plans' continuous cart motion, to ``atol``
    (rad; on the vertical moves both residuals are integrator round-off).

    Bisection on D in [lo, hi], lo = max(T_min, ZVD length + 0.3 s) (compare_shaping's
    default duration; a ZVD move needs the base polynomial), to ``tol``: lo first (if it
    passes, D* = lo), then ``hi`` (if it fails, no D in the range works: ``D_star`` inf),
    then halving the bracket; each step one min-max plan (15-60 s CPU on the default
    grid). D* is an evaluated, passing duration.

    The bisection assumes that "min-max <= ZVD" holds from one duration on; ZVD's own
    residual is not monotone in D. ``check``: further durations (s, in [lo, hi]) to
    evaluate afterwards; ``monotone`` is False if one of them contradicts the threshold
    (passes below D* or fails above it).

    Parameters
    ----------
    name : str, a built-in scenario
    hi : float, the longest duration searched (s)
    tol : float, the bracket width (s) at which the bisection stops, > 0
    errors : sequence of float, link-length errors (true L3 = (1 + err) L3), each in
        (-1, 1)
    robust : PlannerLimits with ``swing_robust_L3``: the min-max plan's factors
    check : sequence of float, durations (s) evaluated after the bisection
    atol : float, >= 0 (rad): "at most ZVD" is ``min-max <= ZVD + atol``

    Returns
    -------
    ShapingDuration

    Raises
    ------
    ValueError
        For a bad ``tol``, ``hi`` (not above lo), ``errors``, ``robust`` or ``check``;
        ConfigError (a ValueError) for an unknown scenario.
    """
    from . import scenarios, shaping

    def finite(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    if not (finite(tol) and tol > 0):
        raise ValueError(f"tol must be a finite number > 0 (s); got {tol!r}")
    if not (finite(atol) and atol >= 0):
        raise ValueError(f"atol must be a finite number >= 0 (rad); got {atol!r}")
    errors = tuple(errors) if isinstance(errors, (tuple, list)) else errors
    if not (isinstance(errors, tuple) and errors
            and all(finite(e) and -1 < e < 1 for e in errors)):
        raise ValueError(f"errors must be a non-empty sequence of link-length errors in "
                         f"(-1, 1) (e.g. (-0.2, 0.2)); got {errors!r}")
    if not isinstance(robust, PlannerLimits) or not robust.swing_robust_L3:
        raise ValueError(f"robust must be a PlannerLimits with swing_robust_L3; got {robust!r}")
    if not finite(hi):
        raise ValueError(f"hi must be a finite duration (s); got {hi!r}")
    sc = scenarios.get([name])[0]
    params = Params()
    Z = shaping.zvd(shaping.swing_frequency(params))
    T_min = plan_transfer(sc.x0(), sc.target, params).T_min_time
    lo = max(T_min, Z.duration + SHAPING_MIN_BASE)
    if not lo < hi <= T_BOUNDS[1]:
        raise ValueError(f"hi must be in ({lo:.4g}, {T_BOUNDS[1]:g}] s (above max(T_min, "
                         f"ZVD length + 0.3 s) of {name}); got {hi!r}")
    check = tuple(check) if isinstance(check, (tuple, list)) else check
    if not (isinstance(check, tuple) and all(finite(d) and lo <= d <= hi for d in check)):
        raise ValueError(f"check must be a sequence of durations in [{lo:.4g}, {hi:.4g}] s; "
                         f"got {check!r}")
    evaluations = []

    def ok(D):
        passed, res = _minmax_vs_zvd(sc, D, params, robust, errors, atol=atol, out=out)
        evaluations.append((D, passed, res))
        figures = res if isinstance(res, str) else ", ".join(
            f"{100 * e:+.0f} %: min-max {m:.4g} / ZVD {z:.4g} rad" for e, (m, z) in res.items())
        out(f"{name:18s} D = {D:.4f} s = {D / T_min:.3f} x T_min: "
            f"{'min-max <= ZVD' if passed else 'NOT min-max <= ZVD'} ({figures})")
        return passed

    if ok(lo):
        D_star = lo
    elif not ok(hi):
        D_star = math.inf
    else:
        a, b = lo, hi  # a fails, b passes
        while b - a > tol:
            mid = 0.5 * (a + b)
            a, b = (a, mid) if ok(mid) else (mid, b)
        D_star = b
    for D in check:
        ok(float(D))
    monotone = all(passed == (D >= D_star) for D, passed, _ in evaluations)
    at_star = [res for D, passed, res in evaluations if D == D_star and passed]
    result = ShapingDuration(name=name, T_min=T_min, bounds=(lo, hi), D_star=D_star,
                             ratio=D_star / T_min, residuals=at_star[0] if at_star else {},
                             evaluations=tuple(evaluations), monotone=monotone)
    if math.isinf(D_star):
        out(f"{name:18s} no duration in [{lo:.4f}, {hi:.4f}] s: the min-max plan leaves more "
            f"swing than ZVD at {hi:.4f} s")
    else:
        out(f"{name:18s} D* = {D_star:.4f} s (to {tol:g} s) = {result.ratio:.3f} x T_min "
            f"({T_min:.4f} s); within 1.5 x T_min: {result.ratio <= 1.5}")
    if not monotone:
        out(f"{name:18s} NOT monotone: " + ", ".join(
            f"{D:.4f} s {'passes' if passed else 'fails'}" for D, passed, _ in evaluations
            if passed != (D >= D_star)))
    return result


def shaping_closed_loop(name: str, duration: float, *, factors=(0.8, 1.0, 1.2),
                        robust: PlannerLimits = SHAPING_ROBUST, out=print) -> list:
    """The H-infinity loop along the min-max plan of duration ``duration`` (that of
    :func:`robust_shaping_duration`) and along the plain minimum-time plan of scenario
    ``name``, on plants whose link length is ``f L3`` for f in ``factors`` (the model and
    both plans keep L3). The loop of ``--robustness`` (:func:`_closed_loop`: filter
    estimate, offset-free, tension projection, the default rho ladder and back-off, 4 s
    after the move).

    Rows: (plan label, f, the dict of :func:`_closed_loop`, the plan's T_min_time (s)),
    with "ratio" (settling time over the scenario's minimum time) added; printed.

    Raises
    ------
    ValueError
        For a bad duration or factor; ConfigError for an unknown scenario; PlannerError
        when the min-max plan does not exist at ``duration``.
    """
    from . import scenarios, shaping

    if not (isinstance(factors, (tuple, list)) and factors and all(
            isinstance(f, (int, float)) and math.isfinite(f) and f > 0 for f in factors)):
        raise ValueError(f"factors must be a non-empty sequence of link-length factors > 0; "
                         f"got {factors!r}")
    sc = scenarios.get([name])[0]
    params, geom = Params(), CableGeometry()
    Z = shaping.zvd(shaping.swing_frequency(params))
    _check_shaping_duration(duration, Z)
    fastest = plan_transfer(sc.x0(), sc.target, params, geom)
    move = shaping.ShapedCartMove(np.array(sc.start), np.array(sc.target),
                                  duration - Z.duration, Z)
    refs, _ = _shaping_moves(sc, move, params, robust, ("min-max",), out=out,
                             feasible_duration=False)
    if refs["min-max"] is None:
        raise PlannerError(f"no min-max plan for {name} at {duration:g} s")
    rows = []
    for label, ref in (("minimum-time", fastest), (f"min-max {duration:.4g} s", refs["min-max"])):
        for f in factors:
            plant = params.replace(L3=params.L3 * f)
            r = _closed_loop(ref, sc, params, plant, "estimate", geom)
            r["ratio"] = r["settling_time"] / fastest.T_min_time
            rows.append((label, f, r, ref.T_min_time))
            out(f"{name:18s} {label:16s} plant L3 x {f:g}  settle {r['settling_time']:.2f} s = "
                f"{r['ratio']:.2f} x T_min ({fastest.T_min_time:.3f} s)  peak |theta| "
                f"{r['peak_theta']:.3f}  outside [T_min, T_max] {r['out_of_range_samples']}  "
                f"T {r['T_lo']:.2f}..{r['T_hi']:.1f} N  held {r['riccati_held']}  rho raised "
                f"{r['rho_raised']} (max {r['rho_peak']:g})  projected {r['projected']}")
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m crane_ctrl.planner",
                                     description="Minimum-time transfer planner (issue #20).")
    parser.add_argument("--evaluate", action="store_true",
                        help="plan and run the built-in scenarios, print the figures")
    parser.add_argument("--scenario", action="append", default=None,
                        help="restrict to this scenario (repeatable)")
    parser.add_argument("--timing", action="store_true",
                        help="planning CPU/wall time per move (the default NLP built first)")
    parser.add_argument("--nominal", action="store_true",
                        help="plan times and the nominal closed loop without / with the "
                             "tension projection")
    parser.add_argument("--robustness", action="store_true",
                        help="planned moves with payload/cart mass -50 %% / +100 %% (closed "
                             "loop, estimate, tension projection, with/without mass_estimate)")
    # the sim's option (loop.rho_fallback), its default the ladder; --rho-fallback '' off
    settings.add_cli_options(parser, ["loop.rho_fallback", "loop.rho_backoff",
                                      "loop.torque_limit"], defaults_from_config=False)
    # the weighing before the move (planner.weigh_time), e.g. --weigh-time 1.5
    settings.add_cli_options(parser, ["planner.weigh_time"])
    parser.add_argument("--true-model", action="store_true",
                        help="with --robustness: an oracle, the moves planned on the true "
                             "masses and the controller and filter on them (no weighing)")
    parser.add_argument("--no-projection", action="store_true",
                        help="with --robustness: without the tension projection")
    parser.add_argument("--shaping", action="store_true",
                        help="residual swing at -20..+20 %% link-length error: planned "
                             "(plain, swing_insensitive, swing_robust_L3) vs ZVD")
    parser.add_argument("--robust-L3", default=None, metavar="F1,F2,...",
                        help="with --shaping: the robust plan's link-length factors "
                             "(PlannerLimits.swing_robust_L3; default 0.8,0.9,1.1,1.2)")
    parser.add_argument("--robust-residual", type=float, default=None, metavar="RAD",
                        help="with --shaping: its residual swing bound "
                             "(PlannerLimits.swing_robust_residual; default 0.01)")
    parser.add_argument("--no-robust-minmax", action="store_true",
                        help="with --shaping: without the min-max plan (PlannerLimits."
                             "swing_robust_minmax, bounds: ZVD's residuals)")
    parser.add_argument("--shaping-duration", type=float, default=None, metavar="S",
                        help="with --shaping: compare at this duration (s) instead of "
                             "max(T_min, ZVD length + 0.3 s)")
    parser.add_argument("--shaping-search", action="store_true",
                        help="the shortest duration at which the min-max plan leaves at most "
                             "a ZVD move's residual swing at -20 %% and +20 %% link length "
                             "(bisection; default scenario s5_long_left)")
    parser.add_argument("--search-hi", type=float, default=2.0, metavar="S",
                        help="with --shaping-search: the longest duration searched (s)")
    parser.add_argument("--search-tol", type=float, default=0.01, metavar="S",
                        help="with --shaping-search: the bisection's tolerance (s)")
    parser.add_argument("--search-check", default="", metavar="D1,D2,...",
                        help="with --shaping-search: durations (s) evaluated afterwards to "
                             "check that the criterion holds from D* on")
    parser.add_argument("--shaping-closed-loop", type=float, default=None, metavar="S",
                        help="closed loop along the min-max plan of this duration (s) and "
                             "the minimum-time plan, plant link length 0.8 / 1.0 / 1.2 x the "
                             "model (default scenario s5_long_left)")
    args = parser.parse_args(argv)
    if args.shaping_closed_loop is not None:
        try:
            for name in args.scenario or ("s5_long_left",):
                shaping_closed_loop(name, args.shaping_closed_loop)
        except (CraneError, ValueError) as exc:
            raise SystemExit(f"error: {exc}") from None
        return 0
    if args.shaping_search:
        try:
            check = tuple(float(d) for d in args.search_check.split(",") if d.strip())
        except ValueError:
            raise SystemExit(f"error: --search-check must be comma-separated durations; "
                             f"got {args.search_check!r}") from None
        try:
            for name in args.scenario or ("s5_long_left",):
                robust_shaping_duration(name, hi=args.search_hi, tol=args.search_tol,
                                        check=check)
        except (CraneError, ValueError) as exc:
            raise SystemExit(f"error: {exc}") from None
        return 0
    if args.shaping:
        try:
            robust = SHAPING_ROBUST
            if args.robust_L3 is not None or args.robust_residual is not None:
                try:
                    factors = robust.swing_robust_L3 if args.robust_L3 is None else tuple(
                        float(f) for f in args.robust_L3.split(","))
                except ValueError:
                    raise SystemExit(f"error: --robust-L3 must be comma-separated numbers; "
                                     f"got {args.robust_L3!r}") from None
                robust = PlannerLimits(
                    swing_robust_L3=factors,
                    swing_robust_residual=robust.swing_robust_residual
                    if args.robust_residual is None else args.robust_residual)
            compare_shaping(args.scenario or ("s1_right", "s5_long_left"), robust=robust,
                            duration=args.shaping_duration,
                            minmax=not args.no_robust_minmax)
        except (CraneError, ValueError) as exc:
            raise SystemExit(f"error: {exc}") from None
        return 0
    if args.timing:
        timing(args.scenario)
        return 0
    if args.nominal:
        nominal(args.scenario, rho_fallback=tuple(args.loop__rho_fallback or ()))
        return 0
    if args.robustness:
        try:
            over = settings.cli_overrides(args)
        except CraneError as exc:
            raise SystemExit(f"error: {exc}") from None
        if args.no_projection and over.get("loop.torque_limit"):
            raise SystemExit("error: --torque-limit is part of the tension projection; drop "
                             "--no-projection or --torque-limit")
        if args.true_model and over.get("planner.weigh_time", 0.0) > 0:
            raise SystemExit("error: --true-model is the oracle without a weighing; drop "
                             "--weigh-time or --true-model")
        robustness(args.scenario, projection=not args.no_projection,
                   rho_fallback=tuple(args.loop__rho_fallback or ()),
                   rho_backoff=args.loop__rho_backoff,
                   weigh_time=over.get("planner.weigh_time", 0.0),
                   true_model=args.true_model,
                   torque_limit=bool(over.get("loop.torque_limit", False)))
        return 0
    if not args.evaluate:
        parser.print_help()
        return 0
    try:
        evaluate(args.scenario)
    except CraneError as exc:
        raise SystemExit(f"error: {exc}") from None
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
