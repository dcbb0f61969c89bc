"""The one H-infinity controller contract, and the reference backend.

:class:`HinfControllerBase` owns everything a backend must not re-implement:
the rho schedule, the policy on a sample with no valid Riccati solution
(``raise``, or ``hold`` the last gain and record the sample in ``failures``),
the solver counts (``stats``), the model parameters (``set_params``) and the
control law on a held sample, u = u_ff - K (x_hat - x_d) (Eq 48 plus feedforward).

A backend supplies only the numbers (like ``scipy.integrate.OdeSolver`` and its
``_step_impl``):

- ``_load(x_hat, u_prev, x_d, u_ff)``: validate and keep the inputs;
- ``_solve(rho, k)``: linearise at (x_hat, u_prev) (Eqs 33-34), solve Eq 49, set
  ``self.K`` / ``self.P`` and return u, or raise ``RiccatiError``;
- ``_law()``: u from the kept inputs and the current K (the held-gain sample).

Backends: :class:`ReferenceHinfController` here (SciPy-checked
``hinf.solve_hinf_are``), ``fast.FastHinfController`` (fused CasADi step),
``cbackend.CHinfController`` (the C step); the table is ``crane_ctrl.backends``.
"""

import math

import numpy as np

from . import model
from .errors import RiccatiError
from .hinf import solve_hinf_are
from .model import NU, NX, Params, as_vector
from .settings import RICCATI_POLICIES, check_choice, check_rho_backoff, check_rho_fallback
from .tension import ProjectsInput


class HinfControllerBase(ProjectsInput):
    """Per-sample logic shared by every H-infinity backend.

    Parameters
    ----------
    params : Params, the controller's model p = [M, m, L3, g]
    tuning : settings.Tuning (Q, r, rho, L)
    policy : "raise" or "hold" (see module docstring)
    warm_start : bool, start the solve from the last P (backend-specific solver)
    rho_schedule : optional callable k -> rho (tests force infeasible rho mid-run)

    Attributes
    ----------
    p : (4,) float array, the model parameters used by the next solve
    K : (2, 6) array or None;  P : (6, 6) array or None (the last valid solution)
    failures : list of {k, t, message, ...}: the held samples
    stats : dict of solver counts (a copy; see each backend)
    """

    name = "hinf"

    def __init__(self, params: Params, tuning, *, policy: str = "raise",
                 warm_start: bool = True, rho_schedule=None):
        check_choice("policy", policy, RICCATI_POLICIES)
        if not isinstance(params, Params):
            raise ValueError(f"params must be a Params; got {type(params).__name__}")
        self.params = params
        self.p = params.vector()
        self.tuning = tuning
        self.policy = policy
        self.warm_start = bool(warm_start)
        self.rho_schedule = rho_schedule
        self.K = None
        self.P = None
        self.failures = []
        self.projection = None  # tension.TensionProjection or None (set_tension_projection)
        self.projected = []  # samples k where the projection changed u (project_input)
        self.rho_fallback = ()  # larger attenuation levels to try (set_rho_fallback)
        self.rho_backoff = 0.0  # relative margin a raised rho keeps above the bound
        self.rho_raised = []  # (k, rho) of the samples solved at a raised rho
        self._stats = {}
        self._n_newton = 0  # a plain int on the hot path; merged into stats

    @property
    def stats(self) -> dict:
        """Solver counts: "newton" (warm Newton accepted), "fallback" (a warm step
        rejected, solved again cold), "scipy" (SciPy solves), backend extras."""
        out = dict(self._stats)
        if self._n_newton:
            out["newton"] = out.get("newton", 0) + self._n_newton
        return out

    def _count(self, key: str) -> None:
        self._stats[key] = self._stats.get(key, 0) + 1

    def set_params(self, p) -> None:
        """The model's p = [M, m, L3, g] for the next linearisations (the loop's mass
        estimate, ``LoopConfig.mass_estimate``); 4 finite numbers > 0.

        Raises ValueError naming the value otherwise.
        """
        p = np.asarray(p, dtype=float)
        if p.shape != (4,) or not np.all(np.isfinite(p)) or not np.all(p > 0):
            raise ValueError(f"p must be 4 finite numbers > 0 [M, m, L3, g]; got {p.tolist()}")
        self.p[:] = p
        self._params_changed()

    def _params_changed(self) -> None:
        """Hook: a backend copies ``self.p`` into its own buffers."""

    def rho_at(self, k: int):
        """The attenuation level of sample k: ``tuning.rho`` or the schedule's."""
        return self.tuning.rho if self.rho_schedule is None else self.rho_schedule(k)

    def step(self, x_hat, u_prev, x_d, u_ff, k: int = 0, t: float = 0.0) -> np.ndarray:
        """One sample: u = u_ff - K (x_hat - x_d) with K = (1/r) B'P from Eq 49 at
        (x*, u*) = (x_hat, u_prev) (Eqs 33-34, 48, 49).

        Parameters
        ----------
        x_hat : (6,) state used by the controller;  u_prev : (2,) the last applied u
        x_d : (6,) reference;  u_ff : (2,) feedforward;  k, t : sample index and time

        Returns
        -------
        u : (2,) float array

        Raises
        ------
        RiccatiError
            Naming the sample, when Eq 49 has no valid solution and the policy is
            ``raise`` (or no gain has been found yet).
        ValueError
            For inputs of the wrong shape or non-finite values.
        """
        self._load(x_hat, u_prev, x_d, u_ff)
        rho = self.rho_at(k)  # a schedule is called once per sample
        try:
            before = self._snapshot() if self.probes_nominal else None
            u = self._solve(rho, k)
            if before is not None:
                self._probe_solved(rho, k, before)
        except RiccatiError as exc:
            u = self._raised_rho(k, rho)
            if u is None:
                if self.policy == "raise" or self.K is None:
                    raise RiccatiError(f"sample k={k} (t={t:.2f} s): {exc}", rho=exc.rho,
                                       condition=exc.condition,
                                       min_rho=exc.min_rho) from None
                self.failures.append(self._failure(k, t, exc))
                u = self._law()
        return self.project_input(x_hat, u, k)

    def set_rho_fallback(self, factors, *, backoff: float = 0.0) -> None:
        """On a sample where Eq 49 has no valid solution at rho = ``rho_at(k)``, try
        ``rho * f`` for each factor f (increasing, > 1) before the policy applies (rho
        scheduling, ``LoopConfig.rho_fallback``: a larger rho is a weaker attenuation
        bound, toward the LQR limit, so Eq 49 is solvable where the linearisation has
        lost the bound at rho). Each try is a full solve (warm from the last valid P,
        then the backend's cold solve), counted in ``stats["rho_tried"]``; the samples
        solved this way are in ``rho_raised`` as (k, rho) and counted in
        ``stats["rho_raised"]``; () switches it off (the default).

        ``backoff`` (``LoopConfig.rho_backoff``) > 0: a rung, ``rho`` itself or ``rho *
        f``, is used only if it divided by ``1 + backoff`` solves too, i.e. the point's
        feasibility bound (``hinf.min_rho``; feasibility is monotone in rho) is at least
        that far below it; otherwise the next rung is tried. Near the bound P, and the
        gain K = B'P / r, grow without limit (about as 1 / (rho / bound - 1):
        docs/planner.md, "Gain spikes at the ladder's rungs"); 0 takes the first rung
        that solves. The probe is one more solve (``stats["rho_probed"]``): before each
        raised rung tried (its P the rung's warm start), and after ``rho`` itself solved
        (from its P; then K and P are those of the solve, as without the probe). A
        sample whose ``rho`` solved but not its probe is counted in
        ``stats["rho_backed_off"]`` and goes to the ladder from the state before it.

        Raises ValueError unless ``settings.check_rho_fallback`` accepts the factors and
        ``backoff`` is a finite number >= 0.
        """
        self.rho_fallback = check_rho_fallback(factors)
        self.rho_backoff = check_rho_backoff(backoff)

    @property
    def probes_nominal(self) -> bool:
        """Whether ``step`` probes the sample's own rho too (rho scheduling with a
        back-off, ``set_rho_fallback``)."""
        return bool(self.rho_fallback) and self.rho_backoff > 0

    def _probe(self, rung, k: int) -> None:
        """The back-off's test of a rung: a solve at rung / (1 + rho_backoff), counted
        in ``stats["rho_probed"]``; RiccatiError if it has no solution."""
        self._count("rho_probed")
        self._solve(rung / (1.0 + self.rho_backoff), k)

    def _probe_solved(self, rho, k: int, before) -> None:
        """The probe of the sample's own rho after it solved, from its P. Then the state
        of that solve again (the probe decides, it changes no result); if the probe has
        no solution, the state ``before`` the solve, counted in ``stats["rho_backed_off"]``,
        and RiccatiError (the ladder follows)."""
        solved = self._snapshot()
        try:
            self._probe(rho, k)
        except RiccatiError:
            self._restore(before)
            self._count("rho_backed_off")
            raise
        self._restore(solved)

    def _snapshot(self):
        """What a solve changes and the next one starts from (a backend with more state
        adds it)."""
        return self.K, self.P

    def _restore(self, snapshot) -> None:
        self.K, self.P = snapshot

    def _raised_rho(self, k: int, rho) -> np.ndarray | None:
        """u from the first rho * factor for which Eq 49 is solvable (with
        ``rho_backoff``: also at rho * factor / (1 + rho_backoff)), else None (also
        when ``rho_fallback`` is empty)."""
        for f in self.rho_fallback:
            self._count("rho_tried")
            try:
                if self.rho_backoff:  # the bound below the rung by the margin (monotone)
                    self._probe(rho * f, k)
                u = self._solve(rho * f, k)
            except RiccatiError:
                continue
            self.rho_raised.append((k, rho * f))
            self._count("rho_raised")
            return u
        return None

    def _failure(self, k, t, exc) -> dict:
        """The record of a held sample (a backend may add fields)."""
        return {"k": k, "t": float(t), "message": str(exc)}

    def _scipy_solve(self, A, B, rho, P_warm=None):
        """hinf.solve_hinf_are with this controller's tuning; sets K, P; counts."""
        tun = self.tuning
        res = solve_hinf_are(A, B, tun.Q, r=tun.r, rho=rho, L=tun.L, P_warm=P_warm,
                             explain=self.policy == "raise", stats=self._stats)
        self.K, self.P = res.K, res.P
        return res

    # -- what a backend implements
    def _load(self, x_hat, u_prev, x_d, u_ff) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _solve(self, rho, k: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _law(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class ReferenceHinfController(HinfControllerBase):
    """The reference backend: ``model.linearize`` + ``hinf.solve_hinf_are`` (SciPy's
    Schur solve, or Newton-Kleinman from the last P when ``warm_start``, every
    solution checked by ``hinf.check_solution``). ``name = "hinf"``.
    """

    name = "hinf"

    def _load(self, x_hat, u_prev, x_d, u_ff) -> None:
        self._x = as_vector(x_hat, NX, "x_hat")
        self._u = as_vector(u_prev, NU, "u_prev")
        self._xd = as_vector(x_d, NX, "x_d")
        self._uff = as_vector(u_ff, NU, "u_ff")

    def _solve(self, rho, k: int) -> np.ndarray:
        A, B = model.linearize(self._x, self._u, self.p)  # (x*, u*) = (xhat(k), u(k-1))
        warm = self.P if self.warm_start else None
        self._scipy_solve(A, B, rho, P_warm=warm)
        return self._law()

    def _law(self) -> np.ndarray:
        return self._uff - self.K @ (self._x - self._xd)


def usable_rho(v) -> bool:
    """A real, finite, positive number (a rho the warm step can take)."""
    return isinstance(v, (int, float)) and math.isfinite(v) and v > 0
