"""``python -m benchmarks.float32``: the single-precision build of ``crane_hinf_step``
and of the two filters (``-DCRANE_FLOAT32``, csrc/crane_real.h) against the double
one along the 8 built-in scenarios (issue 22 item 3).

Three measurements, all printed:

- open loop, on the same inputs: the controller inputs recorded along each
  scenario's closed loop (``bench.write_step_trace``) replayed through
  ``benchmarks/step_timing.c`` built in float and in double, P chained from step
  to step in each precision: the largest relative error of P (max-norm) and of u
  (relative to max(1, |u|)), the status counts and the median time per step;
- the filter on the same inputs: the measurements (the true state of the double
  closed loop plus seeded noise) and inputs of each scenario fed to the offset-free
  filter (``crane_dhkf``) built in float (``Float32DisturbanceFilter``) and in double
  (``cbackend.CDisturbanceFilter``): the largest error of the estimate (m, m/s, rad,
  rad/s, N) and of P relative to max|P|, and the fallback counts;
- closed loop: each scenario run by ``experiment.run_scenario`` (default
  ``LoopConfig``: filter estimate, offset-free) three ways: all double in C
  (``cbackend.CHinfController`` and ``cbackend.CDisturbanceFilter``), the float step
  with the double filter, and all float (``Float32Controller`` and
  ``Float32DisturbanceFilter``): the state RMSE of each.

The float build is the C step, the filters and the generated model in float (the
model's libm calls renamed to their float versions, ``MODEL_FLOAT_FLAGS``), gcc with
``-fsingle-precision-constant -Wdouble-promotion -Werror``: no double arithmetic. A
compiler without that flag (clang) is refused with the reason (:func:`unsupported`).
"""

import argparse
import functools
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from benchmarks.float32_binding import Float32Controller, Float32DisturbanceFilter, Float32HKF
from crane_ctrl import bench, cbackend, cbuild, scenarios
from crane_ctrl.experiment import run_scenario
from crane_ctrl.hkf import FilterSettings, filter_arguments
from crane_ctrl.loop import LoopConfig, Tuning
from crane_ctrl.model import Params
from crane_ctrl.offsetfree import DisturbanceSettings

ROOT = Path(__file__).resolve().parent.parent
#: csrc/flags.mk's CRANE_FLOAT32: the float build's sources and model
FLOAT_FLAGS = cbuild.flags()["float32"]
#: the generated model in float: casadi_real and its libm calls (sin, cos, ...)
MODEL_FLOAT_FLAGS = [*cbuild.flags()["float32_model"], "-include",
                     str(cbuild.csrc_dir() / "crane_model_float32.h")]


def float_sources() -> list[str]:
    """The library sources of the float build (csrc/files.mk: LIB_SRCS without
    DOUBLE_ONLY), the generated model last."""
    lists = cbuild.file_lists()
    return [n for n in lists["LIB_SRCS"] if n not in lists["DOUBLE_ONLY"]] + ["crane_model.c"]


def _sources():
    src = {s.name: s for s in cbuild.sources()}
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    return src, incs


@lru_cache(maxsize=None)  # one compiler probe per compiler and process
def unsupported(cc: str) -> str | None:
    """Why ``cc`` cannot build the float step, or None. The build needs GCC's
    ``-fsingle-precision-constant``: it makes every unsuffixed literal of the C step and
    of the generated model (CasADi writes ``2.``) a float. Clang has no such flag, and
    without it each literal promotes its expression to double: a -Wdouble-promotion
    error here, soft-double calls on a single-precision FPU."""
    proc = subprocess.run([cc, "-fsingle-precision-constant", "-Werror", "-x", "c",
                           "-fsyntax-only", "-"], input="int x;\n", capture_output=True,
                          text=True)
    if proc.returncode == 0:
        return None
    return (f"the float32 build needs -fsingle-precision-constant (GCC), which {cc} refuses "
            f"({(proc.stderr.strip().splitlines() or ['?'])[-1][:160]}); set CC to gcc")


def build(out_dir: Path, *, shared: bool, opt=None) -> Path:
    """Build the float step and filters: a shared library (``shared``) or
    ``benchmarks/step_timing.c`` linked against them; ``opt`` defaults to the library's
    flags (csrc/flags.mk). Returns the path; raises RuntimeError with the compiler's
    message if a build fails (-Werror), or :func:`unsupported`'s reason."""
    src, incs = _sources()
    cc, warn = cbuild.compiler(), cbuild.flags()["warn"]
    reason = unsupported(cc)
    if reason is not None:
        raise RuntimeError(reason)
    opt = cbuild.flags()["opt"] if opt is None else opt
    pic = ["-fPIC"] if shared else []
    objs = []
    for name in float_sources():
        extra = FLOAT_FLAGS + (MODEL_FLOAT_FLAGS if name == "crane_model.c" else [])
        obj = out_dir / (name[:-2] + "_f32.o")
        cmd = [cc, *warn, *opt, *pic, *extra, *incs, "-c", str(src[name]), "-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"float build of {name} failed: {proc.stderr.strip()[:500]}")
        objs.append(str(obj))
    if shared:
        out = out_dir / f"libcranehinf_f32{'_'.join(opt)}.so"
        cmd = [cc, "-shared", *objs, "-lm", "-o", str(out)]
    else:
        out = out_dir / f"step_timing_f32{'_'.join(opt)}"
        cmd = [cc, *warn, *opt, "-DCRANE_FLOAT32", *incs,
               str(ROOT / "benchmarks" / "step_timing.c"), *objs, "-lm", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"linking {out.name} failed: {proc.stderr.strip()[:500]}")
    return out


def build_double_timing(out_dir: Path, opt=None) -> Path:
    """``benchmarks/step_timing.c`` with the double step (the reference of :func:`replay`)."""
    src, incs = _sources()
    opt = cbuild.flags()["opt"] if opt is None else opt
    out = out_dir / "step_timing_f64"
    cmd = [cbuild.compiler(), *cbuild.flags()["warn"], *opt, *incs,
           str(ROOT / "benchmarks" / "step_timing.c"),
           *[str(src[n]) for n in ("crane_hinf.c", "crane_version.c", "crane_model.c")],
           "-lm", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building step_timing failed: {proc.stderr.strip()[:500]}")
    return out


def replay(exe: Path, trace: Path, dump: Path) -> tuple[np.ndarray, dict]:
    """One pass of ``exe`` over ``trace``: rows (status, u (2), P (36)) and the
    key=value timing line."""
    run = subprocess.run([str(exe), str(trace), "1", "0", str(dump)], capture_output=True,
                         text=True, check=True)
    return np.fromfile(dump).reshape(-1, 39), parse_timing_line(run.stdout)


def trace_lengths(trace: Path) -> list[int]:
    """The number of samples of each scenario of a step trace (bench.write_step_trace:
    a header of 79 doubles, the int32 count, then per scenario its int32 length and
    16 doubles a sample)."""
    lengths = []
    with open(trace, "rb") as fh:
        fh.seek(79 * 8)
        for _ in range(int(np.frombuffer(fh.read(4), np.int32)[0])):
            n = int(np.frombuffer(fh.read(4), np.int32)[0])
            lengths.append(n)
            fh.seek(16 * 8 * n, 1)
    return lengths


def open_loop_errors(f32: np.ndarray, f64: np.ndarray, lengths) -> list[dict]:
    """Per scenario: max relative error of P and u, float vs double, on OK steps."""
    out, start = [], 0
    for n in lengths:
        a, b = f32[start:start + n], f64[start:start + n]
        ok = (a[:, 0] == 0) & (b[:, 0] == 0)
        p_err = (np.abs(a[ok, 3:] - b[ok, 3:]).max(axis=1)
                 / np.abs(b[ok, 3:]).max(axis=1))
        u_err = (np.abs(a[ok, 1:3] - b[ok, 1:3]).max(axis=1)
                 / np.maximum(1.0, np.abs(b[ok, 1:3]).max(axis=1)))
        out.append({"steps": n, "float_not_ok": int((a[:, 0] != 0).sum()),
                    "P_rel_max": float(p_err.max()), "P_rel_median": float(np.median(p_err)),
                    "u_rel_max": float(u_err.max())})
        start += n
    return out


def replay_measurements(x: np.ndarray, settings: FilterSettings, seed: int = 0):
    """(y (N, 3), x0_hat (6,)) of a filter replay along the true states ``x`` (N, 6): the
    measured components plus seeded noise of ``settings.meas_noise_std``, and the start
    the loop gives its filter (x(0) with the velocities zeroed)."""
    noise = np.random.default_rng(seed).standard_normal((len(x), 3)) * settings.meas_noise_std
    x0_hat = x[0].copy()
    x0_hat[[1, 3, 5]] = 0.0
    return x[:, [0, 2, 4]] + noise, x0_hat


def write_filter_trace(path: Path, loops, seed: int = 0) -> int:
    """The input of benchmarks/filter_timing.c: the default offset-free filter's settings
    (``cbackend.make_disturbance_settings``, in its field order) and P^-(0), then per run
    of ``loops`` (:func:`closed_loop`'s records: x, u) z^-(0) and the rows y (3), u (2)
    of :func:`replay_measurements`. Returns the number of samples."""
    settings, dist = FilterSettings(), DisturbanceSettings()
    p, settings, Ts = filter_arguments(Params(), settings, 0.01, "hold")
    c = cbackend.make_disturbance_settings(p, settings, dist, Ts, "hold")
    b = c.base
    head = [*b.p, *b.W, *b.Q, *b.R, b.theta_bar, b.Ts, b.substeps, b.hold, *c.q, c.q_x_rest,
            c.motion_speed, c.motion_rate]
    P0 = cbackend.disturbance_prior(settings, dist).reshape(-1, order="F")
    n = 0
    with open(path, "wb") as fh:
        fh.write(np.asarray(head + list(P0), np.float64).tobytes())
        fh.write(np.int32(len(loops)).tobytes())
        for r in loops:
            y, x0_hat = replay_measurements(r["x"], settings, seed)
            fh.write(np.int32(len(y)).tobytes())
            fh.write(np.concatenate([x0_hat, np.zeros(2)]).tobytes())
            fh.write(np.hstack([y, r["u"]]).astype(np.float64).tobytes())
            n += len(y)
    return n


def build_filter_timing(out_dir: Path, precision: str = "float", opt=None) -> Path:
    """``benchmarks/filter_timing.c`` with the offset-free filter in ``precision``
    ("float": the float build's flags, -Werror; "double": the library as it is)."""
    src, incs = _sources()
    cc, warn = cbuild.compiler(), cbuild.flags()["warn"]
    opt = cbuild.flags()["opt"] if opt is None else opt
    if precision == "float" and (reason := unsupported(cc)) is not None:
        raise RuntimeError(reason)
    real, model = (FLOAT_FLAGS, MODEL_FLOAT_FLAGS) if precision == "float" else ([], [])
    objs = []
    for name in ("crane_dhkf.c", "crane_hkf.c", "crane_version.c", "crane_model.c"):
        obj = out_dir / f"{name[:-2]}_ft_{precision}.o"
        cmd = [cc, *warn, *opt, *real, *(model if name == "crane_model.c" else []), *incs,
               "-c", str(src[name]), "-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{precision} build of {name} failed: {proc.stderr.strip()[:500]}")
        objs.append(str(obj))
    out = out_dir / f"filter_timing_{precision}"
    cmd = [cc, *warn, *opt, *(["-DCRANE_FLOAT32"] if real else []), *incs,
           f"-I{ROOT / 'benchmarks'}", str(ROOT / "benchmarks" / "filter_timing.c"), *objs,
           "-lm", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"linking {out.name} failed: {proc.stderr.strip()[:500]}")
    return out


def read_filter_dump(dump: Path) -> np.ndarray:
    """filter_timing.c's DUMP: rows (status, fallback, z (8), P (64))."""
    return np.fromfile(dump).reshape(-1, 74)


def parse_timing_line(text: str) -> dict:
    """The key=value line of step_timing.c / filter_timing.c."""
    line = next(ln for ln in text.splitlines() if ln.startswith(("steps=", "samples=")))
    return {k: float(v) for k, v in (kv.split("=") for kv in line.split())}


def filter_dump_errors(a: np.ndarray, b: np.ndarray) -> dict:
    """Two filter_timing dumps of one trace: max |z_a - z_b| per component, max of
    |P_a - P_b| / max|P_b| per sample, and the statuses."""
    ok = (a[:, 0] == 0) & (b[:, 0] == 0)
    p_rel = np.abs(a[ok, 10:] - b[ok, 10:]).max(axis=1) / np.abs(b[ok, 10:]).max(axis=1)
    return {"samples": len(a), "not_ok": int((a[:, 0] != 0).sum()),
            "fallback": int(a[:, 1].sum()),
            "z_err_max": np.abs(a[ok, 2:10] - b[ok, 2:10]).max(axis=0),
            "P_rel_max": float(p_rel.max())}


def filter_replay(lib_path: Path, x: np.ndarray, u: np.ndarray, *, seed: int = 0,
                  offset_free: bool = True) -> dict:
    """A filter in float and in double on the same inputs: the offset-free filter
    (``crane_dhkf``), or with ``offset_free=False`` the 6-state one (``crane_hkf``).
    y(k) = the measured components of ``x`` (N, 6) plus the default noise (seeded),
    u(k) = ``u`` (N, 2). Max |z_f - z_d| per component (m, m/s, m, m/s, rad, rad/s and
    for the offset-free filter N, N), max of |P_f - P_d| / max|P_d| over the samples,
    fallback counts; a failed float sample ends the replay (its step is reported)."""
    settings, params = FilterSettings(), Params()
    y, x0_hat = replay_measurements(x, settings, seed)
    f32, f64 = ((Float32DisturbanceFilter, cbackend.CDisturbanceFilter) if offset_free
                else (Float32HKF, cbackend.CHKF))
    ff = f32(params, x0_hat, settings=settings, on_failure="hold", lib=lib_path)
    fd = f64(params, x0_hat, settings=settings, on_failure="hold")
    state = "z_hat" if offset_free else "x_hat"
    z_err, p_err, failed = np.zeros(8 if offset_free else 6), [], None
    for k in range(len(x)):
        try:
            ff.update(y[k], k)
        except Exception as exc:  # noqa: BLE001 - reported, not hidden
            failed = f"step {k}: {exc}"
            break
        fd.update(y[k], k)
        z_err = np.maximum(z_err, np.abs(getattr(ff, state) - getattr(fd, state)))
        p_err.append(np.abs(ff.P - fd.P).max() / np.abs(fd.P).max())
        ff.predict(u[k])
        fd.predict(u[k])
    return {"samples": len(p_err), "z_err_max": z_err, "P_rel_max": float(max(p_err)),
            "P_rel_median": float(np.median(p_err)),
            "fallback_f32": len(ff.fallback_steps), "fallback_f64": len(fd.fallback_steps),
            "failed": failed}


def closed_loop(lib_path: Path, names=None, config: LoopConfig | None = None) -> list[dict]:
    """Per scenario: the state RMSE (6,) all double in C (the C step and the C offset-free
    filter), with the float step (the double filter) and all float (step and filter);
    samples held by the policy; and the double run's x and u (for :func:`filter_replay`)."""
    params, tun = Params(), Tuning()
    out = []
    for sc in scenarios.get(names):
        kw = dict(params=params, tuning=tun, config=config)
        rd = run_scenario(sc, controller=cbackend.CHinfController(params, tun, policy="hold"),
                          filter_class=cbackend.CDisturbanceFilter, **kw)
        fs = Float32Controller(params, tun, lib_path)
        rs = run_scenario(sc, controller=fs, filter_class=cbackend.CDisturbanceFilter, **kw)
        fa = Float32Controller(params, tun, lib_path)
        ra = run_scenario(sc, controller=fa, filter_class=functools.partial(
            Float32DisturbanceFilter, lib=lib_path), **kw)
        out.append({"scenario": sc.name, "rmse_f64": np.asarray(rd.metrics["rmse"]),
                    "rmse_f32_step": np.asarray(rs.metrics["rmse"]),
                    "rmse_f32": np.asarray(ra.metrics["rmse"]),
                    "held_f64": len(rd.run.riccati_failures), "held_f32_step": len(fs.failures),
                    "held_f32": len(fa.failures), "x": rd.run.x, "u": rd.run.u})
    return out


def _rel(a, b) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(b, 1e-12)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.float32",
                                 description="The float32 C step against the double one.")
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = ap.parse_args(argv)
    reason = unsupported(cbuild.compiler())
    if reason is not None:
        print(f"error: {reason}", file=sys.stderr)
        return 2
    res = {"machine": bench.machine_info()}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        trace = tmp / "trace.bin"
        bench.write_step_trace(trace, Params(), Tuning())
        lengths = trace_lengths(trace)
        f32, t32 = replay(build(tmp, shared=False), trace, tmp / "f32.bin")
        f64, t64 = replay(build_double_timing(tmp), trace, tmp / "f64.bin")
        names = [s.name for s in scenarios.get()]
        print("open loop (same inputs, P chained per precision):")
        print(f"  {'scenario':16s} {'float not ok':>12s} {'max rel P':>10s} {'median rel P':>13s}"
              f" {'max rel u':>10s}")
        res["open_loop"] = []
        for name, e in zip(names, open_loop_errors(f32, f64, lengths)):
            res["open_loop"].append({"scenario": name, **e})
            print(f"  {name:16s} {e['float_not_ok']:12d} {e['P_rel_max']:10.2e} "
                  f"{e['P_rel_median']:13.2e} {e['u_rel_max']:10.2e}")
        res["timing"] = {"float": t32, "double": t64}
        print(f"  median time per step: float {t32['p50']:.2f} us, double {t64['p50']:.2f} us; "
              f"mean iterations float {t32['mean_iters']:.2f}, double {t64['mean_iters']:.2f}")
        lib = build(tmp, shared=True)
        loops = closed_loop(lib)
        print("offset-free filter on the same inputs (float vs double crane_dhkf):")
        print(f"  {'scenario':16s} {'x_R m':>8s} {'xdot m/s':>9s} {'y_R m':>8s} {'theta rad':>9s}"
              f" {'d_x N':>8s} {'d_y N':>8s} {'max rel P':>10s} {'fallback f/d':>12s}")
        res["filter"] = []
        for r in loops:
            e = filter_replay(lib, r["x"], r["u"])
            z = e["z_err_max"]
            res["filter"].append({"scenario": r["scenario"], **e, "z_err_max": z.tolist()})
            print(f"  {r['scenario']:16s} {z[0]:8.1e} {z[1]:9.1e} {z[2]:8.1e} {z[4]:9.1e} "
                  f"{z[6]:8.1e} {z[7]:8.1e} {e['P_rel_max']:10.2e} "
                  f"{e['fallback_f32']:>6d}/{e['fallback_f64']:<5d}"
                  + (f"  FAILED {e['failed']}" if e["failed"] else ""))
        print("closed loop (default LoopConfig), state RMSE: all double / float step / "
              "all float:")
        res["closed_loop"] = []
        for r in loops:
            rec = {k: v for k, v in r.items() if k not in ("x", "u")}
            rec["max_rel_diff_step"] = _rel(r["rmse_f32_step"], r["rmse_f64"])
            rec["max_rel_diff"] = _rel(r["rmse_f32"], r["rmse_f64"])
            res["closed_loop"].append({k: (v.tolist() if isinstance(v, np.ndarray) else v)
                                       for k, v in rec.items()})
            a, b, c = r["rmse_f64"], r["rmse_f32_step"], r["rmse_f32"]
            print(f"  {r['scenario']:16s} x_R {a[0]:.5f}/{b[0]:.5f}/{c[0]:.5f}  "
                  f"theta {a[4]:.5f}/{b[4]:.5f}/{c[4]:.5f}  max rel diff "
                  f"{rec['max_rel_diff_step']:.1e}/{rec['max_rel_diff']:.1e}  held "
                  f"{r['held_f64']}/{r['held_f32_step']}/{r['held_f32']}")
    if args.json:
        bench.write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
