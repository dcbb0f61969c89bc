"""The percentile run's programs (benchmarks/step_timing.c, benchmarks/step_cap.c)
through bench.pure_c_percentiles, on one scenario at -O1 (the benchmark's
correctness, not its speed)."""

import numpy as np
import pytest

from crane_ctrl import bench, cbuild
from crane_ctrl.errors import CBackendError


@pytest.fixture(scope="module")
def pct():
    try:
        cbuild.compiler()
    except CBackendError:
        pytest.skip("no C compiler")
    out = bench.pure_c_percentiles(min_steps=1500, repeats=3, names=["s1_right"],
                                   realtime=False, opt=["-O1"])
    assert "error" not in out, out.get("error")
    return out


def test_repeats_restore_the_state(pct):
    # every repeat of an input from the restored P and work struct gives the first
    # call's status, u and P bitwise: the repeats time the same work
    assert pct["repeats"] == 3 and pct["mismatch"] == 0
    assert pct["ok"] == pct["steps"] >= 1500


def test_own_time_is_the_minimum_over_the_repeats_and_passes(pct):
    # 1500 steps of a 1000-sample trace: 2 whole passes, every input timed in both
    assert pct["inputs"] == 1000 and pct["steps"] == 2000
    # per timed step own (its input's minimum over all passes and repeats) <= that
    # pass's back-to-back minimum <= its first call, so the same holds for every
    # quantile of the three distributions
    for q in ("p50", "p99", "p999", "max"):
        assert 0 < pct["own_" + q] <= pct["rep_" + q] <= pct[q]
    for pre in ("own_", "rep_"):
        assert pct[pre + "p50"] <= pct[pre + "p99"] <= pct[pre + "p999"] <= pct[pre + "max"]


def test_operation_counts_match_the_iterations(pct):
    # one 21x21 solve per iteration (a rejected chord step adds one) and one residual
    # per loop pass (an undone chord step adds one): solves >= iterations, residuals >=
    # solves + 1 per step, both equal on average when nothing was rejected or undone
    assert pct["solves_per_step"] >= pct["mean_iters"] - 1e-9
    assert pct["res_per_step"] >= pct["solves_per_step"] + 1 - 1e-9
    hist = dict(map(int, kv.split(":")) for kv in pct["factorisations"].split())
    assert sum(hist.values()) == pct["pass_steps"] <= pct["steps"]  # one pass over the trace
    assert max(hist) == pct["max_fac"] <= pct["cap_max_iter"] + 1


def test_cap_is_the_counted_worst_case(pct):
    # cap = entry + (m+1)(2 res + book) + m (fac + 2 solves) + acceptance + its 21x21
    # Lyapunov test (an LU factorisation and solve: the warm iterations use the inverse)
    m = pct["cap_max_iter"]
    assert m == 8  # max_iter 0: the library's default cap
    expect = (pct["entry_us"] + (m + 1) * (2 * pct["residual_us"] + pct["bookkeeping_us"])
              + m * (pct["factor_us"] + 2 * pct["solve_us"]) + pct["acceptance_us"]
              + pct["lu_factor_us"] + pct["lu_solve_us"] + pct["bookkeeping_us"])
    assert pct["cap_us"] == pytest.approx(expect, rel=1e-3)
    # no step did more work than the cap counts at max_iter (the acceptance's 21x21
    # Lyapunov test: one factorisation and one solve more)
    assert pct["max_fac"] <= m + 1 and pct["max_solves"] <= 2 * m + 1
    assert pct["max_res"] <= 2 * (m + 1)


def _trace_rows(path):
    """The (n, 16) rows (x_hat, u_prev, x_d, u_ff) of a one-scenario step trace."""
    raw = path.read_bytes()
    head = (36 + 36 + 3 + 4) * 8
    assert np.frombuffer(raw, "<i4", 1, head)[0] == 1  # one scenario
    n = int(np.frombuffer(raw, "<i4", 1, head + 4)[0])
    return np.frombuffer(raw, "<f8", n * 16, head + 8).reshape(n, 16)


def test_the_planned_trace_follows_the_planned_move(tmp_path):
    """planned=True: the loop follows s1_right's minimum-time planned move (x_d leaves
    the start and reaches the target in about a second), not the setpoint step (x_d at
    the target from the first sample)."""
    from crane_ctrl import scenarios
    from crane_ctrl.loop import Tuning
    from crane_ctrl.model import Params

    sc = scenarios.get(["s1_right"])[0]
    rows = {}
    for planned in (False, True):
        path = tmp_path / f"trace_{planned}.bin"
        assert bench.write_step_trace(path, Params(), Tuning(), names=["s1_right"],
                                      planned=planned) == 1000
        rows[planned] = _trace_rows(path)
    target, start = sc.x_target(), sc.x0()
    step_xd, plan_xd = rows[False][:, 8:14], rows[True][:, 8:14]
    np.testing.assert_allclose(step_xd, np.tile(target, (1000, 1)), atol=1e-12)
    np.testing.assert_allclose(plan_xd[0], start, atol=1e-9)
    np.testing.assert_allclose(plan_xd[-1], target, atol=1e-9)
    moving = np.flatnonzero(np.abs(plan_xd[:, 0] - target[0]) > 1e-6)
    assert 30 < moving[-1] < 300  # the move lasts 0.3-3 s of the 10 s run


def test_a_planner_failure_is_the_planned_runs_error(monkeypatch):
    """The planned traces need 8 plans: a PlannerError becomes that run's one-line error
    in the results (the benchmark goes on), as a build error of the programs does."""
    from crane_ctrl.errors import PlannerError

    def percentiles(planned=False, **kw):
        if planned:
            raise PlannerError("no plan (test)")
        return {"error": "not run (test)"}

    class Setup:
        out, pts, n_pts, cb = staticmethod(lambda *a: None), [(None,) * 4], 1, None

        @staticmethod
        def controller(name):
            return type("Naive", (), {"step": lambda self, *a: None})()

    monkeypatch.setattr(bench, "pure_c_percentiles", percentiles)
    monkeypatch.setattr(bench, "pure_c_example", lambda *a, **k: {"error": "not run"})
    results = {}
    bench._time_pure_c(Setup(), results, quick=True)
    assert results["pure_c_percentiles_planned"] == {
        "error": "the planned traces could not be written: no plan (test)"}
