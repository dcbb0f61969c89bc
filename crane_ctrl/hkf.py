"""H-infinity Kalman filter for the crane (paper Section 5.2, Eqs 70-71).

Only ``x1 = x_R``, ``x3 = y_R`` and ``x5 = theta`` are measured (``C_MEAS``);
the velocities ``x2, x4, x6`` are estimated.

The recursion, with ``P^-`` the predicted covariance and ``C`` = ``C_MEAS``::

    measurement update (Eq 70)
        D(k)    = [I - theta_bar W P^-(k) + C' R^-1 C P^-(k)]^-1
        K(k)    = P^-(k) D(k) C' R^-1
        xhat(k) = xhat^-(k) + K(k) [y(k) - C xhat^-(k)]
    time update (Eq 71, corrected, see below)
        xhat^-(k+1) = Phi_Ts(xhat(k), u(k))          (nonlinear model over Ts)
        P^-(k+1)    = A_d(k) P^-(k) D(k) A_d(k)' + Q

valid while ``P^-(k)^-1 - theta_bar W + C' R^-1 C`` is positive definite
(checked at every step by Cholesky). ``P^-(k) D(k)`` equals
``(P^-(k)^-1 - theta_bar W + C' R^-1 C)^-1``, the (inflated) posterior
covariance, exposed as ``P`` after ``update``. With ``theta_bar = 0`` it is the
standard Kalman posterior ``(P^-^-1 + C'R^-1 C)^-1`` and the filter is exactly
an extended Kalman filter.

Corrections to the printed Eq 71
--------------------------------
1. The paper prints ``xhat^-(k+1) = A(k) x(k) + B(k) u(k)`` with the *true*
   state ``x(k)``, which the filter does not have; the *estimate* ``xhat(k)``
   is propagated.
2. ``A(k) x + B(k) u`` of the Jacobians drops the affine term of the
   linearisation (``f(x*) + g(x*) u* - A x* - B u*``), so the estimate is
   instead propagated with the nonlinear model: ``substeps`` RK4 steps of the
   generated ``rk4_step(x, u, p, h)``, ``h = Ts / substeps``, with ``u(k)``
   held over ``[k Ts, (k+1) Ts]`` (zero-order hold).
3. The covariance uses the discretised per-sample linearisation
   ``A_d(k) = expm(A Ts)``, with ``A`` the continuous Jacobian of
   ``f(x) + g(x) u`` from ``model.linearize(xhat(k), u(k), p)`` (Eq 33).
   ``expm`` is evaluated inside the same CasADi graph as the RK4 step, as a
   degree-10 Taylor polynomial with 4 squarings (error ~1e-16 relative for
   ``||A Ts||_1 <= 2``; the crane at rest has 0.5); above that bound
   ``scipy.linalg.expm`` is used. See ``_propagator``. ``update`` and ``predict``
   are one CasADi call each (``fused=True``, the default; ``fused_update``,
   ``fused_predict``), compiled to C once per machine (``compiled=True``, the
   default; CasADi's VM without a compiler), NumPy/LAPACK with ``fused=False``.

Numerics: with ``P^- = L L'`` (Cholesky) the condition is equivalent to
``S = I + L' (C'R^-1 C - theta_bar W) L`` being positive definite, and the
posterior is ``P = L S^-1 L' = G G'`` with ``G = L Lc^-T``, ``S = Lc Lc'``.
This never inverts ``P^-`` (whose entries get as small as ``1e-7``) and keeps
``P`` symmetric positive semidefinite by construction; both covariances are
symmetrised after every update anyway.

Defaults (``FilterSettings``) and why
-------------------------------------
- ``meas_noise_std = (1e-3 m, 1e-3 m, 1e-3 rad)``: a good encoder/winch
  measurement; ``Rf = None`` gives ``diag(max(std, 1e-6)^2)``, i.e. the filter
  believes the simulated noise (the floor keeps ``R^-1`` finite for zero noise).
- ``Qf = None``: a white-acceleration model on each of the three degrees of
  freedom with intensity ``q_accel = 1e-2`` (m/s^2)^2 s (rad^2/s^3 for theta),
  discretised exactly for a double integrator:
  ``q [[Ts^3/3, Ts^2/2], [Ts^2/2, Ts]]`` per (position, velocity) pair. For a
  double integrator with measurement density ``r_c = std^2 Ts`` this gives a
  filter bandwidth ``(q / r_c)^(1/4)`` = 32 rad/s at the defaults: five times
  the pendulum frequency ``sqrt((M+m) g / (M L3))`` = 6.3 rad/s (so the swing is
  tracked) and ten times below Nyquist (314 rad/s), with a posterior velocity
  standard deviation of about ``sqrt(sqrt(2) q^(3/4) r_c^(1/4))`` = 0.02 m/s
  (with an exact model, the actual noise-driven error is about half: 0.0105 m/s,
  see tests/test_hkf.py).
- ``P0 = diag(0.1^2, 0.5^2, 0.1^2, 0.5^2, 0.1^2, 0.5^2)``: a loose prior
  (10 cm / 0.1 rad, 0.5 m/s / 0.5 rad/s); the first measurements dominate it.
- ``theta_bar = 0.5`` with ``W = I``: the condition holds while
  ``theta_bar`` is below the smallest eigenvalue of ``P^-^-1 + C'R^-1 C``,
  which is ``1 / 0.5^2 = 4`` at the default ``P0`` (the velocities are not
  measured) and about 2500 in steady state at the default noise. 0.5 is
  therefore admissible from step 0 on; in steady state its effect is mild
  (velocity RMSE within 0.1 % of the EKF's over 1000 samples). The
  steady-state limit is about 700-800 (with a tight ``P0``); beyond it the
  filter fails (``FilterError``) or, under ``"hold"``, falls back.
  ``theta_bar = 0`` is exactly the EKF.
- ``substeps = 4``: RK4 with ``h = 2.5 ms``, far below the pendulum time
  scale ``1 / 6.3 rad/s = 0.16 s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.linalg import expm, lapack

from . import compiled as compiled_c
from . import model
from .checks import finite_matrix, real_number, symmetric
from .errors import CBackendError, FilterError, InputError
from .model import NP, NU, NX, Params, as_vector, bind_buffer, casadi_finite, split_views
from .settings import RICCATI_POLICIES, check_choice

__all__ = ["C_MEAS", "Y_MAX", "check_measurement", "FilterSettings", "HInfKalmanFilter", "measure",
           "estimation_rmse"]

NY = 3
#: Measurement matrix: y = [x1, x3, x5] = [x_R, y_R, theta].
C_MEAS = np.zeros((NY, NX))
C_MEAS[0, 0] = C_MEAS[1, 2] = C_MEAS[2, 4] = 1.0
C_MEAS.setflags(write=False)
#: Indices of the measured states in x (the rows of C_MEAS).
MEASURED = (0, 2, 4)

#: Largest |y_i| (m, m, rad) the filters accept (csrc/crane_hkf.h CRANE_HKF_Y_MAX).
#: The crane's workspace is metres; a larger reading is a sensor or unit fault, and
#: the gain would carry it into the estimate (y = 1e300 overflowed the propagation).
Y_MAX = 1e6

#: Smallest standard deviation used to build the default ``Rf`` (keeps R^-1 finite).
R_FLOOR_STD = 1e-6


def _as_matrix(value, shape, name, *, kind=None):
    """A finite real float matrix of ``shape``, read-only; ``kind`` 'pd' or 'psd' also
    applies the one symmetry rule (`checks.symmetric`) and the definiteness check."""
    arr = finite_matrix(value, name, shape)
    arr = symmetric(arr, name, definite=kind) if kind is not None else np.array(arr)
    arr.setflags(write=False)
    return arr


def check_measurement(y) -> np.ndarray:
    """A measurement y = [x_R, y_R, theta] (3,): real, finite, ``|y_i| <= Y_MAX``.

    Raises
    ------
    InputError
        Wrong shape or type, non-finite entry, or an entry beyond ``Y_MAX``.
    """
    y = as_vector(y, NY, "y")
    if not (np.abs(y) <= Y_MAX).all():
        raise InputError(f"y must have |y_i| <= {Y_MAX:g} (m, m, rad); got {y.tolist()}")
    return y


def _default_p0():
    return np.diag([0.1**2, 0.5**2, 0.1**2, 0.5**2, 0.1**2, 0.5**2])


@dataclass(frozen=True, eq=False)  # eq=False: array fields; identity equality
class FilterSettings:
    """Tuning of the H-infinity Kalman filter (validated on construction).

    Parameters
    ----------
    theta_bar : float, default 0.5
        H-infinity level of Eq 70, >= 0; 0 gives the extended Kalman filter.
    W : (6, 6) array_like or None, default None
        Symmetric positive semidefinite weight W(k) (constant); None -> identity.
    Qf : (6, 6) array_like or None, default None
        Process covariance Q (symmetric positive definite); None -> the
        white-acceleration model of intensity ``q_accel`` for the filter's Ts
        (see :meth:`process_covariance`).
    Rf : (3, 3) array_like or None, default None
        Measurement covariance R (symmetric positive definite); None ->
        ``diag(max(meas_noise_std, R_FLOOR_STD)^2)``.
    P0 : (6, 6) array_like, default diag(0.1^2, 0.5^2, 0.1^2, 0.5^2, 0.1^2, 0.5^2)
        Initial (prior) covariance P^-(0), symmetric positive definite.
    meas_noise_std : (3,) array_like, default (1e-3, 1e-3, 1e-3)
        Standard deviations (m, m, rad) of the Gaussian noise on x1, x3, x5
        used by :func:`measure`; zeros allowed, negatives rejected.
    substeps : int, default 4
        RK4 substeps per sample for the nonlinear propagation of the estimate.
    q_accel : float, default 1e-2
        Intensity of the white-acceleration model behind the default Qf, > 0.

    Raises
    ------
    ValueError
        Naming the field, for a wrong shape, non-finite value, asymmetric or
        indefinite covariance, negative noise level, or bad scalar.
    """

    theta_bar: float = 0.5
    W: np.ndarray | None = None
    Qf: np.ndarray | None = None
    Rf: np.ndarray | None = None
    P0: np.ndarray = field(default_factory=_default_p0)
    meas_noise_std: np.ndarray = (1e-3, 1e-3, 1e-3)
    substeps: int = 4
    q_accel: float = 1e-2

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        theta = real_number(self.theta_bar, "theta_bar")
        if not (np.isfinite(theta) and theta >= 0):
            raise InputError(f"theta_bar must be finite and >= 0; got {self.theta_bar!r}")
        put("theta_bar", theta)
        put("W", _as_matrix(np.eye(NX) if self.W is None else self.W, (NX, NX), "W",
                            kind="psd"))
        if self.Qf is not None:
            put("Qf", _as_matrix(self.Qf, (NX, NX), "Qf", kind="pd"))
        std = np.array(as_vector(self.meas_noise_std, NY, "meas_noise_std"))
        if np.any(std < 0):
            raise InputError(f"meas_noise_std must be >= 0; got {std.tolist()}")
        std.setflags(write=False)
        put("meas_noise_std", std)
        if self.Rf is not None:
            put("Rf", _as_matrix(self.Rf, (NY, NY), "Rf", kind="pd"))
        put("P0", _as_matrix(self.P0, (NX, NX), "P0", kind="pd"))
        if isinstance(self.substeps, bool) or not isinstance(self.substeps, (int, np.integer)) \
                or self.substeps < 1:
            raise InputError(f"substeps must be an integer >= 1; got {self.substeps!r}")
        put("substeps", int(self.substeps))
        q = real_number(self.q_accel, "q_accel")
        if not (np.isfinite(q) and q > 0):
            raise InputError(f"q_accel must be finite and > 0; got {self.q_accel!r}")
        put("q_accel", q)

    def process_covariance(self, Ts: float) -> np.ndarray:
        """Q (6, 6): ``Qf`` if given, else the white-acceleration model for ``Ts``.

        Each (position, velocity) pair gets ``q [[Ts^3/3, Ts^2/2], [Ts^2/2, Ts]]``,
        the exact covariance of a double integrator driven over ``Ts`` by white
        acceleration of intensity ``q = q_accel``.
        """
        if self.Qf is not None:
            return np.array(self.Qf)
        block = self.q_accel * np.array([[Ts**3 / 3, Ts**2 / 2], [Ts**2 / 2, Ts]])
        return np.kron(np.eye(3), block)

    def measurement_covariance(self) -> np.ndarray:
        """R (3, 3): ``Rf`` if given, else ``diag(max(meas_noise_std, R_FLOOR_STD)^2)``."""
        if self.Rf is not None:
            return np.array(self.Rf)
        return np.diag(np.maximum(self.meas_noise_std, R_FLOOR_STD) ** 2)


#: Taylor order and squarings of the in-graph matrix exponential (see _propagator).
EXPM_ORDER, EXPM_SQUARINGS = 10, 4
#: Above this ||A Ts||_1 the filter uses scipy.linalg.expm instead.
EXPM_TAYLOR_MAX = 2.0


def propagated_covariance(P, Q, Ad_taylor, A, norm1: float, Ts: float, *, estimate,
                          u, name: str, theta_bar: float) -> np.ndarray:
    """P(k+1|k) = A_d P A_d' + Q, symmetrised (Eq 71), of the 6-state and the
    offset-free filters: A_d = expm(A Ts) is the Taylor series ``Ad_taylor`` where
    ``norm1`` = ||A Ts||_1 <= EXPM_TAYLOR_MAX, else SciPy's expm.

    Raises
    ------
    FilterError
        If the result is not finite (as crane_hkf_predict / crane_dhkf_predict:
        DIVERGED, the caller keeps its P), naming the estimate (``name`` = value)
        and the input it was propagated with.
    """
    with np.errstate(over="ignore", invalid="ignore"):  # checked just below
        Ad = Ad_taylor if float(norm1) <= EXPM_TAYLOR_MAX else expm(np.asarray(A) * Ts)
        Pn = Ad @ P @ Ad.T + Q
        Pn = 0.5 * (Pn + Pn.T)
    if not np.isfinite(Pn.sum()):
        raise FilterError(f"propagated covariance is not finite (from {name} = "
                          f"{np.asarray(estimate).tolist()}, u = {np.asarray(u).tolist()})",
                          theta_bar=theta_bar)
    return Pn


def condition_factor(L, M, identity):
    """Eq 70's condition in square-root form, for the 6-state and the offset-free
    filters: with P^- = L L', ``S = I + sym(L' M L)`` (M = C'R^-1 C - theta_bar W) is
    positive definite exactly when P^-^-1 + M is. Returns (Lc, info, S): Lc the lower
    Cholesky factor of S, info LAPACK's (> 0: S is not positive definite)."""
    S = L.T @ M @ L
    S = identity + 0.5 * (S + S.T)
    Lc, info = lapack.dpotrf(S, lower=1, clean=1)
    return Lc, info, S


def posterior_covariance(L, Lc) -> np.ndarray:
    """P^- D = L S^-1 L' = G G' with G = L Lc^-T (Eq 70: (P^-^-1 + M)^-1), symmetrised,
    from :func:`condition_factor`'s factors."""
    # (dtrtri, not dtrtrs: scipy's dtrtrs takes ~2 ms under CPU contention
    # because of OpenBLAS threading; dtrtri stays at a few us.)
    Lc_inv, _ = lapack.dtrtri(Lc, lower=1)
    X = Lc_inv @ L.T  # X = Lc^-1 L' = G'
    P_post = X.T @ X
    return 0.5 * (P_post + P_post.T)


@lru_cache(maxsize=None)
def _propagator(substeps: int) -> ca.Function:
    """CasADi Function (x, u, p, Ts) -> (x_next, A_d, A, norm1): ``substeps`` RK4
    steps of the generated ``rk4_step`` over Ts, the continuous Jacobian A at
    (x, u), ``A_d ~= expm(A Ts)`` and ``||A Ts||_1``.

    ``A_d`` is a degree-``EXPM_ORDER`` Taylor polynomial of ``expm(A Ts / 2^s)``
    squared ``s = EXPM_SQUARINGS`` times. For ``||A Ts||_1 <= EXPM_TAYLOR_MAX``
    (= 2; the nominal crane at rest has 0.5) the truncation error is below
    ``2^s (1/8)^11 / 11! e^(1/8)`` ~ 1e-16 relative, i.e. round-off; beyond it
    the caller uses ``scipy.linalg.expm``. This saves scipy's ~50-70 us per call.

    One call instead of ``substeps + 1``, evaluated through a CasADi
    ``FunctionBuffer`` on preallocated NumPy arrays, keeps the Python overhead
    per sample at a few microseconds (a plain call converting NumPy arrays costs
    about 100 us).
    """
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    p = ca.SX.sym("p", NP)
    Ts = ca.SX.sym("Ts")
    step = model.function("rk4_step")
    h = Ts / substeps
    xn = x
    for _ in range(substeps):
        xn = step(xn, u, p, h)
    A, _B = model.function("linearize")(x, u, p)
    At = A * Ts
    norm1 = ca.mmax(ca.sum1(ca.fabs(At)))
    Bs = At / 2**EXPM_SQUARINGS
    eye = ca.SX.eye(NX)
    Ad = eye
    for j in range(EXPM_ORDER, 0, -1):  # Horner: I + B/j (I + B/(j+1) (...))
        Ad = eye + ca.mtimes(Bs, Ad) / j
    for _ in range(EXPM_SQUARINGS):
        Ad = ca.mtimes(Ad, Ad)
    return ca.Function("hkf_propagate", [x, u, p, Ts], [xn, Ad, A, norm1],
                       ["x", "u", "p", "Ts"], ["x_next", "A_d", "A", "norm1"])


def _cholesky_sx(A, n):
    """Lower Cholesky factor (sparse lower-triangular SX) of the SX (n, n) ``A`` from
    its lower triangle, as LAPACK ``dpotrf(lower=1)`` computes it, and its smallest
    pivot ``d_j = A_jj - sum_k L_jk^2``: all pivots are > 0 iff dpotrf succeeds (a
    pivot <= 0 makes the later ones NaN; the minimum stays <= 0, ``fmin`` skips NaN)."""
    L = ca.SX(n, n)
    low = None
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        low = d if low is None else ca.fmin(low, d)
        L[j, j] = ca.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return L, low


def _lower_inverse_sx(L, n):
    """Inverse of the SX lower-triangular (n, n) ``L`` by forward substitution
    (what LAPACK ``dtrtri(lower=1)`` returns), sparse lower-triangular."""
    X = ca.SX(n, n)
    for j in range(n):
        X[j, j] = 1 / L[j, j]
        for i in range(j + 1, n):
            v = L[i, j] * X[j, j]
            for m in range(j + 1, i):
                v += L[i, m] * X[m, j]
            X[i, j] = -v / L[i, i]
    return X


def _symmetric_product(A, B, n):
    """The product A B (SX, n x n) known to be symmetric: the lower triangle computed,
    the upper mirrored (half the multiplications of ``mtimes`` plus ``sym``)."""
    out = ca.SX(n, n)
    for j in range(n):
        for i in range(j, n):
            v = ca.dot(A[i, :].T, B[:, j])
            out[i, j] = v
            if i != j:
                out[j, i] = v
    return ca.densify(out)


def fused_update(n: int, name: str) -> ca.Function:
    """SX Function (x, P, y, M, Rinv) -> (x_post, P_post, pivot_P, pivot_S, ok) named
    ``name``: the measurement update of Eq 70 of an ``n``-state filter whose measured
    states are MEASURED (the crane's; the offset-free filter appends d), as
    :meth:`HInfKalmanFilter.update` computes it in NumPy/LAPACK (``P^- = L L'``,
    ``S = I + L' M L`` with ``M = C'R^-1 C - theta_bar W``, ``P = X'X`` with
    ``X = Lc^-1 L'``, ``K = P C'R^-1``), in one call; symmetric products computed on
    the lower triangle (hence symmetric exactly). ``pivot_P``, ``pivot_S``: the
    smallest Cholesky pivots of ``P^-`` and ``S``; ``ok`` is 1 when both are > 0,
    ``|y_i| <= Y_MAX`` and the result is finite: the caller takes the result only then
    (else its NumPy path decides: error or fallback, exactly as before)."""
    x, P, y = ca.SX.sym("x", n), ca.SX.sym("P", n, n), ca.SX.sym("y", NY)
    M, Rinv = ca.SX.sym("M", n, n), ca.SX.sym("Rinv", NY, NY)
    L, piv_P = _cholesky_sx(P, n)
    S = ca.SX.eye(n) + _symmetric_product(L.T, ca.mtimes(M, L), n)
    Lc, piv_S = _cholesky_sx(S, n)
    X = ca.mtimes(_lower_inverse_sx(Lc, n), L.T)
    P_post = _symmetric_product(X.T, X, n)
    innovation = y - ca.vertcat(*[x[i] for i in MEASURED])
    # K (y - C x) = P C' R^-1 (y - C x): only the measured columns of P enter
    P_meas = ca.horzcat(*[P_post[:, i] for i in MEASURED])
    x_post = x + ca.mtimes(P_meas, ca.mtimes(Rinv, innovation))
    # ok: the tests of the NumPy update in one number: |y_i| <= Y_MAX, both Cholesky
    # factorisations exist, the result is finite (its sum, NaN compares false)
    ok = ca.logic_and(piv_P > 0, piv_S > 0)
    for i in range(NY):
        ok = ca.logic_and(ok, ca.fabs(y[i]) <= Y_MAX)
    ok = ca.logic_and(ok, casadi_finite(ca.sum1(x_post) + ca.sum1(ca.vec(P_post))))
    outs = [ca.cse(o) for o in (x_post, P_post, piv_P, piv_S, ok)]
    return ca.Function(name, [x, P, y, M, Rinv], outs,
                       ["x", "P", "y", "M", "Rinv"], ["x_post", "P_post", "pivot_P",
                                                     "pivot_S", "ok"])


def fused_predict(propagator: ca.Function, n: int, name: str) -> ca.Function:
    """SX Function (x, u, p, Ts, P, Q) -> (x_next, P_next, A, norm1, ok) named ``name``:
    the time update of Eq 71 (corrected) of an ``n``-state filter in one call, i.e.
    ``propagator`` ((x, u, p, Ts) -> (x_next, A_d, A, norm1), :func:`_propagator` or
    the offset-free filter's) with ``P_next = A_d P A_d' + Q`` appended (lower triangle
    computed, mirrored) and common subexpressions merged (``ca.cse``: identical
    operations only, same arithmetic). ``P_next`` uses the Taylor ``A_d``: ``ok`` is 1
    only when ``norm1 <= EXPM_TAYLOR_MAX`` and x_next and A are finite; else the caller
    recomputes on its NumPy path (``scipy.linalg.expm``, the error)."""
    x, u, p, Ts = ca.SX.sym("x", n), ca.SX.sym("u", NU), ca.SX.sym("p", NP), ca.SX.sym("Ts")
    P, Q = ca.SX.sym("P", n, n), ca.SX.sym("Q", n, n)
    xn, Ad, A, norm1 = propagator(x, u, p, Ts)
    Pn = _symmetric_product(ca.mtimes(Ad, P), Ad.T, n) + 0.5 * (Q + Q.T)
    ok = ca.logic_and(norm1 <= EXPM_TAYLOR_MAX,
                      casadi_finite(ca.sum1(xn) + ca.sum1(ca.vec(A))))
    outs = [ca.cse(o) for o in (xn, Pn, A, norm1, ok)]
    return ca.Function(name, [x, u, p, Ts, P, Q], outs,
                       ["x", "u", "p", "Ts", "P", "Q"], ["x_next", "P_next", "A", "norm1",
                                                         "ok"])


#: What evaluates the fused update and predict (``HInfKalmanFilter.evaluation``).
EVAL_COMPILED, EVAL_VM, EVAL_NUMPY = "compiled C", "CasADi VM", "NumPy/LAPACK"


def compile_fused(update: ca.Function, predict: ca.Function, library: str, compiled: bool):
    """(update, predict, evaluation): the two fused Functions compiled to C in one
    library named ``library`` (``crane_ctrl.compiled``, built once per machine; the same
    SX operations, so the same results as the VM), or, with ``compiled=False`` or when
    compiling fails, the SX Functions themselves (CasADi's VM) and the reason."""
    if not compiled:
        return update, predict, EVAL_VM
    try:
        upd_c, pred_c = compiled_c.compiled_functions([update, predict], library,
                                                       compiled_c.FAST_OPT_FLAGS)
    except CBackendError as e:  # no compiler, a failed build: the VM, same values
        return update, predict, f"{EVAL_VM} (not compiled: {e})"
    return upd_c, pred_c, EVAL_COMPILED


@lru_cache(maxsize=None)
def _fused_functions(substeps: int, compiled: bool):
    """(update, predict, evaluation) of :class:`HInfKalmanFilter` (:func:`compile_fused`
    of the 6-state :func:`fused_update` and :func:`fused_predict`)."""
    return compile_fused(fused_update(NX, "hkf_fused_update"),
                         fused_predict(_propagator(substeps), NX, "hkf_fused_predict"),
                         "hkf_fused", compiled)


def filter_arguments(params, settings, Ts, on_failure):
    """Validate the constructor arguments every filter takes (this one, the C
    filter, the offset-free filter). Returns ``(p (4,), settings, Ts)``."""
    if isinstance(params, Params):
        p = params.vector()
    else:
        p = as_vector(params, NP, "params")
        if np.any(p <= 0):
            raise ValueError(f"params must be positive; got {p.tolist()}")
    if settings is None:
        settings = FilterSettings()
    if not isinstance(settings, FilterSettings):
        raise ValueError(f"settings must be a FilterSettings; got {type(settings).__name__}")
    try:
        Ts_f = float(Ts)
    except (TypeError, ValueError):
        raise ValueError(f"Ts must be a number; got {Ts!r}") from None
    if not (np.isfinite(Ts_f) and Ts_f > 0):
        raise ValueError(f"Ts must be finite and > 0; got {Ts!r}")
    check_choice("on_failure", on_failure, RICCATI_POLICIES)
    return p, settings, Ts_f


class HInfKalmanFilter:
    """H-infinity Kalman filter of Eqs 70-71 measuring x1, x3, x5.

    Parameters
    ----------
    params : Params or (4,) array_like
        The filter's model parameters p = [M, m, L3, g].
    x0_hat : (6,) array_like
        Initial (prior) estimate xhat^-(0).
    settings : FilterSettings, optional
        Tuning; defaults documented on :class:`FilterSettings`.
    Ts : float, default 0.01
        Sampling period (s), > 0.
    on_failure : {"raise", "hold"}, default "raise"
        What to do when the positivity condition fails at a step: raise
        :class:`~crane_ctrl.errors.FilterError`, or use theta_bar = 0 for that
        step and record the step index in ``fallback_steps``.
    fused : bool, default True
        Evaluate :meth:`update` and :meth:`predict` as one CasADi call each
        (:func:`fused_update`, :func:`fused_predict`, bound once to preallocated
        arrays) instead of NumPy/LAPACK operations and the propagator call. Same
        arithmetic up to summation order: equal to the NumPy path to 1e-12 along a
        trajectory (tests/test_hkf.py). A step whose Cholesky test fails, whose result
        is not finite, or whose ``||A Ts||_1`` exceeds ``EXPM_TAYLOR_MAX`` is redone on
        the NumPy path, which raises or falls back exactly as with ``fused=False``.
    compiled : bool, default True
        With ``fused``: evaluate the two fused Functions compiled to C
        (``crane_ctrl.compiled``, built once per machine and cached), else, or when
        no C compiler works, in CasADi's VM (the same SX operations either way).

    Attributes
    ----------
    x_hat : (6,) ndarray
        Current estimate: corrected after :meth:`update`, predicted after :meth:`predict`.
    P : (6, 6) ndarray
        Current covariance: posterior ``P^- D`` after update, ``P^-`` after predict.
    fallback_steps : list of int
        Steps where theta_bar = 0 was used (``on_failure="hold"``).
    evaluation : str
        What evaluates update and predict: ``EVAL_COMPILED``, ``EVAL_VM`` (with the
        reason when compiling failed) or ``EVAL_NUMPY`` (``fused=False``).

    Notes
    -----
    Call order per sample: ``xhat = f.update(y, k)`` then ``f.predict(u)``. (The
    control step needs ``xhat`` before ``u`` exists, so update and predict of one
    sample cannot be one call; the fused path makes each of them one.)
    Each ``update`` applies the H-infinity inflation ``- theta_bar W`` once, so
    call it once per sample (repeated updates without a prediction shrink the
    admissible margin by ``theta_bar`` each time).
    """

    def __init__(self, params, x0_hat, settings: FilterSettings | None = None, Ts: float = 0.01,
                 on_failure: str = "raise", *, fused: bool = True, compiled: bool = True):
        self._p, settings, Ts_f = filter_arguments(params, settings, Ts, on_failure)
        for name, flag in (("fused", fused), ("compiled", compiled)):
            if not isinstance(flag, bool):
                raise ValueError(f"{name} must be True or False; got {flag!r}")
        self.fused = fused
        self.compiled = compiled
        self.settings = settings
        self.Ts = Ts_f
        self.on_failure = on_failure
        self.x_hat = np.array(as_vector(x0_hat, NX, "x0_hat"))
        self.P = np.array(settings.P0)
        self.fallback_steps: list[int] = []
        self._Q = settings.process_covariance(Ts_f)
        R = settings.measurement_covariance()
        self._R = R
        # C' R^-1 C (Eq 70), constant; R^-1 C'... computed once.
        Rinv = np.linalg.inv(R)
        self._CtRinv = C_MEAS.T @ Rinv
        self._CtRinvC = self._CtRinv @ C_MEAS
        self._M_theta = self._CtRinvC - settings.theta_bar * settings.W
        self._I = np.eye(NX)
        self._make_buffers()

    def _make_buffers(self):
        # Preallocated in/out arrays bound to a CasADi FunctionBuffer (see _propagator).
        self._buf_in = [np.zeros(NX), np.zeros(NU), np.array(self._p, dtype=float),
                        np.array([self.Ts])]
        self._buf_out = [np.zeros(NX), np.zeros(NX * NX), np.zeros(NX * NX), np.zeros(1)]
        self._prop_buf, self._prop_eval = bind_buffer(_propagator(self.settings.substeps),
                                                       self._buf_in, self._buf_out)
        # The fused update and predict (one CasADi call each), bound the same way.
        # Matrices are column-major in CasADi; P, M, Q, R^-1 are symmetric. The
        # per-sample inputs of each are one array (one concatenation per call).
        self._upd_head = np.zeros(NX + NX * NX + NY)  # x, P, y
        self._upd_in = [*split_views(self._upd_head, (NX, NX * NX, NY)),
                        np.array(self._M_theta, dtype=float).ravel(order="F"),
                        np.linalg.inv(self._R).ravel(order="F")]
        # outputs x, P (contiguous: one copy), the two pivots, ok
        self._upd_flat = np.zeros(NX + NX * NX + 3)
        self._upd_xP = self._upd_flat[:NX + NX * NX]
        self._upd_out = split_views(self._upd_flat, (NX, NX * NX, 1, 1, 1))
        self._upd_ok = self._upd_out[-1]
        # (fused=False never calls them: the VM Functions, nothing compiled)
        upd, pred, evaluation = _fused_functions(self.settings.substeps,
                                                 self.compiled and self.fused)
        self.evaluation = evaluation if self.fused else EVAL_NUMPY
        self._upd_buf, self._upd_eval = bind_buffer(upd, self._upd_in, self._upd_out)
        self._pred_head = np.zeros(NX + NU + NX * NX)  # x, u, P
        pred_x, pred_u, pred_P = split_views(self._pred_head, (NX, NU, NX * NX))
        self._pred_in = [pred_x, pred_u, self._buf_in[2], self._buf_in[3], pred_P,
                         np.array(self._Q, dtype=float).ravel(order="F")]
        # outputs x, P contiguous (one copy), the Jacobian A, ||A Ts||_1, ok
        self._pred_flat = np.zeros(NX + 2 * NX * NX + 2)
        self._pred_xP = self._pred_flat[:NX + NX * NX]
        self._pred_out = split_views(self._pred_flat, (NX, NX * NX, NX * NX, 1, 1))
        self._pred_ok = self._pred_out[-1]
        self._pred_buf, self._pred_eval = bind_buffer(pred, self._pred_in, self._pred_out)

    def __getstate__(self):
        state = self.__dict__.copy()
        for key in ("_buf_in", "_buf_out", "_prop_eval", "_prop_buf", "_upd_head", "_upd_in",
                    "_upd_out", "_upd_flat", "_upd_xP", "_upd_ok", "_upd_buf", "_upd_eval",
                    "_pred_head", "_pred_in", "_pred_out", "_pred_flat", "_pred_xP",
                    "_pred_ok", "_pred_buf", "_pred_eval"):
            state.pop(key, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._make_buffers()

    # -- measurement update, Eq 70 ------------------------------------------------
    def update(self, y, k: int) -> np.ndarray:
        """Measurement update (Eq 70) with y = [x1, x3, x5] + noise at step k.

        Parameters
        ----------
        y : (3,) array_like
            Measurement at step k.
        k : int
            Step index (used in error messages and ``fallback_steps``).

        Returns
        -------
        (6,) ndarray
            Corrected estimate xhat(k) (also stored as ``x_hat``; ``P`` becomes
            the posterior ``P^-(k) D(k)``).

        Raises
        ------
        FilterError
            If ``P^-(k)^-1 - theta_bar W + C'R^-1 C`` is not positive definite
            and ``on_failure="raise"``; ``.step`` and ``.theta_bar`` are set.
        InputError
            ``y`` not 3 real finite numbers within ``Y_MAX`` (`check_measurement`).
        """
        # the fused call only for a float64 (3,) y and an int k; its "ok" output says
        # whether check_measurement accepts y (|y_i| <= Y_MAX; a NaN fails), both
        # Cholesky factorisations exist (the NumPy path's test) and the result is
        # finite. Anything else goes the NumPy way below, which validates y, raises or
        # falls back exactly as without the fused call.
        if self.fused and y.__class__ is np.ndarray and y.shape == (NY,) \
                and y.dtype == np.float64 and k.__class__ is int:
            np.concatenate((self.x_hat, self.P.ravel(), y), out=self._upd_head)
            self._upd_eval()
            if self._upd_ok[0] == 1.0:
                xP = self._upd_xP.copy()  # x_hat and P: views of one fresh array
                self.x_hat = xP[:NX]
                self.P = xP[NX:].reshape(NX, NX)
                return xP[:NX].copy()
        y = check_measurement(y)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise ValueError(f"k must be an integer step index; got {k!r}")
        return self._update_numpy(y, int(k))

    def _update_numpy(self, y, k: int) -> np.ndarray:
        """The update of :meth:`update` in NumPy/LAPACK (validated y, int k)."""
        # P^-(k) = L L' (LAPACK potrf; info > 0: not positive definite).
        L, info = lapack.dpotrf(self.P, lower=1, clean=1)
        if info != 0:
            raise FilterError(f"predicted covariance P^-({k}) is not positive definite "
                              f"(theta_bar = {self.settings.theta_bar})",
                              theta_bar=self.settings.theta_bar, step=k)
        Lc, info, S = condition_factor(L, self._M_theta, self._I)
        if info != 0:
            if self.on_failure == "raise":
                eig = float(np.linalg.eigvalsh(S)[0])
                raise FilterError(
                    f"H-infinity filter condition failed at step {k}: "
                    f"P^-({k})^-1 - theta_bar W + C'R^-1 C is not positive definite for "
                    f"theta_bar = {self.settings.theta_bar} (smallest eigenvalue of the "
                    f"P^-({k})-scaled matrix {eig:.3g}); lower theta_bar or use "
                    f"on_failure='hold'",
                    theta_bar=self.settings.theta_bar, step=k)
            self.fallback_steps.append(k)
            # theta_bar = 0: I + (PSD) is always PD
            Lc, info, _ = condition_factor(L, self._CtRinvC, self._I)
        P_post = posterior_covariance(L, Lc)
        K = P_post @ self._CtRinv  # K = P^- D C' R^-1 (Eq 70)
        innovation = y - C_MEAS @ self.x_hat
        self.x_hat = self.x_hat + K @ innovation
        self.P = P_post
        return self.x_hat.copy()

    # -- time update, Eq 71 (corrected) -------------------------------------------
    def predict(self, u) -> None:
        """Time update (Eq 71) with u held over [k Ts, (k+1) Ts].

        The estimate is propagated by the nonlinear model (``substeps`` RK4
        steps); ``P^-(k+1) = A_d P A_d' + Q`` with ``A_d = expm(A Ts)`` and A the
        Jacobian at (xhat(k), u(k)).

        Parameters
        ----------
        u : (2,) array_like
            Input [F1, F2] (N) applied over the coming sample.

        Raises
        ------
        FilterError
            The propagated estimate, the Jacobian or the covariance is not finite
            (x_hat and P are left unchanged).
        InputError
            ``u`` not 2 real finite numbers.
        """
        if self.fused and u.__class__ is np.ndarray and u.shape == (NU,) \
                and u.dtype == np.float64:
            np.concatenate((self.x_hat, u, self.P.ravel()), out=self._pred_head)
            self._pred_eval()
            if self._pred_ok[0] == 1.0:  # ||A Ts||_1 <= EXPM_TAYLOR_MAX, x_next and A finite
                xP = self._pred_xP.copy()  # x_hat and P: views of one fresh array
                self.x_hat = xP[:NX]
                self.P = xP[NX:].reshape(NX, NX)
                return
            # beyond the Taylor bound, or not finite (also from a non-finite u): the
            # NumPy path (validates u; scipy expm; the error)
        u = as_vector(u, NU, "u")
        self._buf_in[0][:] = self.x_hat
        self._buf_in[1][:] = u
        self._prop_eval()
        xn = self._buf_out[0].copy()
        if not (np.isfinite(xn.sum()) and np.isfinite(self._buf_out[2].sum())):
            raise FilterError(f"propagated estimate is not finite: {xn.tolist()} "
                              f"(from x_hat = {self.x_hat.tolist()}, u = {u.tolist()})",
                              theta_bar=self.settings.theta_bar)
        # CasADi is column-major
        self.P = propagated_covariance(
            self.P, self._Q, self._buf_out[1].reshape(NX, NX, order="F"),
            self._buf_out[2].reshape(NX, NX, order="F"), self._buf_out[3][0], self.Ts,
            estimate=self.x_hat, u=u, name="x_hat", theta_bar=self.settings.theta_bar)
        self.x_hat = xn

    @property
    def R(self) -> np.ndarray:
        """Measurement covariance used by the filter (3, 3)."""
        return self._R.copy()

    @property
    def Q(self) -> np.ndarray:
        """Process covariance used by the filter (6, 6)."""
        return self._Q.copy()


def measure(x_true, rng: np.random.Generator, std) -> np.ndarray:
    """Noisy measurement y = [x1, x3, x5] + N(0, diag(std^2)), (3,).

    Parameters
    ----------
    x_true : (6,) array_like
        True state.
    rng : numpy.random.Generator
        Seeded generator, e.g. ``np.random.default_rng(seed)``; reproducible.
    std : (3,) array_like
        Noise standard deviations (m, m, rad), >= 0 (zeros give exact measurements).
    """
    x, std = measure_arguments(x_true, rng, std)
    return measure_unchecked(x, rng, std)


def measure_arguments(x_true, rng, std):
    """``(x, std)`` as float64 arrays (6,) and (3,), checked as :func:`measure` checks
    them (InputError / ValueError naming the argument), ``rng`` too."""
    x = as_vector(x_true, NX, "x_true")
    std = as_vector(std, NY, "std")
    if (std < 0).any():
        raise ValueError(f"std must be >= 0; got {std.tolist()}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator; got {type(rng).__name__}")
    return x, std


def measure_unchecked(x, rng, std) -> np.ndarray:
    """:func:`measure` without its checks, for arguments :func:`measure_arguments` has
    passed (the closed loop checks std and rng once, and its plant state is finite by
    construction; the checks cost more than the draw)."""
    return C_MEAS @ x + std * rng.standard_normal(NY)


def estimation_rmse(x_true, x_hat) -> np.ndarray:
    """Per-state RMSE of the estimates (the paper's Table III), (6,).

    Parameters
    ----------
    x_true, x_hat : (N, 6) array_like
        True states and estimates, one row per sample, N >= 1.
    """
    xt = np.asarray(x_true, dtype=float)
    xh = np.asarray(x_hat, dtype=float)
    if xt.ndim != 2 or xt.shape[1] != NX or xt.shape[0] < 1:
        raise ValueError(f"x_true must have shape (N, 6) with N >= 1; got {xt.shape}")
    if xh.shape != xt.shape:
        raise ValueError(f"x_hat must have the shape of x_true {xt.shape}; got {xh.shape}")
    for name, arr in (("x_true", xt), ("x_hat", xh)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    return np.sqrt(np.mean((xt - xh) ** 2, axis=0))
