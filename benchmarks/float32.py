"""``python -m benchmarks.float32``: the single-precision build of ``crane_hinf_step``
(``-DCRANE_FLOAT32``, csrc/crane_hinf.h) against the double one along the 8 built-in
scenarios (issue 22 item 3).

Two measurements, both printed:

- open loop, on the same inputs: the controller inputs recorded along each
  scenario's closed loop (``bench.write_step_trace``) replayed through
  ``benchmarks/step_timing.c`` built in float and in double, P chained from step
  to step in each precision: the largest relative error of P (max-norm) and of u
  (relative to max(1, |u|)), the status counts and the median time per step;
- closed loop: each scenario run by ``experiment.run_scenario`` (default
  ``LoopConfig``: filter estimate, offset-free) with the float step as the
  controller (``Float32Controller``, ctypes) and with the double C step
  (``cbackend.CHinfController``): the state RMSE of both.

The float build is the C step and the generated model in float (the model's libm
calls renamed to their float versions, ``MODEL_FLOAT_FLAGS``), gcc with
``-fsingle-precision-constant -Wdouble-promotion -Werror``: no double arithmetic. A
compiler without that flag (clang) is refused with the reason (:func:`unsupported`).
"""

import argparse
import ctypes
import subprocess
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from crane_ctrl import bench, cbackend, cbuild, scenarios
from crane_ctrl.controller import HinfControllerBase
from crane_ctrl.errors import RiccatiError
from crane_ctrl.experiment import run_scenario
from crane_ctrl.loop import Tuning
from crane_ctrl.model import Params

ROOT = Path(__file__).resolve().parent.parent
FLOAT_FLAGS = ["-DCRANE_FLOAT32", "-fsingle-precision-constant", "-Wdouble-promotion"]
#: the generated model in float: casadi_real and its libm calls (sin, cos, ...)
MODEL_FLOAT_FLAGS = ["-Dcasadi_real=float", "-include",
                     str(ROOT / "csrc" / "crane_model_float32.h")]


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
    """Build the float step: a shared library (``shared``) or
    ``benchmarks/step_timing.c`` linked against it; ``opt`` defaults to the library's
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
    for name, extra in (("crane_hinf.c", FLOAT_FLAGS),
                        ("crane_version.c", ["-DCRANE_FLOAT32"]),
                        ("crane_model.c", FLOAT_FLAGS + MODEL_FLOAT_FLAGS)):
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
    line = next(ln for ln in run.stdout.splitlines() if ln.startswith("steps="))
    stats = {k: float(v) for k, v in (kv.split("=") for kv in line.split())}
    return np.fromfile(dump).reshape(-1, 39), stats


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


class _TuningF(ctypes.Structure):
    _fields_ = [("Q", ctypes.c_float * 36), ("L", ctypes.c_float * 36), ("r", ctypes.c_float),
                ("rho", ctypes.c_float), ("tol", ctypes.c_float), ("nL", ctypes.c_int),
                ("max_iter", ctypes.c_int)]


class _InfoF(ctypes.Structure):
    _fields_ = [("A", ctypes.c_float * 36), ("B", ctypes.c_float * 12),
                ("residual", ctypes.c_float), ("step", ctypes.c_float),
                ("iterations", ctypes.c_int), ("failed_check", ctypes.c_int),
                ("backward_error", ctypes.c_float), ("margin", ctypes.c_float)]


def _fptr(a):
    return a.ctypes.data_as(ctypes.c_void_p)


class Float32Controller(HinfControllerBase):
    """The float step as a per-sample controller: its own C cold start at the first
    sample, then ``crane_hinf_step`` warm; a failed sample raises RiccatiError, so
    the base class's policy holds the last gain (recorded in ``failures``)."""

    name = "hinf-c-float32"

    def __init__(self, params: Params, tuning: Tuning, lib_path: Path, *, policy="hold"):
        super().__init__(params, tuning, policy=policy)
        self.lib = ctypes.CDLL(str(lib_path))
        self.lib.crane_hinf_work_size.restype = ctypes.c_size_t
        size = self.lib.crane_hinf_work_size()
        self._work = np.zeros((size + 7) // 8)
        t = _TuningF()
        L = np.zeros(36)
        L[: tuning.L.size] = np.asarray(tuning.L).reshape(-1, order="F")
        t.Q[:] = np.asarray(tuning.Q).reshape(-1, order="F").tolist()
        t.L[:] = L.tolist()
        t.r, t.rho, t.tol, t.nL, t.max_iter = tuning.r, tuning.rho, 0.0, tuning.L.shape[1], 0
        self._tun, self._info = t, _InfoF()
        self._in = np.zeros(16, dtype=np.float32)
        self._p = np.asarray(self.p, dtype=np.float32)
        self._Pf = np.zeros(36, dtype=np.float32)
        self._Kf = np.zeros(12, dtype=np.float32)
        self._uf = np.zeros(2, dtype=np.float32)

    def _params_changed(self) -> None:
        self._p = np.asarray(self.p, dtype=np.float32)

    def _load(self, x_hat, u_prev, x_d, u_ff) -> None:
        self._in[:] = np.concatenate((x_hat, u_prev, x_d, u_ff))

    def _solve(self, rho, k: int) -> np.ndarray:
        i, lib = self._in, self.lib
        if self.K is None:
            A, B = np.zeros(36, np.float32), np.zeros(12, np.float32)
            st = lib.crane_hinf_linearize(_fptr(i[0:6]), _fptr(i[6:8]), _fptr(self._p),
                                          _fptr(A), _fptr(B))
            if st == 0:
                st = lib.crane_hinf_cold_start(_fptr(A), _fptr(B), ctypes.byref(self._tun),
                                               _fptr(self._Pf), _fptr(self._Kf),
                                               ctypes.byref(self._info), _fptr(self._work))
            if st != 0:
                raise RiccatiError(f"float cold start failed (status {st})")
        st = lib.crane_hinf_step(_fptr(i[0:6]), _fptr(i[6:8]), _fptr(i[8:14]), _fptr(i[14:16]),
                                 _fptr(self._p), ctypes.byref(self._tun), _fptr(self._Pf),
                                 _fptr(self._uf), _fptr(self._Kf), _fptr(self._Pf),
                                 ctypes.byref(self._info), _fptr(self._work))
        if st != 0:
            self._count("float_failed")
            raise RiccatiError(f"float step status {st} (failed check "
                               f"{self._info.failed_check})")
        self._n_newton += 1
        self.K = self._Kf.reshape((2, 6), order="F").astype(float)
        self.P = self._Pf.reshape((6, 6), order="F").astype(float)
        return self._uf.astype(float)

    def _law(self) -> np.ndarray:
        i = self._in.astype(float)
        return i[14:16] - self.K @ (i[0:6] - i[8:14])


def closed_loop(lib_path: Path, names=None) -> list[dict]:
    """Per scenario: state RMSE (6,) with the float and with the double C step."""
    params, tun = Params(), Tuning()
    out = []
    for sc in scenarios.get(names):
        fc = Float32Controller(params, tun, lib_path)
        rf = run_scenario(sc, params=params, tuning=tun, controller=fc)
        rd = run_scenario(sc, params=params, tuning=tun,
                          controller=cbackend.CHinfController(params, tun, policy="hold"))
        out.append({"scenario": sc.name, "rmse_f32": np.asarray(rf.metrics["rmse"]),
                    "rmse_f64": np.asarray(rd.metrics["rmse"]),
                    "held_f32": len(fc.failures), "held_f64": len(rd.run.riccati_failures)})
    return out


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
        print("closed loop (default LoopConfig), state RMSE float / double:")
        res["closed_loop"] = []
        for r in closed_loop(build(tmp, shared=True)):
            worst = np.max(np.abs(r["rmse_f32"] - r["rmse_f64"]) / np.maximum(r["rmse_f64"],
                                                                                 1e-12))
            res["closed_loop"].append({**r, "rmse_f32": r["rmse_f32"].tolist(),
                                       "rmse_f64": r["rmse_f64"].tolist(),
                                       "max_rel_diff": float(worst)})
            print(f"  {r['scenario']:16s} x_R {r['rmse_f32'][0]:.5f}/{r['rmse_f64'][0]:.5f}  "
                  f"y_R {r['rmse_f32'][2]:.5f}/{r['rmse_f64'][2]:.5f}  theta "
                  f"{r['rmse_f32'][4]:.5f}/{r['rmse_f64'][4]:.5f}  max rel diff {worst:.2e}  "
                  f"held {r['held_f32']}/{r['held_f64']}")
    if args.json:
        bench.write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
