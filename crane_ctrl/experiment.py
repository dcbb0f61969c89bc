"""The experiment driver: one closed-loop run of a scenario -> its time series and metrics.

``sim`` (the paper's tables), ``sweep`` (grids and Monte Carlo over the same dotted
config keys) and ``compare`` (H-infinity vs the baselines) are front-ends over
:func:`run_scenario`; :func:`plant_of` is the one way a plant error is applied
(``plant.M_pct`` & co. in a config file, the sim's Table II deltas).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from . import cables, loop, model
from .errors import CraneError
from .hinf import min_rho
from .hkf import estimation_rmse
from .metrics import convergence_times, rmse, settled, tension_counts
from .model import Params
from .refs import Setpoint
from .settings import SPLIT_MASS_RANGE, SPLIT_SWING_MARGIN, LoopConfig, RunResult, Tuning
from .settling import settling


def plant_of(params: Params, percent: dict) -> Params:
    """The true crane: ``params`` with each named parameter scaled by (1 + pct/100).

    ``percent``: {"M" | "m" | "L3": percent}, e.g. {"M": 30} for a cart 30 % heavier.
    """
    return params.replace(**{name: getattr(params, name) * (1.0 + pct / 100.0)
                             for name, pct in percent.items()})


@dataclass
class ScenarioResult:
    """One closed-loop run and its metrics.

    Attributes
    ----------
    name : str
    run : loop.RunResult (time series: t (N,), x, x_hat, x_d (N, 6), u, u_ff (N, 2))
    metrics : dict with ``rmse`` (6,) (Table I/II), ``convergence_times`` (6,) s
        (Table IV, nan = not converged), ``estimation_rmse`` (6,) (Table III),
        ``settling_time`` s and ``converged`` (``metrics.settled``: +-1 cm, +-0.01 rad),
        ``u_peak`` (2,) N, ``theta_peak`` rad, ``riccati_failures``,
        ``filter_fallbacks``, ``wall_time_s``, ``step_time_mean_s``,
        ``step_time_max_s``, ``cables`` (dict or None), ``settling``
        (``settling.settling``: ±1 cm / ±0.01 rad, hook ±50 mm, port acceptance) and
        ``tension_projected`` (samples, or None without the projection), ``rho_raised``
        (samples solved at a raised rho, or None without ``loop.rho_fallback``),
        ``rho_peak`` (the largest rho used, or None); after a weighing
        (``weighing.WeighedMove``) ``weighing`` (:func:`weighing_summary`).
    """

    name: str
    run: RunResult
    metrics: dict = field(default_factory=dict)


def initial_operating_point(scenario, params: Params, loop_config: LoopConfig):
    """(x*, u*) the controller linearises at on its first sample (Eqs 33-34)."""
    x0 = scenario.x0()
    u0 = model.holding_input(x0, params) if loop_config.feedforward == "model" else np.zeros(2)
    return x0, u0


def min_rho_at_start(scenario, params: Params, tuning: Tuning,
                     loop_config: LoopConfig, rtol: float = 1e-6) -> float:
    """Smallest feasible rho of Eq 49 at the scenario's initial operating point
    (``hinf.min_rho``, bracketed to ``rtol`` relative)."""
    A, B = model.linearize(*initial_operating_point(scenario, params, loop_config), params)
    return float(min_rho(A, B, tuning.Q, r=tuning.r, L=tuning.L, rtol=rtol))


def cable_summary(run, plant_params: Params, geom) -> dict | None:
    """Tension counts (``metrics.tension_counts``), winch torques and energies along a
    run, or None without a geometry; ``{"error": ...}`` where tensions are undefined."""
    if geom is None:
        return None
    try:
        counts = tension_counts(run.x, run.u, geom)
        ws = cables.winch_series(run.t, run.x, run.u, geom, params=plant_params)
    except CraneError as exc:
        return {"error": str(exc)}
    return {**counts, "peak_torque": [float(v) for v in ws["peaks"]["tau_abs"]],
            "energy": [float(v) for v in ws["energy"]]}


def run_scenario(scenario, *, params: Params | None = None, plant_params: Params | None = None,
                 tuning: Tuning | None = None, config: LoopConfig | None = None,
                 filter_settings=None, seed: int = 0, reference=None, controller=None,
                 geom=None, name: str | None = None,
                 disturbance_settings=None, filter_class=None) -> ScenarioResult:
    """One closed-loop run of a scenario on the nonlinear plant, with its metrics.

    Parameters
    ----------
    scenario : scenarios.Scenario
        Start (rest at ``x0()``) and target.
    params : Params, the controller's (and filter's) model; default nominal.
    plant_params : Params, the true crane; default ``params``.
    tuning, config, filter_settings, seed, disturbance_settings, filter_class : as for
        :func:`crane_ctrl.loop.run_loop`.
    reference : object with ``at(t) -> (x_d, u_d)``; default a setpoint step to the
        target at t = 0 (``refs.Setpoint``).
    controller : optional controller object (e.g. the C backend's).
    geom : cables.CableGeometry, optional: if given (and crane_ctrl.cables exists)
        start and target are checked against the workspace first
        (WorkspaceError), and tensions/torques are recorded in ``metrics["cables"]``.

    Returns
    -------
    ScenarioResult
    """
    params = params or Params()
    plant_params = plant_params or params
    config = config or LoopConfig()
    name = name or scenario.name
    if geom is not None:
        cables.check_point(*scenario.start, plant_params, geom,
                           what=f"scenario {scenario.name!r}: start")
        cables.check_point(*scenario.target, plant_params, geom,
                           what=f"scenario {scenario.name!r}: target")
    if reference is None:
        reference = Setpoint(scenario.target[0], scenario.target[1], params)
    tic = time.perf_counter()
    run = loop.run_loop(reference, scenario.x0(), params=params, plant_params=plant_params,
                        tuning=tuning, config=config, filter_settings=filter_settings,
                        seed=seed, name=name, controller=controller,
                        disturbance_settings=disturbance_settings, geom=geom,
                        filter_class=filter_class)
    wall = time.perf_counter() - tic
    settling_time, converged = settled(run.t, run.x, run.x_d[-1])
    metrics = {
        "rmse": rmse(run),
        "convergence_times": convergence_times(run.t, run.error),
        "estimation_rmse": estimation_rmse(run.x, run.x_hat),
        "u_peak": np.abs(run.u).max(axis=0),
        # position error (x_R, y_R) at the last sample and its mean over the last 1 s
        "final_offset": run.error[-1, [0, 2]],
        "final_offset_mean_1s": run.error[run.t >= run.t[-1] - 1.0 + 1e-9][:, [0, 2]].mean(axis=0),
        "d_hat_final": run.extra["d_hat"][-1] if "d_hat" in run.extra else None,
        "theta_peak": float(np.abs(run.x[:, 4]).max()),
        "settling_time": settling_time,
        "converged": converged,
        "riccati_failures": len(run.riccati_failures),
        "filter_fallbacks": len(run.filter_fallbacks),
        "wall_time_s": wall,
        "step_time_total_s": float(run.step_times.sum()),
        "step_time_mean_s": float(run.step_times.mean()),
        "step_time_max_s": float(run.step_times.max()),
        "cables": cable_summary(run, plant_params, geom),
        # the defined metric (crane_ctrl.settling): +-1 cm, +-0.01 rad; hook +-50 mm / 5 s
        "settling": settling(run, L3=plant_params.L3, target=scenario.x_target()),
        # samples where the tension projection changed u (None: projection off)
        "tension_projected": (int(run.extra["tension_projected"].size)
                              if "tension_projected" in run.extra else None),
        # samples where the winch torque limit shaped u, and where no tension in the
        # band met it (None: loop.torque_limit off)
        "torque_limited": (int(run.extra["torque_limited"].size)
                           if "torque_limited" in run.extra else None),
        "torque_infeasible": (int(run.extra["torque_infeasible"].size)
                              if "torque_infeasible" in run.extra else None),
        # samples solved at a raised rho (rho scheduling; None: loop.rho_fallback off)
        "rho_raised": (int(run.extra["rho_raised"].size) if "rho_raised" in run.extra
                       else None),
        # samples whose own rho solved within the back-off of its bound (raised or held)
        "rho_backed_off": (int(run.solver_stats.get("rho_backed_off", 0))
                           if "rho_raised" in run.extra else None),
        "rho_peak": (float(run.extra["rho_raised_rho"].max())
                     if run.extra.get("rho_raised_rho") is not None
                     and run.extra["rho_raised_rho"].size else None),
    }
    if run.extra.get("weighing"):  # a weighing before the move: its estimate vs the truth
        metrics["weighing"] = weighing_summary(run.extra["weighing"], plant_params)
    return ScenarioResult(name=name, run=run, metrics=metrics)


def weighing_summary(record: dict, plant_params: Params) -> dict:
    """The loop's weighing record (``extra["weighing"]``) with the weighed mass against
    the true crane's: ``estimate`` and ``true`` (kg; with ``weigh_mass`` "both" the total
    M + m), ``error_pct``, ``time`` (s, the switch), ``clipped``, ``T_min_time`` (s, the
    plan on the weighed model); with "both" also ``split`` (``WeighedMove.identify``)."""
    pw, pt = record["params"], plant_params.vector()
    if record["mass"] == "both":  # the weighed total (its split: record["split"])
        est, true = pw[0] + pw[1], pt[0] + pt[1]
    else:
        i = 1 if record["mass"] == "payload" else 0
        est, true = pw[i], pt[i]
    return {**record, "estimate": float(est), "true": float(true),
            "error_pct": float(100.0 * (est - true) / true), "time": record["t"]}


def planner_limits(planner: dict):
    """The ``planner.PlannerLimits`` of a config's ``[planner]`` values."""
    from .planner import PlannerLimits

    return PlannerLimits(theta_max=planner["theta_max"], tension_margin=planner["t_max_margin"],
                         torque_margin=planner["torque_margin"])


@lru_cache(maxsize=1)
def code_id() -> bytes:
    """What else decides a plan or a run: the runtime's sources, the generated model's
    manifest and the numerical packages' versions (a cached plan of other code is never
    used; a sweep's run ids include it, so its rows from other code are not reused)."""
    from importlib.metadata import version

    h = hashlib.sha256()
    pkg = Path(__file__).resolve().parent
    for path in sorted(pkg.glob("*.py")):
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    h.update((model.generated_dir() / "MANIFEST.json").read_bytes())
    for name in ("casadi", "numpy", "scipy"):
        h.update(f"{name} {version(name)}".encode())
    return h.digest()


def plan_key(x0: tuple, target: tuple, params: Params, geom, limits, Ts: float,
             substeps: int) -> str:
    """The plan cache's name of a planned move: sha256 over its inputs (the floats by
    repr, exact) and :func:`code_id`."""
    h = hashlib.sha256(code_id())
    h.update(repr((x0, target, params, geom, limits, float(Ts), int(substeps))).encode())
    return h.hexdigest()[:32]


@dataclass(eq=False)
class PlanCache:
    """The sim's plan cache: a planned move is looked up as ``<plan_key>.npz`` in
    ``write`` (this report's ``plans/``, where another worker may have left it) and then
    in ``read`` (the previous report's, or None) before it is planned, and every plan a
    run uses is left in ``write``, so the next report has it. ``sources`` counts where
    this run's plans came from: "planned", "cache" or "memory" (this process's)."""

    read: Path | None
    write: Path
    sources: dict = field(default_factory=dict)

    def load(self, key: str):
        """The cached plan of ``key``, or None (a file that cannot be read is counted in
        ``sources["unreadable"]`` and the move is planned again)."""
        import zipfile

        from .planner import PlannedTransfer

        for folder in (self.write, self.read):
            path = folder / f"{key}.npz" if folder is not None else None
            if path is not None and path.exists():
                try:
                    return PlannedTransfer.load(path)
                except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile):
                    self.sources["unreadable"] = self.sources.get("unreadable", 0) + 1
        return None

    def keep(self, key: str, plan, source: str) -> None:
        """Leave ``plan`` in ``write`` (if not there yet, or unreadable there) and count
        its ``source``."""
        path = self.write / f"{key}.npz"
        if source == "planned" or not path.exists():
            self.write.mkdir(parents=True, exist_ok=True)
            plan.save(path)
        self.sources[source] = self.sources.get(source, 0) + 1


_PLANS: dict = {}  # plan_key -> PlannedTransfer: this process's plans (the last 64)


def _planned(x0: tuple, target: tuple, params: Params, geom, limits, Ts: float,
             substeps: int, cache: PlanCache | None = None):
    """The planned move of these inputs: from this process's plans, the plan cache, or
    ``planner.plan_transfer`` (in that order)."""
    key = plan_key(x0, target, params, geom, limits, Ts, substeps)
    source, plan = "memory", _PLANS.get(key)
    if plan is None and cache is not None:
        source, plan = "cache", cache.load(key)
    if plan is None:
        from .planner import plan_transfer

        source, plan = "planned", plan_transfer(np.array(x0), np.array(target), params,
                                                geom, limits, Ts=Ts, substeps=substeps)
    if source != "memory":
        if len(_PLANS) >= 64:
            _PLANS.pop(next(iter(_PLANS)))
        _PLANS[key] = plan
    if cache is not None:
        cache.keep(key, plan, source)
    return plan


def scenario_reference(scenario, params: Params, geom, loop_config: LoopConfig,
                       planner: dict | None, plan_cache: PlanCache | None = None):
    """The reference of a config's run: None (the setpoint step of :func:`run_scenario`)
    for ``planner.reference = "step"``, else the minimum-time planned move of the
    controller's model under ``[planner]`` (``theta_max``, ``t_max_margin``) and the
    cable geometry, exact under the loop's zero-order hold. Plans are kept per process
    by (x0, target, model, geometry, limits, Ts, substeps) and, with ``plan_cache``
    (:class:`PlanCache`, the sim's), on disk across runs. With ``planner.weigh_time`` > 0
    a fresh ``weighing.WeighedMove`` (the start held that long, then the move planned
    during the run on the weighed ``planner.weigh_mass``).

    Raises
    ------
    PlannerError
        When no transfer satisfies the limits (the message names the constraint).
    """
    if planner is None or planner.get("reference", "step") == "step":
        return None
    from .cables import CableGeometry

    geom = geom if geom is not None else CableGeometry()
    if planner.get("weigh_time", 0.0) > 0:
        from .weighing import WeighedMove

        return WeighedMove(scenario.x0(), scenario.target, params, geom,
                           planner_limits(planner), weigh_time=planner["weigh_time"],
                           mass=planner.get("weigh_mass", "payload"),
                           split_range=planner.get("split_mass_range", SPLIT_MASS_RANGE),
                           swing_margin=planner.get("split_swing_margin",
                                                    SPLIT_SWING_MARGIN),
                           Ts=float(loop_config.Ts), substeps=int(loop_config.substeps))
    return _planned(tuple(float(v) for v in scenario.x0()),
                    tuple(float(v) for v in scenario.target), params, geom,
                    planner_limits(planner),
                    float(loop_config.Ts), int(loop_config.substeps), plan_cache)


class SampledReference:
    """A reference tabulated once on the sample grid t_k = k Ts (vectorised).

    ``at(t)`` returns the tabulated row when t is a grid instant, else the
    wrapped reference's own ``at(t)``. For a ``refs.FlatTransfer`` the table
    comes from its vectorised ``sample`` (one CasADi map call instead of two
    calls per sample, ~0.9 ms/sample).
    """

    def __init__(self, reference, Ts: float, n: int):
        self.reference = reference
        self.Ts = float(Ts)
        t = np.arange(n) * self.Ts
        self.X, self.U = (np.asarray(a, dtype=float) for a in reference.sample(t))

    def at(self, t: float):
        """(x_d, u_d) at t: the tabulated row on a grid instant, else the wrapped reference's."""
        k = int(round(t / self.Ts))
        if 0 <= k < len(self.X) and abs(t - k * self.Ts) <= 1e-9 * max(1.0, abs(t)):
            return self.X[k].copy(), self.U[k].copy()
        return self.reference.at(t)


def transfer_metrics(run, target, T_arrive: float) -> dict:
    """Swing, settling and effort figures of a move (step-vs-flat table).

    ``residual_swing``: max |theta| for t >= T_arrive (the flat transfer's
    arrival time, the same window for both references); ``settling_time``: the
    latest of the convergence times (``loop.convergence_times``) of x_R, y_R,
    theta against the *final* target; ``tracking_rmse``: sqrt(mean(e1^2 + e3^2))
    against the run's own reference.
    """
    after = run.t >= T_arrive - 1e-12
    tgt = np.asarray(target, dtype=float)
    ts = convergence_times(run.t, run.x - tgt)[[0, 2, 4]]
    e = run.error
    return {"peak_swing": float(np.abs(run.x[:, 4]).max()),
            "residual_swing": float(np.abs(run.x[after, 4]).max()) if after.any() else float("nan"),
            "settling_time": float(np.nan if np.any(np.isnan(ts)) else ts.max()),
            "u_peak": np.abs(run.u).max(axis=0).tolist(),
            "tracking_rmse": float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 2] ** 2)))}
