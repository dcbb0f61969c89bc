"""Timing benchmark of the control-step paths, all measured in one run.

``make bench`` (``python -m benchmarks.bench [--quick] [--json FILE]`` from a
checkout) times, on the same operating points (consecutive samples of a
closed-loop trajectory):

- the linearisation (Eqs 33-34): naive SymPy ``lambdify`` (built by
  ``benchmarks/naive.py`` from ``derive.lagrange.derive()``, outside the package:
  the runtime never imports SymPy), CasADi with ``DM`` conversion (``model.linearize``), the
  zero-copy CasADi buffer (``fast.FastLinearizer``) and the C library;
- the Riccati solve (Eq 49): ``scipy.linalg.solve_continuous_are`` in the
  extended form (naive), ``hinf.solve_hinf_are`` warm and cold, and
  ``fast.FastRiccati`` (warm-started Newton-Kleinman + all checks);
- the whole control step (linearise + Riccati + gain), without and with the
  H-infinity Kalman filter update/predict, per backend;
- the control step in a pure C loop: ``examples/closed_loop.c`` built with the
  library's flags and timed by itself (``clock_gettime`` per call);
- the filter update + predict alone (Eqs 70-71): NumPy/LAPACK, fused CasADi (compiled
  to C by default, and in CasADi's VM), C; the same for the offset-free filter of the
  default loop (8 states: NumPy/LAPACK, fused, C);
- a 10 s closed loop (1000 samples, plant included) per backend: through
  ``loop.run_loop(controller=...)`` with the same plant (``LOOP_PLANT``) and filter
  for naive, reference and fast; the C backend's loop is ``cbackend.run_loop_c``
  (plant, filter and controller in C, one ctypes call per run).

Repetitions are interleaved across paths so that load changes hit all paths
alike; median, min and max of the per-call time are reported with the ratio
naive / path (speed-up) of the medians.
"""

import argparse
import contextlib
import datetime
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

# Small matrices: multithreaded BLAS only adds contention (7x slower SciPy CARE on a
# loaded 2-core machine). Effective only if NumPy is not imported yet (python -m).
_BLAS_PRESET = "numpy" in sys.modules
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.linalg as sla  # noqa: E402

from . import (  # noqa: E402
    __version__,  # noqa: E402
    fast,
    hinf,
    loop,
    model,
    outputs,
)
from .errors import CraneError  # noqa: E402
from .loop import HinfController, LoopConfig, Tuning, run_loop  # noqa: E402
from .model import Params  # noqa: E402


def _read(path) -> str | None:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


def cpu_info() -> dict:
    """CPU model, logical CPU count, current clock (MHz, per CPU as the kernel reports
    it) and frequency governor ("unavailable" where the kernel exposes no cpufreq,
    e.g. in most VMs: the hypervisor sets the clock)."""
    cpu, mhz = "unknown", []
    for line in (_read("/proc/cpuinfo") or "").splitlines():
        if line.startswith("model name") and cpu == "unknown":
            cpu = line.split(":", 1)[1].strip()
        elif line.startswith("cpu MHz"):
            mhz.append(float(line.split(":", 1)[1]))
    governors = sorted({g for g in (_read(f"/sys/devices/system/cpu/cpu{i}/cpufreq/"
                                         "scaling_governor") for i in range(os.cpu_count() or 1))
                        if g})
    return {"cpu": cpu, "cpus": os.cpu_count(), "cpu_mhz": mhz,
            "governor": ",".join(governors) if governors else "unavailable"}


def load_average():
    """The 1, 5 and 15 min load averages, or None where the OS has none."""
    return [round(v, 2) for v in os.getloadavg()] if hasattr(os, "getloadavg") else None


def machine_info() -> dict:
    """CPU (model, clock, governor), platform, library versions, BLAS threads and load."""
    import casadi

    return {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "platform": platform.platform(), "python": platform.python_version(),
            **cpu_info(), "numpy": np.__version__, "scipy": scipy.__version__,
            "casadi": casadi.__version__,
            "blas_threads": ("as imported before the benchmark" if _BLAS_PRESET else
                             os.environ.get("OPENBLAS_NUM_THREADS")),
            "load_average": load_average()}


def machine_lines(info) -> list:
    """The benchmark's header: what ran, on what, under which load."""
    mhz = info["cpu_mhz"]
    clock = (f"{min(mhz):.0f}-{max(mhz):.0f} MHz" if mhz and min(mhz) != max(mhz) else
             f"{mhz[0]:.0f} MHz" if mhz else "clock unknown")
    return [f"crane-hinf benchmark  {info['date']}  {info['platform']}",
            f"CPU {info['cpu']}, {info['cpus']} logical CPUs, {clock}, frequency governor "
            f"{info['governor']}; load average (1, 5, 15 min) {info['load_average']}",
            f"numpy {info['numpy']}  scipy {info['scipy']}  casadi {info['casadi']}  "
            f"python {info['python']}  BLAS threads {info['blas_threads']}"]


# -- the naive baseline -------------------------------------------------------------
def naive_riccati(A, B, tuning, rho=None):
    """P of Eq 49 by scipy.linalg.solve_continuous_are in the extended form."""
    rho = tuning.rho if rho is None else rho
    k = tuning.L.shape[1]
    R = np.zeros((2 + k, 2 + k))
    R[:2, :2] = (tuning.r / 2.0) * np.eye(2)
    R[2:, 2:] = -(rho**2) * np.eye(k)
    return sla.solve_continuous_are(A, np.hstack([B, tuning.L]), tuning.Q, R)


class NaiveController:
    """lambdify Jacobians + solve_continuous_are every sample (no checks, no warm start)."""

    name = "naive"

    def __init__(self, params, tuning, lin):
        self.p = params.vector()
        self.tuning = tuning
        self.lin = lin
        self.K = self.P = None
        self.failures, self.stats = [], {}

    def step(self, x_hat, u_prev, x_d, u_ff, k=0, t=0.0):
        A, B = self.lin(x_hat, u_prev, self.p)
        self.P = naive_riccati(A, B, self.tuning)
        self.K = (B.T @ self.P) / self.tuning.r
        return u_ff - self.K @ (x_hat - x_d)


def c_backend():
    """(module, None) or (None, reason)."""
    try:
        from . import cbackend

        cbackend.load_library()
        return cbackend, None
    except Exception as exc:  # any build/import problem: report it, benchmark the rest
        return None, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


def pure_c_example(cb, runs: int = 3, before_each=None) -> dict:
    """Build examples/closed_loop.c against the library sources with the library's
    flags, run it ``runs`` times (true state, scenario s1_right, 1000 steps) and
    parse its own clock_gettime timing: {"median_us": [...], "mean_us": [...],
    "max_us": [...], "opt": flags} per run, or {"error": reason}. With
    ``before_each`` (a callable returning a number), it is called right before each
    run and its values are returned as "before": [...]."""
    import re
    import subprocess
    import tempfile

    from . import cbuild
    from .errors import CBackendError

    try:
        cc = cbuild.compiler()
    except CBackendError:
        return {"error": "no C compiler"}
    opt = cbuild.flags()["opt"]
    srcs = [str(s) for s in cbuild.sources() if s.suffix == ".c"]
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    example = Path(__file__).resolve().parent.parent / "examples" / "closed_loop.c"
    if not example.exists():
        return {"error": f"{example} not found (run the benchmark from a source checkout)"}
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "closed_loop"
        cmd = [cc, *cbuild.flags()["warn"], *opt, *incs, str(example), *srcs, "-o", str(exe),
               "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            errs = [ln for ln in proc.stderr.splitlines() if "error" in ln] or ["?"]
            return {"error": f"building examples/closed_loop.c failed: {errs[0]}"}
        out = {"median_us": [], "mean_us": [], "max_us": [], "opt": " ".join(opt)}
        if before_each is not None:
            out["before"] = []
        pat = re.compile(r"median ([0-9.]+) us, mean ([0-9.]+) us, max ([0-9.]+) us")
        for _ in range(runs):
            if before_each is not None:
                out["before"].append(before_each())
            run = subprocess.run([str(exe)], capture_output=True, text=True)
            m = pat.search(run.stdout)
            if run.returncode != 0 or m is None:
                return {"error": f"example failed (exit {run.returncode})"}
            for key, val in zip(("median_us", "mean_us", "max_us"), m.groups()):
                out[key].append(float(val))
        return out


def write_step_trace(path, params, tuning, names=None, config=None,
                     planned: bool = False) -> int:
    """The controller's inputs along the closed loops of the built-in scenarios
    (``config``, default ``LoopConfig()``: filter estimate in the loop), for
    ``benchmarks/step_timing.c``: Q (36), L (36, padded), r, rho, nL, p (4) as
    doubles, the number of scenarios (int32), then per scenario its number of
    samples (int32) and per sample x_hat (6), u_prev (2), x_d (6), u_ff (2).
    Each loop follows the scenario's setpoint step (the paper's experiment), or with
    ``planned`` its minimum-time planned move under the default config's [planner]
    and cable geometry (``make sim``'s main runs; planned here, no plan cache).
    Returns the number of samples written."""
    from . import config as config_mod
    from . import scenarios
    from .experiment import run_scenario, scenario_reference

    L = np.zeros((6, 6))
    L[:, :tuning.L.shape[1]] = tuning.L
    head = np.concatenate([tuning.Q.ravel(order="F"), L.ravel(order="F"),
                           [tuning.r, tuning.rho, tuning.L.shape[1]], params.vector()])
    chunks, total = [], 0
    default = config_mod.load(None) if planned else None
    for sc in scenarios.get(names):
        if planned:
            loop_cfg = config or default.loop
            ref = scenario_reference(sc, params, default.geom, loop_cfg,
                                     {**default.raw.get("planner", {}), "reference": "mintime"})
            run = run_scenario(sc, params=params, tuning=tuning, config=loop_cfg,
                               reference=ref, geom=default.geom).run
        else:
            run = run_scenario(sc, params=params, tuning=tuning, config=config).run
        u_prev = np.vstack([run.u_ff[:1], run.u[:-1]])
        rows = np.hstack([run.x_hat, u_prev, run.x_d, run.u_ff])
        chunks.append(rows)
        total += len(rows)
    with open(path, "wb") as fh:
        fh.write(head.astype("<f8").tobytes())
        fh.write(np.int32(len(chunks)).tobytes())
        for rows in chunks:
            fh.write(np.int32(len(rows)).tobytes())
            fh.write(np.ascontiguousarray(rows, dtype="<f8").tobytes())
    return total


PERCENTILE_STEPS = 100_000  # issue 22: >= 1e5 warm steps, move starts included
PERCENTILE_REPEATS = 4      # each input stepped K times: the minimum is the step's own time


def realtime_prefix() -> tuple[list, str]:
    """The command prefix that runs a timing program pinned to one CPU at a real-time
    priority (``chrt -f 1 taskset -c CPU``, the last CPU this process may use), and a
    description; the parts that are missing or not permitted are left out and named."""
    import shutil
    import subprocess

    prefix, notes = [], []
    if shutil.which("chrt"):
        ok = subprocess.run(["chrt", "-f", "1", "true"], capture_output=True).returncode == 0
        if ok:
            prefix += ["chrt", "-f", "1"]
        else:
            notes.append("chrt -f not permitted")
    else:
        notes.append("no chrt")
    if shutil.which("taskset") and hasattr(os, "sched_getaffinity"):
        prefix += ["taskset", "-c", str(max(os.sched_getaffinity(0)))]
    else:
        notes.append("no taskset")
    desc = " ".join(prefix) if prefix else "no pinning, normal priority"
    return prefix, desc + (f" ({', '.join(notes)})" if notes else "")


def _parse_kv(stdout: str) -> dict:
    """The key=value line of benchmarks/step_timing.c / step_cap.c as floats."""
    out = {}
    for line in stdout.splitlines():
        if "=" in line and not line.startswith("#"):
            for kv in line.split():
                k, v = kv.split("=")
                out[k] = float(v)
    return out


def pure_c_percentiles(min_steps: int = PERCENTILE_STEPS, max_iter: int = 0,
                       repeats: int = PERCENTILE_REPEATS, names=None,
                       realtime: bool = True, opt=None, planned: bool = False) -> dict:
    """The percentile run: build ``benchmarks/step_timing.c`` and ``benchmarks/step_cap.c``
    with the library's flags and run them on the traces of the built-in scenarios
    (:func:`write_step_trace`, ``names`` None: all 8; their setpoint steps, or with
    ``planned`` their minimum-time planned moves).

    step_timing: p50/p99/p99.9/max of ``crane_hinf_step`` over at least ``min_steps``
    warm steps (move starts included), each input stepped ``repeats`` times from the
    same P and work struct, the traces cycled (each input timed in every pass): the
    first call's time (the loop's view, keys ``p50`` ...), the minimum over one pass's
    back-to-back repeats (``rep_p50`` ...) and the step's own time (``own_p50`` ...: per
    input the minimum over all its calls, every repeat of every pass; ``inputs`` distinct
    inputs; ``mismatch`` counts repeats whose u or P differed bitwise, expected 0), the count
    above 10x the median, status counts, the cold start timed separately.
    step_cap: the operation counts per step along one pass and the documented cap of
    one warm call at ``max_iter`` (``cap_us``, with the blocks' own times).
    With ``realtime``, both run under :func:`realtime_prefix` where permitted. ``opt``:
    the optimisation flags (default the library's, csrc/flags.mk).

    Returns the parsed key=value lines (times in us) plus ``iterations`` (histogram),
    ``factorisations`` (histogram), ``opt``, ``sched``, or {"error": reason}."""
    import subprocess
    import tempfile

    from . import cbuild
    from .errors import CBackendError

    try:
        cc = cbuild.compiler()
    except CBackendError:
        return {"error": "no C compiler"}
    bench_dir = Path(__file__).resolve().parent.parent / "benchmarks"
    if not (bench_dir / "step_timing.c").exists():
        return {"error": f"{bench_dir / 'step_timing.c'} not found (run the benchmark from a "
                         f"source checkout)"}
    opt, warn = cbuild.flags()["opt"] if opt is None else list(opt), cbuild.flags()["warn"]
    srcs = [s for s in cbuild.sources() if s.suffix == ".c"]
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    prefix, sched = realtime_prefix() if realtime else ([], "not requested")
    out = {"opt": " ".join(opt), "sched": sched}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        timing, cap, trace = tmp / "step_timing", tmp / "step_cap", tmp / "trace.bin"
        # step_cap includes csrc/crane_hinf.c itself (it times the step's static blocks)
        builds = {timing: [bench_dir / "step_timing.c", *srcs],
                  cap: [bench_dir / "step_cap.c", *[s for s in srcs if s.name != "crane_hinf.c"]]}
        for exe, files in builds.items():
            extra = ["-DCRANE_OP_COUNTS"] if exe == cap else []
            proc = subprocess.run([cc, *warn, *opt, *extra, *incs, *map(str, files), "-o",
                                   str(exe), "-lm"], capture_output=True, text=True)
            if proc.returncode != 0:
                errs = [ln for ln in proc.stderr.splitlines() if "error" in ln] or ["?"]
                return {"error": f"building benchmarks/{exe.name}.c failed: {errs[0]}"}
        write_step_trace(trace, Params(), Tuning(), names=names, planned=planned)
        runs = {timing: [str(trace), str(min_steps), str(max_iter), "-", str(repeats)],
                cap: [str(trace), str(max_iter)]}
        for exe, args in runs.items():
            run = subprocess.run([*prefix, str(exe), *args], capture_output=True, text=True)
            if run.returncode != 0:
                return {"error": f"{exe.name} failed (exit {run.returncode}): "
                                 f"{run.stderr.strip()[:200]}"}
            out.update(_parse_kv(run.stdout))
            for line in run.stdout.splitlines():
                for key, head in (("iterations", "# iterations per step:"),
                                  ("factorisations", "# factorisations per step:")):
                    if line.startswith(head):
                        out[key] = line.split(":", 1)[1].strip()
    return out


def hkf_module():
    """crane_ctrl.hkf, or None if it cannot be imported."""
    try:
        from . import hkf
        return hkf
    except Exception:
        return None


# -- timing --------------------------------------------------------------------------
def _stats(samples):
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples),
            "n": len(samples)}


def time_interleaved(paths: dict, reps: int, per: int) -> dict:
    """paths: name -> callable running ``per`` calls; returns name -> stats of s/call."""
    samples = {name: [] for name in paths}
    for fn in paths.values():  # warm-up
        fn()
    for _ in range(reps):
        for name, fn in paths.items():
            tic = time.perf_counter()
            fn()
            samples[name].append((time.perf_counter() - tic) / per)
    return {name: _stats(s) for name, s in samples.items()}


def operating_points(params, tuning, n):
    """n consecutive samples (x_hat, u_prev, x_d, u_ff) from the start of a transfer."""
    from .refs import Setpoint

    ref = Setpoint(0.3, 0.2, params)
    cfg = LoopConfig(duration=n * 0.01, state_source="true", offset_free=False,
                     tension_projection=False)
    res = run_loop(ref, np.array([0.0, 0, 0, 0, 0.05, 0]), params=params, tuning=tuning,
                   config=cfg, controller=fast.FastHinfController(params, tuning))
    u_prev = np.vstack([res.u_ff[:1], res.u[:-1]])
    return [(res.x[i].copy(), u_prev[i].copy(), res.x_d[i].copy(), res.u_ff[i].copy())
            for i in range(n)]


#: The plant of every Python closed loop in the benchmark (naive, reference, fast), so
#: that the loops differ only in their controller: ``fast.FastPlant`` is
#: ``plant.Plant``'s RK4 graph through a buffer, the same states bit for bit.
LOOP_PLANT = fast.FastPlant


@contextlib.contextmanager
def plant_class(cls):
    """Context: run_loop uses plant class ``cls`` whatever the backend (restored after)."""
    saved = loop.Plant, loop.FastPlant
    loop.Plant = loop.FastPlant = cls  # whichever plant the loop's backend picks
    try:
        yield
    finally:
        loop.Plant, loop.FastPlant = saved


def filter_paths(params, pts, hkf, cb) -> dict:
    """name -> callable running update + predict of one filter along ``pts`` (the
    estimate reset to the trajectory each sample, as in the step + filter paths): the
    Python filter on its NumPy/LAPACK path and fused (one CasADi call each), and the
    C filter ``cbackend.CHKF`` when the library is there."""
    filters = {"hkf NumPy/LAPACK (fused=False)":
               hkf.HInfKalmanFilter(params, pts[0][0], Ts=0.01, fused=False),
               "hkf fused CasADi (default)": hkf.HInfKalmanFilter(params, pts[0][0], Ts=0.01),
               "hkf fused, VM (compiled=False)":
               hkf.HInfKalmanFilter(params, pts[0][0], Ts=0.01, compiled=False)}
    if cb is not None and hasattr(cb, "CHKF"):
        filters["C (cbackend.CHKF)"] = cb.CHKF(params, pts[0][0], Ts=0.01)

    def reset(filt, x):
        filt.x_hat = x.copy()
    return _filter_passes(filters, pts, hkf, reset)


def _filter_passes(filters: dict, pts, hkf, reset) -> dict:
    """name -> callable: one pass of each filter's update + predict along ``pts`` with
    the same seeded measurements, then ``reset(filt, x)`` to the trajectory's state."""
    rng = np.random.default_rng(1)
    std = hkf.FilterSettings().meas_noise_std
    ys = [hkf.measure(x, rng, std) for x, _, _, _ in pts]

    def path(filt):
        def go():
            for k, ((x, u, _, _), y) in enumerate(zip(pts, ys)):
                filt.update(y, k)
                filt.predict(u)
                reset(filt, x)
        return go
    return {name: path(f) for name, f in filters.items()}


#: The offset-free filter's table: its NumPy path is the base.
OFFSET_FREE_BASE = "dhkf NumPy/LAPACK (fused=False)"


def offset_free_filter_paths(params, pts, hkf, cb) -> dict:
    """:func:`filter_paths` for the filter of the default loop (``loop.offset_free``):
    ``offsetfree.DisturbanceFilter`` on its NumPy/LAPACK path and fused, and the C
    ``cbackend.CDisturbanceFilter``; z_hat reset to [x, 0] each sample (with d_hat
    kept, the jumps of the resets from the end of the points back to their start fed
    it, until ||A Ts||_1 passed the Taylor bound and predict took SciPy's expm)."""
    from .offsetfree import DisturbanceFilter

    x0, d0 = pts[0][0], np.zeros(2)
    filters = {OFFSET_FREE_BASE: DisturbanceFilter(params, x0, Ts=0.01, fused=False),
               "dhkf fused CasADi (default)": DisturbanceFilter(params, x0, Ts=0.01)}
    if cb is not None and hasattr(cb, "CDisturbanceFilter"):
        filters["C (cbackend.CDisturbanceFilter)"] = cb.CDisturbanceFilter(params, x0, Ts=0.01)

    def reset(filt, x):
        filt.z_hat = np.concatenate((x, d0))
    return _filter_passes(filters, pts, hkf, reset)


def _ratio_table(title, res, base="naive"):
    lines = [f"\n{title}", f"  {'path':<34}{'median':>12}{'min':>12}{'max':>12}"
             f"{'speed-up':>10}" + ("" if base == "naive" else f"  (vs {base})")]
    b = res.get(base, {}).get("median")
    for name, s in res.items():
        ratio = b / s["median"] if b else float("nan")
        s["speedup_vs_naive" if base == "naive" else "speedup_vs_base"] = ratio
        lines.append(f"  {name:<34}{_fmt(s['median']):>12}{_fmt(s['min']):>12}"
                     f"{_fmt(s['max']):>12}{ratio:>9.1f}x")
    return "\n".join(lines)


def _fmt(sec):
    if sec >= 0.1:
        return f"{sec:.3f} s"
    if sec >= 1e-4:
        return f"{sec * 1e3:.3f} ms"
    return f"{sec * 1e6:.2f} us"


#: The fast path's name in the tables, and its CasADi-VM variant (step + filter table).
FAST = "fast (fast.FastHinfController)"
FAST_VM = "fast, VM (compiled=False)"


@dataclass
class _Setup:
    """What every timing phase of :func:`run` shares (one run, one set of points)."""

    params: Params
    tuning: Tuning
    pts: list          # operating points (x, u_prev, x_d, u_ff)
    reps: int          # repetitions of the per-call phases
    loop_reps: int     # repetitions of the closed loops
    cb: object         # crane_ctrl.cbackend, or None
    hkf: object        # crane_ctrl.hkf, or None
    naive_lin: object  # lin(x, u, p) -> (A, B) of the naive path
    out: object        # print-like

    @property
    def n_pts(self) -> int:
        return len(self.pts)

    def kinds(self) -> list:
        """The control-step paths, naive first (the ratios' base)."""
        kinds = ["naive", "reference (loop.HinfController)", FAST]
        return kinds + (["C (cbackend.CHinfController)"] if self.cb is not None else [])

    def controller(self, kind):
        if kind == "naive":
            return NaiveController(self.params, self.tuning, self.naive_lin)
        if kind == "reference (loop.HinfController)":
            return HinfController(self.params, self.tuning)
        if kind == FAST:
            return fast.FastHinfController(self.params, self.tuning)
        return self.cb.CHinfController(self.params, self.tuning)


def run(quick=False, out=print, *, naive_linearizer) -> dict:
    """Time every path; ``naive_linearizer() -> lin(x, u, p) -> (A, B)`` builds the naive
    baseline's SymPy Jacobians (benchmarks/naive.py: the runtime never imports SymPy)."""
    params, tuning = Params(), Tuning()
    n_pts, reps = (40, 3) if quick else (200, 11)
    info = machine_info()
    for line in machine_lines(info):
        out(line)
    out(f"{n_pts} operating points, {reps} repetitions{' (quick)' if quick else ''}; "
        "every ratio below is to the naive path measured in this run")
    pts = operating_points(params, tuning, n_pts)
    cb, why = c_backend()
    if cb is None:
        out(f"C backend not available: {why}")
    hkf = hkf_module()
    if hkf is None:
        out("H-infinity Kalman filter (crane_ctrl.hkf) not available: steps without filter only")
    setup = _Setup(params, tuning, pts, reps, 1 if quick else 3, cb, hkf, naive_linearizer(),
                   out)
    results = {"machine": info, "quick": quick, "n_points": n_pts, "repetitions": reps,
               "c_backend": None if cb else why}
    results["linearize"] = _time_linearisation(setup)
    results["riccati"], results["riccati_check"] = _time_riccati(setup)
    results["step"] = _time_steps(setup)
    if hkf is not None:
        results["step_filter"], results["fast_evaluation"] = _time_steps_with_filter(setup)
        results["filter"] = time_interleaved(filter_paths(params, pts, hkf, cb), reps, n_pts)
        out(_ratio_table("Filter update + predict alone (Eqs 70-71)", results["filter"],
                         base="hkf NumPy/LAPACK (fused=False)"))
        results["filter_offset_free"] = time_interleaved(
            offset_free_filter_paths(params, pts, hkf, cb), reps, n_pts)
        out(_ratio_table("Offset-free filter (8 states, the default loop's) update + "
                         "predict alone", results["filter_offset_free"],
                         base=OFFSET_FREE_BASE))
    if cb is not None:
        results["c_call_overhead"] = _time_c_call_overhead(setup)
    results["closed_loop"] = _time_closed_loops(setup)
    results["machine"]["load_average_end"] = load_average()
    out(f"  load average at the end of the Python timings: "
        f"{results['machine']['load_average_end']}")
    out(f"  every Python loop: plant {LOOP_PLANT.__module__}.{LOOP_PLANT.__name__}, filter "
        "hkf.HInfKalmanFilter (fused); only the controller differs. C is "
        "cbackend.run_loop_c (plant, filter and controller in C, one call per run)")
    if cb is not None:
        _time_pure_c(setup, results, quick)
    return results


def _time_linearisation(setup: _Setup) -> dict:
    """1. The linearisation (Eqs 33-34) per call: naive, CasADi DM, CasADi buffer, C."""
    p = setup.params.vector()
    flin = fast.FastLinearizer(setup.params)
    xs = [(x, u) for x, u, _, _ in setup.pts]
    naive_lin = setup.naive_lin
    paths = {
        "naive": lambda: [naive_lin(x, u, p) for x, u in xs],
        "casadi DM (model.linearize)": lambda: [model.linearize(x, u, p) for x, u in xs],
        "casadi buffer (fast)": lambda: [flin(x, u) for x, u in xs],
    }
    if setup.cb is not None:
        import ctypes
        lib = setup.cb.load_library()
        Ac = np.zeros((6, 6), order="F")
        Bc = np.zeros((6, 2), order="F")
        pc = np.array(p)
        pa, pb, pp = (ctypes.c_void_p(a.ctypes.data) for a in (Ac, Bc, pc))
        cx = [(np.array(x), np.array(u)) for x, u in xs]
        cx = [(ctypes.c_void_p(x.ctypes.data), ctypes.c_void_p(u.ctypes.data), x, u)
              for x, u in cx]
        paths["C (crane_hinf_linearize, ctypes)"] = lambda: [
            lib.crane_hinf_linearize(x, u, pp, pa, pb) for x, u, _, _ in cx]
    res = time_interleaved(paths, setup.reps, setup.n_pts)
    setup.out(_ratio_table("Linearisation (A, B), per call", res))
    return res


def _time_riccati(setup: _Setup):
    """2. The Riccati solve (Eq 49), warm-started from the previous sample's solution;
    returns (timings, FastRiccati's accuracy against SciPy)."""
    tuning, p = setup.tuning, setup.params.vector()
    AB = [tuple(np.array(m) for m in model.linearize(x, u, p)) for x, u, _, _ in setup.pts]
    Pref = [naive_riccati(A, B, tuning) for A, B in AB]
    warm = [Pref[0]] + Pref[:-1]
    fr = fast.FastRiccati(tuning.Q, tuning.r, tuning.L)
    Q, r, rho, L = tuning.Q, tuning.r, tuning.rho, tuning.L
    paths = {
        "naive": lambda: [naive_riccati(A, B, tuning) for A, B in AB],
        "hinf.solve_hinf_are cold (SciPy+checks)": lambda: [
            hinf.solve_hinf_are(A, B, Q, r=r, rho=rho, L=L) for A, B in AB],
        "hinf.solve_hinf_are warm (Newton)": lambda: [
            hinf.solve_hinf_are(A, B, Q, r=r, rho=rho, L=L, P_warm=W)
            for (A, B), W in zip(AB, warm)],
        "fast.FastRiccati warm (NumPy Newton)": lambda: [
            fr.solve(A, B, W, rho) for (A, B), W in zip(AB, warm)],
    }
    if setup.cb is not None:
        cr = setup.cb.CRiccati(tuning)
        paths["C (crane_hinf_riccati, ctypes)"] = lambda: [
            cr.solve(A, B, W) for (A, B), W in zip(AB, warm)]
    res = time_interleaved(paths, setup.reps, setup.n_pts)
    fails = sum(fr.solve(A, B, W, rho) is None for (A, B), W in zip(AB, warm))
    err = max(float(np.abs(fr.solve(A, B, W, rho)[0] - Pr).max() / np.abs(Pr).max())
              for (A, B), W, Pr in zip(AB, warm, Pref))
    setup.out(_ratio_table("Riccati solve (Eq 49), per call", res))
    setup.out(f"  FastRiccati vs solve_continuous_are: max rel. error {err:.2e}, "
              f"{fails} non-converged of {setup.n_pts}")
    return res, {"fast_fallbacks": fails, "max_rel_err_vs_scipy": err}


def _time_steps(setup: _Setup) -> dict:
    """3. The whole control step (linearise + Riccati + gain), sequential through the
    points (a real warm start), true state."""
    ctrls = {kd: setup.controller(kd) for kd in setup.kinds()}
    for c in ctrls.values():
        x, u, xd, uf = setup.pts[0]
        c.step(x, u, xd, uf, 0)

    def step_path(c):
        def go():
            for k, (x, u, xd, uf) in enumerate(setup.pts):
                c.step(x, u, xd, uf, k)
        return go
    res = time_interleaved({kd: step_path(c) for kd, c in ctrls.items()}, setup.reps,
                           setup.n_pts)
    setup.out(_ratio_table("Control step (linearise + Riccati + gain), true state", res))
    return res


def _time_steps_with_filter(setup: _Setup) -> dict:
    """3b. Filter update, control step on its estimate, filter predict, per sample; the
    estimate is reset to the trajectory after each sample (the same for every path).
    The C backend runs the C filter (cbackend.CHKF), the others hkf.py's. The fast
    path runs its fused calls compiled to C when it can (``evaluation``); it is also
    timed in CasADi's VM (``compiled=False``, step and filter) for comparison."""
    hkf, cb = setup.hkf, setup.cb

    def filt_path(c, kind):
        if kind == FAST_VM:
            c = fast.FastHinfController(setup.params, setup.tuning, compiled=False)
            filt = hkf.HInfKalmanFilter(setup.params, setup.pts[0][0], Ts=0.01, compiled=False)
        elif kind.startswith("C ") and hasattr(cb, "CHKF"):
            filt = cb.CHKF(setup.params, setup.pts[0][0], Ts=0.01)
        else:
            filt = hkf.HInfKalmanFilter(setup.params, setup.pts[0][0], Ts=0.01)
        if kind == FAST:
            evaluation["step"], evaluation["filter"] = c.evaluation, filt.evaluation
        rng = np.random.default_rng(0)
        ys = [hkf.measure(x, rng, filt.settings.meas_noise_std) for x, _, _, _ in setup.pts]

        def go():
            for k, ((x, u, xd, uf), y) in enumerate(zip(setup.pts, ys)):
                xh = filt.update(y, k)
                u_new = c.step(xh, u, xd, uf, k)
                filt.predict(u_new)
                filt.x_hat = x.copy()  # stay on the trajectory (same for every path)
        return go
    evaluation = {}
    kinds = setup.kinds()
    kinds.insert(kinds.index(FAST) + 1, FAST_VM)
    res = time_interleaved({kd: filt_path(None if kd == FAST_VM else setup.controller(kd), kd)
                            for kd in kinds}, setup.reps, setup.n_pts)
    setup.out(_ratio_table("Control step + filter update/predict", res))
    setup.out(f"  fast path: step {evaluation['step']}, filter {evaluation['filter']}")
    return res, evaluation


def _time_c_call_overhead(setup: _Setup) -> dict:
    """The Python side of one C step along the same points: ``CHinfController.step``
    through its two hot-call paths (``call="extension"``: the ``_pystep`` extension
    copies the inputs and calls ``crane_hinf_step_block``; ``call="ctypes"``: one NumPy
    concatenation and one ctypes call), the bare ctypes call of ``crane_hinf_step_block``
    (one prebuilt pointer), the bare classic call of ``crane_hinf_step`` (its 12 prebuilt
    pointer arguments), inputs already in place for both, and a 0-argument library call
    (the ctypes floor). Each path has its own controller, warm from its own previous P
    (so the C work is the same). The C work itself is estimated as the bare block call
    minus the 0-argument call; a path's Python -> C overhead is its step minus that. Per
    call: the per-sample mean of each repetition (perf_counter_ns, a vDSO clock: ~50 ns
    per reading, the same in each path); the median and the minimum over the repetitions
    of one run, with the load average."""
    cb, pts = setup.cb, setup.pts
    lib = cb.load_library()
    ext, reason = cb.pystep_module()
    paths = {"step_ctypes_us": cb.CHinfController(setup.params, setup.tuning, call="ctypes")}
    if ext is not None:
        paths["step_extension_us"] = cb.CHinfController(setup.params, setup.tuning,
                                                        call="extension")
    block, classic = (cb.CHinfController(setup.params, setup.tuning) for _ in range(2))
    for c in (*paths.values(), block, classic):
        c.step(*pts[0], 0)
    block_fn, block_ref = block._step_c, block._block_ref
    classic_fn, classic_args = cb._raw_entry(lib, "crane_hinf_step"), classic._args
    null = cb._raw_entry(lib, "crane_hinf_work_size")
    clock = time.perf_counter_ns
    keys = (*paths, "block_call_us", "classic_call_us", "null_call_us")
    samples = {key: [] for key in keys}
    load = load_average()
    for _ in range(setup.reps):
        tot = dict.fromkeys(keys, 0)
        for k, (x, u, xd, uf) in enumerate(pts):
            for key, ctrl in paths.items():
                tic = clock()
                ctrl.step(x, u, xd, uf, k)
                tot[key] += clock() - tic
            np.concatenate((x, u, xd, uf), out=block._head)
            tic = clock()
            block_fn(block_ref)
            tot["block_call_us"] += clock() - tic
            np.concatenate((x, u, xd, uf), out=classic._head)
            tic = clock()
            classic_fn(*classic_args)
            tot["classic_call_us"] += clock() - tic
            tic = clock()
            null()
            tot["null_call_us"] += clock() - tic
        for key in keys:
            samples[key].append(tot[key] / len(pts) / 1e3)
    res = {key: statistics.median(v) for key, v in samples.items()}
    res.update({f"{key[:-3]}_min_us": min(v) for key, v in samples.items()})
    res["step_us"] = res.get("step_extension_us", res["step_ctypes_us"])  # the default path
    res["call_path"] = "extension" if ext is not None else "ctypes"
    res["extension_note"] = reason
    res["c_work_us"] = res["block_call_us"] - res["null_call_us"]
    res["block_saving_us"] = res["classic_call_us"] - res["block_call_us"]
    for path in ("ctypes", "extension"):
        if f"step_{path}_us" in res:
            res[f"overhead_{path}_us"] = res[f"step_{path}_us"] - res["c_work_us"]
    res["load_average"] = load
    ext_line = (f"through the _pystep extension {res['step_extension_us']:.2f} / "
                f"{res['step_extension_min_us']:.2f} us, " if ext is not None
                else f"(the _pystep extension is not available: {reason}) ")
    setup.out(f"\nC step from Python, per call (median / minimum over {setup.reps} x "
              f"{len(pts)} samples, load {load}): CHinfController.step {ext_line}through "
              f"ctypes {res['step_ctypes_us']:.2f} / {res['step_ctypes_min_us']:.2f} us; bare "
              f"ctypes call of crane_hinf_step_block (1 argument) "
              f"{res['block_call_us']:.2f} / {res['block_call_min_us']:.2f} us; of the "
              f"classic crane_hinf_step (12 arguments) {res['classic_call_us']:.2f} / "
              f"{res['classic_call_min_us']:.2f} us (the block saves "
              f"{res['block_saving_us']:.2f} us); a 0-argument ctypes call "
              f"{res['null_call_us']:.2f} / {res['null_call_min_us']:.2f} us")
    if ext is not None:
        ratio = res["overhead_extension_us"] / res["overhead_ctypes_us"]
        res["overhead_ratio"] = ratio
        setup.out(f"  Python -> C overhead (step minus the C work, {res['c_work_us']:.2f} us = "
                  f"bare block call minus a 0-argument call; medians): ctypes "
                  f"{res['overhead_ctypes_us']:.2f} us, extension "
                  f"{res['overhead_extension_us']:.2f} us ({ratio:.2f}x; target 'halved': "
                  f"{'met' if ratio <= 0.5 else 'NOT met'})")
    return res


def _time_closed_loops(setup: _Setup) -> dict:
    """4. A 10 s closed loop (1000 samples, plant included) per path and state source."""
    from .refs import Setpoint

    params, tuning, cb = setup.params, setup.tuning, setup.cb
    ref = Setpoint(0.3, 0.2, params)
    x0 = np.array([0.0, 0, 0, 0, 0.05, 0])
    out = {}
    for src in ["true"] + (["estimate"] if setup.hkf is not None else []):
        # the paper's loop (no offset-free estimate, no tension projection, no rho
        # scheduling: the naive controller has none, and every path does the same work)
        cfg = LoopConfig(duration=10.0, state_source=src, offset_free=False,
                         tension_projection=False, rho_fallback=())

        def loop_path(kd, cfg=cfg):
            if kd.startswith("C "):  # the C backend's loop: plant, filter, step in C
                def go():
                    cb.run_loop_c(ref, x0, params=params, tuning=tuning, config=cfg)
                return go

            def go():  # the same plant and filter for every Python path (see loop_plant)
                with plant_class(LOOP_PLANT):
                    run_loop(ref, x0, params=params, tuning=tuning, config=cfg,
                             controller=setup.controller(kd))
            return go
        out[src] = time_interleaved({("C (cbackend.run_loop_c)" if kd.startswith("C ") else kd):
                                     loop_path(kd) for kd in setup.kinds()}, setup.loop_reps, 1)
        setup.out(_ratio_table(f"10 s closed loop (1000 samples, plant included), "
                               f"state_source={src!r}", out[src]))
    return out


#: runs of examples/closed_loop.c, each paired with a naive pass right before it
PURE_C_PAIRS = 7


def _time_pure_c(setup: _Setup, results: dict, quick: bool) -> None:
    """5. The control step in a pure C loop (examples/closed_loop.c, timed in C) and the
    percentile run (benchmarks/step_timing.c) into ``results``.

    Each run of the example is paired with one pass of the naive control step over the
    operating points right before it, and its ratio is taken within the pair: this VM's
    speed changes by up to 2x for tens of seconds, for C and Python alike (measured:
    closed_loop.c 0.90 -> 1.84 us and SciPy's CARE 746 -> 1442 us), so a ratio between
    a naive median of one minute and a C run of another can be off by that factor."""
    out = setup.out
    naive = setup.controller("naive")
    x, u, xd, uf = setup.pts[0]
    naive.step(x, u, xd, uf, 0)

    def naive_pass():
        tic = time.perf_counter()
        for k, (x, u, xd, uf) in enumerate(setup.pts):
            naive.step(x, u, xd, uf, k)
        return (time.perf_counter() - tic) / setup.n_pts

    pc = pure_c_example(setup.cb, runs=PURE_C_PAIRS, before_each=naive_pass)
    if "error" not in pc:
        pc["paired_ratio"] = [n / (c * 1e-6) for n, c in zip(pc["before"], pc["median_us"])]
    results["pure_c_step"] = pc
    if "error" in pc:
        out(f"\nPure C control step (examples/closed_loop.c): {pc['error']}")
    else:
        med = statistics.median(pc["median_us"])
        out(f"\nPure C control step (examples/closed_loop.c, {pc['opt']}, 1000 steps of "
            f"s1_right, {len(pc['median_us'])} runs): median {med:.2f} us (per run: "
            + ", ".join(f"{v:.2f}" for v in pc["median_us"]) + "); mean "
            + ", ".join(f"{v:.2f}" for v in pc["mean_us"]) + " us; max "
            + ", ".join(f"{v:.1f}" for v in pc["max_us"]) + " us")
        out("  paired with a naive pass right before each run (naive "
            + ", ".join(f"{1e3 * v:.3f}" for v in pc["before"]) + " ms per step): "
            f"{statistics.median(pc['paired_ratio']):.0f}x naive (median of the pairs; "
            "per pair " + ", ".join(f"{r:.0f}" for r in pc["paired_ratio"]) + ")")
    pct = pure_c_percentiles()  # >= 1e5 steps also with --quick (issue 22)
    results["pure_c_percentiles"] = pct
    out(_percentile_report(pct, results))
    # the same along make sim's default reference: the minimum-time planned moves ask
    # more of the step mid-move (near the crane's limits) than the setpoint steps do
    try:
        pct = pure_c_percentiles(planned=True)
    except CraneError as exc:  # e.g. a move the planner cannot plan: the rest still runs
        pct = {"error": f"the planned traces could not be written: {exc}"}
    results["pure_c_percentiles_planned"] = pct
    out(_percentile_report(pct, results, planned=True))


def _percentile_report(pct: dict, results: dict, planned: bool = False) -> str:
    """The percentile run's lines, with the ratios to the naive control step of this run
    and the bounded-time targets of issue 22 (p99.9 <= 2x median, max <= the cap);
    ``planned``: the run along the planned moves (:func:`write_step_trace`)."""
    what = "planned moves" if planned else "setpoint steps"
    if "error" in pct:
        return (f"\nPure C percentile run along the {what} (benchmarks/step_timing.c): "
                f"{pct['error']}")
    naive = results.get("step", {}).get("naive", {}).get("median")
    ratio = f"{naive / (pct['p50'] * 1e-6):.0f}x naive" if naive else "naive not timed"
    k = int(pct["repeats"])
    passes = pct["steps"] / pct["inputs"]

    def met(ok):
        return "met" if ok else "NOT met"

    def spread(pre):
        return (f"p50 {pct[pre + 'p50']:.2f} us, p99 {pct[pre + 'p99']:.2f} us, p99.9 "
                f"{pct[pre + 'p999']:.2f} us ({pct[pre + 'p999'] / pct[pre + 'p50']:.1f}x p50), "
                f"max {pct[pre + 'max']:.1f} us")

    lines = [
        f"\nPure C percentile run along the {what} (benchmarks/step_timing.c, {pct['opt']}; "
        f"the 8 built-in scenarios"
        f"{' along their minimum-time planned moves' if planned else ''}, filter estimate "
        f"in the loop, cycled; cold start timed apart; each input "
        f"stepped {k} times from the same P and work struct; run under: {pct['sched']}; "
        f"load {os.getloadavg()[0]:.1f}):",
        f"  {int(pct['steps'])} warm steps, first call of each input (the loop's view): "
        f"{spread('')} ({ratio}); {int(pct['above10x'])} above 10x the median",
        f"  minimum of the {k} back-to-back calls of one pass: {spread('rep_')}",
        f"  own time (per input the minimum over all its calls, {k} in each of "
        f"{passes:g} passes over the {int(pct['inputs'])} inputs): {spread('own_')}; repeats "
        f"bitwise equal: {'yes' if pct['mismatch'] == 0 else 'NO, %d differ' % pct['mismatch']}",
        f"  iterations per step (count): {pct.get('iterations', '?')}; mean "
        f"{pct['mean_iters']:.2f}; status ok {int(pct['ok'])}, budget exhausted "
        f"{int(pct['budget'])}, other failures "
        f"{int(pct['not_converged'] + pct['no_solution'] + pct['bad_input'])}",
    ]
    if "cap_us" in pct:
        lines += [
            f"  work per step (benchmarks/step_cap.c, one pass): 21x21 factorisations "
            f"{pct['fac_per_step']:.3f} (histogram {pct.get('factorisations', '?')}), solves "
            f"{pct['solves_per_step']:.2f}, residuals {pct['res_per_step']:.2f}; at most "
            f"{int(pct['max_fac'])}, {int(pct['max_solves'])}, {int(pct['max_res'])}",
            f"  documented cap of one warm call at max_iter {int(pct['cap_max_iter'])} (entry + "
            f"(max_iter + 1) x (2 residuals + bookkeeping) + max_iter x (factorisation + 2 solves) "
            f"+ acceptance with the 21x21 Lyapunov test; the blocks' own times: entry "
            f"{pct['entry_us']:.2f}, residual {pct['residual_us']:.2f}, bookkeeping "
            f"{pct['bookkeeping_us']:.2f}, factorisation (inverse) {pct['factor_us']:.2f}, solve "
            f"{pct['solve_us']:.2f}, acceptance {pct['acceptance_us']:.2f}, its LU "
            f"factorisation {pct['lu_factor_us']:.2f} and solve {pct['lu_solve_us']:.2f} us): "
            f"{pct['cap_us']:.1f} us",
            f"  targets (issue 22): p99.9 <= 2x median: own "
            f"{met(pct['own_p999'] <= 2 * pct['own_p50'])}"
            f" ({pct['own_p999'] / pct['own_p50']:.2f}x), first call "
            f"{met(pct['p999'] <= 2 * pct['p50'])} ({pct['p999'] / pct['p50']:.2f}x); max <= cap: "
            f"own {met(pct['own_max'] <= pct['cap_us'])} ({pct['own_max']:.1f} us), first call "
            f"{met(pct['max'] <= pct['cap_us'])} ({pct['max']:.1f} us)",
        ]
    lines.append(f"  cold start (linearise + crane_hinf_cold_start), {int(pct['cold_n'])} calls: "
                 f"p50 {pct['cold_p50']:.1f} us, max {pct['cold_max']:.1f} us")
    return "\n".join(lines)


def write_json(path, results: dict) -> None:
    """A benchmark's results as JSON, written atomically (``outputs.write_text``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    outputs.write_text(path, json.dumps(results, indent=2, default=float) + "\n")
    print(f"\nwrote {path}", file=sys.stderr)


def main(argv=None, *, naive_linearizer=None) -> int:
    """CLI entry point. ``naive_linearizer``: see :func:`run`; without it (the installed
    ``crane-bench``) the benchmark says where the baseline lives, in one line."""
    ap = argparse.ArgumentParser(prog="python -m crane_ctrl.bench",
                                 description="Time the control-step paths in one run.")
    ap.add_argument("--quick", action="store_true", help="fewer points and repetitions")
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    args = ap.parse_args(argv)
    if naive_linearizer is None:
        raise SystemExit("error: the benchmark's naive baseline (SymPy lambdify of the derived "
                         "Jacobians) needs the source tree and the [derive] extra: run "
                         "`make bench` (python -m benchmarks.bench) from a checkout")
    results = run(quick=args.quick, naive_linearizer=naive_linearizer)
    if args.json:
        write_json(args.json, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
