"""The built-in scenarios (crane_ctrl/data/scenarios.toml) and their loader."""

import tomllib
from dataclasses import dataclass
from importlib import resources

import numpy as np

from .errors import ConfigError
from .settings import did_you_mean

SCENARIO_KEYS = {"description", "start", "target", "theta0"}


@dataclass(frozen=True)
class Scenario:
    """A setpoint step: from rest at ``start`` (x_R, y_R) to ``target`` at t = 0."""

    name: str
    description: str
    start: tuple
    target: tuple
    theta0: float = 0.0

    def x0(self) -> np.ndarray:
        """True initial state: at rest at start, payload at angle theta0."""
        return np.array([self.start[0], 0.0, self.start[1], 0.0, self.theta0, 0.0])

    def x_target(self) -> np.ndarray:
        """Rest at the target: [x_R, 0, y_R, 0, 0, 0]."""
        return np.array([self.target[0], 0.0, self.target[1], 0.0, 0.0, 0.0])


def _point(value, key, name, source):
    arr = np.asarray(value, dtype=float) if isinstance(value, list) else None
    if arr is None or arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{source}: scenario {name!r}: {key} must be [x_R, y_R] in m; "
                          f"got {value!r}")
    return (float(arr[0]), float(arr[1]))


def parse_scenarios(data: dict, source: str) -> dict:
    """name -> Scenario from a parsed scenarios TOML; ConfigError naming the entry."""
    out = {}
    for name, entry in data.items():
        if not isinstance(entry, dict):
            raise ConfigError(f"{source}: scenario {name!r} must be a table")
        unknown = sorted(set(entry) - SCENARIO_KEYS)
        if unknown:
            raise ConfigError(f"{source}: scenario {name!r}: unknown key {unknown[0]!r}; "
                              f"expected {sorted(SCENARIO_KEYS)}")
        for key in ("start", "target"):
            if key not in entry:
                raise ConfigError(f"{source}: scenario {name!r}: missing key {key!r}")
        theta0 = entry.get("theta0", 0.0)
        if not isinstance(theta0, (int, float)) or not abs(theta0) < np.pi / 2:
            raise ConfigError(f"{source}: scenario {name!r}: theta0 must be a number in "
                              f"(-pi/2, pi/2) rad; got {theta0!r}")
        out[name] = Scenario(name=name, description=str(entry.get("description", "")),
                             start=_point(entry["start"], "start", name, source),
                             target=_point(entry["target"], "target", name, source),
                             theta0=float(theta0))
    return out


def builtin_scenarios() -> dict:
    """name -> Scenario, in file order."""
    text = resources.files("crane_ctrl").joinpath("data/scenarios.toml").read_text()
    return parse_scenarios(tomllib.loads(text), "crane_ctrl/data/scenarios.toml")


def get(names=None) -> list:
    """Scenarios by name (all if None); unknown names list the valid ones."""
    table = builtin_scenarios()
    if not names:
        return list(table.values())
    missing = [n for n in names if n not in table]
    if missing:
        raise ConfigError(f"unknown scenario {missing[0]!r}{did_you_mean(missing[0], table)}; "
                          f"valid: {', '.join(table)}")
    return [table[n] for n in names]
