import shutil

import numpy as np
import pytest

from crane_ctrl.model import Params

SEED = 20261213


@pytest.fixture
def rng():
    return np.random.default_rng(SEED)


@pytest.fixture
def params():
    return Params()


def random_states(rng, n, *, swing=0.8):
    """States spread over the working region: positions in m, angles in rad."""
    lo = np.array([-1.5, -2.0, -0.5, -2.0, -swing, -3.0])
    hi = np.array([1.5, 2.0, 2.5, 2.0, swing, 3.0])
    return lo + (hi - lo) * rng.random((n, 6))


def random_params(rng):
    return Params(M=rng.uniform(0.5, 3), m=rng.uniform(0.2, 2), L3=rng.uniform(0.2, 1.5),
                  g=rng.uniform(9, 10.5))


needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
