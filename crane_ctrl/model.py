"""The generated crane model, loaded once: Params, xdot, linearize and friends.

State ``x = [x_R, xdot_R, y_R, ydot_R, theta, thetadot]`` (y up), input
``u = [F1, F2]``, parameters ``p = [M, m, L3, g]``.
"""

import json
import math
from dataclasses import astuple, dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from .errors import GeneratedModelError

FUNCTION_NAMES = ("xdot", "f", "g", "linearize", "mass_matrix", "energy",
                  "flat_state", "flat_input", "rk4_step")
NX, NU, NP = 6, 2, 4


@dataclass(frozen=True)
class Params:
    """Crane parameters: cart mass M (kg), payload mass m (kg), link L3 (m), g (m/s^2).

    The paper's nominal crane is the default (M = 1, m = 1, L3 = 0.5, g = 10).
    """

    M: float = 1.0
    m: float = 1.0
    L3: float = 0.5
    g: float = 10.0

    def __post_init__(self):
        for name in ("M", "m", "L3", "g"):
            value = getattr(self, name)
            try:
                ok = math.isfinite(float(value)) and float(value) > 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"Params.{name} must be a finite positive number; got {value!r}")
            object.__setattr__(self, name, float(value))

    def vector(self) -> np.ndarray:
        """p = [M, m, L3, g] as a float array."""
        return np.array(astuple(self), dtype=float)

    def replace(self, **changes) -> "Params":
        values = dict(zip(("M", "m", "L3", "g"), astuple(self)))
        values.update(changes)
        return Params(**values)


def generated_dir() -> Path:
    """The folder holding the generated artifacts.

    From a source checkout it is ``generated/`` beside the package; from an
    installed wheel it is the package data ``crane_ctrl/_generated``.
    """
    source_tree = Path(__file__).resolve().parent.parent / "generated"
    if (source_tree / "MANIFEST.json").exists():
        return source_tree
    try:
        installed = Path(str(resources.files("crane_ctrl._generated")))
    except ModuleNotFoundError:
        installed = None
    if installed is not None and (installed / "MANIFEST.json").exists():
        return installed
    raise GeneratedModelError(
        f"generated model not found (looked in {source_tree} and crane_ctrl/_generated); "
        "run `make derive`"
    )


@lru_cache(maxsize=1)
def manifest() -> dict:
    return json.loads((generated_dir() / "MANIFEST.json").read_text())


@lru_cache(maxsize=None)
def function(name: str) -> ca.Function:
    """The generated CasADi Function ``name`` (loaded once)."""
    if name not in FUNCTION_NAMES:
        raise ValueError(f"unknown generated function {name!r}; expected one of {FUNCTION_NAMES}")
    path = generated_dir() / "casadi" / f"{name}.casadi"
    try:
        return ca.Function.load(str(path))
    except RuntimeError as exc:
        made_with = manifest().get("versions", {}).get("casadi", "unknown")
        raise GeneratedModelError(
            f"cannot load {path.name}: generated with casadi {made_with}, installed casadi "
            f"{ca.__version__} ({str(exc).splitlines()[0] if str(exc) else 'load failed'})"
        ) from None


def as_vector(value, n, name) -> np.ndarray:
    """Validate a finite 1-D float vector of length n, naming it in errors."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    return arr


def _p(params) -> np.ndarray:
    if isinstance(params, Params):
        return params.vector()
    return as_vector(params, NP, "params")


def xdot(x, u, params: Params) -> np.ndarray:
    """Right-hand side of the nonlinear model, (6,)."""
    out = function("xdot")(as_vector(x, NX, "x"), as_vector(u, NU, "u"), _p(params))
    return np.asarray(out, dtype=float).reshape(NX)


def linearize(x, u, params: Params):
    """Jacobians at (x, u): A = d(f + g u)/dx (6, 6) and B = g(x) (6, 2) (Eqs 33-34)."""
    A, B = function("linearize")(as_vector(x, NX, "x"), as_vector(u, NU, "u"), _p(params))
    return np.asarray(A, dtype=float), np.asarray(B, dtype=float)


def drift(x, params: Params) -> np.ndarray:
    """f(x), (6,)."""
    return np.asarray(function("f")(as_vector(x, NX, "x"), _p(params))).reshape(NX)


def input_matrix(x, params: Params) -> np.ndarray:
    """g(x), (6, 2)."""
    return np.asarray(function("g")(as_vector(x, NX, "x"), _p(params)), dtype=float)


def mass_matrix(x, params: Params) -> np.ndarray:
    """M(q), (3, 3)."""
    return np.asarray(function("mass_matrix")(as_vector(x, NX, "x"), _p(params)), dtype=float)


def energy(x, params: Params) -> float:
    """Total energy K + P (J)."""
    return float(function("energy")(as_vector(x, NX, "x"), _p(params)))


def holding_input(x, params: Params) -> np.ndarray:
    """Input that holds the cart at rest: u = [0, (M + m) g] (for any theta at rest
    the payload swings, so this is the equilibrium input at theta = 0)."""
    p = params if isinstance(params, Params) else Params(*_p(params))
    return np.array([0.0, (p.M + p.m) * p.g])


def flat_state(Y, params: Params) -> np.ndarray:
    """State from the flat-output jet Y (2, 5): rows x_p, y_p (payload), columns
    derivative orders 0..4 (orders up to 3 are used)."""
    Y = np.asarray(Y, dtype=float)
    if Y.shape != (2, 5):
        raise ValueError(f"Y must have shape (2, 5); got {Y.shape}")
    return np.asarray(function("flat_state")(Y, _p(params))).reshape(NX)


def flat_input(Y, params: Params) -> np.ndarray:
    """Input from the flat-output jet Y (2, 5)."""
    Y = np.asarray(Y, dtype=float)
    if Y.shape != (2, 5):
        raise ValueError(f"Y must have shape (2, 5); got {Y.shape}")
    return np.asarray(function("flat_input")(Y, _p(params))).reshape(NU)
