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
"""

from __future__ import annotations

import math
import time

import numpy as np

from .errors import PlannerError
from .model import NX, Params, as_vector, holding_input
from .settings import WEIGH_MASSES, check_choice

__all__ = ["WeighedMove", "WEIGH_MASSES"]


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
    mass : "payload" or "cart" (``planner.weigh_mass``): which mass carries the
        weight error
    Ts, substeps : the loop's sample period and plant substeps (the plan is exact
        under this zero-order hold)

    Attributes
    ----------
    plan : planner.PlannedTransfer or None (before the weighing)
    params_weighed : Params or None;  record : dict or None (see :meth:`weigh`)

    Raises
    ------
    ValueError
        Naming the value, for a bad ``weigh_time``, ``mass``, ``Ts`` or ``substeps``.
    """

    def __init__(self, x0, target, params: Params, geom=None, limits=None, *,
                 weigh_time: float, mass: str = "payload", Ts: float = 0.01,
                 substeps: int = 10):
        if not isinstance(params, Params):
            raise ValueError(f"params must be a crane_ctrl.model.Params; got "
                             f"{type(params).__name__}")
        if not (isinstance(weigh_time, (int, float)) and not isinstance(weigh_time, bool)
                and math.isfinite(weigh_time) and weigh_time > 0):
            raise ValueError(f"weigh_time must be a finite number > 0 s; got {weigh_time!r}")
        check_choice("weigh_mass", mass, WEIGH_MASSES)
        if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"Ts must be a finite positive number; got {Ts!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer; got {substeps!r}")
        self.x0 = as_vector(x0, NX, "x0").copy()
        self.target = as_vector(target, 2, "target").copy()
        self.params, self.geom, self.limits = params, geom, limits
        self.weigh_time, self.mass = float(weigh_time), mass
        self.Ts, self.substeps = float(Ts), substeps
        self._x_hold = np.array([self.x0[0], 0.0, self.x0[2], 0.0, 0.0, 0.0])
        self._u_hold = holding_input(self._x_hold, params)
        self.plan = None
        self.params_weighed = None
        self.record = None

    def switch_sample(self, Ts: float) -> int:
        """The sample k_w >= 1 at which the loop weighs: ``ceil(weigh_time / Ts)``.
        ValueError if ``Ts`` is not the period the move is planned for."""
        if abs(float(Ts) - self.Ts) > 1e-12 * self.Ts:
            raise ValueError(f"the loop's Ts = {Ts!r} s differs from the weighed move's "
                             f"Ts = {self.Ts!r} s (its plan is exact for that period)")
        return max(1, math.ceil(self.weigh_time / self.Ts - 1e-9))

    def at(self, t: float):
        """(x_d (6,), u_d (2,)): the hold before the weighing, then the plan."""
        if self.plan is None:
            return self._x_hold.copy(), self._u_hold.copy()
        return self.plan.at(t)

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
        from .planner import plan_transfer

        p = Params(*(float(v) for v in p_weighed))
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            plan = plan_transfer(x_hat, self.target, p, self.geom, self.limits, Ts=self.Ts,
                                 substeps=self.substeps, t0=t)
        except PlannerError as exc:
            raise PlannerError(f"weighing at t = {t:.2f} s ({self.mass} mass "
                               f"{p.m if self.mass == 'payload' else p.M:.4g} kg): no move "
                               f"on the weighed model: {exc}",
                               constraint=exc.constraint) from exc
        self.plan, self.params_weighed = plan, p
        self.record = {"k": int(k), "t": float(t), "mass": self.mass,
                       "params": p.vector().tolist(), "T_min_time": float(plan.T_min_time),
                       "plan_duration": float(plan.duration),
                       "plan_cpu_s": time.process_time() - cpu,
                       "plan_wall_s": time.perf_counter() - wall, **record}
