"""The C step's contract (csrc/crane_hinf.h; issue 18 item 4) and its iteration budget
(issue 22 item 2): tests/c/hinf_contract.c natively and under valgrind, the budget
status through the Python wrapper, and the one declaration of ``loop.max_iter``."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import MEMCHECK_CFLAGS, under_memcheck

from crane_ctrl import cbackend, cbuild, hinf, model, settings
from crane_ctrl.errors import RiccatiError
from crane_ctrl.loop import LoopConfig, Tuning
from crane_ctrl.model import Params

ROOT = Path(__file__).resolve().parent.parent
CONTRACT = ROOT / "tests" / "c" / "hinf_contract.c"
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler")


@pytest.fixture(scope="module")
def contract_exe(tmp_path_factory):
    exe = tmp_path_factory.mktemp("contract") / "hinf_contract"
    srcs = [str(s) for s in cbuild.sources() if s.suffix == ".c"]
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    proc = subprocess.run([cbuild.compiler(), *cbuild.flags()["warn"], *MEMCHECK_CFLAGS, "-O1",
                           "-g", *incs,
                           str(CONTRACT), *srcs, "-lm", "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def test_contract_native(contract_exe):
    run = subprocess.run([str(contract_exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "contract ok"


def test_contract_under_valgrind(contract_exe):
    """Garbage-filled stack work structs, every return path: no memcheck error."""
    assert under_memcheck(contract_exe).strip() == "contract ok"


def _header_define(name):
    text = (cbuild.csrc_dir() / "crane_hinf.h").read_text()
    return float(re.search(rf"#define {name} (\S+)", text).group(1))


def test_max_iter_declared_once_and_equal_to_the_c_defaults():
    assert settings.default("loop.max_iter") == LoopConfig().max_iter
    assert LoopConfig().max_iter == _header_define("CRANE_NEWTON_MAX_ITER")
    assert LoopConfig().max_iter == hinf.NEWTON_MAX_ITER
    assert settings.MAX_ITER_LIMIT == _header_define("CRANE_MAX_ITER_LIMIT")


def test_a_budget_the_backend_cannot_apply_is_refused(monkeypatch):
    """A non-default max_iter bounds the C step; fast and reference would ignore it."""
    from crane_ctrl import backends, loop

    for name in ("fast", "reference"):
        with pytest.raises(ValueError, match=f"max_iter = 3 caps the C step only.*{name}"):
            LoopConfig(backend=name, max_iter=3)
    LoopConfig(backend="c", max_iter=3)
    LoopConfig(backend="c-loop", max_iter=3)
    # auto resolves to fast without a C library: refused when the controller is made
    monkeypatch.setattr(backends, "c_library_available", lambda: False)
    with pytest.raises(ValueError, match="backend 'fast'"):
        loop.make_controller(Params(), Tuning(), LoopConfig(max_iter=3))


@pytest.mark.parametrize("bad", [0, 101, 2.5, True, "8"])
def test_loop_config_max_iter_range(bad):
    with pytest.raises(ValueError, match="max_iter must be an integer in 1..100"):
        LoopConfig(max_iter=bad)


def test_budget_exhausted_holds_the_gain_counted():
    """max_iter = 1 at a point the last P is far from: the C step ends on its budget,
    no SciPy solve follows, the policy applies (hold: last K, recorded; raise: error)."""
    lib = cbackend.load_library()
    assert cbackend.status_name(lib, cbackend.CRANE_BUDGET_EXHAUSTED) == "budget exhausted"
    params, tun = Params(), Tuning()
    x0 = np.array([0.0, 0, 1.0, 0, 0, 0])
    u0 = model.holding_input(x0, params)
    x_d = np.array([0.5, 0, 1.0, 0, 0, 0])
    c = cbackend.CHinfController(params, tun, policy="hold", max_iter=1)
    c.step(x0, u0, x_d, u0, 0)  # first sample: SciPy start, then the C step
    K_before = c.K.copy()
    x1 = x0 + np.array([0.05, 0.3, 0.05, -0.2, 0.2, 0.5])  # a jump: P0 is 1e-2 off
    u = c.step(x1, u0, x_d, u0, 1)
    assert c.status == cbackend.CRANE_BUDGET_EXHAUSTED
    assert c.stats.get("budget_exhausted") == 1
    assert c.stats.get("fallback", 0) == 0
    assert len(c.failures) == 1 and "budget exhausted: 1 iterations" in c.failures[0]["message"]
    assert c.failures[0]["c_status"] == "budget exhausted"
    np.testing.assert_array_equal(c.K, K_before)
    np.testing.assert_allclose(u, u0 - K_before @ (x1 - x_d), rtol=1e-14)
    c.policy = "raise"
    with pytest.raises(RiccatiError, match="k=2.*budget exhausted"):
        c.step(x1 + 0.05, u0, x_d, u0, 2)
    # the same point with the default cap converges
    c8 = cbackend.CHinfController(params, tun, policy="raise")
    c8.step(x0, u0, x_d, u0, 0)
    c8.step(x1, u0, x_d, u0, 1)
    assert c8.status == cbackend.CRANE_OK
