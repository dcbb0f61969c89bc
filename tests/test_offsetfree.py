"""Offset-free tracking (crane_ctrl.offsetfree) against closed forms and finite differences."""

import pickle
import shutil

import numpy as np
import pytest
from conftest import SEED

from crane_ctrl import hkf, model
from crane_ctrl.errors import FilterError, InputError
from crane_ctrl.hkf import C_MEAS, FilterSettings, propagated_covariance
from crane_ctrl.loop import LoopConfig, Tuning, make_controller, run_loop
from crane_ctrl.offsetfree import (
    NZ,
    DisturbanceFilter,
    DisturbanceSettings,
    _propagator,
    augmented_jacobian,
)
from crane_ctrl.refs import Setpoint

# exact measurements; the filter keeps the default R (1 mm std): a 1e-12 R is ill-conditioned
NOISE_FREE = FilterSettings(meas_noise_std=(0.0, 0.0, 0.0), Rf=1e-6 * np.eye(3))
START, TARGET = (0.0, 1.0), (0.5, 1.0)  # scenario s1_right


def x_start():
    return np.array([START[0], 0.0, START[1], 0.0, 0.0, 0.0])


def heavy_run(params, *, offset_free, dM=0.3, dm=0.0, state="estimate", fs=NOISE_FREE,
              duration=10.0, backend="fast", seed=SEED):
    plant = params.replace(M=params.M * (1 + dM), m=params.m * (1 + dm))
    cfg = LoopConfig(duration=duration, state_source=state, offset_free=offset_free,
                     riccati_policy="hold", backend=backend)
    ctrl = make_controller(params, Tuning(), cfg)
    res = run_loop(Setpoint(*TARGET, params), x_start(), params=params, plant_params=plant,
                   config=cfg, filter_settings=fs, controller=ctrl, seed=seed)
    return res, ctrl


def test_without_offset_free_the_sag_matches_weight_error_over_gain(params):
    # true state: with the plain filter the estimate is itself biased under the
    # model error, and the prediction holds for x_hat, not x
    dM = 0.3
    res, ctrl = heavy_run(params, offset_free=False, dM=dM, state="true")
    # Independent prediction: at rest (theta, velocities 0) u = u_ff - K e must
    # hold the extra weight dM g: K[:, (0, 2)] e = -[0, dM g].
    e_pred = np.linalg.solve(ctrl.K[:, [0, 2]], -np.array([0.0, dM * params.M * params.g]))
    e = res.error[-1, [0, 2]]
    assert e[1] < -0.1  # tens of centimetres ...
    assert abs(e[1] - e_pred[1]) < 0.05 * abs(e_pred[1])  # ... as predicted (5 %)
    assert abs(e[0] - e_pred[0]) < 0.05 * abs(e_pred[1])


@pytest.mark.parametrize("state", ["true", "estimate"])
def test_offset_free_removes_the_sag(params, state):
    res, _ = heavy_run(params, offset_free=True, state=state)
    assert np.abs(res.error[-1, [0, 2]]).max() < 1e-4
    assert np.abs(res.error[-1]).max() < 1e-3  # at rest too


def test_offset_free_with_measurement_noise_is_noise_limited(params):
    """Default noise (1 mm): the mean error over the last second is at the noise
    floor (a fraction of a millimetre), three orders below the 0.2 m sag."""
    res, _ = heavy_run(params, offset_free=True, fs=FilterSettings())
    off = res.error[-100:, [0, 2]].mean(axis=0)
    assert np.abs(off).max() < 3e-4


@pytest.mark.parametrize("dM, dm", [(0.3, 0.0), (0.6, 0.0), (0.0, -0.5), (0.0, 1.0)])
def test_disturbance_estimate_converges_to_the_weight_error(params, dM, dm):
    """d_y -> -(dM + dm) g (d is added to u in the model), d_x -> 0, within 2 s."""
    res, _ = heavy_run(params, offset_free=True, dM=dM, dm=dm, state="true")
    dW = (dM * params.M + dm * params.m) * params.g
    after = res.t >= 2.0
    d = res.extra["d_hat"]
    assert np.abs(d[after, 1] + dW).max() < 0.05 * abs(dW)
    assert np.abs(d[after, 0]).max() < 0.05 * abs(dW)


def test_disturbance_estimate_with_noise_converges_on_average(params):
    dW = 0.3 * params.M * params.g
    res, _ = heavy_run(params, offset_free=True, fs=FilterSettings())
    d = res.extra["d_hat"][:, 1]
    for t0 in np.arange(2.0, 9.5, 0.5):  # 0.5 s means after 2 s
        sel = (res.t >= t0) & (res.t < t0 + 0.5)
        assert abs(d[sel].mean() + dW) < 0.05 * dW, t0


def test_nominal_response_is_unchanged(params):
    """On the exact model d_hat stays at ~0 and the run equals the plain one."""
    a, _ = heavy_run(params, offset_free=True, dM=0.0, state="true", duration=5.0)
    b, _ = heavy_run(params, offset_free=False, dM=0.0, state="true", duration=5.0)
    assert np.abs(a.extra["d_hat"]).max() < 1e-2  # N, against a 20 N weight
    assert np.abs(a.x - b.x).max() < 1e-4


def test_augmented_jacobian_matches_finite_differences(params, rng):
    for _ in range(5):
        x = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 2),
                      rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        u = np.array([rng.uniform(-3, 3), rng.uniform(15, 25)])
        d = rng.uniform(-3, 3, 2)
        J = augmented_jacobian(x, u, d, params)
        z = np.concatenate([x, d])

        def f(z, u=u):
            return np.concatenate([model.xdot(z[:6], u + z[6:], params), np.zeros(2)])

        h = 1e-6
        J_fd = np.column_stack([(f(z + h * e) - f(z - h * e)) / (2 * h) for e in np.eye(8)])
        np.testing.assert_allclose(J, J_fd, atol=1e-6)


def test_augmented_pair_is_detectable_at_rest(params):
    """Offset-free estimation needs rank [[A, B], [C, 0]] = 8 (no invariant zero at s = 0)."""
    x = np.array([0.3, 0, 1.0, 0, 0, 0])
    A, B = model.linearize(x, model.holding_input(x, params), params)
    M = np.block([[A, B], [C_MEAS, np.zeros((3, 2))]])
    assert np.linalg.matrix_rank(M) == 8


def test_settings_are_validated():
    with pytest.raises(ValueError, match="q_d"):
        DisturbanceSettings(q_d=-1.0)
    with pytest.raises(ValueError, match="q_d"):
        DisturbanceSettings(q_d=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="P0_d"):
        DisturbanceSettings(P0_d=float("nan"))
    with pytest.raises(ValueError, match="q_x_rest"):
        DisturbanceSettings(q_x_rest=0.0)
    with pytest.raises(ValueError, match="motion_rate"):
        DisturbanceSettings(motion_rate="fast")
    assert DisturbanceSettings(q_d=(1, 3), P0_d=4).P0.tolist() == [4.0, 4.0]


def test_d_x_intensity_follows_the_motion():
    ds = DisturbanceSettings(q_d=(2.0, 3.0), q_x_rest=0.02, motion_speed=0.1, motion_rate=0.5)
    rest = np.zeros(6)
    assert ds.q_at(rest).tolist() == [0.02, 3.0]
    moving = np.array([0, 0.2, 0, 0, 0, 0.0])
    assert ds.q_at(moving).tolist() == [2.0, 3.0]  # saturates at q_x
    qs = [ds.q_at(np.array([0, v, 0, 0, 0, 0.0]))[0] for v in np.linspace(0, 0.1, 11)]
    assert np.all(np.diff(qs) > 0) and np.isclose(qs[-1], 2.0)
    swing = np.array([0, 0, 0, 0, 0.3, 0.25])  # (0.25 / 0.5)^2 = 1/4 of the way
    assert np.isclose(ds.q_at(swing)[0], 0.02 + 0.25 * (2.0 - 0.02))
    assert DisturbanceSettings(q_x_rest=None).q_at(rest).tolist() == [2.0, 2.0]


def test_scheduled_d_x_does_not_push_the_cart_on_a_vertical_lift(params):
    """Scenario s2_up (lift 1 m, x_R should not move) with 1 mm noise: a constant d_x
    intensity turns noise into a horizontal force that moves the cart by millimetres;
    the motion schedule (the default) removes most of it."""
    ref = Setpoint(0.0, 1.5, params)
    x0 = np.array([0.0, 0, 0.5, 0, 0, 0])
    cfg = LoopConfig(duration=5.0, state_source="estimate", offset_free=True)
    peak = {}
    for label, ds in (("schedule", DisturbanceSettings()),
                      ("constant", DisturbanceSettings(q_x_rest=None, P0_d=25.0))):
        r = run_loop(ref, x0, params=params, config=cfg, disturbance_settings=ds, seed=SEED)
        peak[label] = np.abs(r.error[:, 0]).max()
    plain = run_loop(ref, x0, params=params, seed=SEED,
                     config=LoopConfig(duration=5.0, state_source="estimate",
                                       offset_free=False))
    assert peak["schedule"] < 0.5 * peak["constant"], peak
    assert peak["schedule"] < 3 * np.abs(plain.error[:, 0]).max(), peak
    with pytest.raises(ValueError, match="offset_free"):
        LoopConfig(offset_free="yes")


@pytest.mark.needs_cc
@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_c_backend_is_offset_free_like_the_fast_path(params):
    """d_hat folded into u_ff / u_prev by the caller: the C step gives the same run."""
    c, _ = heavy_run(params, offset_free=True, state="true", duration=3.0, backend="c")
    f, _ = heavy_run(params, offset_free=True, state="true", duration=3.0, backend="fast")
    np.testing.assert_allclose(c.u, f.u, atol=1e-6)
    np.testing.assert_allclose(c.extra["d_hat"], f.extra["d_hat"], atol=1e-6)


def test_config_key_and_cli_flag(tmp_path):
    from crane_ctrl import config, sim

    assert config.load().loop.offset_free is True  # on by default
    f = tmp_path / "c.toml"
    f.write_text("[loop]\noffset_free = false\n")
    assert config.load(f).loop.offset_free is False
    f.write_text("[loop]\noffset_free = 1\n")
    with pytest.raises(ValueError, match="offset_free"):
        config.load(f)
    args = sim._parser().parse_args(["--no-offset-free", "--out", str(tmp_path / "o")])
    cfg, *_ = sim._prepare(args)
    assert cfg.loop.offset_free is False


def test_disturbance_config_section_reaches_the_loop(tmp_path, params):
    """[disturbance] keys build the DisturbanceSettings the sim's runs use (defaults =
    the dataclass's), are validated, and q_x_rest = 0 switches the schedule off."""
    from crane_ctrl import config, scenarios, sim

    assert config.load().disturbance_settings == DisturbanceSettings()
    f = tmp_path / "d.toml"
    f.write_text("[disturbance]\nq_x = 1.5\nP0_y = 16.0\nq_x_rest = 0\n")
    ds = config.load(f).disturbance_settings
    assert ds == DisturbanceSettings(q_d=(1.5, 2.0), P0_d=(0.01, 16.0), q_x_rest=None)
    f.write_text("[disturbance]\nq_y = -1\n")
    with pytest.raises(ValueError, match="disturbance.q_y"):
        config.load(f)
    f.write_text("[disturbance]\nq_xrest = 0.1\n")
    with pytest.raises(ValueError, match="q_x_rest"):  # the did-you-mean hint
        config.load(f)
    # the settings reach run_loop: a 2 s offset-free run differs with them
    sc = scenarios.get(["s2_up"])[0]
    cfg = LoopConfig(duration=2.0, state_source="estimate", offset_free=True)
    a = sim.run_scenario(sc, params=params, config=cfg, seed=SEED)
    b = sim.run_scenario(sc, params=params, config=cfg, seed=SEED, disturbance_settings=ds)
    c = sim.run_scenario(sc, params=params, config=cfg, seed=SEED,
                         disturbance_settings=DisturbanceSettings())
    assert np.array_equal(a.run.x, c.run.x) and not np.array_equal(a.run.x, b.run.x)


# -- the mass estimate (LoopConfig.mass_estimate) ------------------------------------
def _long_move(params, plant, mass_estimate, name="s5_long_left"):
    from crane_ctrl import scenarios
    sc = scenarios.get([name])[0]
    # rho scheduling off: what the mass estimate alone does (with it the plain loop's
    # infeasible samples are solved at a raised rho instead of held)
    cfg = LoopConfig(duration=10.0, state_source="true", riccati_policy="hold",
                     mass_estimate=mass_estimate, rho_fallback=[])
    return run_loop(Setpoint(*sc.target, params), sc.x0(), params=params, plant_params=plant,
                    config=cfg, filter_settings=NOISE_FREE)


def test_payload_estimate_rescues_the_light_payload_long_move(params):
    """Payload 50 % lighter than the model on the 2 m step s5: with the plain model the
    loop swings hard and holds its gain on infeasible samples; with the weight error
    attributed to the payload, the model's m converges to the true 0.5 kg and the run
    settles without one infeasible sample and without offset."""
    plant = params.replace(m=0.5 * params.m)
    try:
        plain = _long_move(params, plant, "none")
    except FilterError:
        # The plain loop is marginal here and its outcome follows round-off: with numpy's
        # SIMD limited to its baseline its augmented filter loses definiteness at k = 636
        # (measured 2026-12-16), on the default dispatch it completes with held gains.
        plain = None
    est = _long_move(params, plant, "payload")
    if plain is not None:
        assert len(plain.riccati_failures) > 0
    assert est.riccati_failures == [] and est.extra["mass_clipped"] == 0
    m_hat = est.extra["p_hat"][:, 1]
    assert abs(m_hat[-1] - plant.m) < 1e-3 * plant.m
    assert np.allclose(est.extra["p_hat"][:, [0, 2, 3]], [params.M, params.L3, params.g])
    assert np.abs(est.error[-1, [0, 2]]).max() < 1e-4
    if plain is not None:
        assert np.abs(est.x[:, 4]).max() < np.abs(plain.x[:, 4]).max()


def test_cart_estimate_follows_a_heavier_cart(params):
    plant = params.replace(M=1.6 * params.M)
    est = _long_move(params, plant, "cart", name="s4_long_diagonal")
    assert abs(est.extra["p_hat"][-1, 0] - plant.M) < 1e-3 * plant.M
    assert np.abs(est.error[-1, [0, 2]]).max() < 1e-4 and est.riccati_failures == []


def test_mass_estimate_settings_and_clipping(params):
    from crane_ctrl import baselines, loop, offsetfree
    assert loop.MASS_ESTIMATES == offsetfree.MASS_ESTIMATES
    with pytest.raises(ValueError, match="mass_estimate"):
        LoopConfig(mass_estimate="pay")
    with pytest.raises(ValueError, match="needs offset_free"):
        LoopConfig(offset_free=False, mass_estimate="cart")
    # d_y = -(dm g): m_hat = m - d_y / g, clipped to [0.2, 5] x m and flagged
    p = params.vector()
    p_hat, clipped = offsetfree.estimated_params(p, [0.0, -0.3 * params.g], "payload")
    assert np.isclose(p_hat[1], 1.3 * params.m) and not clipped
    p_hat, clipped = offsetfree.estimated_params(p, [0.0, -100.0 * params.g], "payload")
    assert p_hat[1] == 5.0 * params.m and clipped
    assert offsetfree.estimated_params(p, [0.0, 3.0], "none")[0].tolist() == p.tolist()
    # a controller that cannot change its model is refused by name
    cfg = LoopConfig(duration=0.1, state_source="true", mass_estimate="payload")
    with pytest.raises(ValueError, match="lqr"):
        run_loop(Setpoint(*TARGET, params), x_start(), params=params, config=cfg,
                 controller=baselines.LQRController(params, Tuning()))


@pytest.mark.parametrize("dm, dM", [(0.25, 0.0), (0.0, 0.5), (-0.3, 0.0)])
def test_predicted_offset_is_the_steady_offset_without_offset_free_tracking(dm, dM):
    """Why offset-free tracking exists: with a weight error dW and ``u = u_ff - K e``
    the nonlinear closed loop settles where ``K[:, (0, 2)] e = -[0, dW]``
    (``offsetfree.predicted_offset`` with the final gain), about 0.69 m per kg here."""
    import dataclasses

    from crane_ctrl import scenarios
    from crane_ctrl.offsetfree import predicted_offset

    p = model.Params()
    plant = dataclasses.replace(p, m=p.m + dm, M=p.M + dM)
    cfg = LoopConfig(backend="fast", offset_free=False, state_source="true", duration=12.0,
                     tension_projection=False)
    ctrl = make_controller(p, Tuning(), cfg)
    sc = scenarios.get(["s1_right"])[0]
    res = run_loop(Setpoint(*sc.start, p), sc.x0(), params=p, plant_params=plant, config=cfg,
                   controller=ctrl)
    offset = predicted_offset(ctrl.K, (dm + dM) * p.g)
    np.testing.assert_allclose(res.error[-1, [0, 2]], offset, atol=1e-6, rtol=0)
    assert 0.6 < -offset[1] / (dm + dM) < 0.75  # m per kg, the module docstring's figure
    with pytest.raises(ValueError, match="K must have shape"):
        predicted_offset(np.zeros((2, 5)), 1.0)


def test_predict_through_its_buffer_equals_a_plain_propagator_call(params):
    """predict (fused=False) evaluates the propagator on preallocated arrays: the same
    numbers, bit for bit, as a plain call (NumPy converted to CasADi matrices and back)
    followed by the same covariance update, also after set_params changes the model; a
    pickled filter rebuilds its buffer and continues alike."""
    rng = np.random.default_rng(SEED)
    f = DisturbanceFilter(params, np.array([0.1, 0.0, 1.2, 0.0, 0.05, 0.0]), fused=False)
    for k in range(60):
        if k == 30:
            f.set_params(params.vector() * np.array([1.2, 0.8, 1.0, 1.0]))
        f.update(C_MEAS @ f.x_hat + 1e-3 * rng.standard_normal(3), k)
        u = np.array([rng.normal(0, 2), 20 + rng.normal(0, 2)])
        z, P = f.z_hat, f.P
        zn, Ad, A, norm1 = _propagator(f.settings.substeps)(z, u, f.params, f.Ts)
        q = f.dist.q_at(z)
        Q = f._Q.copy()
        Q[NZ - 2, NZ - 2], Q[NZ - 1, NZ - 1] = q[0] * f.Ts, q[1] * f.Ts
        P_plain = propagated_covariance(P, Q, np.asarray(Ad), A, norm1, f.Ts, estimate=z,
                                        u=u, name="z_hat", theta_bar=0.0)
        f.predict(u)
        np.testing.assert_array_equal(f.z_hat, np.asarray(zn).ravel())
        np.testing.assert_array_equal(f.P, P_plain)
    g = pickle.loads(pickle.dumps(f))
    for k in range(60, 70):
        y = C_MEAS @ f.x_hat + 1e-3 * rng.standard_normal(3)
        u = np.array([0.5, 19.5])
        for h in (f, g):
            h.update(y, k)
            h.predict(u)
        np.testing.assert_array_equal(g.z_hat, f.z_hat)
        np.testing.assert_array_equal(g.P, f.P)


# -- the fused CasADi update / predict equal the NumPy/LAPACK path -------------------------

def _moving_case(params, n=400, seed=SEED):
    """Measurements of a crane 30 % heavier than the filter's model swinging and moving,
    and the inputs: d_hat moves, d_x's intensity goes through rest and motion."""
    rng = np.random.default_rng(seed)
    plant = params.replace(M=1.3 * params.M)
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.1, 0.0])
    xs, us = [], []
    for k in range(n):
        u = model.holding_input(x, plant) + np.array([3.0 * np.sin(0.02 * k), 0.0])
        xs.append(x.copy())
        us.append(u)
        for _ in range(10):
            x = np.asarray(model.function("rk4_step")(x, u, plant.vector(), 1e-3)).ravel()
    ys = np.array(xs)[:, [0, 2, 4]] + 1e-3 * rng.standard_normal((n, 3))
    return np.array(xs), ys, np.array(us)


@pytest.mark.parametrize("theta_bar, Ts", [(0.5, 0.01), (0.0, 0.01), (0.5, 0.05)])
def test_fused_calls_equal_numpy_path_along_a_trajectory(params, theta_bar, Ts):
    """fused=True (one CasADi call per update and per predict, hkf.fused_update /
    fused_predict on the 8 states) gives the NumPy/LAPACK filter's z_hat and P to 1e-12
    along 400 samples of a heavier crane, with a set_params and a pickle round trip on
    the way; at Ts = 0.05 ||A Ts||_1 > 2, so predict takes scipy's expm either way."""
    xs, ys, us = _moving_case(params)
    settings = FilterSettings(theta_bar=theta_bar)
    x0 = xs[0] + np.array([0.02, 0.1, -0.01, 0.0, 0.03, 0.2])
    fused = DisturbanceFilter(params, x0, settings, Ts=Ts)
    plain = DisturbanceFilter(params, x0, settings, Ts=Ts, fused=False)
    assert fused.evaluation == hkf.EVAL_COMPILED or fused.evaluation.startswith(hkf.EVAL_VM)
    assert plain.evaluation == hkf.EVAL_NUMPY

    def fused_only(f):
        f._update_numpy = None  # the fused update must take every sample here
        if Ts == 0.01:
            f._predict_numpy = None  # and the fused predict (||A Ts||_1 <= 2)

    fused_only(fused)
    worst = {"z": 0.0, "P": 0.0}

    def compare():
        worst["z"] = max(worst["z"], np.abs(fused.z_hat - plain.z_hat).max()
                         / (1 + np.abs(plain.z_hat).max()))
        worst["P"] = max(worst["P"], np.abs(fused.P - plain.P).max() / np.abs(plain.P).max())

    for k in range(len(ys)):
        if k == 200:
            # d_hat has found the heavier cart (-dM g, within 0.5 N) ...
            assert abs(plain.d_hat[1] + 0.3 * params.M * params.g) < 0.5, plain.d_hat
            p_new = params.vector() * np.array([1.3, 1.0, 1.0, 1.0])  # ... a weighing
            fused.set_params(p_new)
            plain.set_params(p_new)
            fused = pickle.loads(pickle.dumps(fused))
            fused_only(fused)
        a = fused.update(ys[k], k)
        plain.update(ys[k], k)
        np.testing.assert_array_equal(a, fused.x_hat)  # what update returns is x_hat
        compare()
        fused.predict(us[k])
        plain.predict(us[k])
        compare()
    assert worst["z"] < 1e-12 and worst["P"] < 1e-12, worst


@pytest.mark.parametrize("theta_bar, p_vel", [(3000.0, 1e-4), (900.0, 1e-5)])
def test_fused_hold_and_raise_follow_the_numpy_path(params, theta_bar, p_vel):
    """Where the condition of Eq 70 fails the fused filter records the same fallback
    steps (hold) and raises at the same step (raise) as fused=False."""
    settings = FilterSettings(theta_bar=theta_bar, P0=np.diag([1e-6, p_vel] * 3))
    rng = np.random.default_rng(SEED)
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    u = model.holding_input(x0, params)
    ys = x0[[0, 2, 4]] + 1e-3 * rng.standard_normal((300, 3))
    runs, steps = {}, {}
    for fused in (True, False):
        f = DisturbanceFilter(params, x0, settings=settings, on_failure="hold", fused=fused)
        zs = []
        for k, y in enumerate(ys):
            f.update(y, k)
            zs.append(f.z_hat)
            f.predict(u)
        runs[fused] = (f.fallback_steps, np.array(zs))
        g = DisturbanceFilter(params, x0, settings=settings, fused=fused)
        with pytest.raises(FilterError) as info:
            for k, y in enumerate(ys):
                g.update(y, k)
                g.predict(u)
        steps[fused] = info.value.step
    assert runs[True][0] == runs[False][0] and len(runs[True][0]) > 0
    assert steps[True] == steps[False] == runs[True][0][0]
    # up to the first fallback the two agree to round-off (later S is near-singular on
    # accepted steps, as in the C filter's test)
    first = runs[True][0][0]
    assert np.abs(runs[True][1][:first] - runs[False][1][:first]).max() < 1e-9


def test_fused_flags_are_validated_and_bad_inputs_take_the_checked_path(params):
    with pytest.raises(ValueError, match="fused must be True or False"):
        DisturbanceFilter(params, np.zeros(6), fused=1)
    with pytest.raises(ValueError, match="compiled must be True or False"):
        DisturbanceFilter(params, np.zeros(6), compiled="yes")
    f = DisturbanceFilter(params, x_start())
    z, P = f.z_hat, f.P.copy()
    for y in (np.array([np.nan, 1.0, 0.0]), np.array([0.0, 1e7, 0.0])):
        with pytest.raises(InputError, match="y"):
            f.update(y, 0)
    with pytest.raises(InputError, match="u"):
        f.predict(np.array([np.inf, 20.0]))
    np.testing.assert_array_equal(f.z_hat, z)
    np.testing.assert_array_equal(f.P, P)
    # a list, an np.int64 step: the checked NumPy path, the same numbers to round-off
    g = DisturbanceFilter(params, x_start())
    a = f.update(np.array([0.001, 1.0, 0.0]), 0)
    b = g.update([0.001, 1.0, 0.0], np.int64(0))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
