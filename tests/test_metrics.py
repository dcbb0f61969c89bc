"""The one definition of convergence and of the tension counts (metrics.settled,
metrics.tension_counts), against hand-built series and per-sample tensions."""

import numpy as np
import pytest

from crane_ctrl import cables, metrics


def _series(enter_at, n=301, Ts=0.01):
    """x_R decays from 0.5 m to the target 0 and enters the 1 cm band at ``enter_at`` s."""
    t = np.arange(n) * Ts
    x = np.zeros((n, 6))
    x[:, 0] = np.where(t < enter_at, 0.5, 0.005)
    return t, x


def test_settled_is_the_settling_time_with_a_window():
    t, x = _series(1.0)
    ts, ok = metrics.settled(t, x, np.zeros(6))
    assert ts == pytest.approx(1.0) and ok
    # enters 0.2 s before the end: settled by the metric, not shown to stay there
    t, x = _series(t[-1] - 0.2)
    ts, ok = metrics.settled(t, x, np.zeros(6))
    assert ts == pytest.approx(t[-1] - 0.2) and not ok
    # a swing of 0.02 rad at the last sample: not settled at all
    x[-1, 4] = 0.02
    ts, ok = metrics.settled(t, x, np.zeros(6))
    assert np.isnan(ts) and not ok


def test_tension_counts_count_samples_not_cables():
    geom = cables.CableGeometry()
    rng = np.random.default_rng(3)
    n = 200
    x = np.zeros((n, 6))
    x[:, 0] = rng.uniform(-1, 1, n)
    x[:, 2] = rng.uniform(0.5, 2.0, n)
    u = np.column_stack([rng.uniform(-30, 30, n), rng.uniform(-20, 150, n)])
    c = metrics.tension_counts(x, u, geom)
    slack = over = both = 0
    for k in range(n):
        T = cables.tensions(x[k, 0], x[k, 2], u[k], geom)
        s, o = min(T) < geom.T_min, max(T) > geom.T_max
        slack, over, both = slack + s, over + o, both + (s or o)
    assert (c["slack_samples"], c["over_limit_samples"], c["tension_violations"]) == \
        (slack, over, both)
    assert 0 < slack < n and 0 < over < n  # the case exercises both limits
