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

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import model
from .errors import CraneError, RiccatiError
from .fast import FastHinfController, FastPlant
from .hinf import RICCATI_POLICIES, ControllerState, solve_hinf_are, validate_problem
from .model import NX, Params, as_vector
from .plant import DivergenceError, Plant

FEEDFORWARD = ("model", "none")
MASS_ESTIMATES = ("none", "cart", "payload")  # = offsetfree.MASS_ESTIMATES (tested)
# fast: fused CasADi step + checked Newton (crane_ctrl.fast), the default;
# reference: the plain Python path (HinfController, plant.Plant); c: the C library.
BACKENDS = ("fast", "reference", "c")
STATE_SOURCES = ("estimate", "true")

# Default tuning (see README "Tuning"): position errors weighted most, the
# swing angle enough to damp it, velocities lightly.
DEFAULT_Q_DIAG = (20.0, 1.0, 20.0, 1.0, 5.0, 0.5)
DEFAULT_R = 0.05
DEFAULT_RHO = 10.0  # at 4, Eq 49 has no solution along several step responses


@dataclass(frozen=True)
class Tuning:
    """Riccati weights: Q (6x6 PSD), r > 0, rho > 0, L (6xk, default identity)."""

    Q: np.ndarray = field(default_factory=lambda: np.diag(DEFAULT_Q_DIAG))
    r: float = DEFAULT_R
    rho: float = DEFAULT_RHO
    L: np.ndarray = field(default_factory=lambda: np.eye(NX))

    def __post_init__(self):
        A = np.zeros((NX, NX))
        B = np.zeros((NX, 2))
        _, _, Q, r, rho, L = validate_problem(A, B, self.Q, self.r, self.rho, self.L)
        object.__setattr__(self, "Q", Q)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "rho", rho)
        object.__setattr__(self, "L", L)


@dataclass(frozen=True)
class LoopConfig:
    """Run settings. ``riccati_policy``: on a sample with no valid Riccati
    solution, ``raise`` or ``hold`` the last valid gain (counted, reported)."""

    Ts: float = 0.01
    duration: float = 10.0
    substeps: int = 10
    feedforward: str = "model"
    state_source: str = "estimate"
    riccati_policy: str = "raise"
    warm_start: bool = True
    backend: str = "fast"
    offset_free: bool = True
    mass_estimate: str = "none"

    def __post_init__(self):
        for name, allowed in (("feedforward", FEEDFORWARD), ("state_source", STATE_SOURCES),
                              ("backend", BACKENDS),
                              ("riccati_policy", RICCATI_POLICIES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}; got {getattr(self, name)!r}")
        for name in ("Ts", "duration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite positive number; got {v!r}")
        if not isinstance(self.offset_free, bool):
            raise ValueError(f"offset_free must be True or False; got {self.offset_free!r}")
        if self.mass_estimate not in MASS_ESTIMATES:
            raise ValueError(f"mass_estimate must be one of {MASS_ESTIMATES}; "
                             f"got {self.mass_estimate!r}")
        if self.mass_estimate != "none" and not self.offset_free:
            raise ValueError(f"mass_estimate={self.mass_estimate!r} needs offset_free=True "
                             "(the mass comes from the disturbance estimate)")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps must be a positive integer; got {self.substeps!r}")

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.Ts))


@dataclass
class RunResult:
    """Time series at the sample instants t_k = k Ts, k = 0..N-1.

    x: true state, x_hat: what the controller used, x_d / u_ff: reference and
    feedforward, u: applied input (held over [t_k, t_k+1)), K_norm: gain norm.
    ``riccati_failures``: list of {k, t, message} samples where the gain was held.
    """

    name: str
    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    x_d: np.ndarray
    u: np.ndarray
    u_ff: np.ndarray
    K_norm: np.ndarray
    x_final: np.ndarray
    riccati_failures: list
    filter_fallbacks: list
    solver_stats: dict
    step_times: np.ndarray
    settings: dict
    extra: dict = field(default_factory=dict)

    @property
    def error(self) -> np.ndarray:
        return self.x - self.x_d


def reference_at(reference, t):
    x_d, u_d = reference.at(t)
    return as_vector(x_d, NX, "x_d"), as_vector(u_d, 2, "u_d")


class HinfController(ControllerState):
    """The paper's controller, one sample at a time (the Python reference path).

    ``step(x_hat, u_prev, x_d, u_ff, k)`` linearises the controller's model at
    (x_hat, u_prev), solves Eq 49 (warm-started from the last P when
    ``warm_start``), and returns u = u_ff - K (x_hat - x_d). Other controllers
    (the C backend, the baselines) implement the same method.
    """

    name = "hinf"

    def step(self, x_hat, u_prev, x_d, u_ff, k: int, t: float = 0.0) -> np.ndarray:
        tun = self.tuning
        A, B = model.linearize(x_hat, u_prev, self.p)  # (x*, u*) = (xhat(k), u(k-1))
        rho = tun.rho if self.rho_schedule is None else self.rho_schedule(k)
        try:
            res = solve_hinf_are(A, B, tun.Q, r=tun.r, rho=rho, L=tun.L,
                                 P_warm=self.P if self.warm_start else None,
                                 explain=self.policy == "raise", stats=self.stats)
            self.K, self.P = res.K, res.P
        except RiccatiError as exc:
            if self.policy == "raise" or self.K is None:
                raise RiccatiError(f"sample k={k} (t={t:.2f} s): {exc}", rho=exc.rho,
                                   condition=exc.condition, min_rho=exc.min_rho) from None
            self.failures.append({"k": k, "t": float(t), "message": str(exc)})
        return u_ff - self.K @ (x_hat - x_d)


def make_controller(params: Params, tuning: "Tuning", config: "LoopConfig", *,
                    rho_schedule=None):
    """The H-infinity controller of ``config.backend``."""
    kw = dict(policy=config.riccati_policy, warm_start=config.warm_start)
    if config.backend == "reference":
        return HinfController(params, tuning, rho_schedule=rho_schedule, **kw)
    if config.backend == "c":
        if rho_schedule is not None:
            raise ValueError("rho_schedule is not supported by the C backend")
        from .cbackend import CHinfController
        return CHinfController(params, tuning, **kw)
    return FastHinfController(params, tuning, rho_schedule=rho_schedule, **kw)


def run_loop(reference, x0, *, params: Params, plant_params: Params | None = None,
             tuning: Tuning | None = None, config: LoopConfig | None = None,
             filter_settings=None, seed: int = 0, name: str = "run",
             rho_schedule=None, controller=None, disturbance_settings=None) -> RunResult:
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

    With ``config.offset_free`` the disturbance estimate is in
    ``result.extra["d_hat"]`` (N, 2); ``u_ff`` stays the reference's feedforward.
    With ``config.mass_estimate`` "cart" or "payload" the controller's model mass is
    updated every sample from d_hat (``offsetfree.estimated_params``): the model p
    used is in ``extra["p_hat"]`` (N, 4), the clipped samples in
    ``extra["mass_clipped"]``.
    Every controller receives ``u_ff - d_hat`` as its feedforward; one with a
    ``set_disturbance(d_hat)`` method (the NMPC) also gets d_hat before each step.
    """
    tuning = tuning or Tuning()
    config = config or LoopConfig()
    plant_params = plant_params or params
    x = as_vector(x0, NX, "x0").copy()
    plant_cls = Plant if config.backend == "reference" else FastPlant
    plant = plant_cls(plant_params, Ts=config.Ts, substeps=config.substeps)
    N = config.n_samples
    rng = np.random.default_rng(seed)
    if controller is None:
        controller = make_controller(params, tuning, config, rho_schedule=rho_schedule)

    filt = None
    if config.state_source == "estimate" or config.offset_free:
        from .hkf import FilterSettings, HInfKalmanFilter, measure
        filter_settings = filter_settings or FilterSettings()
        x0_hat = x.copy()
        x0_hat[[1, 3, 5]] = 0.0  # velocities are not measured
        if config.offset_free:
            from .offsetfree import DisturbanceFilter
            filt = DisturbanceFilter(params, x0_hat, settings=filter_settings,
                                     dist=disturbance_settings, Ts=config.Ts,
                                     on_failure=config.riccati_policy)
        else:
            filt = HInfKalmanFilter(params, x0_hat, settings=filter_settings, Ts=config.Ts,
                                    on_failure=config.riccati_policy)
        noise_std = (filt.settings.meas_noise_std if config.state_source == "estimate"
                     else np.zeros(3))
    DH = np.zeros((N, 2)) if config.offset_free else None

    T = np.arange(N) * config.Ts
    X = np.empty((N, NX))
    XH = np.empty((N, NX))
    XD = np.empty((N, NX))
    U = np.empty((N, 2))
    UFF = np.empty((N, 2))
    KN = np.full(N, np.nan)
    step_times = np.empty(N)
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
    if mass_estimate != "none":
        from .offsetfree import estimated_params
        set_params = getattr(controller, "set_params", None)
        if set_params is None:
            raise ValueError(f"mass_estimate={mass_estimate!r}: the controller "
                             f"{getattr(controller, 'name', type(controller).__name__)!r} "
                             "cannot change its model (no set_params)")
        p_model = params.vector()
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
            y = measure(x, rng, noise_std)
            x_hat = filt.update(y, k)
            if not np.all(np.isfinite(x_hat)) or (DH is not None
                                                  and not np.all(np.isfinite(filt.d_hat))):
                raise DivergenceError(f"sample k={k} (t={t:.2f} s): the filter's estimate "
                                      "became non-finite (the closed loop diverged)")
        if true_state:
            x_hat = x.copy()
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
            u = np.asarray(step(x_hat, u_prev, x_d, u_ff - d_hat, k, t), dtype=float)
        else:
            u = np.asarray(step(x_hat, u_prev, x_d, u_ff, k, t), dtype=float)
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

    return RunResult(
        name=name, t=T, x=X, x_hat=XH, x_d=XD, u=U, u_ff=UFF, K_norm=KN, x_final=x,
        riccati_failures=list(getattr(controller, "failures", [])),
        filter_fallbacks=list(getattr(filt, "fallback_steps", [])) if filt else [],
        solver_stats=dict(getattr(controller, "stats", {})), step_times=step_times,
        settings={"controller": getattr(controller, "name", type(controller).__name__),
                  "Ts": config.Ts, "duration": config.duration,
                  "feedforward": config.feedforward, "state_source": config.state_source,
                  "offset_free": config.offset_free, "mass_estimate": config.mass_estimate,
                  "riccati_policy": config.riccati_policy, "r": tuning.r, "rho": tuning.rho,
                  "Q_diag": np.diag(tuning.Q).tolist(), "seed": seed,
                  "params": params.vector().tolist(),
                  "plant_params": plant_params.vector().tolist()},
        extra=({} if DH is None else {"d_hat": DH}) | (
            {} if mass_estimate == "none" else {"p_hat": PH, "mass_clipped": n_clipped}),
    )


def rmse(result: RunResult) -> np.ndarray:
    """RMSE of each state against its reference over the run (Table I)."""
    return np.sqrt(np.mean(result.error**2, axis=0))


# Absolute floors of the convergence band, per state: 1 mm, 2 cm/s, 1 mm,
# 2 cm/s, 2 mrad, 0.05 rad/s. They sit above the jitter that the default
# measurement noise (1 mm, 1 mrad) leaves in the closed loop: the largest
# steady-state |error| over the last 3 s of the default runs is 0.7 mm,
# 13 mm/s, 1.4 mrad and 29 mrad/s. A smaller floor would call noise "not converged".
BAND_FLOOR = np.array([1e-3, 2e-2, 1e-3, 2e-2, 2e-3, 5e-2])
BAND_FRACTION = 0.02


def convergence_times(t, error) -> np.ndarray:
    """Per state: the time of the last entry into the 2 % band, and nan if the
    error is still outside it at the end of the run.

    The band half-width is 2 % of the largest |error| of that state during the
    run (for a position step: 2 % of the step), floored at BAND_FLOOR (1 mm for
    positions, 2 cm/s for velocities, 2 mrad for theta, 0.05 rad/s for its
    rate), above the closed-loop jitter that measurement noise causes.
    """
    t = np.asarray(t)
    err = np.abs(np.asarray(error))
    band = np.maximum(BAND_FRACTION * err.max(axis=0), BAND_FLOOR)
    out = np.empty(err.shape[1])
    for i in range(err.shape[1]):
        outside = np.nonzero(err[:, i] > band[i])[0]
        if outside.size == 0:
            out[i] = t[0]
        elif outside[-1] == len(t) - 1:
            out[i] = np.nan
        else:
            out[i] = t[outside[-1] + 1]
    return out
