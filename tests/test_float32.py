"""The single-precision build of crane_hinf_step (-DCRANE_FLOAT32; issue 22 item 3):
it compiles warning-free with -Werror -Wdouble-promotion, runs, and holds the accuracy
documented in docs/c-library.md against the double build on the same inputs; near the
feasibility bound it refuses (the documented limit) instead of returning a wrong P."""

import ctypes
import shutil

import numpy as np
import pytest

from crane_ctrl import bench, hinf, model
from crane_ctrl.loop import LoopConfig, Tuning
from crane_ctrl.model import Params

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler")

# docs/c-library.md, "Single precision": measured max 5.3e-4 (P) and 1.7e-4 (u)
# along the 8 scenarios; the test holds the documented bounds
P_REL_BOUND = 2e-3
U_REL_BOUND = 1e-3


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
        t = f32._TuningF()
        t.Q[:] = tun.Q.reshape(-1, order="F").tolist()
        t.L[:] = np.eye(6).reshape(-1).tolist()
        t.r, t.rho, t.tol, t.nL, t.max_iter = tun.r, tun.rho, 0.0, 6, 0
        P, K, info = np.zeros(36, np.float32), np.zeros(12, np.float32), f32._InfoF()
        st = lib.crane_hinf_cold_start(f32._fptr(Af), f32._fptr(Bf), ctypes.byref(t),
                                       f32._fptr(P), f32._fptr(K), ctypes.byref(info),
                                       f32._fptr(work))
        assert st == expect, (factor, st, info.failed_check)
        if expect == 2:
            assert info.failed_check == 4
        else:
            P_ref = hinf.solve_hinf_are(A, B, tun.Q, r=tun.r, rho=tun.rho, L=tun.L).P
            err = np.abs(P.reshape(6, 6, order="F") - P_ref).max() / np.abs(P_ref).max()
            assert 1e-9 < err <= P_REL_BOUND
