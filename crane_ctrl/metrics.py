"""The metrics of a closed-loop run: RMSE, convergence, tensions, effort, failures.

One definition of each figure, used by ``sim``, ``sweep`` and ``compare``.
"""

import numpy as np

from . import cables, settling


def rmse(result) -> np.ndarray:
    """RMSE of each state against its reference over the run (Table I)."""
    return np.sqrt(np.mean(result.error**2, axis=0))


# Absolute floors of the convergence band, per state: 1 mm, 2 cm/s, 1 mm,
# 2 cm/s, 2 mrad, 0.05 rad/s. They sit above the jitter that the default
# measurement noise (1 mm, 1 mrad) leaves in the closed loop: the largest
# steady-state |error| over the last 3 s of the default runs is 0.7 mm,
# 13 mm/s, 1.4 mrad and 29 mrad/s. A smaller floor would call noise "not converged".
BAND_FLOOR = np.array([1e-3, 2e-2, 1e-3, 2e-2, 2e-3, 5e-2])
BAND_FRACTION = 0.02


def convergence_times(t, error) -> np.ndarray:
    """Per state: the time of the last entry into the 2 % band, and nan if the
    error is still outside it at the end of the run.

    The band half-width is 2 % of the largest |error| of that state during the
    run (for a position step: 2 % of the step), floored at BAND_FLOOR (1 mm for
    positions, 2 cm/s for velocities, 2 mrad for theta, 0.05 rad/s for its
    rate), above the closed-loop jitter that measurement noise causes.
    """
    t = np.asarray(t)
    err = np.abs(np.asarray(error))
    band = np.maximum(BAND_FRACTION * err.max(axis=0), BAND_FLOOR)
    out = np.empty(err.shape[1])
    for i in range(err.shape[1]):
        outside = np.nonzero(err[:, i] > band[i])[0]
        if outside.size == 0:
            out[i] = t[0]
        elif outside[-1] == len(t) - 1:
            out[i] = np.nan
        else:
            out[i] = t[outside[-1] + 1]
    return out


# A run has converged when the defined settling metric (settling.settling_time:
# position within +-1 cm of the final reference, swing within +-0.01 rad, until
# the end) holds over at least the last CONV_WINDOW s of the record: a run that
# only enters the band on its last samples has not shown that it stays there.
CONV_WINDOW = 0.5  # s


def settled(t, x, target) -> tuple[float, bool]:
    """(settling time, converged) of a run against its final target.

    Parameters
    ----------
    t : (N,) sample times (s); x : (N, 6) states; target : (6,) or (2,) cart rest position

    Returns
    -------
    settling_time : float
        :func:`crane_ctrl.settling.settling_time` (NaN if outside at the end).
    converged : bool
        ``settling_time <= t[-1] - CONV_WINDOW``; the one convergence rule of
        ``sim``, ``sweep`` and ``compare``.
    """
    ts = settling.settling_time(t, x, target)
    return ts, bool(np.isfinite(ts) and ts <= float(np.asarray(t)[-1]) - CONV_WINDOW + 1e-9)


def tension_counts(x, u, geom) -> dict:
    """Cable-limit counts along a run: the one definition of ``sim``, ``sweep`` and ``compare``.

    Parameters
    ----------
    x : (N, 6) states; u : (N, 2) applied cart forces; geom : cables.CableGeometry

    Returns
    -------
    dict
        ``T_min_seen`` / ``T_max_seen`` (N, over both cables), ``slack_samples``
        (samples with a cable below ``T_min``), ``over_limit_samples`` (samples with
        a cable above ``T_max``) and ``tension_violations`` (samples with either).

    Raises
    ------
    WorkspaceError
        Where the cables are aligned and the tensions are undefined.
    """
    x = np.asarray(x, dtype=float)
    T = np.column_stack(cables.tensions(x[:, 0], x[:, 2], np.asarray(u, dtype=float), geom))
    slack = np.any(T < geom.T_min, axis=1)
    over = np.any(T > geom.T_max, axis=1)
    return {"T_min_seen": float(T.min()), "T_max_seen": float(T.max()),
            "slack_samples": int(slack.sum()), "over_limit_samples": int(over.sum()),
            "tension_violations": int((slack | over).sum())}
