"""CasADi functions compiled once per machine (crane_ctrl.compiled): the same values as
CasADi's own evaluation, a cached library reused, a clear error when compiling fails."""

import casadi as ca
import numpy as np
import pytest

from crane_ctrl import compiled
from crane_ctrl.errors import CBackendError


def _function(scale=2.0):
    x = ca.SX.sym("x", 3)
    return ca.Function("t_compiled", [x], [ca.vertcat(ca.sin(x[0]) * x[1], scale * x[2] ** 3)])


def test_compiled_function_matches_casadi_and_is_cached(monkeypatch, tmp_path):
    monkeypatch.setenv("CRANE_HINF_CACHE_DIR", str(tmp_path))
    f = _function()
    (fc,) = compiled.compiled_functions([f], "t_lib")
    x = np.array([0.3, -1.2, 0.7])
    np.testing.assert_allclose(np.asarray(fc(x)), np.asarray(f(x)), rtol=1e-15)
    libs = list(tmp_path.glob("casadi/*/t_lib.so"))
    assert len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    compiled.compiled_functions([f], "t_lib")  # unchanged code: loaded, not rebuilt
    assert libs[0].stat().st_mtime_ns == stamp
    compiled.compiled_functions([_function(scale=3.0)], "t_lib")  # changed code: new key
    assert len(list(tmp_path.glob("casadi/*/t_lib.so"))) == 2


def test_a_failing_compiler_is_a_one_line_error(monkeypatch, tmp_path):
    monkeypatch.setenv("CRANE_HINF_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", "false")
    with pytest.raises(CBackendError, match="compiling t_lib.so failed"):
        compiled.compiled_functions([_function()], "t_lib")


def test_a_cached_library_that_does_not_load_is_a_one_line_error(monkeypatch, tmp_path):
    monkeypatch.setenv("CRANE_HINF_CACHE_DIR", str(tmp_path))
    f = _function(scale=5.0)
    compiled.compiled_functions([f], "t_lib")
    (lib,) = tmp_path.glob("casadi/*/t_lib.so")
    lib.write_bytes(b"not a shared library")
    with pytest.raises(CBackendError, match="loading .*t_lib.so failed"):
        compiled.compiled_functions([f], "t_lib")
