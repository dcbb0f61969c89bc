"""Robustness and tuning sweeps over closed-loop runs, serial or on Dask.

``python -m crane_ctrl.sweep --config SWEEP.toml`` expands a sweep file into
a deterministic list of runs (scenarios x grid points x Monte Carlo draws),
runs each one with :func:`crane_ctrl.loop.run_loop`, and writes

    OUT/results.csv    one row per run: inputs, metrics, success, error message
    OUT/summary.md     success rate, percentiles, per-value tables
    OUT/summary.json   the same numbers, machine-readable
    OUT/plots/*.png    success / RMSE over two swept parameters (heat maps)

Runs execute on a local Dask cluster sized to the machine by default,
on an existing scheduler with ``--scheduler tcp://host:8786``, or serially
in-process with ``--workers 0``. Every finished run is appended to
``results.csv`` at once, keyed by ``run_id`` (a hash of the run's inputs and of the
code, ``experiment.code_id``), so an interrupted sweep restarted with the same command
skips finished runs, and rows written by other code are re-run (the old ones move to
superseded*.csv); the final CSV is rewritten in the deterministic run order.

Sweep file (TOML)::

    [sweep]                  # settings shared by all runs
    scenarios = ["s1_right"] # names from crane_ctrl/data/scenarios.toml, or "all"
    duration = 6.0           # s (default: loop.duration, 10 s)
    state_source = "true"    # or "estimate" (H-infinity Kalman filter; the default)
    seed = 0                 # Monte Carlo draws and measurement noise
    riccati_policy = "raise" # a Riccati failure is a failed run; "hold" (default) keeps the gain
    backend = "c-loop"       # settings.BACKENDS; c-loop: the whole loop in C (10-20x faster)
    mass_estimate = "none"   # or "cart" / "payload": LoopConfig.mass_estimate
    rho_fallback = []        # rho scheduling off (default: the ladder, loop.rho_fallback)
    rho_factor = 2.0         # any sweepable key given here is fixed for all runs
    [grid]                   # full factorial over these
    plant_M_pct = [-50, 0, 100]
    [montecarlo]             # n seeded random draws (shared by every grid point)
    n = 10
    plant_m_pct = { uniform = [-50, 100] }

Flat keys: ``FLAT_KEYS`` (``python -m crane_ctrl.sweep --keys``), a translation onto
the config keys of the form below: one schema (``settings.SETTINGS``).

Config-file sweeps (the recommended form): an ordinary config file of
``python -m crane_ctrl.sim`` (docs/config.md) plus ``[grid]`` / ``[montecarlo]``
over the same dotted keys, e.g.::

    [loop]
    duration = 6.0
    [grid]
    plant.M_pct = [0, 30, 60]      # the true crane's cart mass, % off crane.M
    loop.backend = ["fast", "c-loop"]
    scenario = ["s1_right", "s2_up"]  # default: the config's sweep.scenario

Every run is the sim's run of that config (``experiment.run_scenario``): a
plain config plus ``[grid] plant.M_pct`` gives the sim's Table II rows exactly
(tests/test_sweep.py).
"""

from __future__ import annotations

import argparse
import copy
import csv
import hashlib
import importlib.util
import io
import itertools
import json
import math
import os
import re
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from . import __version__, config, outputs, scenarios
from .cables import CableGeometry
from .errors import ConfigError, CraneError, MissingDependencyError, OutputError
from .experiment import code_id, run_scenario, scenario_reference
from .metrics import CONV_WINDOW, convergence_times, rmse, settled, tension_counts
from .settings import BY_KEY, EXCLUSIVE, check_value, default, did_you_mean

STATE_NAMES = ("x_R", "xdot_R", "y_R", "ydot_R", "theta", "thetadot")
MASS_NAMES = ("M", "m", "L3")

# The flat sweep form ([sweep] settings, flat keys such as plant_M_pct) is a translation
# onto the config form: each flat key names the config keys it sets, and their settings
# (settings.SETTINGS) check the values; "name[i]" is element i of a vector setting.
FLAT_KEYS = {
    **{f"plant_{n}": (f"plant.{n}",) for n in MASS_NAMES},
    **{f"plant_{n}_pct": (f"plant.{n}_pct",) for n in MASS_NAMES},
    **{f"model_{n}": (f"crane.{n}",) for n in MASS_NAMES},
    "Ts": ("loop.Ts",),
    "r": ("tuning.r",),
    "rho": ("tuning.rho",),
    "rho_factor": ("tuning.rho_factor",),
    "Q_diag": ("tuning.Q_diag",),
    **{f"q{i + 1}": (f"tuning.Q_diag[{i}]",) for i in range(6)},
    "meas_noise_pos": ("noise.meas_std[0]", "noise.meas_std[1]"),
    "meas_noise_theta": ("noise.meas_std[2]",),
    "seed": ("seed",),
}
#: The flat form's [sweep] settings -> config keys ("scenarios" and "plot" are the sweep's).
FLAT_SETTINGS = {"duration": "loop.duration", "state_source": "loop.state_source",
                 "seed": "seed", "riccati_policy": "loop.riccati_policy",
                 "feedforward": "loop.feedforward", "substeps": "loop.substeps",
                 "backend": "loop.backend", "mass_estimate": "loop.mass_estimate",
                 "rho_fallback": "loop.rho_fallback",
                 "tension_projection": "loop.tension_projection",
                 "torque_limit": "loop.torque_limit",
                 "reference": "planner.reference"}
#: old sweep-file spellings -> the names used everywhere else (warned about)
DEPRECATED_KEYS = {"state": "state_source"}
DISTRIBUTIONS = ("uniform", "normal", "loguniform", "choice")
NOISE_KEYS = ("meas_noise_pos", "meas_noise_theta")
#: Sections whose keys only act on the filter (no effect with loop.state_source = "true").
ESTIMATE_SECTIONS = ("noise", "filter")
_ELEMENT = re.compile(r"^(?P<name>[^\[\]]+)\[(?P<i>\d+)\]$")

# Columns every run produces (after run_id, index, scenario and the swept keys).
RESOLVED = (["state_source", "duration", "seed", "riccati_policy"]
            + [f"model_{n}" for n in MASS_NAMES] + [f"plant_{n}" for n in MASS_NAMES]
            + ["Ts", "r", "rho", "min_rho"] + [f"q{i + 1}" for i in range(6)]
            + list(NOISE_KEYS))
METRICS = ([f"rmse_{s}" for s in STATE_NAMES] + ["rmse_pos"]
           + [f"tconv_{s}" for s in STATE_NAMES]
           + ["t_conv", "final_pos_error", "settling_time", "converged", "peak_swing", "effort",
              "riccati_failures", "rho_raised", "tension_projected", "torque_limited",
              "tension_violations",
              "slack_samples", "compute_time",
              "completed", "success", "error", "lost"])
TIMING_COLUMNS = ("compute_time",)  # wall-clock: differ between otherwise identical runs


# --------------------------------------------------------------------------- config

def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _config_keys(key: str) -> tuple:
    """The config keys a sweep key sets: a flat key's translation, else the key itself."""
    return FLAT_KEYS.get(key, (key,))


def _element(dotted: str, source: str) -> tuple:
    """("tuning.Q_diag", 2) for "tuning.Q_diag[2]"; (dotted, None) for a plain key."""
    found = _ELEMENT.match(dotted)
    if found is None:
        return dotted, None
    name, i = found["name"], int(found["i"])
    kind = BY_KEY[name].kind if name in BY_KEY else None
    if not (isinstance(kind, tuple) and kind[0] == "vec" and i < kind[1]):
        raise ConfigError(f"{source}: {dotted!r} is not an element of a vector setting "
                          "(e.g. tuning.Q_diag[0] .. tuning.Q_diag[5])")
    return name, i


def run_config(base: dict, values: dict, source: str):
    """The :class:`~crane_ctrl.config.SimConfig` of one run: the declared defaults,
    overlaid with the sweep's ``base`` config and the run's ``values`` (sweep keys:
    dotted config keys, ``name[i]`` elements, or flat keys, translated).

    Raises ConfigError (naming ``source``) for a value the config rejects."""
    merged = config.overlay(config.default_values(), copy.deepcopy(base))
    user: dict = {}
    for key, value in values.items():
        for dotted in _config_keys(key):
            name, i = _element(dotted, source)
            sec, _, k = name.rpartition(".")
            setting = value
            if i is not None:
                vec = user.get(sec, {}).get(k, merged[sec].get(k))
                if vec is None:
                    raise ConfigError(f"{source}: {dotted} needs {name} (the config gives "
                                      "the full matrix instead)")
                setting = [*vec[:i], value, *vec[i + 1:]]
            user.setdefault(sec, {})[k] = setting
    return config.build(config.overlay(merged, user), source)


def _check(base: dict, key: str, value, where: str, source: str):
    """``value`` of sweep key ``key`` checked by its settings and by building a run's
    config with it. Returns a config key's value normalised (a flat key's as given, as
    its results.csv cell). ConfigError names ``where`` + ``key``."""
    normalised = value
    for dotted in _config_keys(key):
        name, i = _element(dotted, source)
        if i is None:
            normalised = check_value(name, value, source, shown=f"{where}{key}")
        elif not _num(value):
            raise ConfigError(f"{source}: {where}{key} must be a finite number; got {value!r}")
    try:
        run_config(base, {key: value}, source)
    except ConfigError as exc:
        inner = str(exc).removeprefix(f"{source}: ")
        raise ConfigError(f"{source}: {where}{key} = {value!r}: {inner}") from None
    return value if key in FLAT_KEYS else normalised


class SweepPlan:
    """A validated sweep over a config: the file's values for every run, with the
    [grid] / [montecarlo] keys (``plant.M_pct``, ``tuning.rho``, ``loop.backend``,
    ``tuning.Q_diag[4]``, ``scenario`` ...; or the flat form's keys) varied. Each run
    is the sim's run of that config (``experiment.run_scenario``), scored by the
    sweep's metrics.

    Attributes: ``base`` (the validated config), ``settings`` (scenarios, seed, plot),
    ``fixed`` (flat-form keys given in [sweep], set in every run), ``grid``, ``mc``,
    ``mc_n``, ``swept``, ``columns`` (of results.csv), ``runs`` (the run specs, in order).
    """

    def __init__(self, base: dict, grid: dict, mc: dict, mc_n: int, names: list, source: str,
                 *, fixed: dict | None = None, plot=None):
        self.base, self.grid, self.mc, self.mc_n = base, grid, mc, mc_n
        self.fixed = fixed or {}
        self.settings = {"scenarios": names, "seed": base[""].get("seed", default("seed")),
                         "plot": plot}
        self.source = source
        self.swept = list(grid) + sorted(mc)
        extra = [k for k in self.swept + sorted(self.fixed)
                 if k not in RESOLVED and k not in ("Q_diag", "scenario")]
        self.columns = ["run_id", "index", "scenario"] + list(dict.fromkeys(extra)) \
            + RESOLVED + METRICS
        self.runs = self._expand()

    def _draws(self) -> list[dict]:
        if not self.mc:
            return [{}]
        rng = np.random.default_rng(self.settings["seed"])
        out = []
        for _ in range(self.mc_n):
            draw = {}
            for key in sorted(self.mc):
                kind, args = self.mc[key]
                if kind == "uniform":
                    draw[key] = float(rng.uniform(args[0], args[1]))
                elif kind == "normal":
                    draw[key] = float(rng.normal(args[0], args[1]))
                elif kind == "loguniform":
                    draw[key] = float(np.exp(rng.uniform(np.log(args[0]), np.log(args[1]))))
                else:  # choice
                    draw[key] = args[int(rng.integers(len(args)))]
            out.append(draw)
        for key in sorted(k for k, (kind, _) in self.mc.items() if kind == "normal"):
            values = [d[key] for d in out]
            # a key's valid values are an interval: its lowest and highest draws decide
            for j in sorted({int(np.argmin(values)), int(np.argmax(values))}):
                self._check_draw(key, values[j], j)
        return out

    def _check_draw(self, key: str, value: float, j: int) -> None:
        """ConfigError if draw ``j`` of a normal entry is a value its key refuses: the
        bounds of a uniform, loguniform or choice entry are checked when the file is read,
        a normal one has none, and such a run would only fail when it runs."""
        try:
            _check(self.base, key, value, "montecarlo.", self.source)
        except ConfigError as exc:
            inner = str(exc).removeprefix(f"{self.source}: ")
            raise ConfigError(f"{self.source}: draw {j + 1} of {self.mc_n} (sweep.seed "
                              f"{self.settings['seed']}): {inner}; a normal distribution is "
                              "unbounded: narrow it, or draw from a uniform one") from None

    def _expand(self) -> list[dict]:
        draws = self._draws()
        points = [dict(zip(self.grid, combo)) for combo in itertools.product(*self.grid.values())]
        runs = []
        for scenario in self.settings["scenarios"]:
            for point in points:
                for j, draw in enumerate(draws):
                    values = {**self.fixed, **point, **draw}
                    sc = values.pop("scenario", scenario)
                    if "scenario" in point and sc != scenario:
                        continue  # the grid names the scenarios itself
                    if self.mc:  # each draw its own noise realisation, reproducibly
                        seed = values.get("seed", self.settings["seed"])
                        values["seed"] = int(np.random.SeedSequence([seed, j])
                                             .generate_state(1)[0])
                    self._add(runs, {"mode": "config", "scenario": sc, "base": self.base,
                                     "values": values})
        return self._unique(runs)

    def _add(self, runs: list, spec: dict) -> None:
        """Append ``spec`` with its run_id (a hash of its inputs and of the code,
        ``experiment.code_id``: a row written by other code, or under other defaults, is
        not a finished run of this one), index and columns."""
        blob = json.dumps(spec, sort_keys=True, default=repr)
        spec["run_id"] = hashlib.sha256(code_id() + blob.encode()).hexdigest()[:16]
        spec["index"] = len(runs)
        spec["columns"] = self.columns
        runs.append(spec)

    def _unique(self, runs: list) -> list:
        """``runs``, or ConfigError if two of them are the same run."""
        if len({r["run_id"] for r in runs}) != len(runs):
            raise ConfigError(f"{self.source}: the sweep lists the same run more than once "
                              "(duplicate grid values?)")
        return runs


def _check_keys(table: dict, allowed, where, source):
    for key in table:
        if key not in allowed:
            raise ConfigError(f"{source}: unknown key {where}{key!r}"
                              f"{did_you_mean(key, allowed)}; expected one of "
                              f"{', '.join(sorted(allowed))}")


def _scenario_names(raw: dict, source: str) -> list:
    """The flat form's sweep.scenarios ("all" by default), validated."""
    names = raw.get("scenarios", "all")
    if names == "all":
        names = list(scenarios.builtin_scenarios())
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise ConfigError(f"{source}: sweep.scenarios must be a non-empty list of scenario "
                          f"names or \"all\"; got {names!r}")
    try:
        scenarios.get(names)
    except ConfigError as exc:
        raise ConfigError(f"{source}: sweep.scenarios: {exc}") from None
    if len(set(names)) != len(names):
        raise ConfigError(f"{source}: sweep.scenarios lists a scenario twice: {names!r}")
    return names


def _flat_base(raw: dict, source: str) -> dict:
    """The config ({section: {key: value}}) of the flat form's [sweep] settings."""
    nested: dict = {}
    for key, dotted in FLAT_SETTINGS.items():
        if key in raw:
            sec, _, name = dotted.rpartition(".")
            if sec:
                nested.setdefault(sec, {})[name] = raw[key]
            else:
                nested[name] = raw[key]
    try:
        return config.validate(nested, source)
    except ConfigError as exc:  # name the flat key the user wrote
        text = str(exc)
        for key, dotted in FLAT_SETTINGS.items():
            text = text.replace(f" {dotted} ", f" sweep.{key} ")
        raise ConfigError(text) from None


def parse_sweep(data: dict, source: str = "<sweep>") -> SweepPlan:
    """Validate a flat-form sweep file and translate it onto the config form.

    Raises
    ------
    ConfigError
        Naming the key, for an unknown key or table, an empty grid, a wrong
        type, a mass/length percentage <= -100, an unknown scenario, or a
        key given twice (fixed and swept, or an absolute value and a percentage).
    """
    _check_keys(data, {"sweep", "grid", "montecarlo"}, "", source)
    for name in ("sweep", "grid", "montecarlo"):
        if name in data and not isinstance(data[name], dict):
            raise ConfigError(f"{source}: [{name}] must be a table")
    raw = dict(data.get("sweep", {}))
    for old, new in DEPRECATED_KEYS.items():
        if old in raw:
            warnings.warn(f"{source}: sweep.{old} is deprecated; use sweep.{new}",
                          DeprecationWarning, stacklevel=2)
            if new in raw:
                raise ConfigError(f"{source}: sweep.{old} and sweep.{new} are the same "
                                  "setting; give one")
            raw[new] = raw.pop(old)
    _check_keys(raw, {"scenarios", "plot"} | set(FLAT_SETTINGS) | set(FLAT_KEYS), "sweep.",
                source)
    names = _scenario_names(raw, source)
    base = _flat_base(raw, source)
    fixed = {k: _check(base, k, v, "sweep.", source) for k, v in raw.items()
             if k in FLAT_KEYS and k not in FLAT_SETTINGS}
    if "grid" in data:
        _check_keys(data["grid"], set(FLAT_KEYS), "grid.", source)
    if "montecarlo" in data:
        _check_keys({k: v for k, v in data["montecarlo"].items() if k != "n"},
                    set(FLAT_KEYS) - {"seed", "Q_diag"}, "montecarlo.", source)
    grid, mc, mc_n = _swept(data, base, source)
    given = [("sweep.", k) for k in fixed] + [("grid.", k) for k in grid] \
        + [("montecarlo.", k) for k in mc]
    seen: dict = {}
    for where, key in given:
        if key in seen:
            raise ConfigError(f"{source}: {key} is given twice ({seen[key]}{key} and "
                              f"{where}{key})")
        seen[key] = where
    _check_combination(base, seen, source)
    plot = raw.get("plot")
    if plot is not None and not (isinstance(plot, list) and 1 <= len(plot) <= 2
                                 and all(p in grid or p in mc for p in plot)):
        raise ConfigError(f"{source}: sweep.plot must list one or two swept keys; got {plot!r}")
    return SweepPlan(base, grid, mc, mc_n, names, source, fixed=fixed, plot=plot)


def _swept(data: dict, base: dict, source: str) -> tuple[dict, dict, int]:
    """(grid, mc, mc_n) of a sweep file's [grid] and [montecarlo], every value checked."""
    grid = {}
    if "grid" in data:
        if not data["grid"]:
            raise ConfigError(f"{source}: [grid] is empty; give at least one key with a list "
                              "of values (or drop the table)")
        for key, values in _flatten(data["grid"]).items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{source}: grid.{key} must be a non-empty list of values; "
                                  f"got {values!r}")
            if key == "scenario":
                try:
                    scenarios.get([str(v) for v in values])  # unknown names: with a hint
                except ConfigError as exc:
                    raise ConfigError(f"{source}: grid.scenario: {exc}") from None
                grid[key] = list(values)
            else:
                grid[key] = [_check(base, key, v, "grid.", source) for v in values]
    mc, mc_n = {}, 0
    if "montecarlo" in data:
        table = _flatten(data["montecarlo"])
        if "n" not in table:
            raise ConfigError(f"{source}: montecarlo.n (number of draws) is missing")
        mc_n = table.pop("n")
        if not (isinstance(mc_n, int) and not isinstance(mc_n, bool) and mc_n >= 1):
            raise ConfigError(f"{source}: montecarlo.n must be an integer >= 1; got {mc_n!r}")
        if not table:
            raise ConfigError(f"{source}: [montecarlo] has no key to draw (only n)")
        _check_distribution_tables(table, source)
        for key, dist in table.items():
            mc[key] = _parse_distribution(
                key, dist, source, check=lambda k, v: _check(base, k, v, "montecarlo.", source))
    if not grid and not mc:
        raise ConfigError(f"{source}: nothing to sweep; give a [grid] and/or a [montecarlo] "
                          "table")
    return grid, mc, mc_n


def _check_combination(base: dict, given: dict, source: str) -> None:
    """ConfigError for swept/fixed keys ({key: where}) that set the same quantity, or
    that only act on the filter while every run uses the true state."""
    sets = {}  # config key -> the sweep key that sets it
    for key in given:
        for dotted in _config_keys(key):
            sets[_element(dotted, source)[0]] = key
    for a, b in EXCLUSIVE:
        if a in sets and b in sets:
            ka, kb = sets[a], sets[b]
            raise ConfigError(f"{source}: {given[ka]}{ka} and {given[kb]}{kb} set the same "
                              "quantity; give one")
    state = base["loop"].get("state_source", default("loop.state_source"))
    if state != "estimate" and "loop.state_source" not in sets:
        for dotted, key in sets.items():
            if dotted.split(".")[0] in ESTIMATE_SECTIONS:
                raise ConfigError(f"{source}: {given[key]}{key} needs state_source = "
                                  "\"estimate\" (with the true state there is no measurement)")


def _is_sweep_key(key: str) -> bool:
    """Whether ``key`` names something a sweep sets (a flat key or a config key)."""
    found = _ELEMENT.match(key)
    return key in FLAT_KEYS or (found["name"] if found else key) in BY_KEY


def _check_distribution_tables(table: dict, source: str) -> None:
    """ConfigError for a [montecarlo] key whose table is no single known distribution.

    TOML reads ``r = { gamma = [1, 2] }`` like the dotted key ``r.gamma = [1, 2]``, and
    :func:`_flatten` descends into every table but a known distribution's, so such a
    table arrives as keys below a sweep key: name the key and its table instead."""
    below: dict = {}
    for key in table:
        head, _, last = key.rpartition(".")
        if head and _is_sweep_key(head) and not _is_sweep_key(key):
            below.setdefault(head, []).append(last)
    for head, names in below.items():
        where = f"montecarlo.{head}"
        unknown = [n for n in names if n not in DISTRIBUTIONS]
        if len(names) > 1:
            raise ConfigError(f"{source}: {where} must be one distribution table; got "
                              f"{len(names)} entries: {', '.join(names)}")
        raise ConfigError(f"{source}: {where}: unknown distribution {unknown[0]!r}; expected "
                          f"one of {', '.join(DISTRIBUTIONS)}")


def _parse_distribution(key, dist, source, check):
    """(kind, args) of one [montecarlo] entry; ``check(key, value)`` validates a bound."""
    where = f"montecarlo.{key}"
    if not (isinstance(dist, dict) and len(dist) == 1):
        raise ConfigError(f"{source}: {where} must be one of {{ uniform = [lo, hi] }}, "
                          "{ normal = [mean, std] }, { loguniform = [lo, hi] }, "
                          f"{{ choice = [v1, v2, ...] }}; got {dist!r}")
    kind, args = next(iter(dist.items()))
    if kind not in DISTRIBUTIONS:
        raise ConfigError(f"{source}: {where}: unknown distribution {kind!r}; expected one of "
                          f"{', '.join(DISTRIBUTIONS)}")
    if not isinstance(args, list) or not args:
        raise ConfigError(f"{source}: {where}.{kind} must be a list; got {args!r}")
    if kind == "choice":
        for v in args:
            check(key, v)
        return kind, list(args)
    if len(args) != 2 or not all(_num(a) for a in args):
        raise ConfigError(f"{source}: {where}.{kind} must be two numbers; got {args!r}")
    if kind == "normal":
        check(key, args[0])
        if not args[1] >= 0:
            raise ConfigError(f"{source}: {where}.normal std must be >= 0; got {args[1]!r}")
    else:
        if not args[0] < args[1]:
            raise ConfigError(f"{source}: {where}.{kind} needs lo < hi; got {args!r}")
        for a in args:
            check(key, a)
        if kind == "loguniform" and args[0] <= 0:
            raise ConfigError(f"{source}: {where}.loguniform needs lo > 0; got {args!r}")
    return kind, [float(a) for a in args]


# ----------------------------------------------------- config-file sweeps (dotted keys)

def _flatten(table: dict, prefix: str = "") -> dict:
    """{"crane": {"M": [..]}} -> {"crane.M": [..]} (TOML dotted keys), stopping at a
    Monte Carlo distribution ({uniform = [lo, hi]} & co.)."""
    out = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict) and not (len(value) == 1 and next(iter(value)) in
                                            DISTRIBUTIONS):
            out.update(_flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def is_config_sweep(data: dict) -> bool:
    """A config-file sweep: [grid] / [montecarlo] name dotted config keys (crane.M, ...)."""
    keys = [k for name in ("grid", "montecarlo") if isinstance(data.get(name), dict)
            for k in _flatten(data[name]) if k != "n"]
    return bool(keys) and all("." in k or k == "scenario" for k in keys)


def parse_config_sweep(data: dict, source: str) -> SweepPlan:
    """Validate a config-file sweep (see :class:`SweepPlan`).

    Raises
    ------
    ConfigError
        Naming the file and the key: any error of the config file itself, an unknown
        or mistyped dotted key in [grid] / [montecarlo], a bad value or distribution,
        two keys that set the same quantity, a filter key swept with the true state.
    """
    base = config.validate({k: v for k, v in data.items() if k not in ("grid", "montecarlo")},
                           source)
    grid, mc, mc_n = _swept(data, base, source)
    _check_combination(base, {**{k: "grid." for k in grid}, **{k: "montecarlo." for k in mc}},
                       source)
    named = base["sweep"].get("scenario", default("sweep.scenario"))
    names = list(scenarios.builtin_scenarios()) if named == "all" else [named]
    if "scenario" in grid:
        names = list(grid["scenario"])
    scenarios.get(names)
    return SweepPlan(base, grid, mc, mc_n, names, source)


def _run_config(spec: dict, row: dict):
    """One sweep run: the sim's run of the sweep's config with the run's values; the
    resolved inputs are recorded in ``row``."""
    cfg = run_config(spec["base"], spec["values"], f"run {spec['run_id']}")
    (scenario,) = scenarios.get([spec["scenario"]])
    tuning = cfg.tuning_at(scenario)  # rho_factor: as the sim (min_rho_at_start)
    if cfg.rho_factor is not None:
        row["min_rho"] = tuning.rho / cfg.rho_factor
    # the resolved inputs first: a run that fails keeps them in its row
    lc = cfg.loop
    row.update({"state_source": lc.state_source, "duration": lc.duration, "seed": cfg.seed,
                "riccati_policy": lc.riccati_policy, "Ts": lc.Ts, "r": tuning.r,
                "rho": tuning.rho})
    for n in MASS_NAMES:
        row[f"model_{n}"], row[f"plant_{n}"] = getattr(cfg.params, n), getattr(cfg.plant, n)
    row.update({f"q{i + 1}": float(tuning.Q[i, i]) for i in range(6)})
    if lc.state_source == "estimate":
        std = cfg.filter_settings.meas_noise_std
        row["meas_noise_pos"], row["meas_noise_theta"] = float(std[0]), float(std[2])
    reference = scenario_reference(scenario, cfg.params, cfg.geom, cfg.loop,
                                   cfg.raw.get("planner"))
    res = run_scenario(scenario, params=cfg.params, plant_params=cfg.plant, tuning=tuning,
                       config=cfg.loop, filter_settings=cfg.filter_settings, seed=cfg.seed,
                       disturbance_settings=cfg.disturbance_settings, name=spec["run_id"],
                       reference=reference,
                       # the projection's band; without it the run stays as before
                       geom=cfg.geom if cfg.loop.tension_projection else None)
    return res.run


def load_sweep(path) -> SweepPlan:
    """Read and validate a sweep file (a path, or a built-in name such as
    ``sweep_cart_mass`` / ``builtin:sweep_cart_mass``); errors are ConfigError naming it."""
    path = config.resolve(path)
    data = config.read_toml(path, str(path))
    if is_config_sweep(data):
        return parse_config_sweep(data, str(path))
    return parse_sweep(data, str(path))


# --------------------------------------------------------------------------- one run

def _metrics(result, row: dict):
    e = rmse(result)
    row.update({f"rmse_{s}": float(e[i]) for i, s in enumerate(STATE_NAMES)})
    row["rmse_pos"] = float(np.hypot(e[0], e[2]))
    tc = convergence_times(result.t, result.error)
    row.update({f"tconv_{s}": float(tc[i]) for i, s in enumerate(STATE_NAMES)})
    main = tc[[0, 2, 4]]  # x_R, y_R, theta
    row["t_conv"] = float(np.max(main)) if np.all(np.isfinite(main)) else math.nan
    e_end = result.error[-1]
    row["final_pos_error"] = float(np.hypot(e_end[0], e_end[2]))
    row["settling_time"], row["converged"] = settled(result.t, result.x, result.x_d[-1])
    row["peak_swing"] = float(np.max(np.abs(result.x[:, 4])))
    Ts = result.settings["Ts"]
    row["effort"] = float(np.sum(result.u**2) * Ts)  # integral |u|^2 dt, u held (ZOH)
    row["riccati_failures"] = len(result.riccati_failures)
    # samples solved at a raised rho (loop.rho_fallback) and samples whose u the tension
    # projection changed (loop.tension_projection); 0 with the setting off
    row["rho_raised"] = int(np.size(result.extra.get("rho_raised", ())))
    row["tension_projected"] = int(np.size(result.extra.get("tension_projected", ())))
    # samples the winch torque limit shaped (loop.torque_limit); 0 with it off
    row["torque_limited"] = int(np.size(result.extra.get("torque_limited", ())))
    row["compute_time"] = float(np.sum(result.step_times))
    try:
        counts = tension_counts(result.x, result.u, CableGeometry())
    except CraneError:  # the cart crossed the line through the motors: tensions undefined
        counts = None
    if counts is not None:
        row["tension_violations"] = counts["tension_violations"]
        row["slack_samples"] = counts["slack_samples"]


def run_one(spec: dict) -> dict:
    """Run one sweep entry; never raises for a failing simulation.

    Returns the CSV row (dict column -> value). A run whose simulation raises
    has ``completed = False``, ``success = False`` and the exception's type and
    message in ``error``; the metrics are left empty.
    """
    row = {c: None for c in spec["columns"]}
    row.update({"run_id": spec["run_id"], "index": spec["index"], "scenario": spec["scenario"],
                **{k: spec[k] for k in ("state_source", "duration", "riccati_policy")
                   if k in spec}})
    row.update({k: val for k, val in spec["values"].items() if k in row})
    row["completed"] = row["success"] = row["converged"] = row["lost"] = False
    try:
        result = _run_config(spec, row)
        _metrics(result, row)
        row["completed"] = True
        row["success"] = row["converged"]
    except Exception as exc:  # noqa: BLE001 - a failing run is a result, not a crash
        row["error"] = _message(exc)
    return row


def _message(exc) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}"[:500]


# --------------------------------------------------------------------------- CSV

def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def read_results(path: Path, columns: list) -> dict:
    """run_id -> row (dict of strings) from an existing results CSV.

    Rows cut short by an interruption are dropped. A header that differs from
    ``columns`` means the file belongs to another sweep: ConfigError.
    """
    if not path.exists():
        return {}
    text = path.read_text()
    if text and not text.endswith("\n"):  # a row cut short by a kill: drop it
        text = text[: text.rfind("\n") + 1]
    with io.StringIO(text, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            return {}
        if header != columns:
            raise ConfigError(f"{path}: columns differ from this sweep's; it was written by "
                              "another sweep (use another --out, or --fresh to overwrite)")
        rows = {}
        for cells in reader:
            if len(cells) == len(columns) and cells[columns.index("completed")] in ("true",
                                                                                      "false"):
                rows[cells[0]] = dict(zip(columns, cells))
    return rows


def _read_any(path: Path) -> tuple[list, list]:
    """(header, rows as lists of cells) of a CSV, complete lines only."""
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    with io.StringIO(text, newline="") as fh:
        cells = list(csv.reader(fh))
    return (cells[0], cells[1:]) if cells else ([], [])


def _supersede(out: Path, header: list, rows: list, stream) -> None:
    """Append rows that are no longer part of the sweep to superseded*.csv (never lost)."""
    if not rows:
        return
    n = 0
    while True:
        path = out / ("superseded.csv" if n == 0 else f"superseded-{n}.csv")
        if not path.exists() or _read_any(path)[0] == header:
            break
        n += 1
    new = not path.exists()
    with path.open("a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(header)
        w.writerows(rows)
    print(f"note: {len(rows)} earlier rows are not in this sweep; moved to {path}",
          file=stream)


def _write_all(path: Path, columns: list, rows: list):
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for row in rows:
            w.writerow([row[c] for c in columns])
    os.replace(tmp, path)


# --------------------------------------------------------------------------- execution

def _progress(done, total, row, t0, stream):
    if row["success"] == "true":
        status = "ok"
    elif row["completed"] == "true":
        status = "not converged"
    else:
        status = f"FAILED {row['error'][:90]}"
    elapsed = time.perf_counter() - t0
    print(f"[{done}/{total}] {elapsed:6.1f} s  {row['run_id']}  {row['scenario']}: {status}",
          file=stream, flush=True)


def execute(plan: SweepPlan, out: Path, *, workers: int | None = None,
            scheduler: str | None = None, fresh: bool = False, stream=sys.stderr) -> list:
    """Run every planned run not already in ``out/results.csv``; return all rows
    (dicts of strings) in run order.

    Rows are keyed by ``run_id``, a hash of the run's full specification and of the
    code (``experiment.code_id``): an edited sweep reuses the rows of unchanged runs
    of the same code, and the rows it no longer plans (or a
    results.csv with other columns) move to ``superseded*.csv``, never deleted. A
    row whose worker was lost (``lost = true``, e.g. dask's KilledWorker) is re-run.
    ``fresh`` moves every earlier row to superseded*.csv and runs all.
    """
    _make_folder(out)
    path = out / "results.csv"
    cols = plan.columns
    planned = {r["run_id"] for r in plan.runs}
    done = {}
    if path.exists():
        header, cells = _read_any(path)
        if header != cols or fresh:
            _supersede(out, header, cells, stream)
        else:
            done = read_results(path, cols)
            _supersede(out, cols, [[v[c] for c in cols] for k, v in done.items()
                                   if k not in planned], stream)
    done = {k: v for k, v in done.items() if k in planned and v["lost"] != "true"}
    todo = [r for r in plan.runs if r["run_id"] not in done]
    print(f"sweep {plan.source}: {len(plan.runs)} runs, {len(done)} already in {path}, "
          f"{len(todo)} to run", file=stream, flush=True)
    _write_all(path, cols, [done[r["run_id"]] for r in plan.runs if r["run_id"] in done])
    t0 = time.perf_counter()
    with path.open("a", newline="") as fh:
        writer = csv.writer(fh)

        def record(row):
            cells = {c: _cell(row.get(c)) for c in cols}
            writer.writerow([cells[c] for c in cols])
            fh.flush()
            done[cells["run_id"]] = cells
            _progress(len(done), len(plan.runs), cells, t0, stream)

        if todo and workers == 0 and scheduler is None:
            for spec in todo:
                record(run_one(spec))
        elif todo:
            _run_dask(todo, record, workers=workers, scheduler=scheduler, stream=stream)
    rows = [done[r["run_id"]] for r in plan.runs]
    _write_all(path, cols, rows)
    return rows


def _make_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {str(out)!r} is a file; give a folder for the sweep")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"--out {str(out)!r} cannot be written: {exc.strerror or exc}") \
            from None


def _need_dask() -> None:
    """One clear line when the optional dask extra is missing (before any run starts)."""
    if importlib.util.find_spec("dask") is None or \
            importlib.util.find_spec("dask.distributed") is None:
        raise MissingDependencyError(
            "sweeps on workers need dask: pip install 'crane-hinf[sweep]' "
            "(or run serially with --workers 0)")


#: Most runs per Dask task: a run of the C loop takes milliseconds, about one
#: scheduler round trip, so a task per run spends half the time in Dask
#: (benchmarks/sweep_scaling.py); chunks of consecutive runs amortise it.
MAX_CHUNK = 25


def chunk_size(n_runs: int, n_workers: int) -> int:
    """Runs per Dask task: at most MAX_CHUNK, and at least 8 tasks per worker while
    there are enough runs (so that no worker idles at the end of the sweep)."""
    return max(1, min(MAX_CHUNK, n_runs // (8 * max(1, n_workers))))


def run_chunk(specs) -> list:
    """:func:`run_one` of each spec, in order, as one Dask task."""
    return [run_one(s) for s in specs]


def _run_dask(todo, record, *, workers, scheduler, stream):
    # dask is an optional extra ([sweep]): imported only when a sweep uses workers
    from dask.distributed import Client, LocalCluster, as_completed  # noqa: PLC0415

    cluster = dashboard = None
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        try:
            import bokeh  # noqa: F401, PLC0415

            dashboard = ":8787"
        except ImportError:
            dashboard = None
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=dashboard)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        link = client.dashboard_link if (scheduler or dashboard) else None
        where = scheduler or f"local cluster, {len(client.scheduler_info()['workers'])} workers"
        print(f"dask: {where}; dashboard: {link or 'unavailable (needs bokeh)'}",
              file=stream, flush=True)
        n_workers = max(1, len(client.scheduler_info()["workers"]))
        size = chunk_size(len(todo), n_workers)
        chunks = {f"crane-sweep-{c[0]['run_id']}-{len(c)}": c
                  for c in (todo[i:i + size] for i in range(0, len(todo), size))}
        futures = client.map(run_chunk, list(chunks.values()), key=list(chunks), pure=False)
        for fut in as_completed(futures):
            chunk = chunks[fut.key]
            try:
                rows = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: record, go on
                rows = [{"run_id": spec["run_id"], "index": spec["index"],
                         "scenario": spec["scenario"], "completed": False, "success": False,
                         "error": _message(exc), "lost": True,
                         **{k: v for k, v in spec["values"].items()}} for spec in chunk]
            fut.release()
            for row in rows:
                record(row)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# --------------------------------------------------------------------------- summary

def _float(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return math.nan


def _pcts(values):
    v = np.asarray([x for x in values if math.isfinite(x)])
    if v.size == 0:
        return None
    return {f"p{q}": float(np.percentile(v, q)) for q in (5, 25, 50, 75, 95)}


def summarize(plan: SweepPlan, rows: list) -> dict:
    """Success rate, percentiles of RMSE / convergence time, and per-value
    tables for every swept key and scenario."""
    ok = [r for r in rows if r["success"] == "true"]
    comp = [r for r in rows if r["completed"] == "true"]
    errors = {}
    for r in rows:
        if r["completed"] != "true":
            kind = r["error"].split(":", 1)[0]
            errors[kind] = errors.get(kind, 0) + 1

    def group(key):
        table = {}
        for r in rows:
            table.setdefault(r[key], []).append(r)
        out = []
        for value, rs in table.items():
            good = [x for x in rs if x["success"] == "true"]
            out.append({"value": value, "n": len(rs),
                        "success_rate": len(good) / len(rs),
                        "median_final_pos_error": _median(
                            [_float(x["final_pos_error"]) for x in rs if x["completed"] == "true"]),
                        "median_rmse_pos": _median([_float(x["rmse_pos"]) for x in good]),
                        "median_settling_time": _median([_float(x["settling_time"]) for x in good]),
                        "median_t_conv": _median([_float(x["t_conv"]) for x in good])})
        if key != "scenario":
            out.sort(key=lambda e: _float(e["value"]))
        return out

    by = {"scenario": group("scenario")}
    for key in plan.grid:
        col = key if key in plan.columns else None
        if col and key not in ("Q_diag",):
            by[key] = group(col)
    return {
        "source": plan.source, "n_runs": len(rows), "n_completed": len(comp),
        "n_success": len(ok), "success_rate": len(ok) / len(rows) if rows else math.nan,
        "success_definition": "no exception and converged (metrics.settled): the cart within "
                              "±1 cm of the target and the swing within ±0.01 rad from the "
                              f"settling time to the end, for at least the last {CONV_WINDOW:g} s",
        "failures_by_type": errors,
        "rmse_percentiles": {s: _pcts(_float(r[f"rmse_{s}"]) for r in comp)
                             for s in STATE_NAMES + ("pos",)},
        "settling_time_percentiles": _pcts(_float(r["settling_time"]) for r in ok),
        "t_conv_percentiles": _pcts(_float(r["t_conv"]) for r in ok),
        "by": by,
    }


def _median(v):
    v = [x for x in v if math.isfinite(x)]
    return float(np.median(v)) if v else None


def _fmt(x, nd=4):
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}g}"
    return str(x)


def summary_markdown(s: dict) -> str:
    """summary.md from :func:`summarize`'s dict."""
    lines = [f"# Sweep summary: {s['source']}", "",
             f"{s['n_runs']} runs, {s['n_completed']} completed, {s['n_success']} succeeded "
             f"(success rate {s['success_rate']:.1%}).", "",
             f"Success: {s['success_definition']}.", ""]
    if s["failures_by_type"]:
        lines += ["Failures: " + ", ".join(f"{k} x{v}" for k, v in
                                           sorted(s["failures_by_type"].items())), ""]
    lines += ["| quantity | p5 | p25 | p50 | p75 | p95 |", "|---|---|---|---|---|---|"]
    rows = [(f"RMSE {k}", v) for k, v in s["rmse_percentiles"].items()]
    rows.append(("settling time (s), ±1 cm / ±0.01 rad", s["settling_time_percentiles"]))
    rows.append(("2 % band time t_conv (s)", s["t_conv_percentiles"]))
    for name, p in rows:
        cells = [_fmt(p[f"p{q}"]) if p else "-" for q in (5, 25, 50, 75, 95)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for key, table in s["by"].items():
        lines += ["", f"## By {key}", "",
                  f"| {key} | runs | success | median final offset (m), completed "
                  "| median RMSE pos (m), success | median settling time (s), success "
                  "| median t_conv (s), success |",
                  "|---|---|---|---|---|---|---|"]
        for e in table:
            lines.append(f"| {e['value']} | {e['n']} | {e['success_rate']:.0%} | "
                         f"{_fmt(e['median_final_pos_error'])} | "
                         f"{_fmt(e['median_rmse_pos'])} | {_fmt(e['median_settling_time'])} | "
                         f"{_fmt(e['median_t_conv'])} |")
    return "\n".join(lines) + "\n"


def _plot_axis(rows: list, key: str) -> tuple:
    """(labels, position of each row) of a swept key on a plot axis: numeric values in
    increasing order (labelled ``%g``), else the values as written, in the order of the
    runs (e.g. ``loop.mass_estimate``: none, payload)."""
    cells = [r[key] for r in rows]
    values = [_float(c) for c in cells]
    if all(math.isfinite(v) for v in values):
        levels = sorted(set(values))
        return [f"{v:g}" for v in levels], np.array([levels.index(v) for v in values])
    levels = list(dict.fromkeys(cells))
    return levels, np.array([levels.index(c) for c in cells])


def heat_map_cells(rows: list, a: str, b: str) -> tuple:
    """(labels of a, labels of b, success rate, median position RMSE of the successful
    runs), the last two (len(b), len(a)) arrays over the cells of the grid keys a, b
    (NaN where a cell has no run, or no successful one for the RMSE)."""
    (la, xa), (lb, xb) = _plot_axis(rows, a), _plot_axis(rows, b)
    succ = np.array([r["success"] == "true" for r in rows], dtype=float)
    rmse = np.array([_float(r["rmse_pos"]) if r["success"] == "true" else math.nan
                     for r in rows])
    S = np.full((len(lb), len(la)), np.nan)
    E = np.full((len(lb), len(la)), np.nan)
    for i in range(len(lb)):
        for j in range(len(la)):
            sel = (xa == j) & (xb == i)
            if sel.any():
                S[i, j] = succ[sel].mean()
                good = rmse[sel][np.isfinite(rmse[sel])]
                E[i, j] = np.median(good) if good.size else np.nan
    return la, lb, S, E


def plot(plan: SweepPlan, rows: list, outdir: Path) -> list:
    """Heat maps (two grid keys) or line/scatter plots of success and RMSE."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    swept = [k for k in plan.swept if k in plan.columns]
    axes = plan.settings["plot"] or swept[:2]
    if not axes or not rows:
        return []
    outdir.mkdir(parents=True, exist_ok=True)
    names = plan.settings["scenarios"]
    over = ", ".join(names) if len(names) <= 3 else f"{len(names)} scenarios"
    written = []
    if len(axes) == 2 and all(a in plan.grid for a in axes):
        a, b = axes
        la, lb, S, E = heat_map_cells(rows, a, b)
        for name, Z, label, cmap in (("success", S, "success rate", "RdYlGn"),
                                     ("rmse", E, "median position RMSE (m)", "viridis")):
            fig, ax = plt.subplots(figsize=(2.5 + 0.8 * len(la), 1.8 + 0.6 * len(lb)))
            im = ax.imshow(Z, origin="lower", aspect="auto", cmap=cmap,
                           vmin=0 if name != "rmse" else None,
                           vmax=1 if name != "rmse" else None)
            ax.set_xticks(range(len(la)), la)
            ax.set_yticks(range(len(lb)), lb)
            ax.set_xlabel(a)
            ax.set_ylabel(b)
            for i in range(len(lb)):
                for j in range(len(la)):
                    if np.isfinite(Z[i, j]):
                        ax.text(j, i, f"{Z[i, j]:.2g}", ha="center", va="center", fontsize=7)
            fig.colorbar(im, ax=ax, label=label)
            what = " of the successful runs" if name == "rmse" else ""
            ax.set_title(f"{label}{what}, over {over}", fontsize=8)
            fig.tight_layout()
            p = outdir / f"{name}_{a}_{b}.png"
            fig.savefig(p, dpi=110)
            plt.close(fig)
            written.append(p)
    else:
        succ = np.array([r["success"] == "true" for r in rows], dtype=float)
        rmse = np.array([_float(r["rmse_pos"]) if r["success"] == "true" else math.nan
                         for r in rows])
        lx, x = _plot_axis(rows, axes[0])
        numeric_x = all(math.isfinite(_float(r[axes[0]])) for r in rows)
        x = np.array([_float(r[axes[0]]) for r in rows]) if numeric_x else x
        y = np.array([_float(r[axes[1]]) for r in rows]) if len(axes) == 2 else rmse
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.scatter(x[succ == 1], y[succ == 1], c="tab:green", s=14, label="success")
        ax.scatter(x[succ == 0], y[succ == 0] if len(axes) == 2 else np.zeros((succ == 0).sum()),
                   c="tab:red", marker="x", s=14, label="failed / not converged")
        if not numeric_x:
            ax.set_xticks(range(len(lx)), lx)
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1] if len(axes) == 2 else "position RMSE (m)")
        ax.set_title(f"over {over}", fontsize=8)
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = outdir / f"success_{'_'.join(axes)}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


# --------------------------------------------------------------------------- CLI

def main(argv=None) -> int:
    """CLI entry point; returns the exit status (user errors: one line)."""
    parser = argparse.ArgumentParser(
        prog="python -m crane_ctrl.sweep",
        description="Grid / Monte Carlo sweeps of closed-loop runs, serial or on Dask.")
    parser.add_argument("--config", help="sweep file (TOML); see crane_ctrl/data/sweep_*.toml")
    parser.add_argument("--out", help="output folder (default out/sweep/<config name>)")
    parser.add_argument("--workers", type=int, default=None,
                        help="local Dask workers (default: one per core); 0 = serial, no Dask")
    parser.add_argument("--scheduler", help="address of a running Dask scheduler, "
                        "e.g. tcp://host:8786 (overrides --workers)")
    parser.add_argument("--fresh", action="store_true",
                        help="move existing results in --out to superseded.csv and run all")
    parser.add_argument("--no-plots", action="store_true", help="skip the plots")
    parser.add_argument("--dry-run", action="store_true", help="validate and list the runs only")
    parser.add_argument("--keys", action="store_true", help="list the sweepable keys and exit")
    parser.add_argument("--quiet", action="store_true",
                        help="print nothing but errors (no progress, no summary)")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    args = parser.parse_args(argv)
    if args.keys:
        for k, dotted in FLAT_KEYS.items():
            names = ", ".join(dotted)
            help_ = BY_KEY[_element(dotted[0], "--keys")[0]].help
            print(f"{k:18s} {names}: {help_}")
        return 0
    if not args.config:
        parser.error("--config is required")
    if args.workers is not None and args.workers < 0:
        raise SystemExit(f"error: --workers must be >= 0; got {args.workers}")
    try:
        plan = load_sweep(args.config)
        if args.dry_run:
            for r in plan.runs:
                print(r["index"], r["run_id"], r["scenario"], json.dumps(r["values"]))
            return 0
        out = outputs.check_path(Path("out") / "sweep" / config.resolve(args.config).stem
                                 if args.out is None else args.out)
        if args.workers != 0 or args.scheduler is not None:
            _need_dask()
        rows = execute(plan, out, workers=args.workers, scheduler=args.scheduler,
                       fresh=args.fresh, stream=_null() if args.quiet else sys.stderr)
        summary = summarize(plan, rows)
        md = summary_markdown(summary)
        outputs.write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
        outputs.write_text(out / "summary.md", md)
        outputs.write_text(out / "sweep.toml", config.resolve(args.config).read_text())
    except CraneError as exc:
        raise SystemExit(f"error: {exc}") from None
    plots = [] if args.no_plots else plot(plan, rows, out / "plots")
    if not args.quiet:
        print(md)
        print(f"wrote {out / 'results.csv'}, summary.md, summary.json"
              + (f", {len(plots)} plots in {out / 'plots'}" if plots else ""))
    failed = [r for r in rows if r["completed"] != "true"]
    if failed:
        kinds = ", ".join(f"{k} x{v}" for k, v in sorted(summary["failures_by_type"].items()))
        print(f"error: {len(failed)} of {len(rows)} runs failed ({kinds}); their messages are "
              f"in {out / 'results.csv'}", file=sys.stderr)
        return 1
    return 0


def _null():
    """A text stream that drops everything (--quiet)."""
    return open(os.devnull, "w")  # noqa: SIM115 - lives for the process (one CLI call)


if __name__ == "__main__":
    raise SystemExit(main())
