"""The closed loop and the plant against independent truths."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crane_ctrl import model
from crane_ctrl.errors import RiccatiError
from crane_ctrl.hinf import min_rho
from crane_ctrl.loop import LoopConfig, Tuning, convergence_times, rmse, run_loop
from crane_ctrl.plant import Plant
from crane_ctrl.refs import Setpoint

TRUE = dict(state_source="true")


def test_plant_rk4_matches_tight_integrator(params, rng):
    plant = Plant(params, Ts=0.01, substeps=10)
    x = np.array([0.1, 0.5, 1.0, -0.3, 0.5, 1.0])
    for _ in range(20):
        u = np.array([rng.uniform(-5, 5), rng.uniform(10, 30)])
        sol = solve_ivp(lambda t, s, u=u: model.xdot(s, u, params), (0, 0.01), x, method="DOP853",
                        rtol=1e-13, atol=1e-13)
        x_next = plant.step(x, u)
        assert np.abs(x_next - sol.y[:, -1]).max() < 1e-10
        x = x_next


def test_closed_loop_converges_from_random_initial_states(params, rng):
    target = Setpoint(0.2, 1.2, params)
    for _ in range(20):
        x0 = np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.3, 0.3), rng.uniform(0.5, 1.8),
                       rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)])
        res = run_loop(target, x0, params=params, config=LoopConfig(duration=8.0, **TRUE))
        err = res.x_final - target.at(0)[0]
        assert np.abs(err).max() < 1e-3, (x0, err)


def test_feedforward_none_leaves_the_predicted_gravity_offset(params):
    """u = -K e holds the cart only where -K e = [0, (M+m) g]: with theta and the
    velocities zero, e = (ex, ey) solves K[:, (0, 2)] e = -[0, (M+m) g]."""
    target = Setpoint(0.0, 1.0, params)
    x0 = target.at(0)[0]
    # Started at the setpoint, u = -K e = 0 is free fall, where (A, B) is not
    # stabilisable and Eq 49 has no solution for any rho: start below it.
    cfg = LoopConfig(duration=15.0, feedforward="none", **TRUE)
    res = run_loop(target, x0 - [0.1, 0, 1.0, 0, 0, 0], params=params, config=cfg)
    A, B = model.linearize(res.x_final, res.u[-1], params)
    K = solve_gain(A, B)
    e_pred = np.linalg.solve(K[:, [0, 2]], -np.array([0.0, (params.M + params.m) * params.g]))
    e = (res.x_final - x0)[[0, 2]]
    assert abs(e[1]) > 0.1  # a large sag ...
    np.testing.assert_allclose(e, e_pred, rtol=0.02, atol=1e-4)  # ... as predicted
    res_ff = run_loop(target, x0 - [0.1, 0, 1.0, 0, 0, 0], params=params,
                      config=LoopConfig(duration=15.0, **TRUE))
    assert np.abs(res_ff.x_final - x0).max() < 1e-5  # model feedforward removes it


def test_feedforward_none_from_the_setpoint_is_refused_clearly(params):
    target = Setpoint(0.0, 1.0, params)
    with pytest.raises(RiccatiError, match="sample k=1"):
        run_loop(target, target.at(0)[0], params=params,
                 config=LoopConfig(duration=1.0, feedforward="none", riccati_policy="raise",
                                   rho_fallback=[], **TRUE))


def solve_gain(A, B):
    from crane_ctrl.hinf import solve_hinf_are
    t = Tuning()
    return solve_hinf_are(A, B, t.Q, r=t.r, rho=t.rho).K


def infeasible_schedule(params):
    A, B = model.linearize([0, 0, 1, 0, 0, 0], [0, 20], params)
    bad = 0.5 * min_rho(A, B, Tuning().Q, r=Tuning().r)
    return lambda k: bad if 50 <= k < 60 else Tuning().rho


@pytest.mark.parametrize("backend", ["reference", "fast"])
def test_raise_policy_stops_at_the_first_infeasible_sample(params, backend):
    cfg = LoopConfig(duration=1.0, riccati_policy="raise", backend=backend, rho_fallback=[],
                     **TRUE)
    with pytest.raises(RiccatiError, match=r"sample k=50 .*rho=") as err:
        run_loop(Setpoint(0.3, 1.0, params), np.array([0, 0, 1, 0, 0, 0.0]), params=params,
                 config=cfg, rho_schedule=infeasible_schedule(params))
    assert err.value.min_rho is not None


@pytest.mark.parametrize("backend", ["reference", "fast"])
def test_hold_policy_keeps_the_gain_and_reports_each_sample(params, backend):
    cfg = LoopConfig(duration=3.0, riccati_policy="hold", backend=backend, rho_fallback=[],
                     **TRUE)
    res = run_loop(Setpoint(0.3, 1.0, params), np.array([0, 0, 1, 0, 0, 0.0]), params=params,
                   config=cfg, rho_schedule=infeasible_schedule(params))
    assert [f["k"] for f in res.riccati_failures] == list(range(50, 60))
    assert all(f["t"] == pytest.approx(f["k"] * 0.01) for f in res.riccati_failures)
    assert np.all(np.isfinite(res.u))
    np.testing.assert_array_equal(res.K_norm[50:60], res.K_norm[49])  # the held gain
    assert np.abs(res.x_final[[0, 2]] - [0.3, 1.0]).max() < 0.02


def test_fast_and_reference_backends_agree(params):
    ref = Setpoint(-0.4, 1.4, params)
    x0 = np.array([0.3, 0, 0.8, 0, 0.1, 0])
    a = run_loop(ref, x0, params=params, config=LoopConfig(duration=2, backend="reference",
                                                           **TRUE))
    b = run_loop(ref, x0, params=params, config=LoopConfig(duration=2, backend="fast", **TRUE))
    np.testing.assert_allclose(b.u, a.u, rtol=1e-9, atol=1e-9)


def test_metrics_definitions():
    t = np.arange(0, 5, 0.01)
    err = np.zeros((len(t), 6))
    err[:, 0] = np.exp(-t)  # enters the 2 % band at t = ln 50
    err[:, 2] = 1.0  # never converges
    ct = convergence_times(t, err)
    assert ct[0] == pytest.approx(np.log(50), abs=0.011)
    assert np.isnan(ct[2]) and ct[1] == 0.0

    class R:
        error = err
    np.testing.assert_allclose(rmse(R), np.sqrt(np.mean(err**2, axis=0)))


def test_loop_config_rejects_bad_values():
    with pytest.raises(ValueError, match="feedforward must be one of"):
        LoopConfig(feedforward="gravity")
    with pytest.raises(ValueError, match="Ts must be"):
        LoopConfig(Ts=0)
    with pytest.raises(ValueError, match="x0 must have shape"):
        run_loop(Setpoint(0, 1, model.Params()), np.zeros(5), params=model.Params())


# -- backend "auto" (the default): the fastest backend that runs the run ------------------

def test_auto_resolves_to_the_fastest_backend_that_runs_the_run(monkeypatch):
    from crane_ctrl import backends

    auto = LoopConfig()
    assert auto.backend == "auto"
    if not backends.c_library_available():
        pytest.skip("C library not available: auto is fast everywhere (tested below)")
    assert backends.resolve_backend(auto) == "c-loop"
    assert backends.resolve_backend(auto, per_sample=True) == "c"
    assert backends.resolve_backend(LoopConfig(warm_start=False)) == "c"
    assert backends.resolve_backend(auto, rho_schedule=lambda k: 10.0) == "fast"
    for name in ("fast", "reference", "c", "c-loop"):
        assert backends.resolve_backend(LoopConfig(backend=name)) == name
    monkeypatch.setattr(backends, "c_library_available", lambda: False)
    assert backends.resolve_backend(auto) == "fast"
    assert backends.resolve_backend(auto, per_sample=True) == "fast"


@pytest.mark.parametrize("state_source", ["estimate", "true"])
def test_auto_equals_the_fast_path_and_records_its_backend(params, state_source):
    """The default backend's run (the C loop where the library is there) gives the fast
    Python path's u to 1e-9 (filter and offset-free observer in the loop), and the run
    records the backend that ran it."""
    from crane_ctrl import backends

    ref = Setpoint(-0.4, 1.4, params)
    x0 = np.array([0.3, 0, 0.8, 0, 0.1, 0])
    a = run_loop(ref, x0, params=params, seed=3,
                 config=LoopConfig(duration=3, state_source=state_source))
    b = run_loop(ref, x0, params=params, seed=3,
                 config=LoopConfig(duration=3, state_source=state_source, backend="fast"))
    want = "c-loop" if backends.c_library_available() else "fast"
    assert a.settings["backend"] == want and b.settings["backend"] == "fast"
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("offset_free", [True, False])
def test_filter_class_replaces_the_runs_filter(params, offset_free):
    """``filter_class`` puts another filter of the same contract in the loop: the C
    filters (an implementation of their own) give the Python filters' run to 1e-9;
    ``auto`` then runs per sample, and the whole-loop backend refuses it by name."""
    from crane_ctrl import backends, cbackend

    if not backends.c_library_available():
        pytest.skip("C library not available")
    cls = cbackend.CDisturbanceFilter if offset_free else cbackend.CHKF
    ref = Setpoint(-0.4, 1.4, params)
    x0 = np.array([0.3, 0, 0.8, 0, 0.1, 0])
    cfg = LoopConfig(duration=3, offset_free=offset_free)
    made = []

    def counted(*args, **kwargs):
        made.append(cls(*args, **kwargs))
        return made[-1]

    a = run_loop(ref, x0, params=params, seed=3, config=cfg, filter_class=counted)
    b = run_loop(ref, x0, params=params, seed=3, config=cfg)
    assert len(made) == 1 and a.settings["backend"] == "c" and b.settings["backend"] == "c-loop"
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a.x_hat, b.x_hat, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="filter_class is not supported by backend 'c-loop'"):
        run_loop(ref, x0, params=params, config=LoopConfig(duration=1, backend="c-loop"),
                 filter_class=cls)
    with pytest.raises(ValueError, match="filter_class must be a filter class.*got 'hkf'"):
        run_loop(ref, x0, params=params, config=cfg, filter_class="hkf")
