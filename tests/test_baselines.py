"""Tests of the baseline controllers (LQR, NMPC) and of the comparison tables.

Truths: SciPy's CARE on finite-difference Jacobians (LQR), the same optimal
control problem built independently through casadi.Opti with a hand-written
RK4 on ``xdot`` (NMPC first move), and numpy recomputations of the stored CSV
time series (comparison table).
"""

import csv
import json
import re

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from crane_ctrl import baselines, cables, compare, loop, model, scenarios
from crane_ctrl.errors import CraneError
from crane_ctrl.refs import Setpoint

SEED = 20240610
P = model.Params()
TUN = loop.Tuning()
CFG_TRUE = loop.LoopConfig(duration=4.0, state_source="true", riccati_policy="hold")


def _fd_jacobians(x, u, eps=1e-6):
    """Central finite differences of model.xdot: A (6, 6), B (6, 2)."""
    A = np.empty((6, 6))
    B = np.empty((6, 2))
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        A[:, i] = (model.xdot(x + d, u, P) - model.xdot(x - d, u, P)) / (2 * eps)
    for i in range(2):
        d = np.zeros(2)
        d[i] = eps
        B[:, i] = (model.xdot(x, u + d, P) - model.xdot(x, u - d, P)) / (2 * eps)
    return A, B


def _settled(res, pos_tol=0.02, swing_tol=0.02, window=0.5):
    """Independent convergence check: the last `window` s inside the tolerances."""
    win = res.t >= res.t[-1] - window
    e = res.x[win] - res.x_d[win]
    return np.abs(e[:, [0, 2]]).max() < pos_tol and np.abs(res.x[win, 4]).max() < swing_tol


# ------------------------------------------------------------------- LQR ----
@pytest.mark.parametrize("target", [(0.5, 1.0), (-0.6, 1.6)])
def test_lqr_gain_matches_scipy_on_fd_jacobians(target):
    x_d = np.array([target[0], 0.0, target[1], 0.0, 0.0, 0.0])
    u_eq = np.array([0.0, (P.M + P.m) * P.g])
    A, B = _fd_jacobians(x_d, u_eq)
    R = 0.5 * TUN.r * np.eye(2)
    Pr = sla.solve_continuous_are(A, B, TUN.Q, R)
    K_ref = np.linalg.inv(R) @ B.T @ Pr
    ctrl = baselines.LQRController(P, TUN)
    K, _ = ctrl.gain(x_d)
    np.testing.assert_allclose(K, K_ref, rtol=1e-5, atol=1e-6 * np.abs(K_ref).max())
    # The standard LQR gain is twice the paper's (1/r) B'P convention.
    np.testing.assert_allclose(K, (1.0 / TUN.r) * B.T @ Pr * 2.0, rtol=1e-5, atol=1e-4)


def test_lqr_gain_cached_per_target():
    ctrl = baselines.LQRController(P, TUN)
    a = np.array([0.5, 0, 1.0, 0, 0, 0.0])
    b = np.array([0.5, 0, 1.7, 0, 0, 0.0])
    Ka, _ = ctrl.gain(a)
    ctrl.gain(a)
    assert ctrl.stats["gain_computations"] == 1
    Kb, _ = ctrl.gain(b)
    assert ctrl.stats["gain_computations"] == 2
    # The cable-free model does not depend on the cart position, so every rest
    # equilibrium has the same linearisation and the same gain.
    np.testing.assert_allclose(Ka, Kb, rtol=1e-12, atol=1e-12)


def test_lqr_step_is_feedforward_minus_gain_times_error():
    rng = np.random.default_rng(SEED)
    ctrl = baselines.LQRController(P, TUN)
    x_d = np.array([0.3, 0, 1.2, 0, 0, 0.0])
    x = x_d + 0.1 * rng.standard_normal(6)
    u_ff = np.array([0.0, 20.0])
    u = ctrl.step(x, u_ff, x_d, u_ff, 0, 0.0)
    A, B = _fd_jacobians(x_d, u_ff)
    R = 0.5 * TUN.r * np.eye(2)
    K_ref = np.linalg.solve(R, B.T @ sla.solve_continuous_are(A, B, TUN.Q, R))
    np.testing.assert_allclose(u, u_ff - K_ref @ (x - x_d), rtol=1e-5, atol=1e-5)


# ------------------------------------------------------------ convergence ----
@pytest.mark.parametrize("name", ["s1_right", "s7_damp_swing", "s8_swing_and_move"])
def test_lqr_converges_on_nominal_scenarios(name):
    sc = scenarios.get([name])[0]
    ctrl = baselines.LQRController(P, TUN)
    res = loop.run_loop(Setpoint(*sc.target, P), sc.x0(), params=P, config=CFG_TRUE,
                        controller=ctrl)
    assert _settled(res)


@pytest.mark.parametrize("name, opts", [("s1_right", {}),
                                        ("s8_swing_and_move", {"N": 12, "dt": 0.1})])
def test_nmpc_converges_on_nominal_scenarios(name, opts):
    sc = scenarios.get([name])[0]
    ctrl = baselines.NMPCController(P, TUN, **opts)
    cfg = loop.LoopConfig(duration=3.5, state_source="true")
    res = loop.run_loop(Setpoint(*sc.target, P), sc.x0(), params=P, config=cfg,
                        controller=ctrl)
    assert _settled(res)
    assert ctrl.failures == []
    assert len(ctrl.stats["solve_times"]) == cfg.n_samples
    # Cable tensions of the applied inputs respect the limits (bounds="cables").
    T1, T2 = cables.tensions(res.x[:, 0], res.x[:, 2], res.u)
    g = cables.CableGeometry()
    assert min(T1.min(), T2.min()) >= g.T_min - 1e-6
    assert max(T1.max(), T2.max()) <= g.T_max + 1e-6


# ------------------------------------------------- NMPC vs independent Opti ----
def _opti_first_move(x0, x_d, u_ref, geom, N, dt, substeps):
    """The same OCP through casadi.Opti, with an RK4 written here on model 'xdot'."""
    f = model.function("xdot")
    p = P.vector()
    R = 0.5 * TUN.r * np.eye(2)
    A, B = _fd_jacobians(x_d, np.array([0.0, (P.M + P.m) * P.g]))
    Pf = sla.solve_continuous_are(A, B, TUN.Q, R)
    # Tension map from the geometry: u = T1 e1 + T2 e2.
    c = np.array([x0[0], x0[2]])
    e1 = np.array([geom.x_a, geom.y_a]) - c
    e2 = np.array([geom.x_b, geom.y_b]) - c
    E = np.column_stack([e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2)])
    Einv = np.linalg.inv(E)
    opti = ca.Opti()
    X = opti.variable(6, N + 1)
    U = opti.variable(2, N)
    h = dt / substeps
    J = 0
    opti.subject_to(X[:, 0] == x0)
    for j in range(N):
        e = X[:, j] - x_d
        du = U[:, j] - u_ref
        J += dt * (e.T @ TUN.Q @ e + du.T @ R @ du)
        xn = X[:, j]
        for _ in range(substeps):
            k1 = f(xn, U[:, j], p)
            k2 = f(xn + h / 2 * k1, U[:, j], p)
            k3 = f(xn + h / 2 * k2, U[:, j], p)
            k4 = f(xn + h * k3, U[:, j], p)
            xn = xn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        opti.subject_to(X[:, j + 1] == xn)
        T = Einv @ U[:, j]
        opti.subject_to(opti.bounded(geom.T_min, T, geom.T_max))
    eN = X[:, N] - x_d
    opti.minimize(J + eN.T @ Pf @ eN)
    opti.set_initial(X, np.tile(x0[:, None], (1, N + 1)))
    opti.set_initial(U, np.tile(u_ref[:, None], (1, N)))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-10})
    sol = opti.solve()
    return np.asarray(sol.value(U[:, 0])).ravel(), np.asarray(sol.value(Einv @ U[:, 0])).ravel()


@pytest.mark.parametrize("T_max", [100.0, 30.0])  # 30 N: the tension bound is active
def test_nmpc_first_move_matches_independent_opti(T_max):
    geom = cables.CableGeometry(T_max=T_max)
    N, dt, sub = 10, 0.08, 2
    x0 = np.array([-1.0, 0.0, 0.5, 0.0, 0.1, 0.0])
    x_d = np.array([1.0, 0.0, 1.5, 0.0, 0.0, 0.0])
    u_ref = np.array([0.0, (P.M + P.m) * P.g])
    u_opti, T_opti = _opti_first_move(x0, x_d, u_ref, geom, N, dt, sub)
    ctrl = baselines.NMPCController(P, TUN, N=N, dt=dt, substeps=sub, geom=geom, tol=1e-10)
    u = ctrl.step(x0, u_ref, x_d, u_ref, 0, 0.0)
    assert ctrl.failures == []
    # Both solve the same NLP to 1e-10: first moves agree to 1e-5 N.
    np.testing.assert_allclose(u, u_opti, rtol=0, atol=1e-5)
    if T_max == 30.0:
        assert np.isclose(T_opti.max(), 30.0, atol=1e-6)  # the case really is constrained


def test_nmpc_failure_is_flagged_and_input_finite():
    x0 = np.array([-1.0, 0.0, 0.5, 0.0, 0.3, 0.0])
    x_d = np.array([1.0, 0.0, 1.5, 0.0, 0.0, 0.0])
    u_ref = np.array([0.0, 20.0])
    ctrl = baselines.NMPCController(P, TUN, N=10, dt=0.08, max_iter=1)
    u = ctrl.step(x0, u_ref, x_d, u_ref, 3, 0.03)
    assert np.all(np.isfinite(u))
    assert len(ctrl.failures) == 1
    f = ctrl.failures[0]
    assert f["k"] == 3 and f["t"] == pytest.approx(0.03) and "IPOPT" in f["message"]


@pytest.mark.parametrize("kw, word", [({"bounds": "soft"}, "bounds"), ({"N": 1}, "N"),
                                      ({"dt": -0.1}, "dt"), ({"substeps": 0}, "substeps")])
def test_nmpc_bad_options_name_the_argument(kw, word):
    with pytest.raises(ValueError, match=word):
        baselines.NMPCController(P, TUN, **kw)


def test_lqr_gain_rejects_bad_shapes():
    with pytest.raises(ValueError, match="shapes"):
        baselines.lqr_gain(np.eye(6), np.ones((6, 2)), np.eye(5), np.eye(2))


def test_lqr_gain_unstabilisable_raises():
    # x' = x with B = 0: no stabilising solution.
    with pytest.raises(CraneError):
        baselines.lqr_gain(np.eye(1), np.zeros((1, 1)), np.eye(1), np.eye(1))


# ------------------------------------------- table recomputed from the CSV ----
def test_comparison_table_recomputed_from_csv(tmp_path):
    cfg = loop.LoopConfig(duration=1.5, state_source="true", riccati_policy="hold")
    md = compare.run_comparison(scenarios.get(["s1_right"]), tmp_path, params=P, tuning=TUN,
                                config=cfg, deltas=(0, 40), noise_levels=(),
                                nmpc_options={"N": 12, "dt": 0.1}, plot=True,
                                t_min={"s1_right": 0.8})
    assert (tmp_path / "comparison_s1_right.png").exists()
    table_c = json.loads((tmp_path / "tables.json").read_text())["C"]
    assert table_c["header"] == ["scenario", "T_min", "hinf", "lqr", "nmpc", "hinf/T_min",
                                 "lqr/T_min", "nmpc/T_min"]
    (row_c,) = table_c["rows"]
    assert row_c[:2] == ["s1_right", "0.800"]
    with open(tmp_path / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    kinds = {(r["kind"], r["controller"], float(r["delta_pct"])) for r in rows}
    for c in compare.CONTROLLERS:
        assert {("nominal", c, 0.0), ("mass", c, 0.0), ("mass", c, 40.0)} <= kinds
    Ts = cfg.Ts
    for r in rows:
        assert r["diverged"] == "False"
        data = np.loadtxt(tmp_path / r["series"], delimiter=",", skiprows=1)
        t, x, xd, u, st = data[:, 0], data[:, 1:7], data[:, 13:19], data[:, 19:21], data[:, 23]
        assert len(t) == cfg.n_samples and np.allclose(np.diff(t), Ts)
        e = x - xd
        for i in range(6):
            assert float(r[f"rmse_x{i + 1}"]) == pytest.approx(np.sqrt(np.mean(e[:, i] ** 2)),
                                                              rel=1e-6, abs=1e-12)
        assert float(r["peak_swing"]) == pytest.approx(np.abs(x[:, 4]).max(), rel=1e-6)
        assert float(r["effort"]) == pytest.approx(Ts * np.sum(u[:, 0] ** 2 + u[:, 1] ** 2),
                                                   rel=1e-6)
        assert float(r["peak_u1"]) == pytest.approx(np.abs(u[:, 0]).max(), rel=1e-6)
        assert float(r["peak_u2"]) == pytest.approx(np.abs(u[:, 1]).max(), rel=1e-6)
        assert float(r["step_ms_median"]) == pytest.approx(1e3 * np.median(st), rel=1e-6)
        last = np.arange(len(t)) >= len(t) - 50  # 0.5 s at Ts = 0.01
        fpe = np.abs(e[last][:, [0, 2]]).max()
        assert float(r["final_pos_err"]) == pytest.approx(fpe, rel=1e-6)
        # converged: inside +-1 cm / +-0.01 rad of the target from some sample to the
        # end, and for at least the last 0.5 s (recomputed here from the CSV)
        outside = (np.abs(x[:, [0, 2]] - xd[-1, [0, 2]]) > 0.01).any(axis=1) \
            | (np.abs(x[:, 4]) > 0.01)
        idx = np.flatnonzero(outside)
        ts = t[0] if idx.size == 0 else (np.nan if idx[-1] == len(t) - 1 else t[idx[-1] + 1])
        ok = bool(np.isfinite(ts) and ts <= t[-1] - 0.5 + 1e-9)
        assert r["converged"] == str(ok)
        settling = float(r["settling_time"]) if r["settling_time"] else np.nan
        assert (np.isnan(ts) and np.isnan(settling)) or settling == pytest.approx(ts)
        if r["kind"] == "nominal":  # Table C: that settling time and its ratio to T_min
            i = compare.CONTROLLERS.index(r["controller"])
            expect = ("n/c", "n/c") if np.isnan(ts) else (f"{ts:.2f}", f"{ts / 0.8:.2f}")
            assert (row_c[2 + i], row_c[5 + i]) == expect
    # The markdown table shows the same RMSE of x_R as the CSV, per nominal run.
    for r in rows:
        if r["kind"] == "nominal":
            assert f"| {r['scenario']} | {r['controller']} | {float(r['rmse_x1']):.3f} |" in md


def test_table_c_marks_a_scenario_without_a_plan_and_a_run_that_never_settles():
    results = [{"kind": "nominal", "scenario": "a", "controller": "hinf", "error": None,
                "metrics": {"settling_time": float("nan")}},
               {"kind": "nominal", "scenario": "b", "controller": "hinf", "error": None,
                "metrics": {"settling_time": 1.5}}]
    table = compare.settling_table(results, {"a": 2.0, "b": None})
    assert table.header == ["scenario", "T_min", "hinf", "hinf/T_min"]
    assert table.rows == [["a", "2.000", "n/c", "n/c"], ["b", "no plan", "1.50", "-"]]


def test_compare_nominal_only_refuses_a_robust_scenario(tmp_path):
    with pytest.raises(SystemExit, match="error: --robust-scenario .* --nominal-only"):
        compare.main(["--out", str(tmp_path / "o"), "--nominal-only", "--robust-scenario",
                      "s1_right"])


def test_compare_main_rejects_unknown_scenario(tmp_path):
    with pytest.raises(SystemExit, match="error: .*unknown scenario"):
        compare.main(["--out", str(tmp_path), "--scenario", "nope"])


def test_nmpc_is_offset_free_with_the_disturbance_estimate():
    """Plant 20 % heavier than the model: with the loop's disturbance estimate in its
    prediction model the NMPC removes the weight offset (it kept ~8 cm without it)."""
    sc = scenarios.get(["s1_right"])[0]
    plant = P.replace(M=1.2 * P.M)
    cfg = loop.LoopConfig(duration=5.0, state_source="true", offset_free=True)
    ctrl = baselines.NMPCController(P, TUN, N=12, dt=0.1)
    res = loop.run_loop(Setpoint(*sc.target, P), sc.x0(), params=P, plant_params=plant,
                        config=cfg, controller=ctrl)
    d_true = -0.2 * P.M * P.g  # the weight the model misses, as an input disturbance
    assert abs(res.extra["d_hat"][-1, 1] - d_true) < 0.05 * abs(d_true)
    assert np.abs(res.error[-1, [0, 2]]).max() < 1e-3
    assert ctrl.failures == []
    with pytest.raises(ValueError, match="d_hat"):
        ctrl.set_disturbance([0.0, np.nan])


def test_comparison_refuses_a_mass_estimate(tmp_path):
    cfg = loop.LoopConfig(state_source="true", mass_estimate="payload")
    with pytest.raises(ValueError, match="mass_estimate"):
        compare.run_comparison(None, tmp_path, config=cfg, quick=True)


def test_series_csv_round_trip(tmp_path):
    """compare.write_series keeps 10 significant digits, read_series gives the arrays
    back under the RunResult names."""
    rng = np.random.default_rng(3)
    n = 5
    series = {"t": np.arange(n) * 0.01, "x": rng.normal(size=(n, 6)),
              "x_hat": rng.normal(size=(n, 6)) * 1e-7, "x_d": rng.normal(size=(n, 6)) * 1e5,
              "u": rng.normal(size=(n, 2)), "u_ff": rng.normal(size=(n, 2)),
              "step_times": rng.uniform(1e-6, 1e-3, n)}
    compare.write_series(tmp_path / "s.csv", series)
    assert (tmp_path / "s.csv").read_text().splitlines()[0] == ",".join(compare.SERIES_COLUMNS)
    back = compare.read_series(tmp_path / "s.csv")
    assert set(back) == set(series)
    for key, value in series.items():
        np.testing.assert_allclose(back[key], value, rtol=5e-10, atol=0, err_msg=key)


def test_a_run_that_stops_keeps_its_inputs_and_is_listed():
    """s5's step with the cart 50 % lighter, rho scheduling off and riccati_policy
    "raise": Eq 49 has no valid solution mid-move, the run stops there, and compare keeps
    the controller's recorded inputs up to it (the true states as NaN), NaN metrics,
    and lists the run under "Runs that stopped early"."""
    from crane_ctrl.settings import LoopConfig, Tuning

    sc = scenarios.get(["s5_long_left"])[0]
    cfg = LoopConfig(backend="fast", state_source="true", duration=4.0,
                     riccati_policy="raise", rho_fallback=())
    r = compare.run_one({"scenario": sc, "controller": "hinf", "params": model.Params(),
                         "tuning": Tuning(), "config": cfg, "delta": -0.5, "kind": "mass"})
    k = int(re.match(r"sample k=(\d+) ", r["error"]).group(1))
    assert "no valid H-infinity Riccati solution" in r["error"] and 0 < k < 400
    assert r["series"]["u"].shape == (k, 2) and np.all(np.isnan(r["series"]["x"]))
    np.testing.assert_allclose(r["series"]["t"], np.arange(k) * cfg.Ts, atol=1e-12)
    assert r["metrics"]["diverged"] and np.isnan(r["metrics"]["rmse_x1"])
    lines = compare._stopped_runs([r])
    assert lines[0] == "Runs that stopped early (metrics shown as —):"
    assert lines[2].startswith("- s5_long_left / hinf (mass, Δ = -50 %): sample k=")
