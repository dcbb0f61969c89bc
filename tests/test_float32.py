"""The single-precision build of crane_hinf_step and of the two filters crane_hkf and
crane_dhkf (-DCRANE_FLOAT32; issue 22 item 3): it compiles warning-free with -Werror
-Wdouble-promotion, its structs are those its Python mirrors derive, it runs, and it
holds the accuracy documented in docs/c-library.md against the double build on the
same inputs; near the feasibility bound the step refuses (the documented limit)
instead of returning a wrong P."""

import ctypes
import shutil

import numpy as np
import pytest

from benchmarks import float32_binding as fb
from crane_ctrl import bench, cbackend, hinf, model
from crane_ctrl.loop import LoopConfig, Tuning
from crane_ctrl.model import Params

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler")

# docs/c-library.md, "Single precision": measured max 5.3e-4 (P) and 1.7e-4 (u)
# along the 8 scenarios; the test holds the documented bounds
P_REL_BOUND = 2e-3
U_REL_BOUND = 1e-3
# docs/c-library.md, the filters in float: measured along the 8 scenarios max 2.4e-7 m
# (x_R), 3.1e-7 m (y_R), 9.4e-8 rad (theta), 8.4e-6 m/s (a velocity), 4.4e-5 N (d_x),
# 3.6e-4 N (d_y, against a weight of about 50 N) and 1.7e-5 (P relative)
FILTER_BOUNDS = {"position": 2e-6, "angle": 1e-6, "velocity": 1e-4, "d": 3e-3, "P": 2e-4}


@pytest.fixture(scope="module")
def f32():
    from benchmarks import float32
    from crane_ctrl import cbuild
    reason = float32.unsupported(cbuild.compiler())
    if reason is not None:  # CC=clang: tested below that it is refused with this reason
        pytest.skip(reason)
    return float32


def test_a_compiler_without_single_precision_constants_is_refused_by_name(tmp_path):
    """A compiler that refuses -fsingle-precision-constant (a stand-in script here, as
    clang does) gets one clear error naming it and the flag, not a -Werror failure
    deep in the build; gcc is accepted."""
    from benchmarks import float32

    fake = tmp_path / "no-spc-cc"
    fake.write_text("#!/bin/sh\necho \"error: optimization flag "
                    "'-fsingle-precision-constant' is not supported\" >&2\nexit 1\n")
    fake.chmod(0o755)
    reason = float32.unsupported(str(fake))
    assert reason is not None and str(fake) in reason
    assert "-fsingle-precision-constant" in reason and "gcc" in reason
    if shutil.which("gcc"):
        assert float32.unsupported(shutil.which("gcc")) is None


@pytest.fixture(scope="module")
def builds(f32, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("f32")
    # -O1: the build is what is tested here, not the speed (benchmarks/float32.py)
    return tmp, f32.build(tmp, shared=False, opt=["-O1"]), \
        f32.build_double_timing(tmp, opt=["-O1"]), f32.build(tmp, shared=True, opt=["-O1"])


def test_float_step_matches_double_on_the_same_inputs(f32, builds):
    tmp, exe32, exe64, _ = builds
    trace = tmp / "trace.bin"
    names = ["s1_right", "s8_swing_and_move"]
    n = bench.write_step_trace(trace, Params(), Tuning(), names=names,
                               config=LoopConfig(duration=3.0))
    a, _ = f32.replay(exe32, trace, tmp / "a.bin")
    b, _ = f32.replay(exe64, trace, tmp / "b.bin")
    assert a.shape == b.shape == (n, 39)
    assert np.all(b[:, 0] == 0) and np.all(a[:, 0] == 0), "a float step was refused"
    for e in f32.open_loop_errors(a, b, [n // 2, n - n // 2]):
        assert e["P_rel_max"] <= P_REL_BOUND, e
        assert e["u_rel_max"] <= U_REL_BOUND, e
        assert e["P_rel_median"] > 1e-8, e  # really single precision (not double inside)


def test_float_refuses_near_the_bound(f32, builds):
    """Within 1e-3 of the feasibility bound the float step's Hurwitz margin (1e-5
    relative) exceeds the true stability margin: CRANE_NO_SOLUTION, failed check 4;
    at 1.1x the bound it solves to the documented accuracy."""
    lib = ctypes.CDLL(str(builds[3]))
    lib.crane_hinf_work_size.restype = ctypes.c_size_t
    work = np.zeros(lib.crane_hinf_work_size() // 8 + 1)
    params = Params()
    x = np.array([0.1, 0.2, 1.0, 0.1, 0.2, 0.3])
    A, B = model.linearize(x, model.holding_input(x, params), params)
    tun0 = Tuning()
    bound = hinf.min_rho(A, B, tun0.Q, r=tun0.r, L=tun0.L)
    Af = np.asarray(A.reshape(-1, order="F"), np.float32)
    Bf = np.asarray(B.reshape(-1, order="F"), np.float32)
    for factor, expect in ((1.001, 2), (1.1, 0)):
        tun = Tuning(rho=bound * factor)
        t = fb.float_mirror(cbackend.Tuning_C)()
        t.Q[:] = tun.Q.reshape(-1, order="F").tolist()
        t.L[:] = np.eye(6).reshape(-1).tolist()
        t.r, t.rho, t.tol, t.nL, t.max_iter = tun.r, tun.rho, 0.0, 6, 0
        P, K = np.zeros(36, np.float32), np.zeros(12, np.float32)
        info = fb.float_mirror(cbackend.Info_C)()
        st = lib.crane_hinf_cold_start(fb._fptr(Af), fb._fptr(Bf), ctypes.byref(t),
                                       fb._fptr(P), fb._fptr(K), ctypes.byref(info),
                                       fb._fptr(work))
        assert st == expect, (factor, st, info.failed_check)
        if expect == 2:
            assert info.failed_check == 4
        else:
            P_ref = hinf.solve_hinf_are(A, B, tun.Q, r=tun.r, rho=tun.rho, L=tun.L).P
            err = np.abs(P.reshape(6, 6, order="F") - P_ref).max() / np.abs(P_ref).max()
            assert 1e-9 < err <= P_REL_BOUND


def test_float_structs_are_the_derived_mirrors(f32, builds):
    """Every struct of the float build (crane_abi.c compiled in float) has the layout of
    its mirror derived from the double one (c_double -> c_float), and the check does
    fail: the double mirrors, against the float library, differ in size and offsets."""
    lib = fb.load_float_library(builds[3])  # raises CBackendError on a difference
    fb.check_float_layout(lib)
    wrong = cbackend.layout_differences(lib, {n: cbackend.STRUCTS[n] for n in
                                              ("crane_hinf_tuning", "crane_hkf_settings")})
    assert any("sizeof(crane_hinf_tuning)" in d for d in wrong), wrong
    assert any("offsetof(crane_hkf_settings, theta_bar)" in d for d in wrong), wrong
    # the float build has no closed loop: crane_sim_config is unknown to it
    assert lib.crane_abi_sizeof(b"crane_sim_config") == 0
    assert lib.crane_abi_sizeof(b"crane_hkf_settings") == (4 + 36 + 36 + 9 + 2) * 4 + 2 * 4


@pytest.fixture(scope="module")
def double_loop(f32, builds):
    """x and u of s1_right's closed loop (3 s), all double in C (step and filter)."""
    return f32.closed_loop(builds[3], names=["s1_right"], config=LoopConfig(duration=3.0))[0]


@pytest.mark.parametrize("offset_free", [True, False], ids=["crane_dhkf", "crane_hkf"])
def test_float_filters_match_double_on_the_same_inputs(f32, builds, double_loop, offset_free):
    """Both filters in float along the same measurements and inputs as in double stay
    within the documented bounds, never fall back or fail, and are really single
    precision (their P differs from the double one by more than double round-off)."""
    e = f32.filter_replay(builds[3], double_loop["x"], double_loop["u"],
                          offset_free=offset_free)
    assert e["failed"] is None and e["samples"] == len(double_loop["x"]) == 300
    assert e["fallback_f32"] == e["fallback_f64"] == 0
    z = e["z_err_max"]
    assert max(z[0], z[2]) <= FILTER_BOUNDS["position"], z
    assert z[4] <= FILTER_BOUNDS["angle"], z
    assert max(z[1], z[3], z[5]) <= FILTER_BOUNDS["velocity"], z
    if offset_free:
        assert max(z[6], z[7]) <= FILTER_BOUNDS["d"], z
    assert e["P_rel_max"] <= FILTER_BOUNDS["P"], e
    assert e["P_rel_median"] > 1e-9, e  # single precision inside, not double


def test_all_float_closed_loop_tracks_like_double(f32, double_loop):
    """The float step with the float offset-free filter in the loop: the same state
    RMSE as all double to 1e-3 relative (measured 2.7e-5 on s1_right), nothing held."""
    r = double_loop
    assert r["held_f64"] == r["held_f32_step"] == r["held_f32"] == 0
    for name in ("rmse_f32_step", "rmse_f32"):
        rel = np.abs(r[name] - r["rmse_f64"]) / r["rmse_f64"]
        assert rel.max() <= 1e-3, (name, rel)
        assert rel.max() > 0.0, name  # the float runs are runs of their own


def test_filter_timing_program_replays_the_filter(f32, builds, double_loop):
    """benchmarks/filter_timing.c (the Cortex-M4 run's program) on x86-64: in double it
    gives the C filter's z and P as stepped through ctypes on the same trace to 1e-12,
    in float it stays within the bounds above and counts every sample."""
    import subprocess

    from crane_ctrl.hkf import FilterSettings

    tmp = builds[0]
    trace = tmp / "filter_trace.bin"
    assert f32.write_filter_trace(trace, [double_loop]) == 300
    dumps = {}
    for precision in ("double", "float"):
        exe = f32.build_filter_timing(tmp, precision, opt=["-O1"])
        out = subprocess.run([exe, trace, tmp / f"{precision}.bin"], check=True,
                             capture_output=True, text=True).stdout
        assert f32.parse_timing_line(out)["samples"] == 300
        dumps[precision] = f32.read_filter_dump(tmp / f"{precision}.bin")
    settings = FilterSettings()
    y, x0_hat = f32.replay_measurements(double_loop["x"], settings)
    filt = cbackend.CDisturbanceFilter(Params(), x0_hat, settings=settings, on_failure="hold")
    for k, row in enumerate(dumps["double"]):
        filt.update(y[k], k)
        assert row[0] == 0 and row[1] == 0
        np.testing.assert_allclose(row[2:10], filt.z_hat, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(row[10:], filt.P.reshape(-1, order="F"), rtol=1e-12,
                                   atol=1e-15)
        filt.predict(double_loop["u"][k])
    e = f32.filter_dump_errors(dumps["float"], dumps["double"])
    assert e["not_ok"] == 0 and e["P_rel_max"] <= FILTER_BOUNDS["P"]
    assert max(e["z_err_max"][6:]) <= FILTER_BOUNDS["d"]


def test_float_filter_fails_by_name_at_the_edge_of_eq70s_condition(f32, builds, double_loop):
    """Where the float filters fail, and how (docs/c-library.md): Eq 70's condition
    P^-^-1 - theta_bar W + C'R^-1 C > 0 holds at the start for theta_bar < 4 (P0's
    velocity variances are 0.5^2, W = I). At 3.99995 (1.25e-5 from the bound, relative)
    both precisions run s1_right; at 3.999999 (2.5e-7) the float filter's P^-(1) is no
    longer positive definite and it says so, a FilterError naming the step, while double
    still runs;
    beyond the bound both refuse the first sample (not an AttributeError of a double-only
    function the float library lacks)."""
    import dataclasses

    from crane_ctrl.errors import FilterError
    from crane_ctrl.hkf import FilterSettings

    def first_failure(cls, theta, **kw):
        settings = dataclasses.replace(FilterSettings(), theta_bar=theta)
        y, x0_hat = f32.replay_measurements(double_loop["x"], settings)
        filt = cls(Params(), x0_hat, settings=settings, **kw)
        for k in range(len(y)):
            try:
                filt.update(y[k], k)
                filt.predict(double_loop["u"][k])
            except FilterError as exc:
                return k, str(exc)
        return None, None

    lib = builds[3]
    for cls32, cls64 in ((fb.Float32DisturbanceFilter, cbackend.CDisturbanceFilter),
                         (fb.Float32HKF, cbackend.CHKF)):
        assert first_failure(cls32, 3.99995, lib=lib) == (None, None)
        k, msg = first_failure(cls32, 3.999999, lib=lib)
        assert k == 1 and "P^-(1)" in msg and "not positive definite" in msg, msg
        assert first_failure(cls64, 3.999999) == (None, None)
        for cls, kw in ((cls32, {"lib": lib}), (cls64, {})):
            k, msg = first_failure(cls, 5.0, **kw)
            assert k == 0 and "condition failed at step 0" in msg, msg


def test_the_documented_float_run_runs(f32, capsys):
    """docs/c-library.md's snippet (the float controller on a scenario of your own) runs
    as written and prints the state RMSE of a run that tracks."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "c-library.md").read_text()
    code = re.search(r"To see the float controller on a scenario.*?```python\n(.*?)```", text,
                     flags=re.S).group(1)
    exec(compile(code, "docs/c-library.md", "exec"), {})
    rmse = [float(v) for v in re.findall(r"[0-9.]+(?:e-?\d+)?", capsys.readouterr().out)]
    assert len(rmse) == 6 and 0.1 < rmse[0] < 1.0, rmse


@pytest.mark.parametrize("torque_limit", [False, True])
def test_float_cable_projection_is_feasible_and_as_close_as_double(f32, builds, torque_limit):
    """crane_project_input in float (the cable layer on an M4F) on test_tension's draws:
    the same status, the input within 1e-3 N of the double projection's (1e-3 relative
    to max(1, |u|)), its tensions (in double arithmetic) in the band to 1e-4 N, the
    tension projection no farther from the controller's input than double's, and the
    same flags on all but at most 3 of the 300 draws."""
    from test_tension import GEOM, SEED, _c_project

    from crane_ctrl.tension import TensionProjection

    lib32, lib64 = fb.load_float_library(builds[3]), cbackend.load_library()
    proj = TensionProjection(GEOM, margin=0.5, torque_limit=torque_limit)
    lim64 = cbackend.cable_limits(proj)
    lim32 = fb.to_float(lim64)
    lo, hi = proj.lo, proj.hi
    rng = np.random.default_rng(SEED + 2)
    p = Params().vector()
    moved = flags_differ = 0
    for _ in range(300):
        x = np.array([rng.uniform(-1.5, 1.5), rng.normal(scale=1.5), rng.uniform(0.0, 2.6),
                      rng.normal(scale=1.5), rng.uniform(-0.5, 0.5), rng.normal()])
        u = rng.normal(scale=40.0, size=2) + [0.0, 20.0]
        st, v, what = _c_project(lib64, lim64, x, p, u)
        x32, p32 = x.astype(np.float32), p.astype(np.float32)
        v32, what32 = u.astype(np.float32), ctypes.c_int(-1)
        st32 = lib32.crane_project_input(ctypes.byref(lim32), fb._fptr(x32), fb._fptr(p32),
                                         fb._fptr(v32), ctypes.byref(what32))
        assert st32 == st == 0
        v32 = v32.astype(float)
        assert np.abs(v32 - v).max() <= 1e-3 * max(1.0, np.abs(v).max()), (x, u, v, v32)
        m = np.array(lim64.motors).reshape(2, 2)  # rows: motor a, motor b
        E = (m - x[[0, 2]]).T / np.linalg.norm(m - x[[0, 2]], axis=1)  # columns e1, e2
        T = np.linalg.solve(E, v32)  # the float input's tensions, in double
        assert np.all(T >= lo - 1e-4) and np.all(T <= hi + 1e-4), (x, u, T)
        if not torque_limit:  # the tension projection is the nearest feasible input
            assert np.sum((v32 - u) ** 2) <= np.sum((v - u) ** 2) * (1 + 1e-4) + 1e-6
        moved += what != 0
        flags_differ += what32.value != what
    assert moved > 50 and flags_differ <= 3, (moved, flags_differ)
