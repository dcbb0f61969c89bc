"""Golden outputs of a representative set of runs, for refactoring the runtime.

    python tools/golden.py record [--dir out/golden]   # store today's results
    python tools/golden.py check  [--dir out/golden]   # compare, print the worst diff per run

The stored values are this machine's round-off (BLAS, SIMD, compiler): they
live in an ignored folder (``out/golden/``) and are never committed or compared
on another CPU. ``check`` exits 1 when a run differs by more than ``--tol``
(default 1e-12, relative to max(1, |value|)) or a run is missing / added.

The set: every backend (fast, reference, c step, c-loop) x state source (true,
estimate) x offset-free on/off on a +30 % cart-mass plant; a mass estimate run;
one flat transfer; the compare quick table (H-infinity and LQR, shortened); a
6-run sweep; the sim's Table II sweep rows for one scenario (run_scenario).
Only the API is used, so the script keeps working while modules move (it
tries the new names first, then the old ones).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ARRAYS = ("t", "x", "x_hat", "x_d", "u", "u_ff", "K_norm")
DURATION = 3.0


def _loop_api():
    from crane_ctrl import loop
    try:
        from crane_ctrl import settings as st
    except ImportError:
        st = loop
    return loop, st


def _run_record(res) -> dict:
    out = {k: np.asarray(getattr(res, k), dtype=float) for k in ARRAYS}
    out["x_final"] = np.asarray(res.x_final, dtype=float)
    for k in ("d_hat", "p_hat"):
        if k in res.extra:
            out[k] = np.asarray(res.extra[k], dtype=float)
    out["riccati_failures"] = np.array([f["k"] for f in res.riccati_failures], dtype=float)
    return out


def loop_runs() -> dict:
    """Backend x state source x offset-free on a +30 % cart-mass plant, plus extras."""
    from crane_ctrl import cbackend, scenarios
    from crane_ctrl.model import Params
    from crane_ctrl.refs import Setpoint, flat_transfer
    loop, st = _loop_api()
    sc = scenarios.get(["s3_down_left"])[0]
    params = Params()
    plant = params.replace(M=1.3)
    ref = Setpoint(sc.target[0], sc.target[1], params)
    out = {}
    for backend in ("fast", "reference", "c", "c-loop"):
        for state in ("true", "estimate"):
            for of in (True, False):
                name = f"{backend}_{state}_{'of' if of else 'noof'}_M+30"
                kw = dict(duration=DURATION, state_source=state, offset_free=of,
                          riccati_policy="hold")
                try:
                    cfg = st.LoopConfig(backend=backend, **kw)
                    res = loop.run_loop(ref, sc.x0(), params=params, plant_params=plant,
                                        config=cfg, seed=1, name=name)
                except ValueError:  # before the c-loop backend existed
                    cfg = st.LoopConfig(**kw)
                    res = cbackend.run_loop_c(ref, sc.x0(), params=params, plant_params=plant,
                                              config=cfg, seed=1, name=name)
                out[name] = _run_record(res)
    cfg = st.LoopConfig(duration=DURATION, mass_estimate="cart", riccati_policy="hold")
    out["fast_mass_estimate_cart"] = _run_record(loop.run_loop(
        ref, sc.x0(), params=params, plant_params=plant, config=cfg, seed=2))
    s1 = scenarios.get(["s1_right"])[0]
    fr = flat_transfer(s1.start, s1.target, 3.0, params)
    cfg = st.LoopConfig(duration=4.0, riccati_policy="hold")
    out["fast_flat_s1"] = _run_record(loop.run_loop(fr, s1.x0(), params=params, config=cfg))
    return out


def sim_runs() -> dict:
    """Table II rows of the sim for one scenario via run_scenario (metrics only)."""
    import dataclasses

    from crane_ctrl import config, scenarios
    from crane_ctrl.sim import run_scenario
    cfg = config.load(None)
    sc = scenarios.get(["s3_down_left"])[0]
    out = {}
    for d in (0, 30, 60):
        lc = dataclasses.replace(cfg.loop, duration=DURATION)
        res = run_scenario(sc, params=cfg.params, plant_params=cfg.params.replace(
            M=cfg.params.M * (1 + d / 100)), tuning=cfg.tuning, config=lc,
            filter_settings=cfg.filter_settings, seed=cfg.seed,
            disturbance_settings=cfg.disturbance_settings)
        m = res.metrics
        out[f"sim_s3_da{d}"] = {k: np.atleast_1d(np.asarray(m[k], dtype=float)) for k in (
            "rmse", "convergence_times", "estimation_rmse", "u_peak", "final_offset")}
        out[f"sim_s3_da{d}"]["u"] = res.run.u
    return out


def compare_runs() -> dict:
    """The compare quick table's numbers (H-infinity and LQR; NMPC is slow)."""
    from crane_ctrl import compare, scenarios
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        compare.run_comparison(scenarios.get(["s1_right"]), tmp, quick=True,
                               controllers=("hinf", "lqr"), deltas=(0, 50),
                               noise_levels=(0.003,), plot=False)
        import csv
        with open(Path(tmp) / "metrics.csv") as fh:
            for row in csv.DictReader(fh):
                key = f"compare_{row['kind']}_{row['controller']}_{row['delta_pct']}_{row['noise']}"
                out[key] = {k: np.array([float(row[k]) if row[k] not in ("True", "False")
                                         else float(row[k] == "True")])
                            for k in row if k.startswith(("rmse", "t_conv", "peak", "effort",
                                                          "final", "converged", "failures",
                                                          "tension"))}
    return out


SWEEP = """
[sweep]
scenarios = ["s1_right", "s2_up"]
duration = 3.0
state = "estimate"
seed = 0
riccati_policy = "hold"
[grid]
plant_M_pct = [0, 30, 60]
"""


def sweep_runs() -> dict:
    """A 6-run sweep (serial): every numeric column except the timing."""
    import tomllib

    from crane_ctrl import sweep
    plan = sweep.parse_sweep(tomllib.loads(SWEEP), "golden-sweep")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        rows = sweep.execute(plan, Path(tmp), workers=0, stream=open("/dev/null", "w"))
    for r in rows:
        key = f"sweep_{r['scenario']}_M{float(r['plant_M']):g}"
        vals = {}
        for c, v in r.items():
            if c in ("compute_time", "run_id", "index"):
                continue
            try:
                vals[c] = np.array([float(v)])
            except ValueError:
                vals[c] = np.array([float(v == "true")]) if v in ("true", "false") else None
        out[key] = {k: v for k, v in vals.items() if v is not None}
    return out


GROUPS = {"loop": loop_runs, "sim": sim_runs, "compare": compare_runs, "sweep": sweep_runs}


def record(folder: Path, groups) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for g in groups:
        runs = GROUPS[g]()
        flat = {f"{run}::{key}": arr for run, d in runs.items() for key, arr in d.items()}
        np.savez(folder / f"{g}.npz", **flat)
        print(f"recorded {g}: {len(runs)} runs", file=sys.stderr)


def check(folder: Path, groups, tol: float, allow: set) -> int:
    bad = 0
    for g in groups:
        ref = np.load(folder / f"{g}.npz")
        runs = GROUPS[g]()
        new = {f"{run}::{key}": np.asarray(arr, dtype=float)
               for run, d in runs.items() for key, arr in d.items()}
        worst = {}
        for k in sorted(set(ref.files) | set(new)):
            run, key = k.split("::")
            if k not in new or k not in ref.files:
                worst[run] = (np.inf, f"{key} {'missing' if k not in new else 'added'}")
                continue
            a, b = ref[k], new[k]
            if a.shape != b.shape:
                d = np.inf
            elif a.size == 0:
                d = 0.0
            else:
                both_nan = np.isnan(a) & np.isnan(b)
                diff = np.where(both_nan, 0.0, np.abs(a - b) / np.maximum(1.0, np.abs(a)))
                d = float(np.nanmax(np.where(np.isnan(diff), np.inf, diff)))
            if run not in worst or d > worst[run][0]:
                worst[run] = (d, key)
        for run, (d, key) in worst.items():
            flag = "ok" if d <= tol else ("CHANGED (allowed)" if run.startswith(tuple(allow))
                                          else "FAIL")
            if flag == "FAIL":
                bad += 1
            print(f"{g:8s} {run:40s} worst {d:9.3g} ({key}) {flag}")
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python tools/golden.py", description=__doc__.split("\n")[0])
    ap.add_argument("action", choices=("record", "check"))
    ap.add_argument("--dir", default="out/golden", help="folder of the stored outputs")
    ap.add_argument("--group", action="append", choices=tuple(GROUPS),
                    help="only these groups (repeatable; default all)")
    ap.add_argument("--tol", type=float, default=1e-12, help="relative tolerance")
    ap.add_argument("--allow", action="append", default=[],
                    help="run-name prefix allowed to change (a recorded bug fix)")
    args = ap.parse_args(argv)
    groups = args.group or list(GROUPS)
    if args.action == "record":
        record(Path(args.dir), groups)
        return 0
    return check(Path(args.dir), groups, args.tol, set(args.allow))


if __name__ == "__main__":
    raise SystemExit(main())
