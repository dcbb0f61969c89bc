"""python-control interop (optional extra ``control``: ``pip install crane-hinf[control]``).

The crane's linearisation (paper Eqs 33-34) as a ``control.StateSpace`` with named
states and inputs, and the H-infinity gain of Eqs 48-49 frozen at one operating
point as a closed loop that python-control's tools (``feedback``,
``step_response``, ``poles``, ``bode``...) take as they are::

    from crane_ctrl import interop
    loop = interop.frozen_hinf_loop(x_hover, u_hover, Params(), Tuning())
    resp = control.step_response(loop.tracking, T)   # x after a setpoint step

python-control is imported on first use only, so the runtime does not depend on it.
"""

from dataclasses import dataclass

import numpy as np

from . import model
from .hinf import HinfResult, solve_hinf_are
from .model import NU, NX, Params, as_vector

STATE_NAMES = ("x_R", "xdot_R", "y_R", "ydot_R", "theta", "thetadot")
INPUT_NAMES = ("F1", "F2")


def _control():
    try:
        import control
    except ImportError:
        raise ImportError("crane_ctrl.interop needs python-control: "
                          "pip install 'crane-hinf[control]' (or pip install control)") from None
    return control


def linearization(x, u, params: Params, *, name: str = "crane"):
    """The linearisation at (x, u) as a continuous-time ``control.StateSpace``.

    Parameters
    ----------
    x : (6,) array_like, the operating state;  u : (2,) array_like, the operating input (N)
    params : Params

    Returns
    -------
    control.StateSpace
        ``A`` (6, 6) = d(f + g u)/dx (Eq 33), ``B`` (6, 2) = g(x) (Eq 34), ``C = I``
        (every state is an output, named as the state), ``D = 0``; inputs F1, F2.
        The system is in deviations from (x, u).

    Raises
    ------
    ValueError
        Bad shapes or non-finite x, u (from model.linearize).
    ImportError
        python-control is not installed.
    """
    control = _control()
    A, B = model.linearize(as_vector(x, NX, "x"), as_vector(u, NU, "u"), params)
    return control.ss(A, B, np.eye(NX), np.zeros((NX, NU)), name=name,
                      states=list(STATE_NAMES), inputs=list(INPUT_NAMES),
                      outputs=list(STATE_NAMES))


@dataclass(frozen=True)
class FrozenLoop:
    """The H-infinity state feedback u = u* - K (x - x_d) frozen at one point.

    plant : control.StateSpace, the linearisation (inputs F1, F2; outputs x)
    gain : control.StateSpace, the static gain K (inputs x, outputs F1, F2)
    closed_loop : control.StateSpace, ``control.feedback(plant, gain)``:
        input the force deviation (a disturbance entering like u), output x
    tracking : control.StateSpace, input the setpoint deviation x_d (6),
        output x: ``plant * gain`` in unity negative feedback
    riccati : HinfResult of Eq 49 at that point (P, K, residual, eigenvalues)
    """

    plant: object
    gain: object
    closed_loop: object
    tracking: object
    riccati: HinfResult


def frozen_hinf_loop(x, u, params: Params, tuning) -> FrozenLoop:
    """The linearisation at (x, u) closed by the H-infinity gain K = (1/r) B'P (Eq 48)
    of the Riccati equation Eq 49 at that point, as python-control systems.

    Parameters
    ----------
    x : (6,) array_like;  u : (2,) array_like (N);  params : Params
    tuning : loop.Tuning (Q, r, rho, L)

    Returns
    -------
    FrozenLoop

    Raises
    ------
    RiccatiError
        Eq 49 has no valid solution at (x, u) for this rho.
    ImportError
        python-control is not installed.
    """
    control = _control()
    plant = linearization(x, u, params)
    res = solve_hinf_are(plant.A, plant.B, tuning.Q, r=tuning.r, rho=tuning.rho, L=tuning.L)
    gain = control.ss([], [], [], res.K, name="K", inputs=list(STATE_NAMES),
                      outputs=list(INPUT_NAMES))
    closed = control.feedback(plant, gain, sign=-1)
    tracking = control.feedback(control.series(gain, plant), np.eye(NX), sign=-1)
    return FrozenLoop(plant=plant, gain=gain, closed_loop=closed, tracking=tracking,
                      riccati=res)
