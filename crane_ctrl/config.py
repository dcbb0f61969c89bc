"""TOML configuration of ``python -m crane_ctrl.sim``: load, validate, build objects.

The documented defaults live in ``crane_ctrl/data/default.toml``; a user file
(``--config FILE.toml``) overrides them key by key. Every key is checked: an
unknown or mistyped key, a wrong type or an invalid value raises
:class:`~crane_ctrl.errors.ConfigError` naming the key and the file.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .loop import (
    FEEDFORWARD,
    MASS_ESTIMATES,
    RICCATI_POLICIES,
    STATE_SOURCES,
    LoopConfig,
    Tuning,
)
from .model import Params

DEFAULT_SOURCE = "crane_ctrl/data/default.toml"

# section -> key -> kind. Kinds: pos (number > 0), nonneg, number, int (>= 1),
# bool, str, ("choice", options), ("vec", n), ("mat", rows, cols|None), "numlist".
SCHEMA = {
    "": {"seed": "seed"},
    "crane": {"M": "pos", "m": "pos", "L3": "pos", "g": "pos"},
    "tuning": {"Q_diag": ("vec", 6), "Q": ("mat", 6, 6), "r": "pos", "rho": "pos",
               "L": ("mat", 6, None)},
    "loop": {"Ts": "pos", "duration": "pos", "substeps": "int",
             "feedforward": ("choice", FEEDFORWARD), "state_source": ("choice", STATE_SOURCES),
             "riccati_policy": ("choice", RICCATI_POLICIES), "warm_start": "bool",
             "offset_free": "bool", "mass_estimate": ("choice", MASS_ESTIMATES)},
    "filter": {"theta_bar": "nonneg", "q_accel": "pos", "substeps": "int",
               "P0_diag": ("vec", 6), "P0": ("mat", 6, 6), "W": ("mat", 6, 6),
               "Qf": ("mat", 6, 6), "Rf": ("mat", 3, 3)},
    "disturbance": {"q_x": "pos", "q_y": "pos", "P0_x": "pos", "P0_y": "pos",
                    "q_x_rest": "nonneg", "motion_speed": "pos", "motion_rate": "pos"},
    "noise": {"meas_std": ("vec", 3)},
    "sweep": {"scenario": "str", "delta_percent": "numlist", "payload_percent": "numlist",
              "link_percent": "numlist"},
    "transfer": {"enabled": "bool", "T": "pos"},
    "cables": {"x_a": "number", "y_a": "number", "x_b": "number", "y_b": "number",
               "T_min": "nonneg", "T_max": "pos", "drum_radius": "pos", "I_a": "nonneg",
               "I_b": "nonneg"},
}


@dataclass(frozen=True)
class SimConfig:
    """Everything a ``python -m crane_ctrl.sim`` run needs, validated.

    Attributes
    ----------
    params : Params (controller's nominal model)
    tuning : Tuning
    loop : LoopConfig
    filter_settings : hkf.FilterSettings or None (None if hkf is unavailable)
    disturbance_settings : offsetfree.DisturbanceSettings or None (offset-free tracking)
    geom : cables.CableGeometry or None (None if cables is unavailable)
    seed : int
    sweep_scenario : str (a scenario name or "all")
    sweep_deltas : tuple of float (percent, cart mass M)
    sweep_payload, sweep_link : tuple of float (percent, payload mass m / link length L3)
    transfer_enabled : bool;  transfer_T : float (s)
    sources : tuple of str (the files read, in order)
    raw : dict (the merged, validated TOML values)
    """

    params: Params
    tuning: Tuning
    loop: LoopConfig
    filter_settings: object
    geom: object
    seed: int
    sweep_scenario: str
    sweep_deltas: tuple
    transfer_enabled: bool
    transfer_T: float
    sources: tuple
    raw: dict
    sweep_payload: tuple = ()
    sweep_link: tuple = ()
    disturbance_settings: object = None


def _fail(source, key, msg):
    raise ConfigError(f"{source}: {key}: {msg}")


def _number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(float(value))


def _check_value(kind, value, key, source):
    """Validate one value against its schema kind; return the normalised value."""
    if kind in ("pos", "nonneg", "number"):
        if not _number(value):
            _fail(source, key, f"must be a finite number; got {value!r}")
        if kind == "pos" and not value > 0:
            _fail(source, key, f"must be > 0; got {value!r}")
        if kind == "nonneg" and value < 0:
            _fail(source, key, f"must be >= 0; got {value!r}")
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            _fail(source, key, f"must be an integer >= 1; got {value!r}")
        return value
    if kind == "seed":
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            _fail(source, key, f"must be an integer >= 0; got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            _fail(source, key, f"must be true or false; got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str) or not value:
            _fail(source, key, f"must be a non-empty string; got {value!r}")
        return value
    if kind == "numlist":
        if not isinstance(value, list) or not value or not all(_number(v) for v in value):
            _fail(source, key, f"must be a non-empty list of numbers; got {value!r}")
        return [float(v) for v in value]
    tag = kind[0]
    if tag == "choice":
        if value not in kind[1]:
            _fail(source, key, f"must be one of {list(kind[1])}; got {value!r}")
        return value
    if tag == "vec":
        n = kind[1]
        if not isinstance(value, list) or len(value) != n or not all(_number(v) for v in value):
            _fail(source, key, f"must be a list of {n} finite numbers; got {value!r}")
        return [float(v) for v in value]
    if tag == "mat":
        rows, cols = kind[1], kind[2]
        ok = isinstance(value, list) and len(value) == rows and all(
            isinstance(r, list) and r and all(_number(v) for v in r) for r in value)
        if ok:
            widths = {len(r) for r in value}
            ok = len(widths) == 1 and (cols is None or widths == {cols})
        if not ok:
            shape = f"{rows} x {cols}" if cols else f"{rows} x k"
            _fail(source, key, f"must be a {shape} list of rows of finite numbers; got {value!r}")
        return [[float(v) for v in r] for r in value]
    raise AssertionError(f"unknown schema kind {kind!r}")  # programming error, not input


def _unknown(key, valid, where, source):
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ConfigError(f"{source}: unknown key {where}{key!r}{hint}; "
                      f"valid keys{' in [' + where.rstrip('.') + ']' if where else ''}: "
                      f"{', '.join(sorted(valid))}")


def validate(data: dict, source: str) -> dict:
    """Check a parsed TOML document against ``SCHEMA``; return {section: {key: value}}.

    Raises ConfigError naming the file and the dotted key for an unknown key,
    a wrong type, or an invalid value.
    """
    out = {sec: {} for sec in SCHEMA}
    sections = [s for s in SCHEMA if s]
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in SCHEMA or not key:
                _unknown(key, sections + list(SCHEMA[""]), "", source)
            for sub, v in value.items():
                if sub not in SCHEMA[key]:
                    _unknown(sub, list(SCHEMA[key]), f"{key}.", source)
                out[key][sub] = _check_value(SCHEMA[key][sub], v, f"{key}.{sub}", source)
        else:
            if key not in SCHEMA[""]:
                _unknown(key, sections + list(SCHEMA[""]), "", source)
            out[""][key] = _check_value(SCHEMA[""][key], value, key, source)
    for sec, both in (("tuning", ("Q", "Q_diag")), ("filter", ("P0", "P0_diag"))):
        if all(k in out[sec] for k in both):
            raise ConfigError(f"{source}: [{sec}] gives both {both[0]!r} and {both[1]!r}; "
                              "give one")
    return out


def _read(path: Path, source: str) -> dict:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read config file {source}: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None


def default_values() -> dict:
    """The validated defaults of ``crane_ctrl/data/default.toml``."""
    text = resources.files("crane_ctrl").joinpath("data/default.toml").read_text()
    return validate(tomllib.loads(text), DEFAULT_SOURCE)


def load(path=None) -> SimConfig:
    """Defaults overlaid with the TOML file ``path`` (if given), as a :class:`SimConfig`.

    Raises
    ------
    ConfigError
        Naming the file and the key, for an unreadable file, invalid TOML, an
        unknown key, a wrong type, or a value the constructors reject.
    """
    merged = default_values()
    sources = [DEFAULT_SOURCE]
    if path is not None:
        source = str(path)
        user = validate(_read(Path(path), source), source)
        # A full matrix given by the user replaces the default's diagonal form.
        if "Q" in user["tuning"]:
            merged["tuning"].pop("Q_diag", None)
        if "P0" in user["filter"]:
            merged["filter"].pop("P0_diag", None)
        for sec, values in user.items():
            merged[sec].update(values)
        sources.append(source)
    return build(merged, sources[-1], tuple(sources))


def build(values: dict, source: str, sources: tuple = ()) -> SimConfig:
    """Construct the runtime objects from validated values (errors name ``source``)."""
    def make(what, fn):
        try:
            return fn()
        except ValueError as exc:
            raise ConfigError(f"{source}: [{what}]: {exc}") from None

    cr, tu, lo, fi = values["crane"], values["tuning"], values["loop"], values["filter"]
    params = make("crane", lambda: Params(**cr))
    Q = np.array(tu["Q"]) if "Q" in tu else np.diag(tu["Q_diag"])
    tuning = make("tuning", lambda: Tuning(Q=Q, r=tu["r"], rho=tu["rho"],
                                           L=np.array(tu["L"]) if "L" in tu else np.eye(6)))
    loop = make("loop", lambda: LoopConfig(**lo))
    try:
        from .hkf import FilterSettings
    except ImportError:
        filter_settings = None
    else:
        kw = {k: fi[k] for k in ("theta_bar", "q_accel", "substeps") if k in fi}
        for k in ("W", "Qf", "Rf", "P0"):
            if k in fi:
                kw[k] = np.array(fi[k])
        if "P0_diag" in fi:
            kw["P0"] = np.diag(fi["P0_diag"])
        kw["meas_noise_std"] = np.array(values["noise"]["meas_std"])
        filter_settings = make("filter", lambda: FilterSettings(**kw))
    try:
        from .offsetfree import DisturbanceSettings
    except ImportError:
        disturbance_settings = None
    else:
        di = values["disturbance"]
        dkw = {k: di[k] for k in ("motion_speed", "motion_rate") if k in di}
        if "q_x" in di or "q_y" in di:
            dkw["q_d"] = (di.get("q_x", 2.0), di.get("q_y", 2.0))
        if "P0_x" in di or "P0_y" in di:
            dkw["P0_d"] = (di.get("P0_x", 0.01), di.get("P0_y", 25.0))
        if "q_x_rest" in di:  # 0: no motion schedule (q_x always)
            dkw["q_x_rest"] = di["q_x_rest"] if di["q_x_rest"] > 0 else None
        disturbance_settings = make("disturbance", lambda: DisturbanceSettings(**dkw))
    try:
        from .cables import CableGeometry
    except ImportError:
        geom = None
    else:
        geom = make("cables", lambda: CableGeometry(**values["cables"]))
    sw, tr = values["sweep"], values["transfer"]
    return SimConfig(params=params, tuning=tuning, loop=loop, filter_settings=filter_settings,
                     geom=geom, seed=values[""]["seed"], sweep_scenario=sw["scenario"],
                     sweep_deltas=tuple(sw["delta_percent"]), transfer_enabled=tr["enabled"],
                     transfer_T=tr["T"], sources=sources, raw=values,
                     sweep_payload=tuple(sw.get("payload_percent", ())),
                     sweep_link=tuple(sw.get("link_percent", ())),
                     disturbance_settings=disturbance_settings)
