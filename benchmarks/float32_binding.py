"""The ctypes binding of the single-precision C library (``-DCRANE_FLOAT32``,
:func:`benchmarks.float32.build`'s shared library): the float layouts of cbackend's
struct mirrors, derived from them and checked against the library's crane_abi.c, the
float step as a per-sample controller and the two float filters behind the C filters'
contract (the loop takes them as ``filter_class``). ``cbackend`` itself is double.
"""

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np

from crane_ctrl import cbackend
from crane_ctrl.controller import HinfControllerBase
from crane_ctrl.errors import CBackendError, RiccatiError
from crane_ctrl.loop import Tuning
from crane_ctrl.model import Params

#: the structs of the float build (crane_real fields); it has no crane_sim_config
FLOAT_STRUCTS = ("crane_hinf_tuning", "crane_hinf_info", "crane_hinf_block",
                 "crane_hkf_settings", "crane_dhkf_settings", "crane_cable_limits")


def _float_type(t):
    if t is ctypes.c_double:
        return ctypes.c_float
    if isinstance(t, type) and issubclass(t, ctypes.Array):
        return _float_type(t._type_) * t._length_
    if isinstance(t, type) and issubclass(t, ctypes.Structure):
        return float_mirror(t)
    return t


@lru_cache(maxsize=None)
def float_mirror(cls):
    """The ctypes mirror ``cls`` of ``cbackend`` (a struct of crane_real fields) as
    the float build lays it out: every c_double a c_float, in arrays and nested
    structs alike. Derived, not kept by hand; :func:`check_float_layout` checks it
    against the float library's compiler (crane_abi.c)."""
    fields = [(name, _float_type(t)) for name, t in cls._fields_]
    return type(cls.__name__ + "_f32", (ctypes.Structure,), {"_fields_": fields})


def to_float(obj):
    """A :func:`float_mirror` instance holding the values of ``obj`` (rounded to float)."""
    out = float_mirror(type(obj))()
    for name, t in type(obj)._fields_:
        value = getattr(obj, name)
        if issubclass(t, ctypes.Structure):
            setattr(out, name, to_float(value))
        elif issubclass(t, ctypes.Array):
            getattr(out, name)[:] = list(value)
        else:
            setattr(out, name, value)
    return out


def check_float_layout(lib) -> None:
    """CBackendError if a float mirror differs from the float library's struct."""
    diff = cbackend.layout_differences(
        lib, {n: float_mirror(cbackend.STRUCTS[n]) for n in FLOAT_STRUCTS})
    if diff:
        raise CBackendError(f"the float build's structs differ from their mirrors: "
                            f"{'; '.join(diff)}")


@lru_cache(maxsize=None)
def load_float_library(path: Path) -> ctypes.CDLL:
    """The float shared library of :func:`build` (``shared=True``), layout-checked. The
    return types are cbackend's (``_SIGNATURES``) for each function it has; the
    arguments are left unchecked, since cbackend's name its double structs."""
    lib = ctypes.CDLL(str(path))
    for name, (_, restype) in cbackend._SIGNATURES.items():
        if hasattr(lib, name):  # not crane_sim_* (double only)
            getattr(lib, name).restype = restype
    check_float_layout(lib)
    return lib


def _fptr(a):
    return a.ctypes.data_as(ctypes.c_void_p)


class Float32Controller(HinfControllerBase):
    """The float step as a per-sample controller: its own C cold start at the first
    sample, then ``crane_hinf_step`` warm; a failed sample raises RiccatiError, so
    the base class's policy holds the last gain (recorded in ``failures``)."""

    name = "hinf-c-float32"

    def __init__(self, params: Params, tuning: Tuning, lib_path: Path, *, policy="hold"):
        super().__init__(params, tuning, policy=policy)
        self.lib = load_float_library(Path(lib_path))
        size = self.lib.crane_hinf_work_size()
        self._work = np.zeros((size + 7) // 8)
        self._tun = to_float(cbackend.make_tuning(tuning))
        self._info = float_mirror(cbackend.Info_C)()
        self._in = np.zeros(16, dtype=np.float32)
        self._p = np.asarray(self.p, dtype=np.float32)
        self._Pf = np.zeros(36, dtype=np.float32)
        self._Kf = np.zeros(12, dtype=np.float32)
        self._uf = np.zeros(2, dtype=np.float32)

    def _params_changed(self) -> None:
        self._p = np.asarray(self.p, dtype=np.float32)

    def _load(self, x_hat, u_prev, x_d, u_ff) -> None:
        self._in[:] = np.concatenate((x_hat, u_prev, x_d, u_ff))

    def _solve(self, rho, k: int) -> np.ndarray:
        i, lib = self._in, self.lib
        if self.K is None:
            A, B = np.zeros(36, np.float32), np.zeros(12, np.float32)
            st = lib.crane_hinf_linearize(_fptr(i[0:6]), _fptr(i[6:8]), _fptr(self._p),
                                          _fptr(A), _fptr(B))
            if st == 0:
                st = lib.crane_hinf_cold_start(_fptr(A), _fptr(B), ctypes.byref(self._tun),
                                               _fptr(self._Pf), _fptr(self._Kf),
                                               ctypes.byref(self._info), _fptr(self._work))
            if st != 0:
                raise RiccatiError(f"float cold start failed (status {st})")
        st = lib.crane_hinf_step(_fptr(i[0:6]), _fptr(i[6:8]), _fptr(i[8:14]), _fptr(i[14:16]),
                                 _fptr(self._p), ctypes.byref(self._tun), _fptr(self._Pf),
                                 _fptr(self._uf), _fptr(self._Kf), _fptr(self._Pf),
                                 ctypes.byref(self._info), _fptr(self._work))
        if st != 0:
            self._count("float_failed")
            raise RiccatiError(f"float step status {st} (failed check "
                               f"{self._info.failed_check})")
        self._n_newton += 1
        self.K = self._Kf.reshape((2, 6), order="F").astype(float)
        self.P = self._Pf.reshape((6, 6), order="F").astype(float)
        return self._uf.astype(float)

    def _law(self) -> np.ndarray:
        i = self._in.astype(float)
        return i[14:16] - self.K @ (i[0:6] - i[8:14])


class _Float32Filter:
    """What the float filters change in their double twins (``cbackend._CFilter``): the
    library (``lib``: :func:`build`'s shared library, required), the settings struct
    and the state and covariance in crane_real = float; the loop sees float64 copies."""

    _dtype = np.float32

    def _library(self, lib):
        if lib is None:
            raise ValueError("lib: the float build's shared library (benchmarks.float32.build)")
        return load_float_library(Path(lib))

    def _c_struct(self, settings_c):
        return to_float(settings_c)

    @property
    def P(self) -> np.ndarray:
        return self._P.astype(float)

    @P.setter
    def P(self, value):
        cbackend._CFilter.P.fset(self, value)

    def update(self, y, k: int) -> np.ndarray:
        return super().update(y, k).astype(float)


class Float32HKF(_Float32Filter, cbackend.CHKF):
    """``crane_hkf`` of the float build behind ``cbackend.CHKF``'s contract."""

    name = "hkf-c-float32"

    @property
    def x_hat(self) -> np.ndarray:
        return self._x.astype(float)

    @x_hat.setter
    def x_hat(self, value):
        cbackend.CHKF.x_hat.fset(self, value)


class Float32DisturbanceFilter(_Float32Filter, cbackend.CDisturbanceFilter):
    """``crane_dhkf`` (the offset-free filter) of the float build behind
    ``cbackend.CDisturbanceFilter``'s contract."""

    name = "dhkf-c-float32"

    @property
    def x_hat(self) -> np.ndarray:
        return self._x[:6].astype(float)

    @property
    def d_hat(self) -> np.ndarray:
        return self._x[6:].astype(float)

    @property
    def z_hat(self) -> np.ndarray:
        return self._x.astype(float)

    @z_hat.setter
    def z_hat(self, value):
        cbackend.CDisturbanceFilter.z_hat.fset(self, value)
