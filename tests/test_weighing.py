"""The weighing before a planned move (crane_ctrl.weighing, issue #20 item 3)."""

from dataclasses import replace

import numpy as np
import pytest

from crane_ctrl import planner, scenarios, settings, weighing
from crane_ctrl.cables import CableGeometry, tensions
from crane_ctrl.errors import ConfigError
from crane_ctrl.experiment import run_scenario, scenario_reference
from crane_ctrl.hkf import FilterSettings
from crane_ctrl.loop import LoopConfig, run_loop
from crane_ctrl.model import Params, holding_input, xdot
from crane_ctrl.offsetfree import DisturbanceFilter
from crane_ctrl.plant import Plant
from crane_ctrl.weighing import (
    WeighedMove,
    identify_split,
    split_cart_mass,
    split_is_known,
    weighed_params,
)

PLANNER = {"reference": "mintime", "theta_max": 0.2, "t_max_margin": 2.0,
           "torque_margin": settings.default("planner.torque_margin"),
           "weigh_time": 1.0, "weigh_mass": "payload"}


@pytest.fixture(scope="module")
def weighed_run():
    """s2_up on a crane whose payload is twice the model's (2 kg against 1 kg), weighed
    for 1 s, backend auto (the C step or fast: the C loop cannot switch models)."""
    sc = scenarios.get(["s2_up"])[0]
    model, geom = Params(), CableGeometry()
    plant = model.replace(m=2.0)
    cfg = LoopConfig(duration=2.3, tension_projection=True, rho_fallback=settings.RHO_FALLBACK)
    ref = scenario_reference(sc, model, geom, cfg, PLANNER)
    res = run_scenario(sc, params=model, plant_params=plant, config=cfg, reference=ref,
                       geom=geom)
    return sc, model, plant, geom, ref, res


def test_weighing_finds_the_true_payload_and_switches_the_model(weighed_run):
    sc, model, plant, geom, ref, res = weighed_run
    w = res.metrics["weighing"]
    k = w["k"]
    assert isinstance(ref, WeighedMove) and k == 100 and w["t"] == pytest.approx(1.0)
    # the truth: the plant's payload (the model's is 100 % off)
    assert w["true"] == plant.m == 2.0
    assert abs(w["estimate"] - plant.m) < 0.03 * plant.m, w
    assert not w["clipped"]
    # before the switch d_y carries the weight error -(m_true - m_model) g = -10 N;
    # after it the filter's model carries it (d_y rebased to ~0)
    d = res.run.extra["d_hat"]
    assert w["d_hat"][1] == pytest.approx(-(plant.m - model.m) * model.g, rel=0.03)
    assert abs(d[k, 1]) < 1e-9 and abs(d[-1, 1]) < 0.5
    # plan, feedforward and controller on the weighed model, from the estimate at the switch
    assert ref.plan.params == ref.params_weighed
    assert ref.params_weighed.vector().tolist() == w["params"]
    np.testing.assert_array_equal(ref.plan.X[0], res.run.x_hat[k])
    np.testing.assert_allclose(res.run.u_ff[k], ref.plan.U[0], rtol=0, atol=0)
    np.testing.assert_allclose(res.run.u_ff[k - 1], holding_input(None, model), rtol=0)
    assert res.run.settings["backend"] in ("c", "fast")
    assert res.metrics["converged"] and res.metrics["riccati_failures"] == 0


def test_the_weighed_plan_keeps_the_true_cranes_cables_taut(weighed_run):
    """Independent truths: the planner's dense tension check (8 points per grid
    interval) on the plan's payload path with the *true* masses, and the true plant
    (crane_ctrl.plant's RK4) driven open loop by the plan's held inputs."""
    sc, model, plant, geom, ref, res = weighed_run
    plan = ref.plan
    t = np.linspace(0.0, plan.T_min_time, 8 * (planner.N_GRID - 1) + 1)
    T = planner._dense_g(plan.spline, plan.T_min_time, plant, geom, planner.PlannerLimits(),
                         t)[:2]
    assert geom.T_min < T.min() and T.max() < geom.T_max, (T.min(), T.max())

    def open_loop(p):  # the true crane under the held inputs of a plan
        x = p.X[0].copy()
        crane = Plant(plant, Ts=p.Ts, substeps=10)
        lo, hi = np.inf, -np.inf
        for u in p.U:
            T1, T2 = tensions(x[0], x[2], u, geom)
            lo, hi = min(lo, T1, T2), max(hi, T1, T2)
            x = crane.step(x, u)
        return lo, hi, np.hypot(x[0] - sc.target[0], x[2] - sc.target[1])

    lo, hi, miss = open_loop(plan)
    assert geom.T_min < lo and hi < geom.T_max, (lo, hi)
    # the feedforward alone: the weighed plan misses by the weighing's error (1.2 %:
    # 2.3 cm), the nominal model's plan by the weight it does not know (0.97 m)
    nominal = planner.plan_transfer(sc.x0(), sc.target, model, geom)
    assert miss < 0.03 and open_loop(nominal)[2] > 0.5, miss


def test_filter_set_params_moves_the_weight_into_the_model():
    p = Params()
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    filt = DisturbanceFilter(p, x0, settings=FilterSettings())
    filt.z_hat[7] = -7.0  # the real crane is 0.7 kg heavier
    heavier = p.replace(m=1.7)
    filt.set_params(heavier.vector())
    assert filt.d_hat[1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_array_equal(filt.params, heavier.vector())
    # the filter now predicts with the heavier model: holding its weight is rest
    # (against the model's own dynamics, model.xdot)
    u = holding_input(None, heavier)
    filt.predict(u)
    np.testing.assert_allclose(xdot(x0, u, heavier), 0.0, atol=1e-12)
    np.testing.assert_allclose(filt.x_hat, x0, atol=1e-12)
    with pytest.raises(ValueError, match="4 finite numbers > 0"):
        filt.set_params([1.0, -1.0, 0.5, 10.0])


def _move(**kw):
    sc = scenarios.get(["s2_up"])[0]
    return sc, WeighedMove(sc.x0(), sc.target, Params(), **{"weigh_time": 1.0, **kw})


@pytest.mark.parametrize("kw,needle", [
    ({"weigh_time": 0.0}, "weigh_time must be a finite number > 0 s; got 0.0"),
    ({"weigh_time": float("nan")}, "weigh_time must be a finite number > 0 s"),
    ({"weigh_time": True}, "weigh_time must be a finite number > 0 s"),
    ({"mass": "hook"}, "weigh_mass must be one of ('payload', 'cart', 'both'); got 'hook'"),
    ({"substeps": 0}, "substeps must be a positive integer"),
])
def test_bad_weighing_arguments_are_one_line_errors(kw, needle):
    with pytest.raises(ValueError) as err:
        _move(**kw)
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("cfg,needle", [
    (dict(offset_free=False), "needs loop.offset_free = true"),
    (dict(backend="c-loop"), "backend 'c-loop' cannot"),
    (dict(mass_estimate="cart"), "attribute the weight error to different masses"),
    (dict(duration=1.0), "leaves no move in a run of loop.duration = 1 s"),
    (dict(Ts=0.02), "differs from the weighed move's Ts = 0.01 s"),
])
def test_a_loop_that_cannot_weigh_says_why(cfg, needle):
    sc, ref = _move()
    with pytest.raises(ValueError) as err:
        run_loop(ref, sc.x0(), params=Params(), config=LoopConfig(**cfg))
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("key,value,needle", [
    ("planner.weigh_time", -1.0, "a finite number >= 0"),
    ("planner.weigh_time", "1", "a finite number >= 0"),
    ("planner.weigh_mass", "payloa", "did you mean 'payload'"),
])
def test_bad_settings_name_the_key(key, value, needle):
    with pytest.raises(ConfigError, match=key) as err:
        settings.check_value(key, value, "here")
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_the_robustness_cli_refuses_a_bad_weigh_time():
    with pytest.raises(SystemExit) as err:
        planner.main(["--robustness", "--weigh-time", "-1"])
    assert "planner.weigh_time" in str(err.value) and "\n" not in str(err.value)


def test_the_weighed_move_has_no_minimum_time_before_the_run():
    _, ref = _move()
    with pytest.raises(ValueError, match="planned during the run"):
        _ = ref.T_min_time


def test_the_rho_backoff_removes_the_gain_spike_of_a_weighed_long_move():
    """s5_long_left with the payload twice the model's, weighed 1.5 s, no mass estimate
    (the grid's worst run, docs/planner.md): with the default ladder alone one sample in
    the throw was solved at rho = 20 with the point's bound at 19.987, |K| = 6.5e3, a
    100 N kick (peak 0.302 rad, one tension above T_max). With loop.rho_backoff = 0.05:
    every raised rho at least 1.05 x its point's bound (hinf.min_rho, bisection), the true
    tensions in [T_min, T_max] and the swing within theta_max + 0.05 rad. Planned without
    the planner's cart_link_floor, which this case predates: with the floor (the
    default) no sample of the same run needs a raised rho (measured 2026-12-17)."""
    from crane_ctrl import hinf, model
    from crane_ctrl.backends import make_controller
    from crane_ctrl.settings import Tuning

    sc = scenarios.get(["s5_long_left"])[0]
    params, geom = Params(), CableGeometry()
    plant = params.replace(m=2.0)
    cfg = LoopConfig(duration=4.3, backend="fast", riccati_policy="hold",
                     tension_projection=True, rho_fallback=settings.RHO_FALLBACK,
                     rho_backoff=0.05)
    tun = Tuning()

    def run(limits):
        move = WeighedMove(sc.x0(), sc.target, params, geom, limits, weigh_time=1.5,
                           mass="payload")
        return run_loop(move, sc.x0(), params=params, plant_params=plant, config=cfg,
                        geom=geom, controller=make_controller(params, tun, cfg))

    with_floor = run(None)
    assert with_floor.riccati_failures == [] and with_floor.extra["rho_raised"].size == 0
    assert np.abs(with_floor.x[:, 4]).max() <= 0.25
    res = run(planner.PlannerLimits(cart_link_floor=None))
    assert res.riccati_failures == []
    T = np.column_stack(tensions(res.x[:, 0], res.x[:, 2], res.u, geom))
    assert geom.T_min <= T.min() and T.max() <= geom.T_max, (T.min(), T.max())
    assert np.abs(res.x[:, 4]).max() <= 0.25
    p_w = np.array(res.extra["weighing"]["params"])  # the model from the weighing on
    ks, rhos = res.extra["rho_raised"], res.extra["rho_raised_rho"]
    assert ks.size > 0 and ks.min() > res.extra["weighing"]["k"]
    for k, rho in zip(ks, rhos):
        A, B = model.linearize(res.x_hat[k], res.u[k - 1], p_w)
        bound = hinf.min_rho(A, B, tun.Q, r=tun.r, L=tun.L, rtol=1e-4)
        assert rho >= 1.05 * bound * (1 - 1e-3), (k, rho, bound)


# --------------------------------------------------------------- both masses uncertain

BOTH = {**PLANNER, "weigh_time": 1.5}
SPLIT_PLANT = Params(M=2.0, m=0.5)  # cart twice the model's, payload half: M + m = 2.5 kg


def _split_run(name, mass, plant=SPLIT_PLANT, seed=0, **planner_values):
    sc = scenarios.get([name])[0]
    model, geom = Params(), CableGeometry()
    cfg = LoopConfig(duration=8.0, offset_free=True, tension_projection=True,
                     rho_fallback=settings.RHO_FALLBACK)
    ref = scenario_reference(sc, model, geom, cfg,
                             {**BOTH, "weigh_mass": mass, **planner_values})
    return ref, run_scenario(sc, params=model, plant_params=plant, config=cfg, reference=ref,
                             geom=geom, seed=seed)


@pytest.fixture(scope="module")
def split_runs():
    """s1_right on the crane with both masses wrong (M x 2, m x 0.5), weighed 1.5 s with
    the weight given to the payload (the model 1 + 1.5 kg) and to both (1.25 + 1.25 kg,
    then the split identified half-way through the plan)."""
    return {mass: _split_run("s1_right", mass) for mass in ("payload", "both")}


def test_weighing_both_identifies_the_split_and_settles_where_the_payload_guess_does_not(
        split_runs):
    ref_p, res_p = split_runs["payload"]
    ref_b, res_b = split_runs["both"]
    # the weight alone: both weighings find the total within 1 % (truth: the plant's)
    for res in (res_p, res_b):
        w = res.metrics["weighing"]
        total = w["params"][0] + w["params"][1]
        assert abs(total - 2.5) < 0.01 * 2.5, w
    wb = res_b.metrics["weighing"]
    assert wb["mass"] == "both" and wb["params"][0] == pytest.approx(wb["params"][1])
    split = wb["split"]
    assert split["identified"], split
    half = int(np.ceil(weighing.SPLIT_START_FRACTION * ref_b.T_min_time / 0.01 - 1e-9))
    assert weighing.SPLIT_START_FRACTION == 0.3 and split["k"] == wb["k"] + max(half, 30)
    # the split unknown at the weighing: planned with the swing margin, and the plan keeps
    # it (theta_max holds at the grid points; between them and at the samples to 1 mrad,
    # docs/planner.md "The zero-order hold pads the plan")
    margin = settings.SPLIT_SWING_MARGIN
    assert not wb["split_known"] and wb["theta_max"] == pytest.approx(0.2 - margin)
    assert np.max(np.abs(ref_b.plan.X[:, 4])) <= 0.2 - margin + 1e-3
    # the identified split: closer to the truth (2, 0.5) than the weighed guess (1.25, 1.25)
    M_id, m_id = split["params"][:2]
    assert abs(m_id - 0.5) < 0.5 * abs(1.25 - 0.5)
    assert abs(M_id + m_id - 2 * wb["params"][0]) < 1e-12  # the weighed total kept
    # the payload guess leaves the swing undamped (not settled in 8 s), both settles
    assert not res_p.metrics["converged"]
    assert res_b.metrics["converged"] and res_b.metrics["riccati_failures"] == 0


def test_identify_split_recovers_the_plants_masses_from_its_true_motion(split_runs,
                                                                        monkeypatch):
    """The regression (hand-derived from Eq 1) against the generated plant: the true
    positions of the move (no noise) and its inputs give the plant's payload mass (0.5 kg),
    over the whole move and over its part up to the loop's split sample: within 15 %, and
    within 3 of its own standard errors of the truth. With a differentiator that does not
    smooth (window 5, order 4: the polynomial through 5 samples, the fourth-order central
    difference) the fit's standard error is below 0.02 kg and m is right to 1 %. The
    default (7, 2) filter, chosen for the loop's 1 mm / 1 mrad noise, rounds off the
    velocity's kinks where the throws switch. Measured on the plan of 2026-12-17 (T_min
    1.2045 s): whole move 0.5249 kg (se 0.042) with the default filter, 0.4985 (0.0102)
    with (5, 4); up to the split sample 0.4588 (0.058) and 0.5016 (0.0046). How close the
    first part comes follows the plan's motion: a plan 1.2089 s long (the winch rows at
    every split, tried and reverted) gave 0.4113 (0.066) and 0.4918 (0.0049) there."""
    ref, res = split_runs["both"]
    w = res.metrics["weighing"]
    k0 = w["k"]
    for k1 in (k0 + int(np.ceil(ref.T_min_time / 0.01 - 1e-9)), w["split"]["k"]):
        Y = res.run.x[k0:k1 + 1][:, [0, 2, 4]]
        out = identify_split(Y, res.run.u[k0:k1], w["params"], 0.01)
        err = abs(out["m"] - 0.5)
        assert out["identified"] and err < 0.15 * 0.5 and err < 3 * out["m_se"], out
        with monkeypatch.context() as mp:
            mp.setattr(weighing, "SPLIT_SG_WINDOW", 5)
            mp.setattr(weighing, "SPLIT_SG_ORDER", 4)
            out = identify_split(Y, res.run.u[k0:k1], w["params"], 0.01)
        err = abs(out["m"] - 0.5)
        assert out["identified"] and err < 0.01 * 0.5 and err < 3 * out["m_se"], out
        assert out["m_se"] < 0.02  # the identification's gate is 0.25 kg


def test_a_run_that_ends_before_the_split_sample_says_so():
    sc = scenarios.get(["s1_right"])[0]
    model, geom = Params(), CableGeometry()
    cfg = LoopConfig(duration=1.8, offset_free=True, tension_projection=True)
    ref = scenario_reference(sc, model, geom, cfg, {**BOTH, "weigh_mass": "both"})
    res = run_scenario(sc, params=model, plant_params=SPLIT_PLANT, config=cfg,
                       reference=ref, geom=geom)
    split = res.metrics["weighing"]["split"]
    assert not split["identified"] and "ended before" in split["reason"]


def test_a_move_without_swing_keeps_the_scaled_split_and_settles():
    """s2_up is straight up: neither the move nor the swing that rings after it excites
    the regression enough (SPLIT_MIN_EXCITATION). With noise seed 3 (of
    sweep_planned_both) the second attempt fits m = 2.20 kg (truth 0.5) with a standard
    error of 0.23 kg, inside its gate (0.25 kg), from an excitation of 0.08 m/s; taken,
    that split swung the crane to 1.34 rad with 29 slack samples (2026-12-17). The floor
    rejects it. The attempts come half-way, then every SPLIT_RETRY_TIME s up to
    SPLIT_RETRY_WINDOW s after the plan's end, each recorded with its reason; the run
    settles on the scaled split."""
    ref, res = _split_run("s2_up", "both", seed=3)
    w = res.metrics["weighing"]
    split = w["split"]
    assert not split["identified"] and not w["split_known"], split
    retry = round(weighing.SPLIT_RETRY_TIME / 0.01)
    half = int(np.ceil(weighing.SPLIT_START_FRACTION * ref.T_min_time / 0.01 - 1e-9))
    first = w["k"] + max(half, 30)
    last = w["k"] + int(np.ceil((ref.T_min_time + weighing.SPLIT_RETRY_WINDOW) / 0.01 - 1e-9))
    tries = split["tries"]
    assert [tr["k"] for tr in tries] == list(range(first, last + 1, retry)), (first, last)
    assert all(tr["excitation"] < weighing.SPLIT_MIN_EXCITATION for tr in tries)
    W = w["params"][0] + w["params"][1]
    gate = [tr for tr in tries if tr["m_se"] <= weighing.SPLIT_MAX_SE * W]
    assert gate and all("excitation" in tr["reason"] for tr in gate), tries
    assert any(abs(tr["m_ls"] - SPLIT_PLANT.m) > 1.0 for tr in gate), gate  # confident, wrong
    assert split["params"] == w["params"]  # the scaled split kept
    assert res.metrics["converged"] and res.metrics["riccati_failures"] == 0
    assert np.max(np.abs(res.run.x[:, 4])) < 0.05


def test_split_is_known_where_the_prior_leaves_the_payload_no_room():
    """By hand, for the 1 + 1 kg model and the prior [0.5, 2]: at a weighed total of W
    the payload may lie in [max(0.5, W - 2), min(2, W - 0.5)] kg; the split is known when
    that is narrower than SPLIT_MAX_SE x W (0.1 W); a total outside the prior's [1, 4] kg
    is taken at its edge."""
    p, prior = Params(), (0.5, 2.0)
    assert weighing.SPLIT_MAX_SE == 0.1
    assert not split_is_known(p, 2.5, prior)  # payload in [0.5, 2]: 1.5 kg of room
    assert split_is_known(p, 1.0, prior) and split_is_known(p, 4.0, prior)  # the corners
    assert split_is_known(p, 0.998, prior) and split_is_known(p, 4.01, prior)  # just off
    assert split_is_known(p, 1.09, prior)  # room 0.09 kg < 0.109 kg
    assert not split_is_known(p, 1.13, prior)  # room 0.13 kg > 0.113 kg
    assert split_is_known(p, 3.9, prior) and not split_is_known(p, 3.5, prior)


def test_a_split_the_prior_fixes_is_kept_without_margin_or_identification():
    """s2_up with both masses half the model's: the weighed total (1 kg) is the prior's
    lower corner, so the scaled split is the true one; the move keeps the full swing
    limit and nothing is identified (a repeated identification on this straight-up move
    once passed its gate on noise: m = 0.89 kg for 0.5)."""
    ref, res = _split_run("s2_up", "both", plant=Params(M=0.5, m=0.5))
    w = res.metrics["weighing"]
    assert w["split_known"] and w["theta_max"] == 0.2 and w["split_cart_mass"] is None
    split = w["split"]
    assert split["known"] and not split["identified"] and "tries" not in split
    assert "leaves the payload less than 0.1 x (M + m) of room" in split["reason"]
    assert res.metrics["converged"] and res.metrics["riccati_failures"] == 0


def test_the_swing_margin_keeps_the_first_throw_within_the_bound():
    """s1_right with the payload twice the model's and the cart half (0.5 + 2 kg): flown
    on the scaled split (1.25 + 1.25 kg) until the split is identified, the first throw
    swung to 0.257 rad at theta_max = 0.2 (planned 0.197; sweep_planned_both,
    2026-12-17). Planned with the margin (0.15 rad) the peak stays within theta_max +
    0.05, as the issue asks (0.222 rad); with the margin 0 the same run does not."""
    plant = Params(M=0.5, m=2.0)
    peaks = {}
    for margin in (0.05, 0.0):
        ref, res = _split_run("s1_right", "both", plant=plant, split_swing_margin=margin)
        assert res.metrics["weighing"]["theta_max"] == pytest.approx(0.2 - margin)
        assert res.metrics["converged"] and res.metrics["riccati_failures"] == 0
        assert res.metrics["weighing"]["split"]["identified"]
        peaks[margin] = float(np.max(np.abs(res.run.x[:, 4])))
    assert peaks[0.05] <= 0.25 < peaks[0.0], peaks


@pytest.mark.parametrize("margin,needle", [
    (0.2, "swing_margin must be below the swing limit theta_max = 0.2 rad; got 0.2"),
    (-0.01, "got -0.01"),
])
def test_a_bad_swing_margin_is_one_line(margin, needle):
    with pytest.raises(ValueError) as err:
        _move(mass="both", swing_margin=margin)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_weighed_params_both_scales_both_masses_to_the_real_weight():
    p = Params().vector()  # 1 + 1 kg; real crane 2.5 kg: d_y = -(2.5 - 2) g
    p_w, clipped = weighed_params(p, [0.0, -0.5 * p[3]], "both")
    assert p_w[0] == p_w[1] == pytest.approx(1.25) and not clipped
    np.testing.assert_array_equal(p_w[2:], p[2:])
    p_w, clipped = weighed_params(p, [0.0, 50.0 * p[3]], "both")  # weight < 0: clipped
    assert clipped and p_w[0] == pytest.approx(0.2)


@pytest.mark.parametrize("args,needle", [
    ((np.zeros((50, 3)), np.zeros((50, 2))), "Y must be (n + 1, 3) and U (n, 2)"),
    ((np.zeros((11, 3)), np.zeros((10, 2))), "needs at least 30 samples of a move; got 10"),
])
def test_identify_split_bad_input_is_one_line(args, needle):
    with pytest.raises(ValueError) as err:
        identify_split(*args, Params().vector(), 0.01)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_split_rows_are_the_flat_tensions_of_the_extreme_splits():
    """The planner's split rows (T at (M + dM, m - dM), from the tensions' linearity in
    the masses) against the generated flat input of that split's model (model.flat_input,
    an independent implementation of the flat maps) and cables.tensions."""
    from crane_ctrl import model
    from crane_ctrl.refs import _to_generated

    rng = np.random.default_rng(7)
    geom = CableGeometry()
    f = planner._point_function()
    for _ in range(20):
        Y = rng.normal(size=(2, 5))
        Y[1, 2] = rng.uniform(-5.0, 5.0)
        p = Params(M=rng.uniform(0.5, 2), m=rng.uniform(0.5, 2), L3=rng.uniform(0.2, 1))
        W = p.M + p.m
        split = tuple(sorted(rng.uniform(0.05, 0.95, 2) * W))
        geo = planner._geo_vector(geom, planner.PlannerLimits(split_cart_mass=split), p)
        x, _, g = (np.asarray(v).ravel() for v in f(Y, p.vector(), geo))
        for Ms, rows in zip(split, ((11, 12), (13, 14))):
            u = model.flat_input(_to_generated(Y), p.replace(M=Ms, m=W - Ms))
            np.testing.assert_allclose(g[list(rows)], tensions(x[0], x[2], u, geom),
                                       rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("name", ["s1_right", "s8_swing_and_move"])
def test_a_split_robust_plan_keeps_every_split_of_the_weight_taut(name):
    """Planned on the scaled split (1.25 + 1.25 kg) of a 2.5 kg weight, the move keeps the
    tension band (less the dip tolerance, half the margin) for every split with both masses
    in [0.5, 2] kg: checked by the tensions of the plan's payload path on each split's own
    model (the flat maps), at splits inside the interval too, the planned one among them
    (its own rows are not in the NLP: the extreme splits' bound them). The plain plan's do
    not: a 2 kg cart under it would need a cable to push."""
    sc = scenarios.get([name])[0]
    geom, p = CableGeometry(), Params(M=1.25, m=1.25)
    robust = planner.PlannerLimits(split_cart_mass=(0.5, 2.0))
    lo = geom.T_min + robust.tension_margin - 0.5 * robust.tension_margin
    hi = geom.T_max - robust.tension_margin + 0.5 * robust.tension_margin

    def tensions_on(plan, M):
        t = np.linspace(0.0, plan.T_min_time, 2001)
        return planner._dense_g(plan.spline, plan.T_min_time, Params(M=M, m=2.5 - M), geom,
                                planner.PlannerLimits(), t)[:2]

    plan = planner.plan_transfer(sc.x0(), sc.target, p, geom, robust)
    plain = planner.plan_transfer(sc.x0(), sc.target, p, geom)
    for M in (0.5, 0.8, 1.25, 1.7, 2.0):
        T = tensions_on(plan, M)
        assert lo <= T.min() and T.max() <= hi, (M, T.min(), T.max())
    assert tensions_on(plain, 2.0).min() < geom.T_min
    assert plan.stats["peaks"]["T_split_lo"] >= lo
    # robustness to the split costs little time here (measured: 3 % / 4 %)
    assert plain.T_min_time < plan.T_min_time < 1.1 * plain.T_min_time


def test_split_cart_mass_is_the_range_the_weight_leaves():
    p = Params()  # 1 + 1 kg; both masses within [0.5, 2] x the model's
    assert split_cart_mass(p, 2.5, (0.5, 2.0)) == (0.5, 2.0)
    assert split_cart_mass(p, 3.0, (0.5, 2.0)) == (1.0, 2.0)
    assert split_cart_mass(p, 1.0, (0.5, 2.0)) is None  # both at -50 %: one split
    assert split_cart_mass(p, 4.0, (0.5, 2.0)) is None  # both at +100 %
    assert split_cart_mass(p, 5.0, (0.5, 2.0)) is None  # heavier than the range allows


@pytest.mark.parametrize("value,needle", [
    ([2.0, 0.5], "[] or [lo, hi], finite factors with 0 < lo <= 1 <= hi; got [2.0, 0.5]"),
    ([0.5], "got [0.5]"),
])
def test_a_bad_split_range_is_one_line(value, needle):
    with pytest.raises(ValueError) as err:
        _move(mass="both", split_range=value)
    assert needle in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("split,needle", [
    ((2.0, 1.0), "0 < M_lo <= M_hi; got (2.0, 1.0)"),
    ((0.0, 1.0), "0 < M_lo <= M_hi"),
    ((1.0, 2.5), "the cart mass must stay below the model's M + m = 2 kg"),
])
def test_a_bad_split_cart_mass_is_one_line(split, needle):
    sc = scenarios.get(["s1_right"])[0]
    with pytest.raises(ValueError) as err:
        planner.plan_transfer(sc.x0(), sc.target, Params(),
                              limits=planner.PlannerLimits(split_cart_mass=split))
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_identify_split_clips_to_the_priors_payload_masses_and_says_so(split_runs):
    ref, res = split_runs["both"]
    w = res.metrics["weighing"]
    k0, k1 = w["k"], w["split"]["k"]
    Y = res.run.x[k0:k1 + 1][:, [0, 2, 4]]
    free = identify_split(Y, res.run.u[k0:k1], w["params"], 0.01)
    lo = free["m"] + 0.2  # bounds above the free estimate: the clip is at lo, recorded
    out = identify_split(Y, res.run.u[k0:k1], w["params"], 0.01, (lo, lo + 0.5))
    assert out["clipped"] and out["m"] == lo and out["m_ls"] == free["m"]
    assert out["params"][1] == lo and out["params"][0] + lo == pytest.approx(
        w["params"][0] + w["params"][1], abs=1e-12)
    assert not free["clipped"] and free["m_ls"] == free["m"]


def test_a_split_range_that_is_not_a_list_is_one_line():
    with pytest.raises(ValueError) as err:
        _move(mass="both", split_range=0.5)
    assert "split_range must be [] or [lo, hi]" in str(err.value) and "got 0.5" in str(
        err.value) and "\n" not in str(err.value)


def test_the_dip_tightening_stops_before_its_bounds_cross(monkeypatch):
    """planner._tighten_dips on a problem whose dense check (made up here) has one tension
    row 40 N below the band in the interval before grid point 1 and 110 N above it in the
    interval after: raising the point's lower bound by 40 N and lowering its upper one by
    110 N would cross them. The guard keeps the bounds and the plan, records why, and does
    not call the solver. Found on the weighed, rising start of s1_right at both masses
    +100 % (noise seed 1 of sweep_planned_both, x0 = [-0.00065, 0.00626, 1.01153, 0.28663,
    0.00109, 0.00576], the model 1.97985 + 1.97985 kg, split_cart_mass (1.9597, 2.0)):
    IPOPT refused the crossed bounds ("Ill-posed problem detected: LBG[19] <= UBG[19]")
    and the run ended; with the guard the accurate setting plans it (1.021 s). With
    numpy's SIMD paths restricted the solver's round-off does not cross there."""
    from types import SimpleNamespace

    geom, limits = CableGeometry(), planner.PlannerLimits()
    lo_T, hi_T = limits.tension_band(geom)
    n_grid, rows = 3, list(range(11))  # the rows without split rows: T1, T2 are 0, 1
    n_t = planner.DIP_SAMPLES * (n_grid - 1) + 1
    G = np.zeros((len(planner.G_NAMES), n_t))  # the winch rows at 0: inside their limits
    G[:2] = 0.5 * (lo_T + hi_T)
    G[0, planner.DIP_SAMPLES // 2] = lo_T - 40.0  # interval 0: a dip
    G[0, planner.DIP_SAMPLES + planner.DIP_SAMPLES // 2] = hi_T + 110.0  # interval 1
    monkeypatch.setattr(planner, "_dense_g", lambda *a: G)
    lbg, ubg = np.zeros(5 + n_grid * len(rows)), np.zeros(5 + n_grid * len(rows))
    k = 5 + 1 * len(rows) + 0  # grid point 1, row T1
    lbg[k], ubg[k] = lo_T / planner.G_SCALE[0], hi_T / planner.G_SCALE[0]

    def solve(w0):
        raise AssertionError("the solver must not be called with crossed bounds")

    lbg_pt, ubg_pt = planner._g_bounds(limits, geom, Params(), limits.theta_max)
    # one knot span: no interior knots, so the dense check's points are the mocked ones
    prob = SimpleNamespace(move=SimpleNamespace(limits=limits, geom=geom, params=Params()),
                           n=planner.DEGREE + 1,
                           nlp=SimpleNamespace(n_grid=n_grid, rows=rows), lbg=lbg.copy(),
                           ubg=ubg.copy(), n_eq=5, solve=solve, lbg_pt=lbg_pt[rows],
                           ubg_pt=ubg_pt[rows])
    plan = SimpleNamespace(C=np.zeros((2, 4)), T=1.0, stats={})
    out = planner._tighten_dips(prob, plan)
    # the plan kept is reported with what it still leaves: T1 110 N above the band
    assert out is plan and plan.stats == {"dip_rounds": 0, "dip_resolve_failed": True,
                                          "dip_bounds_crossed": True,
                                          "dip_violations": {"T1": 110.0}}
    np.testing.assert_array_equal(prob.lbg, lbg)
    np.testing.assert_array_equal(prob.ubg, ubg)


def test_the_sampled_plan_keeps_the_ceiling():
    """The split-robust plan of s4_long_diagonal on the weighed 1.25 + 1.25 kg crane rises
    to the ceiling (2.9 m): the continuous plan keeps it on its grid, but the samples pass
    it, by 0.66 mm (theta_max 0.12) / 0.16 mm (0.15) since the zero-order-hold stage pads
    the plan (2.3 mm at 0.15 when it stretched it; at 0.2 by 7.9 mm then, 0.02 mm padded,
    and not at all since the dense check holds the winch torque). The planner re-plans
    below a ceiling lowered by the excess (recorded) until the samples keep it. The
    re-plan starts from the plan it corrects, and finds the minimum time that a plan from
    the straight-line guess finds at the lowered ceiling. Planned without the
    cart_link_floor, which this case predates (with it the samples keep the ceiling at
    0.15 and 0.2 and no re-plan is needed)."""
    geom = CableGeometry()
    sc = scenarios.get(["s4_long_diagonal"])[0]
    for theta_max in (0.12, 0.15):
        limits = planner.PlannerLimits(theta_max=theta_max, split_cart_mass=(0.5, 1.997),
                                       cart_link_floor=None)
        plan = planner.plan_transfer(sc.x0(), sc.target, Params(1.2485, 1.2485), geom,
                                     limits)
        ceiling = geom.y_a - limits.ceiling_clearance  # the motor line is horizontal
        assert np.max(plan.X[:, 2]) <= ceiling, np.max(plan.X[:, 2])
        assert len(plan.stats["ceiling_replans"]) >= 1 and plan.stats["ceiling_replans"][0] > 0
        lowered = plan.stats["limits"]["ceiling_clearance"]
        assert lowered > limits.ceiling_clearance and plan.stats["warm_started"]
        cold = planner.plan_transfer(sc.x0(), sc.target, Params(1.2485, 1.2485), geom,
                                     replace(limits, ceiling_clearance=lowered))
        assert abs(cold.T_min_time - plan.T_min_time) < 1e-3 * cold.T_min_time


def test_a_stalled_first_solve_ends_in_the_restoration_cap():
    """s2_up on the split crane (M x 2, m x 0.5), weighed with "both", noise seed 0: from
    the straight-line guess IPOPT entered its feasibility restoration and stayed there
    (150 iterations, 9.4 s, before planner.MAX_RESTO_ITER). With the cap that first solve
    ends early (fewer than MAX_ITER iterations, IPOPT's "Maximum_Iterations_Exceeded"),
    a fixed-duration start (planner._from_feasible_moves; before 2026-12-17 the coarse
    start) plans the move, and the loop completes it. Whether IPOPT stalls here
    follows round-off: with numpy's SIMD paths restricted the first solve converged; then
    only the plan and the run are checked. Every plain plan's solver has the cap."""
    assert ("ipopt.max_resto_iter", planner.MAX_RESTO_ITER) in planner._EXTRA
    ref, res = _split_run("s2_up", "both", seed=0)
    stats = ref.plan.stats
    first = stats["first_solve"]
    if first["status"] != "Solve_Succeeded":  # the stall: ended by the cap
        assert first["status"] == "Maximum_Iterations_Exceeded", first
        assert first["iterations"] < planner.MAX_ITER
        assert stats["feasible_start"] is not None and not stats["retried_from_coarse"]
    assert stats["status"] == "Solve_Succeeded"
    assert res.metrics["converged"] and res.metrics["cables"]["slack_samples"] == 0


def _fly_open_loop(plan, U, plant):
    """The states at the samples of ``U`` held on ``plant`` from ``plan.X[0]``, by SciPy's
    tight-tolerance integrator (an independent truth for the zero-order hold)."""
    from scipy.integrate import solve_ivp
    X = [plan.X[0].copy()]
    for u in U:
        sol = solve_ivp(lambda t, x, u=u: xdot(x, u, plant), (0.0, plan.Ts), X[-1],
                        method="DOP853", rtol=1e-11, atol=1e-12)
        X.append(sol.y[:, -1])
    return np.array(X)


def test_the_split_correction_keeps_the_planned_motion_on_the_identified_split(split_runs):
    """The weighed plan of the split run (s1_right on the scaled split 1.25 + 1.25 kg)
    flown open-loop on the true split of its weighed total (m = 0.5 kg, M = the rest of
    the 2.497 kg weighed): its own inputs leave the planned motion, the inputs corrected
    by split_input_correction (dm = -0.75 kg) follow it; measured 2026-12-17: swing off
    by 0.275 rad against 1.1e-4 rad, the cart by 48 mm against 0.026 mm. The correction
    is derived from Eq 1's sum over both bodies; the truth here is the generated plant
    integrated by SciPy. (On the plant's own total, 2.5 kg, the 3 g weighing error
    alone drifts the cart by 7 mm over the move: that is the offset-free loop's job.)"""
    ref, res = split_runs["both"]
    plan = ref.plan
    dm = SPLIT_PLANT.m - plan.params.m
    split = plan.params.replace(M=plan.params.M - dm, m=SPLIT_PLANT.m)  # the weighed total
    du = weighing.split_input_correction(plan, dm)
    assert du.shape == plan.U.shape
    assert np.all(weighing.split_input_correction(plan, 0.0) == 0.0)
    for bad in (float("nan"), "0.5", True):
        with pytest.raises(ValueError, match="dm must be a finite number"):
            weighing.split_input_correction(plan, bad)
    off = {}
    for name, U in (("plain", plan.U), ("corrected", plan.U + du)):
        X = _fly_open_loop(plan, U, split)
        off[name] = (np.max(np.abs(X[:, 4] - plan.X[:, 4])),
                     np.max(np.hypot(X[:, 0] - plan.X[:, 0], X[:, 2] - plan.X[:, 2])))
    assert off["plain"][0] > 0.1 and off["plain"][1] > 0.02, off
    # what is left: the correction is a mean over each sample (and SciPy's tolerance)
    assert off["corrected"][0] < 1e-3 and off["corrected"][1] < 1e-4, off


def test_the_identified_split_corrects_the_feedforward_from_its_sample_on(split_runs):
    """The loop's feedforward is the plan's input until the split is identified, then the
    plan's input plus the correction to the identified split."""
    ref, res = split_runs["both"]
    w = res.metrics["weighing"]
    k_w, k_id = w["k"], w["split"]["k"]
    plan = ref.plan
    du = weighing.split_input_correction(plan, w["split"]["params"][1] - w["params"][1])
    u_ff = res.run.u_ff
    n = plan.U.shape[0]
    np.testing.assert_array_equal(u_ff[k_w:k_id], plan.U[:k_id - k_w])
    np.testing.assert_allclose(u_ff[k_id:k_w + n], plan.U[k_id - k_w:] + du[k_id - k_w:],
                               rtol=0, atol=1e-12)
    assert w["split"]["input_correction_max"] == pytest.approx(
        np.max(np.abs(du[k_id - k_w:])))
    assert np.max(np.abs(du[k_id - k_w:])) > 0.1  # N: a real correction, not a no-op


def test_identify_split_says_why_it_keeps_the_weighed_split(split_runs):
    """The move of the test above, made unfit for the fit two ways: noise of 50 N on the
    recorded inputs (the standard error passes its gate, 0.1 x (M + m)), and a weighed
    payload guess of 0.1 kg, which puts the plant's 0.5 kg outside MASS_ESTIMATE_RANGE x
    the guess. Either way the weighed split is kept, with the reason."""
    ref, res = split_runs["both"]
    w = res.metrics["weighing"]
    k0 = w["k"]
    k1 = k0 + int(np.ceil(ref.T_min_time / 0.01 - 1e-9))
    Y = res.run.x[k0:k1 + 1][:, [0, 2, 4]]
    U = res.run.u[k0:k1]
    noisy = U + np.random.default_rng(5).normal(scale=50.0, size=U.shape)
    out = identify_split(Y, noisy, w["params"], 0.01)
    assert not out["identified"] and out["params"] == list(w["params"])
    assert out["reason"].startswith("standard error of m ") and out["m_se"] > 0.1 * 2.5
    W = sum(w["params"][:2])
    guess = [W - 0.1, 0.1, *w["params"][2:]]
    out = identify_split(Y, U, guess, 0.01)
    assert not out["identified"] and out["params"] == guess
    assert out["reason"].startswith("split M = ") and "outside" in out["reason"]
    assert abs(out["m"] - 0.5) < 0.15 * 0.5  # the fit itself still finds the plant's
