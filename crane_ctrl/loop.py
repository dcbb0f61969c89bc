"""The closed loop of Sections 3-4: linearise every sample, solve Eq 49, act.

At every sample k (period Ts):
  1. measure x1, x3, x5 and update the H-infinity Kalman filter (Eq 70), or
     take the true state (``state_source="true"``);
  2. linearise the controller's model at (x*, u*) = (xhat(k), u(k-1)) (Eq 33-34);
  3. solve the H-infinity Riccati equation (Eq 49), K = (1/r) B'P;
  4. u(k) = u_ff(k) - K (xhat(k) - x_d(k))   (Eq 48 plus feedforward);
  5. hold u(k) over the sample on the nonlinear plant, predict the filter (Eq 71).

Offset-free (``LoopConfig(offset_free=True)``, the default; crane_ctrl.offsetfree):
the filter also estimates a constant input disturbance d (forces along x, y),
and the controller is called with u_ff - d_hat, i.e. u = u_ff - d_hat - K e,
still linearising at the applied u(k-1) (see crane_ctrl.offsetfree). With
``state_source="true"`` the augmented filter still runs, for d_hat only, on
noise-free measurements of the true x1, x3, x5 (ideal sensing, like the state).

Feedforward ``model`` (default) is the reference's input on the controller's
model (gravity (M+m) g at rest; the flat input along a transfer); ``none`` is
the paper's u = -K e as printed, which leaves the steady-state error that
gravity implies.
"""

import dataclasses
import math
import time

import numpy as np

from . import model
from .backends import (  # noqa: F401  (re-exported)
    AUTO,
    CONTROLLERS,
    WHOLE_LOOP,
    make_controller,
    resolve_backend,
)
from .cables import CableGeometry
from .checks import all_finite
from .controller import ReferenceHinfController
from .errors import CraneError, DivergenceError, WorkspaceError
from .fast import FastPlant
from .hkf import FilterSettings, HInfKalmanFilter, measure_arguments, measure_unchecked
from .metrics import BAND_FLOOR, BAND_FRACTION, convergence_times, rmse  # noqa: F401
from .model import NX, Params
from .offsetfree import DisturbanceFilter, estimated_params
from .plant import Plant

# Re-exported: the settings and result types lived here before crane_ctrl.settings.
from .settings import (  # noqa: F401
    BACKENDS,
    FEEDFORWARD,
    MASS_ESTIMATES,
    RICCATI_POLICIES,
    STATE_SOURCES,
    LoopConfig,
    RunResult,
    Tuning,
    default,
    reference_at,
    rho_raised_extra,
    run_settings,
)
from .tension import TensionProjection
from .weighing import weighed_params

DEFAULT_Q_DIAG = tuple(default("tuning.Q_diag"))
DEFAULT_R = default("tuning.r")
DEFAULT_RHO = default("tuning.rho")

#: The reference backend under its old name (``loop.HinfController``).
HinfController = ReferenceHinfController


def run_loop(reference, x0, *, params: Params, plant_params: Params | None = None,
             tuning: Tuning | None = None, config: LoopConfig | None = None,
             filter_settings=None, seed: int = 0, name: str = "run",
             rho_schedule=None, controller=None, disturbance_settings=None,
             geom=None, filter_class=None) -> RunResult:
    """One closed-loop run on the nonlinear plant.

    Parameters
    ----------
    reference : object with ``at(t) -> (x_d (6,), u_d (2,))``
    x0 : (6,) true initial state (the filter starts from it, velocities 0)
    params : the controller's model;  plant_params : the true crane (default params)
    controller : object with ``step(x_hat, u_prev, x_d, u_ff, k, t) -> u`` and
        ``failures`` / ``stats``; default the H-infinity controller of
        ``config.backend`` (fast: ``FastHinfController``, reference:
        ``HinfController``, c: ``cbackend.CHinfController``).
    rho_schedule : optional callable k -> rho (tests force infeasible rho mid-run)
    disturbance_settings : offsetfree.DisturbanceSettings for ``config.offset_free``
    geom : cables.CableGeometry of ``config.tension_projection`` (default geometry)
    filter_class : optional class of the run's filter in place of
        ``offsetfree.DisturbanceFilter`` (with ``config.offset_free``) or
        ``hkf.HInfKalmanFilter``: the same constructor arguments and contract, e.g.
        ``cbackend.CDisturbanceFilter`` or the float32 build's
        (``benchmarks.float32_binding``); needs a per-sample backend

    Returns
    -------
    RunResult

    Notes
    -----
    With ``config.tension_projection`` the controller applies the closest
    cable-feasible input (``crane_ctrl.tension``) at every sample where its feedback
    leaves the tension band; those samples are in ``extra["tension_projected"]``.
    With ``config.offset_free`` the disturbance estimate is in
    ``result.extra["d_hat"]`` (N, 2); ``u_ff`` stays the reference's feedforward.
    With ``config.mass_estimate`` "cart" or "payload" the controller's model mass is
    updated every sample from d_hat (``offsetfree.estimated_params``): the model p
    used is in ``extra["p_hat"]`` (N, 4), the clipped samples in
    ``extra["mass_clipped"]``.
    With ``config.rho_fallback`` (rho scheduling, ``HinfControllerBase.set_rho_fallback``)
    the samples solved at a raised rho are in ``extra["rho_raised"]`` (k) and
    ``extra["rho_raised_rho"]`` (the rho used), counted in ``solver_stats["rho_raised"]``
    (and every try in ``"rho_tried"``; with ``config.rho_backoff`` every probe in
    ``"rho_probed"``, and the samples whose own rho solved within the back-off of the
    point's bound in ``"rho_backed_off"``).
    With a reference that weighs (``weighing.WeighedMove``, ``planner.weigh_time``) the
    loop calls its ``weigh`` once at ``reference.switch_sample(Ts)``: the weight error of
    d_hat moves into the filter's and the controller's model and the move is planned on
    it (``extra["weighing"]``); that needs ``offset_free`` and a per-sample backend
    (ValueError otherwise; ``auto`` resolves to one). With its ``mass`` "both" the loop
    also calls ``identify`` at ``reference.split_sample()`` (at
    weighing.SPLIT_START_FRACTION of the plan, then periodically until identified, up to
    weighing.SPLIT_RETRY_WINDOW after the plan's end) with the measurements and inputs
    since the weighing, and switches both models to the split it returns
    (``extra["weighing"]["split"]``; the reference corrects its feedforward to it).
    Every controller receives ``u_ff - d_hat`` as its feedforward; one with a
    ``set_disturbance(d_hat)`` method (the NMPC) also gets d_hat before each step.
    """
    tuning = tuning or Tuning()
    config = config or LoopConfig()
    # a weighing phase before a planned move (crane_ctrl.weighing): the loop switches
    # the model mid-run, which only the per-sample backends can
    weighing = getattr(reference, "weigh", None) is not None
    if weighing:
        _check_weighing(reference, config, controller)
    if filter_class is not None and not callable(filter_class):
        raise ValueError(f"filter_class must be a filter class (or a callable with its "
                         f"constructor's arguments); got {filter_class!r}")
    if config.backend == AUTO and controller is None:  # the backend this run uses, recorded
        config = dataclasses.replace(config, backend=resolve_backend(
            config, rho_schedule=rho_schedule,
            per_sample=weighing or filter_class is not None))
    if config.backend in WHOLE_LOOP and controller is None:
        if rho_schedule is not None:
            raise ValueError(f"rho_schedule is not supported by backend {config.backend!r}")
        if filter_class is not None:
            raise ValueError(f"filter_class is not supported by backend {config.backend!r} "
                             f"(its filter is in C); per-sample backends: fast, reference, c")
        return WHOLE_LOOP[config.backend](
            reference, x0, params=params, plant_params=plant_params, tuning=tuning,
            config=config, filter_settings=filter_settings,
            disturbance_settings=disturbance_settings, seed=seed, name=name, geom=geom)
    plant_params = plant_params or params
    x = model.as_vector(x0, NX, "x0").copy()
    plant_cls = Plant if config.backend == "reference" else FastPlant
    plant = plant_cls(plant_params, Ts=config.Ts, substeps=config.substeps)
    N = config.n_samples
    rng = np.random.default_rng(seed)
    if controller is None:
        controller = make_controller(params, tuning, config, rho_schedule=rho_schedule)
    if config.tension_projection:
        _attach_projection(controller, config, geom)

    filt, noise_std = _make_filter(x, params, config, filter_settings, disturbance_settings,
                                   filter_class)
    if filt is not None:  # checked once here; x is the plant's, finite by construction
        noise_std = measure_arguments(x, rng, noise_std)[1]
    DH = np.zeros((N, 2)) if config.offset_free else None
    T, X, XH, XD, U, UFF, KN, step_times = _series(N, config.Ts)
    # u(-1): before t = 0 the crane hangs at rest, held against gravity. The
    # first linearisation needs that support whatever the feedforward mode
    # (at u = 0 the model is in free fall and Eq 49 has no solution).
    u_prev = model.holding_input(x, params)

    # Per-sample bookkeeping kept lean (the fast / C backends' step costs only tens
    # of microseconds): loop-invariant decisions hoisted, scalar finiteness by math.
    perf = time.perf_counter
    true_state = config.state_source == "true"
    ff_model = config.feedforward == "model"
    step = controller.step
    # controllers with their own prediction model (the NMPC) take d_hat explicitly
    set_disturbance = getattr(controller, "set_disturbance", None)
    mass_estimate = config.mass_estimate if DH is not None else "none"
    p_model = params.vector()  # the model the mass estimate moves (the weighed one after k_w)
    k_weigh = reference.switch_sample(config.Ts) if weighing else -1
    k_split = -1  # weigh_mass "both": the sample that identifies the split (after k_weigh)
    YM = np.empty((N, 3)) if weighing and reference.mass == "both" else None
    if mass_estimate != "none":
        set_params = _model_setter(controller, mass_estimate)
        PH = np.zeros((N, 4))
        n_clipped = 0
    plant_step = plant.step
    isfinite = math.isfinite
    for k in range(N):
        t = T[k]
        tic = perf()
        if filt is not None:
            # state_source "true" (ideal sensing): the disturbance observer gets the
            # true positions without noise; only its d_hat is used.
            y = measure_unchecked(x, rng, noise_std)
            if YM is not None:
                YM[k] = y
            x_hat = filt.update(y, k)
            if not all_finite(x_hat) or (DH is not None and not all_finite(filt.d_hat)):
                raise DivergenceError(f"sample k={k} (t={t:.2f} s): the filter's estimate "
                                      "became non-finite (the closed loop diverged)")
        if true_state:
            x_hat = x.copy()
        if k == k_weigh:  # weigh, switch the filter and controller, plan the move
            p_model, plan_wall = _weigh(reference, filt, controller, x_hat, k, t)
            tic += plan_wall  # a real crane plans while it holds: not the sample's step time
            if YM is not None:
                k_split = reference.split_sample()
        elif k == k_split:  # the split of the weighed total, identified from the move
            p_id = reference.identify(YM[k_weigh:k + 1], U[k_weigh:k], k, t)
            tic += reference.record["split"]["wall_s"]
            k_split = reference.split_sample() or -1  # a later attempt if not identified
            if p_id is not None:
                filt.set_params(p_id)
                controller.set_params(p_id)
                p_model = p_id
        if k == 0:
            x_d, u_d = reference_at(reference, t)  # validated once
        else:
            x_d, u_d = reference.at(t)
        u_ff = u_d if ff_model else np.zeros(2)
        if DH is not None:  # offset-free: u = u_ff - d_hat - K e, linearised at u(k-1)
            d_hat = filt.d_hat
            DH[k] = d_hat
            if set_disturbance is not None:
                set_disturbance(d_hat)
            if mass_estimate != "none":  # the weight error attributed to one mass
                p_hat, clipped = estimated_params(p_model, d_hat, mass_estimate)
                set_params(p_hat)
                PH[k] = p_hat
                n_clipped += clipped
            u_c = u_ff - d_hat
        else:
            u_c = u_ff
        try:
            u = np.asarray(step(x_hat, u_prev, x_d, u_c, k, t), dtype=float)
        except WorkspaceError as exc:  # the tension projection: where, as the C loop says
            raise WorkspaceError(f"sample k={k} (t={t:.2f} s): {exc}") from None
        if u.shape != (2,) or not (isfinite(u[0]) and isfinite(u[1])):
            raise CraneError(f"sample k={k} (t={t:.2f} s): non-finite input {u.tolist()} "
                             f"from x_hat={x_hat.tolist()}")
        step_times[k] = perf() - tic

        X[k], XH[k], XD[k], U[k], UFF[k] = x, x_hat, x_d, u, u_ff
        K = getattr(controller, "K", None)
        if K is not None:
            # ||K||_F without numpy.linalg.norm's (or np.ravel's) call overhead
            kr = K.ravel() if K.__class__ is np.ndarray else np.ravel(K)
            KN[k] = math.sqrt(kr @ kr)
        x = plant_step(x, u)
        if filt is not None:
            filt.predict(u)
        u_prev = u

    extra = {} if DH is None else {"d_hat": DH}
    if weighing:
        extra["weighing"] = reference.record
    if mass_estimate != "none":
        extra.update(p_hat=PH, mass_clipped=n_clipped)
    if config.tension_projection:
        extra["tension_projected"] = np.array(controller.projected, dtype=int)
        if config.torque_limit:
            extra.update(torque_extra(controller))
    if getattr(controller, "rho_fallback", ()):  # rho scheduling on (the controller's)
        extra.update(rho_raised_extra(controller.rho_raised))
    # the per-sample loop above stays inline: a call per sample would cost more than
    # the C backend's whole step
    return _result(name, (T, X, XH, XD, U, UFF, KN, step_times), x, controller, filt,
                   extra, settings=run_settings(
                       config, tuning, seed=seed, params=params, plant_params=plant_params,
                       controller=getattr(controller, "name", type(controller).__name__)))


def _check_weighing(reference, config: LoopConfig, controller) -> None:
    """ValueError naming the setting if the loop of ``config`` cannot run a weighing."""
    if not config.offset_free:
        raise ValueError("a weighing before the move (planner.weigh_time > 0) needs "
                         "loop.offset_free = true (the weight comes from d_hat)")
    if config.mass_estimate not in ("none", reference.mass):
        raise ValueError(f"loop.mass_estimate = {config.mass_estimate!r} and "
                         f"planner.weigh_mass = {reference.mass!r} attribute the weight "
                         "error to different masses; use the same one")
    if controller is None and config.backend in WHOLE_LOOP:
        raise ValueError(f"a weighing before the move (planner.weigh_time > 0) switches the "
                         f"model mid-run: backend {config.backend!r} cannot; use auto, fast, "
                         "reference or c")
    if controller is not None and not hasattr(controller, "set_params"):
        raise ValueError(f"a weighing before the move: the controller "
                         f"{getattr(controller, 'name', type(controller).__name__)!r} cannot "
                         "change its model (no set_params)")
    if reference.switch_sample(config.Ts) >= config.n_samples:
        raise ValueError(f"planner.weigh_time = {reference.weigh_time:g} s leaves no move in "
                         f"a run of loop.duration = {config.duration:g} s")


def _weigh(reference, filt, controller, x_hat, k: int, t: float):
    """The weighing at sample k (crane_ctrl.weighing): the weight error of d_hat moved
    into the filter's and the controller's model (``weighing.weighed_params``), the
    move planned on it from x_hat. Returns (the weighed p (4,), planner wall seconds)."""
    d_hat = filt.d_hat
    p_w, clipped = weighed_params(filt.params, d_hat, reference.mass)
    filt.set_params(p_w)  # d_y rebased: the model now carries the weight
    controller.set_params(p_w)
    reference.weigh(p_w, x_hat, k, t, d_hat=d_hat.tolist(), clipped=bool(clipped))
    return p_w, reference.record["plan_wall_s"]


def torque_extra(controller) -> dict:
    """``extra["torque_limited"]``, ``["torque_infeasible"]``: the samples where the winch
    torque limit shaped u, and where no tension in the band met it."""
    return {"torque_limited": np.array(controller.torque_limited, dtype=int),
            "torque_infeasible": np.array(controller.torque_infeasible, dtype=int)}


def _attach_projection(controller, config: LoopConfig, geom) -> None:
    """Give ``controller`` the tension projection of ``config`` (``crane_ctrl.tension``);
    ValueError if it cannot project its input."""
    if not hasattr(controller, "set_tension_projection"):
        raise ValueError(f"tension_projection: the controller "
                         f"{getattr(controller, 'name', type(controller).__name__)!r} "
                         "cannot project its input (no set_tension_projection)")
    controller.set_tension_projection(
        TensionProjection(geom or CableGeometry(), config.projection_margin,
                          torque_limit=config.torque_limit))


def _make_filter(x0, params, config, filter_settings, disturbance_settings,
                 filter_class=None):
    """(filter or None, measurement noise std (3,)) of a run: the H-infinity Kalman
    filter for the estimate, its disturbance-augmented form for offset-free tracking
    (``filter_class``, if given, in place of either)."""
    if not (config.state_source == "estimate" or config.offset_free):
        return None, None
    filter_settings = filter_settings or FilterSettings()
    x0_hat = x0.copy()
    x0_hat[[1, 3, 5]] = 0.0  # velocities are not measured
    if config.offset_free:
        filt = (filter_class or DisturbanceFilter)(
            params, x0_hat, settings=filter_settings, dist=disturbance_settings,
            Ts=config.Ts, on_failure=config.riccati_policy)
    else:
        filt = (filter_class or HInfKalmanFilter)(
            params, x0_hat, settings=filter_settings, Ts=config.Ts,
            on_failure=config.riccati_policy)
    noise_std = (filt.settings.meas_noise_std if config.state_source == "estimate"
                 else np.zeros(3))
    return filt, noise_std


def _series(N: int, Ts: float):
    """Preallocated time series of a run: t, x, x_hat, x_d, u, u_ff, ||K||, step times."""
    return (np.arange(N) * Ts, np.empty((N, NX)), np.empty((N, NX)), np.empty((N, NX)),
            np.empty((N, 2)), np.empty((N, 2)), np.full(N, np.nan), np.empty(N))


def _model_setter(controller, mass_estimate):
    set_params = getattr(controller, "set_params", None)
    if set_params is None:
        raise ValueError(f"mass_estimate={mass_estimate!r}: the controller "
                         f"{getattr(controller, 'name', type(controller).__name__)!r} "
                         "cannot change its model (no set_params)")
    return set_params


def _result(name, series, x_final, controller, filt, extra, settings) -> RunResult:
    T, X, XH, XD, U, UFF, KN, step_times = series
    return RunResult(
        name=name, t=T, x=X, x_hat=XH, x_d=XD, u=U, u_ff=UFF, K_norm=KN, x_final=x_final,
        riccati_failures=list(getattr(controller, "failures", [])),
        filter_fallbacks=list(getattr(filt, "fallback_steps", [])) if filt else [],
        solver_stats=dict(getattr(controller, "stats", {})), step_times=step_times,
        settings=settings, extra=extra)
