"""The C library as a product others embed: CMake and Makefile installs, pkg-config,
find_package, the version macros, the exported symbols (ABI list) and the SONAME.

A user program (examples/one_step.c) built against each installed copy runs one
control step; its u must equal the Python reference controller's (SciPy's Riccati
solver, loop.HinfController) and the C backend's. Builds use -O1 / Debug to keep
the whole file near 15 s.
"""

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import crane_ctrl
from crane_ctrl import cbackend, cbuild
from crane_ctrl.loop import HinfController, Tuning
from crane_ctrl.model import Params

ROOT = Path(__file__).resolve().parent.parent
CSRC = ROOT / "csrc"
SYMBOLS = CSRC / "abi" / "libcranehinf.symbols"
# the public headers of csrc/files.mk (the one list: both install routes are checked
# against it below, and test_header_lists_come_from_files_mk checks every reader)
HEADERS = tuple(re.search(r"^CRANE_PUBLIC_HDRS := (.*)$", (CSRC / "files.mk").read_text(),
                          flags=re.M).group(1).split())

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
needs_cmake = pytest.mark.skipif(shutil.which("cmake") is None,
                                 reason="cmake not installed (apt-get install cmake)")
needs_pkg_config = pytest.mark.skipif(shutil.which("pkg-config") is None,
                                      reason="pkg-config not installed "
                                             "(apt-get install pkg-config)")
needs_nm = pytest.mark.skipif(shutil.which("nm") is None or shutil.which("readelf") is None,
                              reason="binutils (nm, readelf) not installed")


def run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        pytest.fail(f"{' '.join(map(str, cmd))} failed ({proc.returncode}):\n"
                    f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return proc.stdout


def committed_symbols() -> list[str]:
    return [ln for ln in SYMBOLS.read_text().splitlines() if ln and not ln.startswith("#")]


def exported_symbols(lib: Path) -> list[str]:
    """Global defined symbols: of the dynamic table (.so) or of every member (.a)."""
    cmd = ["nm", "-D", "--defined-only", lib] if lib.suffix != ".a" else \
        ["nm", "-g", "--defined-only", lib]
    out = run(cmd)
    return sorted(ln.split()[-1] for ln in out.splitlines() if len(ln.split()) == 3)


def soname(lib: Path) -> str:
    m = re.search(r"\(SONAME\)\s+Library soname: \[(.*)\]", run(["readelf", "-d", lib]))
    return m.group(1) if m else ""


def header_macro(name: str) -> int:
    text = (CSRC / "crane_version.h").read_text()
    return int(re.search(rf"^#define {name} (\d+)$", text, flags=re.M).group(1))


def python_step_u() -> np.ndarray:
    """u of examples/one_step.c's sample by the Python reference path (SciPy ARE)."""
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    x_d = np.array([0.5, 0.0, 1.2, 0.0, 0.0, 0.0])
    u_ff = np.array([0.0, 20.0])
    return HinfController(Params(), Tuning()).step(x, u_ff, x_d, u_ff, 0)


def program_u(exe: Path, env=None) -> np.ndarray:
    out = run([exe], env=env)
    assert out.splitlines()[0] == f"crane-hinf {crane_ctrl.__version__}"
    return np.array([float(v) for v in out.splitlines()[1].split()[1:]])


@pytest.fixture(scope="module")
def cmake_prefix(tmp_path_factory):
    """cmake configure / build / install of the top-level CMakeLists.txt into a temp prefix."""
    if shutil.which("cmake") is None:
        pytest.skip("cmake not installed (apt-get install cmake)")
    tmp = tmp_path_factory.mktemp("cmake")
    build, prefix = tmp / "build", tmp / "prefix"
    run(["cmake", "-S", ROOT, "-B", build, "-DCMAKE_BUILD_TYPE=Debug",
         "-DCRANE_HINF_BUILD_EXAMPLES=OFF"])
    run(["cmake", "--build", build, "-j2"])
    run(["cmake", "--install", build, "--prefix", prefix])
    return prefix


@pytest.fixture(scope="module")
def make_prefix(tmp_path_factory):
    """The Makefile route: make -C csrc lib install into a temp prefix."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    tmp = tmp_path_factory.mktemp("make")
    run(["make", "-s", "-C", CSRC, "-j2", "install", f"BUILD={tmp / 'build'}", "OPT=-O1",
         f"PREFIX={tmp / 'prefix'}"])
    return tmp / "prefix"


def test_version_macros_equal_the_python_version():
    v = tuple(header_macro(f"CRANE_HINF_VERSION_{k}") for k in ("MAJOR", "MINOR", "PATCH"))
    assert ".".join(map(str, v)) == crane_ctrl.__version__
    text = (CSRC / "crane_version.h").read_text()
    assert f'#define CRANE_HINF_VERSION_STRING "{crane_ctrl.__version__}"' in text


def test_committed_symbol_list_is_the_documented_api():
    """The list equals the CRANE_API declarations of the public headers (read here
    from the header text, independent of any build) and holds every entry point
    the Python backend calls."""
    declared = set()
    for h in HEADERS:
        declared |= set(re.findall(r"^CRANE_API\b[^(]*?\b(crane_\w+)\(",
                                   (CSRC / h).read_text(), flags=re.M))
    assert committed_symbols() == sorted(declared)
    assert set(cbackend._SIGNATURES) <= declared


@needs_cmake
@needs_nm
def test_cmake_install_exports_only_the_api_with_soname(cmake_prefix):
    lib = cmake_prefix / "lib" / "libcranehinf.so"
    assert exported_symbols(lib) == committed_symbols()
    assert exported_symbols(cmake_prefix / "lib" / "libcranehinf.a") == committed_symbols()
    assert soname(lib) == f"libcranehinf.so.{header_macro('CRANE_HINF_ABI_VERSION')}"
    assert lib.resolve().name == f"libcranehinf.so.{crane_ctrl.__version__}"
    for h in HEADERS:
        assert (cmake_prefix / "include" / h).exists()
    assert not (cmake_prefix / "include" / "crane_model.h").exists()  # internal


@needs_gcc
@needs_nm
def test_makefile_route_exports_only_the_api_with_soname(make_prefix):
    lib = make_prefix / "lib" / "libcranehinf.so"
    assert exported_symbols(lib) == committed_symbols()
    assert exported_symbols(make_prefix / "lib" / "libcranehinf.a") == committed_symbols()
    assert soname(lib) == f"libcranehinf.so.{header_macro('CRANE_HINF_ABI_VERSION')}"


@needs_gcc
@needs_nm
def test_python_backend_library_exports_the_same_api():
    lib = cbuild.build_library()  # the cached build the C backend loads
    assert exported_symbols(lib) == committed_symbols()
    loaded = cbackend.load_library(lib)  # every _SIGNATURES entry resolves
    assert loaded.crane_hinf_work_size() > 0


@needs_gcc
@needs_pkg_config
@pytest.mark.parametrize("route", ["cmake", "make"])
def test_pkg_config_user_program_runs_one_control_step(route, request, tmp_path):
    if route == "cmake" and shutil.which("cmake") is None:
        pytest.skip("cmake not installed (apt-get install cmake)")
    prefix = request.getfixturevalue(f"{route}_prefix")
    env = dict(os.environ, PKG_CONFIG_PATH=str(prefix / "lib" / "pkgconfig"))
    flags = run(["pkg-config", "--cflags", "--libs", "crane-hinf"], env=env).split()
    assert run(["pkg-config", "--modversion", "crane-hinf"], env=env).strip() \
        == crane_ctrl.__version__
    exe = tmp_path / "one_step"
    run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
         ROOT / "examples" / "one_step.c", *flags, f"-Wl,-rpath,{prefix / 'lib'}", "-o", exe])
    soname = f"libcranehinf.so.{header_macro('CRANE_HINF_ABI_VERSION')}"
    assert soname in run(["ldd", exe])  # the shared library, by SONAME
    u = program_u(exe)
    np.testing.assert_allclose(u, python_step_u(), rtol=0, atol=1e-12)


@needs_gcc
@needs_nm
@needs_pkg_config
def test_makefile_route_float32_installs_the_single_precision_library(tmp_path):
    """make -C csrc install FLOAT32=1: libcranehinf_f32 (SONAME libcranehinf_f32.so.ABI)
    with the float build's headers and the ABI list without the double-only functions;
    a program built with its pkg-config flags (which carry -DCRANE_FLOAT32) runs one
    step in float, as the CMake and amalgamation float libraries do; its example runs
    the whole loop in float; abi-symbols (the double list) refuses with the reason."""
    build, prefix = tmp_path / "build", tmp_path / "prefix"
    run(["make", "-s", "-C", CSRC, "-j2", "install", "FLOAT32=1", f"BUILD={build}",
         "OPT=-O1", f"PREFIX={prefix}"])
    lists = cbuild.file_lists()
    assert sorted(p.name for p in (prefix / "include").iterdir()) == sorted(
        h for h in HEADERS if h not in lists["DOUBLE_ONLY"])
    lib = prefix / "lib" / "libcranehinf_f32.so"
    want = sorted(set(committed_symbols()) - double_only_api())
    assert exported_symbols(lib) == want
    assert exported_symbols(prefix / "lib" / "libcranehinf_f32.a") == want
    assert soname(lib) == f"libcranehinf_f32.so.{header_macro('CRANE_HINF_ABI_VERSION')}"
    env = dict(os.environ, PKG_CONFIG_PATH=str(prefix / "lib" / "pkgconfig"))
    flags = run(["pkg-config", "--cflags", "--libs", "crane-hinf"], env=env).split()
    assert "-DCRANE_FLOAT32" in flags and "-lcranehinf_f32" in flags
    exe = tmp_path / "one_step"
    run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
         ROOT / "examples" / "one_step.c", *flags, f"-Wl,-rpath,{prefix / 'lib'}", "-o", exe])
    u, u_ref = program_u(exe), python_step_u()
    assert 1e-9 < np.abs(u - u_ref).max() / np.abs(u_ref).max() <= 1e-4, (u, u_ref)
    out = run(["make", "-s", "-C", CSRC, "example", "FLOAT32=1", f"BUILD={build}", "OPT=-O1"])
    assert "ok 1000, not converged 0" in out  # closed_loop, the whole loop in float
    proc = subprocess.run(["make", "-s", "-C", str(CSRC), "abi-symbols", "FLOAT32=1",
                           f"BUILD={build}"], capture_output=True, text=True)
    assert proc.returncode != 0 and "double library's ABI list" in proc.stderr


@needs_gcc
def test_static_library_user_program_runs_one_control_step(make_prefix, tmp_path):
    """Linked against libcranehinf.a (its model functions localised): same u."""
    exe = tmp_path / "one_step_static"
    run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
         f"-I{make_prefix / 'include'}", ROOT / "examples" / "one_step.c",
         make_prefix / "lib" / "libcranehinf.a", "-lm", "-o", exe])
    assert "libcranehinf" not in run(["ldd", exe])
    np.testing.assert_allclose(program_u(exe), python_step_u(), rtol=0, atol=1e-12)


@needs_gcc
@pytest.mark.parametrize("cxx", ["g++", "clang++"])
def test_cpp_user_program_runs_one_control_step(cxx, make_prefix, tmp_path):
    """Firmware and tools are often C++: every public header compiles in a C++11
    translation unit (no C-only syntax such as restrict), a C++ program that takes the
    address of every exported function (the ABI list) links against the static library
    (C linkage: extern "C" in each header), and examples/one_step.c built as C++ gives
    the same u."""
    if shutil.which(cxx) is None:
        pytest.skip(f"{cxx} not installed")
    strict = [cxx, "-std=c++11", "-pedantic", "-Wall", "-Wextra", "-Werror",
              f"-I{make_prefix / 'include'}"]
    every = tmp_path / "every_header.cpp"
    refs = ", ".join(f"reinterpret_cast<void (*)()>(&{f})" for f in committed_symbols())
    every.write_text("".join(f'#include "{h}"\n' for h in HEADERS)
                     + f"void (*const every_function[])() = {{{refs}}};\n"
                     + "int main() { return every_function[0] == nullptr; }\n")
    run([*strict, every, make_prefix / "lib" / "libcranehinf.a", "-lm", "-o",
         tmp_path / "every_header"])
    exe = tmp_path / "one_step_cpp"
    run([*strict, "-x", "c++", ROOT / "examples" / "one_step.c", "-x", "none",
         make_prefix / "lib" / "libcranehinf.a", "-lm", "-o", exe])
    np.testing.assert_allclose(program_u(exe), python_step_u(), rtol=0, atol=1e-12)


@needs_cmake
@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc not installed (make firmware-check installs it)")
def test_cmake_cross_build_for_a_cortex_m4_installs_the_static_library(tmp_path):
    """The firmware integrator's route: cmake with cmake/arm-none-eabi-cortex-m4.cmake
    (bare metal: no shared libraries, no host examples) builds and installs
    libcranehinf.a alone, exporting the ABI list; a user project finds it with
    find_package and links examples/one_step.c for the M4 against crane_hinf::crane_hinf
    (with libm; newlib's stubs for the rest)."""
    toolchain = ROOT / "cmake" / "arm-none-eabi-cortex-m4.cmake"
    build, prefix, user = tmp_path / "build", tmp_path / "prefix", tmp_path / "user"
    run(["cmake", "-S", ROOT, "-B", build, f"-DCMAKE_TOOLCHAIN_FILE={toolchain}",
         "-DCMAKE_BUILD_TYPE=MinSizeRel"])
    run(["cmake", "--build", build, "-j2"])
    run(["cmake", "--install", build, "--prefix", prefix])
    libs = sorted(p.name for p in (prefix / "lib").iterdir() if p.is_file())
    assert libs == ["libcranehinf.a"]
    nm = run(["arm-none-eabi-nm", "-g", "--defined-only", prefix / "lib" / "libcranehinf.a"])
    assert sorted(ln.split()[-1] for ln in nm.splitlines() if len(ln.split()) == 3) \
        == committed_symbols()
    run(["cmake", "-S", ROOT / "examples" / "find_package", "-B", user,
         f"-DCMAKE_TOOLCHAIN_FILE={toolchain}", f"-DCMAKE_PREFIX_PATH={prefix}",
         "-DCMAKE_EXE_LINKER_FLAGS=--specs=nosys.specs"])
    run(["cmake", "--build", user])
    assert "crane_hinf_step" in run(["arm-none-eabi-nm", user / "one_step"])
    assert "ARM" in run(["arm-none-eabi-readelf", "-h", user / "one_step"])


def double_only_api() -> set[str]:
    """The CRANE_API functions declared in csrc/files.mk's DOUBLE_ONLY headers (what the
    single-precision library leaves out), read from the headers."""
    names = set()
    for h in cbuild.file_lists()["DOUBLE_ONLY"]:
        if h.endswith(".h"):
            names |= set(re.findall(r"CRANE_API[^;(]*?\b(crane_\w+)\s*\(",
                                    (CSRC / h).read_text()))
    return names


@needs_cmake
@needs_nm
def test_cmake_float32_library_installs_and_runs_one_step_in_single_precision(tmp_path):
    """CRANE_HINF_FLOAT32=ON (the firmware integrator's single-precision library) builds
    libcranehinf_f32 warning-free with the float flags and the examples in float,
    installs the headers and exports
    the ABI list without the double-only files, and carries -DCRANE_FLOAT32 to its users
    (find_package and pkg-config): examples/one_step.c built against it runs in float,
    its u within 1e-4 relative of SciPy's and not equal to the double build's."""
    build, prefix, user = tmp_path / "build", tmp_path / "prefix", tmp_path / "user"
    run(["cmake", "-S", ROOT, "-B", build, "-DCRANE_HINF_FLOAT32=ON",
         "-DCMAKE_BUILD_TYPE=Debug"])
    run(["cmake", "--build", build, "-j2"])
    # the examples in float too: closed_loop's whole loop (tests/test_firmware.py has
    # its accuracy), one_step against the library
    assert "ok 1000, not converged 0" in run([build / "closed_loop", "--filter"])
    assert 1e-9 < np.abs(program_u(build / "one_step") - python_step_u()).max() <= 1e-4
    run(["cmake", "--install", build, "--prefix", prefix])
    lists = cbuild.file_lists()
    assert sorted(p.name for p in (prefix / "include").iterdir()) == sorted(
        h for h in HEADERS if h not in lists["DOUBLE_ONLY"])
    libs = sorted(p.name for p in (prefix / "lib").iterdir() if p.is_file())
    assert libs[0] == "libcranehinf_f32.a" and all("_f32" in n for n in libs), libs
    dropped = double_only_api()
    assert {"crane_sim_run", "crane_sim_status_name"} <= dropped
    assert "crane_project_input" not in dropped  # the cable limits are in float too
    want = sorted(set(committed_symbols()) - dropped)
    assert exported_symbols(prefix / "lib" / "libcranehinf_f32.so") == want
    assert exported_symbols(prefix / "lib" / "libcranehinf_f32.a") == want
    pc = (prefix / "lib" / "pkgconfig" / "crane-hinf.pc").read_text()
    assert "-DCRANE_FLOAT32" in pc and "-lcranehinf_f32" in pc
    run(["cmake", "-S", ROOT / "examples" / "find_package", "-B", user,
         f"-DCMAKE_PREFIX_PATH={prefix}"])
    run(["cmake", "--build", user])
    u, u_ref = program_u(user / "one_step"), python_step_u()
    rel = np.abs(u - u_ref).max() / np.abs(u_ref).max()
    assert 1e-9 < rel <= 1e-4, (u, u_ref)


@needs_cmake
@pytest.mark.skipif(shutil.which("clang") is None, reason="clang not installed")
def test_cmake_float32_refuses_a_compiler_without_single_precision_constants(tmp_path):
    """Clang has no -fsingle-precision-constant: configuring CRANE_HINF_FLOAT32=ON with it
    stops with one message naming the flag and the compiler, not a build full of
    -Wdouble-promotion errors."""
    proc = subprocess.run(["cmake", "-S", str(ROOT), "-B", str(tmp_path / "build"),
                           "-DCRANE_HINF_FLOAT32=ON", "-DCMAKE_C_COMPILER=clang"],
                          capture_output=True, text=True)
    assert proc.returncode != 0
    assert "-fsingle-precision-constant" in proc.stderr and "Clang" in proc.stderr, \
        proc.stderr[-2000:]


@needs_cmake
@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc not installed (make firmware-check installs it)")
def test_cmake_float32_cross_build_for_a_cortex_m4f_calls_no_double_routine(tmp_path):
    """The single-precision library cross-built for the Cortex-M4F with
    cmake/arm-none-eabi-cortex-m4.cmake: its archive needs no soft-double routine
    (no __aeabi_d*, no float <-> double conversion) and only float libm, so all its
    arithmetic runs on the M4's single-precision FPU."""
    toolchain = ROOT / "cmake" / "arm-none-eabi-cortex-m4.cmake"
    build, prefix = tmp_path / "build", tmp_path / "prefix"
    run(["cmake", "-S", ROOT, "-B", build, f"-DCMAKE_TOOLCHAIN_FILE={toolchain}",
         "-DCRANE_HINF_FLOAT32=ON", "-DCMAKE_BUILD_TYPE=MinSizeRel"])
    run(["cmake", "--build", build, "-j2"])
    run(["cmake", "--install", build, "--prefix", prefix])
    archive = prefix / "lib" / "libcranehinf_f32.a"
    undefined = sorted({ln.split()[-1] for ln in run(["arm-none-eabi-nm", "-u", archive])
                        .splitlines() if ln.strip() and not ln.endswith(":")})
    assert "crane_hinf_step" in run(["arm-none-eabi-nm", "-g", "--defined-only", archive])
    soft_double = [n for n in undefined if n.startswith("__aeabi_d") or n in
                   ("__aeabi_f2d", "__aeabi_d2f", "__aeabi_i2d", "__aeabi_ui2d")]
    assert soft_double == [], soft_double
    libm_double = {"sin", "cos", "sqrt", "exp", "log", "pow", "atan2", "fabs", "ldexp"}
    assert not libm_double & set(undefined), undefined
    assert {"sinf", "cosf", "sqrtf"} <= set(undefined), undefined


@needs_cmake
def test_find_package_user_program_runs_one_control_step(cmake_prefix, tmp_path):
    build = tmp_path / "user"
    run(["cmake", "-S", ROOT / "examples" / "find_package", "-B", build,
         f"-DCMAKE_PREFIX_PATH={cmake_prefix}"])
    run(["cmake", "--build", build])
    u = program_u(build / "one_step")
    np.testing.assert_allclose(u, python_step_u(), rtol=0, atol=1e-12)


@needs_gcc
def test_the_c_backend_gives_the_same_step():
    """The Python C backend (cbackend.CHinfController) on the same sample."""
    c = cbackend.CHinfController(Params(), Tuning())
    x = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    x_d = np.array([0.5, 0.0, 1.2, 0.0, 0.0, 0.0])
    u_ff = np.array([0.0, 20.0])
    np.testing.assert_allclose(c.step(x, u_ff, x_d, u_ff, 0), python_step_u(),
                               rtol=0, atol=1e-12)


@needs_gcc
def test_amalgamation_compiles_strictly_and_runs_the_example_identically(tmp_path):
    """make amalgamation writes one .c and one .h; both compile with plain gcc -std=c99
    -pedantic -Werror, and examples/closed_loop.c built on them prints the same
    trajectory as when built on the separate sources."""
    run(["make", "-s", "-C", CSRC, "amalgamation", f"BUILD={tmp_path}"])
    amalg = tmp_path / "amalgamation"
    assert sorted(p.name for p in amalg.iterdir()) == ["crane_hinf_amalgamated.c",
                                                        "crane_hinf_amalgamated.h"]
    shims = tmp_path / "shims"  # the example's #include lines, served by the one header
    shims.mkdir()
    for h in ("crane_hinf.h", "crane_hkf.h", "crane_model.h"):
        (shims / h).write_text('#include "crane_hinf_amalgamated.h"\n')
    strict = ["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O0"]
    example = ROOT / "examples" / "closed_loop.c"
    one = tmp_path / "closed_loop_amalgamated"
    run([*strict, f"-I{shims}", f"-I{amalg}", example, amalg / "crane_hinf_amalgamated.c",
         "-o", one, "-lm"])
    sep = tmp_path / "closed_loop_separate"
    srcs = [s for s in cbuild.sources() if s.suffix == ".c"]
    run([*strict, f"-I{CSRC}", f"-I{ROOT / 'generated' / 'c'}", example, *srcs, "-o", sep,
         "-lm"])

    def trajectory(exe):
        return [ln for ln in run([exe]).splitlines() if not ln.startswith("# time")]

    out = trajectory(one)
    assert len(out) > 100 and out == trajectory(sep)
    # every file of csrc/files.mk is in the amalgamation, in its order
    lists = cbuild.file_lists()
    for name, text in (("crane_hinf_amalgamated.h", lists["PUBLIC_HDRS"]),
                       ("crane_hinf_amalgamated.c",
                        lists["FLOAT32_HDRS"] + lists["INTERNAL_HDRS"] + lists["LIB_SRCS"])):
        found = re.findall(r"^/\* ===== (\S+) ", (amalg / name).read_text(), flags=re.M)
        assert [f for f in found if f != "crane_model.h" and f != "crane_model.c"] == text


@needs_gcc
@needs_nm
def test_amalgamation_is_the_single_precision_library_with_the_float_flags(tmp_path):
    """The same two amalgamated files compiled with csrc/flags.mk's CRANE_FLOAT32 flags
    (-Werror -Wdouble-promotion): the model and every source in float, the double-only
    files left out, only float libm called; examples/one_step.c on it (with
    -DCRANE_FLOAT32) gives u within 1e-4 relative of SciPy's, and not the double u."""
    run(["make", "-s", "-C", CSRC, "amalgamation", f"BUILD={tmp_path}"])
    amalg = tmp_path / "amalgamation"
    shims = tmp_path / "shims"
    shims.mkdir()
    (shims / "crane_hinf.h").write_text('#include "crane_hinf_amalgamated.h"\n')
    obj = tmp_path / "amalg_f32.o"
    run(["gcc", *cbuild.flags()["warn"], *cbuild.flags()["float32"], "-O1", "-c",
         amalg / "crane_hinf_amalgamated.c", "-o", obj])
    undefined = {ln.split()[-1] for ln in run(["nm", "-u", obj]).splitlines() if ln.strip()}
    assert {"sinf", "cosf", "sqrtf"} <= undefined
    assert not undefined & {"sin", "cos", "sqrt", "exp", "log", "pow", "atan2", "ldexp"}
    defined = {ln.split()[-1] for ln in run(["nm", "-g", "--defined-only", obj]).splitlines()
               if len(ln.split()) == 3}
    assert not defined & double_only_api() and "crane_dhkf_update" in defined
    exe = tmp_path / "one_step_f32"
    run(["gcc", "-std=c99", "-DCRANE_FLOAT32", f"-I{shims}", f"-I{amalg}",
         ROOT / "examples" / "one_step.c", obj, "-o", exe, "-lm"])
    u, u_ref = program_u(exe), python_step_u()
    assert 1e-9 < np.abs(u - u_ref).max() / np.abs(u_ref).max() <= 1e-4, (u, u_ref)


def test_files_mk_lists_every_library_file_once():
    """csrc/files.mk, the one list of the library's files (read by csrc/Makefile, CMake,
    the amalgamation and cbuild), names exactly the C files on disk in csrc/: every
    header is public, internal or the float32 build's, every source is built, none twice."""
    lists = cbuild.file_lists()
    headers = lists["PUBLIC_HDRS"] + lists["INTERNAL_HDRS"] + lists["FLOAT32_HDRS"]
    assert sorted(headers) == sorted(p.name for p in CSRC.glob("*.h"))
    assert sorted(lists["LIB_SRCS"]) == sorted(p.name for p in CSRC.glob("*.c"))
    assert len(set(headers + lists["LIB_SRCS"])) == len(headers + lists["LIB_SRCS"])
    assert list(HEADERS) == lists["PUBLIC_HDRS"]
    mk = (CSRC / "Makefile").read_text() + (ROOT / "CMakeLists.txt").read_text()
    for name in headers + lists["LIB_SRCS"]:  # no second copy of the list
        assert name not in mk.replace("crane_version.h", ""), name
