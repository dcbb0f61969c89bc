"""Firmware builds of the C library, measured: Cortex-M4 / M7 code size and stack use of
one control step, the closed-loop example on aarch64 under qemu-user, and the same
example bare metal on an emulated Cortex-M4 and M7 (qemu-system-arm's MPS2 boards).

Used by tests/test_firmware.py, and run by ``make firmware-check`` as a script that
prints the numbers quoted in the README::

    python tests/firmware.py

Cortex-M: every library source compiles with ``arm-none-eabi-gcc -std=c99 -pedantic
-Wall -Wextra -Werror -O2 -fstack-usage -fcallgraph-info=su`` (any diagnostic is a
failure). An entry point (crane_hinf_step, crane_hkf_step) is linked alone
(``-nostartfiles -nostdlib -Wl,--gc-sections -Wl,-e,<entry>`` with newlib's libm /
libc and libgcc) so the image holds exactly its call tree: text / data / bss by
``arm-none-eabi-size``, and the bytes of crane-hinf's own functions in it. Stack:
the deepest path of GCC's call graph (.ci files) from the entry, summing each
function's frame (.su); calls into libm / libc / libgcc are listed, their frames are
not in that sum (newlib ships no stack-usage data).
"""

import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.float32 import parse_timing_line  # noqa: E402
from crane_ctrl import cbuild  # noqa: E402

ARM_GCC = "arm-none-eabi-gcc"
TARGETS = {
    "cortex-m4": ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"],
    "cortex-m7": ["-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16"],
}
ENTRIES = ("crane_hinf_step", "crane_hkf_step", "crane_project_input")
#: the single-precision build (crane_real = float) for the M4F's FPU, and its entries
FLOAT32_TARGET = "cortex-m4"
FLOAT32_ENTRIES = ("crane_hinf_step", "crane_hkf_step", "crane_dhkf_update",
                   "crane_dhkf_predict", "crane_project_input")
STRICT = ["-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror"]
#: what the library may need from outside itself: <math.h> (in double, or float in the
#: single-precision build), memcpy / memmove / memset (which GCC may emit for copies
#: anyway) and the compiler's runtime (libgcc)
ALLOWED_EXTERNAL = re.compile(r"^((sin|cos|exp|log|pow|atan2|sqrt|fabs|floor|ceil|log2|"
                              r"ldexp|frexp|fmax|fmin)f?|memcpy|memmove|memset|__aeabi_\w+|"
                              r"__\w+df\w*)$")
QEMU_CC, QEMU = "aarch64-linux-gnu-gcc", "qemu-aarch64"
#: the closed-loop example on the Cortex-M targets themselves: qemu-system-arm's board
#: of each (ARM's MPS2 FPGA images), bare metal with newlib's semihosting
QEMU_SYSTEM = "qemu-system-arm"
BOARDS = {"cortex-m4": "mps2-an386", "cortex-m7": "mps2-an500"}
CORTEX_M_STARTUP = ROOT / "tests" / "c" / "cortex_m_startup.c"
#: POSIX's clock_gettime declared by newlib's <time.h> (the startup file defines it)
CORTEX_M_POSIX = ["-D_POSIX_TIMERS=1", "-D_POSIX_MONOTONIC_CLOCK=1"]
#: bare metal with newlib's semihosting, the vector table at address 0
CORTEX_M_LINK = ["--specs=rdimon.specs", "-Wl,--section-start=.vectors=0x0"]
#: the Cortex-M runs against x86-64: their libm is newlib's, not glibc's, so sin / cos
#: may differ in the last bit (measured 2026-12-18: 7.1e-14 on the M4, 5.3e-14 on the
#: M7, over the 901 numbers, whose largest are the forces near 20 N)
CORTEX_M_TOL = 1e-11
#: the same in float (the whole loop, the plant too): newlib's sinf / cosf against
#: glibc's, measured 2026-12-18: 2.9e-5 on the M4 against the x86-64 float build, and
#: 9.7e-4 against the double loop (forces near 20 N, float's rounding)
CORTEX_M_FLOAT_TOL, FLOAT_VS_DOUBLE_TOL = 3e-4, 1e-2


def have_arm() -> bool:
    return all(shutil.which(t) for t in (ARM_GCC, "arm-none-eabi-size", "arm-none-eabi-nm"))


def have_qemu() -> bool:
    return all(shutil.which(t) for t in (QEMU_CC, QEMU))


def have_qemu_system() -> bool:
    return have_arm() and shutil.which(QEMU_SYSTEM) is not None


def _run(cmd, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed:\n{proc.stderr[-3000:]}")
    return proc


def library_c_sources() -> list[Path]:
    return [s for s in cbuild.sources() if s.suffix == ".c"]


def compile_arm(target: str, out: Path, precision: str = "double") -> tuple[list[Path], str]:
    """Compile every library source for ``target`` into ``out``; returns the objects
    and all compiler diagnostics (empty when warning-free). ``precision`` "float": the
    single-precision build's sources with its flags (benchmarks.float32)."""
    from benchmarks.float32 import FLOAT_FLAGS, MODEL_FLOAT_FLAGS, float_sources

    out.mkdir(parents=True, exist_ok=True)
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    objs, diags = [], ""
    sources = library_c_sources()
    if precision == "float":
        sources = [s for s in sources if s.name in float_sources()]
    for src in sources:
        obj = out / f"{src.stem}.o"
        real = [] if precision != "float" else FLOAT_FLAGS + (
            MODEL_FLOAT_FLAGS if src.name == "crane_model.c" else [])
        proc = _run([ARM_GCC, *TARGETS[target], *STRICT, *real, "-O2", "-ffunction-sections",
                     "-fdata-sections", "-fstack-usage", "-fcallgraph-info=su", *incs,
                     "-c", src, "-o", obj], cwd=out)
        diags += proc.stderr
        objs.append(obj)
    return objs, diags


def link_entry(target: str, objs: list[Path], entry: str, out: Path) -> dict:
    """The entry's call tree alone; sizes of the image and of crane-hinf's part."""
    elf = out / f"{entry}.elf"
    _run([ARM_GCC, *TARGETS[target], "-nostartfiles", "-nostdlib", "-Wl,--gc-sections",
          f"-Wl,-e,{entry}", f"-Wl,--undefined={entry}", *objs, "-lm", "-lc", "-lgcc",
          "-o", elf])
    lines = _run(["arm-none-eabi-size", elf]).stdout.splitlines()
    text, data, bss = (int(v) for v in lines[1].split()[:3])
    ours = set()
    for obj in objs:
        for ln in _run(["arm-none-eabi-nm", "--defined-only", obj]).stdout.splitlines():
            parts = ln.split()
            if len(parts) == 3 and parts[1] in "TtRrDdBb":
                ours.add(parts[2])
    own = 0
    for ln in _run(["arm-none-eabi-nm", "-S", "--defined-only", elf]).stdout.splitlines():
        parts = ln.split()
        if len(parts) == 4 and parts[3] in ours:
            own += int(parts[1], 16)
    return {"text": text, "data": data, "bss": bss, "library_bytes": own}


WORK_STRUCTS = ("crane_hinf_work", "crane_dhkf_work", "crane_hkf_work")


def work_struct_sizes(target: str, out: Path, precision: str = "double") -> dict:
    """sizeof of each caller-owned work struct (WORK_STRUCTS) as ``target``'s compiler
    lays it out, read from the constants of a compiled object (nothing runs)."""
    out.mkdir(parents=True, exist_ok=True)
    src, obj = out / f"work_sizes_{precision}.c", out / f"work_sizes_{precision}.o"
    src.write_text('#include "crane_hinf.h"\n#include "crane_hkf.h"\n#include "crane_dhkf.h"\n'
                   + "".join(f"const unsigned int size_{w} = sizeof({w});\n"
                             for w in WORK_STRUCTS))
    real = ["-DCRANE_FLOAT32"] if precision == "float" else []
    _run([ARM_GCC, *TARGETS[target], *real, f"-I{cbuild.csrc_dir()}", "-c", src, "-o", obj])
    sizes = {}
    for ln in _run(["arm-none-eabi-nm", "-S", obj]).stdout.splitlines():
        addr, size, _, name = ln.split()
        sizes[name[len("size_"):]] = (int(addr, 16), int(size, 16))
    raw = out / f"work_sizes_{precision}.bin"
    _run(["arm-none-eabi-objcopy", "-O", "binary", "-j", ".rodata", obj, raw])
    data = raw.read_bytes()
    return {w: int.from_bytes(data[a:a + n], "little") for w, (a, n) in sizes.items()}


def soft_double_routines(elf: Path) -> list[str]:
    """The soft-float double routines linked into ``elf`` (libgcc's __aeabi_d*, the
    float <-> double and int -> double conversions): none in a build whose arithmetic
    is all single precision."""
    names = {ln.split()[-1] for ln in _run(["arm-none-eabi-nm", elf]).stdout.splitlines()
             if ln.strip()}
    return sorted(n for n in names if n.startswith("__aeabi_d") or n in
                  ("__aeabi_f2d", "__aeabi_i2d", "__aeabi_ui2d", "__aeabi_l2d"))


def call_graph(out: Path):
    """Frames (bytes, qualifier) and call edges from the .ci files in ``out``."""
    frames, edges = {}, {}
    node = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?\\n[^"]*?(?:\\n(\d+) bytes '
                      r'\(([^)]*)\))?"')
    edge = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
    for ci in sorted(out.glob("*.ci")):
        text = ci.read_text()
        for title, size, qual in node.findall(text):
            if size:
                frames[title] = (int(size), qual)
        for a, b in edge.findall(text):
            edges.setdefault(a, set()).add(b)
    return frames, edges


def worst_stack(out: Path, entry: str) -> dict:
    """Deepest sum of frames from ``entry``; the external functions reached; whether
    any frame is dynamic or the graph recursive."""
    frames, edges = call_graph(out)
    external, dynamic = set(), []
    memo, active = {}, set()

    def depth(f):  # -> (bytes, path)
        if f in memo:
            return memo[f]
        if f in active:
            raise RuntimeError(f"recursion through {f}: stack depth unbounded")
        if f not in frames:
            external.add(f.split(":")[-1])
            return 0, []
        active.add(f)
        size, qual = frames[f]
        if qual != "static":
            dynamic.append((f, qual))
        deepest = max((depth(g) for g in sorted(edges.get(f, ()))), default=(0, []))
        active.discard(f)
        memo[f] = (size + deepest[0], [f.split(":")[-1], *deepest[1]])
        return memo[f]

    total, path = depth(entry)
    return {"bytes": total, "path": path, "external": sorted(external), "dynamic": dynamic}


def _closed_loop_sources() -> tuple[list, list[Path]]:
    """(include flags, sources) of examples/closed_loop.c: the example and its part of
    the library (the control step, the filter, the model)."""
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    return incs, [ROOT / "examples" / "closed_loop.c",
                  *[s for s in library_c_sources() if s.stem in ("crane_model", "crane_hinf",
                                                                  "crane_hkf")]]


def _closed_loop_build(cc: list, out: Path, opt: str, precision: str) -> list:
    """The include flags and inputs of examples/closed_loop.c for the compiler command
    ``cc``: the sources as they are in double; in "float" the library part compiled
    into ``out`` with the float build's flags (benchmarks.float32) and the example
    with -DCRANE_FLOAT32 and the model's casadi_real (its own double arithmetic, the
    noise and the timing, stays double)."""
    incs, srcs = _closed_loop_sources()
    if precision != "float":
        return [*incs, *srcs]
    from benchmarks.float32 import FLOAT_FLAGS, MODEL_FLOAT_FLAGS

    objs = []
    for src in srcs[1:]:
        objs.append(out / f"{src.stem}_closed_loop_f32.o")
        extra = FLOAT_FLAGS + (MODEL_FLOAT_FLAGS if src.name == "crane_model.c" else [])
        _run([*cc, *STRICT, opt, *extra, *incs, "-c", src, "-o", objs[-1]])
    return ["-DCRANE_FLOAT32", *cbuild.flags()["float32_model"], *incs, srcs[0], *objs]


def cortex_m_closed_loop(target: str, out: Path, args=("--exact",), opt="-O2",
                         precision="double") -> str:
    """examples/closed_loop.c built for ``target`` (TARGETS: the library's flags,
    bare metal with newlib and semihosting, tests/c/cortex_m_startup.c) and run on
    qemu-system-arm's board for it (BOARDS); returns its output. ``precision``
    "float": the whole loop in single precision (:func:`_closed_loop_build`)."""
    out.mkdir(parents=True, exist_ok=True)
    inputs = _closed_loop_build([ARM_GCC, *TARGETS[target]], out, opt, precision)
    elf = out / f"closed_loop_{target}_{precision}.elf"
    _run([ARM_GCC, *TARGETS[target], *STRICT, opt, *CORTEX_M_POSIX, *CORTEX_M_LINK,
          _cortex_m_startup(target, out, opt), *inputs, "-lm", "-o", elf])
    return _run_on_board(target, elf, ["closed_loop", *args])


def _cortex_m_startup(target: str, out: Path, opt: str) -> Path:
    """tests/c/cortex_m_startup.c compiled for ``target`` into ``out``: STRICT without
    -pedantic (its vector table holds function addresses)."""
    obj = out / "cortex_m_startup.o"
    _run([ARM_GCC, *TARGETS[target], *[f for f in STRICT if f != "-pedantic"], opt, "-c",
          CORTEX_M_STARTUP, "-o", obj])
    return obj


def _run_on_board(target: str, elf: Path, argv: list) -> str:
    """``elf`` run on qemu-system-arm's board for ``target`` with the semihosting command
    line ``argv``; its standard output. ``-icount shift=0``: one instruction is one ns of
    virtual time, so the programs' clock (the start file's SysTick) counts instructions
    and their "us" are thousands of instructions executed."""
    semihosting = ",".join(["enable=on", "target=native", *[f"arg={a}" for a in argv]])
    return _run([QEMU_SYSTEM, "-M", BOARDS[target], "-nographic", "-icount",
                 "shift=0,align=off", "-semihosting-config", semihosting, "-kernel", elf],
                timeout=600).stdout


def cortex_m4_step_replay(trace: Path, out: Path, opt="-O2", precision="float"):
    """The control step along recorded inputs on the Cortex-M4: benchmarks/step_timing.c
    built bare metal for it and run on mps2-an386 over ``trace``
    (bench.write_step_trace; one pass, the library's default budget, as
    benchmarks.float32.replay). ``precision`` "float": the step and the model in single
    precision (benchmarks/float32.py's flags, -Werror) on the M4's FPU; "double": the
    library as built for firmware (doubles in software). Returns its rows (status, u (2),
    P (36)) and its key=value line (times in thousands of instructions, see
    _run_on_board)."""
    import numpy as np

    dump = out / f"dump_{precision}.bin"
    elf = _cortex_m4_program("step_timing", ("crane_hinf.c", "crane_version.c", "crane_model.c"),
                             out, opt, precision)
    text = _run_on_board("cortex-m4", elf, ["step_timing", trace, 1, 0, dump])
    return np.fromfile(dump).reshape(-1, 39), parse_timing_line(text)


def cortex_m4_filter_replay(trace: Path, out: Path, opt="-O2", precision="float"):
    """The offset-free filter (crane_dhkf update + predict) along recorded measurements
    and inputs on the Cortex-M4: benchmarks/filter_timing.c built bare metal for it and
    run on mps2-an386 over ``trace`` (benchmarks.float32.write_filter_trace).
    ``precision`` as for :func:`cortex_m4_step_replay`. Returns its dump
    (``float32.read_filter_dump``) and its key=value line (thousands of instructions)."""
    from benchmarks.float32 import read_filter_dump

    dump = out / f"filter_dump_{precision}.bin"
    elf = _cortex_m4_program("filter_timing", ("crane_dhkf.c", "crane_hkf.c", "crane_version.c",
                                               "crane_model.c"), out, opt, precision)
    text = _run_on_board("cortex-m4", elf, ["filter_timing", trace, dump])
    return read_filter_dump(dump), parse_timing_line(text)


def _cortex_m4_program(program: str, lib_sources, out: Path, opt: str, precision: str) -> Path:
    """benchmarks/<program>.c built bare metal for the Cortex-M4 with the library sources
    ``lib_sources`` (names) and the start file; ``precision`` "float": the sources with
    the float build's flags (benchmarks.float32), the program with -DCRANE_FLOAT32."""
    from benchmarks.float32 import FLOAT_FLAGS, MODEL_FLOAT_FLAGS

    out.mkdir(parents=True, exist_ok=True)
    src = {s.name: s for s in cbuild.sources()}
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    flags = [*TARGETS["cortex-m4"], opt]
    objs = [_cortex_m_startup("cortex-m4", out, opt)]
    for name in lib_sources:
        real = [] if precision != "float" else FLOAT_FLAGS + (
            MODEL_FLOAT_FLAGS if name == "crane_model.c" else [])
        objs.append(out / f"{name[:-2]}_{program}_{precision}.o")
        _run([ARM_GCC, *flags, *STRICT, *real, *incs, "-c", src[name], "-o", objs[-1]])
    elf = out / f"{program}_{precision}.elf"
    _run([ARM_GCC, *flags, *STRICT, *(["-DCRANE_FLOAT32"] if precision == "float" else []),
          *CORTEX_M_POSIX, *incs, f"-I{ROOT / 'benchmarks'}", *CORTEX_M_LINK, *objs,
          ROOT / "benchmarks" / f"{program}.c", "-lm", "-o", elf])
    return elf


def clock_check(target: str, out: Path) -> int:
    """tests/c/cortex_m_clock_check.c on ``target``'s board: the ns its clock reads over a
    loop of exactly 2 000 000 instructions (_run_on_board's instruction count)."""
    out.mkdir(parents=True, exist_ok=True)
    elf = out / f"clock_check_{target}.elf"
    # GNU C: the loop is inline assembly
    _run([ARM_GCC, *TARGETS[target], "-std=gnu99", "-Wall", "-Wextra", "-Werror", "-O1",
          *CORTEX_M_POSIX, *CORTEX_M_LINK, _cortex_m_startup(target, out, "-O1"),
          ROOT / "tests" / "c" / "cortex_m_clock_check.c", "-o", elf])
    return int(_run_on_board(target, elf, ["clock_check"]).split()[0])


def step_instructions(closed_loop_output: str) -> dict:
    """Thousands of instructions per control step (median, max) and per filter sample
    (mean) from an emulated closed_loop run's timing lines (_run_on_board)."""
    out = {}
    for ln in closed_loop_output.splitlines():
        m = re.search(r"time per control step .* median ([0-9.]+) us, mean [0-9.]+ us, "
                      r"max ([0-9.]+) us", ln)
        if m:
            out["step_median"], out["step_max"] = float(m.group(1)), float(m.group(2))
        m = re.search(r"mean time per filter sample .*: ([0-9.]+) us", ln)
        if m:
            out["filter_mean"] = float(m.group(1))
    return out


def native_closed_loop(out: Path, args=("--exact",), opt="-O2", precision="double") -> str:
    """examples/closed_loop.c built natively (gcc, the same flags as the emulated
    builds; ``precision`` as for :func:`cortex_m_closed_loop`) and run; returns its
    output."""
    out.mkdir(parents=True, exist_ok=True)
    exe = out / f"closed_loop_native_{precision}"
    _run(["gcc", *STRICT, opt, *_closed_loop_build(["gcc"], out, opt, precision), "-o", exe,
          "-lm"])
    return _run([exe, *args]).stdout


def max_difference(native: str, emulated: str) -> tuple[int, float]:
    """(how many numbers, max |difference|) of two closed_loop outputs' trajectories;
    inf when their lengths differ."""
    a, b = trajectory_numbers(native), trajectory_numbers(emulated)
    if len(a) != len(b):
        return len(a), float("inf")
    return len(a), max(abs(x - y) for x, y in zip(a, b))


def aarch64_closed_loop(out: Path, args=("--exact",), opt="-O2") -> str:
    """examples/closed_loop.c built for aarch64 (static, the flags of
    native_closed_loop) and run under qemu-aarch64; returns its output."""
    out.mkdir(parents=True, exist_ok=True)
    incs, srcs = _closed_loop_sources()
    exe = out / f"closed_loop_{QEMU_CC}"
    _run([QEMU_CC, *STRICT, opt, "-static", *incs, *srcs, "-o", exe, "-lm"])
    return _run([QEMU, exe, *args]).stdout


def trajectory_numbers(text: str) -> list[float]:
    """Every number of the trajectory rows and the final-error line (not the timings)."""
    vals = []
    for ln in text.splitlines():
        if ln.startswith("# final state error norm"):
            vals.append(float(ln.split()[5]))
        elif ln and not ln.startswith("#"):
            vals += [float(v) for v in ln.split()]
    return vals


def _steps_on_m4(out: Path) -> list[str]:
    """The float32 and the double step on the emulated Cortex-M4 along the 8 scenarios'
    recorded inputs: the float step against the x86-64 double step
    (benchmarks/float32.py's measure) and the instructions per step of both."""
    from benchmarks import float32
    from crane_ctrl import bench
    from crane_ctrl.loop import Tuning
    from crane_ctrl.model import Params

    out.mkdir(parents=True, exist_ok=True)
    trace = out / "trace.bin"
    bench.write_step_trace(trace, Params(), Tuning())
    rows, stats = cortex_m4_step_replay(trace, out, precision="float")
    _, stats64 = cortex_m4_step_replay(trace, out, precision="double")
    f64, _ = float32.replay(float32.build_double_timing(out), trace, out / "f64.bin")
    errs = float32.open_loop_errors(rows, f64, float32.trace_lengths(trace))
    p_err, u_err = max(e["P_rel_max"] for e in errs), max(e["u_rel_max"] for e in errs)
    lines = [f"# float32 step on cortex-m4 ({QEMU_SYSTEM} -M {BOARDS['cortex-m4']}) vs the "
             f"x86-64 double step, {len(rows)} recorded inputs: not ok "
             f"{sum(e['float_not_ok'] for e in errs)}, max rel. error of P {p_err:.2g}, "
             f"of u {u_err:.2g}"]
    for name, st in (("float32", stats), ("double", stats64)):
        lines.append(f"# cortex-m4 {name} step along them, thousands of instructions "
                     f"(qemu -icount): p50 {st['p50']:.0f}, p99 {st['p99']:.0f}, "
                     f"p99.9 {st['p999']:.0f}, max {st['max']:.0f}; cold start "
                     f"{st['cold_p50']:.0f}; mean iterations {st['mean_iters']:.2f}")
    # the offset-free filter along the same scenarios' closed loops (all double in C)
    lib = float32.build(out, shared=True)
    ftrace = out / "filter_trace.bin"
    float32.write_filter_trace(ftrace, float32.closed_loop(lib))
    f_rows, f_stats = cortex_m4_filter_replay(ftrace, out, precision="float")
    _, f_stats64 = cortex_m4_filter_replay(ftrace, out, precision="double")
    exe = float32.build_filter_timing(out, "double")
    _run([exe, ftrace, out / "filter_f64.bin"])
    e = float32.filter_dump_errors(f_rows, float32.read_filter_dump(out / "filter_f64.bin"))
    z = e["z_err_max"]
    lines.append(f"# float32 offset-free filter (crane_dhkf) on cortex-m4 vs the x86-64 double "
                 f"filter, {e['samples']} samples: not ok {e['not_ok']}, fallback "
                 f"{e['fallback']}, max error x_R {z[0]:.2g} m, y_R {z[2]:.2g} m, theta "
                 f"{z[4]:.2g} rad, d {max(z[6], z[7]):.2g} N, P {e['P_rel_max']:.2g} relative")
    for name, st in (("float32", f_stats), ("double", f_stats64)):
        lines.append(f"# cortex-m4 {name} filter sample (update + predict), thousands of "
                     f"instructions: p50 {st['p50']:.0f}, p99 {st['p99']:.0f}, max "
                     f"{st['max']:.0f}")
    for name, st, fst in (("float32", stats, f_stats), ("double", stats64, f_stats64)):
        worst = st["max"] + fst["max"]
        lines.append(f"# cortex-m4 {name} step + filter a sample, thousands of instructions: "
                     f"median {st['p50'] + fst['p50']:.0f}, worst {worst:.0f} (the two "
                     f"maxima): at least {worst / 168:.2f} ms at 168 MHz (one instruction a "
                     f"cycle at best) against the 10 ms sample")
    return lines


def main() -> int:
    import tempfile
    if not have_arm():
        print(f"{ARM_GCC} not found: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi")
        return 1
    version = _run([ARM_GCC, "--version"]).stdout.splitlines()[0]
    print(f"# {version}; -O2; entry linked alone with newlib libm/libc + libgcc")
    print("| target | entry | text | data | bss | crane-hinf code | stack (own frames) "
          "| calls outside |")
    print("|---|---|---|---|---|---|---|---|")
    status = 0
    with tempfile.TemporaryDirectory() as tmp:
        builds = [(t, t, "double", ENTRIES) for t in TARGETS]
        builds.append((f"{FLOAT32_TARGET} float32", FLOAT32_TARGET, "float", FLOAT32_ENTRIES))
        for label, target, precision, entries in builds:
            out = Path(tmp) / label.replace(" ", "-")
            objs, diags = compile_arm(target, out, precision)
            if diags.strip():
                print(f"{label}: compiler diagnostics:\n{diags}")
                status = 1
            for entry in entries:
                size = link_entry(target, objs, entry, out)
                stack = worst_stack(out, entry)
                ext = [e for e in stack["external"] if not e.startswith("__aeabi")]
                soft_double = soft_double_routines(out / f"{entry}.elf")
                if precision == "float" and soft_double:
                    print(f"{label} {entry}: soft-double calls {soft_double}")
                    status = 1
                print(f"| {label} | {entry} | {size['text']} | {size['data']} | "
                      f"{size['bss']} | {size['library_bytes']} | {stack['bytes']} B | "
                      f"{', '.join(ext)} |")
                print(f"#   deepest path: {' > '.join(stack['path'])}")
        for precision in ("double", "float"):
            sizes = work_struct_sizes(FLOAT32_TARGET, Path(tmp) / "work-sizes", precision)
            print(f"# {FLOAT32_TARGET} {precision}: work structs "
                  + ", ".join(f"{w} {sizes[w]} B" for w in WORK_STRUCTS))
        args = ("--exact", "--filter")
        native = native_closed_loop(Path(tmp) / "native", args)
        if have_qemu():
            n, diff = max_difference(native, aarch64_closed_loop(Path(tmp) / "qemu", args))
            print(f"# closed_loop --exact --filter: aarch64 under {QEMU} vs x86-64, "
                  f"{n} numbers, max |difference| = {diff:.3g}")
            status |= int(not diff <= 1e-12)
        else:
            print(f"# {QEMU_CC} / {QEMU} not found: qemu comparison skipped")
        if have_qemu_system():
            for target, board in BOARDS.items():
                emulated = cortex_m_closed_loop(target, Path(tmp) / f"{target}-qemu", args)
                n, diff = max_difference(native, emulated)
                ins = step_instructions(emulated)
                print(f"# closed_loop --exact --filter: {target} (bare metal, newlib) on "
                      f"{QEMU_SYSTEM} -M {board} vs x86-64, {n} numbers, "
                      f"max |difference| = {diff:.3g}; thousands of instructions (qemu "
                      f"-icount): control step median {ins['step_median']:.0f}, max "
                      f"{ins['step_max']:.0f}; filter sample mean {ins['filter_mean']:.0f}")
                status |= int(not diff <= CORTEX_M_TOL)
            native_f = native_closed_loop(Path(tmp) / "native-float", args, precision="float")
            emulated = cortex_m_closed_loop(FLOAT32_TARGET, Path(tmp) / "m4-float", args,
                                            precision="float")
            n, diff = max_difference(native_f, emulated)
            _, diff_d = max_difference(native, emulated)
            ins = step_instructions(emulated)
            print(f"# closed_loop --exact --filter all in float32: {FLOAT32_TARGET} on "
                  f"{QEMU_SYSTEM} -M {BOARDS[FLOAT32_TARGET]} vs the x86-64 float build, {n} "
                  f"numbers, max |difference| = {diff:.3g} (vs the double loop {diff_d:.3g}); "
                  f"thousands of instructions: control step median {ins['step_median']:.0f}, "
                  f"max {ins['step_max']:.0f}; filter sample mean {ins['filter_mean']:.0f}")
            status |= int(not (diff <= CORTEX_M_FLOAT_TOL and diff_d <= FLOAT_VS_DOUBLE_TOL))
            print("\n".join(_steps_on_m4(Path(tmp) / "m4-steps")))
        else:
            print(f"# {QEMU_SYSTEM} not found: the Cortex-M runs are skipped")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
