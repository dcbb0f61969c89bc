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
``results.csv`` at once, keyed by ``run_id`` (a hash of the run's inputs), so
an interrupted sweep restarted with the same command skips finished runs; the
final CSV is rewritten in the deterministic run order.

Sweep file (TOML)::

    [sweep]                  # settings shared by all runs
    scenarios = ["s1_right"] # names from crane_ctrl/data/scenarios.toml, or "all"
    duration = 6.0           # s (default: loop.duration, 10 s)
    state_source = "true"    # or "estimate" (H-infinity Kalman filter; the default)
    seed = 0                 # Monte Carlo draws and measurement noise
    riccati_policy = "raise" # a Riccati failure is a failed run; "hold" (default) keeps the gain
    backend = "c-loop"       # settings.BACKENDS; c-loop: the whole loop in C (10-20x faster)
    mass_estimate = "none"   # or "cart" / "payload": LoopConfig.mass_estimate
    rho_factor = 2.0         # any sweepable key given here is fixed for all runs
    [grid]                   # full factorial over these
    plant_M_pct = [-50, 0, 100]
    [montecarlo]             # n seeded random draws (shared by every grid point)
    n = 10
    plant_m_pct = { uniform = [-50, 100] }

Sweepable keys: see ``KEYS`` (``python -m crane_ctrl.sweep --keys``).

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
import csv
import hashlib
import importlib.util
import io
import itertools
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from . import __version__, config, hinf, model, outputs, refs, scenarios
from .cables import CableGeometry
from .errors import ConfigError, CraneError, MissingDependencyError, OutputError
from .experiment import run_scenario, scenario_reference
from .hkf import FilterSettings
from .loop import run_loop
from .metrics import CONV_WINDOW, convergence_times, rmse, settled, tension_counts
from .model import Params
from .settings import (
    BACKENDS,
    DEPRECATED_VALUES,
    FEEDFORWARD,
    MASS_ESTIMATES,
    RICCATI_POLICIES,
    STATE_SOURCES,
    LoopConfig,
    Tuning,
    check_value,
    default,
)

STATE_NAMES = ("x_R", "xdot_R", "y_R", "ydot_R", "theta", "thetadot")
MASS_NAMES = ("M", "m", "L3")


def _num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _positive(v):
    return None if _num(v) and v > 0 else "a finite number > 0"


def _nonneg(v):
    return None if _num(v) and v >= 0 else "a finite number >= 0"


def _pct(v):
    return None if _num(v) and v > -100 else "a percentage > -100 (a mass or length must stay > 0)"


def _seed(v):
    ok = isinstance(v, int) and not isinstance(v, bool) and v >= 0
    return None if ok else "an integer >= 0"


def _qdiag(v):
    ok = isinstance(v, list) and len(v) == 6 and all(_num(q) and q >= 0 for q in v)
    return None if ok else "a list of 6 numbers >= 0 (the diagonal of Q)"


# Sweepable key -> (check returning None or what was expected, description).
KEYS = {
    **{f"plant_{n}": (_positive, f"true crane's {n} (absolute, SI)") for n in MASS_NAMES},
    **{f"plant_{n}_pct": (_pct, f"true crane's {n}, % off the controller's model")
       for n in MASS_NAMES},
    **{f"model_{n}": (_positive, f"controller's model {n} (absolute, SI; default nominal)")
       for n in MASS_NAMES},
    "Ts": (_positive, "sample period (s)"),
    "r": (_positive, "input weight r of Eq 49"),
    "rho": (_positive, "attenuation level rho (absolute)"),
    "rho_factor": (_positive, "rho as a multiple of min_rho at the scenario's start"),
    "Q_diag": (_qdiag, "diagonal of Q (6 numbers)"),
    **{f"q{i + 1}": (_nonneg, f"Q[{i},{i}] ({STATE_NAMES[i]})") for i in range(6)},
    "meas_noise_pos": (_nonneg, "measurement noise std on x_R, y_R (m); state='estimate'"),
    "meas_noise_theta": (_nonneg, "measurement noise std on theta (rad); state='estimate'"),
    "seed": (_seed, "noise seed of the run"),
}
EXCLUSIVE = [(f"plant_{n}", f"plant_{n}_pct") for n in MASS_NAMES] + [
    ("rho", "rho_factor")] + [("Q_diag", f"q{i + 1}") for i in range(6)]
NOISE_KEYS = ("meas_noise_pos", "meas_noise_theta")
SWEEP_SETTINGS = {"scenarios", "duration", "state_source", "seed", "riccati_policy",
                  "feedforward", "substeps", "plot", "backend", "mass_estimate"}
#: old sweep-file spellings -> the names used everywhere else (warned about)
DEPRECATED_KEYS = {"state": "state_source"}
DISTRIBUTIONS = ("uniform", "normal", "loguniform", "choice")

# Columns every run produces (after run_id, index, scenario and the swept keys).
RESOLVED = (["state_source", "duration", "seed", "riccati_policy"]
            + [f"model_{n}" for n in MASS_NAMES] + [f"plant_{n}" for n in MASS_NAMES]
            + ["Ts", "r", "rho", "min_rho"] + [f"q{i + 1}" for i in range(6)]
            + list(NOISE_KEYS))
METRICS = ([f"rmse_{s}" for s in STATE_NAMES] + ["rmse_pos"]
           + [f"tconv_{s}" for s in STATE_NAMES]
           + ["t_conv", "final_pos_error", "settling_time", "converged", "peak_swing", "effort",
              "riccati_failures", "tension_violations", "slack_samples", "compute_time",
              "completed", "success", "error", "lost"])
TIMING_COLUMNS = ("compute_time",)  # wall-clock: differ between otherwise identical runs
MIN_RHO_RTOL = 1e-5  # relative bracket of the min_rho bisection behind rho_factor


# --------------------------------------------------------------------------- config

class SweepPlan:
    """A validated sweep: shared settings, the run list and the CSV columns."""

    def __init__(self, settings: dict, fixed: dict, grid: dict, mc: dict, mc_n: int,
                 source: str):
        self.settings, self.fixed, self.grid, self.mc, self.mc_n = settings, fixed, grid, mc, mc_n
        self.source = source
        self.swept = list(grid) + sorted(mc)
        extra = [k for k in self.swept + sorted(fixed)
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
        return out

    def _expand(self) -> list[dict]:
        s = self.settings
        draws = self._draws()
        points = [dict(zip(self.grid, combo)) for combo in itertools.product(*self.grid.values())]
        runs = []
        for scenario in s["scenarios"]:
            for point in points:
                for j, draw in enumerate(draws):
                    values = {**self.fixed, **point, **draw}
                    seed = values.get("seed", s["seed"])
                    if self.mc:  # each draw its own noise realisation, reproducibly
                        seed = int(np.random.SeedSequence([seed, j]).generate_state(1)[0])
                    values["seed"] = seed
                    self._add(runs, {"scenario": scenario, "duration": s["duration"],
                                     "state_source": s["state_source"],
                                     "riccati_policy": s["riccati_policy"],
                                     "feedforward": s["feedforward"], "substeps": s["substeps"],
                                     "backend": s["backend"],
                                     "mass_estimate": s["mass_estimate"], "values": values})
        return self._unique(runs)

    def _add(self, runs: list, spec: dict) -> None:
        """Append ``spec`` with its run_id (a hash of its inputs), index and columns."""
        blob = json.dumps(spec, sort_keys=True, default=repr)
        spec["run_id"] = hashlib.sha256(blob.encode()).hexdigest()[:16]
        spec["index"] = len(runs)
        spec["columns"] = self.columns
        runs.append(spec)

    def _unique(self, runs: list) -> list:
        """``runs``, or ConfigError if two of them are the same run."""
        if len({r["run_id"] for r in runs}) != len(runs):
            raise ConfigError(f"{self.source}: the sweep lists the same run more than once "
                              "(duplicate grid values?)")
        return runs


def _check_value(key, value, where, source):
    check, _ = KEYS[key]
    expected = check(value)
    if expected is not None:
        raise ConfigError(f"{source}: {where}{key} must be {expected}; got {value!r}")


def _check_keys(table: dict, allowed, where, source):
    for key in table:
        if key not in allowed:
            raise ConfigError(f"{source}: unknown key {where}{key!r}; expected one of "
                              f"{', '.join(sorted(allowed))}")


def parse_sweep(data: dict, source: str = "<sweep>") -> SweepPlan:
    """Validate a parsed sweep file and expand it into runs.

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
    _check_keys(raw, SWEEP_SETTINGS | set(KEYS), "sweep.", source)
    scen = scenarios

    names = raw.get("scenarios", "all")
    if names == "all":
        names = list(scen.builtin_scenarios())
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise ConfigError(f"{source}: sweep.scenarios must be a non-empty list of scenario "
                          f"names or \"all\"; got {names!r}")
    try:
        scen.get(names)
    except ConfigError as exc:
        raise ConfigError(f"{source}: sweep.scenarios: {exc}") from None
    if len(set(names)) != len(names):
        raise ConfigError(f"{source}: sweep.scenarios lists a scenario twice: {names!r}")
    # the defaults are the declared ones (settings.SETTINGS), as for the sim and the API
    settings = {"scenarios": names, "duration": raw.get("duration", default("loop.duration")),
                "state_source": raw.get("state_source", default("loop.state_source")),
                "seed": raw.get("seed", default("seed")),
                "riccati_policy": raw.get("riccati_policy", default("loop.riccati_policy")),
                "feedforward": raw.get("feedforward", default("loop.feedforward")),
                "substeps": raw.get("substeps", default("loop.substeps")),
                "plot": raw.get("plot"),
                "backend": raw.get("backend", default("loop.backend")),
                "mass_estimate": raw.get("mass_estimate", default("loop.mass_estimate"))}
    new_backend = DEPRECATED_VALUES.get(("loop.backend", settings["backend"]))
    if new_backend is not None:
        warnings.warn(f"{source}: sweep.backend = {settings['backend']!r} is deprecated; use "
                      f"{new_backend!r}", DeprecationWarning, stacklevel=2)
        settings["backend"] = new_backend
    if _positive(settings["duration"]):
        raise ConfigError(f"{source}: sweep.duration must be a finite number > 0 (s); "
                          f"got {settings['duration']!r}")
    if _seed(settings["seed"]):
        raise ConfigError(f"{source}: sweep.seed must be an integer >= 0; "
                          f"got {settings['seed']!r}")
    for key, allowed in (("state_source", STATE_SOURCES), ("riccati_policy", RICCATI_POLICIES),
                         ("feedforward", FEEDFORWARD), ("backend", BACKENDS),
                         ("mass_estimate", MASS_ESTIMATES)):
        if settings[key] not in allowed:
            raise ConfigError(f"{source}: sweep.{key} must be one of {allowed}; "
                              f"got {settings[key]!r}")
    sub = settings["substeps"]
    if not (isinstance(sub, int) and not isinstance(sub, bool) and sub >= 1):
        raise ConfigError(f"{source}: sweep.substeps must be an integer >= 1; got {sub!r}")

    fixed = {k: v for k, v in raw.items() if k in KEYS}
    for key, value in fixed.items():
        _check_value(key, value, "sweep.", source)

    grid = {}
    if "grid" in data:
        if not data["grid"]:
            raise ConfigError(f"{source}: [grid] is empty; give at least one key with a list "
                              "of values (or drop the table)")
        _check_keys(data["grid"], set(KEYS), "grid.", source)
        for key, values in data["grid"].items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{source}: grid.{key} must be a non-empty list of values; "
                                  f"got {values!r}")
            for v in values:
                _check_value(key, v, "grid.", source)
            grid[key] = values

    mc, mc_n = {}, 0
    if "montecarlo" in data:
        table = dict(data["montecarlo"])
        if "n" not in table:
            raise ConfigError(f"{source}: montecarlo.n (number of draws) is missing")
        mc_n = table.pop("n")
        if not (isinstance(mc_n, int) and not isinstance(mc_n, bool) and mc_n >= 1):
            raise ConfigError(f"{source}: montecarlo.n must be an integer >= 1; got {mc_n!r}")
        if not table:
            raise ConfigError(f"{source}: [montecarlo] has no key to draw (only n)")
        _check_keys(table, set(KEYS) - {"seed", "Q_diag"}, "montecarlo.", source)
        for key, dist in table.items():
            mc[key] = _parse_distribution(key, dist, source)

    if not grid and not mc:
        raise ConfigError(f"{source}: nothing to sweep; give a [grid] and/or a [montecarlo] "
                          "table")
    given = [("sweep.", k) for k in fixed] + [("grid.", k) for k in grid] \
        + [("montecarlo.", k) for k in mc]
    seen = {}
    for where, key in given:
        if key in seen:
            raise ConfigError(f"{source}: {key} is given twice ({seen[key]}{key} and "
                              f"{where}{key})")
        seen[key] = where
    for a, b in EXCLUSIVE:
        if a in seen and b in seen:
            raise ConfigError(f"{source}: {seen[a]}{a} and {seen[b]}{b} set the same "
                              "quantity; give one")
    if settings["state_source"] != "estimate":
        for key in NOISE_KEYS:
            if key in seen:
                raise ConfigError(f"{source}: {seen[key]}{key} needs sweep.state_source = "
                                  "\"estimate\" (with the true state there is no measurement)")
    plot = settings["plot"]
    if plot is not None and not (isinstance(plot, list) and 1 <= len(plot) <= 2
                                 and all(p in grid or p in mc for p in plot)):
        raise ConfigError(f"{source}: sweep.plot must list one or two swept keys; got {plot!r}")
    return SweepPlan(settings, fixed, grid, mc, mc_n, source)


def _parse_distribution(key, dist, source, check=None):
    """(kind, args) of one [montecarlo] entry; ``check(key, value)`` validates a bound."""
    check = check or (lambda k, v: _check_value(k, v, "montecarlo.", source))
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


class ConfigSweepPlan(SweepPlan):
    """A sweep over an ordinary config file: the file's values for every run, with the
    [grid] / [montecarlo] dotted keys (``crane.M``, ``plant.M_pct``, ``tuning.rho``,
    ``loop.backend`` ...; ``scenario`` too) varied. Each run is the sim's run of that
    config (``experiment.run_scenario``), scored by the sweep's metrics."""

    def __init__(self, base: dict, grid: dict, mc: dict, mc_n: int, names: list, source: str):
        self.base = base
        seed = base[""].get("seed", default("seed"))
        super().__init__({"scenarios": names, "seed": seed, "plot": None}, {}, grid, mc,
                         mc_n, source)

    def _expand(self) -> list[dict]:
        draws = self._draws()
        points = [dict(zip(self.grid, combo)) for combo in itertools.product(*self.grid.values())]
        names = self.settings["scenarios"]
        runs = []
        for scenario in names:
            for point in points:
                for j, draw in enumerate(draws):
                    values = {**point, **draw}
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


def parse_config_sweep(data: dict, source: str) -> ConfigSweepPlan:
    """Validate a config-file sweep (see :class:`ConfigSweepPlan`).

    Raises
    ------
    ConfigError
        Naming the file and the key: any error of the config file itself, an unknown
        or mistyped dotted key in [grid] / [montecarlo], a bad value or distribution.
    """
    base = config.validate({k: v for k, v in data.items() if k not in ("grid", "montecarlo")},
                           source)
    grid = {}
    for key, values in _flatten(data.get("grid", {})).items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{source}: grid.{key} must be a non-empty list of values; "
                              f"got {values!r}")
        if key == "scenario":
            scenarios.get([str(v) for v in values])  # unknown names: ConfigError with a hint
            grid[key] = list(values)
        else:
            grid[key] = [check_value(key, v, f"{source}: grid") for v in values]
    mc, mc_n = {}, 0
    if "montecarlo" in data:
        table = _flatten(data["montecarlo"])
        mc_n = table.pop("n", None)
        if not (isinstance(mc_n, int) and not isinstance(mc_n, bool) and mc_n >= 1):
            raise ConfigError(f"{source}: montecarlo.n must be an integer >= 1; got {mc_n!r}")
        for key, dist in table.items():
            check_value(key, default(key) if default(key) is not None else 0.0, source)
            mc[key] = _parse_distribution(key, dist, source,
                                          check=lambda k, v: check_value(k, v, source))
    if not grid and not mc:
        raise ConfigError(f"{source}: nothing to sweep; give a [grid] and/or a [montecarlo] "
                          "table")
    named = base["sweep"].get("scenario", default("sweep.scenario"))
    names = list(scenarios.builtin_scenarios()) if named == "all" else [named]
    if "scenario" in grid:
        names = list(grid["scenario"])
    scenarios.get(names)
    return ConfigSweepPlan(base, grid, mc, mc_n, names, source)


def _run_config(spec: dict, row: dict):
    """One config-file sweep run: the sim's run of the file's config with the run's values."""
    merged = config.overlay(config.default_values(), spec["base"])
    dotted = {}
    for key, value in spec["values"].items():
        sec, _, name = key.rpartition(".")
        dotted.setdefault(sec, {})[name] = value
    cfg = config.build(config.overlay(merged, dotted), f"run {spec['run_id']}")
    (scenario,) = scenarios.get([spec["scenario"]])
    reference = scenario_reference(scenario, cfg.params, cfg.geom, cfg.loop,
                                   cfg.raw.get("planner"))
    res = run_scenario(scenario, params=cfg.params, plant_params=cfg.plant, tuning=cfg.tuning,
                       config=cfg.loop, filter_settings=cfg.filter_settings, seed=cfg.seed,
                       disturbance_settings=cfg.disturbance_settings, name=spec["run_id"],
                       reference=reference,
                       # the projection's band; without it the run stays as before
                       geom=cfg.geom if cfg.loop.tension_projection else None)
    lc, tun = cfg.loop, cfg.tuning
    row.update({"state_source": lc.state_source, "duration": lc.duration, "seed": cfg.seed,
                "riccati_policy": lc.riccati_policy, "Ts": lc.Ts, "r": tun.r, "rho": tun.rho})
    for n in MASS_NAMES:
        row[f"model_{n}"], row[f"plant_{n}"] = getattr(cfg.params, n), getattr(cfg.plant, n)
    row.update({f"q{i + 1}": float(tun.Q[i, i]) for i in range(6)})
    if lc.state_source == "estimate":
        std = cfg.filter_settings.meas_noise_std
        row["meas_noise_pos"], row["meas_noise_theta"] = float(std[0]), float(std[2])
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

def _resolve(spec: dict, row: dict):
    """Build (reference, x0, params, plant, tuning, config, filter) of one run and
    record the resolved inputs in ``row``."""
    v = spec["values"]
    (scenario,) = scenarios.get([spec["scenario"]])
    params = Params(**{n: v.get(f"model_{n}", getattr(Params(), n)) for n in MASS_NAMES})
    plant_values = {}
    for n in MASS_NAMES:
        base = getattr(params, n)
        if f"plant_{n}" in v:
            plant_values[n] = v[f"plant_{n}"]
        else:
            plant_values[n] = base * (1.0 + v.get(f"plant_{n}_pct", 0.0) / 100.0)
    for n in MASS_NAMES:
        row[f"model_{n}"] = getattr(params, n)
        row[f"plant_{n}"] = plant_values[n]
    plant = Params(**plant_values, g=params.g)
    q = list(v.get("Q_diag", default("tuning.Q_diag")))
    for i in range(6):
        q[i] = v.get(f"q{i + 1}", q[i])
    Q = np.diag(np.asarray(q, dtype=float))
    r = v.get("r", default("tuning.r"))
    row.update({f"q{i + 1}": q[i] for i in range(6)})
    row["r"] = r
    x0 = scenario.x0()
    if "rho_factor" in v:
        # min_rho at the initial operating point x0, u = [0, (M + m) g] (controller's model)
        A, B = model.linearize(x0, model.holding_input(x0, params), params)
        row["min_rho"] = hinf.min_rho(A, B, Q, r=r, L=np.eye(6), rtol=MIN_RHO_RTOL)
        rho = v["rho_factor"] * row["min_rho"]
    else:
        rho = v.get("rho", default("tuning.rho"))
    row["rho"] = rho
    Ts = v.get("Ts", default("loop.Ts"))
    row["Ts"] = Ts
    tuning = Tuning(Q=Q, r=r, rho=rho)
    config = LoopConfig(Ts=Ts, duration=spec["duration"], substeps=spec["substeps"],
                        feedforward=spec["feedforward"], state_source=spec["state_source"],
                        riccati_policy=spec["riccati_policy"], backend=spec["backend"],
                        mass_estimate=spec["mass_estimate"])
    filt = None
    if spec["state_source"] == "estimate":
        std = FilterSettings().meas_noise_std
        pos = v.get("meas_noise_pos", float(std[0]))
        th = v.get("meas_noise_theta", float(std[2]))
        row["meas_noise_pos"], row["meas_noise_theta"] = pos, th
        filt = FilterSettings(meas_noise_std=(pos, pos, th))
    reference = refs.Setpoint(scenario.target[0], scenario.target[1], params)
    return reference, x0, params, plant, tuning, config, filt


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
        if spec.get("mode") == "config":
            result = _run_config(spec, row)
        else:
            reference, x0, params, plant, tuning, lc, filt = _resolve(spec, row)
            # lc.backend selects the implementation (c-loop: the whole loop in C)
            result = run_loop(reference, x0, params=params, plant_params=plant, tuning=tuning,
                              config=lc, filter_settings=filt, seed=spec["values"]["seed"],
                              name=spec["run_id"])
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

    Rows are keyed by ``run_id``, a hash of the run's full specification: an edited
    sweep reuses the rows of unchanged runs, and the rows it no longer plans (or a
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


def plot(plan: SweepPlan, rows: list, outdir: Path) -> list:
    """Heat maps (two grid keys) or line/scatter plots of success and RMSE."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    numeric = [k for k in plan.swept if k in plan.columns]
    axes = plan.settings["plot"] or numeric[:2]
    if not axes:
        return []
    outdir.mkdir(parents=True, exist_ok=True)
    succ = np.array([r["success"] == "true" for r in rows], dtype=float)
    rmse = np.array([_float(r["rmse_pos"]) if r["success"] == "true" else math.nan
                     for r in rows])
    written = []
    if len(axes) == 2 and all(a in plan.grid for a in axes):
        a, b = axes
        va = sorted({_float(r[a]) for r in rows})
        vb = sorted({_float(r[b]) for r in rows})
        S = np.full((len(vb), len(va)), np.nan)
        E = np.full((len(vb), len(va)), np.nan)
        xa = np.array([va.index(_float(r[a])) for r in rows])
        xb = np.array([vb.index(_float(r[b])) for r in rows])
        for i in range(len(vb)):
            for j in range(len(va)):
                sel = (xa == j) & (xb == i)
                if sel.any():
                    S[i, j] = succ[sel].mean()
                    good = rmse[sel][np.isfinite(rmse[sel])]
                    E[i, j] = np.median(good) if good.size else np.nan
        for name, Z, label, cmap in (("success", S, "success rate", "RdYlGn"),
                                     ("rmse", E, "median position RMSE (m), successful runs",
                                      "viridis")):
            fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(va), 1.2 + 0.6 * len(vb)))
            im = ax.imshow(Z, origin="lower", aspect="auto", cmap=cmap,
                           vmin=0 if name != "rmse" else None,
                           vmax=1 if name != "rmse" else None)
            ax.set_xticks(range(len(va)), [f"{v:g}" for v in va])
            ax.set_yticks(range(len(vb)), [f"{v:g}" for v in vb])
            ax.set_xlabel(a)
            ax.set_ylabel(b)
            for i in range(len(vb)):
                for j in range(len(va)):
                    if np.isfinite(Z[i, j]):
                        ax.text(j, i, f"{Z[i, j]:.2g}", ha="center", va="center", fontsize=7)
            fig.colorbar(im, ax=ax, label=label)
            ax.set_title(f"{label} (over {', '.join(plan.settings['scenarios'])})", fontsize=8)
            fig.tight_layout()
            p = outdir / f"{name}_{a}_{b}.png"
            fig.savefig(p, dpi=110)
            plt.close(fig)
            written.append(p)
    else:
        x = np.array([_float(r[axes[0]]) for r in rows])
        y = np.array([_float(r[axes[1]]) for r in rows]) if len(axes) == 2 else rmse
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.scatter(x[succ == 1], y[succ == 1], c="tab:green", s=14, label="success")
        ax.scatter(x[succ == 0], y[succ == 0] if len(axes) == 2 else np.zeros((succ == 0).sum()),
                   c="tab:red", marker="x", s=14, label="failed / not converged")
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1] if len(axes) == 2 else "position RMSE (m)")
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
        for k, (_, desc) in KEYS.items():
            print(f"{k:18s} {desc}")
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
