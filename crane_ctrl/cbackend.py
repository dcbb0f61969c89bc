"""The C control step (csrc/crane_hinf.c) from Python, via ctypes.

``CHinfController`` has the interface of ``loop.HinfController`` (``step``,
``K``, ``P``, ``failures``, ``stats``) and plugs into ``run_loop(...,
controller=CHinfController(params, tuning))``. One call per sample goes into
``crane_hinf_step``: linearisation (generated C), Newton-Kleinman on Eq 49
warm-started from the last P, the checks of ``hinf.check_solution`` and
u = u_ff - K (x_hat - x_d). Inputs are copied into one preallocated buffer and
the C call (``crane_hinf_step_block``) takes one pointer to a block of the step's
arguments bound at construction, so the Python overhead per step is a few
microseconds.

Cold start: at the first sample (and every sample if ``warm_start=False``) P
comes from ``hinf.solve_hinf_are`` (SciPy); the C step then polishes it.
When the C Newton iteration does not converge or its result fails a check,
the step falls back to ``solve_hinf_are`` in Python, exactly as the Python
path does, and counts it in ``stats["fallback"]``.

The shared library is built on demand by ``cbuild.build_library`` into a
per-user cache folder keyed by the sources, the compiler and the flags
(``csrc/flags.mk``).
"""

import ctypes
import threading
import time
from pathlib import Path

import numpy as np

from . import model
from .cables import CableGeometry
from .cbuild import build_library, sources  # noqa: F401  (re-exported: the C backend's API)
from .checks import all_finite
from .controller import HinfControllerBase
from .errors import CBackendError, DivergenceError, FilterError, RiccatiError, WorkspaceError
from .hkf import C_MEAS, FilterSettings, check_measurement, filter_arguments
from .model import NU, NX, Params, as_vector
from .offsetfree import MASS_ESTIMATE_RANGE, DisturbanceSettings, estimated_params
from .settings import (
    MAX_RHO_FALLBACK,
    LoopConfig,
    RunResult,
    Tuning,
    reference_at,
    rho_raised_extra,
    run_settings,
)
from .tension import TensionProjection

CRANE_OK, CRANE_NOT_CONVERGED, CRANE_NO_SOLUTION, CRANE_BAD_INPUT = 0, 1, 2, 3
CRANE_BUDGET_EXHAUSTED = 4
HKF_OK, HKF_FILTER_CONDITION, HKF_NOT_PD, HKF_BAD_INPUT, HKF_DIVERGED = 0, 1, 2, 3, 4


class Tuning_C(ctypes.Structure):
    """Mirror of crane_hinf_tuning (csrc/crane_hinf.h)."""

    _fields_ = [("Q", ctypes.c_double * 36), ("L", ctypes.c_double * 36),
                ("r", ctypes.c_double), ("rho", ctypes.c_double), ("tol", ctypes.c_double),
                ("nL", ctypes.c_int), ("max_iter", ctypes.c_int)]


class Info_C(ctypes.Structure):
    """Mirror of crane_hinf_info."""

    _fields_ = [("A", ctypes.c_double * 36), ("B", ctypes.c_double * 12),
                ("residual", ctypes.c_double), ("step", ctypes.c_double),
                ("iterations", ctypes.c_int), ("failed_check", ctypes.c_int),
                ("backward_error", ctypes.c_double), ("margin", ctypes.c_double)]


class Block_C(ctypes.Structure):
    """Mirror of crane_hinf_block: the 12 arguments of crane_hinf_step as pointers."""

    _fields_ = [(name, ctypes.c_void_p) for name in
                ("xhat", "u_prev", "x_d", "u_ff", "p", "tuning", "P_warm", "u", "K", "P",
                 "info", "work")]


class HKFSettings_C(ctypes.Structure):
    """Mirror of crane_hkf_settings (csrc/crane_hkf.h)."""

    _fields_ = [("p", ctypes.c_double * 4), ("W", ctypes.c_double * 36),
                ("Q", ctypes.c_double * 36), ("R", ctypes.c_double * 9),
                ("theta_bar", ctypes.c_double), ("Ts", ctypes.c_double),
                ("substeps", ctypes.c_int), ("hold", ctypes.c_int)]


class DHKFSettings_C(ctypes.Structure):
    """Mirror of crane_dhkf_settings (csrc/crane_dhkf.h)."""

    _fields_ = [("base", HKFSettings_C), ("q", ctypes.c_double * 2),
                ("q_x_rest", ctypes.c_double), ("motion_speed", ctypes.c_double),
                ("motion_rate", ctypes.c_double)]


_LOCK = threading.Lock()
_LIB = {}
_DEFAULT_LIB = None  # _LIB's key of the library load_library() located by default


_VP, _INT, _SIZE = ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t
#: (argtypes, restype) of every library entry point called from here
_SIGNATURES = {
    "crane_hinf_step": ([_VP] * 12, _INT),
    "crane_hinf_step_block": ([_VP], _INT),
    "crane_hinf_riccati": ([_VP] * 8, _INT),
    "crane_hinf_cold_start": ([_VP] * 7, _INT),
    "crane_hinf_linearize": ([_VP] * 5, _INT),
    "crane_hinf_work_size": ([], _SIZE),
    "crane_hkf_update": ([_VP] * 6, _INT),
    "crane_hkf_predict": ([_VP] * 5, _INT),
    "crane_hkf_step": ([_VP] * 8, _INT),
    "crane_hkf_expm": ([_VP, ctypes.c_double, _VP, _VP], _INT),
    "crane_hkf_work_size": ([], _SIZE),
    "crane_dhkf_update": ([_VP] * 6, _INT),
    "crane_dhkf_predict": ([_VP] * 5, _INT),
    "crane_dhkf_expm": ([_VP, ctypes.c_double, _VP, _VP], _INT),
    "crane_dhkf_work_size": ([], _SIZE),
    "crane_sim_run": ([_VP] * 17, _INT),
    "crane_sim_run_offset_free": ([_VP] * 18, _INT),
    "crane_sim_work_size": ([], _SIZE),
    "crane_cable_limits_check": ([_VP], _INT),
    "crane_project_input": ([_VP] * 5, _INT),
    "crane_status_name": ([_INT], ctypes.c_char_p),
    "crane_check_name": ([_INT], ctypes.c_char_p),
    "crane_hkf_status_name": ([_INT], ctypes.c_char_p),
    "crane_sim_status_name": ([_INT], ctypes.c_char_p),
    "crane_abi_sizeof": ([ctypes.c_char_p], _SIZE),
    "crane_abi_offsetof": ([ctypes.c_char_p, ctypes.c_char_p], ctypes.c_long),
    "crane_abi_field": ([ctypes.c_char_p, _INT], ctypes.c_char_p),
}


def load_library(path=None) -> ctypes.CDLL:
    """Load (building if needed) the shared library, with argtypes set. Cached; the
    default library (``path=None``) is located once per process (locating it hashes
    every C source, ~8 ms: once per run of a sweep otherwise)."""
    with _LOCK:
        if path is None and _DEFAULT_LIB in _LIB:
            return _LIB[_DEFAULT_LIB]
        default = path is None
        path = Path(path) if path is not None else build_library()
        key = str(path)
        if key in _LIB:
            if default:
                _LIB[_DEFAULT_LIB] = _LIB[key]
            return _LIB[key]
        lib = ctypes.CDLL(key)
        for name, (argtypes, restype) in _SIGNATURES.items():
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = argtypes, restype
        check_layout(lib)  # a struct mirrored here that drifted from C: one clear error
        _LIB[key] = lib
        if default:
            _LIB[_DEFAULT_LIB] = lib
        return lib


#: C struct name -> its ctypes mirror (checked against the compiler by check_layout)
STRUCTS = {}  # filled below the class definitions


def layout_differences(lib, structs=None) -> list:
    """Where the ctypes mirrors ``structs`` (C name -> class; default ``STRUCTS``) differ
    from the C structs of ``lib`` (crane_abi.c): list of str."""
    out = []
    for cname, cls in (STRUCTS if structs is None else structs).items():
        size = lib.crane_abi_sizeof(cname.encode())
        if size != ctypes.sizeof(cls):
            out.append(f"sizeof({cname}) is {size} in C, {ctypes.sizeof(cls)} in Python")
        c_fields = []
        while (f := lib.crane_abi_field(cname.encode(), len(c_fields))) is not None:
            c_fields.append(f.decode())
        py_fields = [f[0] for f in cls._fields_]
        if c_fields != py_fields:
            out.append(f"{cname} fields are {c_fields} in C, {py_fields} in Python")
        for name in py_fields:
            off = lib.crane_abi_offsetof(cname.encode(), name.encode())
            if off != getattr(cls, name).offset:
                out.append(f"offsetof({cname}, {name}) is {off} in C, "
                           f"{getattr(cls, name).offset} in Python")
    return out


def check_layout(lib) -> None:
    """Raise CBackendError if a ctypes struct does not match the compiled library's."""
    diff = layout_differences(lib)
    if diff:
        raise CBackendError(f"the C library's structs differ from crane_ctrl.cbackend's "
                            f"ctypes mirrors: {'; '.join(diff)}")


def status_name(lib, code: int, kind: str = "hinf") -> str:
    """The C library's name of a status code (crane_status_name & co.). Only the kind's
    own function is looked up: a library without the closed loop (the float32 build)
    has no crane_sim_status_name."""
    fn = getattr(lib, {"hinf": "crane_status_name", "hkf": "crane_hkf_status_name",
                       "sim": "crane_sim_status_name"}[kind])
    return fn(int(code)).decode()


def check_name(lib, failed_check: int) -> str:
    """The C library's name of ``crane_hinf_info.failed_check`` (crane_check_name)."""
    return lib.crane_check_name(int(failed_check)).decode()


def make_tuning(tuning: Tuning, *, max_iter: int = 0, tol: float = 0.0) -> Tuning_C:
    """crane_hinf_tuning from a loop.Tuning (max_iter / tol 0: library defaults)."""
    L = np.asarray(tuning.L, dtype=float)
    if L.shape[0] != NX or not 1 <= L.shape[1] <= NX:
        raise ValueError(f"L must have shape (6, k) with 1 <= k <= 6 for the C backend; "
                         f"got {L.shape}")
    t = Tuning_C()
    t.Q[:] = np.asarray(tuning.Q, dtype=float).reshape(-1, order="F").tolist()
    Lf = np.zeros(36)
    Lf[: L.size] = L.reshape(-1, order="F")
    t.L[:] = Lf.tolist()
    t.r, t.rho, t.tol = float(tuning.r), float(tuning.rho), float(tol)
    t.nL, t.max_iter = int(L.shape[1]), int(max_iter)
    return t


def _check_inputs(x_hat, u_prev, x_d, u_ff) -> None:
    """ValueError naming the first input of a wrong shape or with non-finite values."""
    for value, n, name in ((x_hat, NX, "x_hat"), (u_prev, NU, "u_prev"),
                           (x_d, NX, "x_d"), (u_ff, NU, "u_ff")):
        as_vector(value, n, name)


def _ptr(arr) -> ctypes.c_void_p:
    return ctypes.c_void_p(arr.ctypes.data)


def _raw_entry(lib, name):
    """A second handle on entry point ``name`` without ``argtypes`` (restype kept),
    for hot calls whose arguments are all prebuilt ctypes objects (``c_void_p``,
    ``byref``): ctypes then passes them as they are instead of running one
    ``from_param`` conversion per argument (about a fifth of a 12-pointer call).
    Only for argument tuples built once from ``_ptr`` / ``byref``: a plain Python
    int would be passed as a C int."""
    fn = lib[name]  # lib[name] is a new function object; lib.name is the cached one
    fn.restype = _SIGNATURES[name][1]
    return fn


#: CHinfController's hot-call paths: "extension" (crane_ctrl/_pystep.c), "ctypes", or
#: "auto" (the extension where it builds, else ctypes; the reason is in call_path_note)
CALL_PATHS = ("auto", "extension", "ctypes")
_PYSTEP = {}  # the loaded extension module, or the reason it is not available


def pystep_module():
    """(module, None) of the ``_pystep`` extension (built on first use, cached), or
    (None, reason) when it cannot be built or loaded (no compiler, no Python headers)."""
    with _LOCK:
        if not _PYSTEP:
            import importlib.util

            from .cbuild import build_extension
            try:
                path = build_extension()
                spec = importlib.util.spec_from_file_location("crane_ctrl._pystep", path)
                mod = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(mod)
                _PYSTEP.update(module=mod, reason=None)
            except (CBackendError, ImportError, OSError) as exc:
                _PYSTEP.update(module=None, reason=f"{type(exc).__name__}: {exc}")
        return _PYSTEP["module"], _PYSTEP["reason"]


class Workspace:
    """A caller-owned C work struct of ``nbytes`` bytes (8-byte aligned), e.g.
    ``Workspace(lib.crane_hinf_work_size())``: one per controller, filter or run
    (reentrancy)."""

    def __init__(self, nbytes):
        self.buf = np.zeros((int(nbytes) + 7) // 8)
        self.ptr = _ptr(self.buf)


class CHinfController(HinfControllerBase):
    """The H-infinity controller with the C step (``name = "hinf-c"``).

    Parameters
    ----------
    params : Params, the controller's model
    tuning : settings.Tuning (Q, r, rho, L with at most 6 columns)
    policy : "raise" or "hold" (keep the last K on a sample without solution,
        recorded in ``failures``), as every backend (``controller.HinfControllerBase``)
    warm_start : bool, Newton from the last P (False: SciPy P every sample)
    max_iter, tol : Newton/chord iteration cap per C call (``LoopConfig.max_iter``) and
        step tolerance (0: library defaults 8, 1e-13). A sample that reaches the cap
        unconverged (CRANE_BUDGET_EXHAUSTED) gets no SciPy solve (bounded time): it
        is counted in ``stats["budget_exhausted"]`` and ``policy`` applies (hold:
        the last K, recorded in ``failures``; raise: RiccatiError). With rho
        scheduling (``set_rho_fallback``) a sample is no longer bounded by one budget:
        every rho tried, the nominal one included, is one C call (its own budget) and,
        if that fails for any reason, a SciPy solve, as in the C loop (C cold start)
    lib : optional path of a built shared library
    call : how ``step`` makes its hot call (``CALL_PATHS``): "extension" (the ``_pystep``
        CPython extension copies the four inputs and calls the step: no NumPy call, no
        ctypes), "ctypes" (one NumPy concatenation into the bound input buffer and one
        ctypes call), or "auto" (the default: the extension, else ctypes when it cannot be
        built, the reason in ``call_path_note``). Both call the same C function on the
        same argument block: bitwise the same u, K, P (tested)

    Attributes
    ----------
    K : (2, 6) array or None (updated in place, Fortran order);  P : (6, 6) or None
    call_path : "extension" or "ctypes";  call_path_note : why not the extension, or None
    failures : list of {k, t, message, c_status};  stats : dict of counts "newton"
        (C converged), "fallback" (SciPy after a C failure), "budget_exhausted"
        (iteration cap reached, policy applied), "scipy" (SciPy solves incl. cold starts);
        status : last C status
    """

    name = "hinf-c"

    def __init__(self, params: Params, tuning: Tuning, *, policy: str = "raise",
                 warm_start: bool = True, max_iter: int = 0, tol: float = 0.0, lib=None,
                 call: str = "auto"):
        if call not in CALL_PATHS:
            raise ValueError(f"call must be one of {', '.join(CALL_PATHS)}; got {call!r}")
        super().__init__(params, tuning, policy=policy, warm_start=warm_start)
        self.lib = load_library(lib)
        self._step_c = _raw_entry(self.lib, "crane_hinf_step_block")  # the hot call
        self._tun = make_tuning(tuning, max_iter=max_iter, tol=tol)
        self._work = Workspace(self.lib.crane_hinf_work_size())
        self._info = Info_C()
        # inputs: xhat(6) u_prev(2) x_d(6) u_ff(2) p(4) in one buffer
        self._in = np.zeros(20)
        self._in[16:] = self.p
        self._head = self._in[0:16]  # x_hat, u_prev, x_d, u_ff
        self._u = np.zeros(NU)
        self._K = np.zeros((NU, NX), order="F")
        self._P = np.zeros((NX, NX), order="F")
        self.status = None
        self._done = None  # status of this sample's C call made by step(), if any
        b = self._in.ctypes.data
        d = 8  # sizeof(double)
        # crane_hinf_step's 12 arguments, bound once into one crane_hinf_block: a call
        # then marshals one pointer instead of 12 (docs/speed.md)
        self._args = tuple(ctypes.c_void_p(a) for a in (
            b, b + 6 * d, b + 8 * d, b + 14 * d, b + 16 * d, ctypes.addressof(self._tun),
            self._P.ctypes.data, self._u.ctypes.data, self._K.ctypes.data,
            self._P.ctypes.data, ctypes.addressof(self._info), self._work.ptr.value))
        self._block = Block_C(*(a.value for a in self._args))
        self._block_ref = ctypes.byref(self._block)
        self._hot_call, self.call_path, self.call_path_note = self._ctypes_call, "ctypes", None
        if call != "ctypes":
            ext, reason = pystep_module()
            if ext is None and call == "extension":
                raise CBackendError(f"the _pystep extension is not available: {reason}")
            if ext is None:
                self.call_path_note = reason
            else:
                binding = ext.bind(ctypes.cast(self.lib.crane_hinf_step_block,
                                               ctypes.c_void_p).value,
                                   ctypes.addressof(self._block), self._in.ctypes.data)
                step = ext.step
                # None: not four float64 vectors of lengths 6, 2, 6, 2 (base class path)
                self._hot_call = lambda x_hat, u_prev, x_d, u_ff: step(
                    binding, x_hat, u_prev, x_d, u_ff)
                self.call_path = "extension"

    def _params_changed(self) -> None:
        self._in[16:] = self.p

    def _snapshot(self):
        # the C step updates these buffers in place; the work struct holds the factored
        # operator that the next call's chord steps reuse
        return (self.K, self.P, self._K.copy(), self._P.copy(), self._u.copy(),
                self._work.buf.copy())

    def _restore(self, snapshot) -> None:
        self.K, self.P, K, P, u, work = snapshot
        self._K[:], self._P[:], self._u[:], self._work.buf[:] = K, P, u, work

    def step(self, x_hat, u_prev, x_d, u_ff, k: int = 0, t: float = 0.0) -> np.ndarray:
        """``controller.HinfControllerBase.step`` (same contract), with the common case
        (warm start, C step accepted) as one copy of the inputs and one ctypes call.

        The tension projection, if set, acts on the u of either path. Any other case
        (first sample, ``warm_start=False``, a rejected or failed C step, malformed
        inputs) runs the base class's step. A C
        step that failed here is not called again there (``_done``): a second call
        would start from the work struct's new chord operator, i.e. a second iteration
        budget, and ``max_iter`` would bound nothing. The probe of rho itself
        (``probes_nominal``) runs in the base class's step.
        """
        if self.K is not None and self.warm_start and not self.probes_nominal:
            status = self._hot_call(x_hat, u_prev, x_d, u_ff)
            if status is not None:
                self.status = status
                if status == CRANE_OK:
                    self._n_newton += 1
                    return self.project_input(x_hat, self._u.copy(), k)
                self._done = status  # the base class's step applies this status
        try:
            return super().step(x_hat, u_prev, x_d, u_ff, k, t)
        finally:
            self._done = None

    def _ctypes_call(self, x_hat, u_prev, x_d, u_ff):
        """The inputs into the bound buffer (one NumPy call) and the C step (one ctypes
        call): its status, or None when the inputs do not fit (the base class's step
        names the bad input)."""
        try:
            if len(x_hat) == NX and len(u_prev) == NU and len(x_d) == NX and len(u_ff) == NU:
                np.concatenate((x_hat, u_prev, x_d, u_ff), out=self._head)
                return self._step_c(self._block_ref)
        except (ValueError, TypeError):
            pass
        return None

    def _scipy(self, rho):
        """solve_hinf_are at (x_hat, u_prev) into the C step's P, K buffers."""
        A, B = model.linearize(self._in[0:6], self._in[6:8], self._in[16:].copy())
        res = self._scipy_solve(A, B, rho)
        self._P[:] = res.P
        self._K[:] = res.K
        self.K, self.P = self._K, self._P  # the buffers the C step updates in place

    def _load(self, x_hat, u_prev, x_d, u_ff) -> None:
        try:
            if len(x_hat) != NX or len(u_prev) != NU or len(x_d) != NX or len(u_ff) != NU:
                raise ValueError
            # one concatenation into the buffer (no temporary)
            np.concatenate((x_hat, u_prev, x_d, u_ff), out=self._head)
        except (ValueError, TypeError):
            _check_inputs(x_hat, u_prev, x_d, u_ff)
            raise ValueError("x_hat, u_prev, x_d, u_ff must be 1-D of lengths 6, 2, 6, 2") from None
        self._raw = (x_hat, u_prev, x_d, u_ff)

    def _solve(self, rho, k: int) -> np.ndarray:
        nominal = rho == self.tuning.rho
        if self._done is not None and nominal:  # step() called the C step on these inputs
            status = self._done
        else:
            if self.K is None or not self.warm_start:
                self._scipy(rho)
            # a raised rho (rho scheduling, set_rho_fallback) goes into the tuning struct
            # for this one call: its own iteration budget, counted in stats["rho_tried"]
            self._tun.rho = float(rho)
            try:
                status = self._step_c(self._block_ref)
            finally:
                self._tun.rho = float(self.tuning.rho)
        self.status = status
        if status == CRANE_OK:
            self._n_newton += 1
            return self._u.copy()
        if status == CRANE_BAD_INPUT:
            _check_inputs(*self._raw)
            buf = self._in
            # finite inputs of the right shapes whose model is not finite: the loop
            # has run away (e.g. x_R ~ 1e2 m, u ~ 1e6 N), a result, not a caller's error
            raise DivergenceError(f"sample k={k}: the C step rejected its input (model not "
                                  f"finite at x_hat={buf[0:6].tolist()}, "
                                  f"u_prev={buf[6:8].tolist()}): the closed loop diverged")
        if status == CRANE_BUDGET_EXHAUSTED and self.K is not None and not self.rho_fallback:
            # bounded time: the iteration cap ended the step (K, P untouched) and no
            # SciPy solve follows; the controller's policy applies (hold: recorded). With
            # rho scheduling every rho tried is warm step + cold solve, as in the C loop
            self._count("budget_exhausted")
            raise RiccatiError(f"iteration budget exhausted: {self._info.iterations} "
                               f"iterations (the cap max_iter), relative residual "
                               f"{self._info.residual:.3g}", rho=float(rho))
        self._count("fallback")  # not converged / failed a check: the Python path's fallback
        self._scipy(rho)
        return self._law()

    def _law(self) -> np.ndarray:
        buf = self._in
        return buf[14:16] - self._K @ (buf[0:6] - buf[8:14])

    def _failure(self, k, t, exc) -> dict:
        return {**super()._failure(k, t, exc),
                "c_status": status_name(self.lib, self.status)}

    def last_info(self) -> dict:
        """Diagnostics of the last C call: iterations, residual, step, failed check, A, B."""
        i = self._info
        return {"iterations": i.iterations, "residual": i.residual, "step": i.step,
                "failed_check": check_name(self.lib, i.failed_check),
                "A": np.array(i.A).reshape(6, 6, order="F"),
                "B": np.array(i.B).reshape(6, 2, order="F")}


class CRiccati:
    """Direct access to crane_hinf_riccati / crane_hinf_cold_start (tests, benchmarks).

    ``solve(A, B, P_warm) -> (status, P, K, info)``; ``cold(A, B) -> same``.
    P and K are None unless status is CRANE_OK.
    """

    def __init__(self, tuning: Tuning, *, max_iter: int = 0, tol: float = 0.0, lib=None):
        self.lib = load_library(lib)
        self._tun = make_tuning(tuning, max_iter=max_iter, tol=tol)
        self._work = Workspace(self.lib.crane_hinf_work_size())
        self._info = Info_C()

    def _out(self, status, P, K):
        i = self._info
        info = {"iterations": i.iterations, "residual": i.residual,
                "backward_error": i.backward_error, "margin": i.margin,
                "failed_check": check_name(self.lib, i.failed_check)}
        if status != CRANE_OK:
            return status, None, None, info
        return status, P, K, info

    def solve(self, A, B, P_warm):
        """Newton from P_warm in C: (status, P, K, info); P, K None unless status is CRANE_OK."""
        A = np.asfortranarray(A, dtype=float)
        B = np.asfortranarray(B, dtype=float)
        Pw = np.asfortranarray(P_warm, dtype=float)
        P = np.zeros((6, 6), order="F")
        K = np.zeros((2, 6), order="F")
        s = self.lib.crane_hinf_riccati(_ptr(A), _ptr(B), ctypes.byref(self._tun), _ptr(Pw),
                                        _ptr(P), _ptr(K), ctypes.byref(self._info),
                                        self._work.ptr)
        return self._out(s, P, K)

    def cold(self, A, B):
        """The C cold start (sign-function solve): (status, P, K, info)."""
        A = np.asfortranarray(A, dtype=float)
        B = np.asfortranarray(B, dtype=float)
        P = np.zeros((6, 6), order="F")
        K = np.zeros((2, 6), order="F")
        s = self.lib.crane_hinf_cold_start(_ptr(A), _ptr(B), ctypes.byref(self._tun), _ptr(P),
                                           _ptr(K), ctypes.byref(self._info), self._work.ptr)
        return self._out(s, P, K)


def make_filter_settings(p, settings: FilterSettings, Ts: float,
                         on_failure: str) -> HKFSettings_C:
    """crane_hkf_settings from validated filter arguments (see ``hkf.filter_arguments``)."""
    s = HKFSettings_C()
    s.p[:] = np.asarray(p, dtype=float).tolist()
    s.W[:] = np.asarray(settings.W, dtype=float).reshape(-1, order="F").tolist()
    Qf = np.asarray(settings.process_covariance(Ts), dtype=float)
    s.Q[:] = Qf.reshape(-1, order="F").tolist()
    s.R[:] = np.asarray(settings.measurement_covariance(), dtype=float).reshape(
        -1, order="F").tolist()
    s.theta_bar, s.Ts = float(settings.theta_bar), float(Ts)
    s.substeps, s.hold = int(settings.substeps), int(on_failure == "hold")
    return s


def _state_vector(value, n: int, name: str) -> np.ndarray:
    """:func:`model.as_vector` (value, n, name), for a float64 (n,) ndarray by
    ``checks.all_finite`` (a filter's estimate reset every sample, as the benchmark's
    harness does, would cost more than the filter's C update)."""
    if value.__class__ is np.ndarray and value.dtype == np.float64 and value.shape == (n,) \
            and all_finite(value):
        return value
    return as_vector(value, n, name)


class _CFilter:
    """What the C filters (``CHKF``, ``CDisturbanceFilter``) share: the state vector
    ``_x`` (n) and covariance ``_P`` (n x n, Fortran order) bound once to the C
    update / predict calls, ``P``, ``fallback_steps``, ``status``, and the calls
    with their status handling. Subclasses set ``_update_fn``, ``_predict_fn`` (the
    library's entry points) and ``_state_name``, and build the FilterError of a
    failed condition / a not-PD covariance exactly as their Python twin words it."""

    _update_fn = _predict_fn = _state_name = None
    # crane_real of the library, its loader and its settings struct: overridden by the
    # float32 build's filters (benchmarks.float32_binding)
    _dtype = np.float64

    def _library(self, lib):
        """The loaded C library of ``lib`` (a path, or None: the default build)."""
        return load_library(lib)

    def _c_struct(self, settings_c):
        """The settings struct as the library lays it out (double: as it is)."""
        return settings_c

    def _bind(self, lib, settings_c, work_bytes, x0, P0):
        self.lib = lib
        self._s = settings_c
        self._work = Workspace(work_bytes)
        self._x = np.array(x0, dtype=self._dtype)
        self._P = np.asfortranarray(np.array(P0, dtype=self._dtype))
        self._y = np.zeros(3, dtype=self._dtype)
        self._u = np.zeros(NU, dtype=self._dtype)
        self._fb = ctypes.c_int(0)
        self.fallback_steps: list[int] = []
        self.status = None
        sp, wp = ctypes.byref(self._s), self._work.ptr
        self._update_c = _raw_entry(lib, self._update_fn)  # prebuilt arguments below
        self._predict_c = _raw_entry(lib, self._predict_fn)
        self._upd_args = (sp, _ptr(self._y), _ptr(self._x), _ptr(self._P),
                          ctypes.byref(self._fb), wp)
        self._pred_args = (sp, _ptr(self._u), _ptr(self._x), _ptr(self._P), wp)

    @property
    def P(self) -> np.ndarray:
        """Current covariance (n, n) (a copy)."""
        return np.array(self._P)

    @P.setter
    def P(self, value):
        arr = np.asarray(value, dtype=float)
        if arr.shape != self._P.shape or not np.all(np.isfinite(arr)):
            n = self._P.shape[0]
            raise ValueError(f"P must be a finite ({n}, {n}) array; got shape {arr.shape}")
        self._P[:] = arr

    def update(self, y, k: int) -> np.ndarray:
        """Measurement update (Eq 70) in C; the contract of the Python filter's
        ``update``: returns the crane-state estimate x_hat (6,).

        Raises
        ------
        FilterError
            ``P^-(k)`` not positive definite, or the condition of Eq 70 fails with
            ``on_failure="raise"`` (``.step``, ``.theta_bar`` set); nothing changes.
        ValueError
            Non-finite or mis-shaped ``y`` (the C step returns BAD_INPUT).
        """
        # The C step checks y as check_measurement does (finite, |y_i| <= Y_MAX) and
        # refuses it before it changes anything, so a float64 (3,) y with an int k goes
        # straight in (the checks in Python cost several times the C update); a refused
        # one is named below, anything else is checked here first.
        if y.__class__ is np.ndarray and y.dtype == np.float64 and y.shape == (3,) \
                and k.__class__ is int:
            self._y[:] = y
        else:
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
                raise ValueError(f"k must be an integer step index; got {k!r}")
            k = int(k)
            self._y[:] = check_measurement(y)
        status = self._update_c(*self._upd_args)
        self.status = status
        if status == HKF_OK:
            if self._fb.value:
                self.fallback_steps.append(k)
            return self._x[:NX].copy()
        tag = f" [C status: {status_name(self.lib, status, 'hkf')}]"
        if status == HKF_FILTER_CONDITION:
            raise self._condition_error(k, tag)
        if status == HKF_NOT_PD:
            raise self._not_pd_error(k, tag)
        if status == HKF_BAD_INPUT:
            check_measurement(self._y)  # a refused y: its InputError
            raise ValueError(f"step {k}: the C filter rejected its input (y = "
                             f"{self._y.tolist()}, {self._state_name} = {self._x.tolist()})")
        raise FilterError(f"step {k}: corrected estimate not finite{tag}",
                          theta_bar=self.settings.theta_bar, step=k)

    def predict(self, u) -> None:
        """Time update (Eq 71, corrected) in C; the contract of the Python filter's
        ``predict``.

        Raises
        ------
        FilterError
            The propagated estimate (or the Jacobian) is not finite; nothing changes.
        ValueError
            Non-finite or mis-shaped ``u``.
        """
        # as in update: the C step refuses a non-finite u before it changes anything
        if u.__class__ is np.ndarray and u.dtype == np.float64 and u.shape == (NU,):
            self._u[:] = u
        else:
            self._u[:] = as_vector(u, NU, "u")
        status = self._predict_c(*self._pred_args)
        self.status = status
        if status == HKF_OK:
            return
        if status == HKF_BAD_INPUT:
            as_vector(self._u, NU, "u")  # a non-finite u: its InputError
            raise ValueError(f"the C filter rejected its input (u = {self._u.tolist()}, "
                             f"{self._state_name} = {self._x.tolist()})")
        raise FilterError(f"propagated estimate is not finite (from {self._state_name} = "
                          f"{self._x.tolist()}, u = {self._u.tolist()}) "
                          f"[C status: {status_name(self.lib, status, 'hkf')}]",
                          theta_bar=self.settings.theta_bar)


class CHKF(_CFilter):
    """The H-infinity Kalman filter of ``hkf.HInfKalmanFilter`` with the C step
    (csrc/crane_hkf.c: ``crane_hkf_update`` / ``crane_hkf_predict``).

    Same constructor, methods and attributes as :class:`crane_ctrl.hkf.HInfKalmanFilter`
    (``update(y, k) -> x_hat``, ``predict(u)``, ``x_hat``, ``P``, ``settings``,
    ``fallback_steps``, ``R``, ``Q``), and the same :class:`~crane_ctrl.errors.FilterError`
    at the same step. Equal to the Python filter to round-off (about 1e-13 relative
    along a closed-loop run: < 1e-14, tests/test_clib.py). The one difference: for
    ``||A Ts||_1 > 2`` the C matrix exponential uses more squarings of the same Taylor
    polynomial instead of SciPy's Pade(13) (agreement ~1e-13, see crane_hkf.h).

    Parameters
    ----------
    params : Params or (4,) array_like
        The filter's model parameters p = [M, m, L3, g].
    x0_hat : (6,) array_like
        Initial (prior) estimate xhat^-(0).
    settings : FilterSettings, optional
    Ts : float, default 0.01
        Sampling period (s), > 0.
    on_failure : {"raise", "hold"}, default "raise"
    lib : optional path of a built shared library

    Attributes
    ----------
    x_hat : (6,) ndarray;  P : (6, 6) ndarray;  fallback_steps : list of int;
    status : last C status (int; its name: ``status_name(lib, status, "hkf")``)
    """

    name = "hkf-c"
    _update_fn, _predict_fn, _state_name = "crane_hkf_update", "crane_hkf_predict", "x_hat"

    def __init__(self, params, x0_hat, settings: FilterSettings | None = None, Ts: float = 0.01,
                 on_failure: str = "raise", *, lib=None):
        p, settings, Ts_f = filter_arguments(params, settings, Ts, on_failure)
        self.settings = settings
        self.Ts = Ts_f
        self.on_failure = on_failure
        self.lib = self._library(lib)
        self._Q = settings.process_covariance(Ts_f)
        self._R = settings.measurement_covariance()
        self._bind(self.lib, self._c_struct(make_filter_settings(p, settings, Ts_f, on_failure)),
                   self.lib.crane_hkf_work_size(), as_vector(x0_hat, NX, "x0_hat"),
                   settings.P0)

    @property
    def x_hat(self) -> np.ndarray:
        """Current estimate (6,) (a copy)."""
        return self._x.copy()

    @x_hat.setter
    def x_hat(self, value):
        self._x[:] = _state_vector(value, NX, "x_hat")

    @property
    def R(self) -> np.ndarray:
        return self._R.copy()

    @property
    def Q(self) -> np.ndarray:
        return self._Q.copy()

    def _condition_error(self, k, tag) -> FilterError:
        theta = self.settings.theta_bar
        return FilterError(
            f"H-infinity filter condition failed at step {k}: "
            f"P^-({k})^-1 - theta_bar W + C'R^-1 C is not positive definite for "
            f"theta_bar = {theta} (smallest eigenvalue of the "
            f"P^-({k})-scaled matrix {self._condition_eig():.3g}); lower theta_bar or use "
            f"on_failure='hold'{tag}", theta_bar=theta, step=k)

    def _not_pd_error(self, k, tag) -> FilterError:
        theta = self.settings.theta_bar
        return FilterError(f"predicted covariance P^-({k}) is not positive definite "
                           f"(theta_bar = {theta}){tag}", theta_bar=theta, step=k)

    def _condition_eig(self) -> float:
        """Smallest eigenvalue of I + L'(C'R^-1 C - theta_bar W)L (for the error message)."""
        L = np.linalg.cholesky(self._P)
        M = C_MEAS.T @ np.linalg.inv(self._R) @ C_MEAS - self.settings.theta_bar * self.settings.W
        S = L.T @ M @ L
        return float(np.linalg.eigvalsh(np.eye(NX) + 0.5 * (S + S.T))[0])


def c_expm(A, Ts: float, *, lib=None):
    """``crane_hkf_expm(A, Ts)``: (status, A_d (6, 6) or None, squarings)."""
    lib = load_library(lib)
    A = np.asfortranarray(A, dtype=float)
    Ad = np.zeros((NX, NX), order="F")
    sq = ctypes.c_int(-1)
    s = lib.crane_hkf_expm(_ptr(A), ctypes.c_double(Ts), _ptr(Ad), ctypes.byref(sq))
    return s, (Ad if s == HKF_OK else None), sq.value


def c_expm8(A, Ts: float, *, lib=None):
    """``crane_dhkf_expm(A, Ts)`` for the augmented (8, 8) A: (status, A_d or None,
    squarings)."""
    lib = load_library(lib)
    A = np.asfortranarray(A, dtype=float)
    if A.shape != (8, 8):
        raise ValueError(f"A must have shape (8, 8); got {A.shape}")
    Ad = np.zeros((8, 8), order="F")
    sq = ctypes.c_int(-1)
    s = lib.crane_dhkf_expm(_ptr(A), ctypes.c_double(Ts), _ptr(Ad), ctypes.byref(sq))
    return s, (Ad if s == HKF_OK else None), sq.value


def make_disturbance_settings(p, settings: FilterSettings, dist, Ts: float,
                              on_failure: str) -> DHKFSettings_C:
    """crane_dhkf_settings from validated filter arguments and an
    ``offsetfree.DisturbanceSettings`` (``q_x_rest=None``: 0, no schedule)."""
    s = DHKFSettings_C()
    s.base = make_filter_settings(p, settings, Ts, on_failure)
    s.q[:] = np.asarray(dist.q, dtype=float).tolist()
    s.q_x_rest = 0.0 if dist.q_x_rest is None else float(dist.q_x_rest)
    s.motion_speed, s.motion_rate = float(dist.motion_speed), float(dist.motion_rate)
    return s


def disturbance_prior(settings: FilterSettings, dist) -> np.ndarray:
    """P^-(0) of the augmented filter, blockdiag(P0, diag(P0_d)) (8, 8), Fortran order
    (as ``offsetfree.DisturbanceFilter``)."""
    P = np.zeros((8, 8), order="F")
    P[:NX, :NX] = settings.P0
    P[NX:, NX:] = np.diag(dist.P0)
    return P


class CDisturbanceFilter(_CFilter):
    """The offset-free filter of ``offsetfree.DisturbanceFilter`` with the C step
    (csrc/crane_dhkf.c: ``crane_dhkf_update`` / ``crane_dhkf_predict``).

    Same constructor, methods and attributes as
    :class:`crane_ctrl.offsetfree.DisturbanceFilter` (``update(y, k) -> x_hat (6,)``,
    ``predict(u)``, ``x_hat``, ``d_hat``, ``z_hat``, ``P`` (8, 8), ``settings``,
    ``dist``, ``fallback_steps``) and the same :class:`~crane_ctrl.errors.FilterError`
    at the same step. Equal to the Python filter to round-off (tests/test_clib.py).
    The one difference: for ``||A Ts||_1 > 2`` the C matrix exponential uses more
    squarings of the same Taylor polynomial instead of SciPy's Pade(13) (see
    crane_dhkf.h).

    Parameters
    ----------
    params : Params or (4,) array_like, the filter's (nominal) model
    x0_hat : (6,) array_like, prior estimate of x; d starts at 0
    settings : hkf.FilterSettings, optional
    dist : offsetfree.DisturbanceSettings, optional
    Ts : float, default 0.01
    on_failure : {"raise", "hold"}, default "raise"
    lib : optional path of a built shared library

    Attributes
    ----------
    status : last C status (int; its name: ``status_name(lib, status, "hkf")``)
    """

    name = "dhkf-c"
    _update_fn, _predict_fn, _state_name = "crane_dhkf_update", "crane_dhkf_predict", "z_hat"

    def __init__(self, params, x0_hat, settings: FilterSettings | None = None, dist=None,
                 Ts: float = 0.01, on_failure: str = "raise", lib=None):
        from .offsetfree import DisturbanceSettings
        p, settings, Ts_f = filter_arguments(params, settings, Ts, on_failure)
        dist = dist or DisturbanceSettings()
        if not isinstance(dist, DisturbanceSettings):
            raise ValueError(f"dist must be a DisturbanceSettings; got {type(dist).__name__}")
        self.settings, self.dist, self.Ts, self.on_failure = settings, dist, Ts_f, on_failure
        c_lib = self._library(lib)
        self._bind(c_lib, self._c_struct(make_disturbance_settings(p, settings, dist, Ts_f,
                                                                   on_failure)),
                   c_lib.crane_dhkf_work_size(),
                   np.concatenate([as_vector(x0_hat, NX, "x0_hat"), np.zeros(NU)]),
                   disturbance_prior(settings, dist))

    @property
    def x_hat(self) -> np.ndarray:
        """Crane-state estimate (6,) (a copy)."""
        return self._x[:NX].copy()

    @property
    def d_hat(self) -> np.ndarray:
        """Disturbance estimate (d_x, d_y) N (2,) (a copy)."""
        return self._x[NX:].copy()

    @property
    def z_hat(self) -> np.ndarray:
        """Augmented estimate [x, d] (8,) (a copy)."""
        return self._x.copy()

    @z_hat.setter
    def z_hat(self, value):
        self._x[:] = _state_vector(value, NX + NU, "z_hat")

    def _condition_error(self, k, tag) -> FilterError:
        theta = self.settings.theta_bar
        return FilterError(f"H-infinity filter condition failed at step {k} (augmented "
                           f"filter, theta_bar = {theta}); lower theta_bar or use "
                           f"on_failure='hold'{tag}", theta_bar=theta, step=k)

    def _not_pd_error(self, k, tag) -> FilterError:
        return FilterError(f"predicted covariance P^-({k}) of the augmented filter is not "
                           f"positive definite{tag}", theta_bar=self.settings.theta_bar,
                           step=k)


class CableLimits_C(ctypes.Structure):
    """Mirror of crane_cable_limits (csrc/crane_cables.h)."""

    _fields_ = [("motors", ctypes.c_double * 4), ("tension_band", ctypes.c_double * 2),
                ("torque_limit", ctypes.c_int), ("drum", ctypes.c_double * 3)]


def cable_limits(projection) -> CableLimits_C:
    """The crane_cable_limits of a ``tension.TensionProjection`` (band, motors, drums,
    torque limit)."""
    lim = CableLimits_C()
    lim.motors[:] = list(projection.motors)
    lim.tension_band[:] = [projection.lo, projection.hi]
    lim.torque_limit = int(projection.torque_limit)
    lim.drum[:] = list(projection.drum)
    return lim


class SimConfig_C(ctypes.Structure):
    """Mirror of crane_sim_config (csrc/crane_sim.h)."""

    _fields_ = [("p_model", ctypes.c_double * 4), ("p_plant", ctypes.c_double * 4),
                ("Ts", ctypes.c_double), ("substeps", ctypes.c_int), ("n", ctypes.c_int),
                ("use_filter", ctypes.c_int), ("hold", ctypes.c_int),
                ("mass_estimate", ctypes.c_int), ("mass_range", ctypes.c_double * 2),
                ("tension_projection", ctypes.c_int), ("cables", CableLimits_C),
                ("n_rho_fallback", ctypes.c_int),
                ("rho_fallback", ctypes.c_double * MAX_RHO_FALLBACK),
                ("rho_backoff", ctypes.c_double)]

STRUCTS.update({"crane_hinf_tuning": Tuning_C, "crane_hinf_info": Info_C,
                "crane_hinf_block": Block_C,
                "crane_hkf_settings": HKFSettings_C, "crane_dhkf_settings": DHKFSettings_C,
                "crane_sim_config": SimConfig_C, "crane_cable_limits": CableLimits_C})

#: LoopConfig.mass_estimate -> crane_sim_config.mass_estimate
SIM_MASS_ESTIMATE = {"none": 0, "cart": 1, "payload": 2}


SIM_OK, SIM_CONTROL_FAILED, SIM_FILTER_FAILED, SIM_DIVERGED, SIM_BAD_INPUT, \
    SIM_TENSION_SINGULAR = range(6)
SIM_FLAG_COLD, SIM_FLAG_HELD, SIM_FLAG_FILTER, SIM_FLAG_PROJECTED, SIM_FLAG_BUDGET, \
    SIM_FLAG_RHO_RAISED, SIM_FLAG_BACKED_OFF, SIM_FLAG_TORQUE_LIMITED, \
    SIM_FLAG_TORQUE_INFEASIBLE = 1, 2, 4, 8, 16, 32, 64, 128, 256
SIM_RHO_RUNG_SHIFT = 9  # flags >> this: j + 1 of the rho_fallback factor that solved


def run_loop_c(reference, x0, *, params: Params, plant_params: Params | None = None,
               tuning: Tuning | None = None, config=None, filter_settings=None,
               disturbance_settings=None, seed: int = 0, name: str = "run", lib=None,
               geom=None):
    """``loop.run_loop`` with the whole loop in C (csrc/crane_sim.c): plant, filter and
    controller, one ctypes call per run. Returns a ``loop.RunResult``.

    The same loop as ``run_loop(..., controller=CHinfController(...))``: the reference
    and the measurement noise (the same seeded draws as ``hkf.measure``) are computed
    here, everything else in C. With ``config.offset_free`` (the default) the 8-state
    disturbance filter (csrc/crane_dhkf.c, ``disturbance_settings``) runs every sample
    (on exact measurements with ``state_source="true"``, where only its d_hat is used),
    the step gets ``u_ff - d_hat`` and d_hat is in ``result.extra["d_hat"]`` (N, 2), as
    in ``run_loop``. Equal to that Python loop to round-off (tests/test_clib.py).
    Differences: the cold start (k = 0) and the fallback after a failed step are the C
    sign-function solve, not SciPy; ``step_times`` holds the run's mean time per sample.
    With ``config.tension_projection`` the C loop projects u (csrc/crane_cables.c
    ``crane_project_input``, the arithmetic of ``crane_ctrl.tension``) on the band of
    ``geom`` (default geometry), with ``config.torque_limit`` also on its winch torques;
    the samples are in ``extra["tension_projected"]`` (and ``["torque_limited"]``,
    ``["torque_infeasible"]``).

    Raises ValueError for a configuration it does not run (``warm_start=False``),
    RiccatiError / FilterError / DivergenceError at the sample where the run stopped
    (as ``run_loop``).
    """
    tuning = tuning or Tuning()
    config = config or LoopConfig()
    plant_params = plant_params or params
    if not config.warm_start:
        raise ValueError("run_loop_c needs config.warm_start=True")
    for label, pp in (("params", params), ("plant_params", plant_params)):
        if not isinstance(pp, Params):
            raise ValueError(f"{label} must be a Params; got {type(pp).__name__}")
    offset_free = bool(config.offset_free)
    dist = None
    if offset_free:
        dist = disturbance_settings or DisturbanceSettings()
        if not isinstance(dist, DisturbanceSettings):
            raise ValueError(f"disturbance_settings must be a DisturbanceSettings; got "
                             f"{type(dist).__name__}")
    lib = load_library(lib)
    x0 = as_vector(x0, NX, "x0").copy()
    N = config.n_samples
    T, XD, UFF = _sampled_reference(reference, config)
    fs_c, P0f, noise = _filter_arguments(params, filter_settings, dist, config, seed)
    cfg = _sim_config(params, plant_params, config, geom)
    tun = make_tuning(tuning, max_iter=config.max_iter)
    X, XH = np.zeros((N, NX)), np.zeros((N, NX))
    U, KN = np.zeros((N, NU)), np.full(N, np.nan)
    DH = np.zeros((N, NU))
    flags = np.zeros(N, dtype=np.intc)
    x_final = np.zeros(NX)
    n_done = ctypes.c_int(0)
    work = Workspace(lib.crane_sim_work_size())
    XDc, UFFc = np.ascontiguousarray(XD), np.ascontiguousarray(UFF)
    null = ctypes.c_void_p(None)
    fs_p = ctypes.byref(fs_c) if fs_c is not None else null
    P0_p = _ptr(P0f) if P0f is not None else null
    noise_p = _ptr(noise) if noise is not None else null
    tic = time.perf_counter()
    if offset_free:
        status = lib.crane_sim_run_offset_free(
            ctypes.byref(cfg), ctypes.byref(tun), fs_p, P0_p, _ptr(x0), _ptr(XDc),
            _ptr(UFFc), noise_p, null, _ptr(X), _ptr(XH), _ptr(U), _ptr(KN), _ptr(DH),
            _ptr(flags), _ptr(x_final), ctypes.byref(n_done), work.ptr)
    else:
        status = lib.crane_sim_run(
            ctypes.byref(cfg), ctypes.byref(tun), fs_p, P0_p, _ptr(x0), _ptr(XDc),
            _ptr(UFFc), noise_p, null, _ptr(X), _ptr(XH), _ptr(U), _ptr(KN), _ptr(flags),
            _ptr(x_final), ctypes.byref(n_done), work.ptr)
    elapsed = time.perf_counter() - tic
    if status != SIM_OK:
        _raise_sim_status(status, n_done.value, config, tuning, offset_free)
    failures, stats = _flagged_samples(flags, T, config)
    extra = {"d_hat": DH} if offset_free else {}
    if config.rho_fallback:  # rho scheduling: as the per-sample controllers report it
        extra.update(_rho_raised(flags[:n_done.value], tuning.rho, config.rho_fallback, stats,
                                 probed=config.rho_backoff > 0))
    if config.tension_projection:
        projected = np.nonzero(flags & SIM_FLAG_PROJECTED)[0]
        extra["tension_projected"] = projected.astype(int)
        if projected.size:  # as the per-sample controllers' counts: present when > 0
            stats["tension_projected"] = int(projected.size)
        if config.torque_limit:
            for key, bit in (("torque_limited", SIM_FLAG_TORQUE_LIMITED),
                             ("torque_infeasible", SIM_FLAG_TORQUE_INFEASIBLE)):
                ks = np.nonzero(flags & bit)[0]
                extra[key] = ks.astype(int)
                if ks.size:
                    stats[key] = int(ks.size)
    if config.mass_estimate != "none":  # the model p the C step used (same formula)
        est = [estimated_params(params.vector(), d, config.mass_estimate) for d in DH]
        extra["p_hat"] = np.array([e[0] for e in est])
        extra["mass_clipped"] = int(sum(e[1] for e in est))
    return RunResult(
        name=name, t=T, x=X, x_hat=XH, x_d=XD, u=U, u_ff=UFF, K_norm=KN, x_final=x_final,
        riccati_failures=failures,
        filter_fallbacks=[int(k) for k in np.nonzero(flags & SIM_FLAG_FILTER)[0]],
        solver_stats=stats, step_times=np.full(N, elapsed / N),
        settings=run_settings(config, tuning, controller="hinf-c-loop", seed=seed,
                              params=params, plant_params=plant_params,
                              step_times="mean per sample of the whole C run"),
        extra=extra)


def _sampled_reference(reference, config) -> tuple:
    """(T (N,), x_d (N, 6), u_ff (N, 2)) of the run: the reference on the sample grid,
    its feedforward with ``feedforward = "model"`` (else 0)."""
    N = config.n_samples
    T = np.arange(N) * config.Ts
    XD = np.empty((N, NX))
    UFF = np.zeros((N, NU))
    for k in range(N):
        x_d, u_d = reference_at(reference, T[k]) if k == 0 else reference.at(T[k])
        XD[k] = x_d
        if config.feedforward == "model":
            UFF[k] = u_d
    return T, XD, UFF


def _filter_arguments(params, filter_settings, dist, config, seed: int) -> tuple:
    """(C filter settings, prior covariance, measurement noise (N, 3)) of the run; None
    for what it does not use (no filter: true state without offset-free tracking)."""
    use_filter = config.state_source == "estimate"
    fs_c, P0f, noise = None, None, None
    if use_filter or config.offset_free:
        p_f, fset, Ts_f = filter_arguments(params, filter_settings or FilterSettings(),
                                           config.Ts, config.riccati_policy)
        if config.offset_free:
            fs_c = make_disturbance_settings(p_f, fset, dist, Ts_f, config.riccati_policy)
            P0f = disturbance_prior(fset, dist)
        else:
            fs_c = make_filter_settings(p_f, fset, Ts_f, config.riccati_policy)
            P0f = np.asfortranarray(np.array(fset.P0, dtype=float))
        if use_filter:
            rng = np.random.default_rng(seed)
            std = np.asarray(fset.meas_noise_std, dtype=float)
            # the draws of N calls hkf.measure(x, rng, std), in the same order
            noise = std * rng.standard_normal((config.n_samples, 3))
    return fs_c, P0f, noise


def _sim_config(params, plant_params, config, geom) -> "SimConfig_C":
    """The crane_sim_config of the run (models, sampling, policy, mass estimate, the
    tension projection's band and motors)."""
    cfg = SimConfig_C()
    cfg.p_model[:] = params.vector().tolist()
    cfg.p_plant[:] = plant_params.vector().tolist()
    cfg.Ts, cfg.substeps, cfg.n = float(config.Ts), int(config.substeps), int(config.n_samples)
    cfg.use_filter = int(config.state_source == "estimate")
    cfg.hold = int(config.riccati_policy == "hold")
    cfg.mass_estimate = SIM_MASS_ESTIMATE[config.mass_estimate]
    cfg.mass_range[:] = list(MASS_ESTIMATE_RANGE)  # the clip, passed in (C keeps no copy)
    if config.tension_projection:
        cfg.tension_projection = 1
        cfg.cables = cable_limits(TensionProjection(geom or CableGeometry(),
                                                    config.projection_margin,
                                                    torque_limit=config.torque_limit))
    cfg.n_rho_fallback = len(config.rho_fallback)  # LoopConfig checked the factors
    cfg.rho_fallback[:len(config.rho_fallback)] = list(config.rho_fallback)
    cfg.rho_backoff = config.rho_backoff
    return cfg


def _raise_sim_status(status: int, n: int, config, tuning, offset_free: bool) -> None:
    """The error of a C loop that stopped at sample ``n`` with ``status`` (as run_loop's)."""
    t = n * config.Ts
    where = f"sample k={n} (t={t:.2f} s)"
    if status == SIM_CONTROL_FAILED:
        raise RiccatiError(f"{where}: the C control step and its cold start found no "
                           f"stabilising solution (rho={tuning.rho})", rho=tuning.rho)
    if status == SIM_FILTER_FAILED:
        which = "offset-free (augmented) filter" if offset_free else "filter"
        raise FilterError(f"{where}: the C {which} step failed", step=n)
    if status == SIM_DIVERGED:
        raise DivergenceError(f"{where}: the plant state became non-finite")
    if status == SIM_TENSION_SINGULAR:
        raise WorkspaceError(f"{where}: tension projection: the cart estimate is on "
                             "the line through the motors (no tension map)")
    raise ValueError(f"crane_sim_run rejected its input (status {status})")


def _rho_raised(flags, rho, factors, stats, *, probed: bool = False) -> dict:
    """extra["rho_raised"], ["rho_raised_rho"] of a C loop from its flags; adds the counts
    "rho_raised" and "rho_tried" (a raised sample at factor j tried j + 1 factors, a held
    one all of them) to ``stats`` when > 0, as ``HinfControllerBase`` counts them, and with
    ``probed`` (loop.rho_backoff > 0: one probe per rung tried and one on each sample
    whose own rho solved) "rho_probed" and "rho_backed_off" alike."""
    ks = np.nonzero(flags & SIM_FLAG_RHO_RAISED)[0]
    rungs = flags[ks] >> SIM_RHO_RUNG_SHIFT
    held = int(np.count_nonzero(flags & SIM_FLAG_HELD))
    tried = int(rungs.sum()) + len(factors) * held
    if ks.size:
        stats["rho_raised"] = int(ks.size)
    if tried:
        stats["rho_tried"] = tried
    if probed:
        backed_off = int(np.count_nonzero(flags & SIM_FLAG_BACKED_OFF))
        solved = len(flags) - ks.size - held + backed_off  # samples whose own rho solved
        if tried + solved:
            stats["rho_probed"] = tried + solved
        if backed_off:
            stats["rho_backed_off"] = backed_off
    return rho_raised_extra([(int(k), rho * factors[j - 1]) for k, j in zip(ks, rungs)])


def _flagged_samples(flags, T, config) -> tuple[list, dict]:
    """(riccati_failures, solver_stats) of a C loop from its per-sample flags: held
    samples, cold-start fallbacks, samples on the iteration budget."""
    N = len(flags)
    held = np.nonzero(flags & SIM_FLAG_HELD)[0]
    cold = np.nonzero(flags & SIM_FLAG_COLD)[0]
    budget = int(np.count_nonzero(flags & SIM_FLAG_BUDGET))
    failures = [{"k": int(k), "t": float(T[k]),
                 "message": ("C step on its iteration cap (max_iter="
                             f"{config.max_iter}) and cold start failed; last K kept"
                             if flags[k] & SIM_FLAG_BUDGET else
                             "no stabilising solution (C step and cold start); last K kept")}
                for k in held]
    stats = {"newton": int(N - held.size - cold.size), "fallback": int(cold.size),
             "cold_start": 1 + int(cold.size), "held": int(held.size)}
    if budget:  # as CHinfController's count: present when > 0 (then a cold start here)
        stats["budget_exhausted"] = budget
    return failures, stats
