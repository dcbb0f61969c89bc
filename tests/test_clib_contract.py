"""The C filter steps' contract (csrc/crane_hkf.h: "Input range", "Work struct")
and the short libFuzzer run of every harness in fuzz/ (issue 18).

- tests/c/filter_contract.c runs the same calls with the work struct zeroed,
  uninitialised on a scribbled stack, 0xFF-filled, NaN-filled and stale, and
  requires identical statuses and output bytes; it also requires BAD_INPUT,
  *fallback = 0 and untouched outputs for out-of-range inputs. It runs natively
  and under valgrind (uninitialised reads are errors).
- Each fuzz harness runs ~3 s from the committed corpus (``make fuzz`` runs them
  for 10 minutes); skipped without clang's libFuzzer.
"""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import MEMCHECK_CFLAGS, under_memcheck

from crane_ctrl import hkf
from crane_ctrl.errors import InputError
from crane_ctrl.model import Params

ROOT = Path(__file__).resolve().parent.parent
HAVE_GCC = shutil.which("gcc") is not None
FUZZ_RUN_SECONDS = 3


def lib_sources():
    """The library's sources as csrc/Makefile lists them (no copy of the list here)."""
    out = subprocess.run(["make", "-s", "--no-print-directory", "-C", str(ROOT / "csrc"),
                          "print-lib-srcs"], capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_y_max_is_the_same_in_python_and_c():
    header = (ROOT / "csrc" / "crane_hkf.h").read_text()
    m = re.search(r"#define CRANE_HKF_Y_MAX (\S+)", header)
    assert m is not None and float(m.group(1)) == hkf.Y_MAX


@pytest.fixture(scope="module")
def contract_exe(tmp_path_factory):
    if not HAVE_GCC:
        pytest.skip("gcc not installed: the C contract program cannot be built")
    exe = tmp_path_factory.mktemp("contract") / "filter_contract"
    srcs = lib_sources()
    incs = sorted({f"-I{Path(s).parent}" for s in srcs})
    proc = subprocess.run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O1",
                           "-g", *MEMCHECK_CFLAGS, *incs,
                           str(ROOT / "tests" / "c" / "filter_contract.c"), *srcs,
                           "-lm", "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


@pytest.mark.needs_cc
def test_filter_work_struct_and_input_range_native(contract_exe):
    run = subprocess.run([str(contract_exe)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    m = re.match(r"ok (\d+) checks, (\d+) hold fallbacks", run.stdout)
    assert m is not None and int(m.group(2)) > 0, run.stdout


@pytest.mark.needs_cc
def test_filter_work_struct_under_valgrind(contract_exe):
    out = under_memcheck(contract_exe)
    assert out.startswith("ok "), out


@pytest.mark.needs_cc
@pytest.mark.parametrize("bad", [1e300, 2 * hkf.Y_MAX, np.nan])
def test_c_filter_wrappers_refuse_out_of_range_y(bad):
    from crane_ctrl import cbackend

    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    for f in (cbackend.CHKF(Params(), x0), cbackend.CDisturbanceFilter(Params(), x0)):
        with pytest.raises(InputError, match="y must"):
            f.update(np.array([0.0, 1.0, bad]), 0)


# ------------------------------------------------------------------ libFuzzer, briefly

def _libfuzzer_works(tmp):
    if shutil.which("clang") is None:
        return "clang not installed (Debian: apt-get install clang)"
    src = tmp / "probe.c"
    src.write_text("#include <stddef.h>\n#include <stdint.h>\n"
                   "int LLVMFuzzerTestOneInput(const uint8_t *d, size_t n)"
                   "{ (void)d; (void)n; return 0; }\n")
    proc = subprocess.run(["clang", "-fsanitize=fuzzer,address,undefined", str(src), "-o",
                           str(tmp / "probe")], capture_output=True, text=True)
    return None if proc.returncode == 0 else f"clang has no libFuzzer: {proc.stderr[-300:]}"


@pytest.fixture(scope="module")
def fuzz_build(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    why = _libfuzzer_works(tmp)
    if why:
        pytest.skip(why)
    # -O0: compiles in a fraction of -O1's time; 3 s of fuzzing needs no speed
    proc = subprocess.run(["make", "-s", "-C", str(ROOT / "fuzz"), "build", f"BUILD={tmp}",
                           "FUZZ_OPT=-O0", "-j2"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return tmp


#: the harnesses of fuzz/Makefile (its HARNESSES line: the one list)
HARNESSES = re.search(r"^HARNESSES := (.+)$", (ROOT / "fuzz" / "Makefile").read_text(),
                      re.M).group(1).split()


@pytest.mark.parametrize("harness", HARNESSES)
def test_fuzz_harness_runs_clean(fuzz_build, harness):
    corpus = ROOT / "fuzz" / "corpus" / harness
    assert any(corpus.iterdir()), f"no seed corpus in {corpus}"
    work = fuzz_build / f"corpus-{harness}"
    work.mkdir(exist_ok=True)
    # started by a forked shell, not by this process: libFuzzer's RSS limit reads
    # getrusage's ru_maxrss, which after fork + exec starts at the forking process's
    # resident size, so a test worker above 1 GB made the harness "out of memory" at its
    # first input (seen once on a restricted-SIMD CI run: rss 1061 MB with 24 MB live);
    # the shell is small
    cmd = [str(fuzz_build / harness), f"-max_total_time={FUZZ_RUN_SECONDS}", "-timeout=10",
           "-rss_limit_mb=1024", f"-artifact_prefix={fuzz_build}/", str(work), str(corpus)]
    run = subprocess.run(["sh", "-c", '"$@" & wait $!', "sh", *cmd], capture_output=True,
                         text=True, timeout=120)
    tail = "\n".join(run.stderr.splitlines()[-30:])
    assert run.returncode == 0, tail
    assert "Done " in run.stderr, tail
