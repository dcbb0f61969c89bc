"""Offset-free tracking under model error: an input-disturbance estimate (issue 12).

Why
---
With the correct model (gravity in the y equation) the input must hold the
weight. The feedforward ``u_ff = u_d`` uses the controller's nominal masses, so
on a crane whose real weight differs by ``dW = (dM + dm) g`` the proportional
law ``u = u_ff - K e`` settles where ``K[:, (0, 2)] e_pos = -[0, dW]`` (theta and
velocities 0): a vertical offset of roughly ``dW`` over the vertical gain, which
never decays (0.62-0.69 m per kg at the default tuning).

How (the method)
----------------
The filter's model is augmented with a constant input disturbance
``d = (d_x, d_y)`` (forces along x and y, N) entering like ``u``::

    xdot = f(x) + g(x) (u + d),   ddot = w_d  (random walk, intensity q_d)

and the augmented state ``z = [x, d]`` (8,) is estimated by the same
H-infinity Kalman recursion as :class:`crane_ctrl.hkf.HInfKalmanFilter`
(Eq 70; time update with the nonlinear model over Ts, Eq 71 corrected),
measuring x1, x3, x5 as before. The controller then sees the disturbance:

* ``u = (u_ff - d_hat) - K (xhat - x_d)``;
* the linearisation stays at the paper's ``(xhat, u(k-1))``, the input actually
  applied. Linearising at ``u(k-1) + d_hat`` (the support force the model
  "needs") was tried first and measured worse: during long, fast moves d_hat
  also absorbs the inertia error of a wrong mass (``-dM a``), and feeding that
  transient into the operating point made s4/s5 at +60 % cart mass track with
  1.5-1.8 m position RMSE instead of 0.2 m, with held Riccati samples.

It is implemented by handing ``u_ff - d_hat`` to the unchanged controller
``step`` (``loop.run_loop``), so the fast, reference and C backends (the C
step takes ``u_ff``) are offset-free alike.

Sign convention: ``d`` is what must be *added* to the applied force for the
nominal model to reproduce the real crane. A heavier real crane (cart mass
``M + dM``) at rest needs ``u_y = (M + dM + m) g``; the model reproduces the
rest with ``u_y + d_y = (M + m) g``, so ``d_y -> -dM g`` (``-dm g`` for a
payload-mass error), ``d_x -> 0``.

Why it is offset-free: in steady state the innovation of the filter is zero
(the random-walk ``d`` is an integrating mode driven by it), so ``xhat`` equals
the measured positions and the model with ``u + d_hat`` is at rest, i.e.
``u + d_hat = (M + m) g``. The control law gives ``u + d_hat = u_ff - K e``
with ``u_ff = (M + m) g``, hence ``K e = 0`` and (``K[:, (0, 2)]`` invertible)
``e = 0``. This needs the augmented pair to be detectable:
``rank [[A, B], [C, 0]] = 8`` at rest, which holds (B has full column rank on
the measured accelerations).

Why not integral action: on the exact model the disturbance estimate stays at
zero (up to noise), so the nominal response is the nominal controller's
unchanged, and Eq 49 keeps its 6 states and its validated solvers (the fast
fused step and the C library need no change). Integral states would enter the
Riccati problem, change the nominal response and need anti-windup.

The H-infinity inflation ``- theta_bar W`` of Eq 70 acts on the crane states
only (``W_aug = blockdiag(W, 0)``): the disturbance's loose prior (variance
``P0_d``) would otherwise violate the positivity condition at step 0. The
disturbance states are estimated in the Kalman sense.

Defaults (:class:`DisturbanceSettings`): ``q_d = 2`` N^2/s (d_hat_y noise std
0.14 N at the default measurement noise; d_hat within 5 % about 1 s after a
step, measured on s1_right with +30 % cart mass) and a prior standard deviation
of 5 N on d_y (half the nominal weight). d_x has a small prior (0.1 N) and its
intensity follows the estimated motion, from 0.02 N^2/s at rest to 2 N^2/s
while the cart or the swing moves (``DisturbanceSettings.q_at``): a mass error
pushes along x only through inertia. See README "Offset-free tracking" for the
measured convergence and the nominal-performance check.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import lapack

from . import model
from .errors import FilterError
from .hkf import (
    C_MEAS,
    EVAL_NUMPY,
    EXPM_ORDER,
    EXPM_SQUARINGS,
    NY,
    FilterSettings,
    check_measurement,
    compile_fused,
    condition_factor,
    filter_arguments,
    fused_predict,
    fused_update,
    posterior_covariance,
    propagated_covariance,
)
from .model import NP, NU, NX, Params, as_vector, bind_buffer, split_views
from .settings import MASS_ESTIMATES  # noqa: F401  (re-exported: which mass moves)

__all__ = ["DisturbanceSettings", "DisturbanceFilter", "predicted_offset",
           "augmented_jacobian", "estimated_params", "MASS_ESTIMATES"]

NZ = NX + NU  # augmented state [x (6), d (2)]
C_AUG = np.hstack([C_MEAS, np.zeros((NY, NU))])
C_AUG.setflags(write=False)


@dataclass(frozen=True)
class DisturbanceSettings:
    """Random-walk model of the input disturbance d = (d_x, d_y) (N).

    Parameters
    ----------
    q_d : float or (q_x, q_y), default 2 (stored as the pair)
        Intensity of the random walk (N^2/s) while the crane moves: per sample
        ``Q_d = diag(q) Ts``, > 0. Larger: faster estimate, more noise on d_hat (and u).
    P0_d : float or (P0_x, P0_y), default (0.01, 25) (stored as the pair)
        Prior variance (N^2), > 0: 5 N std on d_y (half the weight), 0.1 N on d_x
        (a mass error causes no horizontal force at rest).
    q_x_rest : float or None, default 0.02
        Intensity of d_x at rest (N^2/s), > 0; None: ``q_x`` always (no schedule).
    motion_speed, motion_rate : float, default 0.1 m/s, 0.5 rad/s
        Scales of the motion indicator ``s = min(1, (xdot_R / motion_speed)^2 +
        (thetadot / motion_rate)^2)`` on the corrected estimate; the intensity of d_x
        over the next sample is ``q_x_rest + (q_x - q_x_rest) s``.

    Notes
    -----
    Why the schedule: a mass error shows up along x only as an inertia force
    (``-dM xddot``, the payload's swing), which exists only while the crane moves.
    A constant ``q_x`` large enough to follow it during long moves (which the loop
    needs at +60 % cart mass) lets measurement noise move d_hat_x by ~0.15 N at rest,
    and on a purely vertical move that force pushes the cart by ~5 mm (README,
    "Offset-free tracking", measured).
    """

    q_d: float | tuple = 2.0
    P0_d: float | tuple = (0.01, 25.0)
    q_x_rest: float | None = 0.02
    motion_speed: float = 0.1
    motion_rate: float = 0.5

    def __post_init__(self):
        for name in ("q_d", "P0_d"):
            v = getattr(self, name)
            vals = list(v) if isinstance(v, (tuple, list, np.ndarray)) else [v]
            try:
                f = [float(a) for a in vals]
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a number or a pair of numbers; "
                                 f"got {v!r}") from None
            if len(f) not in (1, 2) or not all(np.isfinite(a) and a > 0 for a in f):
                raise ValueError(f"{name} must be finite and > 0 (one value or a pair "
                                 f"(x, y)); got {v!r}")
            # stored as the pair (x, y): one value means both components
            object.__setattr__(self, name, (f[0], f[0]) if len(f) == 1 else (f[0], f[1]))
        for name in ("q_x_rest", "motion_speed", "motion_rate"):
            v = getattr(self, name)
            if v is None and name == "q_x_rest":
                continue
            try:
                f = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a number; got {v!r}") from None
            if not (np.isfinite(f) and f > 0):
                raise ValueError(f"{name} must be finite and > 0; got {v!r}")
            object.__setattr__(self, name, f)

    def q_at(self, x_hat) -> np.ndarray:
        """Intensities (q_x, q_y) for the next sample from the corrected estimate x_hat."""
        q = self.q
        if self.q_x_rest is not None:
            a, b = abs(x_hat[1] / self.motion_speed), abs(x_hat[5] / self.motion_rate)
            # a or b >= 1 saturates s; tested first, the squares of a diverged estimate
            # cannot overflow (the same s as min(1, a^2 + b^2) everywhere)
            s = 1.0 if a >= 1.0 or b >= 1.0 else min(1.0, a * a + b * b)
            q[0] = self.q_x_rest + (q[0] - self.q_x_rest) * s
        return q

    @staticmethod
    def _pair(v) -> np.ndarray:
        return np.array(v, dtype=float)  # __post_init__ stored the pair (x, y) of floats

    @property
    def q(self) -> np.ndarray:
        """Random-walk intensities (q_x, q_y), N^2/s."""
        return self._pair(self.q_d)

    @property
    def P0(self) -> np.ndarray:
        """Prior variances (P0_x, P0_y), N^2."""
        return self._pair(self.P0_d)


def augmented_jacobian(x, u, d, params) -> np.ndarray:
    """Continuous Jacobian (8, 8) of ``[f(x) + g(x)(u + d), 0]`` wrt ``[x, d]``:
    ``[[A, B], [0, 0]]`` with (A, B) = linearize(x, u + d) (Eq 33-34)."""
    A, B = model.linearize(x, np.asarray(u, float) + np.asarray(d, float), params)
    Z = np.zeros((NZ, NZ))
    Z[:NX, :NX], Z[:NX, NX:] = A, B
    return Z


@lru_cache(maxsize=None)
def _propagator(substeps: int) -> ca.Function:
    """CasADi Function (z, u, p, Ts) -> (z_next, A_d, A, norm1) of the augmented model.

    ``substeps`` RK4 steps of the generated ``rk4_step(x, u + d, p, h)`` (d held
    over the sample like u), d unchanged; ``A`` the augmented Jacobian
    ``[[A, B], [0, 0]]`` at (x, u + d); ``A_d ~= expm(A Ts)`` as in
    ``hkf._propagator`` (Taylor + squaring, valid for ``||A Ts||_1 <= 2``).
    """
    z = ca.SX.sym("z", NZ)
    u = ca.SX.sym("u", NU)
    p = ca.SX.sym("p", NP)
    Ts = ca.SX.sym("Ts")
    x, d = z[:NX], z[NX:]
    step = model.function("rk4_step")
    h = Ts / substeps
    xn = x
    for _ in range(substeps):
        xn = step(xn, u + d, p, h)
    A, B = model.function("linearize")(x, u + d, p)
    Aa = ca.vertcat(ca.horzcat(A, B), ca.SX.zeros(NU, NZ))
    At = Aa * Ts
    norm1 = ca.mmax(ca.sum1(ca.fabs(At)))
    Bs = At / 2**EXPM_SQUARINGS
    eye = ca.SX.eye(NZ)
    Ad = eye
    for j in range(EXPM_ORDER, 0, -1):  # Horner
        Ad = eye + ca.mtimes(Bs, Ad) / j
    for _ in range(EXPM_SQUARINGS):
        Ad = ca.mtimes(Ad, Ad)
    return ca.Function("hkf_dist_propagate", [z, u, p, Ts],
                       [ca.vertcat(xn, d), Ad, Aa, norm1],
                       ["z", "u", "p", "Ts"], ["z_next", "A_d", "A", "norm1"])


@lru_cache(maxsize=None)
def _fused_functions(substeps: int, compiled: bool):
    """(update, predict, evaluation) of :class:`DisturbanceFilter`: ``hkf.compile_fused``
    of the 8-state ``hkf.fused_update`` and ``hkf.fused_predict`` of
    :func:`_propagator`."""
    return compile_fused(fused_update(NZ, "dhkf_fused_update"),
                         fused_predict(_propagator(substeps), NZ, "dhkf_fused_predict"),
                         "dhkf_fused", compiled)


class DisturbanceFilter:
    """H-infinity Kalman filter (Eqs 70-71) on the state augmented with d (8 states).

    Same interface as :class:`crane_ctrl.hkf.HInfKalmanFilter` (``update(y, k)``
    returns the (6,) crane-state estimate, ``predict(u)``, ``fused``, ``compiled``,
    ``evaluation``), plus ``d_hat``.

    Parameters
    ----------
    params : Params, the filter's (nominal) model
    x0_hat : (6,) array_like, prior estimate of x; d starts at 0
    settings : hkf.FilterSettings (crane-state part: theta_bar, W, Q, R, P0, substeps)
    dist : DisturbanceSettings
    Ts : float, sampling period (s)
    on_failure : "raise" or "hold" (theta_bar = 0 for that step, recorded in
        ``fallback_steps``), as the plain filter
    fused : bool, default True
        ``update`` and ``predict`` as one CasADi call each (``hkf.fused_update``,
        ``hkf.fused_predict`` on the 8 states), as the plain filter; a step whose
        Cholesky test fails, whose result is not finite or whose ``||A Ts||_1``
        exceeds the Taylor bound is redone on the NumPy path (``fused=False``), which
        raises or falls back as before. Equal to that path to 1e-12 along a
        trajectory (tests/test_offsetfree.py).
    compiled : bool, default True
        With ``fused``: the two Functions compiled to C (built once per machine and
        cached), else, or without a working C compiler, CasADi's VM.

    Attributes
    ----------
    x_hat : (6,);  d_hat : (2,) N;  z_hat : (8,);  P : (8, 8);  fallback_steps : list;
    evaluation : str (``hkf.EVAL_COMPILED``, ``EVAL_VM`` with the reason when compiling
    failed, or ``EVAL_NUMPY``)
    """

    def __init__(self, params: Params, x0_hat, settings: FilterSettings | None = None,
                 dist: DisturbanceSettings | None = None, Ts: float = 0.01,
                 on_failure: str = "raise", *, fused: bool = True, compiled: bool = True):
        self._p, settings, Ts = filter_arguments(params, settings, Ts, on_failure)
        for name, flag in (("fused", fused), ("compiled", compiled)):
            if not isinstance(flag, bool):
                raise ValueError(f"{name} must be True or False; got {flag!r}")
        self.fused, self.compiled = fused, compiled
        dist = dist or DisturbanceSettings()
        if not isinstance(dist, DisturbanceSettings):
            raise ValueError(f"dist must be a DisturbanceSettings; got {type(dist).__name__}")
        self.settings, self.dist, self.Ts, self.on_failure = settings, dist, Ts, on_failure
        self.z_hat = np.concatenate([as_vector(x0_hat, NX, "x0_hat"), np.zeros(NU)])
        P = np.zeros((NZ, NZ))
        P[:NX, :NX] = settings.P0
        P[NX:, NX:] = np.diag(dist.P0)
        self.P = P
        Q = np.zeros((NZ, NZ))
        Q[:NX, :NX] = settings.process_covariance(self.Ts)
        Q[NX:, NX:] = np.diag(dist.q * self.Ts)  # random walk over Ts (d_x: see predict)
        self._Q = Q
        self._Rinv = np.linalg.inv(settings.measurement_covariance())
        self._CtRinv = C_AUG.T @ self._Rinv
        self._CtRinvC = self._CtRinv @ C_AUG
        W = np.zeros((NZ, NZ))
        W[:NX, :NX] = settings.W  # H-inf inflation on the crane states only
        self._M_theta = self._CtRinvC - settings.theta_bar * W
        self._I = np.eye(NZ)
        self.fallback_steps: list[int] = []
        self._make_buffers()

    def _make_buffers(self):
        # The propagator's inputs and outputs preallocated and bound to it: a call that
        # converts NumPy arrays to CasADi matrices and back cost ~100 us of a ~150 us
        # predict (hkf._propagator).
        self._prop_in = [np.zeros(NZ), np.zeros(NU), np.zeros(NP), np.array([self.Ts])]
        self._prop_out = [np.zeros(NZ), np.zeros(NZ * NZ), np.zeros(NZ * NZ), np.zeros(1)]
        self._prop_buf, self._prop_eval = bind_buffer(_propagator(self.settings.substeps),
                                                       self._prop_in, self._prop_out)
        # The fused update and predict, bound as in hkf.HInfKalmanFilter (column-major;
        # P, M, Q, R^-1 symmetric; the per-sample inputs of each one array)
        upd, pred, evaluation = _fused_functions(self.settings.substeps,
                                                 self.compiled and self.fused)
        self.evaluation = evaluation if self.fused else EVAL_NUMPY
        self._upd_head = np.zeros(NZ + NZ * NZ + NY)  # z, P, y
        self._upd_in = [*split_views(self._upd_head, (NZ, NZ * NZ, NY)),
                        np.array(self._M_theta, dtype=float).ravel(order="F"),
                        np.array(self._Rinv, dtype=float).ravel(order="F")]
        self._upd_flat = np.zeros(NZ + NZ * NZ + 3)  # z, P (one copy), two pivots, ok
        self._upd_zP = self._upd_flat[:NZ + NZ * NZ]
        self._upd_out = split_views(self._upd_flat, (NZ, NZ * NZ, 1, 1, 1))
        self._upd_ok = self._upd_out[-1]
        self._upd_buf, self._upd_eval = bind_buffer(upd, self._upd_in, self._upd_out)
        self._pred_head = np.zeros(NZ + NU + NP + NZ * NZ + NZ * NZ)  # z, u, p, P, Q
        pz, pu, pp, pP, pQ = split_views(self._pred_head, (NZ, NU, NP, NZ * NZ, NZ * NZ))
        self._pred_in = [pz, pu, pp, np.array([self.Ts]), pP, pQ]
        self._pred_flat = np.zeros(NZ + 2 * NZ * NZ + 2)  # z, P (one copy), A, norm1, ok
        self._pred_zP = self._pred_flat[:NZ + NZ * NZ]
        self._pred_out = split_views(self._pred_flat, (NZ, NZ * NZ, NZ * NZ, 1, 1))
        self._pred_ok = self._pred_out[-1]
        self._pred_buf, self._pred_eval = bind_buffer(pred, self._pred_in, self._pred_out)

    _BUFFERS = ("_prop_in", "_prop_out", "_prop_buf", "_prop_eval", "_upd_head", "_upd_in",
                "_upd_flat", "_upd_zP", "_upd_out", "_upd_ok", "_upd_buf", "_upd_eval",
                "_pred_head", "_pred_in", "_pred_flat", "_pred_zP", "_pred_out", "_pred_ok",
                "_pred_buf", "_pred_eval")

    def __getstate__(self):
        state = self.__dict__.copy()
        for key in self._BUFFERS:
            state.pop(key, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._make_buffers()

    @property
    def x_hat(self) -> np.ndarray:
        """The crane-state part of the estimate, (6,)."""
        return self.z_hat[:NX].copy()

    @property
    def d_hat(self) -> np.ndarray:
        """The disturbance estimate d_hat = (d_x, d_y) in N, (2,)."""
        return self.z_hat[NX:].copy()

    @property
    def params(self) -> np.ndarray:
        """The filter's model p = [M, m, L3, g] (4,) (a copy)."""
        return self._p.copy()

    def set_params(self, p) -> None:
        """Switch the filter's model to p = [M, m, L3, g] (4,), keeping what it explains.

        The weight the new model carries moves out of the disturbance estimate:
        ``d_y += (M' + m') g' - (M + m) g``, so at rest ``u + d_hat`` still equals the
        model's weight (the sign convention of this module). Used by a weighing before
        a planned move (``crane_ctrl.weighing``); the covariance is kept.

        Raises ValueError naming the value for anything but 4 finite numbers > 0.
        """
        p = np.asarray(p, dtype=float)
        if p.shape != (NP,) or not np.all(np.isfinite(p)) or not np.all(p > 0):
            raise ValueError(f"p must be 4 finite numbers > 0 [M, m, L3, g]; got "
                             f"{np.asarray(p).tolist()}")
        weight = lambda q: (q[0] + q[1]) * q[3]  # noqa: E731
        self.z_hat[NX + 1] += weight(p) - weight(self._p)
        self._p = p.copy()

    def update(self, y, k: int) -> np.ndarray:
        """Measurement update (Eq 70) on the augmented state; returns x_hat (6,).

        Raises FilterError (``on_failure="raise"``) when the condition of Eq 70 fails;
        InputError for a ``y`` that `hkf.check_measurement` refuses.
        """
        # the fused call only for a float64 (3,) y and an int k, as in
        # hkf.HInfKalmanFilter.update; anything else, or a result its "ok" refuses,
        # goes the NumPy way, which validates, raises or falls back as before
        if self.fused and y.__class__ is np.ndarray and y.shape == (NY,) \
                and y.dtype == np.float64 and k.__class__ is int:
            np.concatenate((self.z_hat, self.P.ravel(), y), out=self._upd_head)
            self._upd_eval()
            if self._upd_ok[0] == 1.0:
                zP = self._upd_zP.copy()  # z_hat and P: views of one fresh array
                self.z_hat = zP[:NZ]
                self.P = zP[NZ:].reshape(NZ, NZ)
                return zP[:NX].copy()
        return self._update_numpy(check_measurement(y), k)

    def _update_numpy(self, y, k: int) -> np.ndarray:
        """The update of :meth:`update` in NumPy/LAPACK (validated y)."""
        L, info = lapack.dpotrf(self.P, lower=1, clean=1)
        if info != 0:
            raise FilterError(f"predicted covariance P^-({k}) of the augmented filter is not "
                              "positive definite", theta_bar=self.settings.theta_bar, step=k)
        Lc, info, _ = condition_factor(L, self._M_theta, self._I)
        if info != 0:
            if self.on_failure == "raise":
                raise FilterError(f"H-infinity filter condition failed at step {k} (augmented "
                                  f"filter, theta_bar = {self.settings.theta_bar}); lower "
                                  "theta_bar or use on_failure='hold'",
                                  theta_bar=self.settings.theta_bar, step=k)
            self.fallback_steps.append(int(k))
            Lc, info, _ = condition_factor(L, self._CtRinvC, self._I)
        P_post = posterior_covariance(L, Lc)  # (P^-^-1 - theta W + C'R^-1 C)^-1 (Eq 70)
        Kf = P_post @ self._CtRinv
        self.z_hat = self.z_hat + Kf @ (y - C_AUG @ self.z_hat)
        self.P = P_post
        return self.x_hat

    def predict(self, u) -> None:
        """Time update (Eq 71, corrected): nonlinear model with u + d_hat over Ts.

        Raises FilterError if the propagated estimate or covariance is not finite
        (z_hat and P unchanged); InputError for a bad ``u``.
        """
        if self.fused and u.__class__ is np.ndarray and u.shape == (NU,) \
                and u.dtype == np.float64:
            Q = self._process_noise()
            np.concatenate((self.z_hat, u, self._p, self.P.ravel(), Q.ravel()),
                           out=self._pred_head)  # p: set_params may change it
            self._pred_eval()
            if self._pred_ok[0] == 1.0:  # ||A Ts||_1 within the Taylor bound, finite
                zP = self._pred_zP.copy()
                self._Q = Q
                self.P = zP[NZ:].reshape(NZ, NZ)
                self.z_hat = zP[:NZ]
                return
            # beyond the Taylor bound, or not finite: the NumPy path (expm, the error)
        self._predict_numpy(as_vector(u, NU, "u"))

    def _process_noise(self) -> np.ndarray:
        """This sample's Q (8, 8): the stored one with d's random-walk intensities of
        ``dist.q_at(z_hat)`` over Ts (d_x's follows the motion)."""
        q = self.dist.q_at(self.z_hat)
        Q = self._Q.copy()
        Q[NX, NX], Q[NX + 1, NX + 1] = q[0] * self.Ts, q[1] * self.Ts
        return Q

    def _predict_numpy(self, u) -> None:
        """The time update of :meth:`predict` with the propagator and NumPy (valid u)."""
        z_in, u_in, p_in, _ = self._prop_in
        z_in[:], u_in[:], p_in[:] = self.z_hat, u, self._p  # p: set_params may change it
        self._prop_eval()
        zn_out, Ad_out, A_out, norm1 = self._prop_out
        zn = zn_out.copy()
        if not np.isfinite(zn).all():
            raise FilterError(f"propagated estimate is not finite: {zn.tolist()}",
                              theta_bar=self.settings.theta_bar)
        Q = self._process_noise()
        # CasADi is column-major; C order as a converted DM has (the same products)
        Ad = np.ascontiguousarray(Ad_out.reshape(NZ, NZ, order="F"))
        Pn = propagated_covariance(self.P, Q, Ad, A_out.reshape(NZ, NZ, order="F"),
                                   norm1[0], self.Ts, estimate=self.z_hat, u=u,
                                   name="z_hat", theta_bar=self.settings.theta_bar)
        self._Q = Q
        self.P = Pn
        self.z_hat = zn


#: the mass estimate is clipped to this range times the model's value (and flagged)
MASS_ESTIMATE_RANGE = (0.2, 5.0)


def estimated_params(p, d_hat, which: str):
    """(p_hat, clipped): the model p = [M, m, L3, g] with the weight error of the
    disturbance estimate attributed to one mass.

    At rest d_y = -(real weight - model weight), so the weight alone tells the total
    mass error, not which mass carries it (the split is unobservable at rest): the
    caller says which one is uncertain. ``which="cart"``: M_hat = M - d_y / g;
    ``"payload"``: m_hat = m - d_y / g; ``"none"``: p unchanged. The estimate is
    clipped to MASS_ESTIMATE_RANGE times the model's value; ``clipped`` says so.
    """
    p = np.array(p, dtype=float)
    if which == "none":
        return p, False
    if which not in MASS_ESTIMATES:
        raise ValueError(f"which must be one of {MASS_ESTIMATES}; got {which!r}")
    i = 0 if which == "cart" else 1
    value = p[i] - float(d_hat[1]) / p[3]
    lo, hi = MASS_ESTIMATE_RANGE[0] * p[i], MASS_ESTIMATE_RANGE[1] * p[i]
    clipped = not lo <= value <= hi
    p[i] = min(max(value, lo), hi)
    return p, clipped


def predicted_offset(K, dW) -> np.ndarray:
    """Steady position error (x_R, y_R) of ``u = u_ff - K e`` under a weight error dW (N).

    Solves ``K[:, (0, 2)] e = -[0, dW]`` (theta and velocities 0 at rest).

    Parameters
    ----------
    K : (2, 6) array_like, the gain at the final operating point
    dW : float, real weight minus the model's (N), e.g. ``dM g``
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (NU, NX):
        raise ValueError(f"K must have shape (2, 6); got {K.shape}")
    return np.linalg.solve(K[:, [0, 2]], -np.array([0.0, float(dW)]))
