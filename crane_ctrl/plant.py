"""The simulated nonlinear plant: the generated model, zero-order hold on u.

One sample of length Ts is `substeps` classical RK4 steps of the generated
`rk4_step` (composed once into a single CasADi function, so one call per
sample). Its error against a tight-tolerance integrator is checked in
tests/test_plant.py.
"""

import casadi as ca
import numpy as np

from . import model
from .errors import DivergenceError  # noqa: F401  (re-exported: its old home)
from .model import NU, NX, Params, as_vector


def sample_function(Ts: float, substeps: int) -> ca.Function:
    """CasADi Function (x, u, p) -> x after Ts with u held, `substeps` RK4 steps."""
    if not (np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a finite positive number; got {Ts!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer; got {substeps!r}")
    rk4 = model.function("rk4_step")
    x, u, p = ca.MX.sym("x", NX), ca.MX.sym("u", NU), ca.MX.sym("p", 4)
    xk = x
    h = Ts / substeps
    for _ in range(int(substeps)):
        xk = rk4(xk, u, p, h)
    return ca.Function("plant_sample", [x, u, p], [xk], ["x", "u", "p"], ["x_next"])


class Plant:
    """The true crane: its own parameters (may differ from the controller's model)."""

    def __init__(self, params: Params, *, Ts: float = 0.01, substeps: int = 10):
        self.params = params
        self.Ts = float(Ts)
        self.substeps = int(substeps)
        self._p = params.vector()
        self._step = sample_function(self.Ts, self.substeps)

    def step(self, x, u) -> np.ndarray:
        """State after one sample with u held (zero-order hold)."""
        x = as_vector(x, NX, "x")
        u = as_vector(u, NU, "u")
        x_next = np.asarray(self._step(x, u, self._p), dtype=float).reshape(NX)
        if not np.all(np.isfinite(x_next)):
            raise DivergenceError(f"plant state became non-finite from x={x.tolist()}, "
                                  f"u={u.tolist()}")
        return x_next
