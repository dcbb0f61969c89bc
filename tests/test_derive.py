"""The generated artifacts against the SymPy derivation, the C compiler and a wheel."""

import ctypes
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from crane_ctrl import model
from derive import check_generated
from derive import crosscheck as cc
from derive.codegen import FreeSymbolError, to_casadi
from derive.flatness import flat_maps
from derive.lagrange import derive
from derive.symbols import INPUT, PARAMS, STATE
from tests.conftest import needs_cc, random_params, random_states, restricted_cpu_env

ROOT = Path(__file__).resolve().parent.parent
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]


@pytest.fixture(scope="module")
def fresh_generated(regenerated):
    return regenerated["default"]


def test_restricted_cpu_env_disables_simd():
    """The restricted run really runs another dispatch (else the test below proves nothing)."""
    env = restricted_cpu_env()
    code = ("import numpy._core._multiarray_umath as u; "
            "print(sorted(k for k, on in u.__cpu_features__.items() if on "
            "and k not in u.__cpu_baseline__ and k in u.__cpu_dispatch__))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == "[]"


def test_generated_is_identical_on_an_older_cpu(regenerated):
    """No digit in generated/ depends on the CPU, BLAS or SIMD dispatch."""
    problems = check_generated.compare(regenerated["default"], regenerated["restricted"])
    assert problems == [], "generated/ depends on the machine:\n" + "\n".join(problems)


def sympy_functions():
    d = derive()
    args = [list(STATE), list(INPUT), list(PARAMS)]
    lam = lambda expr: sp.lambdify(args, expr, "numpy")  # noqa: E731
    return {"xdot": lam(d.xdot), "A": lam(d.A), "B": lam(d.B), "M": lam(d.mass_matrix),
            "E": lam(d.energy)}


def test_casadi_functions_equal_sympy(rng):
    ref = sympy_functions()
    for x in random_states(rng, 30):
        p = random_params(rng).vector()
        u = rng.uniform(-30, 30, 2)
        A, B = model.linearize(x, u, p)
        np.testing.assert_allclose(model.xdot(x, u, p), np.ravel(ref["xdot"](x, u, p)),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A, np.array(ref["A"](x, u, p), dtype=float),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(B, np.array(ref["B"](x, u, p), dtype=float),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(model.mass_matrix(x, p),
                                   np.array(ref["M"](x, u, p), dtype=float), rtol=1e-12)
        assert model.energy(x, p) == pytest.approx(float(ref["E"](x, u, p)), rel=1e-12)


def test_flat_maps_equal_sympy(rng):
    fm = flat_maps()
    jet = list(fm.jet)
    lam_x = sp.lambdify([jet, list(PARAMS)], fm.state, "numpy")
    lam_u = sp.lambdify([jet, list(PARAMS)], fm.input, "numpy")
    for _ in range(20):
        Y = rng.normal(size=(2, 5))
        Y[1, 2] = abs(Y[1, 2])  # payload not in free fall: ypdd + g > 0
        p = random_params(rng).vector()
        np.testing.assert_allclose(model.flat_state(Y, p),
                                   np.ravel(lam_x(list(Y.ravel()), p)), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(model.flat_input(Y, p),
                                   np.ravel(lam_u(list(Y.ravel()), p)), rtol=1e-12, atol=1e-12)


def test_functions_have_named_inputs_and_outputs():
    f = model.function("linearize")
    assert f.name_in() == ["x", "u", "p"] and f.name_out() == ["A", "B"]
    assert model.function("xdot").name_out() == ["xdot"]


def test_save_load_round_trip(tmp_path):
    f = model.function("xdot")
    f.save(str(tmp_path / "xdot.casadi"))
    g = ca.Function.load(str(tmp_path / "xdot.casadi"))
    x, u, p = np.arange(6) * 0.1, [1.0, 19.0], Params_vec()
    assert np.array_equal(np.asarray(f(x, u, p)), np.asarray(g(x, u, p)))


def Params_vec():
    return model.Params().vector()


def test_free_symbol_is_refused():
    stray = sp.Symbol("stray")
    with pytest.raises(FreeSymbolError, match="stray"):
        to_casadi("bad", [STATE], [sp.Matrix([STATE[0] * stray])], ["x"], ["y"])


@needs_cc
@pytest.mark.needs_cc
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_c_source_compiles_strict_and_matches(tmp_path, rng, opt):
    lib = tmp_path / "libcrane_model.so"
    subprocess.run(["gcc", *STRICT, opt, "-fPIC", "-shared", "-o", str(lib),
                    str(ROOT / "generated/c/crane_model.c"), "-lm"], check=True)
    # Through plain ctypes, as firmware would call it (no CasADi at all). The
    # functions need no work arrays (checked through *_work).
    c = ctypes.CDLL(str(lib))
    dp = ctypes.POINTER(ctypes.c_double)
    for name in ("xdot", "linearize"):
        sizes = [ctypes.c_int() for _ in range(4)]
        assert getattr(c, f"crane_{name}_work")(*(ctypes.byref(s) for s in sizes)) == 0
        assert sizes[2].value == 0  # sz_iw
    iw = (ctypes.c_int * 64)()
    w = (ctypes.c_double * 256)()
    for x in random_states(rng, 20):
        p = random_params(rng).vector()
        u = rng.uniform(-30, 30, 2)
        xd, A, B = np.zeros(6), np.zeros((6, 6), order="F"), np.zeros((6, 2), order="F")
        arg = (dp * 3)(*(a.ctypes.data_as(dp) for a in (x, u, p)))
        assert c.crane_xdot(arg, (dp * 1)(xd.ctypes.data_as(dp)), iw, w, 0) == 0
        assert c.crane_linearize(arg, (dp * 2)(A.ctypes.data_as(dp), B.ctypes.data_as(dp)),
                                 iw, w, 0) == 0
        A_ref, B_ref = model.linearize(x, u, p)
        np.testing.assert_allclose(xd, model.xdot(x, u, p), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A, A_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(B, B_ref, rtol=1e-12, atol=1e-12)


def test_committed_generated_is_fresh(fresh_generated):
    problems = check_generated.compare(ROOT / "generated", fresh_generated)
    assert problems == [], "run `make derive` and commit:\n" + "\n".join(problems)


def test_check_generated_detects_an_edit(tmp_path, fresh_generated):
    copy = tmp_path / "generated"
    shutil.copytree(ROOT / "generated", copy)
    header = copy / "c" / "crane_model.h"
    header.write_text(header.read_text().replace("column-major", "row-major", 1))
    problems = check_generated.compare(copy, fresh_generated)
    assert len(problems) == 1 and "c/crane_model.h" in problems[0]
    assert "row-major" in problems[0]  # the diff is shown


def test_manifest_hashes_and_versions():
    import hashlib
    import json
    man = json.loads((ROOT / "generated/MANIFEST.json").read_text())
    assert man["versions"]["casadi"] == ca.__version__
    assert man["versions"]["sympy"] == sp.__version__
    for name, digest in man["files"].items():
        assert hashlib.sha256((ROOT / "generated" / name).read_bytes()).hexdigest() == digest


def _tree_snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory):
    """The wheel built from this tree, installed (no deps) into a fresh venv that
    borrows the dependencies of this environment through a .pth file.
    Returns (python, site-packages, wheel path)."""
    tmp = tmp_path_factory.mktemp("wheel")
    wheels = tmp / "wheels"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w",
                           str(wheels), str(ROOT)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "would be ignored" not in proc.stdout + proc.stderr  # setuptools package-data warning
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import site; print(site.getsitepackages()[0])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    deps = [p for p in sys.path if p.endswith("site-packages")]
    (site / "deps.pth").write_text("\n".join(deps) + "\n")
    wheel = next(wheels.glob("crane_hinf-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps",
                    "-q", str(wheel)], check=True, capture_output=True)
    return py, site, wheel


def _outside_env(tmp_path):
    """Run as a user would: no PYTHONPATH, a fresh C-library cache, cwd outside the repo."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["CRANE_HINF_CACHE_DIR"] = str(tmp_path / "cache")
    return env


def test_wheel_contents(installed_wheel):
    import zipfile
    names = set(zipfile.ZipFile(installed_wheel[2]).namelist())
    assert not any(n.startswith("derive/") for n in names)  # build-time tool, not installed
    for need in ("crane_ctrl/_csrc/crane_hinf.c", "crane_ctrl/_csrc/flags.mk",
                 "crane_ctrl/_csrc/files.mk", "crane_ctrl/_pystep.c",
                 "crane_ctrl/_generated/c/crane_model.c",
                 "crane_ctrl/_generated/MANIFEST.json",
                 "crane_ctrl/_generated/casadi/xdot.casadi", "crane_ctrl/data/default.toml"):
        assert need in names, need
    assert any(n.endswith("licenses/LICENSE") for n in names)


@pytest.mark.slow
@needs_cc
def test_wheel_runs_every_backend_outside_the_repo(installed_wheel, tmp_path):
    """From a folder outside the repo, one short closed loop with each backend (auto,
    fast, reference, c, c-loop); the C library is compiled into the cache, and nothing is
    written into site-packages."""
    py, site, _ = installed_wheel
    before = _tree_snapshot(site)
    code = (
        "import sys, crane_ctrl, crane_ctrl.model as m\n"
        "from crane_ctrl import loop, scenarios\n"
        "from crane_ctrl.refs import Setpoint\n"
        "assert crane_ctrl.__file__.startswith(sys.argv[1]), crane_ctrl.__file__\n"
        "s, p = scenarios.get(['s1_right'])[0], m.Params()\n"
        "for backend in loop.BACKENDS:\n"
        "    cfg = loop.LoopConfig(duration=0.5, backend=backend, state_source='true')\n"
        "    res = loop.run_loop(Setpoint(*s.target, p), s.x0(), params=p, config=cfg)\n"
        "    print(backend, f'{res.x[-1][0]:.9f}')\n"
        "from crane_ctrl import cbackend\n"
        "print('call_path', cbackend.CHinfController(p, loop.Tuning()).call_path)\n")
    out = subprocess.run([str(py), "-c", code, str(site)], capture_output=True, text=True,
                         cwd=tmp_path, env=_outside_env(tmp_path))
    assert out.returncode == 0, out.stderr
    finals = dict(line.split() for line in out.stdout.splitlines())
    import sysconfig
    if (Path(sysconfig.get_paths()["include"]) / "Python.h").exists():
        assert finals.pop("call_path") == "extension"  # _pystep built from the wheel's source
        assert list((tmp_path / "cache").glob("*/_pystep*"))
    else:  # no Python headers: the ctypes call (tests/test_clib.py checks the two agree)
        assert finals.pop("call_path") == "ctypes"
    assert set(finals) == {"auto", "fast", "reference", "c", "c-loop"}
    assert len(set(finals.values())) == 1, finals  # the same run, to 1e-9 m
    assert list((tmp_path / "cache").glob("*/libcranehinf.so"))
    assert _tree_snapshot(site) == before, "the run wrote into site-packages"
    assert not (tmp_path / "build").exists()


@pytest.mark.slow
@needs_cc
def test_console_scripts_work_outside_the_repo(installed_wheel, tmp_path):
    """crane-sim --version and one scenario run once (--only) with the C backend,
    from a folder outside the repo, through the installed console script."""
    import crane_ctrl
    py, site, _ = installed_wheel
    before = _tree_snapshot(site)
    script = py.parent / "crane-sim"
    env = _outside_env(tmp_path)
    out = subprocess.run([str(script), "--version"], capture_output=True, text=True,
                         cwd=tmp_path, env=env)
    assert out.returncode == 0 and crane_ctrl.__version__ in out.stdout + out.stderr
    out = subprocess.run([str(script), "--only", "s1_right", "--duration", "1", "--no-plots",
                          "--quiet", "--backend", "c", "--out", "res"], capture_output=True,
                         text=True, cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    import json
    runs = json.loads((tmp_path / "res" / "results.json").read_text())["runs"]
    assert list(runs) == ["s1_right"]
    assert not (tmp_path / "res" / "fig").exists()
    assert _tree_snapshot(site) == before


@needs_cc
def test_no_compiler_is_one_line_before_any_run(installed_wheel, tmp_path):
    py, _, _ = installed_wheel
    env = dict(_outside_env(tmp_path), CC="no-such-compiler")
    code = ("from crane_ctrl import cbuild\n"
            "try:\n    cbuild.build_library()\n"
            "except Exception as e:\n    print(type(e).__name__, '|', e)\n")
    out = subprocess.run([str(py), "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env=env)
    assert out.returncode == 0, out.stderr
    name, msg = out.stdout.strip().split(" | ", 1)
    assert name == "CBackendError" and "\n" not in msg and "no-such-compiler" in msg


def test_sdist_carries_what_rebuilding_and_testing_need(tmp_path):
    import tarfile
    proc = subprocess.run([sys.executable, "-m", "build", "--sdist", "--no-isolation",
                           "--outdir", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "would be ignored" not in proc.stdout + proc.stderr
    with tarfile.open(next(tmp_path.glob("crane_hinf-*.tar.gz"))) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    for need in ("LICENSE", "Makefile", "pyproject.toml", "README.md", "derive/__main__.py",
                 "generated/MANIFEST.json", "csrc/crane_hinf.c", "csrc/flags.mk",
                 "csrc/files.mk", "examples/closed_loop.c", "tests/conftest.py", ".ci/run",
                 "CMakeLists.txt",
                 "cmake/crane-hinf.pc.in", "fmu/build_fmu.py", "benchmarks/naive.py",
                 "tools/readme_check.py"):
        assert need in names, need


def test_derive_without_sympy_is_one_line():
    code = ("import sys, runpy; sys.modules['sympy'] = None; sys.argv = ['derive', '--out', "
            "'/nonexistent']; runpy.run_module('derive', run_name='__main__')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ, PYTHONHASHSEED="0"))
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "error: python -m derive needs SymPy; install the `derive` extra "
        "(pip install -e '.[derive]') or run `make derive`"]


def _crosscheck_row(rows, eq, quantity, against):
    hits = [r for r in rows if (r.eq, r.quantity, r.against) == (eq, quantity, against)]
    assert len(hits) == 1, (eq, quantity, against, len(hits))
    return hits[0]


def test_known_errata_are_reported(regenerated):
    # The rows of a fresh `python -m derive` (the session's regeneration, which
    # tests/test_derive.py compares with generated/ byte for byte): one run of the
    # whole cross-check serves both tests.
    data = json.loads((regenerated["default"] / "crosscheck.json").read_text())
    rows = [SimpleNamespace(**r) for r in data["rows"]]
    expect_disagree = [
        ("13", "Euler-Lagrange y equation", "derived"),
        ("18", "Euler-Lagrange y equation", "derived"),
        ("14", "Euler-Lagrange theta equation", "derived"),
        ("16", "constraint -xdot_R sin th + ydot_R cos th = 0", "derived"),
        ("20", "G(q)", "derived"),
        ("22", "M11", "derived"),
        ("22", "M23", "derived"),
        ("24", "input matrix (structure, definitions of Eqs 20-22)", "derived"),
        ("74", "d f2num/dx (calculus, definitions of Eqs 20-22)", "exact derivative"),
        ("75", "d det M/dx (calculus, definitions of Eqs 20-22)", "exact derivative"),
        ("81", "d f6num/dx (calculus, definitions of Eqs 20-22)", "exact derivative"),
        ("2.2", "flat output Y = (x_R, y_R)", "derived"),
    ]
    expect_agree = [
        ("12", "Euler-Lagrange x equation", "derived"),
        ("19", "Euler-Lagrange theta equation", "derived"),
        ("20", "M(q)", "derived"),
        ("20", "C(q, qdot)", "derived"),
        ("22", "M12 vs M21", "Eq 22"),
        ("22", "M(q)^-1 (structure, minors of Eq 20's M)", "derived"),
        ("25", "g(x) (structure, definitions of Eqs 20-22)", "derived"),
        ("78", "d f4num/dx (calculus, definitions of Eqs 20-22)", "exact derivative"),
    ]
    for key in expect_disagree:
        assert _crosscheck_row(rows, *key).verdict == cc.DISAGREES, key
    for key in expect_agree:
        assert _crosscheck_row(rows, *key).verdict == cc.AGREES, key
    # Every disagreement carries a one-line explanation; nothing is undecided.
    for r in rows:
        if r.verdict == cc.DISAGREES:
            assert r.explanation, (r.eq, r.quantity, r.against)
    assert not [r for r in rows if r.verdict == cc.UNDECIDED]
    # Eq 24's extra 1/det M: the automatic diagnosis names a factor.
    r24 = _crosscheck_row(rows, "24", "input matrix (structure, definitions of Eqs 20-22)",
                          "derived")
    assert "factor" in r24.diagnosis
