"""Weighing before a planned move (issue #20, item 3: robust to the payload).

Why
---
A planned move's feedforward is the input of the planned model: with a payload
twice the model's (or a cart half of it) the plan drives the real crane through a
different motion and the loop swings to 0.3-0.66 rad (docs/planner.md, "The
grid"). Planning on the true mass while the controller kept the nominal model was
worse: the plan, its feedforward, the controller's linearisation and the filter's
prediction must all use the same model. Before a move the crane can be weighed.

How
---
:class:`WeighedMove` is a reference for :func:`crane_ctrl.loop.run_loop`:

1. For ``weigh_time`` seconds it holds the start (the cart at its start position,
   ``theta = 0``, the holding input of the model); the offset-free filter
   (``crane_ctrl.offsetfree``) estimates the input disturbance d meanwhile. At rest
   ``d_y = -(real weight - model weight)`` (Eq 1's y equation at rest).
2. At the first sample ``k_w`` with ``k_w Ts >= weigh_time`` the loop calls
   :meth:`WeighedMove.weigh`: the weight error is attributed to one mass
   (``mass``: "payload" or "cart", ``offsetfree.estimated_params``), the filter's
   and the controller's model are switched to it (the filter's d_y is rebased so
   that the model now carries the weight, ``DisturbanceFilter.set_params``), and
   the minimum-time move is planned on the weighed model from the estimate
   ``x_hat(k_w)`` at ``t0 = k_w Ts`` (``planner.plan_transfer``).
3. From then on the reference is that plan: plan, feedforward, controller and
   filter use one model.

What is recorded (``RunResult.extra["weighing"]``, and with the true crane
``experiment.run_scenario``'s ``metrics["weighing"]``): the switch sample and
time, the weighed model, whether the estimate was clipped, d_hat before the
switch, the planner's CPU and wall time (kept out of the sample's step time: a real crane
plans while it holds), and the plan's minimum time.

Settling times of a weighed run count from ``t = 0``: the weighing is part of the
move's cost.

Both masses uncertain (``mass = "both"``)
-----------------------------------------
At rest the weight tells only the total ``M + m``, not its split. Attributing it to
the wrong mass costs the loop its swing damping: with the cart twice the model's and
the payload half of it (``M + m`` = 2.5 kg), a weighing that gives the payload the
weight (1.0 + 1.5 kg) left every scenario unsettled after 8 s (docs/planner.md). With
``"both"`` the weighing scales both masses by the weight ratio, the move is planned on
that model, and early in the plan (sample ``k_w + ceil(SPLIT_START_FRACTION T_min /
Ts)``) the split is identified from the move (:func:`identify_split`): the cart's
horizontal force balance

    u_x = M xdd + m v_x,   v_x = xdd sin^2 th - (ydd + g) sin th cos th - L3 thd^2 sin th

(Eq 1 with the swing equation substituted: linear in the masses), integrated over
windows of SPLIT_WINDOW samples (no differentiated input), with ``M = W - m`` for the
weighed total ``W``, the positions differentiated by a Savitzky-Golay filter of the
measurements. If the move excites the swing enough (SPLIT_MIN_EXCITATION), the
standard error of ``m`` is below SPLIT_MAX_SE times ``W`` and both masses are within
``offsetfree.MASS_ESTIMATE_RANGE`` of the weighed ones, the filter's and the
controller's model switch to the identified split (the total, so the
holding input and d_y, unchanged) and the rest of the plan's feedforward is corrected to
it (:func:`split_input_correction`: the same motion with the mass moved between the
bodies needs dm times the payload's acceleration relative to the cart); otherwise (a
move without swing, e.g. straight up) the weighed model is kept, the record says why,
and the identification is repeated every SPLIT_RETRY_TIME s up to SPLIT_RETRY_WINDOW s
after the plan's end (the swing that rings after the move also tells the split; later,
the feedback biases the regression).
The plan stays the weighed one, but it is planned for every split the prior
``split_range`` (``planner.split_mass_range``: each true mass within [lo, hi] x the
model's) leaves of the weighed total (:func:`split_cart_mass`,
``PlannerLimits.split_cart_mass``: its tensions stay in the band at every such split),
and the identified payload mass is bounded by the same splits. Until the split is known
the loop tracks the move on the scaled split, which swings out further than planned (up
to 0.06 rad more in the first throw, before any identification can see it): such a move
is planned with its swing limit lowered by ``swing_margin``
(``planner.split_swing_margin``). When the prior leaves the payload less room than the
identification resolves (:func:`split_is_known`: at the corners of the prior, e.g. both
masses half the model's), the scaled split is the split: no margin, no identification.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from .errors import PlannerError
from .model import NX, Params, as_vector, holding_input
from .offsetfree import MASS_ESTIMATE_RANGE, estimated_params
from .settings import (
    SPLIT_MASS_RANGE,
    SPLIT_SWING_MARGIN,
    WEIGH_MASSES,
    check_choice,
    check_value,
    default,
)

__all__ = ["WeighedMove", "WEIGH_MASSES", "weighed_params", "identify_split",
           "split_cart_mass", "split_is_known", "split_input_correction"]

#: identify_split: the Savitzky-Golay window (samples) and polynomial order, the samples
#: per integral of the regression, and the largest standard error of m, as a fraction of
#: the weighed total, at which the split is taken. Measured on s1_right's move at M x 2,
#: m x 0.5 (m = 0.5 kg; 1 mm / 1 mrad noise, 20 draws): (7, 2) and 10 give m = 0.509
#: from the noise-free positions, 0.528 +- 0.084 kg noisy; (11, 3) 0.658 / 0.674 +- 0.083
#: (it rounds off the velocity's kinks where the throws switch); (9, 4) and (11, 5) are
#: unbiased noise-free but 0.63-0.71 +- 0.2 noisy; 5 / 20 samples per integral 0.43 +- 0.12
#: / 0.52 +- 0.12. Using the plan as an instrument removed the noise bias (0.500) but
#: doubled the spread (+- 0.156). On the split-robust plan (planner.split_mass_range,
#: 2026-12-17): (7, 2) 0.450 noise-free, 0.472 +- 0.092 noisy; (7, 3) 0.499 / 0.607 +- 0.199;
#: (9, 3) 0.504 / 0.531 +- 0.134. Planned with the swing margin (split_swing_margin), noise-free:
#: (7, 2) 0.483, (7, 3) 0.520, (5, 4) 0.501 (tests/test_weighing.py).
SPLIT_SG_WINDOW, SPLIT_SG_ORDER = 7, 2
SPLIT_WINDOW = 10
SPLIT_MAX_SE = 0.1
#: m/s: the least excitation (the norm of the regressor, the windows' change of the
#: payload's horizontal velocity relative to the cart) at which the split is taken. The
#: residuals of a move without swing are not white, so its standard error is too small:
#: on sweep_planned_both's 16 runs with an uncertain split x 5 noise seeds (2026-12-17),
#: every attempt that passed the standard-error gate with m off by more than 0.3 kg
#: (0.82-1.75 kg too heavy, on the vertical moves s2_up and s6_lower: 2 runs then swung
#: to 1.3 rad or did not settle) had an excitation of 0.08-0.21 m/s; the horizontal
#: moves' attempts have 0.48 m/s and more
SPLIT_MIN_EXCITATION = 0.3
#: the fewest samples of a move identify_split takes (a shorter plan is identified later)
SPLIT_MIN_SAMPLES = max(SPLIT_SG_WINDOW, 3 * SPLIT_WINDOW)
#: s between attempts after one that did not identify the split (from all the samples
#: since the weighing each time)
SPLIT_RETRY_TIME = 0.5
#: s after the plan's end up to which a split not yet identified is tried again. After the
#: move the input is mostly feedback, which correlates with the measurement noise, and the
#: regression drifts: s2_up at payload -50 %, cart +100 % went from m = 0.26 kg (1.8 s
#: after the plan's end) to 1.58 kg (6 s after; truth 0.5) while its excitation rose
#: towards SPLIT_MIN_EXCITATION. The splits found after a move were found 0.2-0.7 s after
#: its end (sweep_planned_both, 5 noise seeds, 2026-12-17)
SPLIT_RETRY_WINDOW = 1.5
#: the first attempt, as a fraction of the plan's minimum time after the weighing: early,
#: so that the controller, the filter and the feedforward (split_input_correction) fly
#: most of the move on the identified split. On sweep_planned_both (2026-12-17) at the
#: plan's end s4 at payload +100 %, cart -50 % peaked at 0.323 rad in the second half,
#: half-way 0.224 rad. Over its 16 runs with an uncertain split x 5 noise seeds, peak
#: within the bound: half-way 70/80 without the feedforward correction, 71/80 at 0.3
#: without it; with it (a scratch version) 74/80 and one held sample half-way, 74/80 and
#: none at 0.3. All 160 runs x 5 seeds as built: 154/160, 0 held (docs/planner.md)
SPLIT_START_FRACTION = 0.3


def weighed_params(p, d_hat, mass: str):
    """(p_w (4,), clipped): the model p = [M, m, L3, g] with the weight error of d_hat
    attributed to ``mass`` ("payload", "cart": ``offsetfree.estimated_params``; "both":
    both masses scaled by (real weight) / (model weight), the ratio clipped to
    ``offsetfree.MASS_ESTIMATE_RANGE``)."""
    if mass != "both":
        return estimated_params(p, d_hat, mass)
    p = np.array(p, dtype=float)
    total = p[0] + p[1]
    ratio = (total - float(d_hat[1]) / p[3]) / total
    lo, hi = MASS_ESTIMATE_RANGE
    clipped = not lo <= ratio <= hi
    p[:2] *= min(max(ratio, lo), hi)
    return p, clipped


def identify_split(Y, U, p, Ts: float, m_bounds: tuple | None = None) -> dict:
    """The split of the total ``M + m`` of ``p`` identified from a move (module docstring).

    Parameters
    ----------
    Y : (n + 1, 3) array_like, the measurements [x_R, y_R, theta] at samples 0 ... n
    U : (n, 2) array_like, the inputs applied (held) over samples 0 ... n - 1
    p : (4,) [M, m, L3, g], the weighed model (its total is kept, its L3 and g used)
    Ts : float, the sample period (s)
    m_bounds : (lo, hi) kg, optional: the payload masses the prior allows (the splits
        of :func:`split_cart_mass`); the least-squares m is clipped into them (the
        bounded one-parameter fit), and the clip is recorded

    Returns
    -------
    dict: ``params`` (4,) the identified model (``p`` if not identified), ``m``, ``m_se``
    (kg, the estimate and the standard error of the least-squares one), ``m_ls`` (the
    least-squares estimate before ``m_bounds``), ``clipped`` (bool), ``excitation``
    (m/s, the regressor's norm; the split is taken from SPLIT_MIN_EXCITATION on),
    ``identified`` (bool), ``reason`` (why not, else "").

    Raises ValueError naming the value for inconsistent shapes, too few samples or a
    non-positive Ts.
    """
    from scipy.signal import savgol_filter

    Y, U = np.asarray(Y, dtype=float), np.asarray(U, dtype=float)
    p = np.asarray(p, dtype=float)
    n = U.shape[0] if U.ndim == 2 else -1
    if U.ndim != 2 or U.shape[1] != 2 or Y.shape != (n + 1, 3):
        raise ValueError(f"Y must be (n + 1, 3) and U (n, 2); got {Y.shape} and {U.shape}")
    if n < SPLIT_MIN_SAMPLES:
        raise ValueError(f"identify_split needs at least {SPLIT_MIN_SAMPLES} samples of a "
                         f"move; got {n}")
    if not (math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a finite positive number; got {Ts!r}")
    M, m, L3, g = (float(v) for v in p)
    W = M + m
    lo, hi = MASS_ESTIMATE_RANGE

    def sg(col, deriv):
        return savgol_filter(Y[:, col], SPLIT_SG_WINDOW, SPLIT_SG_ORDER, deriv=deriv,
                             delta=Ts)

    xd, th, thd = sg(0, 1), sg(2, 0), sg(2, 1)
    xdd, ydd = sg(0, 2), sg(1, 2)
    s, c = np.sin(th), np.cos(th)
    vx = xdd * s * s - (ydd + g) * s * c - L3 * thd * thd * s
    starts = np.arange(0, n - SPLIT_WINDOW + 1, SPLIT_WINDOW)
    ends = starts + SPLIT_WINDOW
    dxd = xd[ends] - xd[starts]
    cum_v = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * Ts)])  # trapezoid
    cum_u = np.concatenate([[0.0], np.cumsum(U[:, 0] * Ts)])  # u held over each sample
    r = (cum_v[ends] - cum_v[starts]) - dxd  # int u_x - W dxd = m (int v_x - dxd)
    b = (cum_u[ends] - cum_u[starts]) - W * dxd
    m_ls = float(r @ b / (r @ r)) if r @ r > 0 else math.nan
    se = (math.sqrt(float(np.sum((b - r * m_ls) ** 2)) / (r.size - 1) / float(r @ r))
          if math.isfinite(m_ls) else math.inf)
    m_est, clipped = m_ls, False
    if m_bounds is not None and math.isfinite(m_ls):
        m_est = min(max(m_ls, m_bounds[0]), m_bounds[1])
        clipped = m_est != m_ls
    out = {"params": p.tolist(), "m": m_est, "m_se": se, "m_ls": m_ls, "clipped": clipped,
           "excitation": float(np.sqrt(r @ r)), "identified": False, "reason": ""}
    if not out["excitation"] >= SPLIT_MIN_EXCITATION:
        out["reason"] = (f"excitation {out['excitation']:.3g} m/s below "
                         f"SPLIT_MIN_EXCITATION = {SPLIT_MIN_EXCITATION:g} m/s (too little "
                         "swing: the standard error is not to be trusted)")
    elif not se <= SPLIT_MAX_SE * W:
        out["reason"] = (f"standard error of m {se:.3g} kg above {SPLIT_MAX_SE:g} x (M + m) "
                         f"= {SPLIT_MAX_SE * W:.3g} kg (too little swing or horizontal motion)")
    elif not (lo * m <= m_est <= hi * m and lo * M <= W - m_est <= hi * M):
        out["reason"] = (f"split M = {W - m_est:.4g} kg, m = {m_est:.4g} kg outside "
                         f"{MASS_ESTIMATE_RANGE} x the weighed ({M:.4g}, {m:.4g}) kg")
    else:
        out.update(params=[W - m_est, m_est, L3, g], identified=True)
    return out


def split_cart_mass(params: Params, total: float, split_range) -> tuple | None:
    """The cart masses (M_lo, M_hi) kg of the splits ``(M', total - M')`` of a weighed
    ``total`` that keep both masses within ``split_range`` = (lo, hi) times the model's
    ``params`` (``M' in [lo M, hi M]`` and ``total - M' in [lo m, hi m]``): the range
    ``PlannerLimits.split_cart_mass`` plans for. None when it is a single split (the
    total at either end of ``[lo, hi] (M + m)``: nothing is uncertain) or empty (the
    weight is outside what the range allows; the move is then planned on the scaled
    split alone)."""
    M_lo, M_hi = _split_bounds(params, total, split_range)
    if not M_hi - M_lo > 1e-9 * total:
        return None
    return (float(M_lo), float(M_hi))


def _split_bounds(params: Params, total: float, split_range) -> tuple:
    """(M_lo, M_hi): the cart masses of the splits of ``total`` with both masses within
    ``split_range`` times ``params``' (M_lo > M_hi: none)."""
    lo, hi = split_range
    return (max(lo * params.M, total - hi * params.m),
            min(hi * params.M, total - lo * params.m))


def split_is_known(params: Params, total: float, split_range) -> bool:
    """True when the prior ``split_range`` = (lo, hi) leaves the payload mass less than
    SPLIT_MAX_SE x ``total`` of room at the weighed ``total`` (clipped into the totals
    the prior allows, [lo, hi] x (M + m) of ``params``: a weighed total outside them by
    its own estimation error is at the prior's edge): no identification could tell more,
    so the scaled split is kept. Why: at the prior's corners (both masses lo or hi times
    the model's) every split the prior allows is the scaled one, while an identification
    from a move without horizontal motion, tried again and again, can pass its
    standard-error gate on noise (s2_up at both masses -50 %: m = 0.89 kg for 0.5)."""
    lo, hi = split_range
    W0 = params.M + params.m
    M_lo, M_hi = _split_bounds(params, min(max(float(total), lo * W0), hi * W0), split_range)
    return M_hi - M_lo < SPLIT_MAX_SE * float(total)


def split_input_correction(plan, dm: float) -> np.ndarray:
    """(N, 2) N: the change of a plan's held inputs ``plan.U`` that keeps its motion when
    ``dm`` kg of its model's total moves from the cart to the payload (dm < 0: the other
    way).

    Why: summed over both bodies, Eq 1 is ``u = M a_c + m a_p + (M + m) g e_y`` (a_c, a_p
    the cart's and the payload's accelerations), and the swing equation does not contain
    the masses; so at a fixed total the same motion needs ``u + dm (a_p - a_c)``, dm
    times the payload's acceleration relative to the cart. Under the zero-order hold a
    sample's input is constant: its change is dm times that acceleration's mean over the
    sample, which is the change of the relative velocity ``L3 theta' (cos theta,
    sin theta)`` from ``X[k]`` to ``X[k + 1]`` divided by Ts. The impulse of every
    sample is then exact; within a sample the correction is a mean (the motion off by
    O(Ts^2) per sample, tests/test_weighing.py measures it).

    ValueError naming the value for a ``dm`` that is not a finite number."""
    if isinstance(dm, bool) or not (isinstance(dm, (int, float, np.floating))
                                    and math.isfinite(dm)):
        raise ValueError(f"dm must be a finite number (kg moved to the payload); got {dm!r}")
    X = np.asarray(plan.X, dtype=float)
    w = plan.params.L3 * X[:, 5]
    v_rel = np.column_stack([w * np.cos(X[:, 4]), w * np.sin(X[:, 4])])
    return float(dm) * np.diff(v_rel, axis=0) / plan.Ts


class WeighedMove:
    """Hold the start for ``weigh_time`` s, then the move planned on the weighed model.

    Parameters
    ----------
    x0 : (6,) array_like, the scenario's start state (an initial swing is damped by
        the hold: the hold's reference has ``theta = 0``)
    target : (2,) array_like, the cart's rest position at the end
    params : Params, the controller's and filter's model before weighing
    geom : cables.CableGeometry or None (default geometry)
    limits : planner.PlannerLimits or None (defaults)
    weigh_time : float, > 0 s (``planner.weigh_time``)
    mass : "payload", "cart" or "both" (``planner.weigh_mass``): which mass carries
        the weight error; "both": both in proportion, the split identified during the
        move (:meth:`identify`)
    split_range : (lo, hi) or () (``planner.split_mass_range``), with ``mass = "both"``:
        each true mass lies within these factors of ``params``' (0 < lo <= 1 <= hi); the
        move keeps its tension band for every split of the weighed total this allows
        (:func:`split_cart_mass`, ``PlannerLimits.split_cart_mass``); (): off
    swing_margin : float, rad, 0 <= swing_margin < the limits' theta_max
        (``planner.split_swing_margin``), with ``mass = "both"`` and a split the prior
        does not fix (:func:`split_is_known`): the move is planned with
        ``theta_max - swing_margin``
    Ts, substeps : the loop's sample period and plant substeps (the plan is exact
        under this zero-order hold)

    Attributes
    ----------
    plan : planner.PlannedTransfer or None (before the weighing)
    params_weighed : Params or None;  record : dict or None (see :meth:`weigh`)

    Raises
    ------
    ValueError
        Naming the value, for a bad ``weigh_time``, ``mass``, ``split_range``,
        ``swing_margin``, ``Ts`` or ``substeps``.
    """

    def __init__(self, x0, target, params: Params, geom=None, limits=None, *,
                 weigh_time: float, mass: str = "payload",
                 split_range: tuple = SPLIT_MASS_RANGE,
                 swing_margin: float = SPLIT_SWING_MARGIN, Ts: float = 0.01,
                 substeps: int = 10):
        if not isinstance(params, Params):
            raise ValueError(f"params must be a crane_ctrl.model.Params; got "
                             f"{type(params).__name__}")
        if not (isinstance(weigh_time, (int, float)) and not isinstance(weigh_time, bool)
                and math.isfinite(weigh_time) and weigh_time > 0):
            raise ValueError(f"weigh_time must be a finite number > 0 s; got {weigh_time!r}")
        check_choice("weigh_mass", mass, WEIGH_MASSES)
        split_range = tuple(check_value(
            "planner.split_mass_range",
            list(split_range) if isinstance(split_range, (tuple, list)) else split_range,
            shown="split_range"))
        swing_margin = check_value("planner.split_swing_margin", swing_margin,
                                   shown="swing_margin")
        theta_max = limits.theta_max if limits is not None else default("planner.theta_max")
        if not swing_margin < theta_max:
            raise ValueError(f"swing_margin must be below the swing limit theta_max = "
                             f"{theta_max:g} rad; got {swing_margin!r}")
        if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts must be a finite positive number; got {Ts!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer; got {substeps!r}")
        self.x0 = as_vector(x0, NX, "x0").copy()
        self.target = as_vector(target, 2, "target").copy()
        self.params, self.geom, self.limits = params, geom, limits
        self.weigh_time, self.mass, self.split_range = float(weigh_time), mass, split_range
        self.swing_margin = float(swing_margin)
        self.Ts, self.substeps = float(Ts), substeps
        self._x_hold = np.array([self.x0[0], 0.0, self.x0[2], 0.0, 0.0, 0.0])
        self._u_hold = holding_input(self._x_hold, params)
        self.plan = None
        self.params_weighed = None
        self.record = None
        self._k_weigh = None
        self._du_split = None  # the plan's input correction once the split is identified

    def switch_sample(self, Ts: float) -> int:
        """The sample k_w >= 1 at which the loop weighs: ``ceil(weigh_time / Ts)``.
        ValueError if ``Ts`` is not the period the move is planned for."""
        if abs(float(Ts) - self.Ts) > 1e-12 * self.Ts:
            raise ValueError(f"the loop's Ts = {Ts!r} s differs from the weighed move's "
                             f"Ts = {self.Ts!r} s (its plan is exact for that period)")
        return max(1, math.ceil(self.weigh_time / self.Ts - 1e-9))

    def at(self, t: float):
        """(x_d (6,), u_d (2,)): the hold before the weighing, then the plan; once the
        split is identified, the plan's input corrected to it
        (:func:`split_input_correction`)."""
        if self.plan is None:
            return self._x_hold.copy(), self._u_hold.copy()
        x_d, u_d = self.plan.at(t)
        if self._du_split is not None:
            k = self.plan.interval(t)
            if k is not None:
                u_d += self._du_split[k]
        return x_d, u_d

    @property
    def T_min_time(self) -> float:
        """The weighed plan's minimum time (s). ValueError before the weighing."""
        if self.plan is None:
            raise ValueError("the weighed move is planned during the run (at t = "
                             f"{self.weigh_time:g} s); run it first")
        return self.plan.T_min_time

    def weigh(self, p_weighed, x_hat, k: int, t: float, **record) -> None:
        """Plan the move on the weighed model ``p_weighed`` (4,) from the estimate
        ``x_hat`` (6,) at ``t0 = t``; called once by the loop at sample ``k``.

        ``record`` (the loop's figures: d_hat, clipped) is kept in :attr:`record`
        with the weighed model, the plan's minimum time and the planner's CPU time.

        Raises
        ------
        PlannerError
            When no move exists on the weighed model (the message names the mass and
            the constraint).
        """
        from .planner import PlannerLimits, plan_transfer

        p = Params(*(float(v) for v in p_weighed))
        limits = self.limits if self.limits is not None else PlannerLimits()
        split, known = None, False
        if self.mass == "both":
            if self.split_range:
                known = split_is_known(self.params, p.M + p.m, self.split_range)
                split = split_cart_mass(self.params, p.M + p.m, self.split_range)
                if split is not None:
                    limits = replace(limits, split_cart_mass=split)
            if not known:  # flown on the scaled split until identified
                limits = replace(limits, theta_max=limits.theta_max - self.swing_margin)
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            plan = plan_transfer(x_hat, self.target, p, self.geom, limits, Ts=self.Ts,
                                 substeps=self.substeps, t0=t)
        except PlannerError as exc:
            mass = {"payload": p.m, "cart": p.M, "both": p.M + p.m}[self.mass]
            raise PlannerError(f"weighing at t = {t:.2f} s ({self.mass} mass "
                               f"{mass:.4g} kg): no move "
                               f"on the weighed model: {exc}",
                               constraint=exc.constraint) from exc
        self.plan, self.params_weighed, self._k_weigh = plan, p, int(k)
        self.record = {"k": int(k), "t": float(t), "mass": self.mass,
                       "params": p.vector().tolist(), "T_min_time": float(plan.T_min_time),
                       "plan_duration": float(plan.duration),
                       "plan_cpu_s": time.process_time() - cpu,
                       "plan_wall_s": time.perf_counter() - wall, **record}
        if self.mass == "both":  # the split range and swing limit planned for; "split"
            # is replaced by identify() unless the run ends first or the prior fixes it
            self.record.update(split_cart_mass=split, split_known=known,
                               theta_max=float(limits.theta_max))
            reason = ("the run ended before the split sample" if not known else
                      f"the prior (split_mass_range {list(self.split_range)}) leaves the "
                      f"payload less than {SPLIT_MAX_SE:g} x (M + m) of room at the weighed "
                      f"total {p.M + p.m:.4g} kg: the scaled split kept")
            self.record["split"] = {"params": p.vector().tolist(), "identified": False,
                                    "known": known, "reason": reason}

    def split_sample(self) -> int | None:
        """With ``mass = "both"``, after :meth:`weigh`: the next sample at which the loop
        identifies the split: first ``k_w + ceil(SPLIT_START_FRACTION T_min / Ts)`` (at
        least SPLIT_MIN_SAMPLES after ``k_w``), then, while it is not
        identified, every SPLIT_RETRY_TIME s up to SPLIT_RETRY_WINDOW s after the plan's
        end (the swing that rings after the move also tells the split); None once
        identified, after the window (the scaled split kept), when the prior fixes the
        split (:func:`split_is_known`), or for another ``mass``."""
        if self.mass != "both" or self.plan is None or self.record["split_known"]:
            return None
        split = self.record["split"]
        if split.get("identified"):
            return None
        first = math.ceil(SPLIT_START_FRACTION * self.plan.T_min_time / self.Ts - 1e-9)
        first = self._k_weigh + max(first, SPLIT_MIN_SAMPLES)
        if "k" not in split:
            return first
        last = self._k_weigh + math.ceil((self.plan.T_min_time + SPLIT_RETRY_WINDOW)
                                         / self.Ts - 1e-9)
        nxt = split["k"] + max(1, round(SPLIT_RETRY_TIME / self.Ts))
        return nxt if nxt <= last else None

    def identify(self, Y, U, k: int, t: float):
        """Identify the split from the move (:func:`identify_split` on the measurements
        ``Y`` and inputs ``U`` since the weighing, the payload mass bounded by the
        prior's splits, ``record["split_cart_mass"]``); record it in ``record["split"]``
        with its CPU and wall time (the first call imports scipy.signal, about 1.5 s
        here: the loop keeps it out of the sample's step time, as the planner's), the
        number of ``attempts`` and every attempt's ``tries`` (k, m_ls, m_se, reason).
        Once identified, :meth:`at` adds the plan's input correction to the split
        (:func:`split_input_correction`; its largest entry over the rest of the plan in
        ``input_correction_max``, N). Returns the identified model (4,) or None when it
        is not identified."""
        cpu, wall = time.process_time(), time.perf_counter()
        p = self.params_weighed
        split = self.record["split_cart_mass"]
        bounds = None if split is None else (p.M + p.m - split[1], p.M + p.m - split[0])
        res = identify_split(Y, U, p.vector(), self.Ts, bounds)
        tries = [*self.record["split"].get("tries", []),
                 {"k": int(k), "m_ls": res["m_ls"], "m_se": res["m_se"],
                  "excitation": res["excitation"], "reason": res["reason"]}]
        correction = {}
        if res["identified"]:  # the rest of the plan flown with the identified split
            self._du_split = split_input_correction(self.plan, res["params"][1] - p.m)
            rest = self._du_split[max(0, k - self._k_weigh):]
            correction["input_correction_max"] = (float(np.max(np.abs(rest))) if rest.size
                                                  else 0.0)
        self.record["split"] = {"k": int(k), "t": float(t), **res, "attempts": len(tries),
                                "tries": tries, **correction,
                                "cpu_s": time.process_time() - cpu,
                                "wall_s": time.perf_counter() - wall}
        return np.array(res["params"]) if res["identified"] else None
