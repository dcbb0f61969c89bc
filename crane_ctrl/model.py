"""The generated crane model, loaded once: Params, xdot, linearize and friends.

State ``x = [x_R, xdot_R, y_R, ydot_R, theta, thetadot]`` (y up), input
``u = [F1, F2]``, parameters ``p = [M, m, L3, g]``.
"""

import hashlib
import json
import math
from dataclasses import astuple, dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from .checks import real_array, real_number
from .errors import GeneratedModelError, InputError

FUNCTION_NAMES = ("xdot", "f", "g", "linearize", "mass_matrix", "energy",
                  "flat_state", "flat_input", "rk4_step")
NX, NU, NP = 6, 2, 4


@dataclass(frozen=True)
class Params:
    """Crane parameters: cart mass M (kg), payload mass m (kg), link L3 (m), g (m/s^2).

    The paper's nominal crane is the default (M = 1, m = 1, L3 = 0.5, g = 10).

    Raises
    ------
    InputError
        A field that is not a finite real number > 0 (bool, complex and strings
        are refused, not converted).
    """

    M: float = 1.0
    m: float = 1.0
    L3: float = 0.5
    g: float = 10.0

    def __post_init__(self):
        for name in ("M", "m", "L3", "g"):
            value = getattr(self, name)
            v = real_number(value, f"Params.{name}")  # refuses bool, complex, str
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"Params.{name} must be a finite positive number; "
                                 f"got {v!r}")
            object.__setattr__(self, name, v)

    def vector(self) -> np.ndarray:
        """p = [M, m, L3, g] as a float array."""
        return np.array(astuple(self), dtype=float)

    def replace(self, **changes) -> "Params":
        values = dict(zip(("M", "m", "L3", "g"), astuple(self)))
        values.update(changes)
        return Params(**values)


def generated_dir() -> Path:
    """The folder holding the generated artifacts.

    In a source checkout (the package folder sits beside ``pyproject.toml``) it
    is ``generated/`` of that checkout, and nothing else; in an installed wheel it
    is the package data ``crane_ctrl/_generated``. There is no fallback from one
    to the other: a checkout whose ``generated/`` is broken must not silently run
    another tree's model.
    """
    package = Path(__file__).resolve().parent
    if (package.parent / "pyproject.toml").exists() and (package.parent / "derive").is_dir():
        return package.parent / "generated"
    return package / "_generated"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def verify_generated(folder: Path) -> dict:
    """Check ``folder`` against its MANIFEST.json and return the manifest.

    Every file the manifest lists must exist with its recorded sha256, and the
    installed CasADi must be the version that serialized the ``.casadi`` files.
    Raises GeneratedModelError (one line naming the file and what to do) on a
    missing or unreadable manifest, a missing or changed file, or another CasADi.
    """
    folder = Path(folder)
    fix = "run `make derive` in a source checkout, or reinstall crane-hinf"
    man_path = folder / "MANIFEST.json"
    try:
        man = json.loads(man_path.read_text(encoding="utf-8"))
        files, versions = man["files"], man["versions"]
    except FileNotFoundError:
        raise GeneratedModelError(f"generated model not found: {man_path} is missing; "
                                  f"{fix}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise GeneratedModelError(f"{man_path} is corrupt ({type(exc).__name__}: "
                                  f"{str(exc).splitlines()[0] if str(exc) else ''}); "
                                  f"{fix}") from None
    for name in sorted(files):
        path = folder / name
        if not path.is_file():
            raise GeneratedModelError(f"generated file {path} is missing; {fix}")
        if _sha256(path) != files[name]:
            raise GeneratedModelError(f"generated file {path} differs from MANIFEST.json "
                                      f"(sha256 mismatch: edited or corrupt); {fix}")
    made_with = versions.get("casadi")
    if made_with != ca.__version__:
        raise GeneratedModelError(
            f"{folder / 'casadi'} was serialized by casadi {made_with} and casadi "
            f"{ca.__version__} is installed; install casadi=={made_with} "
            f"(pip install 'casadi=={made_with}') or run `make derive`")
    return man


@lru_cache(maxsize=1)
def manifest() -> dict:
    """MANIFEST.json of the generated model, verified once per process
    (``verify_generated``)."""
    return verify_generated(generated_dir())


@lru_cache(maxsize=None)
def function(name: str) -> ca.Function:
    """The generated CasADi Function ``name`` (loaded once, after the files are verified)."""
    if name not in FUNCTION_NAMES:
        raise ValueError(f"unknown generated function {name!r}; expected one of {FUNCTION_NAMES}")
    spec = manifest()["functions"].get(name)
    path = generated_dir() / "casadi" / f"{name}.casadi"
    try:
        fn = ca.Function.load(str(path))
    except RuntimeError as exc:
        made_with = manifest()["versions"].get("casadi", "unknown")
        raise GeneratedModelError(
            f"cannot load {path}: generated with casadi {made_with}, installed casadi "
            f"{ca.__version__} ({str(exc).splitlines()[0] if str(exc) else 'load failed'})"
        ) from None
    if spec is not None:
        got = {"inputs": fn.name_in(), "outputs": fn.name_out(),
               "input_shapes": [list(fn.size_in(i)) for i in range(fn.n_in())],
               "output_shapes": [list(fn.size_out(i)) for i in range(fn.n_out())]}
        want = {k: spec.get(k) for k in got}
        if any(want[k] is not None and want[k] != got[k] for k in got):
            raise GeneratedModelError(f"{path} has signature {got}, MANIFEST.json records "
                                      f"{want}; run `make derive` or reinstall crane-hinf")
    return fn


def bind_buffer(function: ca.Function, inputs, outputs):
    """Bind a CasADi Function to preallocated float arrays (zero-copy FunctionBuffer).

    Returns ``(buffer, trigger)``: calling ``trigger()`` evaluates ``function`` on the
    current contents of ``inputs`` into ``outputs``; keep ``buffer`` alive meanwhile.
    """
    buf, trigger = function.buffer()
    for i, arr in enumerate(inputs):
        buf.set_arg(i, memoryview(arr))
    for i, arr in enumerate(outputs):
        buf.set_res(i, memoryview(arr))
    return buf, trigger


def casadi_finite(v):
    """1 where the CasADi scalar expression v is finite, else 0 (NaN compares false): the
    finiteness test inside the fused graphs of crane_ctrl.fast and crane_ctrl.hkf."""
    return ca.fabs(v) <= float(np.finfo(float).max)


def split_views(flat, sizes) -> list:
    """Consecutive views of the 1-D array ``flat`` with the given sizes (the buffers of
    one :func:`bind_buffer` call carved out of one array: one copy in or out)."""
    out, i = [], 0
    for n in sizes:
        out.append(flat[i:i + n])
        i += n
    return out


def as_vector(value, n, name) -> np.ndarray:
    """Validate a finite real 1-D float vector of length n, naming it in errors
    (InputError; complex or boolean entries refused, see `checks.real_array`)."""
    arr = real_array(value, name)
    if arr.shape != (n,):
        raise InputError(f"{name} must have shape ({n},); got {arr.shape}")
    if not np.isfinite(arr).all():  # the method: np.all's dispatch costs ~1.3 us more
        raise InputError(f"{name} must be finite; got {arr.tolist()}")
    return arr


def _p(params) -> np.ndarray:
    """p = [M, m, L3, g] from Params or a raw vector, validated like Params
    (each entry finite and positive: M = 0 or L3 = 0 would make M(q) singular)."""
    if isinstance(params, Params):
        return params.vector()
    p = as_vector(params, NP, "params")
    if not np.all(p > 0):
        bad = [f"{n} = {v!r}" for n, v in zip(("M", "m", "L3", "g"), p.tolist()) if v <= 0]
        raise ValueError(f"params = [M, m, L3, g] must all be positive; got {', '.join(bad)}")
    return p


def xdot(x, u, params: Params) -> np.ndarray:
    """Right-hand side of the nonlinear model, (6,)."""
    out = function("xdot")(as_vector(x, NX, "x"), as_vector(u, NU, "u"), _p(params))
    return np.asarray(out, dtype=float).reshape(NX)


def xdot_rows(X, U, params: Params) -> np.ndarray:
    """:func:`xdot` at every row of X (N, 6), U (N, 2) -> (N, 6), in one CasADi call on
    N columns (the same SX evaluation per column: bitwise the row-by-row result)."""
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    if X.ndim != 2 or X.shape[1] != NX or U.shape != (X.shape[0], NU):
        raise InputError(f"X must have shape (N, {NX}) and U (N, {NU}); got {X.shape}, "
                         f"{U.shape}")
    for name, arr in (("X", X), ("U", U)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{name} must be finite")
    if X.shape[0] == 0:
        return np.zeros((0, NX))
    out = function("xdot")(X.T, U.T, _p(params))
    return np.asarray(out, dtype=float).reshape((NX, X.shape[0]), order="F").T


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
