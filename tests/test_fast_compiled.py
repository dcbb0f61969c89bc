"""The fast path's fused CasADi calls compiled to C (fast.FastHinfController,
hkf.HInfKalmanFilter and offsetfree.DisturbanceFilter with compiled=True): the C LU
of the compiled step against NumPy's LAPACK solve, compiled against CasADi's VM along
a closed loop, and the VM fallback when no compiler works (it runs, says why, gives
the VM's numbers)."""

import casadi as ca
import numpy as np
import pytest
from conftest import needs_cc

from crane_ctrl import compiled, fast, hkf, offsetfree, scenarios
from crane_ctrl.loop import LoopConfig, Tuning, run_loop
from crane_ctrl.model import Params
from crane_ctrl.refs import Setpoint

PARAMS, TUNING = Params(), Tuning()


def _lu_solver(n, tmp_path, monkeypatch):
    monkeypatch.setenv("CRANE_HINF_CACHE_DIR", str(tmp_path))
    M, b = ca.MX.sym("M", n, n), ca.MX.sym("b", n)
    f = ca.Function("t_lu", [M, b], [fast._lu_solve_function(n)(M, b)])
    (fc,) = compiled.compiled_functions([f], "t_lu", compiled.FAST_OPT_FLAGS)
    return lambda A, rhs: np.asarray(fc(A, rhs)).ravel()


@needs_cc
def test_the_compiled_steps_lu_solves_like_lapack(tmp_path, monkeypatch):
    """The C LU (partial pivoting) against numpy.linalg.solve (LAPACK dgesv) on random
    and pivot-demanding systems; an exactly singular system gives NaN."""
    n = 7
    solve = _lu_solver(n, tmp_path, monkeypatch)
    rng = np.random.default_rng(3)
    for trial in range(20):
        A = rng.standard_normal((n, n))
        if trial % 2:
            A[0, 0] = 0.0  # no LU without a row swap
            A[:, 3] *= 1e-6  # badly scaled column
        rhs = rng.standard_normal(n)
        ref = np.linalg.solve(A, rhs)
        cond = np.linalg.cond(A)
        assert np.abs(solve(A, rhs) - ref).max() <= 1e-14 * cond * np.abs(ref).max()
    A = rng.standard_normal((n, n))
    A[:, 2] = 0.0
    assert np.all(np.isnan(solve(A, rng.standard_normal(n))))


def _closed_loop(compiled_flag, duration=2.0):
    sc = scenarios.get(["s3_down_left"])[0]
    ref = Setpoint(sc.target[0], sc.target[1], PARAMS)
    ctrl = fast.FastHinfController(PARAMS, TUNING, policy="hold", compiled=compiled_flag)
    cfg = LoopConfig(duration=duration, state_source="true", offset_free=False)
    res = run_loop(ref, sc.x0(), params=PARAMS, plant_params=PARAMS.replace(M=1.3),
                   tuning=TUNING, config=cfg, controller=ctrl, seed=1)
    return ctrl, res


FILTERS = (hkf.HInfKalmanFilter, offsetfree.DisturbanceFilter)


def _filter_run(compiled_flag, res, cls=hkf.HInfKalmanFilter):
    """The filter along a run's true states and inputs: (estimates, covariances)."""
    f = cls(PARAMS, res.x[0] + 0.01, compiled=compiled_flag)
    rng = np.random.default_rng(5)
    xs, Ps = [], []
    for k in range(len(res.u)):
        xs.append(f.update(hkf.measure(res.x[k], rng, f.settings.meas_noise_std), k))
        Ps.append(f.P)
        f.predict(res.u[k])
    return f, np.array(xs), np.array(Ps)


@needs_cc
def test_compiled_step_and_filter_agree_with_the_casadi_vm():
    """2 s of closed loop on a +30 % cart-mass plant: the compiled step (its own LU) and
    the VM step (LAPACK's LU) give u, K, P equal to 1e-12 relative with the same solver
    counts; the compiled filter equals the VM filter (the same SX operations)."""
    c_ctrl, c_res = _closed_loop(True)
    v_ctrl, v_res = _closed_loop(False)
    assert c_ctrl.evaluation == fast.EVAL_COMPILED and v_ctrl.evaluation == fast.EVAL_VM
    assert c_ctrl.stats == v_ctrl.stats and c_ctrl.stats["newton"] >= 190
    np.testing.assert_allclose(c_res.u, v_res.u, rtol=1e-12, atol=1e-12 * np.abs(v_res.u).max())
    np.testing.assert_allclose(c_res.K_norm, v_res.K_norm, rtol=1e-12)
    np.testing.assert_allclose(c_ctrl.P, v_ctrl.P, rtol=1e-12, atol=1e-12 * np.abs(v_ctrl.P).max())
    for cls in FILTERS:
        cf, c_x, c_P = _filter_run(True, v_res, cls)
        vf, v_x, v_P = _filter_run(False, v_res, cls)
        assert cf.evaluation == hkf.EVAL_COMPILED and vf.evaluation == hkf.EVAL_VM
        np.testing.assert_allclose(c_x, v_x, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(c_P, v_P, rtol=1e-12, atol=1e-12 * np.abs(v_P).max())


def test_without_a_compiler_the_vm_runs_and_says_why(monkeypatch, tmp_path):
    """CC=false (a compiler that always fails), empty cache: both classes fall back to
    CasADi's VM, name the failure in ``evaluation`` and give the VM path's numbers."""
    monkeypatch.setenv("CRANE_HINF_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", "false")
    monkeypatch.setattr(fast, "_FUSED_CACHE", {})
    caches = (hkf._fused_functions, offsetfree._fused_functions)
    for cache in caches:
        cache.cache_clear()
    try:
        ctrl, res = _closed_loop(True, duration=0.5)
        runs = [_filter_run(True, res, cls) for cls in FILTERS]
    finally:
        for cache in caches:
            cache.cache_clear()  # the next filter compiles (or loads) again
    for obj in (ctrl, *(filt for filt, _, _ in runs)):
        assert obj.evaluation.startswith("CasADi VM (not compiled: compiling "), obj.evaluation
        assert "failed" in obj.evaluation
    vm_ctrl, vm_res = _closed_loop(False, duration=0.5)
    assert np.array_equal(res.u, vm_res.u) and ctrl.stats == vm_ctrl.stats
    for cls, (_, xs, _) in zip(FILTERS, runs):
        _, vm_xs, _ = _filter_run(False, vm_res, cls)
        assert np.array_equal(xs, vm_xs)


@pytest.mark.parametrize("compiled_flag", [True, False])
def test_a_singular_warm_start_falls_back_to_the_cold_solve(compiled_flag):
    """P = 0 as the warm start makes the first Lyapunov system singular (A - S P = A has
    eigenvalues 0, the cart's positions): the warm step is rejected, not an exception
    (the VM's LAPACK LU raised RuntimeError before), counted as a fallback, and u is the
    cold SciPy solve's."""
    sc = scenarios.get(["s3_down_left"])[0]
    x = sc.x0()
    u0 = np.array([5.0, 5.0])
    ctrl = fast.FastHinfController(PARAMS, TUNING, compiled=compiled_flag)
    ref = fast.FastHinfController(PARAMS, TUNING, compiled=compiled_flag, warm_start=False)
    ctrl.step(x, u0, x, u0, 0)
    ctrl.P = np.zeros((6, 6))
    u = ctrl.step(x, u0, x, u0, 1)
    assert ctrl.stats.get("fallback", 0) == 1 and ctrl.stats["scipy"] == 2
    np.testing.assert_allclose(u, ref.step(x, u0, x, u0, 1), rtol=1e-9)


def test_compiled_flag_is_validated():
    with pytest.raises(ValueError, match="compiled must be True or False"):
        fast.FastHinfController(PARAMS, TUNING, compiled=1)
    with pytest.raises(ValueError, match="compiled must be True or False"):
        hkf.HInfKalmanFilter(PARAMS, np.zeros(6), compiled="yes")
