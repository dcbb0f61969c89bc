"""A defined settling metric for any run (issue #20).

``settling_time``: the first sample time after which the cart position stays
within ``±pos_tol`` (1 cm) of the target on both axes and the swing within
``±theta_tol`` (0.01 rad) until the end of the record; NaN if the last sample
is outside. No band is relative to the run's own peak error and none has a
floor: the same rule applies to every controller and every reference.

``payload_settling_time``: the same for the payload (hook) position, ``(x_R +
L3 sin(theta), y_R - L3 cos(theta))`` within ``±tol`` (50 mm) on both axes: the
port-crane acceptance figure "sway within ±50 mm within 5 s".

:func:`settling` applies both to anything with ``t``, ``x`` and ``x_d``
(a ``loop.RunResult``), the target being the last reference state.
The older 2 %-of-peak bands with floors (``loop.convergence_times``) stay a
named alternative.
"""

from __future__ import annotations

import numpy as np

from .model import NX

POS_TOL = 0.01  # m
THETA_TOL = 0.01  # rad
PORT_TOL = 0.05  # m, payload position
PORT_WITHIN = 5.0  # s after the move starts


def _series(t, x):
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.ndim != 1 or t.size == 0 or x.shape != (t.size, NX):
        raise ValueError(f"need t (N,) and x (N, {NX}) with N >= 1; got t {t.shape}, "
                         f"x {x.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
        raise ValueError("t and x must be finite")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    return t, x


def _target(target):
    tg = np.asarray(target, dtype=float)
    if tg.shape == (NX,):
        tg = tg[[0, 2]]
    if tg.shape != (2,) or not np.all(np.isfinite(tg)):
        raise ValueError(f"target must be (x_R, y_R) or a state (6,); got shape {tg.shape}")
    return tg


def _last_entry(t, outside) -> float:
    if not outside.any():
        return float(t[0])
    k = int(np.flatnonzero(outside)[-1])
    return float("nan") if k == t.size - 1 else float(t[k + 1])


def settling_time(t, x, target, *, pos_tol: float = POS_TOL,
                  theta_tol: float = THETA_TOL) -> float:
    """Time after which |x_R - x_T|, |y_R - y_T| <= pos_tol and |theta| <= theta_tol hold.

    Parameters
    ----------
    t : (N,) array_like, increasing sample times (s)
    x : (N, 6) array_like, states
    target : (2,) cart rest position or (6,) target state (its x_R, y_R are used)
    pos_tol : float, m;  theta_tol : float, rad

    Returns
    -------
    float
        The first sample time from which every later sample is inside (``t[0]`` if
        all are), NaN if the last sample is outside (not settled within the record).
    """
    t, x = _series(t, x)
    tg = _target(target)
    outside = ((np.abs(x[:, 0] - tg[0]) > pos_tol) | (np.abs(x[:, 2] - tg[1]) > pos_tol)
               | (np.abs(x[:, 4]) > theta_tol))
    return _last_entry(t, outside)


def payload_settling_time(t, x, target, L3: float, *, tol: float = PORT_TOL) -> float:
    """Time after which the payload stays within ``±tol`` of its rest position under the target.

    Parameters as :func:`settling_time`; ``L3`` (m) the link length of the crane.
    """
    t, x = _series(t, x)
    tg = _target(target)
    if not (np.isfinite(L3) and L3 > 0):
        raise ValueError(f"L3 must be a finite positive length; got {L3!r}")
    xp = x[:, 0] + L3 * np.sin(x[:, 4])
    yp = x[:, 2] - L3 * np.cos(x[:, 4])
    outside = (np.abs(xp - tg[0]) > tol) | (np.abs(yp - (tg[1] - L3)) > tol)
    return _last_entry(t, outside)


def settling(run, *, L3: float, target=None, t_move: float | None = None) -> dict:
    """Both metrics for a RunResult-like object (``t``, ``x``, ``x_d`` attributes).

    Parameters
    ----------
    run : object with ``t`` (N,), ``x`` (N, 6) and ``x_d`` (N, 6)
    L3 : float, link length (m) for the payload position
    target : optional (2,) or (6,); default ``run.x_d[-1]`` (the final reference)
    t_move : optional start time of the move (s); default ``run.t[0]``

    Returns
    -------
    dict
        ``settling_time`` (s, ±1 cm / ±0.01 rad), ``payload_settling_time`` (s,
        ±50 mm), ``port_acceptance`` (bool: payload settled within 5 s of the start).
    """
    target = np.asarray(run.x_d, dtype=float)[-1] if target is None else target
    t = np.asarray(run.t, dtype=float)
    t_move = float(t[0]) if t_move is None else float(t_move)
    ts = settling_time(t, run.x, target)
    tp = payload_settling_time(t, run.x, target, L3)
    return {"settling_time": ts, "payload_settling_time": tp,
            "port_acceptance": bool(np.isfinite(tp) and tp - t_move <= PORT_WITHIN)}
