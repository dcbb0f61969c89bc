"""TOML configuration of ``python -m crane_ctrl.sim``: load, validate, build objects.

The documented defaults live in ``crane_ctrl/data/default.toml``; a user file
(``--config FILE.toml``) overrides them key by key. Every key is checked: an
unknown or mistyped key, a wrong type or an invalid value raises
:class:`~crane_ctrl.errors.ConfigError` naming the key and the file.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from .cables import CableGeometry
from .errors import ConfigError
from .experiment import min_rho_at_start, plant_of
from .hkf import FilterSettings
from .model import Params
from .offsetfree import DisturbanceSettings
from .scenarios import builtin_scenarios
from .settings import EXCLUSIVE, SCHEMA, LoopConfig, Tuning, check_value, defaults, did_you_mean

DEFAULT_SOURCE = "crane_ctrl/data/default.toml"


@dataclass(frozen=True)
class SimConfig:
    """Everything a ``python -m crane_ctrl.sim`` run needs, validated.

    Attributes
    ----------
    params : Params (controller's nominal model)
    plant : Params (the simulated crane: params with [plant] M_pct, m_pct, L3_pct applied,
        or its absolute M, m, L3)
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
    rho_factor : float or None (``tuning.rho_factor``: see :meth:`tuning_at`)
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
    plant: Params | None = None
    rho_factor: float | None = None

    def tuning_at(self, scenario, rtol: float = 1e-6) -> Tuning:
        """The tuning of a run of ``scenario``: :attr:`tuning`, with rho = rho_factor x
        min rho at the scenario's initial operating point when ``tuning.rho_factor``
        is set (:func:`~crane_ctrl.experiment.min_rho_at_start`)."""
        if self.rho_factor is None:
            return self.tuning
        rho = self.rho_factor * min_rho_at_start(scenario, self.params, self.tuning, self.loop,
                                                 rtol=rtol)
        return replace(self.tuning, rho=rho)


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
        if key in sections and not isinstance(value, dict):
            raise ConfigError(f"{source}: {key} is a section: write [{key}] with its keys "
                              f"({', '.join(sorted(SCHEMA[key]))}); got {key} = {value!r}")
        if isinstance(value, dict):
            if key not in SCHEMA or not key:
                _unknown(key, sections + list(SCHEMA[""]), "", source)
            for sub, v in value.items():
                if sub not in SCHEMA[key]:
                    _unknown(sub, list(SCHEMA[key]), f"{key}.", source)
                out[key][sub] = check_value(f"{key}.{sub}", v, source)
        else:
            if key not in SCHEMA[""]:
                _unknown(key, sections + list(SCHEMA[""]), "", source)
            out[""][key] = check_value(key, value, source)
    for a, b in EXCLUSIVE:
        (sec, ka), (_, kb) = a.split("."), b.split(".")
        if ka in out[sec] and kb in out[sec]:
            raise ConfigError(f"{source}: [{sec}] gives both {ka!r} and {kb!r}; give one")
    return out


def read_toml(path: Path, source: str) -> dict:
    """The parsed TOML file; ConfigError (one line, naming ``source``) if it cannot be
    read, is not UTF-8 or is not valid TOML."""
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{source}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                          f"offset {exc.start}); a TOML file is UTF-8") from None
    except OSError as exc:
        names = builtin_configs()
        hint = did_you_mean(Path(source).stem, names)
        raise ConfigError(f"cannot read config file {source}: {exc.strerror or exc}{hint}"
                          f" (built-in configs: {', '.join(names)})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None


def default_values() -> dict:
    """The declared defaults (``settings.SETTINGS``), validated like a file.

    ``crane_ctrl/data/default.toml`` documents the same values (tested equal).
    """
    return validate(_nested(defaults()), DEFAULT_SOURCE)


def _nested(values: dict) -> dict:
    """{section: {key: v}} with the top-level section "" as plain keys (TOML shape)."""
    out = dict(values.get("", {}))
    out.update({sec: dict(v) for sec, v in values.items() if sec})
    return out


BUILTIN_PREFIX = "builtin:"


def builtin_configs() -> list:
    """Names of the config files shipped in crane_ctrl/data (``default``, ``sweep_*``)."""
    data = resources.files("crane_ctrl").joinpath("data")
    return sorted(p.name[:-5] for p in data.iterdir()
                  if p.name.endswith(".toml") and p.name != "scenarios.toml")


def resolve(path) -> Path:
    """The file a ``--config`` value names: ``builtin:NAME`` or a bare ``NAME`` of
    :func:`builtin_configs` (from any folder), else the path itself.

    Raises ConfigError for an unknown ``builtin:`` name (with the closest one).
    """
    text = str(path)
    names = builtin_configs()
    if text.startswith(BUILTIN_PREFIX):
        name = text[len(BUILTIN_PREFIX):].removesuffix(".toml")
        if name not in names:
            raise ConfigError(f"unknown built-in config {name!r}{did_you_mean(name, names)}; "
                              f"built-in: {', '.join(names)}")
    elif Path(text).exists() or "/" in text or text.removesuffix(".toml") not in names:
        return Path(text)
    else:
        name = text.removesuffix(".toml")
    return Path(str(resources.files("crane_ctrl").joinpath("data", f"{name}.toml")))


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
        overlay(merged, validate(read_toml(resolve(path), source), source))
        sources.append(source)
    return build(merged, sources[-1], tuple(sources))


def overlay(merged: dict, user: dict) -> dict:
    """Overlay validated ``user`` values on ``merged`` (in place, returned). A key of an
    :data:`~crane_ctrl.settings.EXCLUSIVE` pair given by the user drops the other one
    below it (``Q`` replaces ``Q_diag``, ``plant.M`` replaces ``plant.M_pct`` and back),
    except that ``tuning.rho`` stays under ``tuning.rho_factor``: it is the tuning's
    nominal rho, which each run replaces by the factor x its scenario's min rho."""
    for a, b in EXCLUSIVE:
        (sec, ka), (_, kb) = a.split("."), b.split(".")
        if ka in user.get(sec, {}) and b != "tuning.rho":
            merged[sec].pop(kb, None)
        if kb in user.get(sec, {}):
            merged[sec].pop(ka, None)
    for sec, values in user.items():
        merged[sec].update(values)
    return merged


def build(values: dict, source: str, sources: tuple = ()) -> SimConfig:
    """Construct the runtime objects from validated values (errors name ``source``)."""
    def make(what, fn):
        try:
            return fn()
        except ValueError as exc:
            raise ConfigError(f"{source}: [{what}]: {exc}") from None

    cr, tu, lo, fi = values["crane"], values["tuning"], values["loop"], values["filter"]
    params = make("crane", lambda: Params(**cr))
    pl = values["plant"]
    plant = plant_of(params, {n: pl.get(f"{n}_pct", 0.0) for n in ("M", "m", "L3")})
    plant = replace(plant, **{n: pl[n] for n in ("M", "m", "L3") if n in pl})
    Q = np.array(tu["Q"]) if "Q" in tu else np.diag(tu["Q_diag"])
    tuning = make("tuning", lambda: Tuning(Q=Q, r=tu["r"], rho=tu["rho"],
                                           L=np.array(tu["L"]) if "L" in tu else np.eye(6)))
    loop = make("loop", lambda: LoopConfig(**lo))
    kw = {k: fi[k] for k in ("theta_bar", "q_accel", "substeps") if k in fi}
    for k in ("W", "Qf", "Rf", "P0"):
        if k in fi:
            kw[k] = np.array(fi[k])
    if "P0_diag" in fi:
        kw["P0"] = np.diag(fi["P0_diag"])
    kw["meas_noise_std"] = np.array(values["noise"]["meas_std"])
    filter_settings = make("filter", lambda: FilterSettings(**kw))
    di = values["disturbance"]
    # every key is present: the values are the declared defaults overlaid by the file
    dkw = dict(q_d=(di["q_x"], di["q_y"]), P0_d=(di["P0_x"], di["P0_y"]),
               q_x_rest=di["q_x_rest"] if di["q_x_rest"] > 0 else None,  # 0: no schedule
               motion_speed=di["motion_speed"], motion_rate=di["motion_rate"])
    disturbance_settings = make("disturbance", lambda: DisturbanceSettings(**dkw))
    geom = make("cables", lambda: CableGeometry(**values["cables"]))
    sw, tr = values["sweep"], values["transfer"]
    names = list(builtin_scenarios())
    if sw["scenario"] != "all" and sw["scenario"] not in names:
        raise ConfigError(f"{source}: sweep.scenario: unknown scenario {sw['scenario']!r}"
                          f"{did_you_mean(sw['scenario'], names)}; expected \"all\" or one "
                          f"of {', '.join(names)}")
    return SimConfig(params=params, tuning=tuning, loop=loop, filter_settings=filter_settings,
                     geom=geom, seed=values[""]["seed"], sweep_scenario=sw["scenario"],
                     sweep_deltas=tuple(sw["delta_percent"]), transfer_enabled=tr["enabled"],
                     transfer_T=tr["T"], sources=sources, raw=values,
                     sweep_payload=tuple(sw.get("payload_percent", ())),
                     sweep_link=tuple(sw.get("link_percent", ())),
                     disturbance_settings=disturbance_settings, plant=plant,
                     rho_factor=tu.get("rho_factor"))
