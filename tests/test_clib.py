"""The C control step (csrc/, crane_ctrl/cbackend.py) against the Python path and SciPy."""

import ctypes
import shutil
import subprocess
import sysconfig
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from conftest import MEMCHECK_CFLAGS, SEED, random_states

from crane_ctrl import cbackend, cbuild, hinf, model, offsetfree, scenarios
from crane_ctrl.errors import CBackendError, FilterError
from crane_ctrl.hinf import RiccatiError, check_solution, min_rho, riccati_S
from crane_ctrl.hkf import FilterSettings, HInfKalmanFilter, measure
from crane_ctrl.loop import HinfController, Tuning
from crane_ctrl.model import Params
from crane_ctrl.offsetfree import DisturbanceFilter, DisturbanceSettings
from crane_ctrl.plant import Plant
from crane_ctrl.refs import Setpoint

HAVE_CC = shutil.which("gcc") is not None
#: the _pystep extension needs Python's headers (a distribution's python3-dev)
HAVE_PY_HEADERS = (Path(sysconfig.get_paths()["include"]) / "Python.h").exists()
needs_py_headers = pytest.mark.skipif(not HAVE_PY_HEADERS, reason="Python.h not installed: "
                                      "the _pystep extension cannot be built (ctypes path)")
pytestmark = [pytest.mark.needs_cc,
              pytest.mark.skipif(not HAVE_CC, reason="gcc not installed: the C backend "
                                 "cannot be built")]

ROOT = Path(__file__).resolve().parent.parent
GEN = model.generated_dir() / "c"
#: the library's C sources, from csrc/files.mk (cbuild: the one list)
SRCS = [p for p in cbuild.sources() if p.suffix == ".c"]
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]
REL_TOL = 1e-9


@pytest.fixture(scope="module")
def libpath(tmp_path_factory):
    return cbackend.build_library(tmp_path_factory.mktemp("clib"), force=True)


@pytest.fixture(scope="module")
def lib(libpath):
    return cbackend.load_library(libpath)


def scipy_P(A, B, tun):
    """Eq 49 as SciPy's extended CARE: B -> [B L], R -> diag(r/2 I, -rho^2 I)."""
    k = tun.L.shape[1]
    R = np.diag(np.r_[np.full(2, tun.r / 2), np.full(k, -tun.rho**2)])
    return sla.solve_continuous_are(A, np.hstack([B, tun.L]), tun.Q, R)


def rel_err(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize("cc", ["gcc", pytest.param("clang", marks=pytest.mark.skipif(
    shutil.which("clang") is None, reason="clang not installed (Debian: apt-get install "
    "clang); its build failed once on GCC-only attributes (docs/reliability.md)"))])
@pytest.mark.parametrize("opt", ["-O0", "-O2", "-O3"])
def test_strict_build_and_no_heap(tmp_path, opt, cc):
    for src in SRCS:
        obj = tmp_path / (src.stem + ".o")
        proc = subprocess.run([cc, *STRICT, opt, f"-I{ROOT / 'csrc'}", f"-I{GEN}", "-c",
                               str(src), "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True,
                                   text=True).stdout.split()
        for sym in ("malloc", "calloc", "realloc", "free"):
            assert sym not in undefined, f"{src.name} at {opt} uses {sym}"


def closed_loop_pairs(scenario, params, tun, duration=2.0):
    """Run the Python controller in closed loop; at every sample also step the C one
    on the same (x_hat, u_prev) and collect both inputs."""
    py = HinfController(params, tun, policy="hold")
    c = cbackend.CHinfController(params, tun, policy="hold", lib=LIBPATH[0])
    plant = Plant(params, Ts=0.01, substeps=10)
    ref = Setpoint(*scenario.target, params)
    x = scenario.x0()
    x_d, u_ff = ref.at(0.0)
    u_prev = u_ff.copy()
    out = []
    for k in range(int(round(duration / 0.01))):
        u_py = py.step(x, u_prev, x_d, u_ff, k, 0.01 * k)
        u_c = c.step(x, u_prev, x_d, u_ff, k, 0.01 * k)
        out.append((u_py, u_c))
        x = plant.step(x, u_py)
        if np.abs(x).max() > 1e3:  # the run diverged (infeasible rho): stop comparing
            break
        u_prev = u_py
    return np.array(out), py, c


LIBPATH = []


@pytest.fixture(autouse=True, scope="module")
def _remember(libpath):
    LIBPATH[:] = [libpath]


@pytest.mark.parametrize("scenario", scenarios.get(), ids=lambda s: s.name)
def test_same_u_as_python_along_scenarios(scenario, lib):
    params = Params()
    pairs, py, c = closed_loop_pairs(scenario, params, Tuning())
    assert len(pairs) > 50, f"diverged after {len(pairs)} samples"
    u_py, u_c = pairs[:, 0], pairs[:, 1]
    scale = np.maximum(np.abs(u_py).max(axis=1), 1.0)
    err = np.abs(u_c - u_py).max(axis=1) / scale
    assert err.max() < REL_TOL, f"max relative difference {err.max():.3g} at k={err.argmax()}"
    assert len(c.failures) == len(py.failures)
    assert c.stats.get("newton", 0) > 0


def test_P_matches_scipy_at_1000_points(lib):
    rng = np.random.default_rng(SEED)
    params = Params()
    tun = Tuning()
    ric = cbackend.CRiccati(tun, lib=LIBPATH[0])
    u_hold = model.holding_input(np.zeros(6), params)
    checked = 0
    worst = 0.0
    iters = []
    X = random_states(rng, 1500, swing=0.5)
    for x in X:
        u = u_hold + rng.normal(0, 2.0, 2)
        A, B = model.linearize(x, u, params)
        try:
            P_ref = scipy_P(A, B, tun)
            check_solution(A, B, tun.Q, tun.r, tun.rho, tun.L, P_ref)
        except (RiccatiError, np.linalg.LinAlgError, ValueError):
            continue  # infeasible for rho = 4 here: covered by the failure tests
        # warm start: the C cold start (sign function) at a nearby operating point
        A2, B2 = model.linearize(x + rng.normal(0, 0.01, 6), u, params)
        status, P_warm, _, _ = ric.cold(A2, B2)
        if status != cbackend.CRANE_OK:
            continue
        status, P, K, info = ric.solve(A, B, P_warm)
        assert status == cbackend.CRANE_OK, (x, info)
        worst = max(worst, rel_err(P, P_ref))
        np.testing.assert_allclose(K, B.T @ P_ref / tun.r, rtol=0,
                                   atol=REL_TOL * np.abs(B.T @ P_ref / tun.r).max())
        iters.append(info["iterations"])
        checked += 1
        if checked >= 1000:
            break
    assert checked >= 1000, f"only {checked} feasible points"
    assert worst < REL_TOL, f"worst relative P difference {worst:.3g}"
    # iterations count chord steps too (cheap: a solve with the operator's inverse is a
    # fifteenth of a factorisation, so a call that has factored keeps its operator while
    # it contracts and finishes within the budget); from a nearby warm start they stay
    # inside the cap of 8 (CRANE_NEWTON_MAX_ITER)
    assert max(iters) < 8 and np.median(iters) <= 5, np.bincount(iters)


def test_cold_start_matches_scipy(lib):
    rng = np.random.default_rng(SEED + 1)
    params = Params()
    tun = Tuning()
    ric = cbackend.CRiccati(tun, lib=LIBPATH[0])
    done = 0
    for x in random_states(rng, 60, swing=0.3):
        A, B = model.linearize(x, model.holding_input(x, params), params)
        try:
            P_ref = scipy_P(A, B, tun)
            check_solution(A, B, tun.Q, tun.r, tun.rho, tun.L, P_ref)
        except (RiccatiError, np.linalg.LinAlgError, ValueError):
            continue
        status, P, _, info = ric.cold(A, B)
        assert status == cbackend.CRANE_OK, info
        assert rel_err(P, P_ref) < REL_TOL
        done += 1
    assert done >= 20


def test_c_acceptance_is_hinf_judge(lib):
    """The C acceptance measures are hinf.backward_error and hinf.hurwitz_margin (same
    formula): on the C's own P they agree to rounding, and the judge accepts it."""
    rng = np.random.default_rng(SEED + 2)
    params = Params()
    tun = Tuning()
    ric = cbackend.CRiccati(tun, lib=LIBPATH[0])
    done = 0
    for x in random_states(rng, 30, swing=0.3):
        A, B = model.linearize(x, model.holding_input(x, params), params)
        status, P, _, info = ric.cold(A, B)
        if status != cbackend.CRANE_OK:
            continue
        S = riccati_S(B, tun.L, tun.r, tun.rho)
        assert abs(info["backward_error"] - hinf.backward_error(A, tun.Q, S, P)) <= 1e-15
        assert info["margin"] == pytest.approx(hinf.hurwitz_margin(A, tun.Q, S), rel=1e-12)
        assert hinf.judge(A, tun.Q, S, P)[0] is None
        done += 1
    assert done >= 20


# --- failure paths: documented status, u/K/P untouched ---------------------------

class RawStep:
    """crane_hinf_step through ctypes with sentinel-filled outputs."""

    def __init__(self, lib, tun, *, max_iter=0):
        self.lib = lib
        self.tun = cbackend.make_tuning(tun, max_iter=max_iter)
        self.work = cbackend.Workspace(lib.crane_hinf_work_size())
        self.info = cbackend.Info_C()

    def __call__(self, xhat, u_prev, x_d, u_ff, p, P_warm):
        arrs = [np.array(a, dtype=float, order="F") for a in (xhat, u_prev, x_d, u_ff, p,
                                                               P_warm)]
        u = np.full(2, 123.0)
        K = np.full((2, 6), 7.0, order="F")
        P = np.full((6, 6), 5.0, order="F")
        ptr = cbackend._ptr
        s = self.lib.crane_hinf_step(*(ptr(a) for a in arrs[:5]), ctypes.byref(self.tun),
                                     ptr(arrs[5]), ptr(u), ptr(K), ptr(P),
                                     ctypes.byref(self.info), self.work.ptr)
        return s, u, K, P


def operating_point(params):
    x = np.array([0.2, 0.1, 1.0, -0.1, 0.1, 0.2])
    u = model.holding_input(x, params)
    A, B = model.linearize(x, u, params)
    return x, u, A, B


def assert_untouched(u, K, P):
    assert np.all(u == 123.0) and np.all(K == 7.0) and np.all(P == 5.0)


def test_rho_below_bound(lib):
    params = Params()
    x, u, A, B = operating_point(params)
    tun = Tuning()
    P_ok = scipy_P(A, B, tun)
    rho_min = min_rho(A, B, tun.Q, r=tun.r, L=tun.L)
    bad = Tuning(rho=0.5 * rho_min)
    step = RawStep(lib, bad)
    s, u_out, K, P = step(x, u, x, u, params.vector(), P_ok)
    # the warm step cannot tell "no solution" from "more iterations needed" when its
    # Newton iterates still contract at the cap: budget exhausted is a valid outcome
    assert s in (cbackend.CRANE_NO_SOLUTION, cbackend.CRANE_NOT_CONVERGED,
                 cbackend.CRANE_BUDGET_EXHAUSTED)
    assert_untouched(u_out, K, P)
    # the cold start decides it without a warm P: no solution
    status, P_c, _, _ = cbackend.CRiccati(bad, lib=LIBPATH[0]).cold(A, B)
    assert status == cbackend.CRANE_NO_SOLUTION and P_c is None
    # just above the bound it is solvable
    status, P_c, _, _ = cbackend.CRiccati(Tuning(rho=1.01 * rho_min), lib=LIBPATH[0]).cold(A, B)
    assert status == cbackend.CRANE_OK


def test_hold_policy_keeps_last_gain(lib):
    params = Params()
    x, u, A, B = operating_point(params)
    c = cbackend.CHinfController(params, Tuning(), policy="hold", lib=LIBPATH[0])
    u0 = c.step(x, u, x + 0.1, u, 0, 0.0)
    K0 = c.K.copy()
    rho_min = min_rho(A, B, Tuning().Q, r=Tuning().r, L=Tuning().L)
    c._tun.rho = 0.5 * rho_min  # force an infeasible sample
    c.tuning = Tuning(rho=0.5 * rho_min)
    u1 = c.step(x, u, x + 0.1, u, 1, 0.01)
    assert len(c.failures) == 1 and c.failures[0]["k"] == 1
    # the C step ends on its iteration budget (then no SciPy solve: bounded time) or
    # fails otherwise and falls back to SciPy, which refuses: either way one failure
    assert c.stats.get("fallback", 0) + c.stats.get("budget_exhausted", 0) == 1
    np.testing.assert_array_equal(c.K, K0)
    np.testing.assert_allclose(u1, u0, rtol=1e-12)
    c.policy = "raise"
    with pytest.raises(RiccatiError, match="k=2"):
        c.step(x, u, x + 0.1, u, 2, 0.02)


def test_a_run_away_state_is_a_divergence_not_a_bad_call(lib):
    """Finite inputs whose model overflows (a compare run at +400 % cart mass reached
    these at k = 199) end the run as DivergenceError, which the drivers record."""
    from crane_ctrl.errors import DivergenceError

    params = Params()
    x, u, A, B = operating_point(params)
    c = cbackend.CHinfController(params, Tuning(), policy="hold", lib=LIBPATH[0])
    c.step(x, u, x + 0.1, u, 0, 0.0)
    far = np.array([385.3, -30361.5, -66.7, -16942.3, 199.9, 4025.9])
    with pytest.raises(DivergenceError, match="diverged") as exc:
        c.step(far, np.array([-2124364.8, 85776.9]), x, u, 1, 0.01)
    # the values as numbers (not numpy 2's "np.float64(385.3)" reprs)
    assert "x_hat=[385.3, -30361.5, -66.7, -16942.3, 199.9, 4025.9]" in str(exc.value)


@pytest.mark.parametrize("arg", range(6))
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input(lib, arg, bad):
    params = Params()
    x, u, A, B = operating_point(params)
    tun = Tuning()
    args = [x.copy(), u.copy(), x.copy(), u.copy(), params.vector(), scipy_P(A, B, tun)]
    step = RawStep(lib, tun)
    s, *outs = step(*args)
    assert s == cbackend.CRANE_OK
    rng = np.random.default_rng(SEED + arg)
    flat = args[arg].reshape(-1, order="F")
    flat[rng.integers(flat.size)] = bad
    args[arg] = flat.reshape(args[arg].shape, order="F")
    s, *outs = step(*args)
    assert s == cbackend.CRANE_BAD_INPUT
    assert_untouched(*outs)


def test_non_finite_tuning_and_python_error(lib):
    params = Params()
    x, u, A, B = operating_point(params)
    tun = Tuning()
    step = RawStep(lib, tun)
    step.tun.Q[7] = np.nan
    s, *outs = step(x, u, x, u, params.vector(), scipy_P(A, B, tun))
    assert s == cbackend.CRANE_BAD_INPUT
    assert_untouched(*outs)
    c = cbackend.CHinfController(params, tun, lib=LIBPATH[0])
    c.step(x, u, x, u, 0)
    with pytest.raises(ValueError, match="x_hat must be finite"):
        c.step(np.r_[np.nan, x[1:]], u, x, u, 1)
    with pytest.raises(ValueError, match=r"u_ff must have shape \(2,\)"):
        c.step(x, u, x, np.zeros(3), 1)


def test_iteration_cap_from_far_start(lib):
    params = Params()
    x, u, A, B = operating_point(params)
    tun = Tuning()
    P_far = 2.0 * scipy_P(A, B, tun)
    s, *outs = RawStep(lib, tun, max_iter=1)(x, u, x, u, params.vector(), P_far)
    assert s == cbackend.CRANE_BUDGET_EXHAUSTED  # the one step contracted: the cap ended it
    assert_untouched(*outs)
    # with the default cap the same start converges to the SciPy solution
    s, u_out, K, P = RawStep(lib, tun)(x, u, x, u, params.vector(), P_far)
    assert s == cbackend.CRANE_OK and rel_err(P, scipy_P(A, B, tun)) < REL_TOL


def test_python_fallback_on_failed_step(lib):
    """A C step that fails (not the iteration budget, which holds: test_hinf_contract)
    falls back to SciPy: from -P Newton-Kleinman heads for the anti-stabilising
    solution, which the checks refuse."""
    params = Params()
    x, u, A, B = operating_point(params)
    tun = Tuning()
    c = cbackend.CHinfController(params, tun, lib=LIBPATH[0])
    c.step(x, u, x, u, 0)
    c._P[:] *= -1.0  # a non-stabilising warm start
    u1 = c.step(x + 0.01, u, x, u, 1)
    assert c.status in (cbackend.CRANE_NOT_CONVERGED, cbackend.CRANE_NO_SOLUTION)
    assert c.stats["fallback"] == 1
    A1, B1 = model.linearize(x + 0.01, u, params)
    P_ref = scipy_P(A1, B1, tun)
    np.testing.assert_allclose(u1, u - (B1.T @ P_ref / tun.r) @ np.full(6, 0.01),
                               rtol=REL_TOL)


def test_one_call_step_equals_the_base_class_step(lib):
    """CHinfController.step's one-call path (warm start, C step accepted) returns the
    base class's step bit for bit along a disturbed trajectory, and refuses inputs whose
    lengths only add up to 16 with the base class's message."""
    params = Params()
    tun = Tuning()
    rng = np.random.default_rng(SEED + 11)
    base = scenarios.get(["s1_right"])[0].x0()
    xs = base + np.cumsum(rng.normal(0, 0.002, (60, 6)), axis=0)
    u = model.holding_input(base, params)
    xd = base + 0.05
    lean = cbackend.CHinfController(params, tun, lib=LIBPATH[0])
    plain = cbackend.CHinfController(params, tun, lib=LIBPATH[0])
    plain_step = super(cbackend.CHinfController, plain).step  # HinfControllerBase.step
    for k, x in enumerate(xs):
        a, b = lean.step(x, u, xd, u, k), plain_step(x, u, xd, u, k)
        assert np.array_equal(a, b) and np.array_equal(lean.K, plain.K)
    assert lean.stats == plain.stats and lean.stats["newton"] == len(xs)
    with pytest.raises(ValueError, match=r"x_hat must have shape \(6,\)"):
        lean.step(np.r_[xs[0], 0.0], u[:1], xd, u, 1)


def test_block_call_is_bitwise_the_classic_call(lib):
    """CHinfController.step (crane_hinf_step_block through the bound block) gives bit for
    bit the u, K, P and info of the classic 12-argument crane_hinf_step called from fresh
    arrays (argtypes set) with the same warm P and a copy of the same work struct, along
    a disturbed trajectory with a moving u_prev; a NULL block is CRANE_BAD_INPUT."""
    params = Params()
    tun = Tuning()
    rng = np.random.default_rng(SEED + 13)
    base = scenarios.get(["s1_right"])[0].x0()
    xs = base + np.cumsum(rng.normal(0, 0.002, (40, 6)), axis=0)
    us = model.holding_input(base, params) + np.cumsum(rng.normal(0, 0.05, (40, 2)), axis=0)
    xd = scenarios.get(["s1_right"])[0].x_target()
    uff = model.holding_input(xd, params)
    ctrl = cbackend.CHinfController(params, tun, lib=LIBPATH[0])
    ctrl.step(xs[0], us[0], xd, uff, 0)  # cold start (SciPy) + C polish
    classic = RawStep(lib, tun)
    classic.work.buf[:] = ctrl._work.buf  # the same chord-reuse state from here on
    P_warm = ctrl.P.copy(order="F")
    for k in range(1, len(xs)):
        u_b = ctrl.step(xs[k], us[k - 1], xd, uff, k)
        s, u_c, K_c, P_c = classic(xs[k], us[k - 1], xd, uff, params.vector(), P_warm)
        assert s == ctrl.status == cbackend.CRANE_OK
        assert np.array_equal(u_b, u_c) and np.array_equal(ctrl.K, K_c)
        assert np.array_equal(ctrl.P, P_c)
        assert bytes(ctrl._info) == bytes(classic.info)
        P_warm = P_c
    assert ctrl.stats["newton"] == len(xs)  # sample 0 too: SciPy start, C polish
    assert ctrl._step_c(None) == cbackend.CRANE_BAD_INPUT


@needs_py_headers
def test_bench_c_call_phase_runs():
    """The benchmark's C-call phase (block call, classic call, step, null call) on a few
    points: every path timed, the load recorded (a smoke test; no timing asserted)."""
    from crane_ctrl import bench

    params, tun = Params(), Tuning()
    lines = []
    setup = bench._Setup(params, tun, bench.operating_points(params, tun, 5), 1, 1,
                         cbackend, None, None, lines.append)
    res = bench._time_c_call_overhead(setup)
    for key in ("step_ctypes_us", "step_extension_us", "block_call_us", "classic_call_us",
                "null_call_us"):
        assert 0 < res[key] < 1e5 and 0 < res[key[:-3] + "_min_us"] <= res[key]
    assert res["step_us"] == res["step_extension_us"] and res["call_path"] == "extension"
    assert res["overhead_ratio"] == pytest.approx(
        (res["step_extension_us"] - res["c_work_us"]) / (res["step_ctypes_us"] - res["c_work_us"]))
    assert "crane_hinf_step_block" in lines[0] and "load" in lines[0]
    assert "Python -> C overhead" in lines[1]


@needs_py_headers
def test_extension_and_ctypes_calls_are_bitwise_equal(lib):
    """CHinfController's two hot-call paths (the _pystep extension, ctypes) call the same
    C step on the same argument block: along noisy trajectories, with raised-rho and
    failed samples in between, u, K, P, the status and the solver's info agree bit for
    bit; inputs the extension does not take (lists, int or float32 arrays, strided
    views) go through the base class's checking path to the same result, and malformed
    ones raise the same message."""
    params, tun = Params(), Tuning(rho=3.0)  # raised-rho and fallback samples between
    ext, reason = cbackend.pystep_module()
    assert ext is not None, reason
    rng = np.random.default_rng(SEED + 11)
    ctrls = {c: cbackend.CHinfController(params, tun, lib=LIBPATH[0], policy="hold", call=c)
             for c in ("extension", "ctypes")}
    assert {c.call_path for c in ctrls.values()} == {"extension", "ctypes"}
    assert all(c.call_path_note is None for c in ctrls.values())
    for c in ctrls.values():
        c.set_rho_fallback((2.0, 10.0))
    for scen in scenarios.get(["s3_down_left", "s5_long_left"]):
        base = scen.x0()
        xs = base + np.cumsum(rng.normal(0, 0.01, (150, 6)), axis=0)
        xd, uff = scen.x_target(), model.holding_input(scen.x_target(), params)
        u_prev = model.holding_input(base, params)
        for k, x in enumerate(xs):
            inputs = (x, u_prev, xd, uff)
            if k % 37 == 5:  # inputs the extension passes on to the checking path
                inputs = (list(x), u_prev.astype(np.float32), np.asfortranarray(
                    np.c_[xd, xd])[:, 0], uff.astype(int))
            out = {name: c.step(*inputs, k=k) for name, c in ctrls.items()}
            a, b = (np.r_[out[n], c.K.ravel(), c.P.ravel()] for n, c in ctrls.items())
            assert np.array_equal(a, b), k
            assert ctrls["extension"].status == ctrls["ctypes"].status
            ia, ib = (c.last_info() for c in ctrls.values())
            assert ia["iterations"] == ib["iterations"] and ia["residual"] == ib["residual"]
            u_prev = out["ctypes"]
    stats = ctrls["extension"].stats
    assert stats == ctrls["ctypes"].stats
    assert stats["newton"] > 100 and stats["rho_raised"] > 10 and stats["fallback"] > 10
    assert ctrls["extension"].rho_raised == ctrls["ctypes"].rho_raised
    for bad in ((np.zeros(5), u_prev, xd, uff), (np.full(6, np.nan), u_prev, xd, uff)):
        msgs = []
        for c in ctrls.values():
            with pytest.raises((ValueError, RiccatiError)) as exc:
                c.step(*bad, k=999)
            msgs.append(str(exc.value))
        assert msgs[0] == msgs[1]


def test_extension_unavailable_falls_back_to_ctypes_and_says_why(monkeypatch):
    """call="auto" without the extension (here: its build fails) uses ctypes and keeps
    the reason; call="extension" refuses in one line; an unknown call is a ValueError."""
    monkeypatch.setattr(cbackend, "_PYSTEP", {"module": None, "reason": "CBackendError: no cc"})
    ctrl = cbackend.CHinfController(Params(), Tuning())
    assert ctrl.call_path == "ctypes" and ctrl.call_path_note == "CBackendError: no cc"
    x = np.zeros(6)
    u = model.holding_input(x, Params())
    assert np.array_equal(ctrl.step(x, u, x, u), cbackend.CHinfController(
        Params(), Tuning(), call="ctypes").step(x, u, x, u))
    with pytest.raises(CBackendError, match="_pystep extension is not available: "
                                            "CBackendError: no cc"):
        cbackend.CHinfController(Params(), Tuning(), call="extension")
    with pytest.raises(ValueError, match="call must be one of auto, extension, ctypes; got 'x'"):
        cbackend.CHinfController(Params(), Tuning(), call="x")


def test_extension_build_without_python_headers_is_one_line(monkeypatch, tmp_path):
    """No Python.h (a distribution's interpreter without its -dev package): one line."""
    import sysconfig

    from crane_ctrl import cbuild

    paths = {**sysconfig.get_paths(), "include": str(tmp_path)}
    monkeypatch.setattr(sysconfig, "get_paths", lambda *a, **k: paths)
    with pytest.raises(CBackendError, match=r"needs Python's headers, and .*Python\.h does "
                                            "not exist"):
        cbuild.build_extension(tmp_path / "out")


def test_two_interleaved_controllers_bit_identical(lib):
    params = Params()
    tun = Tuning()
    rng = np.random.default_rng(SEED + 7)
    seqs = []
    for scen in scenarios.get(["s1_right", "s2_up"]):
        base = scen.x0()
        xs = base + np.cumsum(rng.normal(0, 0.002, (100, 6)), axis=0)
        seqs.append((xs, scen.x_target(), model.holding_input(base, params)))

    def run(ctrls_and_seqs):
        outs = [[] for _ in ctrls_and_seqs]
        for k in range(100):
            for i, (c, (xs, xd, uff)) in enumerate(ctrls_and_seqs):
                outs[i].append(np.r_[c.step(xs[k], uff, xd, uff, k), c.K.ravel(),
                                     c.P.ravel()])
        return [np.array(o) for o in outs]

    alone = [run([(cbackend.CHinfController(params, tun, lib=LIBPATH[0]), s)])[0]
             for s in seqs]
    together = run([(cbackend.CHinfController(params, tun, lib=LIBPATH[0]), s) for s in seqs])
    for a, b in zip(alone, together):
        assert np.array_equal(a, b)
    assert not np.array_equal(alone[0], alone[1])


def test_example_under_valgrind(tmp_path):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed: memory check of the C example skipped")
    exe = tmp_path / "closed_loop"
    proc = subprocess.run(["gcc", *STRICT, *MEMCHECK_CFLAGS, "-O1", "-g", f"-I{ROOT / 'csrc'}",
                           f"-I{GEN}", str(ROOT / "examples" / "closed_loop.c"), *map(str, SRCS),
                           "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run(["valgrind", "--error-exitcode=1", "--leak-check=full", "-q",
                          str(exe)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    lines = [ln for ln in run.stdout.splitlines() if not ln.startswith("#")]
    final = np.array(lines[-1].split(), dtype=float)
    assert final.shape == (9,)
    # s1_right: the cart ends near its setpoint (0.5, 1.0) m after 10 s
    assert abs(final[1] - 0.5) < 1e-3 and abs(final[3] - 1.0) < 1e-3
    assert "ok 1000" in run.stdout


def test_riccati_S_convention_used_by_c(lib):
    """P from C satisfies Eq 49 with S = (2/r)BB' - LL'/rho^2 (independent residual)."""
    params = Params()
    x, u, A, B = operating_point(params)
    tun = Tuning(rho=7.0)
    status, P, K, _ = cbackend.CRiccati(tun, lib=LIBPATH[0]).cold(A, B)
    assert status == cbackend.CRANE_OK
    S = riccati_S(B, tun.L, tun.r, tun.rho)
    res = A.T @ P + P @ A + tun.Q - P @ S @ P
    assert np.abs(res).max() < 1e-8 * np.abs(P).max() * max(1, np.abs(A).max())
    np.testing.assert_allclose(K, B.T @ P / tun.r, rtol=1e-14, atol=0)


# -- the filter step (csrc/crane_hkf.c, cbackend.CHKF) ---------------------------------


def noisy_closed_loop(n=1000, seed=SEED, settings=None):
    """Closed loop on the Python filter's estimate from noisy measurements (s1_right,
    C controller); returns the measurements y (n, 3), inputs u (n, 2) and, per sample,
    the Python filter's corrected x_hat, posterior P, predicted x_hat and P."""
    params = Params()
    settings = settings or FilterSettings()
    scenario = scenarios.get(["s1_right"])[0]
    rng = np.random.default_rng(seed)
    x = scenario.x0()
    x0_hat = x.copy()
    x0_hat[[1, 3, 5]] = 0.0
    filt = HInfKalmanFilter(params, x0_hat, settings=settings)
    ctrl = cbackend.CHinfController(params, Tuning(), lib=LIBPATH[0])
    plant = Plant(params, Ts=0.01, substeps=10)
    ref = Setpoint(*scenario.target, params)
    u_prev = model.holding_input(x, params)
    rec = {key: [] for key in ("y", "u", "x_post", "P_post", "x_pred", "P_pred")}
    for k in range(n):
        y = measure(x, rng, settings.meas_noise_std)
        x_hat = filt.update(y, k)
        rec["x_post"].append(x_hat)
        rec["P_post"].append(filt.P.copy())
        x_d, u_ff = ref.at(0.01 * k)
        u = ctrl.step(x_hat, u_prev, x_d, u_ff, k, 0.01 * k)
        x = plant.step(x, u)
        filt.predict(u)
        rec["x_pred"].append(filt.x_hat.copy())
        rec["P_pred"].append(filt.P.copy())
        rec["y"].append(y)
        rec["u"].append(u)
        u_prev = u
    return {key: np.array(v) for key, v in rec.items()}, x0_hat


def rel_rows(a, b):
    """Per-sample max |a - b| / max |b| (arrays of shape (n, ...))."""
    n = a.shape[0]
    a, b = a.reshape(n, -1), b.reshape(n, -1)
    return np.abs(a - b).max(axis=1) / np.maximum(np.abs(b).max(axis=1), 1e-300)


def test_chkf_equals_python_filter_along_noisy_closed_loop(lib):
    rec, x0_hat = noisy_closed_loop()
    c = cbackend.CHKF(Params(), x0_hat, lib=LIBPATH[0])
    out = {key: [] for key in ("x_post", "P_post", "x_pred", "P_pred")}
    for k, (y, u) in enumerate(zip(rec["y"], rec["u"])):
        out["x_post"].append(c.update(y, k))
        out["P_post"].append(c.P)
        c.predict(u)
        out["x_pred"].append(c.x_hat)
        out["P_pred"].append(c.P)
    for key, val in out.items():
        err = rel_rows(np.array(val), rec[key])
        assert err.max() < REL_TOL, f"{key}: max relative difference {err.max():.3g} " \
                                    f"at k={err.argmax()}"
    # the run moved: the loop is not trivially at rest (filter and plant exercised)
    assert np.ptp(rec["x_post"][:, 0]) > 0.4 and np.abs(rec["x_post"][:, 5]).max() > 0.05
    assert c.fallback_steps == []


def hkf_settings_c(filt_settings, params, Ts=0.01, hold=0):
    s = cbackend.HKFSettings_C()
    s.p[:] = params.vector().tolist()
    s.W[:] = np.asarray(filt_settings.W).reshape(-1, order="F").tolist()
    s.Q[:] = filt_settings.process_covariance(Ts).reshape(-1, order="F").tolist()
    s.R[:] = filt_settings.measurement_covariance().reshape(-1, order="F").tolist()
    s.theta_bar, s.Ts, s.substeps, s.hold = filt_settings.theta_bar, Ts, \
        filt_settings.substeps, hold
    return s


def test_c_step_equals_update_then_predict(lib):
    """crane_hkf_step == crane_hkf_update + crane_hkf_predict, bit for bit."""
    rng = np.random.default_rng(SEED)
    params = Params()
    s = hkf_settings_c(FilterSettings(), params)
    nbytes = lib.crane_hkf_work_size()
    w1, w2 = cbackend.Workspace(nbytes), cbackend.Workspace(nbytes)
    x1 = np.array([0.1, 0.0, 1.0, 0.0, 0.05, 0.0])
    x2 = x1.copy()
    P1 = np.asfortranarray(FilterSettings().P0.copy())
    P2 = P1.copy(order="F")
    xpost = np.zeros(6)
    fb = ctypes.c_int(7)
    p = cbackend._ptr
    for _ in range(50):
        y = x1[[0, 2, 4]] + 1e-3 * rng.standard_normal(3)
        u = np.array([0.0, 20.0]) + rng.normal(0, 1, 2)
        assert lib.crane_hkf_update(ctypes.byref(s), p(y), p(x1), p(P1), ctypes.byref(fb),
                                    w1.ptr) == 0
        xc = x1.copy()
        assert lib.crane_hkf_predict(ctypes.byref(s), p(u), p(x1), p(P1), w1.ptr) == 0
        assert lib.crane_hkf_step(ctypes.byref(s), p(y), p(u), p(x2), p(P2), p(xpost),
                                  ctypes.byref(fb), w2.ptr) == 0
        assert fb.value == 0
        assert np.array_equal(xpost, xc) and np.array_equal(x1, x2) and np.array_equal(P1, P2)


@pytest.mark.parametrize("theta_bar, p_vel", [(3000.0, 1e-4), (900.0, 1e-5), (800.0, 1e-5)])
def test_theta_bar_too_large_same_step_and_error(lib, theta_bar, p_vel):
    """theta_bar above the steady-state limit (~700-800, hkf.py docstring) fails at the
    same step in C and Python, with the same FilterError (800 passes in both); under
    "hold" both fall back at the same steps and stay equal."""
    settings = FilterSettings(theta_bar=theta_bar, P0=np.diag([1e-6, p_vel] * 3))
    params = Params()
    rng = np.random.default_rng(SEED)
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    u = model.holding_input(x0, params)
    ys = x0[[0, 2, 4]] + 1e-3 * rng.standard_normal((300, 3))
    errors = []
    for cls in (HInfKalmanFilter, cbackend.CHKF):
        kw = {"lib": LIBPATH[0]} if cls is cbackend.CHKF else {}
        f = cls(params, x0, settings=settings, **kw)
        try:
            for k, y in enumerate(ys):
                f.update(y, k)
                f.predict(u)
            errors.append(None)
        except FilterError as exc:
            errors.append(exc)
    py, c = errors
    if theta_bar <= 800:
        assert py is None and c is None
        return
    assert py is not None and c is not None
    assert py.step == c.step and py.theta_bar == c.theta_bar == theta_bar
    assert c.step >= 2  # admissible at the start (tight P0), fails once P^- settles
    assert str(c).startswith(str(py).split(" (smallest")[0])
    # hold: same fallback steps, same estimates over the first 30 samples. (Later, with
    # theta_bar beyond the limit, S = I + L'(C'R^-1C - theta_bar W)L gets near-singular
    # on the accepted steps - smallest eigenvalue 0.04 at k = 33 for 900 - and S^-1
    # amplifies round-off, so two correct implementations drift apart by 1e-8 and more.)
    fp = HInfKalmanFilter(params, x0, settings=settings, on_failure="hold")
    fc = cbackend.CHKF(params, x0, settings=settings, on_failure="hold", lib=LIBPATH[0])
    for k, y in enumerate(ys[:30]):
        a, b = fp.update(y, k), fc.update(y, k)
        assert rel_err(b, a) < REL_TOL
        fp.predict(u)
        fc.predict(u)
        assert rel_err(fc.P, fp.P) < REL_TOL
    assert fp.fallback_steps == fc.fallback_steps and len(fc.fallback_steps) > 0
    assert fc.fallback_steps[0] == c.step


@pytest.mark.parametrize("which", ["y", "u", "x_hat", "P", "theta_bar", "Q"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_hkf_non_finite_input_bad_input_outputs_untouched(lib, which, bad):
    params = Params()
    s = hkf_settings_c(FilterSettings(), params)
    y = np.array([0.01, 1.0, 0.0])
    u = np.array([0.0, 20.0])
    x = np.array([0.0, 0.1, 1.0, 0.0, 0.0, 0.2])
    P = np.asfortranarray(FilterSettings().P0.copy())
    if which == "y":
        y[1] = bad
    elif which == "u":
        u[0] = bad
    elif which == "x_hat":
        x[3] = bad
    elif which == "P":
        P[2, 2] = bad
    elif which == "theta_bar":
        s.theta_bar = bad
    else:
        s.Q[7] = bad
    x0, P0 = x.copy(), P.copy()
    xpost = np.full(6, 123.0)
    fb = ctypes.c_int(0)
    work = cbackend.Workspace(lib.crane_hkf_work_size())
    p = cbackend._ptr
    calls = [lambda: lib.crane_hkf_step(ctypes.byref(s), p(y), p(u), p(x), p(P), p(xpost),
                                        ctypes.byref(fb), work.ptr)]
    if which != "u":
        calls.append(lambda: lib.crane_hkf_update(ctypes.byref(s), p(y), p(x), p(P),
                                                  ctypes.byref(fb), work.ptr))
    if which != "y":
        calls.append(lambda: lib.crane_hkf_predict(ctypes.byref(s), p(u), p(x), p(P),
                                                   work.ptr))
    for call in calls:
        assert call() == cbackend.HKF_BAD_INPUT
        np.testing.assert_array_equal(x, x0)
        np.testing.assert_array_equal(P, P0)
        assert np.all(xpost == 123.0)


def test_hkf_not_pd_prior_and_python_errors(lib):
    params = Params()
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    c = cbackend.CHKF(params, x0, lib=LIBPATH[0])
    c.P = np.diag([1e-2, 1e-2, -1e-3, 1e-2, 1e-2, 1e-2])  # indefinite prior
    x_before = c.x_hat
    with pytest.raises(FilterError, match="not positive definite") as info:
        c.update([0.0, 1.0, 0.0], 5)
    assert info.value.step == 5 and c.status == cbackend.HKF_NOT_PD
    np.testing.assert_array_equal(c.x_hat, x_before)
    with pytest.raises(ValueError, match="y must be finite"):
        c.update([np.nan, 1.0, 0.0], 0)
    with pytest.raises(ValueError, match="u must have shape"):
        c.predict([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="on_failure"):
        cbackend.CHKF(params, x0, on_failure="ignore", lib=LIBPATH[0])


@pytest.mark.parametrize("cls", [cbackend.CHKF, cbackend.CDisturbanceFilter])
def test_c_filter_unchecked_inputs_match_checked_and_refusals_name_the_input(cls):
    """A float64 ndarray y / u and an int k go to the C step unchecked in Python (the C
    step checks them): the same numbers, bit for bit, as inputs the wrapper checks first
    (lists, np.int64 k); a refused one raises the Python check's error and changes
    nothing."""
    params = Params()
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(SEED)
    fast, checked = (cls(params, x0, lib=LIBPATH[0]) for _ in range(2))
    u = model.holding_input(x0, params) + np.array([0.5, -0.3])
    for k in range(40):
        y = np.array([0.01 * k, 1.0 - 0.005 * k, 0.02]) + 1e-3 * rng.standard_normal(3)
        np.testing.assert_array_equal(fast.update(y, k), checked.update(y.tolist(),
                                                                        np.int64(k)))
        fast.predict(u)
        checked.predict(u.tolist())
        np.testing.assert_array_equal(fast.P, checked.P)
    x_before, P_before = fast.x_hat, fast.P
    refused = [(lambda: fast.update(np.array([np.nan, 1.0, 0.0]), 40), "y must be finite"),
               (lambda: fast.update(np.array([0.0, 2e6, 0.0]), 40), r"y must have \|y_i\|"),
               (lambda: fast.predict(np.array([np.inf, 20.0])), "u must be finite"),
               (lambda: fast.update(np.zeros(4), 40), r"y must have shape \(3,\)"),
               (lambda: fast.update(np.zeros(3), True), "k must be an integer")]
    state = "x_hat" if cls is cbackend.CHKF else "z_hat"
    n = getattr(fast, state).size
    bad = np.zeros(n)
    bad[2] = np.nan
    refused.append((lambda: setattr(fast, state, bad), f"{state} must be finite"))
    for call, message in refused:
        with pytest.raises(ValueError, match=message):
            call()
        np.testing.assert_array_equal(fast.x_hat, x_before)
        np.testing.assert_array_equal(fast.P, P_before)
    # the estimate's setter: a float64 ndarray as it is, anything else through as_vector
    big = np.full(n, np.finfo(float).max)
    with np.errstate(over="ignore"):
        setattr(fast, state, big)  # finite, although its sum overflows
    np.testing.assert_array_equal(getattr(fast, state), big)
    setattr(checked, state, np.arange(n, dtype=float).tolist())
    np.testing.assert_array_equal(getattr(checked, state), np.arange(n))


@pytest.mark.parametrize("scale", [0.3, 1.0, 3.0, 30.0, 300.0])
def test_c_expm_matches_scipy(lib, scale):
    """Taylor 10 + 4 squarings up to ||A Ts||_1 = 2 (hkf.py), more squarings beyond."""
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        A = rng.standard_normal((6, 6))
        A *= scale / np.abs(A).sum(axis=0).max()  # ||A Ts||_1 = scale with Ts = 1
        status, Ad, sq = cbackend.c_expm(A, 1.0, lib=LIBPATH[0])
        assert status == cbackend.HKF_OK
        ref = sla.expm(A)
        assert rel_err(Ad, ref) < 1e-12 * max(1.0, scale)
        assert sq == (4 if scale <= 2 else 4 + int(np.ceil(np.log2(scale / 2))))


def test_example_with_filter_under_valgrind(tmp_path):
    """examples/closed_loop.c --filter: the loop on crane_hkf's estimate from noisy
    measurements, memory-checked; the cart settles at its setpoint within the noise."""
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed: memory check of the C example skipped")
    exe = tmp_path / "closed_loop"
    proc = subprocess.run(["gcc", *STRICT, *MEMCHECK_CFLAGS, "-O1", "-g", f"-I{ROOT / 'csrc'}",
                           f"-I{GEN}", str(ROOT / "examples" / "closed_loop.c"), *map(str, SRCS),
                           "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run(["valgrind", "--error-exitcode=1", "--leak-check=full", "-q",
                          str(exe), "--filter"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "ok 1000" in run.stdout and "filter fallbacks 0" in run.stdout
    lines = [ln for ln in run.stdout.splitlines() if not ln.startswith("#")]
    final = np.array(lines[-1].split(), dtype=float)
    assert abs(final[1] - 0.5) < 5e-3 and abs(final[3] - 1.0) < 5e-3
    rmse_line = next(ln for ln in run.stdout.splitlines() if "estimation RMSE" in ln)
    rmse = np.array(rmse_line.split(":")[1].split(), dtype=float)
    # positions measured with 1e-3 noise: the estimate is better than the raw measurement
    assert np.all(rmse[[0, 2, 4]] < 1e-3) and np.all(rmse[[1, 3, 5]] < 0.05)


def test_hkf_diverged_propagation_raises_like_python(lib):
    """A finite estimate whose RK4 propagation overflows: C returns DIVERGED and leaves
    x_hat, P untouched; CHKF raises FilterError like hkf.py."""
    params = Params()
    x_big = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 1e155])  # thetadot^2 overflows
    u = model.holding_input(np.zeros(6), params)
    fp = HInfKalmanFilter(params, x_big)
    with pytest.raises(FilterError, match="not finite"):
        fp.predict(u)
    fc = cbackend.CHKF(params, x_big, lib=LIBPATH[0])
    P_before = fc.P
    with pytest.raises(FilterError, match="not finite"):
        fc.predict(u)
    assert fc.status == cbackend.HKF_DIVERGED
    np.testing.assert_array_equal(fc.x_hat, x_big)
    np.testing.assert_array_equal(fc.P, P_before)


# -- the whole closed loop in C (csrc/crane_sim.c, cbackend.run_loop_c) ---------------
@pytest.mark.parametrize("name,source,cart", [("s1_right", "true", 1.0),
                                              ("s8_swing_and_move", "estimate", 1.0),
                                              ("s2_up", "estimate", 1.3)])
def test_c_loop_equals_python_loop_with_c_step(lib, name, source, cart):
    """run_loop_c (plant, filter, controller all in C) against loop.run_loop driving the
    C step from Python with the Python filter and the CasADi plant: the same closed loop
    by independent plumbing (and a plant 30 % heavier than the model in one case)."""
    from crane_ctrl.loop import LoopConfig, run_loop
    scen = scenarios.get([name])[0]
    params = Params()
    plant = Params(M=cart * params.M)
    ref = Setpoint(*scen.target, params)
    cfg = LoopConfig(duration=3.0, state_source=source, offset_free=False)
    rc = cbackend.run_loop_c(ref, scen.x0(), params=params, plant_params=plant, config=cfg,
                             seed=SEED, lib=LIBPATH[0])
    rp = run_loop(ref, scen.x0(), params=params, plant_params=plant, config=cfg, seed=SEED,
                  controller=cbackend.CHinfController(params, Tuning(), lib=LIBPATH[0]))
    for field in ("x", "x_hat", "u", "K_norm", "x_d", "u_ff"):
        a, b = getattr(rc, field), getattr(rp, field)
        scale = max(np.abs(b).max(), 1.0)
        assert np.abs(a - b).max() <= REL_TOL * scale, field
    np.testing.assert_allclose(rc.x_final, rp.x_final, rtol=0, atol=REL_TOL)
    assert rc.solver_stats["newton"] == cfg.n_samples and rc.riccati_failures == []


def test_c_loop_budget_exhausted_is_counted_and_solved_cold(lib):
    """max_iter = 3 is below what s1_right's first samples need: the C loop flags and
    counts each CRANE_BUDGET_EXHAUSTED sample and solves it by the (bounded) cold start,
    so the run equals the one with the default cap, where every sample converges."""
    from crane_ctrl.loop import LoopConfig
    scen = scenarios.get(["s1_right"])[0]
    params = Params()
    ref = Setpoint(*scen.target, params)
    runs = {}
    for cap in (3, 8):
        cfg = LoopConfig(duration=3.0, state_source="true", offset_free=False, max_iter=cap)
        runs[cap] = cbackend.run_loop_c(ref, scen.x0(), params=params, config=cfg,
                                        lib=LIBPATH[0])
    capped, full = runs[3], runs[8]
    assert full.solver_stats["fallback"] == 0 and "budget_exhausted" not in full.solver_stats
    assert capped.solver_stats["budget_exhausted"] >= 3  # 6 measured
    assert capped.solver_stats["fallback"] == capped.solver_stats["budget_exhausted"]
    assert capped.riccati_failures == []
    assert np.abs(capped.u - full.u).max() <= REL_TOL * np.abs(full.u).max()


def test_c_loop_errors(lib):
    from crane_ctrl.loop import LoopConfig
    params = Params()
    ref = Setpoint(0.5, 1.0, params)
    x0 = np.array([0.0, 0, 1.0, 0, 0, 0])
    # the default config (offset_free=True) runs now: the 8-state filter in C
    r = cbackend.run_loop_c(ref, x0, params=params, config=LoopConfig(duration=0.1),
                            lib=LIBPATH[0])
    assert r.settings["offset_free"] is True and r.extra["d_hat"].shape == (10, 2)
    with pytest.raises(ValueError, match="disturbance_settings"):
        cbackend.run_loop_c(ref, x0, params=params, config=LoopConfig(duration=0.1),
                            disturbance_settings=FilterSettings(), lib=LIBPATH[0])
    with pytest.raises(ValueError, match="warm_start"):
        cbackend.run_loop_c(ref, x0, params=params,
                            config=LoopConfig(duration=0.1, warm_start=False), lib=LIBPATH[0])
    cfg = LoopConfig(duration=0.1, offset_free=False, state_source="true", rho_fallback=[])
    with pytest.raises(RiccatiError, match="k=0"):  # rho far below min_rho: no solution
        cbackend.run_loop_c(ref, x0, params=params, tuning=Tuning(rho=0.05), config=cfg,
                            lib=LIBPATH[0])
    with pytest.raises(ValueError, match="x0"):
        cbackend.run_loop_c(ref, [np.nan, 0, 1, 0, 0, 0], params=params, config=cfg,
                            lib=LIBPATH[0])
    # the C entry point itself rejects n < 1 and a non-positive plant mass
    c = cbackend.SimConfig_C()
    c.p_model[:] = c.p_plant[:] = params.vector().tolist()
    c.Ts, c.substeps, c.n, c.use_filter, c.hold = 0.01, 10, 0, 0, 0
    tun = cbackend.make_tuning(Tuning())
    buf = np.zeros(64)
    flags = np.zeros(4, dtype=np.intc)
    n_done = ctypes.c_int(-1)
    work = np.zeros(int(lib.crane_sim_work_size()) // 8 + 1)
    p = cbackend._ptr

    def call():
        return lib.crane_sim_run(ctypes.byref(c), ctypes.byref(tun), None, None, p(x0),
                                 p(buf), p(buf), None, None, p(buf), p(buf), p(buf), p(buf),
                                 p(flags), p(buf), ctypes.byref(n_done), p(work))
    assert call() == cbackend.SIM_BAD_INPUT and n_done.value == 0
    c.n, c.p_plant[0] = 1, -1.0
    assert call() == cbackend.SIM_BAD_INPUT
    c.p_plant[0], c.mass_estimate = params.M, 2  # a mass estimate needs the offset-free loop
    assert call() == cbackend.SIM_BAD_INPUT
    c.mass_estimate = 0
    assert call() == cbackend.SIM_OK  # the same call without it runs
    # the offset-free entry point rejects a missing filter, prior or D_hat
    c.n, c.p_plant[0] = 1, params.M
    ds = cbackend.make_disturbance_settings(params.vector(), FilterSettings(),
                                            DisturbanceSettings(), 0.01, "raise")
    P0 = cbackend.disturbance_prior(FilterSettings(), DisturbanceSettings())

    def call_of(filt, P0p, dh):
        return lib.crane_sim_run_offset_free(
            ctypes.byref(c), ctypes.byref(tun), filt, P0p, p(x0), p(buf), p(buf), None, None,
            p(buf), p(buf), p(buf), p(buf), dh, p(flags), p(buf), ctypes.byref(n_done),
            p(work))
    assert call_of(None, p(P0), p(buf)) == cbackend.SIM_BAD_INPUT
    assert call_of(ctypes.byref(ds), None, p(buf)) == cbackend.SIM_BAD_INPUT
    assert call_of(ctypes.byref(ds), p(P0), None) == cbackend.SIM_BAD_INPUT
    c.use_filter = 1  # noisy measurements need the noise array
    assert call_of(ctypes.byref(ds), p(P0), p(buf)) == cbackend.SIM_BAD_INPUT
    c.use_filter = 0
    assert call_of(ctypes.byref(ds), p(P0), p(buf)) == cbackend.SIM_OK and n_done.value == 1


# -- the offset-free (disturbance-augmented, 8-state) filter (csrc/crane_dhkf.c) -------
DIST_TOL = 1e-12  # C vs offsetfree.DisturbanceFilter, per sample, relative


def noisy_offset_free_loop(dist, n=1000, seed=SEED, cart=1.3):
    """Closed loop u = C step(x_hat, u_ff - d_hat) on the Python DisturbanceFilter's
    estimate from noisy measurements, on a plant with ``cart`` x the model's cart mass
    (s1_right); returns y, u and the Python filter's corrected / predicted z and P."""
    params = Params()
    settings = FilterSettings()
    scenario = scenarios.get(["s1_right"])[0]
    rng = np.random.default_rng(seed)
    x = scenario.x0()
    x0_hat = x.copy()
    x0_hat[[1, 3, 5]] = 0.0
    filt = DisturbanceFilter(params, x0_hat, settings=settings, dist=dist)
    ctrl = cbackend.CHinfController(params, Tuning(), lib=LIBPATH[0])
    plant = Plant(Params(M=cart * params.M), Ts=0.01, substeps=10)
    ref = Setpoint(*scenario.target, params)
    u_prev = model.holding_input(x, params)
    rec = {key: [] for key in ("y", "u", "z_post", "P_post", "z_pred", "P_pred")}
    for k in range(n):
        y = measure(x, rng, settings.meas_noise_std)
        x_hat = filt.update(y, k)
        rec["z_post"].append(filt.z_hat.copy())
        rec["P_post"].append(filt.P.copy())
        x_d, u_ff = ref.at(0.01 * k)
        u = ctrl.step(x_hat, u_prev, x_d, u_ff - filt.d_hat, k, 0.01 * k)
        x = plant.step(x, u)
        filt.predict(u)
        rec["z_pred"].append(filt.z_hat.copy())
        rec["P_pred"].append(filt.P.copy())
        rec["y"].append(y)
        rec["u"].append(u)
        u_prev = u
    return {key: np.array(v) for key, v in rec.items()}, x0_hat, filt


@pytest.mark.parametrize("dist", [DisturbanceSettings(),
                                  DisturbanceSettings(q_d=(1.0, 3.0), P0_d=(0.5, 10.0),
                                                      q_x_rest=None)],
                         ids=["scheduled", "constant_q"])
def test_c_disturbance_filter_equals_python_along_noisy_closed_loop(lib, dist):
    rec, x0_hat, py = noisy_offset_free_loop(dist)
    c = cbackend.CDisturbanceFilter(Params(), x0_hat, dist=dist, lib=LIBPATH[0])
    assert c.P.shape == (8, 8)
    np.testing.assert_array_equal(c.z_hat, np.r_[x0_hat, 0.0, 0.0])
    out = {key: [] for key in ("z_post", "P_post", "z_pred", "P_pred")}
    for k, (y, u) in enumerate(zip(rec["y"], rec["u"])):
        x_hat = c.update(y, k)
        np.testing.assert_array_equal(x_hat, c.z_hat[:6])
        out["z_post"].append(c.z_hat)
        out["P_post"].append(c.P)
        c.predict(u)
        out["z_pred"].append(c.z_hat)
        out["P_pred"].append(c.P)
    for key, val in out.items():
        err = rel_rows(np.array(val), rec[key])
        assert err.max() < DIST_TOL, f"{key}: max relative difference {err.max():.3g} " \
                                     f"at k={err.argmax()}"
    np.testing.assert_array_equal(c.d_hat, c.z_hat[6:])
    np.testing.assert_array_equal(c.x_hat, c.z_hat[:6])
    assert c.fallback_steps == py.fallback_steps == []
    # exercised: the cart moved, d_y converged towards -dM g = -3 N (30 % heavier cart)
    z = rec["z_post"]
    assert np.ptp(z[:, 0]) > 0.4 and abs(z[-1, 7] + 0.3 * Params().M * Params().g) < 0.5
    if dist.q_x_rest is not None:  # the motion schedule went through rest and full motion
        s = np.minimum(1.0, (z[:, 1] / dist.motion_speed) ** 2
                       + (z[:, 5] / dist.motion_rate) ** 2)
        assert s.min() < 0.05 and s.max() == 1.0


@pytest.mark.parametrize("theta_bar, p_vel", [(3000.0, 1e-4), (900.0, 1e-5)])
def test_c_disturbance_filter_condition_and_hold_like_python(lib, theta_bar, p_vel):
    """theta_bar too large: the C and the Python augmented filter raise the same
    FilterError at the same step; under "hold" both fall back at the same steps."""
    settings = FilterSettings(theta_bar=theta_bar, P0=np.diag([1e-6, p_vel] * 3))
    params = Params()
    rng = np.random.default_rng(SEED)
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    u = model.holding_input(x0, params)
    ys = x0[[0, 2, 4]] + 1e-3 * rng.standard_normal((300, 3))
    errors = []
    for cls in (DisturbanceFilter, cbackend.CDisturbanceFilter):
        kw = {"lib": LIBPATH[0]} if cls is cbackend.CDisturbanceFilter else {}
        f = cls(params, x0, settings=settings, **kw)
        with pytest.raises(FilterError) as info:
            for k, y in enumerate(ys):
                f.update(y, k)
                f.predict(u)
        errors.append(info.value)
    py, c = errors
    assert py.step == c.step and py.theta_bar == c.theta_bar == theta_bar
    assert str(c).startswith(str(py))  # the C message adds "[C status: ...]"
    z_before = f.z_hat
    with pytest.raises(FilterError):
        f.update(ys[0], c.step)  # nothing was written by the failed step
    np.testing.assert_array_equal(f.z_hat, z_before)
    fp = DisturbanceFilter(params, x0, settings=settings, on_failure="hold")
    fc = cbackend.CDisturbanceFilter(params, x0, settings=settings, on_failure="hold",
                                     lib=LIBPATH[0])
    for k, y in enumerate(ys):
        a, b = fp.update(y, k), fc.update(y, k)
        if k < 30:  # later S gets near-singular on accepted steps (see the 6-state test)
            assert rel_err(b, a) < REL_TOL and rel_err(fc.P, fp.P) < REL_TOL
        fp.predict(u)
        fc.predict(u)
    assert fp.fallback_steps == fc.fallback_steps and len(fc.fallback_steps) > 0
    assert fc.fallback_steps[0] == c.step


def test_c_disturbance_filter_not_pd_diverged_and_python_errors(lib):
    params = Params()
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    P_bad = np.diag([1e-2] * 6 + [-1e-3, 1.0])  # indefinite: the d_x variance < 0
    py = DisturbanceFilter(params, x0)
    c = cbackend.CDisturbanceFilter(params, x0, lib=LIBPATH[0])
    py.P, c.P = P_bad.copy(), P_bad.copy()
    errs = []
    for f in (py, c):
        with pytest.raises(FilterError, match="not positive definite") as info:
            f.update([0.0, 1.0, 0.0], 5)
        errs.append(info.value)
    assert errs[0].step == errs[1].step == 5 and c.status == cbackend.HKF_NOT_PD
    assert str(errs[1]).startswith(str(errs[0]))
    np.testing.assert_array_equal(c.z_hat, np.r_[x0, 0, 0])
    np.testing.assert_array_equal(c.P, P_bad)
    # a finite estimate whose propagation overflows (thetadot^2): both raise, C untouched
    x_big = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 1e155])
    u = model.holding_input(np.zeros(6), params)
    for f in (DisturbanceFilter(params, x_big),
              cbackend.CDisturbanceFilter(params, x_big, lib=LIBPATH[0])):
        P_before = f.P.copy()
        with pytest.raises(FilterError, match="not finite"):
            f.predict(u)
    assert f.status == cbackend.HKF_DIVERGED
    np.testing.assert_array_equal(f.z_hat, np.r_[x_big, 0, 0])
    np.testing.assert_array_equal(f.P, P_before)
    for f in (py, c):
        with pytest.raises(ValueError, match="y must be finite"):
            f.update([np.nan, 1.0, 0.0], 0)
        with pytest.raises(ValueError, match="u must have shape"):
            f.predict([1.0, 2.0, 3.0])
    for kw in ({"on_failure": "ignore"}, {"dist": FilterSettings()}, {"Ts": -1.0}):
        with pytest.raises(ValueError):
            DisturbanceFilter(params, x0, **kw)
        with pytest.raises(ValueError):
            cbackend.CDisturbanceFilter(params, x0, lib=LIBPATH[0], **kw)


@pytest.mark.parametrize("which", ["y", "u", "z", "P", "q", "q_x_rest", "motion_speed",
                                   "q_zero", "Ts"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_dhkf_bad_input_outputs_untouched(lib, which, bad):
    params = Params()
    s = cbackend.make_disturbance_settings(params.vector(), FilterSettings(),
                                           DisturbanceSettings(), 0.01, "raise")
    y = np.array([0.01, 1.0, 0.0])
    u = np.array([0.0, 20.0])
    z = np.array([0.0, 0.1, 1.0, 0.0, 0.0, 0.2, 0.01, -0.5])
    P = cbackend.disturbance_prior(FilterSettings(), DisturbanceSettings())
    if which == "y":
        y[1] = bad
    elif which == "u":
        u[0] = bad
    elif which == "z":
        z[7] = bad
    elif which == "P":
        P[6, 7] = bad
    elif which == "q":
        s.q[1] = bad
    elif which == "q_x_rest":
        s.q_x_rest = bad
    elif which == "motion_speed":
        s.motion_speed = bad
    elif which == "q_zero":
        s.q[0] = 0.0
    else:
        s.base.Ts = bad
    z0, P0 = z.copy(), P.copy()
    fb = ctypes.c_int(7)
    work = cbackend.Workspace(lib.crane_dhkf_work_size())
    p = cbackend._ptr
    calls = []
    if which != "u":
        calls.append(lambda: lib.crane_dhkf_update(ctypes.byref(s), p(y), p(z), p(P),
                                                   ctypes.byref(fb), work.ptr))
    if which != "y":
        calls.append(lambda: lib.crane_dhkf_predict(ctypes.byref(s), p(u), p(z), p(P),
                                                    work.ptr))
    for call in calls:
        assert call() == cbackend.HKF_BAD_INPUT
        np.testing.assert_array_equal(z, z0)
        np.testing.assert_array_equal(P, P0)
    if which != "u":
        assert fb.value == 0


@pytest.mark.parametrize("scale", [0.3, 1.0, 1.9, 3.0, 30.0, 300.0])
def test_c_expm8_matches_scipy(lib, scale):
    """Augmented [[A, B], [0, 0]]: Taylor 10 + 4 squarings up to ||A Ts||_1 = 2, more
    squarings beyond (where the Python filter calls SciPy)."""
    rng = np.random.default_rng(SEED)
    for _ in range(20):
        Aa = np.zeros((8, 8))
        Aa[:6] = rng.standard_normal((6, 8))
        Aa *= scale / np.abs(Aa).sum(axis=0).max()  # ||A Ts||_1 = scale with Ts = 1
        status, Ad, sq = cbackend.c_expm8(Aa, 1.0, lib=LIBPATH[0])
        assert status == cbackend.HKF_OK
        assert rel_err(Ad, sla.expm(Aa)) < 1e-12 * max(1.0, scale)
        assert sq == (4 if scale <= 2 else 4 + int(np.ceil(np.log2(scale / 2))))


def test_c_expm8_equals_python_in_graph_expm(lib):
    """In the Taylor range the C exponential is the Python filter's polynomial."""
    prop = offsetfree._propagator(10)
    z = np.array([0.1, 0.3, 1.0, -0.2, 0.1, 0.4, 0.05, -2.0])
    for Ts in (0.005, 0.01, 0.04):
        _, Ad_py, A_py, norm1 = prop(z, [0.5, 19.0], Params().vector(), Ts)
        assert float(norm1) <= 2.0
        status, Ad, sq = cbackend.c_expm8(np.asarray(A_py), Ts, lib=LIBPATH[0])
        assert status == cbackend.HKF_OK and sq == 4
        assert rel_err(Ad, np.asarray(Ad_py)) < 1e-14


@pytest.mark.parametrize("name,source", [("s2_up", "estimate"), ("s1_right", "true"),
                                         ("s8_swing_and_move", "estimate")])
def test_c_offset_free_loop_equals_python_loop_with_c_step(lib, name, source):
    """run_loop_c(offset_free=True): plant, 8-state filter and controller all in C,
    against loop.run_loop with the Python DisturbanceFilter and the C step, on a plant
    with a 30 % heavier cart (a weight error the filter must estimate)."""
    from crane_ctrl.loop import LoopConfig, run_loop
    scen = scenarios.get([name])[0]
    params = Params()
    plant = Params(M=1.3 * params.M)
    ref = Setpoint(*scen.target, params)
    cfg = LoopConfig(duration=3.0, state_source=source, offset_free=True)
    rc = cbackend.run_loop_c(ref, scen.x0(), params=params, plant_params=plant, config=cfg,
                             seed=SEED, lib=LIBPATH[0])
    rp = run_loop(ref, scen.x0(), params=params, plant_params=plant, config=cfg, seed=SEED,
                  controller=cbackend.CHinfController(params, Tuning(), lib=LIBPATH[0]))
    for field in ("x", "x_hat", "u", "K_norm", "x_d", "u_ff"):
        a, b = getattr(rc, field), getattr(rp, field)
        scale = max(np.abs(b).max(), 1.0)
        assert np.abs(a - b).max() <= REL_TOL * scale, field
    dc, dp = rc.extra["d_hat"], rp.extra["d_hat"]
    assert dc.shape == dp.shape == (cfg.n_samples, 2)
    assert np.abs(dc - dp).max() <= REL_TOL * max(np.abs(dp).max(), 1.0)
    np.testing.assert_allclose(rc.x_final, rp.x_final, rtol=0, atol=REL_TOL)
    assert rc.solver_stats["newton"] == cfg.n_samples and rc.riccati_failures == []
    assert rc.filter_fallbacks == rp.filter_fallbacks
    assert rc.settings["offset_free"] is True and rc.settings["state_source"] == source
    if source == "true":
        np.testing.assert_array_equal(rc.x_hat, rc.x)
    # the disturbance estimate moved to the weight error (-dM g = -3 N) within 3 s
    assert abs(dp[-1, 1] + 0.3 * params.M * params.g) < 0.5


@pytest.mark.parametrize("which,plant_kw,source", [("payload", {"m": 0.5}, "estimate"),
                                                   ("cart", {"M": 1.6}, "true")])
def test_c_loop_mass_estimate_equals_python_loop(lib, which, plant_kw, source):
    """LoopConfig.mass_estimate in the C loop (crane_sim_config.mass_estimate) against
    run_loop with the C step: the same model p every sample, the same trajectory."""
    from crane_ctrl.loop import LoopConfig, run_loop
    scen = scenarios.get(["s5_long_left"])[0]
    params = Params()
    plant = params.replace(**{k: v * getattr(params, k) for k, v in plant_kw.items()})
    ref = Setpoint(*scen.target, params)
    cfg = LoopConfig(duration=3.0, state_source=source, riccati_policy="hold",
                     mass_estimate=which)
    rc = cbackend.run_loop_c(ref, scen.x0(), params=params, plant_params=plant, config=cfg,
                             seed=SEED, lib=LIBPATH[0])
    rp = run_loop(ref, scen.x0(), params=params, plant_params=plant, config=cfg, seed=SEED,
                  controller=cbackend.CHinfController(params, Tuning(), policy="hold",
                                                      lib=LIBPATH[0]))
    for field in ("x", "u", "K_norm"):
        a, b = getattr(rc, field), getattr(rp, field)
        assert np.abs(a - b).max() <= REL_TOL * max(np.abs(b).max(), 1.0), field
    assert np.abs(rc.extra["p_hat"] - rp.extra["p_hat"]).max() <= REL_TOL
    i = 0 if which == "cart" else 1
    assert rc.extra["p_hat"][-1, i] != params.vector()[i]  # the estimate really moved
    assert rc.settings["mass_estimate"] == which


# -- the C interface, checked against the compiler (csrc/crane_abi.c) -------------------

def test_ctypes_structs_match_the_c_layout():
    """Every ctypes mirror has the C struct's size, field names (in order) and offsets."""
    lib = cbackend.load_library()
    assert cbackend.layout_differences(lib) == []
    assert set(cbackend.STRUCTS) == {"crane_hinf_tuning", "crane_hinf_info", "crane_hinf_block",
                                     "crane_hkf_settings", "crane_dhkf_settings",
                                     "crane_sim_config", "crane_cable_limits"}
    assert lib.crane_abi_sizeof(b"no_such_struct") == 0
    assert lib.crane_abi_offsetof(b"crane_sim_config", b"no_such_field") == -1


def test_a_drifted_mirror_is_caught(monkeypatch):
    """A mirror with two fields swapped (same size) is reported by name and refused."""
    class Swapped(ctypes.Structure):
        _fields_ = [("Q", ctypes.c_double * 36), ("L", ctypes.c_double * 36),
                    ("rho", ctypes.c_double), ("r", ctypes.c_double), ("tol", ctypes.c_double),
                    ("nL", ctypes.c_int), ("max_iter", ctypes.c_int)]

    lib = cbackend.load_library()
    monkeypatch.setitem(cbackend.STRUCTS, "crane_hinf_tuning", Swapped)
    diff = cbackend.layout_differences(lib)
    assert any("offsetof(crane_hinf_tuning, rho)" in d for d in diff)
    with pytest.raises(cbackend.CBackendError, match="crane_hinf_tuning"):
        cbackend.check_layout(lib)


def test_status_names_come_from_c():
    lib = cbackend.load_library()
    named = {cbackend.CRANE_OK: "ok", cbackend.CRANE_NOT_CONVERGED: "not converged",
             cbackend.CRANE_NO_SOLUTION: "no solution", cbackend.CRANE_BAD_INPUT: "bad input",
             cbackend.CRANE_BUDGET_EXHAUSTED: "budget exhausted"}
    assert {c: cbackend.status_name(lib, c) for c in named} == named
    hkf = {cbackend.HKF_OK: "ok", cbackend.HKF_FILTER_CONDITION: "filter condition",
           cbackend.HKF_NOT_PD: "covariance not positive definite",
           cbackend.HKF_BAD_INPUT: "bad input", cbackend.HKF_DIVERGED: "diverged"}
    assert {c: cbackend.status_name(lib, c, "hkf") for c in hkf} == hkf
    sim = {cbackend.SIM_OK: "ok", cbackend.SIM_CONTROL_FAILED: "control failed",
           cbackend.SIM_FILTER_FAILED: "filter failed", cbackend.SIM_DIVERGED: "diverged",
           cbackend.SIM_BAD_INPUT: "bad input",
           cbackend.SIM_TENSION_SINGULAR: "tension map singular"}
    assert {c: cbackend.status_name(lib, c, "sim") for c in sim} == sim


def test_failed_check_names_come_from_c():
    """crane_check_name names crane_hinf_info.failed_check (the codes documented in
    crane_hinf.h); the checks hinf.judge also makes carry its names."""
    lib = cbackend.load_library()
    names = [cbackend.check_name(lib, c) for c in range(8)]
    assert names == ["none", "not finite", "P not positive definite",
                     "backward error too large", "A - S P not Hurwitz",
                     "singular Lyapunov system", "iteration cap", "bad input"]
    assert cbackend.check_name(lib, 8) == cbackend.check_name(lib, -1) == "unknown check"
    judge = hinf.judge(np.zeros((6, 6)), np.eye(6), np.eye(6), -np.eye(6))
    assert judge is not None and judge[0] == names[2]
    # through the wrapper: a refusal below the feasibility bound names its check
    A, B = model.linearize(np.array([0.0, 0, 1.0, 0, 0, 0]), np.array([0.0, 20.0]), Params())
    status, P, _, info = cbackend.CRiccati(Tuning(rho=0.1)).cold(A, B)
    assert status != cbackend.CRANE_OK and P is None and info["failed_check"] in names[1:]


def test_c_loop_takes_the_mass_clip_from_python(params, monkeypatch):
    """crane_sim_config.mass_range is offsetfree.MASS_ESTIMATE_RANGE, passed in: a narrower
    range given from Python clips the C loop's mass estimate there (no C copy of 0.2 / 5)."""
    from crane_ctrl.settings import LoopConfig
    sc = scenarios.get(["s2_up"])[0]
    ref = Setpoint(*sc.target, params)
    cfg = LoopConfig(duration=1.0, mass_estimate="payload", state_source="true")
    heavy = params.replace(m=3.0)
    free = cbackend.run_loop_c(ref, sc.x0(), params=params, plant_params=heavy, config=cfg)
    monkeypatch.setattr(cbackend, "MASS_ESTIMATE_RANGE", (0.5, 1.2))
    clipped = cbackend.run_loop_c(ref, sc.x0(), params=params, plant_params=heavy, config=cfg)
    assert free.extra["p_hat"][:, 1].max() > 1.2 * params.m  # the estimate moves past 1.2
    # the C loop's model (its u) follows the clipped mass: different runs
    assert not np.array_equal(free.u, clipped.u)


def test_unwritable_build_folder_is_one_line(tmp_path):
    """A cache folder that cannot be created (here: under a file) is one line naming it,
    for the library and the extension alike."""
    from crane_ctrl import cbuild

    blocker = tmp_path / "file"
    blocker.write_text("")
    for build, what in ((cbuild.build_library, "the C library"),
                        (cbuild.build_extension, "the _pystep extension")):
        with pytest.raises(CBackendError, match=f"cannot create the folder of {what} "
                                                f".*file/sub: .*CRANE_HINF_CACHE_DIR"):
            build(blocker / "sub")


def test_the_c_loops_flags_are_the_headers():
    """cbackend's SIM_FLAG_* and SIM_RHO_RUNG_SHIFT, which decode the C loop's per-sample
    flags, equal the #defines of csrc/crane_sim.h (every one of them, none extra)."""
    import re

    header = (ROOT / "csrc" / "crane_sim.h").read_text()
    defined = {name: int(value) for name, value in
               re.findall(r"#define CRANE_(SIM_FLAG_\w+|SIM_RHO_RUNG_SHIFT)\s+(\d+)", header)}
    ours = {name: getattr(cbackend, name) for name in dir(cbackend)
            if name.startswith("SIM_FLAG_") or name == "SIM_RHO_RUNG_SHIFT"}
    assert len(defined) >= 8 and ours == defined
