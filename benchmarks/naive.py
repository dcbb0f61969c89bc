"""The benchmark's naive baseline linearisation: SymPy ``lambdify`` of the derived Jacobians.

Outside ``crane_ctrl`` on purpose: it imports SymPy and ``derive`` (build-time tools),
which the runtime package never does.
"""

import numpy as np
import sympy as sp

from derive.lagrange import derive
from derive.symbols import P, U, X


def naive_linearizer():
    """(x, u, p) -> (A (6, 6), B (6, 2)) by SymPy lambdify to NumPy (Eqs 33-34)."""
    dm = derive()
    fA = sp.lambdify((X, U, P), dm.A, "numpy")
    fB = sp.lambdify((X, U, P), dm.B, "numpy")

    def lin(x, u, p):
        return (np.asarray(fA(x, u, p), dtype=float).reshape(6, 6),
                np.asarray(fB(x, u, p), dtype=float).reshape(6, 2))
    return lin
