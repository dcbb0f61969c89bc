"""The C warm step's speed-ups (issue 22): the explicit inverse of the Lyapunov
operator, the extrapolated warm start, the tuning cache and the AVX2 clone, each
against an independent truth (tests/c/step_internals.c: a textbook Gauss-Jordan
written there, the plain warm start, a fresh work struct), natively and under
valgrind; and the clone against the baseline build, bit for bit."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from conftest import MEMCHECK_CFLAGS, under_memcheck

ROOT = Path(__file__).resolve().parent.parent
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]
GEN = ROOT / "generated" / "c"
LIB = [ROOT / "csrc" / "crane_hinf.c", ROOT / "csrc" / "crane_hkf.c", GEN / "crane_model.c"]

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


def build(tmp_path, name, sources, *flags):
    exe = tmp_path / name
    proc = subprocess.run(["gcc", *STRICT, "-O2", *flags, f"-I{ROOT / 'csrc'}", f"-I{GEN}",
                           *map(str, sources), "-lm", "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.fixture(scope="module")
def internals(tmp_path_factory):
    # the program includes csrc/crane_hinf.c itself; the generated model is linked
    return build(tmp_path_factory.mktemp("internals"), "step_internals",
                 [ROOT / "tests" / "c" / "step_internals.c", GEN / "crane_model.c"],
                 *MEMCHECK_CFLAGS)


def test_step_internals_native(internals):
    run = subprocess.run([str(internals)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip().endswith("internals ok")
    m = re.search(r"extrapolated on (\d+) of (\d+) steps, iterations ([0-9.]+) vs ([0-9.]+)",
                  run.stdout)
    assert m is not None and int(m.group(1)) > int(m.group(2)) // 2
    assert float(m.group(3)) < float(m.group(4)) - 0.25


def test_step_internals_under_valgrind(internals):
    assert under_memcheck(internals).strip().endswith("internals ok")


def _trajectory(exe, *args):
    run = subprocess.run([str(exe), "--exact", *args], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    # every line but the timings: the trajectory, u, the status counts, the RMSE
    return [ln for ln in run.stdout.splitlines() if " us" not in ln]


def test_avx2_clone_gives_the_baseline_bit_for_bit(tmp_path):
    """examples/closed_loop.c with the warm step's CPU clones (the AVX2 one on a CPU
    that has AVX2) and with -DCRANE_NO_CLONES (the baseline only): the same 17-digit
    trajectory, inputs and estimates, with the true state and with the filter."""
    example = ROOT / "examples" / "closed_loop.c"
    cloned = build(tmp_path, "cloned", [example, *LIB], "-O3", "-funroll-loops")
    baseline = build(tmp_path, "baseline", [example, *LIB], "-O3", "-funroll-loops",
                     "-DCRANE_NO_CLONES")
    for args in ((), ("--filter",)):
        a, b = _trajectory(cloned, *args), _trajectory(baseline, *args)
        assert len(a) > 100 and a == b
