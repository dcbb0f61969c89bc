"""rho scheduling (``loop.rho_fallback``) in every backend: the same raised samples and
the same u, the rho each chose against the Hamiltonian feasibility bound, bad lists."""

import argparse
import shutil

import numpy as np
import pytest

from crane_ctrl import hinf, model, scenarios
from crane_ctrl.errors import ConfigError
from crane_ctrl.loop import LoopConfig, run_loop
from crane_ctrl.model import Params
from crane_ctrl.refs import Setpoint
from crane_ctrl.settings import RHO_FALLBACK, Tuning, add_cli_options, check_value, cli_overrides

P = Params()
#: s6_lower at rho = 3 on the true state: 7 samples of 150 have no valid solution at rho
#: (measured; rho = 10, the default, has none)
RUN = dict(duration=1.5, state_source="true", offset_free=False, riccati_policy="hold")
TUNING = Tuning(rho=3.0)


def _run(backend, factors):
    sc = scenarios.get(["s6_lower"])[0]
    cfg = LoopConfig(backend=backend, rho_fallback=factors, **RUN)
    return run_loop(Setpoint(*sc.target, P), sc.x0(), params=P, tuning=TUNING, config=cfg)


@pytest.mark.needs_cc
@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_every_backend_raises_rho_on_the_same_samples_with_the_same_u():
    """fast, reference, c (C step) and c-loop (C loop): the same samples solved at the same
    raised rho, none held, u equal to 1e-9 N, the same probes; each chosen rho is the first
    rung (rho itself or a factor) whose rho / (1 + rho_backoff) is at or above the point's
    feasibility bound (hinf.min_rho, bisection on the Hamiltonian, an independent test of
    Eq 49's solvability); without the fallback those samples hold."""
    backoff = LoopConfig().rho_backoff
    assert backoff > 0  # the default: rho itself is probed too
    off = _run("fast", ())
    assert len(off.riccati_failures) > 0 and "rho_raised" not in off.extra  # the premise
    runs = {b: _run(b, RHO_FALLBACK) for b in ("fast", "reference", "c", "c-loop")}
    base = runs["fast"]
    ks, rhos = base.extra["rho_raised"], base.extra["rho_raised_rho"]
    assert ks.size > 0
    for name, r in runs.items():
        assert r.riccati_failures == [], name
        np.testing.assert_array_equal(r.extra["rho_raised"], ks, err_msg=name)
        np.testing.assert_array_equal(r.extra["rho_raised_rho"], rhos, err_msg=name)
        assert r.solver_stats["rho_raised"] == ks.size, name
        for key in ("rho_tried", "rho_probed", "rho_backed_off"):
            assert r.solver_stats.get(key) == base.solver_stats.get(key), (name, key)
        np.testing.assert_allclose(r.u, base.u, rtol=0, atol=1e-9, err_msg=name)
    # rho itself solved but within the back-off of the bound on some of them (measured: 1)
    assert base.solver_stats.get("rho_backed_off", 0) >= 1
    for k, rho in zip(ks, rhos):  # u(k-1) of sample 0 is the holding input
        u_prev = base.u[k - 1] if k else model.holding_input(base.x_hat[0], P)
        A, B = model.linearize(base.x_hat[k], u_prev, P.vector())
        bound = hinf.min_rho(A, B, TUNING.Q, r=TUNING.r, L=TUNING.L)
        tried = [TUNING.rho] + [TUNING.rho * f for f in RHO_FALLBACK]
        below = tried[tried.index(rho) - 1]
        assert below / (1 + backoff) < bound * (1 + 1e-4) and bound <= rho / (1 + backoff), \
            (k, below, bound, rho)


def test_default_off_and_bad_lists():
    """On by default with the documented ladder; off with [] (nothing reported, no key in
    the run's settings); a bad list is one line naming it, from the API, a config file and
    the command line."""
    assert LoopConfig().rho_fallback == RHO_FALLBACK == (2.0, 5.0, 10.0, 30.0, 100.0, 1000.0,
                                                         10000.0)
    msg = "rho_fallback must be a list of at most 8 finite numbers > 1, strictly increasing"
    for bad in ([0.5], [2.0, 2.0], [5.0, 2.0], [float("inf")], list(range(2, 12)), "2,5"):
        with pytest.raises(ValueError, match=msg):
            LoopConfig(rho_fallback=bad)
        with pytest.raises(ConfigError, match="loop.rho_fallback must be a list"):
            check_value("loop.rho_fallback", bad, "run.toml")
    assert check_value("loop.rho_fallback", [2, 5], "run.toml") == [2.0, 5.0]
    parser = argparse.ArgumentParser()
    add_cli_options(parser, ["loop.rho_fallback"])
    assert cli_overrides(parser.parse_args(["--rho-fallback", "2,5,10"])) == {
        "loop.rho_fallback": [2.0, 5.0, 10.0]}
    with pytest.raises(ConfigError, match="option --rho-fallback: loop.rho_fallback must"):
        cli_overrides(parser.parse_args(["--rho-fallback", "5,2"]))
    r = run_loop(Setpoint(1.0, 1.5, P), np.array([0.5, 0, 1.5, 0, 0, 0]), params=P,
                 config=LoopConfig(duration=0.1, backend="fast", rho_fallback=[]))
    assert "rho_fallback" not in r.settings and "rho_raised" not in r.solver_stats
    assert "rho_raised" not in r.extra


def test_sweep_rows_count_the_raised_and_the_projected_samples():
    """A sweep row counts what the run's extra records: the samples solved at a raised rho
    and the samples the tension projection changed."""
    from crane_ctrl import sweep
    from crane_ctrl.cables import CableGeometry

    rows = {}
    for fallback in ((), RHO_FALLBACK):
        plan = sweep.parse_config_sweep(
            {"loop": {**RUN, "backend": "fast", "rho_fallback": list(fallback),
                      "tension_projection": True},
             "tuning": {"rho": 3.0}, "sweep": {"scenario": "s6_lower"},
             "planner": {"reference": "step"},
             "grid": {"loop.duration": [1.5]}}, "test")
        (spec,) = plan.runs
        rows[fallback] = sweep.run_one(spec)
    sc = scenarios.get(["s6_lower"])[0]
    cfg = LoopConfig(backend="fast", rho_fallback=RHO_FALLBACK, tension_projection=True, **RUN)
    direct = run_loop(Setpoint(*sc.target, P), sc.x0(), params=P, tuning=TUNING, config=cfg,
                      geom=CableGeometry())
    row = rows[RHO_FALLBACK]
    assert row["rho_raised"] == direct.extra["rho_raised"].size > 0
    assert row["tension_projected"] == direct.extra["tension_projected"].size
    assert rows[()]["rho_raised"] == 0 and rows[()]["riccati_failures"] > 0


def _bound(run, k):
    """The feasibility bound of Eq 49 at sample k's linearisation point (x_hat(k), u(k-1)):
    hinf.min_rho, bisection on the Hamiltonian (independent of the controller's solves)."""
    u_prev = run.u[k - 1] if k else model.holding_input(run.x_hat[0], P)
    A, B = model.linearize(run.x_hat[k], u_prev, P.vector())
    return hinf.min_rho(A, B, TUNING.Q, r=TUNING.r, L=TUNING.L)


@pytest.mark.parametrize("backend", ["fast", "reference"])
def test_rho_backoff_keeps_every_raised_rho_off_the_bound(backend):
    """With loop.rho_backoff = 0.05 each raised rho is the first rung at or above 1.05 x the
    point's feasibility bound (hinf.min_rho), none held, and every other sample's rho is
    at or above it too (rho itself is probed); the probes are counted: one per rung tried
    and one on each sample whose own rho solved."""
    r = _run_backoff(backend)
    ks, rhos = r.extra["rho_raised"], r.extra["rho_raised_rho"]
    assert ks.size > 0 and r.riccati_failures == []
    assert r.settings["rho_backoff"] == 0.05
    stats = r.solver_stats
    solved = len(r.t) - ks.size + stats.get("rho_backed_off", 0)
    assert stats["rho_probed"] == stats["rho_tried"] + solved
    tried = [TUNING.rho] + [TUNING.rho * f for f in RHO_FALLBACK]
    for k, rho in zip(ks, rhos):
        need = 1.05 * _bound(r, k)
        below = tried[tried.index(rho) - 1]
        assert below < need * (1 + 1e-4) and need <= rho * (1 + 1e-4), (k, below, need, rho)
    for k in sorted(set(range(len(r.t))) - set(ks.tolist())):
        assert 1.05 * _bound(r, k) <= TUNING.rho * (1 + 1e-4), k


def _run_backoff(backend, backoff=0.05):
    sc = scenarios.get(["s6_lower"])[0]
    cfg = LoopConfig(backend=backend, rho_fallback=RHO_FALLBACK, rho_backoff=backoff, **RUN)
    return run_loop(Setpoint(*sc.target, P), sc.x0(), params=P, tuning=TUNING, config=cfg)


@pytest.mark.needs_cc
@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_rho_backoff_is_the_same_in_the_c_step_and_the_c_loop():
    """The C step (the Python ladder, controller.py) and the C loop (its own ladder in
    crane_sim.c) with the back-off: the same samples at the same raised rho, the same
    counts of tries and probes, u equal to fast's to 1e-9 N. A back-off of 1.5 (a rung
    only with the bound below rung / 2.5) skips rungs the plain ladder uses, so the probe
    decides there; auto keeps the C loop."""
    from crane_ctrl.backends import resolve_backend

    runs = {b: _run_backoff(b, backoff=1.5) for b in ("fast", "c", "c-loop")}
    base = runs["fast"]
    for name, r in runs.items():
        assert r.riccati_failures == [], name
        np.testing.assert_array_equal(r.extra["rho_raised"], base.extra["rho_raised"],
                                      err_msg=name)
        np.testing.assert_array_equal(r.extra["rho_raised_rho"], base.extra["rho_raised_rho"],
                                      err_msg=name)
        for key in ("rho_raised", "rho_tried", "rho_probed", "rho_backed_off"):
            assert r.solver_stats.get(key) == base.solver_stats.get(key), (name, key)
        np.testing.assert_allclose(r.u, base.u, rtol=0, atol=1e-9, err_msg=name)
    plain = _run_backoff("c-loop", backoff=0.0)
    assert "rho_probed" not in plain.solver_stats
    assert not np.array_equal(plain.extra["rho_raised_rho"], base.extra["rho_raised_rho"])
    assert resolve_backend(LoopConfig(backend="auto", rho_backoff=0.05)) == "c-loop"


def test_rho_backoff_bad_values():
    """A bad value is one line naming it, from the API and a config file."""
    for bad in (-0.1, float("inf"), "0.1", True):
        with pytest.raises(ValueError, match="rho_backoff must be a finite number >= 0"):
            LoopConfig(rho_backoff=bad)
    with pytest.raises(ConfigError, match="loop.rho_backoff"):
        check_value("loop.rho_backoff", -1.0, "run.toml")
