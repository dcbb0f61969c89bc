"""Baseline controllers for the comparison of Section 6: LQR and nonlinear MPC.

Both implement the interface of :class:`crane_ctrl.loop.HinfController`
(``step(x_hat, u_prev, x_d, u_ff, k, t) -> u`` and the attributes ``K``,
``failures``, ``stats``, ``name``), so ``loop.run_loop(..., controller=...)``
runs them on the same plant, filter, feedforward and scenarios.

LQR (``LQRController``)
    One gain per target, computed at the target equilibrium
    ``(x_d, u_eq = [0, (M + m) g])`` by ``scipy.linalg.solve_continuous_are``
    with the H-infinity tuning's Q and ``R = (r/2) I``:  ``K = R^-1 B'P``.
    ``R = r/2`` because the paper's Eq 49 has the input term ``(2/r) B B'``
    = ``B R^-1 B'``, so Eq 49 tends to this CARE as rho -> infinity: the LQR is
    the same cost with the disturbance player removed. Note the paper applies
    ``K = (1/r) B'P`` (half the standard gain, Eq 48); the LQR baseline uses the
    standard ``R^-1 B'P`` ("what most people would try first"). The law is
    ``u = u_ff - K (x_hat - x_d)`` with the loop's feedforward (gravity at rest).

Nonlinear MPC (``NMPCController``)
    Multiple shooting on the generated model (``rk4_step``), IPOPT through
    ``casadi.nlpsol`` (SX graph, exact Hessian). Defaults: N = 30 intervals of
    dt = 0.05 s (a 1.5 s horizon, about 1.5 swing periods), 2 RK4 substeps per
    interval, stage cost ``dt [(x - x_d)'Q(x - x_d) + (u - u_ff)'R(u - u_ff)]``
    with the H-infinity Q and R = (r/2) I, terminal cost ``(x_N - x_d)' P (x_N - x_d)``
    with P the LQR Riccati solution at the target (the infinite-horizon
    cost-to-go of the linearised problem). Input bounds: the cable tensions
    ``T = E(x_R, y_R)^-1 u`` within ``[T_min, T_max]`` of
    :class:`crane_ctrl.cables.CableGeometry`, with the 2x2 tension map E frozen
    at the current cart position for the whole horizon (``bounds="cables"``),
    or the box ``|F1| <= 40 N, 0 <= F2 <= 60 N`` (``bounds="box"``), or none.
    Warm start: the previous primal solution shifted by Ts (linear interpolation
    on the grid) and the previous multipliers. Offset-free tracking: with
    ``LoopConfig(offset_free=True)`` the loop hands the disturbance estimate to
    ``set_disturbance(d_hat)`` before each step and the plan's model becomes
    ``rk4(X, U + d_hat)`` (d_hat held over the horizon), consistent with the
    feedforward ``u_ff - d_hat`` it receives; without it the plan would fight the
    feedforward and keep the weight offset. Every sample where IPOPT does not
    report ``Solve_Succeeded`` / ``Solved_To_Acceptable_Level`` is appended to
    ``failures`` and the controller applies the last successful plan's input for
    the current time (it always returns a finite u).
"""

import time

import casadi as ca
import numpy as np
import scipy.linalg as sla

from . import model
from .errors import RiccatiError
from .model import NU, NX, Params, as_vector
from .tension import ProjectsInput

BOX_BOUNDS = ((-40.0, 40.0), (0.0, 60.0))  # (F1 lo, hi), (F2 lo, hi) in N
BOUND_MODES = ("cables", "box", "none")
IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def lqr_gain(A, B, Q, R):
    """Continuous-time LQR: P from the CARE A'P + PA - PBR^-1B'P + Q = 0, K = R^-1 B'P.

    Parameters
    ----------
    A : (n, n) array_like;  B : (n, m) array_like;  Q : (n, n) PSD;  R : (m, m) PD

    Returns
    -------
    K : (m, n) ndarray;  P : (n, n) ndarray

    Raises
    ------
    RiccatiError
        If SciPy finds no stabilising solution or A - BK is not Hurwitz.
    """
    A, B, Q, R = (np.asarray(a, dtype=float) for a in (A, B, Q, R))
    n, m = B.shape
    if A.shape != (n, n) or Q.shape != (n, n) or R.shape != (m, m):
        raise ValueError(f"lqr_gain: shapes A {A.shape}, B {B.shape}, Q {Q.shape}, R {R.shape} "
                         "do not match")
    try:
        P = sla.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise RiccatiError(f"LQR Riccati equation has no stabilising solution: {exc}") from None
    K = np.linalg.solve(R, B.T @ P)
    eigs = np.linalg.eigvals(A - B @ K)
    if not np.all(eigs.real < 0):
        raise RiccatiError(f"LQR closed loop not Hurwitz: max Re(eig) = {eigs.real.max():.3g}")
    return K, P


def _R_of(tuning) -> np.ndarray:
    return 0.5 * tuning.r * np.eye(NU)  # R = (r/2) I, the rho -> inf limit of Eq 49


class LQRController(ProjectsInput):
    """Fixed-gain LQR at the target equilibrium, recomputed (cached) per target.

    Parameters
    ----------
    params : Params (the controller's model)
    tuning : loop.Tuning (Q and r are used; rho and L are not)
    R : (2, 2) array_like, optional; default (r/2) I (see module notes)
    """

    name = "lqr"
    CACHE_SIZE = 4096

    def __init__(self, params: Params, tuning, *, R=None):
        self.params = params
        self.p = params.vector()
        self.Q = np.asarray(tuning.Q, dtype=float)
        self.R = _R_of(tuning) if R is None else np.asarray(R, dtype=float)
        if self.R.shape != (NU, NU):
            raise ValueError(f"R must have shape (2, 2); got {self.R.shape}")
        self.K = None
        self.P = None
        self.failures = []
        self.projected = []  # samples where the tension projection acted (ProjectsInput)
        self.stats = {"gain_computations": 0}
        self._cache = {}

    def gain(self, x_d) -> tuple:
        """(K (2, 6), P (6, 6)) at the equilibrium (x_d, [0, (M + m) g])."""
        x_d = as_vector(x_d, NX, "x_d")
        key = tuple(np.round(x_d, 12))
        if key not in self._cache:
            A, B = model.linearize(x_d, model.holding_input(x_d, self.params), self.p)
            if len(self._cache) >= self.CACHE_SIZE:
                self._cache.clear()
            self._cache[key] = lqr_gain(A, B, self.Q, self.R)
            self.stats["gain_computations"] += 1
        return self._cache[key]

    def step(self, x_hat, u_prev, x_d, u_ff, k: int, t: float = 0.0) -> np.ndarray:
        """u = u_ff - K (x_hat - x_d), K the LQR gain of the linearisation at x_d, then the
        tension projection if set (``set_tension_projection``); (2,)."""
        self.K, self.P = self.gain(x_d)
        u = np.asarray(u_ff, dtype=float) - self.K @ (np.asarray(x_hat) - np.asarray(x_d))
        return self.project_input(x_hat, u, k)


def tension_map_inverse(x_R: float, y_R: float, geom=None) -> np.ndarray:
    """E^-1 (2, 2) with u = E T, E = [e1 e2] the unit vectors cart -> motors, so T = E^-1 u.

    Raises WorkspaceError (from crane_ctrl.cables) where the cables are aligned.
    """
    from . import cables

    geom = geom or cables.CableGeometry()
    # Columns of E^-1 are the tensions for unit forces along x and y.
    c1 = cables.tensions(x_R, y_R, np.array([1.0, 0.0]), geom)
    c2 = cables.tensions(x_R, y_R, np.array([0.0, 1.0]), geom)
    return np.array([[c1[0], c2[0]], [c1[1], c2[1]]])


class NMPCController(ProjectsInput):
    """Nonlinear MPC: multiple shooting + IPOPT (see module notes for the problem).

    Parameters
    ----------
    params : Params (the controller's model);  tuning : loop.Tuning (Q, r)
    Ts : float, the loop's sample period (used for the warm-start shift)
    N : int, intervals;  dt : float, interval length (s);  substeps : RK4 steps per interval
    bounds : "cables" (tension limits, frozen map), "box" (BOX_BOUNDS) or "none"
    geom : cables.CableGeometry or None (default geometry)
    max_iter : IPOPT iteration limit per sample
    """

    name = "nmpc"

    def __init__(self, params: Params, tuning, *, Ts: float = 0.01, N: int = 30,
                 dt: float = 0.05, substeps: int = 2, bounds: str = "cables", geom=None,
                 max_iter: int = 100, tol: float = 1e-8):
        if bounds not in BOUND_MODES:
            raise ValueError(f"bounds must be one of {BOUND_MODES}; got {bounds!r}")
        if int(N) != N or N < 2:
            raise ValueError(f"N must be an integer >= 2; got {N!r}")
        for nm, v in (("Ts", Ts), ("dt", dt)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{nm} must be a finite positive number; got {v!r}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a positive integer; got {substeps!r}")
        if bounds == "cables":
            from . import cables

            geom = geom or cables.CableGeometry()
        self.params, self.p = params, params.vector()
        self.Q = np.asarray(tuning.Q, dtype=float)
        self.R = _R_of(tuning)
        self.Ts, self.N, self.dt, self.substeps = float(Ts), int(N), float(dt), int(substeps)
        self.bounds, self.geom = bounds, geom
        self.lqr = LQRController(params, tuning)
        self.K = None
        self.failures = []
        self.projected = []  # samples where the tension projection acted (ProjectsInput)
        self.stats = {"solve_times": [], "iterations": [], "acceptable": 0, "solves": 0}
        self._d = np.zeros(NU)
        self._build(max_iter, tol)
        self._w = None      # last primal solution (from a successful solve)
        self._lam_g = None
        self._lam_x = None
        self._plan_age = 0  # samples since the last successful plan

    def set_disturbance(self, d_hat) -> None:
        """Input disturbance estimate (2,) N for the next plans (``offsetfree``): the
        prediction model is ``rk4(x, u + d_hat)``."""
        d = as_vector(d_hat, NU, "d_hat")
        if not np.all(np.isfinite(d)):
            raise ValueError(f"d_hat must be finite; got {d.tolist()}")
        self._d = d.copy()

    # -- the NLP -------------------------------------------------------------
    def _build(self, max_iter, tol):
        N, nx, nu = self.N, NX, NU
        self.nlp_dict, self.n_w = build_nlp(self.p, self.Q, self.R, N=N, dt=self.dt,
                                             substeps=self.substeps)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol)}
        self.solver = ca.nlpsol("nmpc", "ipopt", self.nlp_dict, opts)
        self.n_g = self.nlp_dict["g"].shape[0]
        self._ix = np.arange((N + 1) * nx).reshape(N + 1, nx)
        self._iu = (N + 1) * nx + np.arange(N * nu).reshape(N, nu)

    def _input_bounds(self, x_hat):
        """(lbg, ubg) of the tension rows and (lbx, ubx) for u, at the current position."""
        N = self.N
        lbx, ubx = np.full(self.n_w, -np.inf), np.full(self.n_w, np.inf)
        lbt, ubt = np.full(2 * N, -np.inf), np.full(2 * N, np.inf)
        Einv = np.eye(2)
        if self.bounds == "box":
            for i, (lo, hi) in enumerate(BOX_BOUNDS):
                lbx[self._iu[:, i]], ubx[self._iu[:, i]] = lo, hi
        elif self.bounds == "cables":
            Einv = tension_map_inverse(x_hat[0], x_hat[2], self.geom)
            lbt[:], ubt[:] = self.geom.T_min, self.geom.T_max
        return lbx, ubx, lbt, ubt, Einv

    def _guess(self, x_hat, x_d, u_ref):
        """Warm start: previous solution shifted by Ts on the dt grid, else a constant guess."""
        if self._w is None:
            w = np.empty(self.n_w)
            w[self._ix] = x_hat
            w[self._iu] = u_ref
            return w, None, None
        X, U = self._w[self._ix], self._w[self._iu]
        s = self.Ts / self.dt
        tx = np.arange(self.N + 1) + s
        tu = np.arange(self.N) + s
        Xs = np.stack([np.interp(tx, np.arange(self.N + 1), X[:, i]) for i in range(NX)], 1)
        Us = np.stack([np.interp(tu, np.arange(self.N), U[:, i]) for i in range(NU)], 1)
        Xs[0] = x_hat
        w = np.empty(self.n_w)
        w[self._ix], w[self._iu] = Xs, Us
        return w, self._lam_x, self._lam_g

    def _plan_input(self):
        """Input of the last successful plan at the current time (held at its end)."""
        t_plan = self._plan_age * self.Ts
        j = min(int(t_plan // self.dt), self.N - 1)
        return self._w[self._iu[j]].copy()

    def step(self, x_hat, u_prev, x_d, u_ff, k: int, t: float = 0.0) -> np.ndarray:
        """u of the first move of the NMPC plan from x_hat (with d_hat if set), then the
        tension projection if set (``set_tension_projection``: the plan's tension bounds
        use the map frozen at x_hat); (2,)."""
        return self.project_input(x_hat, self._plan_step(x_hat, x_d, u_ff, k, t), k)

    def _plan_step(self, x_hat, x_d, u_ff, k: int, t: float) -> np.ndarray:
        """The plan's first move (or the documented fallback on an IPOPT failure)."""
        x_hat = as_vector(x_hat, NX, "x_hat")
        x_d = as_vector(x_d, NX, "x_d")
        u_ref = as_vector(u_ff, NU, "u_ff")
        self.K, P_f = self.lqr.gain(x_d)  # terminal weight; K reported as the local LQR gain
        lbx, ubx, lbt, ubt, Einv = self._input_bounds(x_hat)
        nx = NX
        # g = [X0 - x0 (6); defects (6N); tensions (2N)]
        lbg = np.concatenate([np.zeros(nx * (self.N + 1)), lbt])
        ubg = np.concatenate([np.zeros(nx * (self.N + 1)), ubt])
        par = np.concatenate([x_hat, x_d, u_ref, Einv.reshape(-1, order="F"),
                              P_f.reshape(-1, order="F"), self._d])
        w0, lam_x, lam_g = self._guess(x_hat, x_d, u_ref)
        args = {"x0": w0, "p": par, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if lam_x is not None:
            args["lam_x0"], args["lam_g0"] = lam_x, lam_g
        tic = time.perf_counter()
        sol = self.solver(**args)
        self.stats["solve_times"].append(time.perf_counter() - tic)
        st = self.solver.stats()
        self.stats["solves"] += 1
        self.stats["iterations"].append(int(st.get("iter_count", -1)))
        status = st.get("return_status", "unknown")
        w = np.asarray(sol["x"]).ravel()
        if status in IPOPT_OK and np.all(np.isfinite(w)):
            self.stats["acceptable"] += status != "Solve_Succeeded"
            self._w = w
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
            self._plan_age = 0
            return w[self._iu[0]].copy()
        # Not converged: flag it and apply the last good plan's next input.
        self._plan_age += 1
        if self._w is not None:
            u = self._plan_input()
            fallback = "last plan"
        elif np.all(np.isfinite(w[self._iu[0]])):
            u = w[self._iu[0]].copy()
            fallback = "unconverged iterate (no previous plan)"
        else:
            u = u_ref.copy()
            fallback = "feedforward (no previous plan)"
        self.failures.append({"k": int(k), "t": float(t),
                              "message": f"IPOPT {status} after {st.get('iter_count')} "
                                         f"iterations; applied {fallback} input "
                                         f"{np.round(u, 4).tolist()}"})
        return u


def build_nlp(p, Q, R, *, N: int, dt: float, substeps: int):
    """The NMPC's NLP as an ``nlpsol`` dict (SX), and the number of decision variables.

    Decision vector ``w = [X_0 .. X_N (6 each), U_0 .. U_{N-1} (2 each)]``;
    parameter ``par = [x0 (6), x_d (6), u_ref (2), vec(E^-1) (4), vec(P_f) (36),
    d (2)]`` (column-major); constraints ``g = [X_0 - x0; X_{j+1} - F(X_j, U_j + d);
    E^-1 U_j]`` (the tensions bound the applied force U).
    """
    rk4 = model.function("rk4_step")
    nx, nu = NX, NU
    X = ca.SX.sym("X", nx, N + 1)
    U = ca.SX.sym("U", nu, N)
    par = ca.SX.sym("par", 2 * nx + nu + 4 + nx * nx + nu)
    x0, xd, uref = par[0:nx], par[nx:2 * nx], par[2 * nx:2 * nx + nu]
    o = 2 * nx + nu
    Einv = ca.reshape(par[o:o + 4], 2, 2)
    Pf = ca.reshape(par[o + 4:o + 4 + nx * nx], nx, nx)
    d = par[o + 4 + nx * nx:]
    pv = ca.DM(np.asarray(p, dtype=float))
    Qd, Rd = ca.DM(Q), ca.DM(R)
    h = dt / substeps
    J = 0
    g = [X[:, 0] - x0]
    for j in range(N):
        e, du = X[:, j] - xd, U[:, j] - uref
        J += dt * (ca.mtimes([e.T, Qd, e]) + ca.mtimes([du.T, Rd, du]))
        xn = X[:, j]
        for _ in range(substeps):
            xn = rk4(xn, U[:, j] + d, pv, h)
        g.append(X[:, j + 1] - xn)
    eN = X[:, N] - xd
    J += ca.mtimes([eN.T, Pf, eN])
    g += [ca.mtimes(Einv, U[:, j]) for j in range(N)]
    w = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1))
    return {"x": w, "f": J, "g": ca.vertcat(*g), "p": par}, int(w.shape[0])
