"""Every setting of the runtime, declared once: name, kind, default, choices, help.

One declaration per knob (:data:`SETTINGS`) feeds

- the TOML schema of ``crane_ctrl.config`` (:data:`SCHEMA`) and its defaults
  (:func:`defaults`; ``crane_ctrl/data/default.toml`` is tested equal to them),
- the command-line options of ``sim`` / ``sweep`` / ``compare``
  (:func:`add_cli_options`, the same names with ``--`` and dashes),
- the keys a sweep file may fix or sweep (``[grid]`` / ``[montecarlo]`` over the
  dotted keys ``loop.backend``, ``tuning.rho``, ``crane.M`` ...),
- the dataclasses :class:`Tuning` and :class:`LoopConfig` (their defaults).

The choice tuples (:data:`BACKENDS`, :data:`STATE_SOURCES`, ...) exist only here;
a test greps the package for stray copies. Validation of one value is
:func:`check_value`, used by the config loader, the sweep and the CLIs.

Dependencies: numpy, ``errors``, ``model`` (state size) and ``hinf.validate_problem``
(the Riccati problem's own checks, applied once to a Tuning). Nothing above.
"""

from __future__ import annotations

import argparse
import difflib
import math
import os
import warnings
from dataclasses import dataclass, field

import numpy as np

from .checks import plain
from .errors import ConfigError
from .hinf import NEWTON_MAX_ITER, validate_problem
from .model import NX, as_vector

# ----------------------------------------------------------------------- choices

#: The H-infinity controller's implementation. fast: fused CasADi step + checked
#: Newton (crane_ctrl.fast); reference: the plain SciPy-checked path; c: the C step
#: in the Python loop; c-loop: the whole closed loop in C (cbackend.run_loop_c);
#: auto: per run the fastest of c-loop, c, fast that runs it (backends.resolve_backend).
BACKENDS = ("auto", "fast", "reference", "c", "c-loop")
#: What the controller uses as its state: the filter's estimate or the true state.
STATE_SOURCES = ("estimate", "true")
#: On a sample without a valid Riccati solution: raise, or hold the last gain (counted).
RICCATI_POLICIES = ("raise", "hold")
#: Feedforward: the reference's input on the controller's model, or none (the paper's u = -K e).
FEEDFORWARD = ("model", "none")
#: Which mass of the controller's model the offset-free weight error moves.
MASS_ESTIMATES = ("none", "cart", "payload")

#: The sim's reference for each scenario: a setpoint step, or the minimum-time planned
#: move (crane_ctrl.planner) under the [planner] limits.
REFERENCES = ("step", "mintime")
#: Which mass of the model a weighing before a planned move (planner.weigh_time) moves;
#: "both": both in proportion, then the split identified from the move (crane_ctrl.weighing).
WEIGH_MASSES = ("payload", "cart", "both")
#: planner.split_mass_range's default: with weigh_mass "both", each true mass is assumed
#: within these factors of the model's (the payload and cart errors of issue 20's grid)
SPLIT_MASS_RANGE = (0.5, 2.0)
#: planner.split_swing_margin's default (rad): with weigh_mass "both" the loop flies the
#: move on the scaled split until it is identified, and the first throw swings up to
#: 0.06 rad beyond the plan (sweep_planned_both, 2026-12-17: 0.256-0.264 rad at
#: theta_max 0.2). With the feedforward corrected to the identified split, on its 16
#: uncertain-split runs x noise seeds 0-4, peak within theta_max + 0.05: margin 0.05
#: 74/80, 0.065 and 0.08 80/80, 0.1 80/80 with a held sample; mean settling 3.82 / 3.69 /
#: 3.63 / 3.77 s (docs/planner.md)
SPLIT_SWING_MARGIN = 0.08

#: Old spellings still accepted (with a DeprecationWarning): old -> new.
DEPRECATED_VALUES = {("loop.backend", "python"): "fast"}


# ------------------------------------------------------------------ declarations

@dataclass(frozen=True)
class Setting:
    """One configurable knob.

    Attributes
    ----------
    key : str, dotted ``section.name`` ("" section: top level, e.g. ``seed``)
    kind : str or tuple, the value's type (see :func:`check_value`): ``pos``,
        ``nonneg``, ``number``, ``pct`` (> -100), ``int`` (>= 1), ``seed`` (int >= 0), ``bool``,
        ``str``, ``numlist``, ``pctlist`` (percentages > -100), ``factors`` (rho
        scheduling), ``range`` ([] or [lo, hi] around 1), ``("choice", options)``,
        ``("vec", n)``,
        ``("mat", rows, cols or None)``
    default : the default value (None: no default, the key is optional)
    help : one line for ``--help``, ``docs/config.md`` and the sweep's ``--keys``
    cli : True if every front-end offers it as ``--name`` (dashes for underscores)
    """

    key: str
    kind: object
    default: object
    help: str
    cli: bool = False

    @property
    def section(self) -> str:
        """The section of the dotted key ('' at top level)."""
        return self.key.rpartition(".")[0]

    @property
    def name(self) -> str:
        """The key's last part (the dataclass field / TOML key)."""
        return self.key.rpartition(".")[2]

    @property
    def choices(self):
        """The allowed values of a choice setting, else None."""
        return self.kind[1] if isinstance(self.kind, tuple) and self.kind[0] == "choice" else None

    @property
    def option(self) -> str:
        """The command-line option: --name with dashes."""
        return "--" + self.name.replace("_", "-")


def _choice(options):
    return ("choice", options)


#: Largest ``loop.max_iter`` (the C library's CRANE_MAX_ITER_LIMIT).
MAX_ITER_LIMIT = 100
#: Most factors in ``loop.rho_fallback`` (the C loop's CRANE_SIM_MAX_RHO_FALLBACK, the
#: length of crane_sim_config.rho_fallback; the ctypes layout check compares them).
MAX_RHO_FALLBACK = 8
#: The ladder of rho factors of ``loop.rho_fallback``, the default (docs/planner.md: it
#: removes every held sample of the planned robustness grid and of make sim's moves).
#: The top rung 10000 (rho = 1e5 at the default rho) was added for held samples of the
#: weighed both-masses grids whose bounds (hinf.min_rho) were above 1000 x rho: 10 014
#: (sweep_planned_both_grid.toml) and, in an earlier version, 14 744 (2026-12-17)
RHO_FALLBACK = (2.0, 5.0, 10.0, 30.0, 100.0, 1000.0, 10000.0)

SETTINGS = (
    Setting("seed", "seed", 0, "seed of the measurement noise (np.random.default_rng)", cli=True),
    Setting("crane.M", "pos", 1.0, "cart mass (kg)"),
    Setting("crane.m", "pos", 1.0, "payload mass (kg)"),
    Setting("crane.L3", "pos", 0.5, "link length (m)"),
    Setting("crane.g", "pos", 10.0, "gravity (m/s^2)"),
    Setting("plant.M_pct", "pct", 0.0, "true crane's cart mass, % off crane.M (a model error)"),
    Setting("plant.m_pct", "pct", 0.0, "true crane's payload mass, % off crane.m"),
    Setting("plant.L3_pct", "pct", 0.0, "true crane's link length, % off crane.L3"),
    Setting("plant.M", "pos", None, "true crane's cart mass (kg; instead of M_pct)"),
    Setting("plant.m", "pos", None, "true crane's payload mass (kg; instead of m_pct)"),
    Setting("plant.L3", "pos", None, "true crane's link length (m; instead of L3_pct)"),
    Setting("tuning.Q_diag", ("vec", 6), [20.0, 1.0, 20.0, 1.0, 5.0, 0.5],
            "diagonal of Q in Eq 49 (or give Q)"),
    Setting("tuning.Q", ("mat", 6, 6), None, "Q of Eq 49 as 6 rows of 6 (instead of Q_diag)"),
    Setting("tuning.r", "pos", 0.05, "input penalty r > 0 of Eq 49"),
    Setting("tuning.rho", "pos", 10.0, "attenuation level rho > 0 of Eq 49", cli=True),
    Setting("tuning.rho_factor", "pos", None,
            "rho = this factor x min rho at each scenario's initial operating point "
            "(instead of rho; sim --rho-factor)"),
    Setting("tuning.L", ("mat", 6, None), None, "6 x k disturbance input matrix (default I)"),
    Setting("loop.Ts", "pos", 0.01, "sampling period (s)"),
    Setting("loop.duration", "pos", 10.0, "length of every run (s)", cli=True),
    Setting("loop.substeps", "int", 10, "RK4 substeps of the plant per sample"),
    Setting("loop.feedforward", _choice(FEEDFORWARD), "model",
            "'model': u_ff = u_d (gravity at rest); 'none': the paper's u = -K e", cli=True),
    Setting("loop.state_source", _choice(STATE_SOURCES), "estimate",
            "controller uses the filter's 'estimate' or the 'true' state", cli=True),
    Setting("loop.riccati_policy", _choice(RICCATI_POLICIES), "hold",
            "'raise' or 'hold' the last gain on a sample without a valid Riccati solution "
            "(held samples are counted)", cli=True),
    Setting("loop.warm_start", "bool", True, "Newton-Kleinman warm start from the last P"),
    Setting("loop.max_iter", "int", NEWTON_MAX_ITER,
            "hard cap on Newton/chord iterations per sample of the C step (backends c, "
            "c-loop; crane_hinf_tuning.max_iter, at most 100); a sample that reaches it "
            "unconverged is 'budget exhausted' and holds the last gain (counted)"),
    Setting("loop.backend", _choice(BACKENDS), "auto",
            "H-infinity implementation: auto (per run the fastest of c-loop, c, fast "
            "that runs it; equal results), fast, reference (SciPy), c (C step), "
            "c-loop (whole loop in C)", cli=True),
    Setting("loop.offset_free", "bool", True,
            "estimate the input disturbance d and apply u = u_ff - d_hat - K e"),
    Setting("loop.mass_estimate", _choice(MASS_ESTIMATES), "none",
            "with offset_free: move the 'cart' or 'payload' mass of the model by the weight "
            "error", cli=True),
    Setting("loop.rho_fallback", "factors", list(RHO_FALLBACK),
            "rho scheduling: on a sample where Eq 49 has no valid solution at rho, try rho "
            f"x each factor (> 1, increasing, at most {MAX_RHO_FALLBACK}) and use the first "
            "that solves (counted, every backend); [] off (hold or raise at rho)", cli=True),
    Setting("loop.rho_backoff", "nonneg", 0.05,
            "rho scheduling: use a rho, the nominal one or a raised one, only if rho / (1 + "
            "rho_backoff) solves too (the point's Eq 49 bound that far below it: near the "
            "bound the gain grows without limit; every backend); 0: the first rung that "
            "solves", cli=True),
    Setting("loop.tension_projection", "bool", True,
            "apply the closest cable-feasible input (Riccati input metric) where the "
            "feedback's tensions leave [T_min + margin, T_max - margin] (counted)", cli=True),
    Setting("loop.torque_limit", "bool", False,
            "with loop.tension_projection: also keep each winch torque within +-r_d "
            "(T_max - margin), as the model predicts it at the estimate (counted)", cli=True),
    Setting("loop.projection_margin", "nonneg", 0.05,
            "tension margin (N) of loop.tension_projection on both sides of [T_min, T_max] "
            "(it acts at the estimated cart position)"),
    Setting("planner.reference", _choice(REFERENCES), "mintime",
            "'mintime': the minimum-time planned move (crane_ctrl.planner) under "
            "[planner]'s limits; 'step': setpoint at t = 0", cli=True),
    Setting("planner.theta_max", "pos", 0.2, "swing limit |theta| of planned moves (rad)",
            cli=True),
    Setting("planner.t_max_margin", "nonneg", 2.0,
            "tension margin (N) a planned move keeps free on both sides of [T_min, T_max] "
            "for the feedback", cli=True),
    Setting("planner.torque_margin", "nonneg", 0.25,
            "winch torque margin (N m) a planned move keeps free below the torque limit "
            "r T_max for the feedback", cli=True),
    Setting("planner.weigh_time", "nonneg", 0.0,
            "planned moves (reference 'mintime', Table S): hold the start this long (s) "
            "with the disturbance estimate running, then plan on the weighed mass and switch "
            "the controller and filter to it (needs loop.offset_free; settling counts from "
            "t = 0); 0: off", cli=True),
    Setting("planner.weigh_mass", _choice(WEIGH_MASSES), "payload",
            "which mass the weighing (planner.weigh_time) attributes the weight error to; "
            "'both': both masses scaled by it (the split is unobservable at rest), then the "
            "split identified from the move's measurements and inputs early in the move "
            "(weighing.SPLIT_START_FRACTION) and the controller, the filter and the plan's "
            "feedforward switched to it (needs loop.mass_estimate = 'none')",
            cli=True),
    Setting("planner.split_mass_range", "range", list(SPLIT_MASS_RANGE),
            "with weigh_mass = 'both': each true mass lies within these factors [lo, hi] of "
            "the model's; the move keeps the tension band (t_max_margin) for every split of "
            "the weighed total that this allows (its two extreme splits); [] off"),
    Setting("planner.split_swing_margin", "nonneg", SPLIT_SWING_MARGIN,
            "with weigh_mass = 'both' and a split that split_mass_range does not fix: the "
            "move is planned with theta_max less this (rad; the loop flies it on the scaled "
            "split until the split is identified)"),
    Setting("planner.moves_table", "bool", True,
            "also run every scenario along the other reference for the settling table, "
            "Table S: its minimum-time move (tension projection on) with reference = 'step', "
            "its setpoint step with 'mintime'"),
    Setting("filter.theta_bar", "nonneg", 0.5, "H-infinity level of Eq 70 (0: EKF)"),
    Setting("filter.q_accel", "pos", 1e-2, "white-acceleration intensity behind the default Qf"),
    Setting("filter.substeps", "int", 4, "RK4 substeps of the estimate's propagation"),
    Setting("filter.P0_diag", ("vec", 6), [0.01, 0.25, 0.01, 0.25, 0.01, 0.25],
            "diagonal of the prior covariance (or give P0)"),
    Setting("filter.P0", ("mat", 6, 6), None, "prior covariance, 6 rows of 6"),
    Setting("filter.W", ("mat", 6, 6), None, "weight W of Eq 70 (default I)"),
    Setting("filter.Qf", ("mat", 6, 6), None, "process covariance (default from q_accel)"),
    Setting("filter.Rf", ("mat", 3, 3), None, "measurement covariance (default from noise)"),
    Setting("disturbance.q_x", "pos", 2.0, "random-walk intensity of d_x while moving (N^2/s)"),
    Setting("disturbance.q_y", "pos", 2.0, "random-walk intensity of d_y (N^2/s)"),
    Setting("disturbance.P0_x", "pos", 0.01, "prior variance of d_x (N^2)"),
    Setting("disturbance.P0_y", "pos", 25.0, "prior variance of d_y (N^2)"),
    Setting("disturbance.q_x_rest", "nonneg", 0.02,
            "intensity of d_x at rest (N^2/s); 0: no motion schedule"),
    Setting("disturbance.motion_speed", "pos", 0.1, "the schedule's scale of xdot_R (m/s)"),
    Setting("disturbance.motion_rate", "pos", 0.5, "the schedule's scale of thetadot (rad/s)"),
    Setting("noise.meas_std", ("vec", 3), [1e-3, 1e-3, 1e-3],
            "std of the noise on x1 (m), x3 (m), x5 (rad)"),
    Setting("sweep.scenario", "str", "s3_down_left",
            "Table II's scenario (a scenario name, or 'all': mean over the scenarios)"),
    Setting("sweep.delta_percent", "pctlist", [0, 10, 20, 30, 40, 50, 60],
            "plant cart mass M (1 + delta/100) of Table II"),
    Setting("sweep.payload_percent", "pctlist", [-50, -25, 25, 50, 100],
            "plant payload mass m (1 + delta/100)"),
    Setting("sweep.link_percent", "pctlist", [-30, -15, 15, 30],
            "plant link length L3 (1 + delta/100)"),
    Setting("transfer.enabled", "bool", True, "run the step vs flat transfer table"),
    Setting("transfer.T", "pos", 3.0, "transfer time (s)"),
    Setting("cables.x_a", "number", -2.0, "left motor x (m)"),
    Setting("cables.y_a", "number", 3.0, "left motor y (m)"),
    Setting("cables.x_b", "number", 2.0, "right motor x (m)"),
    Setting("cables.y_b", "number", 3.0, "right motor y (m)"),
    Setting("cables.T_min", "nonneg", 0.5, "slack below this tension (N)"),
    Setting("cables.T_max", "pos", 100.0, "over-limit above this tension (N)"),
    Setting("cables.drum_radius", "pos", 0.05, "drum radius (m)"),
    Setting("cables.I_a", "nonneg", 0.01, "left drum inertia (kg m^2)"),
    Setting("cables.I_b", "nonneg", 0.01, "right drum inertia (kg m^2)"),
)

BY_KEY = {s.key: s for s in SETTINGS}
SECTIONS = tuple(dict.fromkeys(s.section for s in SETTINGS))
#: section -> name -> kind (the config file's schema)
SCHEMA = {sec: {s.name: s.kind for s in SETTINGS if s.section == sec} for sec in SECTIONS}
#: Pairs of keys that set the same quantity: a file gives at most one, and a file that
#: gives one replaces the other of the files below it (the defaults give the second).
EXCLUSIVE = (("tuning.Q", "tuning.Q_diag"), ("filter.P0", "filter.P0_diag"),
             ("plant.M", "plant.M_pct"), ("plant.m", "plant.m_pct"),
             ("plant.L3", "plant.L3_pct"), ("tuning.rho_factor", "tuning.rho"))


def defaults() -> dict:
    """{section: {name: default}} of every setting that has a default (fresh copies)."""
    out = {sec: {} for sec in SECTIONS}
    for s in SETTINGS:
        if s.default is not None:
            out[s.section][s.name] = list(s.default) if isinstance(s.default, list) \
                else s.default
    return out


def default(key: str):
    """The declared default of a dotted key (a list is copied)."""
    d = BY_KEY[key].default
    return list(d) if isinstance(d, list) else d


# -------------------------------------------------------------------- validation

def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(float(value))


def expected(kind) -> str:
    """What a value of this kind must be, in words (for error messages and docs)."""
    words = {"pos": "a finite number > 0", "nonneg": "a finite number >= 0",
             "number": "a finite number", "int": "an integer >= 1",
             "seed": "an integer >= 0", "bool": "true or false", "str": "a non-empty string",
             "numlist": "a non-empty list of numbers",
             "pctlist": "a non-empty list of percentages > -100 (a mass or length stays > 0)",
             "factors": f"a list of at most {MAX_RHO_FALLBACK} finite numbers > 1, "
                        "strictly increasing ([] none)",
             "pct": "a percentage > -100 (a mass or length stays > 0)",
             "range": "[] or [lo, hi], finite factors with 0 < lo <= 1 <= hi"}
    if isinstance(kind, str):
        return words[kind]
    if kind[0] == "choice":
        return f"one of {list(kind[1])}"
    if kind[0] == "vec":
        return f"a list of {kind[1]} finite numbers"
    rows, cols = kind[1], kind[2]
    return f"a {rows} x {cols or 'k'} list of rows of finite numbers"


def _valid(kind, value) -> bool:
    if kind in ("pos", "nonneg", "number"):
        return _number(value) and (kind == "number" or value > 0 or
                                   (kind == "nonneg" and value == 0))
    if kind == "pct":
        return _number(value) and value > -100
    if kind in ("int", "seed"):
        return isinstance(value, int) and not isinstance(value, bool) \
            and value >= (1 if kind == "int" else 0)
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "str":
        return isinstance(value, str) and bool(value)
    if kind == "factors":
        return isinstance(value, list) and all(_number(v) for v in value) \
            and _factors_ok([float(v) for v in value])
    if kind == "range":
        return isinstance(value, list) and (value == [] or (
            len(value) == 2 and all(_number(v) for v in value)
            and 0 < value[0] <= 1 <= value[1]))
    if kind in ("numlist", "pctlist"):
        return isinstance(value, list) and bool(value) and all(
            _number(v) and (kind == "numlist" or v > -100) for v in value)
    if kind[0] == "choice":
        return isinstance(value, str) and value in kind[1]
    if kind[0] == "vec":
        return isinstance(value, list) and len(value) == kind[1] \
            and all(_number(v) for v in value)
    rows, cols = kind[1], kind[2]
    ok = isinstance(value, list) and len(value) == rows and all(
        isinstance(r, list) and r and all(_number(v) for v in r) for r in value)
    widths = {len(r) for r in value} if ok else set()
    return ok and len(widths) == 1 and (cols is None or widths == {cols})


def check_value(key: str, value, source: str = "<settings>", shown: str | None = None):
    """Validate ``value`` for the dotted ``key``; return it normalised (floats, lists).
    ``shown``: how the messages name the key (default ``key``).

    Raises
    ------
    ConfigError
        ``"<source>: <key> must be <what>; got <value>"`` for a wrong type or value;
        an unknown key names the closest valid one.
    """
    if key not in BY_KEY:
        raise ConfigError(f"{source}: unknown key {key!r}{did_you_mean(key, BY_KEY)}")
    kind = BY_KEY[key].kind
    new = DEPRECATED_VALUES.get((key, value)) if isinstance(value, str) else None
    if new is not None:
        warnings.warn(f"{source}: {key} = {value!r} is deprecated; use {new!r}",
                      DeprecationWarning, stacklevel=2)
        value = new
    if not _valid(kind, value):
        hint = did_you_mean(value, kind[1]) if BY_KEY[key].choices else ""
        raise ConfigError(f"{source}: {shown or key} must be {expected(kind)}; "
                          f"got {value!r}{hint}")
    if kind in ("pos", "nonneg", "number", "pct"):
        return float(value)
    if kind in ("numlist", "pctlist", "factors", "range") or (isinstance(kind, tuple)
                                                      and kind[0] == "vec"):
        return [float(v) for v in value]
    if isinstance(kind, tuple) and kind[0] == "mat":
        return [[float(v) for v in r] for r in value]
    return value


def _factors_ok(f: list) -> bool:
    return len(f) <= MAX_RHO_FALLBACK and all(math.isfinite(v) and v > 1.0 for v in f) \
        and all(a < b for a, b in zip(f, f[1:]))


def check_rho_fallback(factors) -> tuple:
    """``factors`` as a tuple of floats (rho scheduling, ``loop.rho_fallback``).

    Raises
    ------
    ValueError
        Naming the value, unless it is a sequence of at most ``MAX_RHO_FALLBACK``
        finite numbers > 1, strictly increasing (empty: off).
    """
    try:
        f = [float(v) for v in factors if not isinstance(v, bool)]
        ok = len(f) == len(factors) and not isinstance(factors, (str, bytes)) \
            and _factors_ok(f)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"rho_fallback must be {expected('factors')}; got {factors!r}")
    return tuple(f)


def check_rho_backoff(backoff) -> float:
    """``backoff`` as a float (``loop.rho_backoff``). ValueError naming the value unless
    it is a finite number >= 0."""
    if not (_number(backoff) and backoff >= 0):
        raise ValueError(f"rho_backoff must be a finite number >= 0; got {backoff!r}")
    return float(backoff)


def check_max_iter(backend: str, max_iter: int) -> None:
    """ValueError if ``max_iter`` is not the default and ``backend`` cannot apply it: the
    budget caps the C step (backends c, c-loop); fast and reference run at most
    ``hinf.NEWTON_MAX_ITER`` Newton iterations, then fall back to SciPy (not bounded)."""
    if backend in ("fast", "reference") and max_iter != NEWTON_MAX_ITER:
        raise ValueError(f"max_iter = {max_iter} caps the C step only (backends c, c-loop); "
                         f"backend {backend!r} runs at most {NEWTON_MAX_ITER} Newton "
                         "iterations and then SciPy (no time bound): use backend 'c' or "
                         f"'c-loop', or max_iter = {NEWTON_MAX_ITER}")


def did_you_mean(word: str, valid) -> str:
    """' (did you mean 'x'?)' for the closest of ``valid``, or ''."""
    close = difflib.get_close_matches(str(word), [str(v) for v in valid], n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_choice(name: str, value, choices) -> None:
    """ValueError ``"<name> must be one of (...); got 'x' (did you mean 'y'?)"``."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}; got {value!r}"
                         f"{did_you_mean(value, choices)}")


# ------------------------------------------------------------------- dataclasses

@dataclass(frozen=True)
class Tuning:
    """Riccati weights of Eq 49: Q (6x6 PSD), r > 0, rho > 0, L (6xk, default identity).

    Defaults from :data:`SETTINGS` (``tuning.Q_diag``, ``tuning.r``, ``tuning.rho``).
    """

    Q: np.ndarray = field(default_factory=lambda: np.diag(default("tuning.Q_diag")))
    r: float = default("tuning.r")
    rho: float = default("tuning.rho")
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
    """Run settings (the ``[loop]`` section; defaults from :data:`SETTINGS`).

    ``riccati_policy``: on a sample with no valid Riccati solution, ``raise`` or
    ``hold`` the last valid gain (counted, reported). ``backend``: one of
    :data:`BACKENDS`. ``mass_estimate`` needs ``offset_free``.

    Raises
    ------
    ValueError
        Naming the field, for a value outside its choices or range.
    """

    Ts: float = default("loop.Ts")
    duration: float = default("loop.duration")
    substeps: int = default("loop.substeps")
    feedforward: str = default("loop.feedforward")
    state_source: str = default("loop.state_source")
    riccati_policy: str = default("loop.riccati_policy")
    warm_start: bool = default("loop.warm_start")
    max_iter: int = default("loop.max_iter")
    backend: str = default("loop.backend")
    offset_free: bool = default("loop.offset_free")
    mass_estimate: str = default("loop.mass_estimate")
    tension_projection: bool = default("loop.tension_projection")
    torque_limit: bool = default("loop.torque_limit")
    projection_margin: float = default("loop.projection_margin")
    #: factors of rho tried on a sample without a valid solution (a tuple; () off)
    rho_fallback: tuple = tuple(default("loop.rho_fallback"))
    #: a raised rho is used only with this relative margin above the point's bound
    rho_backoff: float = default("loop.rho_backoff")

    def __post_init__(self):
        if self.backend == "python":  # the old sim/sweep spelling of the default path
            warnings.warn("backend 'python' is deprecated; use 'fast'", DeprecationWarning,
                          stacklevel=3)
            object.__setattr__(self, "backend", "fast")
        for name in ("feedforward", "state_source", "backend", "riccati_policy",
                     "mass_estimate"):
            check_choice(name, getattr(self, name), BY_KEY[f"loop.{name}"].choices)
        for name in ("Ts", "duration"):
            v = getattr(self, name)
            if not (_number(v) and v > 0):
                raise ValueError(f"{name} must be a finite positive number; got "
                                 f"{plain(v)!r}")
        if not (_number(self.projection_margin) and self.projection_margin >= 0):
            raise ValueError(f"projection_margin must be a finite number >= 0 N; got "
                             f"{self.projection_margin!r}")
        for name in ("offset_free", "warm_start", "tension_projection", "torque_limit"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False; got {getattr(self, name)!r}")
        if self.torque_limit and not self.tension_projection:
            raise ValueError("torque_limit=True needs tension_projection=True (the torque "
                             "limit is part of the tension projection)")
        if self.mass_estimate != "none" and not self.offset_free:
            raise ValueError(f"mass_estimate={self.mass_estimate!r} needs offset_free=True "
                             "(the mass comes from the disturbance estimate)")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps must be a positive integer; got {self.substeps!r}")
        if (isinstance(self.max_iter, bool) or int(self.max_iter) != self.max_iter
                or not 1 <= self.max_iter <= MAX_ITER_LIMIT):
            raise ValueError(f"max_iter must be an integer in 1..{MAX_ITER_LIMIT}; "
                             f"got {self.max_iter!r}")
        check_max_iter(self.backend, self.max_iter)
        object.__setattr__(self, "rho_fallback", check_rho_fallback(self.rho_fallback))
        object.__setattr__(self, "rho_backoff", check_rho_backoff(self.rho_backoff))
        n = self.n_samples
        if n < 2:
            raise ValueError(f"duration = {self.duration!r} s is {n} sample(s) of Ts = "
                             f"{self.Ts!r} s; a run needs at least 2 samples")
        need, have = n * RUN_BYTES_PER_SAMPLE, _physical_memory()
        if have is not None and need > have:
            raise ValueError(f"duration = {self.duration!r} s at Ts = {self.Ts!r} s is {n:.3g} "
                             f"samples, about {need / 2**30:.3g} GiB of time series; this "
                             f"machine has {have / 2**30:.3g} GiB")

    @property
    def n_samples(self) -> int:
        """Samples per run: round(duration / Ts)."""
        return int(round(self.duration / self.Ts))


#: Lower bound of the memory one sample of a run holds (t, x, x_hat, x_d, u, u_ff,
#: step time, gain norm, d_hat: 27 float64), for refusing runs that cannot fit.
RUN_BYTES_PER_SAMPLE = 27 * 8


def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: no check
        return None


@dataclass
class RunResult:
    """Time series at the sample instants t_k = k Ts, k = 0..N-1.

    Attributes
    ----------
    t : (N,);  x : (N, 6) true state;  x_hat : (N, 6) what the controller used
    x_d, u_ff : (N, 6), (N, 2) reference and feedforward;  u : (N, 2) applied
        input (held over [t_k, t_k+1));  K_norm : (N,) Frobenius norm of the gain
    x_final : (6,) state after the last sample
    riccati_failures : list of {k, t, message}: samples where the gain was held
    filter_fallbacks : list of samples where the filter held its covariance
    solver_stats : dict of solver counts;  step_times : (N,) s per sample
    settings : dict, the run's settings;  extra : dict (``d_hat`` (N, 2), ``p_hat``
        (N, 4), ``mass_clipped`` with offset-free tracking / a mass estimate)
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
        """x - x_d, (N, 6)."""
        return self.x - self.x_d


def run_settings(config: LoopConfig, tuning: Tuning, *, controller: str, seed: int,
                 params, plant_params, **more) -> dict:
    """The ``RunResult.settings`` record of a run (the same keys for every backend)."""
    return {"controller": controller, "backend": config.backend, "Ts": config.Ts,
            "duration": config.duration, "feedforward": config.feedforward,
            "state_source": config.state_source, "offset_free": config.offset_free,
            "mass_estimate": config.mass_estimate, "riccati_policy": config.riccati_policy,
            "tension_projection": config.tension_projection,
            **({"torque_limit": True} if config.torque_limit else {}),
            "projection_margin": config.projection_margin,
            **({"rho_fallback": list(config.rho_fallback)} if config.rho_fallback else {}),
            **({"rho_backoff": config.rho_backoff} if config.rho_backoff else {}),
            "r": tuning.r, "rho": tuning.rho, "Q_diag": np.diag(tuning.Q).tolist(),
            "seed": seed, "params": params.vector().tolist(),
            "plant_params": plant_params.vector().tolist(), **more}


def rho_raised_extra(raised) -> dict:
    """``RunResult.extra`` of rho scheduling from (k, rho) pairs: "rho_raised" (n,) int
    samples solved at a raised rho, "rho_raised_rho" (n,) the rho each used."""
    return {"rho_raised": np.array([k for k, _ in raised], dtype=int),
            "rho_raised_rho": np.array([r for _, r in raised], dtype=float)}


def reference_at(reference, t):
    """``reference.at(t)`` validated: (x_d (6,), u_d (2,)) float arrays."""
    x_d, u_d = reference.at(t)
    return as_vector(x_d, NX, "x_d"), as_vector(u_d, 2, "u_d")


# ---------------------------------------------------------------------- CLI glue

def add_cli_options(parser, keys=None, *, defaults_from_config: bool = True) -> None:
    """Add ``--name`` for every ``cli`` setting (or the dotted ``keys`` given).

    The option's dest is the dotted key with dots as ``__`` (read back with
    :func:`cli_overrides`); its default is None (the config file's value holds)
    unless ``defaults_from_config`` is False.
    """
    chosen = [BY_KEY[k] for k in keys] if keys is not None else [s for s in SETTINGS if s.cli]
    for s in chosen:
        kw = {"dest": s.key.replace(".", "__"), "help": s.help + " (default: config)"}
        if s.choices is not None:  # old spellings stay accepted (check_value warns)
            kw["type"] = choice_type(s.option, s.choices + tuple(
                old for (key, old) in DEPRECATED_VALUES if key == s.key))
            kw["metavar"] = "{" + ",".join(s.choices) + "}"
        elif s.kind in ("pos", "nonneg", "number", "pct"):
            kw["type"], kw["metavar"] = float, s.name.upper()
        elif s.kind in ("int", "seed"):
            kw["type"], kw["metavar"] = int, s.name.upper()
        elif s.kind == "factors":  # --rho-fallback 2,5,10 ('' for none)
            kw["type"], kw["metavar"] = _number_list, "F1,F2,..."
        elif s.kind == "bool":  # --name / --no-name
            kw["action"] = argparse.BooleanOptionalAction
        if not defaults_from_config:
            kw["default"] = s.default
            kw["help"] = f"{s.help} (default: {s.default})"
        parser.add_argument(s.option, **kw)


def _number_list(text: str) -> list:
    """argparse type: '2,5,10' -> [2.0, 5.0, 10.0]; '' -> []."""
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers (e.g. 2,5,10); got {text!r}") from None


def choice_type(option: str, choices):
    """An argparse ``type`` accepting one of ``choices``; otherwise the error names the
    option, the choices and the closest one ("did you mean 'c-loop'?")."""
    def parse(text):
        if text not in choices:
            raise argparse.ArgumentTypeError(
                f"invalid choice {text!r}{did_you_mean(text, choices)}; choose from "
                f"{', '.join(choices)}")
        return text
    parse.__name__ = option.lstrip("-")
    return parse


class _DeprecatedOption(argparse.Action):
    """An old option name: stores into the new one's dest and warns."""

    def __init__(self, option_strings, dest, new_option=None, **kw):
        self.new_option = new_option
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        warnings.warn(f"{option_string} is deprecated; use {self.new_option}",
                      DeprecationWarning, stacklevel=2)
        setattr(namespace, self.dest, values)


def add_deprecated_option(parser, old: str, key: str) -> None:
    """Accept ``old`` (e.g. ``--state``) as a deprecated alias of the option of ``key``."""
    s = BY_KEY[key]
    parser.add_argument(old, dest=s.key.replace(".", "__"), action=_DeprecatedOption,
                        new_option=s.option, type=choice_type(old, s.choices),
                        metavar="{" + ",".join(s.choices) + "}",
                        help=f"deprecated spelling of {s.option}")


def cli_overrides(args, source: str = "option") -> dict:
    """{dotted key: value} of the options of :func:`add_cli_options` that were given,
    each checked with :func:`check_value` (ConfigError naming the option)."""
    out = {}
    for s in SETTINGS:
        value = getattr(args, s.key.replace(".", "__"), None)
        if value is not None:
            out[s.key] = check_value(s.key, value, f"{source} {s.option}")
    return out


# ------------------------------------------------------------------ documentation

def config_reference() -> str:
    """docs/config.md: every setting, rendered from :data:`SETTINGS` (tested equal)."""
    lines = ["# Configuration keys", "",
             "<!-- generated from crane_ctrl/settings.py by settings.config_reference(); "
             "tests/test_settings.py checks this file equals it -->", "",
             "A config file (TOML) overrides the defaults key by key; every key is validated "
             "(an unknown key names the closest one). Built-in files: `--config default`, "
             "`--config sweep_cart_mass` (or `builtin:NAME`). A sweep file is a config file "
             "plus `[grid]` / `[montecarlo]` over the same dotted keys "
             "(`plant.M_pct = [0, 30]`, `loop.backend = [\"fast\", \"c-loop\"]`, `scenario = "
             "[...]`; see docs/cli.md).", ""]
    for sec in SECTIONS:
        lines += [f"## `[{sec}]`" if sec else "## top level", "",
                  "| key | type | default | CLI | meaning |", "|---|---|---|---|---|"]
        for s in SETTINGS:
            if s.section != sec:
                continue
            dflt = "—" if s.default is None else f"`{s.default!r}`".replace("'", '"')
            if isinstance(s.default, bool):
                dflt = f"`{str(s.default).lower()}`"
            cli = f"`{s.option}`" if s.cli else ""
            lines.append(f"| `{s.key}` | {expected(s.kind)} | {dflt} | {cli} | {s.help} |")
        lines.append("")
    lines += ["Deprecated spellings (accepted with a DeprecationWarning): "
              + ", ".join(f"`{k} = {old!r}` -> `{new!r}`" for (k, old), new in
                          DEPRECATED_VALUES.items())
              + "; `--state` -> `--state-source`; sweep `state` -> `state_source`.", ""]
    return "\n".join(lines)
