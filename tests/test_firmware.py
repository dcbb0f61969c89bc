"""Firmware targets (tests/firmware.py): the library builds warning-free for Cortex-M4
(single-precision FPU, doubles in software) and Cortex-M7 (double-precision FPU)
needing nothing outside <math.h> but memcpy / memset and the compiler runtime, the
control step's stack is bounded (no recursion, no dynamic frames), and the
closed-loop example built for aarch64 runs under qemu-user with the x86-64 results,
and built bare metal for the Cortex-M4 and M7 it runs on qemu-system-arm's boards with
the x86-64 results up to newlib's libm.

The toolchains come from Debian (``make firmware-check`` installs them); without
them these tests skip, and nothing is installed by the suite."""

import firmware
import pytest

needs_arm = pytest.mark.skipif(not firmware.have_arm(),
                               reason="arm-none-eabi-gcc not installed (make firmware-check "
                                      "installs gcc-arm-none-eabi libnewlib-arm-none-eabi)")
needs_qemu_system = pytest.mark.skipif(
    not firmware.have_qemu_system(),
    reason="arm-none-eabi-gcc / qemu-system-arm not installed (make firmware-check installs "
           "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
needs_qemu = pytest.mark.skipif(not firmware.have_qemu(),
                                reason="aarch64-linux-gnu-gcc / qemu-aarch64 not installed "
                                       "(make firmware-check installs gcc-aarch64-linux-gnu "
                                       "libc6-dev-arm64-cross qemu-user)")


@pytest.fixture(scope="module", params=sorted(firmware.TARGETS))
def arm_build(request, tmp_path_factory):
    if not firmware.have_arm():
        pytest.skip("arm-none-eabi-gcc not installed")
    out = tmp_path_factory.mktemp(request.param)
    objs, diags = firmware.compile_arm(request.param, out)
    return request.param, out, objs, diags


@needs_arm
def test_library_builds_warning_free(arm_build):
    target, _, objs, diags = arm_build
    assert diags.strip() == "", f"{target}: {diags}"
    assert len(objs) == len(firmware.library_c_sources())


@needs_arm
@pytest.mark.parametrize("entry", firmware.ENTRIES)
def test_one_step_links_alone_with_only_libm_outside(arm_build, entry):
    target, out, objs, _ = arm_build
    size = firmware.link_entry(target, objs, entry, out)
    stack = firmware.worst_stack(out, entry)
    outside = [e for e in stack["external"] if not firmware.ALLOWED_EXTERNAL.match(e)]
    assert outside == [], f"{target} {entry} calls {outside}"
    assert stack["dynamic"] == []  # every frame has a static size
    # plausibility, not a snapshot: the step's own code is a few kB, no static RAM
    assert 1000 < size["library_bytes"] <= size["text"] + size["data"]
    assert size["bss"] == 0
    assert 0 < stack["bytes"] < 16384 and stack["path"][0] == entry


@needs_arm
def test_work_struct_sizes_on_the_cortex_m4(tmp_path):
    """The instrument: crane_hinf_work holds no pointer, so its double size on the M4
    equals the x86-64 library's own crane_hinf_work_size(); in float every work struct
    is smaller, the step's about half."""
    from crane_ctrl import cbackend

    double = firmware.work_struct_sizes(firmware.FLOAT32_TARGET, tmp_path, "double")
    single = firmware.work_struct_sizes(firmware.FLOAT32_TARGET, tmp_path, "float")
    assert double["crane_hinf_work"] == cbackend.load_library().crane_hinf_work_size()
    assert all(single[w] < double[w] for w in firmware.WORK_STRUCTS), (single, double)
    assert 0.45 < single["crane_hinf_work"] / double["crane_hinf_work"] < 0.55


@needs_arm
def test_float32_entries_link_alone_without_soft_double(tmp_path):
    """The single-precision build for the Cortex-M4F: warning-free with its flags, and
    each entry (the step, the 6-state filter step, the offset-free filter's update and
    predict, the cable limits) linked alone pulls in no soft-double routine of libgcc,
    only libm, with a static stack; the double build's step, for contrast, does pull
    them in."""
    objs, diags = firmware.compile_arm(firmware.FLOAT32_TARGET, tmp_path, "float")
    assert diags.strip() == ""
    for entry in firmware.FLOAT32_ENTRIES:
        size = firmware.link_entry(firmware.FLOAT32_TARGET, objs, entry, tmp_path)
        assert firmware.soft_double_routines(tmp_path / f"{entry}.elf") == [], entry
        stack = firmware.worst_stack(tmp_path, entry)
        outside = [e for e in stack["external"] if not firmware.ALLOWED_EXTERNAL.match(e)]
        assert outside == [] and stack["dynamic"] == [], (entry, outside, stack["dynamic"])
        assert 1000 < size["library_bytes"] and 0 < stack["bytes"] < 16384
    dbl = tmp_path / "double"
    objs, _ = firmware.compile_arm(firmware.FLOAT32_TARGET, dbl)
    firmware.link_entry(firmware.FLOAT32_TARGET, objs, "crane_hinf_step", dbl)
    assert "__aeabi_dmul" in firmware.soft_double_routines(dbl / "crane_hinf_step.elf")


@needs_qemu
def test_closed_loop_on_aarch64_under_qemu_equals_x86(tmp_path):
    native = firmware.native_closed_loop(tmp_path, ("--exact", "--filter"), opt="-O1")
    emulated = firmware.aarch64_closed_loop(tmp_path, ("--exact", "--filter"), opt="-O1")
    a, b = firmware.trajectory_numbers(native), firmware.trajectory_numbers(emulated)
    assert len(a) == len(b) > 800
    assert max(abs(x - y) for x, y in zip(a, b)) <= 1e-12


@needs_qemu_system
@pytest.mark.parametrize("target", sorted(firmware.BOARDS))
def test_closed_loop_on_the_cortex_m_itself_equals_x86(target, tmp_path):
    """The library on the firmware's own instruction set: examples/closed_loop.c built
    bare metal for the Cortex-M4 (doubles in software) and M7 (double FPU) with the
    library's flags, run on qemu-system-arm's MPS2 board for it, gives the x86-64
    trajectory up to newlib's libm (last bits of sin / cos)."""
    emulated = firmware.cortex_m_closed_loop(target, tmp_path / target, ("--exact", "--filter"),
                                             opt="-O1")
    native = firmware.native_closed_loop(tmp_path / "native", ("--exact", "--filter"),
                                         opt="-O1")
    assert "# status counts: ok 1000," in emulated  # every step solved, none held
    n, diff = firmware.max_difference(native, emulated)
    assert n > 800
    assert diff <= firmware.CORTEX_M_TOL


@needs_qemu_system
@pytest.mark.parametrize("target", sorted(firmware.BOARDS))
def test_the_emulated_clock_counts_instructions(target, tmp_path):
    """The instrument behind the instruction counts of make firmware-check: over a loop
    of exactly 2 000 000 instructions the start file's clock (SysTick under qemu
    -icount shift=0) reads 2 000 000 ns, give or take the clock reads themselves and
    its 40 ns tick."""
    assert abs(firmware.clock_check(target, tmp_path) - 2_000_000) <= 1000


@needs_qemu_system
def test_the_whole_loop_in_float32_on_the_cortex_m4f(tmp_path):
    """examples/closed_loop.c --filter in single precision (step, filter and plant) on
    mps2-an386: every step solves, no fallback, the trajectory within
    CORTEX_M_FLOAT_TOL of the x86-64 float build's (newlib's float libm against
    glibc's) and within FLOAT_VS_DOUBLE_TOL of the double loop's; and it is float:
    it differs from the double loop by more than the double builds differ."""
    args = ("--exact", "--filter")
    emulated = firmware.cortex_m_closed_loop(firmware.FLOAT32_TARGET, tmp_path / "m4", args,
                                             opt="-O1", precision="float")
    assert "ok 1000, not converged 0" in emulated and "# filter fallbacks 0" in emulated
    native_f = firmware.native_closed_loop(tmp_path / "nf", args, opt="-O1", precision="float")
    native_d = firmware.native_closed_loop(tmp_path / "nd", args, opt="-O1")
    n, diff = firmware.max_difference(native_f, emulated)
    assert n == 901 and diff <= firmware.CORTEX_M_FLOAT_TOL, diff
    _, diff_d = firmware.max_difference(native_d, emulated)
    assert 1e-6 < diff_d <= firmware.FLOAT_VS_DOUBLE_TOL, diff_d


@needs_qemu_system
def test_float32_step_on_the_cortex_m4f_holds_its_documented_accuracy(tmp_path):
    """The single-precision build on the FPU it is for: the float32 step built bare
    metal for the Cortex-M4 (-Werror -Wdouble-promotion) and run on mps2-an386 along
    two scenarios' recorded inputs solves every one, within docs/c-library.md's bounds
    (tests/test_float32.py's) of the x86-64 double step on the same inputs."""
    from test_float32 import P_REL_BOUND, U_REL_BOUND

    from benchmarks import float32
    from crane_ctrl import bench
    from crane_ctrl.loop import Tuning
    from crane_ctrl.model import Params

    trace = tmp_path / "trace.bin"
    bench.write_step_trace(trace, Params(), Tuning(), names=["s1_right", "s8_swing_and_move"])
    rows, stats = firmware.cortex_m4_step_replay(trace, tmp_path / "m4", opt="-O1")
    assert stats["ok"] == len(rows)
    f64, _ = float32.replay(float32.build_double_timing(tmp_path, opt=["-O1"]), trace,
                            tmp_path / "f64.bin")
    errs = float32.open_loop_errors(rows, f64, float32.trace_lengths(trace))
    assert len(rows) == len(f64) == sum(e["steps"] for e in errs) > 1000
    assert sum(e["float_not_ok"] for e in errs) == 0
    assert max(e["P_rel_max"] for e in errs) <= P_REL_BOUND
    assert max(e["u_rel_max"] for e in errs) <= U_REL_BOUND


@needs_qemu_system
def test_float32_filter_on_the_cortex_m4f_holds_its_documented_accuracy(tmp_path):
    """The float32 offset-free filter (crane_dhkf update + predict) built bare metal for
    the Cortex-M4 and run on mps2-an386 along a closed loop's measurements and inputs:
    no failure, no fallback, within tests/test_float32.py's bounds of the x86-64 double
    filter on the same inputs, and really single precision."""
    import subprocess

    from test_float32 import FILTER_BOUNDS

    from benchmarks import float32
    from crane_ctrl.loop import LoopConfig

    lib = float32.build(tmp_path, shared=True, opt=["-O1"])
    loops = float32.closed_loop(lib, names=["s1_right", "s8_swing_and_move"],
                                config=LoopConfig(duration=3.0))
    trace = tmp_path / "filter_trace.bin"
    assert float32.write_filter_trace(trace, loops) == 600
    rows, stats = firmware.cortex_m4_filter_replay(trace, tmp_path / "m4", opt="-O1")
    exe = float32.build_filter_timing(tmp_path, "double", opt=["-O1"])
    subprocess.run([exe, trace, tmp_path / "f64.bin"], check=True, capture_output=True)
    e = float32.filter_dump_errors(rows, float32.read_filter_dump(tmp_path / "f64.bin"))
    assert stats["samples"] == e["samples"] == 600 and stats["failed"] == 0
    assert e["not_ok"] == 0 and e["fallback"] == 0
    z = e["z_err_max"]
    assert max(z[0], z[2]) <= FILTER_BOUNDS["position"] and z[4] <= FILTER_BOUNDS["angle"], z
    assert max(z[1], z[3], z[5]) <= FILTER_BOUNDS["velocity"], z
    assert max(z[6], z[7]) <= FILTER_BOUNDS["d"], z
    assert 1e-9 < e["P_rel_max"] <= FILTER_BOUNDS["P"], e
