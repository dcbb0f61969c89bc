"""Minimum-time planner: its compact flat maps against the generated ones, exactness
under the zero-order hold, the optimum against an independent direct optimal-control
solution, the closed loop, and the errors for impossible moves."""


import casadi as ca
import numpy as np
import pytest

from crane_ctrl import loop, model, planner, scenarios, settings
from crane_ctrl.cables import CableGeometry, static_tensions, tensions
from crane_ctrl.fast import FastPlant
from crane_ctrl.model import Params
from crane_ctrl.refs import _to_generated
from crane_ctrl.settling import settling_time

SEED = 20
P = Params()
GEOM = CableGeometry()


@pytest.fixture(scope="module")
def plans():
    cache = {}

    def get(name):
        if name not in cache:
            sc = scenarios.get([name])[0]
            cache[name] = (sc, planner.plan_transfer(sc.x0(), sc.target, P, GEOM))
        return cache[name]
    return get


@pytest.mark.parametrize("n_ctrl", [planner.COARSE[0], planner.N_CTRL, planner.N_CTRL_FINE])
def test_the_spline_basis_equals_scipys(n_ctrl):
    """The planner's B-spline basis and jets (CasADi's B-spline) against SciPy's BSpline,
    an independent implementation, at random points, the knots and both ends."""
    from scipy.interpolate import BSpline

    knots = planner._knots(n_ctrl)
    rng = np.random.default_rng(n_ctrl)
    tau = np.concatenate([[0.0, 1.0], np.unique(knots), rng.uniform(0, 1, 200)])
    spl = BSpline(knots, np.eye(n_ctrl), planner.DEGREE)
    ours = planner._basis_at(n_ctrl, tau)
    for k in range(5):
        ref = spl.derivative(k)(tau) if k else spl(tau)
        assert np.abs(ours[k] - ref).max() <= 1e-13 * np.abs(ref).max(), k
    C, T = rng.standard_normal((2, n_ctrl)), 1.7
    jets = planner._jets(C, T, tau * T)
    path = BSpline(knots, C.T, planner.DEGREE)
    for k in range(5):
        ref = (path.derivative(k)(tau) if k else path(tau)) / T**k
        if k:
            ref[tau * T > T * (1 + 1e-12)] = 0.0
        assert np.abs(jets[:, :, k] - ref).max() <= 1e-12 * np.abs(ref).max(), k
    # the dense check's cached basis is the basis at its points
    pts = np.concatenate(planner._check_points(n_ctrl, 81))
    for a, b in zip(planner._check_basis(n_ctrl, 81), planner._basis_at(n_ctrl, pts)):
        assert np.array_equal(a, b)


def test_compact_flat_maps_match_the_generated_ones():
    rng = np.random.default_rng(SEED)
    f = planner._point_function()
    geo = planner._geo_vector(GEOM, planner.PlannerLimits())
    for _ in range(20):
        Y = rng.normal(size=(2, 5))
        Y[1, 2] = rng.uniform(-5.0, 5.0)  # ypdd + g in (5, 15): link in tension
        p = Params(M=rng.uniform(0.5, 2), m=rng.uniform(0.5, 2), L3=rng.uniform(0.2, 1))
        x, u, g = (np.asarray(v).ravel() for v in f(Y, p.vector(), geo))
        np.testing.assert_allclose(x, model.flat_state(_to_generated(Y), p), atol=1e-12)
        np.testing.assert_allclose(u, model.flat_input(_to_generated(Y), p), atol=1e-11)
        T1, T2 = tensions(x[0], x[2], u, GEOM)
        np.testing.assert_allclose(g[:2], [T1, T2], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("insensitive", [False, True])
@pytest.mark.parametrize("kernels", ["compiled", "sx"])
def test_structured_derivatives_match_casadis_derivatives_of_the_whole_graph(
        insensitive, kernels, monkeypatch):
    """IPOPT's Hessian of the Lagrangian and constraint Jacobian (one grid point's
    derivatives in (Z, T), assembled: compiled and mapped, or inlined in SX without a
    compiler) against CasADi's symbolic Hessian of the whole Lagrangian and Jacobian of
    g, built from the solver's own f and g."""
    monkeypatch.setattr(planner, "_nlp", planner._nlp.__wrapped__)  # a fresh NLP
    if kernels == "sx":
        monkeypatch.setattr(planner, "_point_kernels", lambda rows: (None, None, "SX (test)"))
    limits = planner.PlannerLimits(swing_insensitive=insensitive)
    move = planner._Move(np.array([0.1, 0.0, 0.5, 0.0, 0.1, 0.0]), np.array([1.0, 1.0]), P,
                         GEOM, limits, None)
    prob = planner._Problem(move, 12, 17)
    solver = prob.nlp.solver
    assert prob.nlp.derivatives == ("compiled C" if kernels == "compiled" else "SX (test)")
    nlp_f, nlp_g = solver.get_function("nlp_f"), solver.get_function("nlp_g")
    n_w, n_g = nlp_g.size1_in(0), nlp_g.size1_out(0)
    w, p = ca.SX.sym("w", n_w), ca.SX.sym("p", nlp_g.size1_in(1))
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", n_g)
    lagrangian = lam_f * nlp_f(w, p) + ca.dot(lam_g, nlp_g(w, p))
    whole = ca.Function("whole", [w, p, lam_f, lam_g], [ca.triu(ca.hessian(lagrangian, w)[0])])
    whole_jac = ca.Function("whole_jac", [w, p], [ca.jacobian(nlp_g(w, p), w)])
    rng = np.random.default_rng(SEED)
    for _ in range(3):
        w0 = prob.guess() + 0.01 * rng.normal(size=n_w)
        lam = rng.normal(size=n_g)
        H_ref = np.asarray(whole(w0, prob.par, 0.7, lam))
        H = np.asarray(solver.get_function("nlp_hess_l")(w0, prob.par, 0.7, lam))
        np.testing.assert_allclose(H, H_ref, rtol=1e-10, atol=1e-10 * np.abs(H_ref).max())
        g, J = (np.asarray(v) for v in solver.get_function("nlp_jac_g")(w0, prob.par))
        J_ref = np.asarray(whole_jac(w0, prob.par))
        np.testing.assert_allclose(g.ravel(), np.asarray(nlp_g(w0, prob.par)).ravel(),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(J, J_ref, rtol=1e-10, atol=1e-10 * np.abs(J_ref).max())


@pytest.mark.parametrize("name", ["s1_right", "s2_up", "s8_swing_and_move"])
def test_the_sampled_plan_follows_the_continuous_plan(plans, name):
    """Stage 2's per-sample plan (held inputs, corrected to end exactly at rest) stays on
    the optimised continuous plan at the sample times: within 1 mm and 2 mrad. With the
    plan stretched to N Ts instead of padded (before 2026-12-17) these moves were 7.8 /
    4.2 / 2.7 mm and 5.3 / 0 / 4.0 mrad off even the stretched continuous plan; padded
    0.22 / 0.18 / 0.26 mm and 0.47 / 0 / 0.67 mrad. The continuous plan goes through
    the flat maps, the sampled one through the plant's RK4: two independent paths."""
    sc, ref = plans(name)
    t = np.arange(ref.X.shape[0]) * ref.Ts
    Xc, _ = ref.continuous_at(t)
    assert np.abs(ref.X[:, [0, 2]] - Xc[:, [0, 2]]).max() < 1e-3
    assert np.abs(ref.X[:, 4] - Xc[:, 4]).max() < 2e-3
    assert ref.X.shape[0] - 1 == int(np.ceil(ref.T_min_time / ref.Ts - 1e-9))


@pytest.mark.parametrize("name", ["s3_down_left", "s7_damp_swing"])
def test_the_continuous_plan_keeps_the_winch_limits_between_its_grid_points(plans, name):
    """The winch torque and power of the continuous plan on 20 points per dense-check
    sample (5 000 per move) and at the spline's knots, through the generated flat maps
    (``continuous_at``) and cables.winch_series with the model's accelerations: an
    implementation independent of the planner's point function. The dense check holds them
    within DIP_LIMIT_TOL of the limit; before it these moves passed the torque limit by 2.2
    / 6.1 % (5.112 / 5.304 N m against 5 N m) between the grid points held at it."""
    sc, ref = plans(name)
    _assert_winch_within_limits(ref, P)


def _assert_winch_within_limits(ref, params):
    """The plan's winch torque and power within DIP_LIMIT_TOL of their limits on 5001
    points and at the interior knots of its degree-5 spline (uniform knots, one span per
    control point beyond the degree): the plan's fifth derivative jumps there, so the
    torque has corners, where its peaks are. And the torque limit is active."""
    from crane_ctrl.cables import winch_series

    limits = planner.PlannerLimits()
    spans = ref.stats["n_ctrl"] - 5
    t = np.union1d(np.linspace(0.0, 1.0, 5001), np.arange(1, spans) / spans)
    t = t[np.r_[True, np.diff(t) > 1e-12]] * ref.T_min_time  # a knot on a point: once
    X, U = ref.continuous_at(t)
    ws = winch_series(t, X, U, GEOM, params=params)
    tol = 1.0 + planner.DIP_LIMIT_TOL
    assert ws["peaks"]["tau_abs"].max() <= tol * limits.torque_bound(GEOM)
    assert ws["peaks"]["power_abs"].max() <= tol * limits.power_max
    # the torque bound is active: the check is not vacuous
    assert ws["peaks"]["tau_abs"].max() > 0.99 * limits.torque_bound(GEOM)


def test_the_heavy_cranes_swing_damping_move_keeps_the_winch_limits():
    """On the 6 kg crane (M = m = 3 kg) s7_damp_swing's torque passed its limit at a knot
    of the spline by 6.8 % (5.338 N m) up to 89a8fe4: the dense check did not sample
    the knots, its re-solve failed and the planner returned the last solution. Now the
    knots are checked, the re-solves bring it within the limits (4 of DIP_ROUNDS), and a
    violation left after them would re-plan on the accurate grid or raise (next test)."""
    heavy = Params(M=3.0, m=3.0)
    sc = scenarios.get(["s7_damp_swing"])[0]
    ref = planner.plan_transfer(sc.x0(), sc.target, heavy, GEOM)
    assert ref.stats["dip_violations"] == {}
    _assert_winch_within_limits(ref, heavy)


def test_the_planner_refuses_a_plan_left_above_the_winch_limit(monkeypatch):
    """Without the dense check's re-solves (DIP_ROUNDS = 0) s7_damp_swing's torque passes
    its limit between the grid points on the default grid, and so on the accurate grid
    the planner re-plans on (40/161): PlannerError "winch", naming the row, the excess and
    the grid, instead of a plan above the limit."""
    monkeypatch.setattr(planner, "DIP_ROUNDS", 0)
    sc = scenarios.get(["s7_damp_swing"])[0]
    with pytest.raises(planner.PlannerError, match=r"winch \d torque in \[-4.75, 4.75\] by "
                       r"0\.\d+ between its grid points \(0 re-solves, grid 40/161\)") as exc:
        planner.plan_transfer(sc.x0(), sc.target, P, GEOM)
    assert exc.value.constraint == "winch"


def test_plan_is_exact_under_the_zero_order_hold(plans):
    sc, ref = plans("s1_right")
    plant = FastPlant(P)  # the loop's plant: same RK4, same substeps
    x = sc.x0()
    worst = 0.0
    for k in range(ref.U.shape[0]):
        x_d, u_d = ref.at(k * ref.Ts)
        np.testing.assert_array_equal(u_d, ref.U[k])
        x = plant.step(x, u_d)
        worst = max(worst, float(np.abs(x - ref.X[k + 1]).max()))
    assert worst < 1e-9
    np.testing.assert_allclose(x, sc.x_target(), atol=1e-10)
    x_d, u_d = ref.at(ref.t_end + 1.0)  # after the move: rest, holding input
    np.testing.assert_array_equal(x_d, ref.X[-1])
    np.testing.assert_allclose(u_d, [0.0, (P.M + P.m) * P.g])
    # held u keeps the nominal plant at rest
    np.testing.assert_allclose(plant.step(x, u_d), sc.x_target(), atol=1e-10)
    # the continuous plan sampled and held naively misses (why stage 2 exists)
    assert ref.stats["naive_zoh_error"] > 1e-3
    assert ref.stats["zoh_iterations"] >= 1
    lo, hi = ref.stats["tension_range"]
    assert GEOM.T_min <= lo and hi <= GEOM.T_max


def _direct_ocp(x0, target, params, geom, limits, T_guess, K=80, sub=3):
    """Independent minimum-time OCP: direct multiple shooting on the generated model
    (RK4, `sub` steps per interval), tensions piecewise constant over K intervals, the
    same limits as the planner: tension band at the interval values, swing, winch
    torque and power at both ends of every interval, ceiling at the nodes."""
    xdot = model.function("xdot").expand()
    p = params.vector()
    r, I, motors = geom.drum_radius, geom.inertias, geom.motors

    def u_of(x, Tn):
        pos = ca.vertcat(x[0], x[2])
        d = [ca.DM(motors[i]) - pos for i in range(2)]
        return Tn[0] * d[0] / ca.norm_2(d[0]) + Tn[1] * d[1] / ca.norm_2(d[1])

    def f(x, Tn):
        return xdot(x, u_of(x, Tn), p)

    xs, tn, hs = ca.SX.sym("x", 6), ca.SX.sym("T", 2), ca.SX.sym("h")
    xk = xs
    for _ in range(sub):
        k1 = f(xk, tn)
        k2 = f(xk + hs / 2 * k1, tn)
        k3 = f(xk + hs / 2 * k2, tn)
        k4 = f(xk + hs * k3, tn)
        xk = xk + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F = ca.Function("F", [xs, tn, hs], [xk])
    a = f(xs, tn)
    pos, vel, acc = ca.vertcat(xs[0], xs[2]), ca.vertcat(xs[1], xs[3]), ca.vertcat(a[1], a[3])
    w_out = []
    for i in range(2):
        rv = pos - ca.DM(motors[i])
        L = ca.norm_2(rv)
        rdv = ca.dot(rv, vel)
        Lddot = (ca.dot(vel, vel) + ca.dot(rv, acc)) / L - rdv**2 / L**3
        tau = r * tn[i] - I[i] / r * Lddot
        w_out += [tau, tau * (-rdv / L / r)]
    W = ca.Function("W", [xs, tn], [ca.vertcat(*w_out)]).map(K)
    X, U, T = ca.SX.sym("X", 6, K + 1), ca.SX.sym("U", 2, K), ca.SX.sym("Tf")
    xt = np.array([target[0], 0, target[1], 0, 0, 0])
    g = [ca.vec(F.map(K)(X[:, :K], U, ca.repmat(T / K / sub, 1, K)) - X[:, 1:]),
         X[:, 0] - x0, X[:, K] - xt]
    lbg = [np.zeros(6 * K + 12)]
    ubg = [np.zeros(6 * K + 12)]
    tau_max, P_max = limits.torque_bound(geom), limits.power_max
    wl = np.tile([-tau_max, -P_max, -tau_max, -P_max], K)
    for XX in (X[:, :K], X[:, 1:]):
        g.append(ca.vec(W(XX, U)))
        lbg.append(wl)
        ubg.append(-wl)
    th = max(limits.theta_max, abs(x0[4]))
    g.append(X[4, 1:].T)
    lbg.append(np.full(K, -th))
    ubg.append(np.full(K, th))
    c0 = geom.y_a - limits.ceiling_clearance  # horizontal motor line
    g.append((X[2, :] - c0).T)
    lbg.append(np.full(K + 1, -np.inf))
    ubg.append(np.zeros(K + 1))
    lo, hi = limits.tension_band(geom)
    w = ca.vertcat(ca.vec(X), ca.vec(U), T)
    S = ca.nlpsol("ocp", "ipopt", {"x": w, "f": T, "g": ca.vertcat(*g)},
                  {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                   "ipopt.max_iter": 3000, "ipopt.tol": 1e-8})
    # initial guess: straight line between the rest states, static tensions, T_guess
    s = np.linspace(0, 1, K + 1)
    Xg = (1 - s)[None, :] * x0[:, None] + s[None, :] * xt[:, None]
    Tg = np.array(static_tensions(*target, params, geom))
    w0 = np.concatenate([Xg.T.ravel(), np.tile(Tg, K), [T_guess]])
    lbx = np.concatenate([np.full(6 * (K + 1), -np.inf), np.full(2 * K, lo), [0.05]])
    ubx = np.concatenate([np.full(6 * (K + 1), np.inf), np.full(2 * K, hi), [50.0]])
    sol = S(x0=w0, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    assert S.stats()["success"], S.stats()["return_status"]
    return float(sol["x"][-1])


# s2_up: torque- and tension-limited lift; s1_right: swing-limited horizontal move
@pytest.mark.parametrize("name", ["s2_up", pytest.param("s1_right", marks=pytest.mark.slow)])
def test_minimum_time_matches_a_direct_optimal_control_solution(plans, name):
    """The default (30 control points, 81 grid points) and the accurate setting (40 on
    161) within 5 % of the direct OCP (measured: s2_up 0.5813 s and 0.5809 s against
    0.5806 s, +0.12 % and +0.05 %; s1_right 0.9910 s against 0.9813 s, +1.0 %). Not
    below it by more than the OCP's own discretisation (its K = 160 gives 0.5805 s on
    s2_up)."""
    sc, ref = plans(name)
    T_ocp = _direct_ocp(sc.x0(), sc.target, P, GEOM, planner.PlannerLimits(), T_guess=2.0)
    fine = planner.plan_transfer(sc.x0(), sc.target, P, GEOM, n_ctrl=planner.N_CTRL_FINE,
                                 n_grid=planner.N_GRID_FINE)
    for T in (ref.T_min_time, fine.T_min_time):
        assert -0.005 <= T / T_ocp - 1.0 <= 0.05, (T, T_ocp)


def test_plan_ends_exactly_at_rest_with_a_free_end_input(plans):
    """The end conditions pin only the rest state (``_end_rest_mask``): the continuous
    plan at T, through the generated flat maps, is the target at rest, while its input
    there is not the holding input (it jumps to it, as the OCP's last interval may);
    after T the plan holds."""
    sc, ref = plans("s2_up")
    T = ref.T_min_time
    X, U = ref.continuous_at(np.array([T, T + 0.1]))
    np.testing.assert_allclose(X, np.tile(sc.x_target(), (2, 1)), atol=1e-9)
    hold = model.holding_input(sc.x_target(), P)
    assert np.abs(U[0] - hold).max() > 1.0, (U[0], hold)
    np.testing.assert_allclose(U[1], hold, atol=1e-9)


@pytest.mark.parametrize("name, state_source", [
    ("s3_down_left", "true"), ("s8_swing_and_move", "estimate"),
    pytest.param("s3_down_left", "estimate", marks=pytest.mark.slow),
    pytest.param("s8_swing_and_move", "true", marks=pytest.mark.slow),
])
def test_closed_loop_completes_within_1_5_times_the_minimum(plans, name, state_source):
    sc, ref = plans(name)
    cfg = loop.LoopConfig(duration=round(ref.duration + 2.0, 2), state_source=state_source,
                          backend="fast")
    res = loop.run_loop(ref, sc.x0(), params=P, config=cfg)
    ts = settling_time(res.t, res.x, sc.target)
    assert ts <= 1.5 * ref.T_min_time, (ts, ref.T_min_time)
    T = np.column_stack(tensions(res.x[:, 0], res.x[:, 2], res.u, GEOM))
    assert GEOM.T_min <= T.min() and T.max() <= GEOM.T_max
    assert res.riccati_failures == []


def _assert_flies_in_band_to_rest(ref, params, sc):
    """The independent check of a plan: the loop's plant driven by its held inputs from
    the scenario's start ends at rest on the target, with the tensions (cables.tensions
    of the states) inside [T_min, T_max] at every sample."""
    plant, x = FastPlant(params), sc.x0()
    for k in range(ref.U.shape[0]):
        T1, T2 = tensions(x[0], x[2], ref.U[k], GEOM)
        assert GEOM.T_min <= min(T1, T2) and max(T1, T2) <= GEOM.T_max, (k, T1, T2)
        x = plant.step(x, ref.U[k])
    np.testing.assert_allclose(x, sc.x_target(), atol=1e-9)


def test_a_heavy_crane_plans_a_feasible_minimum_time_move():
    """On a 4 kg crane (M = m = 2 kg) s3_down_left once reported "no transfer found"
    (IPOPT stalled from the straight-line guess and the coarse start with the monotone
    barrier update; slower moves exist). Checked independently: the loop's plant driven
    by the planned inputs ends at rest on the target, with the tensions (cables.tensions
    of its states) inside [T_min, T_max]."""
    sc = scenarios.get(["s3_down_left"])[0]
    heavy = Params(M=2.0, m=2.0)
    ref = planner.plan_transfer(sc.x0(), sc.target, heavy, GEOM)
    _assert_flies_in_band_to_rest(ref, heavy, sc)
    assert ref.T_min_time < 1.5  # 1.387 s (the monotone update's fallback: 1.387 s too)


@pytest.mark.parametrize("name, mass", [("s8_swing_and_move", 2.0), ("s5_long_left", 3.0)])
def test_heavy_crane_moves_converge_from_the_guess(name, mass):
    """With IPOPT's default theta_max_fact (1e4) the first solve of these moves (M = m =
    ``mass``) stalled at planner.MAX_ITER and the fixed-duration fallback planned them
    (measured 2026-12-17: 4.5 / 2.2 s); the filter had accepted a step far outside the
    feasible motions. With planner.THETA_MAX_FACT the solve from the straight-line guess
    converges (32 / 49 iterations) to the same minimum time. The plan is checked
    independently, as above. On the limits of that measurement, without a torque margin:
    with the default 0.25 N m the first solve of s5 at 3 kg stalls again (from a margin of
    0.2 N m on; measured 2026-12-17) and the fixed-duration start plans it (1.17 s CPU)."""
    assert ("ipopt.theta_max_fact", planner.THETA_MAX_FACT) in planner._EXTRA
    sc = scenarios.get([name])[0]
    heavy = Params(M=mass, m=mass)
    ref = planner.plan_transfer(sc.x0(), sc.target, heavy, GEOM,
                                planner.PlannerLimits(torque_margin=0.0))
    assert ref.stats["first_solve"]["status"] == "Solve_Succeeded", ref.stats["first_solve"]
    assert ref.stats["feasible_start"] is None and not ref.stats["retried_from_coarse"]
    _assert_flies_in_band_to_rest(ref, heavy, sc)


def _stall_free_duration_solves(monkeypatch, first_n=None):
    """Make the minimum-time solves (free duration) report a stall: the first ``first_n``
    of them, or all; fixed-duration solves run as usual."""
    solve, calls = planner._Problem.solve, [0]

    def stalled(self, w0):
        if self.move.duration is None:
            calls[0] += 1
            if first_n is None or calls[0] <= first_n:
                return np.asarray(w0, dtype=float), {"success": False, "iter_count": 0,
                                                      "return_status": "Forced_Stall"}
        return solve(self, w0)

    monkeypatch.setattr(planner._Problem, "solve", stalled)


def test_a_stall_from_the_guess_plans_from_a_fixed_duration_move(
        plans, monkeypatch):
    sc, free = plans("s2_up")
    # the guess's solve and the first fixed-duration start's minimum-time solve
    _stall_free_duration_solves(monkeypatch, first_n=2)
    ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM)
    assert ref.stats["feasible_start"] is not None and ref.stats["duration_bisection"] == 0
    assert ref.T_min_time == pytest.approx(free.T_min_time, rel=1e-3)


def test_duration_bisection_finds_a_feasible_move_when_every_minimum_time_solve_stalls(
        plans, monkeypatch):
    """The last fallback (planner._from_feasible_moves' bisection), forced: every
    minimum-time solve is made to stall, fixed-duration solves run as usual. The plan
    is the shortest feasible fixed duration found, checked independently (the loop's
    plant driven by its inputs ends at rest on the target with the tensions in the band)
    and against the unforced minimum time of the same move."""
    sc, free = plans("s2_up")
    _stall_free_duration_solves(monkeypatch)
    ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM)
    assert ref.stats["duration_bisection"] > 0
    assert ref.T_min_time == pytest.approx(ref.stats["feasible_start"])
    assert 0.99 * free.T_min_time <= ref.T_min_time <= 1.15 * free.T_min_time
    _assert_flies_in_band_to_rest(ref, P, sc)


def test_no_transfer_names_the_constraint():
    sc = scenarios.get(["s1_right"])[0]
    # holding the cart needs r T_i ~ 0.5 N m per winch: 0.3 N m cannot (checked before IPOPT)
    with pytest.raises(planner.PlannerError, match="needs winch . torque") as exc:
        planner.plan_transfer(sc.x0(), sc.target, P, GEOM, planner.PlannerLimits(tau_max=0.3))
    assert exc.value.constraint in ("tau1", "tau2")
    with pytest.raises(planner.PlannerError, match="target is outside the cable workspace"):
        planner.plan_transfer(sc.x0(), [0.0, 3.5], P, GEOM)
    with pytest.raises(planner.PlannerError, match="no tension band"):
        planner.plan_transfer(sc.x0(), sc.target, P, GEOM,
                              planner.PlannerLimits(tension_margin=60.0))
    with pytest.raises(planner.PlannerError, match="cable 1 holds"):
        planner.plan_transfer(sc.x0(), [1.9, 0.3], P, GEOM)
    assert issubclass(planner.PlannerError, ValueError)


def test_a_duration_below_the_minimum_names_the_constraint_ipopt_could_not_meet():
    """A fixed duration of 0.4 s for s2_up, below its minimum time (0.5806 s by the
    direct OCP of test_minimum_time_matches_a_direct_optimal_control_solution): IPOPT
    fails, and the error names the constraint its last point violates most, the value
    and where."""
    sc = scenarios.get(["s2_up"])[0]
    with pytest.raises(planner.PlannerError, match=r"no transfer found \(IPOPT: \w+\): the "
                       r"closest motion violates .* \(value .* at t = .* s of 0.4 s\)") as exc:
        planner.plan_transfer(sc.x0(), sc.target, P, GEOM, duration=0.4)
    assert exc.value.constraint in planner.G_NAMES


@pytest.mark.parametrize("kwargs, match", [
    ({"theta_max": 1.6}, "theta_max must be < pi/2"),
    ({"theta_max": 0.0}, "theta_max must be a finite number > 0"),
    ({"tension_margin": -1.0}, "tension_margin must be a finite number >= 0"),
    ({"power_max": float("nan")}, "power_max must be a finite number > 0 or None"),
    ({"v_max": True}, "v_max must be"),
    ({"swing_robust_L3": 0.8}, "swing_robust_L3 must be a tuple of finite link-length"),
    ({"swing_robust_L3": (0.8, -1.2)}, "swing_robust_L3 must be a tuple"),
    ({"swing_robust_L3": (0.8, float("nan"))}, "swing_robust_L3 must be a tuple"),
    ({"swing_robust_residual": 0.0}, "swing_robust_residual must be a residual swing"),
    ({"swing_robust_residual": 2.0}, "swing_robust_residual must be"),
    ({"swing_robust_L3": (0.8, 1.2), "swing_robust_residual": (0.01,)},
     r"one residual swing amplitude in \(0, pi/2\) rad per factor of swing_robust_L3 \(2\)"),
    ({"swing_robust_L3": (0.8, 1.2), "swing_robust_residual": (0.01, 0.0)},
     "swing_robust_residual must be one residual"),
    ({"swing_robust_minmax": 1}, "swing_robust_minmax must be True or False; got 1"),
    ({"swing_robust_minmax": True}, r"swing_robust_minmax needs the link-length factors"),
])
def test_limits_are_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        planner.PlannerLimits(**kwargs)


def test_bad_inputs():
    with pytest.raises(ValueError, match="x0 must have shape"):
        planner.plan_transfer([0, 1], [0.5, 1.0], P)
    with pytest.raises(ValueError, match="params must be"):
        planner.plan_transfer(np.zeros(6), [0.5, 1.0], P.vector())
    with pytest.raises(ValueError, match="limits must be a PlannerLimits"):
        planner.plan_transfer(np.zeros(6), [0.5, 1.0], P, limits={"theta_max": 0.2})


def test_swing_robust_minmax_needs_a_fixed_duration_and_a_valid_guess_path():
    sc = scenarios.get(["s1_right"])[0]
    limits = planner.PlannerLimits(swing_robust_L3=(0.8, 1.2), swing_robust_minmax=True)
    with pytest.raises(ValueError, match="swing_robust_minmax minimises the residual swing at "
                                         "a fixed duration: pass duration="):
        planner.plan_transfer(sc.x0(), sc.target, P, GEOM, limits)
    with pytest.raises(ValueError, match=r"guess_path must be finite \(t \(N,\), path"):
        planner.plan_transfer(sc.x0(), sc.target, P, GEOM, limits, duration=2.0,
                              guess_path=(np.linspace(0, 2, 5), np.zeros((5, 3))))
    assert limits.robust_bounds() == (0.01, 0.01)


@pytest.mark.parametrize("split", [(), (0.6, 1.5)])
def test_cart_side_constraints_match_the_flat_maps_along_a_plan(split):
    """planner._cart_motion_g (the constraint rows written from the cart's motion and
    swing, used to check a ZVD move) against _dense_g (the flat maps from the payload's
    jets) along a planned move's continuous motion: state and acceleration from the plan
    through model.xdot; with a split_cart_mass too, so that the extreme splits' tension
    rows differ from the planned split's. Measured: within 2e-11 on every row
    (s5_long_left)."""
    sc = scenarios.get(["s5_long_left"])[0]
    ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM)
    tt = np.linspace(0.0, ref.T_min_time, 401)
    X, U = ref.continuous_at(tt)
    acc = model.xdot_rows(X, U, P)[:, [1, 3]]
    limits = planner.PlannerLimits(split_cart_mass=split)
    G_cart = planner._cart_motion_g(X[:, [0, 2]], X[:, [1, 3]], acc, X[:, 4], X[:, 5], P,
                                    GEOM, limits)
    G_flat = planner._dense_g(ref.spline, ref.T_min_time, P, GEOM, limits, tt)
    scale = np.maximum(1.0, np.abs(G_flat).max(axis=1, keepdims=True))
    assert np.abs(G_cart - G_flat).max() / 1.0 < 1e-8 * scale.max()


def _cart_link(x, u, params):
    """(r'' + g e_y) . n: the cart's acceleration plus gravity along the link (n =
    (-sin theta, cos theta), payload to cart), from the generated model's xdot."""
    xd = model.xdot(x, u, params)
    return -xd[1] * np.sin(x[4]) + (xd[3] + params.g) * np.cos(x[4])


@pytest.mark.parametrize("params", [Params(), Params(2.0, 0.5, 0.8, 9.81),
                                    Params(0.7, 1.9, 0.3, 9.81)])
def test_the_linearisation_is_unstabilisable_where_the_cart_falls_along_the_link(params):
    """Why PlannerLimits.cart_link_floor. On the generated linearisation (A, B), the
    determinant of [B | dA/dtheta] on the acceleration rows is -k c, with c = (r'' + g
    e_y) . n and k > 0 a constant of the masses and link length; where it is zero the
    cart's zero-frequency mode is uncontrollable (PBH: rank [A, B] < 6) and Eq 49 has no
    stabilising solution at any rho. Measured: the bound (hinf.min_rho) is 1.7e7-1.9e7 or
    infeasible at c = 0, 30-58 at c = 0.01 g and 5.0-8.1 at c = 0.1 g (the floor), below
    the nominal rho 10."""
    from crane_ctrl import hinf
    from crane_ctrl.errors import RiccatiError

    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(5):
        x = np.array([rng.uniform(-1, 1), rng.normal(), rng.uniform(1, 2), rng.normal(),
                      rng.uniform(-0.6, 0.6), rng.normal()])
        u = rng.normal(0.0, 10.0, 2)
        A, B = (np.asarray(M) for M in model.linearize(x, u, params))
        det = np.linalg.det(np.column_stack([B[[1, 3, 5]], A[[1, 3, 5], 4]]))
        ratios.append(det / _cart_link(x, u, params))
    assert ratios[0] < 0 and np.ptp(ratios) < 1e-9 * abs(ratios[0])

    tun = settings.Tuning()
    x = np.array([0.3, 0.4, 1.6, -0.5, 0.25, -0.8])
    c0 = _cart_link(x, np.zeros(2), params)  # c is affine in u
    grad = np.array([_cart_link(x, e, params) - c0 for e in np.eye(2)])
    bounds = {}
    for c in (0.0, 0.1 * params.g):
        u = (c - c0) * grad / grad.dot(grad)
        assert _cart_link(x, u, params) == pytest.approx(c, abs=1e-9)
        A, B = (np.asarray(M) for M in model.linearize(x, u, params))
        sv = np.linalg.svd(np.hstack([A, B]), compute_uv=False)
        try:
            bounds[c] = hinf.min_rho(A, B, tun.Q, r=tun.r, L=tun.L, rtol=1e-3)
        except RiccatiError:
            bounds[c] = np.inf
        if c == 0.0:
            assert sv[-1] < 1e-12 * sv[0]
        else:
            assert sv[-1] > 1e-2 * sv[0]
    assert bounds[0.0] > 1e6 and bounds[0.1 * params.g] < settings.default("tuning.rho")


@pytest.mark.parametrize("value, message", [
    (1.0, r"PlannerLimits.cart_link_floor must be below 1 \(a fraction of g"),
    (-0.1, r"PlannerLimits.cart_link_floor must be a finite number >= 0 or None; got -0.1"),
    (float("nan"), r"PlannerLimits.cart_link_floor must be a finite number >= 0 or None"),
    ("0.1", r"PlannerLimits.cart_link_floor must be a finite number >= 0 or None")])
def test_a_bad_cart_link_floor_is_refused_in_one_line(value, message):
    with pytest.raises(ValueError, match=message):
        planner.PlannerLimits(cart_link_floor=value)
    assert planner.PlannerLimits(cart_link_floor=None).cart_link_floor is None


def test_planned_moves_keep_the_cart_link_floor():
    """The default plans keep c = (r'' + g e_y) . n >= cart_link_floor g at the sampled
    plan's states and inputs (the generated model's xdot, not the planner's flat maps;
    the zero-order-hold stage moves them by up to ~0.2 % of the floor), and without the
    floor s5_long_left's minimum-time plan goes below it (to c = 0.05 m/s^2, 2026-12-17)
    at 0.8 % less time."""
    sc = scenarios.get(["s5_long_left"])[0]
    floor = planner.PlannerLimits().cart_link_floor
    assert floor == 0.1
    mins = {}
    for f in (floor, None):
        ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM,
                                    planner.PlannerLimits(cart_link_floor=f))
        X, U = np.asarray(ref.X), np.asarray(ref.U)
        mins[f] = (min(_cart_link(X[k], U[k], P) for k in range(U.shape[0])), ref.T_min_time)
    assert mins[floor][0] >= 0.98 * floor * P.g
    assert mins[None][0] < 0.5 * floor * P.g and mins[None][1] < mins[floor][1]


def test_sim_cli_runs_the_planned_move_with_the_projection(tmp_path):
    """--reference mintime / --theta-max / --t-max-margin / --tension-projection reach the
    run (settings -> sim -> experiment.scenario_reference), and the report's settling
    table gives the ratio to the planned minimum time."""
    import json

    from crane_ctrl import sim

    out = tmp_path / "o"
    assert sim.main(["--only", "s6_lower", "--duration", "2", "--out", str(out),
                     "--no-plots", "--quiet", "--jobs", "1", "--state-source", "true",
                     "--reference", "mintime", "--theta-max", "0.15", "--t-max-margin", "3",
                     "--torque-margin", "0.4", "--tension-projection"]) == 0
    data = json.loads((out / "results.json").read_text())
    rec = data["runs"]["s6_lower"]
    assert rec["reference"] == "mintime"
    assert data["settings"]["planner"] == {"reference": "mintime", "theta_max": 0.15,
                                           "t_max_margin": 3.0, "torque_margin": 0.4,
                                           "moves_table": True,
                                           "weigh_time": 0.0, "weigh_mass": "payload",
                                           "split_mass_range": [0.5, 2.0],
                                           "split_swing_margin": 0.08}
    assert data["settings"]["tension_projection"] is True
    expected = planner.plan_transfer(scenarios.get(["s6_lower"])[0].x0(), (0.0, 0.8), P,
                                     GEOM, planner.PlannerLimits(theta_max=0.15,
                                                                 tension_margin=3.0,
                                                                 torque_margin=0.4))
    assert rec["T_min_time"] == pytest.approx(expected.T_min_time, rel=1e-9)
    assert rec["tension_projected"] == 0 and rec["cables"]["slack_samples"] == 0
    assert rec["settling"]["settling_time"] <= 1.5 * rec["T_min_time"]
    assert "| s6_lower | mintime |" in (out / "report.md").read_text()


def test_swing_insensitive_plan_zeroes_the_zvd_derivative_condition():
    """PlannerLimits(swing_insensitive=True): int t a_x(t) exp(i omega t) dt = 0 for the
    cart acceleration of the generated model (model.xdot on the plan's own state and
    input, not the NLP's compact map), and at -20, -10, +10, +20 % link length the
    residual swing (shaping.residual_swing, DOP853) is below the plain plan's of the same
    duration, on average by more than half."""
    from scipy.interpolate import CubicSpline

    from crane_ctrl import shaping

    sc = scenarios.get(["s1_right"])[0]
    D = 1.7
    tt = np.linspace(0.0, D, 1201)
    omega = np.sqrt(P.g / P.L3)
    swings = []
    for insensitive in (False, True):
        ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM, duration=D,
                                    limits=planner.PlannerLimits(swing_insensitive=insensitive))
        X, U = ref.continuous_at(tt)
        acc = np.array([model.xdot(X[k], U[k], P)[[1, 3]] for k in range(tt.size)])
        S = np.trapezoid(tt * acc[:, 0] * np.exp(1j * omega * tt), tt)
        scale = np.trapezoid(tt * np.abs(acc[:, 0]), tt)
        # measured |S| / scale: plain 0.19, insensitive 2e-4 (the NLP's 81-point Simpson
        # rule on the cart velocity, by parts, against this 1201-point trapezoid)
        if insensitive:
            assert abs(S) < 0.01 * scale, (abs(S), scale)
        else:
            assert abs(S) > 0.1 * scale  # the plain plan does not satisfy it by itself
        swings.append([shaping.residual_swing(CubicSpline(tt, acc), D, f * P.L3, P.g)
                       for f in (0.8, 0.9, 1.1, 1.2)])
    # measured (plain / insensitive, rad, at L3 x 0.8, 0.9, 1.1, 1.2): 0.045 0.024 0.024
    # 0.046 / 0.025 0.003 0.007 0.018 (IPOPT's adaptive barrier update; with the monotone
    # one 0.052 0.027 0.025 0.047 / 0.007 0.004 0.011 0.024: a fixed-duration plan is one
    # of many feasible motions, so the margin at a single error depends on the solver)
    plain, insensitive = (np.array(v) for v in swings)
    assert np.all(insensitive < plain), swings
    assert insensitive.mean() < 0.5 * plain.mean(), swings


ROBUST_FACTORS = (0.8, 0.9, 1.1, 1.2)


@pytest.fixture(scope="module")
def s1_robust_plan():
    """s1_right at the duration of a ZVD move (ZVD length + 0.3 s) with the hard bound
    0.01 rad at ROBUST_FACTORS: (move, ZVD move, limits, plan)."""
    from crane_ctrl import shaping

    sc = scenarios.get(["s1_right"])[0]
    zvd = shaping.zvd(shaping.swing_frequency(P))
    move = shaping.ShapedCartMove(np.array(sc.start), np.array(sc.target), 0.3, zvd)
    limits = planner.PlannerLimits(swing_robust_L3=ROBUST_FACTORS, swing_robust_residual=0.01)
    ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM, limits=limits,
                                duration=move.duration)
    return sc, move, limits, ref


def _residuals(ref, D, factors, theta0=0.0):
    """shaping.residual_swing of a plan's cart motion at L3 x factor (dict)."""
    from crane_ctrl import shaping

    acc = planner.plan_cart_acceleration(ref, P)
    return {f: shaping.residual_swing(acc, D, f * P.L3, P.g, theta0=theta0) for f in factors}


def test_swing_robust_plan_leaves_less_swing_than_zvd_at_20_percent_link_error(s1_robust_plan):
    """PlannerLimits(swing_robust_L3=(0.8, 0.9, 1.1, 1.2)) at the duration of a ZVD move
    (s1_right, D = ZVD length + 0.3 s): the residual swing of the plan's cart motion
    (model.xdot on the plan's own state and input) by shaping.residual_swing (DOP853,
    not the NLP's RK4) is at most the bound at the design lengths (5 % tolerance), ~0 at
    the nominal length, and at most the ZVD move's at -20 % and +20 %."""
    from scipy.interpolate import CubicSpline

    from crane_ctrl import shaping

    sc, move, limits, ref = s1_robust_plan
    D = move.duration
    bound = limits.swing_robust_residual
    assert max(ref.stats["robust_residuals"]) <= bound * (1 + 1e-6)
    tt = np.linspace(0.0, D, 3001)
    X, U = ref.continuous_at(tt)
    acc = CubicSpline(tt, np.array([model.xdot(X[k], U[k], P)[[1, 3]]
                                    for k in range(tt.size)]))
    residual = {f: shaping.residual_swing(acc, D, f * P.L3, P.g)
                for f in (0.8, 0.9, 1.0, 1.1, 1.2)}
    # the NLP's RK4 against DOP853 at the design lengths (measured: within 1e-4 rad)
    for f, a_nlp in zip(limits.swing_robust_L3, ref.stats["robust_residuals"]):
        assert residual[f] == pytest.approx(a_nlp, abs=5e-4)
        assert residual[f] <= 1.05 * bound
    assert residual[1.0] < 1e-4  # the nominal length: exact rest to rest
    for f in (0.8, 1.2):  # measured 0.0098 / 0.0099 rad against ZVD 0.0181 / 0.0188
        z = shaping.residual_swing(lambda t: move.cart(t, 2)[0], D, f * P.L3, P.g)
        assert residual[f] <= z, (f, residual[f], z)
    lo, hi = ref.stats["tension_range"]
    assert GEOM.T_min <= lo and hi <= GEOM.T_max


def _needs_shaping_marker(request):
    if "shaping" not in (request.config.getoption("-m") or ""):
        pytest.skip("a long min-max plan on the default grid: select it with -m shaping")


def test_minmax_plan_is_at_most_the_hard_bound_plan_and_zvd_coarse():
    """The fast version of the two tests below, on the coarse grid (16 control points,
    49 grid points; ~20 s CPU with both NLP builds): s1_right at the ZVD comparison
    duration (1.705 s), factors (0.8, 1.2), bound 0.01 rad. The hard-bound plan is a
    feasible point of the epigraph problem with s = 1, so the min-max optimum has s <= 1
    and at most its ratio; by shaping.residual_swing (DOP853, not the NLP's RK4) its
    worst residual is at most the hard-bound plan's (to the integrators' 5e-4 rad
    agreement) and at most the ZVD move's at -20 % and +20 % (measured 0.556 against
    0.978 in s)."""
    from scipy.interpolate import CubicSpline

    from crane_ctrl import shaping

    sc = scenarios.get(["s1_right"])[0]
    zvd = shaping.zvd(shaping.swing_frequency(P))
    move = shaping.ShapedCartMove(np.array(sc.start), np.array(sc.target), 0.3, zvd)
    D = move.duration
    grid = {"n_ctrl": 16, "n_grid": 49, "duration": D}
    plans = [planner.plan_transfer(sc.x0(), sc.target, P, GEOM, limits=planner.PlannerLimits(
        swing_robust_L3=(0.8, 1.2), swing_robust_residual=0.01, swing_robust_minmax=mm),
        **grid) for mm in (False, True)]
    hard, mm = plans
    assert mm.stats["robust_ratio"] <= min(1.0, hard.stats["robust_ratio"]) + 1e-6
    r_hard, r_mm = _residuals(hard, D, (0.8, 1.2)), _residuals(mm, D, (0.8, 1.2))
    assert max(r_mm.values()) <= max(r_hard.values()) + 5e-4, (r_mm, r_hard)
    tt = np.linspace(0.0, D, 30001)  # the ZVD acceleration through a spline: 10x faster
    zvd_acc = CubicSpline(tt, move.cart(tt, 2))
    for f in (0.8, 1.2):
        z = shaping.residual_swing(zvd_acc, D, f * P.L3, P.g)
        assert r_mm[f] <= z, (f, r_mm[f], z)
    lo, hi = mm.stats["tension_range"]
    assert GEOM.T_min <= lo and hi <= GEOM.T_max


@pytest.mark.shaping
def test_minmax_plan_is_at_most_the_hard_bound_plan(s1_robust_plan, request):
    """swing_robust_minmax with the same bounds (0.01 rad at ROBUST_FACTORS) on s1_right at
    the same duration: the hard-bound plan is a feasible point of the epigraph problem
    with s = 1, so its optimum has s <= 1 and, by shaping.residual_swing (DOP853, not the
    NLP's RK4), a worst residual over the factors at most the hard-bound plan's (to the
    integrators' 5e-4 rad agreement)."""
    _needs_shaping_marker(request)
    sc, move, limits, hard = s1_robust_plan
    D = move.duration
    mm = planner.plan_transfer(sc.x0(), sc.target, P, GEOM, limits=planner.PlannerLimits(
        swing_robust_L3=ROBUST_FACTORS, swing_robust_residual=0.01, swing_robust_minmax=True),
        duration=D)
    assert mm.stats["robust_ratio"] <= 1 + 1e-6
    assert mm.stats["robust_ratio"] <= hard.stats["robust_ratio"] + 1e-6
    r_mm, r_hard = _residuals(mm, D, ROBUST_FACTORS), _residuals(hard, D, ROBUST_FACTORS)
    assert max(r_mm.values()) <= max(r_hard.values()) + 5e-4, (r_mm, r_hard)
    lo, hi = mm.stats["tension_range"]
    assert GEOM.T_min <= lo and hi <= GEOM.T_max
    assert mm.stats["robust_start"] == "plain plan"


@pytest.mark.shaping
def test_minmax_plan_leaves_at_most_zvd_at_every_error_on_s5_at_2s(request):
    """s5_long_left at D = 2.0 s, where the hard bound 0.01 rad has no plan: the min-max
    plan with ZVD's own residuals at ROBUST_FACTORS as its per-factor bounds leaves, by
    shaping.residual_swing, at most the ZVD move's residual at every error of
    SHAPING_ERRORS (-20 ... +20 % in 5 % steps, between the design points too).
    Measured (compare_shaping): 0.0035 / 0.0328 rad at -20 / +20 % against ZVD's
    0.0264 / 0.2503; ZVD itself leaves the tension band there (shaped_move_check)."""
    _needs_shaping_marker(request)
    from scipy.interpolate import CubicSpline

    from crane_ctrl import shaping

    sc = scenarios.get(["s5_long_left"])[0]
    D = 2.0
    zvd = shaping.zvd(shaping.swing_frequency(P))
    move = shaping.ShapedCartMove(np.array(sc.start), np.array(sc.target), D - zvd.duration,
                                  zvd)
    tt = np.linspace(0.0, D, 30001)
    zvd_acc = CubicSpline(tt, move.cart(tt, 2))
    factors = [round(1 + e, 2) for e in planner.SHAPING_ERRORS]
    r_zvd = {f: shaping.residual_swing(zvd_acc, D, f * P.L3, P.g) for f in factors}
    limits = planner.PlannerLimits(
        swing_robust_L3=ROBUST_FACTORS, swing_robust_minmax=True,
        swing_robust_residual=tuple(r_zvd[f] for f in ROBUST_FACTORS))
    ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM, limits=limits, duration=D)
    assert ref.stats["robust_ratio"] < 1
    r_plan = _residuals(ref, D, factors)
    for f in factors:
        assert r_plan[f] <= r_zvd[f], (f, r_plan[f], r_zvd[f])
    assert "T1" in planner.shaped_move_check(move, P, GEOM)["violations"]


@pytest.mark.parametrize("argv, match", [
    (["--robust-L3", "a,b"], "--robust-L3 must be comma-separated numbers"),
    (["--robust-L3", "0.8,-1"], "swing_robust_L3 must be a tuple"),
    (["--robust-residual", "0"], "swing_robust_residual must be"),
    (["--shaping-duration", "1.0"], r"duration must be a number in \[1.705"),
])
def test_shaping_cli_rejects_bad_robust_options(argv, match):
    with pytest.raises(SystemExit, match=match):
        planner.main(["--shaping", "--scenario", "s1_right", *argv])


@pytest.mark.parametrize("name", ["s7_damp_swing", "s8_swing_and_move"])
def test_swing_moves_plan_without_fallbacks_and_keep_half_the_margin(plans, name):
    """The moves that start with a swing plan on the default NLP alone (no coarse
    restart, no 40/161 re-plan: what made them take 5-14 s), and the tensions of the
    continuous plan, through the generated flat maps on a grid 8x finer than the
    NLP's (independent of the NLP's compact map), keep at least half the margin."""
    sc, ref = plans(name)
    assert not ref.stats["retried_from_coarse"] and not ref.stats["refined"]
    assert (ref.stats["n_ctrl"], ref.stats["n_grid"]) == (planner.N_CTRL, planner.N_GRID)
    tt = np.linspace(0.0, ref.T_min_time, 8 * (planner.N_GRID - 1) * 2 + 1)
    X, U = ref.continuous_at(tt)
    T = np.column_stack(tensions(X[:, 0], X[:, 2], U, GEOM))
    lo, hi = planner.PlannerLimits().tension_band(GEOM)
    half = 0.5 * planner.PlannerLimits().tension_margin
    assert T.min() >= lo - half - 1e-3 and T.max() <= hi + half + 1e-3, (T.min(), T.max())


def test_rho_fallback_solves_at_the_first_feasible_raised_rho():
    """set_rho_fallback: at an operating point where Eq 49 has no valid solution at
    rho = 10 (a throw of planned s5_long_left: both cables near T_min), the controller
    uses the first rho * f at or above the point's feasibility bound (bisection on the
    Hamiltonian, hinf.min_rho) and the gain of SciPy's solve there; without the
    fallback the sample raises."""
    from crane_ctrl import hinf
    from crane_ctrl.controller import ReferenceHinfController
    from crane_ctrl.errors import RiccatiError
    from crane_ctrl.settings import Tuning

    tun = Tuning()
    x_hat = np.array([-0.02, -1.11, 2.82, -0.11, 0.01, -0.94])
    u_prev = np.array([0.7, 0.4])
    x_d, u_ff = x_hat + 0.01, np.array([0.5, 19.6])
    A, B = model.linearize(x_hat, u_prev, P)
    bound = hinf.min_rho(A, B, tun.Q, r=tun.r, L=tun.L)
    assert 5 * tun.rho < bound < 1000 * tun.rho, bound  # the premise of this point
    factors = settings.RHO_FALLBACK
    expected = tun.rho * min(f for f in factors if tun.rho * f >= bound)
    ctrl = ReferenceHinfController(P, tun, policy="raise")
    with pytest.raises(RiccatiError):
        ctrl.step(x_hat, u_prev, x_d, u_ff)
    ctrl.set_rho_fallback(factors)
    u = ctrl.step(x_hat, u_prev, x_d, u_ff)
    assert ctrl.rho_raised == [(0, expected)] and ctrl.stats["rho_raised"] == 1
    res = hinf.solve_hinf_are(A, B, tun.Q, r=tun.r, rho=expected, L=tun.L)
    np.testing.assert_allclose(u, u_ff - res.K @ (x_hat - x_d), rtol=1e-9, atol=1e-9)
    for bad in ([0.5], [2.0, 2.0], [float("inf")]):
        with pytest.raises(ValueError, match="rho_fallback must be"):
            ctrl.set_rho_fallback(bad)


def test_rho_fallback_removes_the_held_samples_along_a_planned_move(plans):
    """The robustness grid's claim on one of its runs (planned s4_long_diagonal, payload
    -50 %, estimate, offset-free, projection): samples held without rho scheduling (19; 23
    before the planner's cart_link_floor), none with it, and the move still settles. (Not
    on every run since the plans' end input is free: s5_long_left at payload -50 % held 1
    sample with the ladder, k = 71, where every rung's Riccati solve failed; docs/planner.md,
    the grid.)"""
    sc, ref = plans("s4_long_diagonal")
    plant = P.replace(m=0.5 * P.m)
    runs = [planner._closed_loop(ref, sc, P, plant, "estimate", GEOM, extra=2.5,
                                 tension_projection=True, rho_fallback=f)
            for f in ((), settings.RHO_FALLBACK)]
    assert runs[0]["riccati_held"] > 0 and runs[0]["rho_raised"] == 0
    assert runs[1]["riccati_held"] == 0 and runs[1]["rho_raised"] > 0
    from crane_ctrl.settings import Tuning

    assert runs[1]["rho_peak"] >= settings.RHO_FALLBACK[0] * Tuning().rho
    assert np.isfinite(runs[1]["settling_time"])


class _LoopReached(Exception):
    pass


@pytest.mark.parametrize("kw, fallback, backoff", [
    ({}, tuple(settings.default("loop.rho_fallback")), settings.default("loop.rho_backoff")),
    ({"rho_fallback": (), "rho_backoff": 0.0}, (), 0.0)])
def test_robustness_api_defaults_are_the_settings(monkeypatch, kw, fallback, backoff):
    # planner.robustness() from Python runs with the same rho ladder and back-off as the
    # CLI (the settings' defaults), and explicit values still reach the loop
    seen = []

    def run_loop(ref, x0, *, config, **_):
        seen.append(config)
        raise _LoopReached

    monkeypatch.setattr(loop, "run_loop", run_loop)
    with pytest.raises(_LoopReached):
        planner.robustness(["s2_up"], out=lambda *_: None, **kw)
    assert tuple(seen[0].rho_fallback) == fallback and seen[0].rho_backoff == backoff


class _FakePlan:
    T_min_time = 1.752  # s5_long_left's minimum time (docs/planner.md)


def _fake_search(monkeypatch, passes):
    """robust_shaping_duration with its T_min plan and its per-duration evaluation
    replaced: ``passes(D)`` decides "min-max <= ZVD" (the test's own truth)."""
    calls = []

    def evaluate(sc, D, params, robust, errors, *, atol, out=print):
        calls.append(D)
        return passes(D), {e: (0.0 if passes(D) else 1.0, 0.5) for e in errors}

    monkeypatch.setattr(planner, "plan_transfer", lambda *a, **k: _FakePlan())
    monkeypatch.setattr(planner, "_minmax_vs_zvd", evaluate)
    return calls


@pytest.mark.parametrize("threshold", [1.8731, 1.9999, 1.7521])
def test_robust_shaping_duration_bisects_to_the_threshold(monkeypatch, threshold):
    """A criterion that holds from ``threshold`` on: D* is a passing duration within tol
    of it (D* - tol fails), found in 2 + ceil(log2((hi - lo) / tol)) evaluations."""
    calls = _fake_search(monkeypatch, lambda D: D >= threshold)
    tol = 0.01
    r = planner.robust_shaping_duration("s5_long_left", tol=tol, out=lambda s: None)
    assert threshold <= r.D_star <= threshold + tol
    assert not r.D_star - tol >= threshold
    assert r.bounds == (1.752, 2.0) and r.ratio == pytest.approx(r.D_star / 1.752)
    assert r.monotone and r.residuals == {-0.2: (0.0, 0.5), 0.2: (0.0, 0.5)}
    assert len(calls) <= 2 + int(np.ceil(np.log2((2.0 - 1.752) / tol)))
    assert calls[:2] == [1.752, 2.0]


def test_robust_shaping_duration_ends_of_the_range(monkeypatch):
    """Passing at lo: D* = lo after one evaluation; failing at hi: none (inf)."""
    calls = _fake_search(monkeypatch, lambda D: True)
    r = planner.robust_shaping_duration("s5_long_left", out=lambda s: None)
    assert (r.D_star, calls, r.monotone) == (1.752, [1.752], True)
    calls = _fake_search(monkeypatch, lambda D: False)
    r = planner.robust_shaping_duration("s5_long_left", out=lambda s: None)
    assert r.D_star == np.inf and r.ratio == np.inf and r.residuals == {}
    assert calls == [1.752, 2.0] and r.monotone


def test_robust_shaping_duration_reports_a_non_monotone_criterion(monkeypatch):
    """A criterion that also holds on an island below the bisection's D*: a checked
    duration on it makes ``monotone`` False (and one above D* that passes keeps it)."""
    _fake_search(monkeypatch, lambda D: D >= 1.9 or 1.76 <= D <= 1.78)
    r = planner.robust_shaping_duration("s5_long_left", check=(1.95,), out=lambda s: None)
    assert 1.9 <= r.D_star <= 1.91 and r.monotone
    lines = []
    r = planner.robust_shaping_duration("s5_long_left", check=(1.77, 1.95), out=lines.append)
    assert not r.monotone and "NOT monotone: 1.7700 s passes" in lines[-1]


@pytest.mark.parametrize("kw, match", [
    ({"tol": 0.0}, "tol must be a finite number > 0"),
    ({"tol": float("nan")}, "tol must be a finite number > 0"),
    ({"atol": -1e-6}, "atol must be a finite number >= 0"),
    ({"errors": ()}, "errors must be a non-empty sequence"),
    ({"errors": (-0.2, 1.5)}, "errors must be a non-empty sequence"),
    ({"robust": planner.PlannerLimits()}, "robust must be a PlannerLimits with swing_robust_L3"),
    ({"hi": float("inf")}, "hi must be a finite duration"),
    ({"hi": 1.7}, r"hi must be in \(1.752, 100\] s"),
    ({"check": (1.5,)}, r"check must be a sequence of durations in \[1.752, 2\] s"),
    ({"name": "s9"}, "unknown scenario 's9'"),
])
def test_robust_shaping_duration_rejects_bad_input(monkeypatch, kw, match):
    _fake_search(monkeypatch, lambda D: True)
    kw = {"name": "s5_long_left", **kw}
    with pytest.raises(ValueError, match=match):
        planner.robust_shaping_duration(kw.pop("name"), out=lambda s: None, **kw)


@pytest.mark.parametrize("argv, match", [
    (["--search-check", "1.8,x"], "--search-check must be comma-separated durations"),
    (["--search-tol", "-1"], "tol must be a finite number > 0"),
])
def test_shaping_search_cli_rejects_bad_options(monkeypatch, argv, match):
    _fake_search(monkeypatch, lambda D: True)
    with pytest.raises(SystemExit, match=match):
        planner.main(["--shaping-search", *argv])


def _minmax_and_zvd_at(sc, D, errors):
    """Independently of robust_shaping_duration: the ZVD move of duration D (its
    acceleration through a 30001-point spline), the min-max plan with ZVD's residuals at
    ROBUST_FACTORS as bounds (started from the ZVD payload path too), and both residual
    swings at L3 (1 + err) by shaping.residual_swing, the plan's cart acceleration from
    model.xdot on its own continuous state and input. {err: (min-max, ZVD)}."""
    from scipy.interpolate import CubicSpline

    from crane_ctrl import shaping

    zvd = shaping.zvd(shaping.swing_frequency(P))
    move = shaping.ShapedCartMove(np.array(sc.start), np.array(sc.target), D - zvd.duration,
                                  zvd)
    tt = np.linspace(0.0, D, 30001)
    zvd_acc = CubicSpline(tt, move.cart(tt, 2))

    def r_zvd(f):
        return shaping.residual_swing(zvd_acc, D, f * P.L3, P.g, theta0=sc.theta0)

    limits = planner.PlannerLimits(
        swing_robust_L3=ROBUST_FACTORS, swing_robust_minmax=True,
        swing_robust_residual=tuple(float(np.clip(r_zvd(f), 1e-3, 1.5))
                                    for f in ROBUST_FACTORS))
    check = planner.shaped_move_check(move, P, GEOM, theta0=sc.theta0)
    ref = planner.plan_transfer(sc.x0(), sc.target, P, GEOM, limits=limits, duration=D,
                                guess_path=(check["t"], check["payload"]))
    X, U = ref.continuous_at(tt)
    acc = CubicSpline(tt, np.array([model.xdot(X[k], U[k], P)[[1, 3]]
                                    for k in range(tt.size)]))
    return {e: (shaping.residual_swing(acc, D, (1 + e) * P.L3, P.g, theta0=sc.theta0),
                r_zvd(1 + e)) for e in errors}


@pytest.mark.shaping
def test_robust_shaping_duration_on_s5(request):
    """s5_long_left: the bisection's D* is in (T_min, 2 s]; at D* the min-max plan re-made
    and re-evaluated here leaves at most ZVD's residual swing at -20 % and +20 % link
    length, at D* - tol more than ZVD at one of them (11.4 min in all, 2026-12-16;
    measured D* = 1.7756 s)."""
    _needs_shaping_marker(request)
    sc = scenarios.get(["s5_long_left"])[0]
    tol = 0.01
    r = planner.robust_shaping_duration("s5_long_left", tol=tol, out=lambda s: None)
    assert r.T_min < r.D_star <= 2.0 and r.monotone
    at = _minmax_and_zvd_at(sc, r.D_star, (-0.2, 0.2))
    for e, (m, z) in at.items():
        assert m <= z, (e, m, z)
        assert m == pytest.approx(r.residuals[e][0], abs=5e-4)
    below = _minmax_and_zvd_at(sc, r.D_star - tol, (-0.2, 0.2))
    assert any(m > z for m, z in below.values()), below


@pytest.mark.parametrize("kw, match", [
    ({"duration": 1.0}, r"duration must be a number in \[1.705"),
    ({"duration": float("nan")}, r"duration must be a number in \[1.705"),
    ({"factors": ()}, "factors must be a non-empty sequence of link-length factors > 0"),
    ({"factors": (0.8, -1.0)}, "factors must be a non-empty sequence of link-length factors"),
    ({"name": "s9"}, "unknown scenario 's9'"),
])
def test_shaping_closed_loop_rejects_bad_input(kw, match):
    kw = {"name": "s5_long_left", "duration": 1.8, **kw}
    with pytest.raises(ValueError, match=match):
        planner.shaping_closed_loop(kw.pop("name"), kw.pop("duration"), out=lambda s: None,
                                    **kw)


def test_shaping_closed_loop_cli_rejects_a_bad_duration():
    with pytest.raises(SystemExit, match=r"error: duration must be a number in \[1.705"):
        planner.main(["--shaping-closed-loop", "1.0"])
