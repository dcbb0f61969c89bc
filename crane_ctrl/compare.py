"""Measured comparison of Section 6: H-infinity vs LQR vs nonlinear MPC.

Every controller runs through ``loop.run_loop`` on the same nonlinear plant,
the same state source (true state or the H-infinity Kalman filter), the same
feedforward option and the same setpoint scenarios. Per scenario and
controller: tracking RMSE, convergence time, peak swing, control effort, peak
input, compute time per step, controller failures and cable-tension
violations. Robustness: the largest cart-mass disturbance (plant M multiplied
by 1 + Delta, Delta = 0, 10, ..., 100 %, the paper's Table II) and the largest
measurement-noise level (``state_source="estimate"``) at which each
controller still *converges*:

    converged  <=>  the run's settling metric (position within +-1 cm of the
                    target, swing within +-0.01 rad until the end) holds at least
                    over the last CONV_WINDOW s: ``metrics.settled``, the one rule
                    of sim, sweep and compare.

"Largest Delta" is the largest value with every smaller value in the sweep
also converged. Time series go to CSV (one file per run) so that every number
in the tables can be recomputed (tests/test_baselines.py does).

``python -m crane_ctrl.compare --out DIR [--scenario NAME ...] [--quick]``
"""

import argparse
import csv
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from . import __version__, backends, cables, outputs, scenarios, settings, settling
from . import config as config_mod
from . import report as report_mod
from .backends import WHOLE_LOOP
from .baselines import LQRController, NMPCController
from .errors import ConfigError, CraneError, PlannerError
from .experiment import plant_of, run_scenario, scenario_reference
from .hkf import FilterSettings
from .metrics import CONV_WINDOW
from .model import Params
from .settings import LoopConfig, Tuning

CONTROLLERS = ("hinf", "lqr", "nmpc")
DELTAS = tuple(range(0, 101, 10))          # % change of the plant's cart mass M
NOISE_LEVELS = (0.001, 0.003, 0.01, 0.03, 0.1)  # std of x1, x3, x5 noise (m, m, rad)
QUICK_SCENARIOS = ("s1_right", "s8_swing_and_move")
QUICK_DURATION = 5.0
QUICK_DELTAS = (0, 20, 50, 100)
QUICK_NOISE = (0.003, 0.03)
SERIES_COLUMNS = (["t"] + [f"x{i}" for i in range(1, 7)] + [f"xhat{i}" for i in range(1, 7)]
                  + [f"xd{i}" for i in range(1, 7)] + ["u1", "u2", "uff1", "uff2", "step_time"])
METRIC_KEYS = ("rmse_x1", "rmse_x2", "rmse_x3", "rmse_x4", "rmse_x5", "rmse_x6",
               "t_conv", "settling_time", "peak_swing", "effort", "effort_dev", "peak_u1",
               "peak_u2",
               "step_ms_median", "step_ms_max", "failures", "tension_violations",
               "final_pos_err", "final_swing", "converged", "diverged")


# ---------------------------------------------------------------- metrics ----
def metrics(result, Ts, u_hold) -> dict:
    """The comparison's figures of one run, from its ``experiment.ScenarioResult``.

    rmse_x1..6, t_conv (the latest 2 % band time of x_R, y_R, theta,
    ``metrics.convergence_times``; nan if one has not converged), settling_time
    and converged (``metrics.settled``), tension_violations
    (``metrics.tension_counts`` on the default geometry; -1 where the tensions are
    undefined) come from the experiment driver's metrics. Here: peak_swing
    max |theta|; effort sum |u_k|^2 Ts (the integral of |u|^2 under zero-order
    hold); effort_dev the same for u - u_hold (u_hold: the holding input,
    excluding the gravity load); peak_u1/2 max |u_i|; step_ms_* median/max
    compute time per step (ms); final_pos_err / final_swing: max over the last
    CONV_WINDOW s.
    """
    run, mt = result.run, result.metrics
    e = run.error
    out = {f"rmse_x{i + 1}": float(v) for i, v in enumerate(mt["rmse"])}
    out["t_conv"] = float(np.max(mt["convergence_times"][[0, 2, 4]]))  # nan propagates
    out["settling_time"] = float(mt["settling_time"])
    out["peak_swing"] = float(np.max(np.abs(run.x[:, 4])))
    out["effort"] = float(np.sum(run.u**2) * Ts)
    out["effort_dev"] = float(np.sum((run.u - np.asarray(u_hold)) ** 2) * Ts)
    out["peak_u1"], out["peak_u2"] = (float(v) for v in np.max(np.abs(run.u), axis=0))
    st = np.asarray(run.step_times, dtype=float) * 1e3
    out["step_ms_median"], out["step_ms_max"] = float(np.median(st)), float(np.max(st))
    win = slice(-max(1, int(round(CONV_WINDOW / Ts))), None)  # the last 0.5 s of samples
    out["final_pos_err"] = float(np.max(np.abs(e[win][:, [0, 2]])))
    out["final_swing"] = float(np.max(np.abs(run.x[win, 4])))
    out["converged"] = bool(mt["converged"])
    cab = mt["cables"]
    out["tension_violations"] = -1 if "error" in cab else cab["tension_violations"]
    return out


# ------------------------------------------------------------------- runs ----
class _Recorder:
    """Wraps a controller and keeps what it saw, so a diverged run still leaves data."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.rows = []
        for name in ("set_disturbance", "set_tension_projection"):  # where the inner has it
            if hasattr(inner, name):
                setattr(self, name, getattr(inner, name))

    @property
    def projected(self):
        """The wrapped controller's projected samples."""
        return self.inner.projected

    @property
    def torque_limited(self):
        """The wrapped controller's samples shaped by the torque limit."""
        return self.inner.torque_limited

    @property
    def torque_infeasible(self):
        """The wrapped controller's samples where no tension met the torque limit."""
        return self.inner.torque_infeasible

    @property
    def K(self):
        """The wrapped controller's gain."""
        return self.inner.K

    @property
    def failures(self):
        """The wrapped controller's held samples."""
        return self.inner.failures

    @property
    def stats(self):
        """The wrapped controller's solver counts."""
        return self.inner.stats

    def step(self, x_hat, u_prev, x_d, u_ff, k, t=0.0):
        """The wrapped controller's u, recorded with its inputs."""
        u = self.inner.step(x_hat, u_prev, x_d, u_ff, k, t)
        self.rows.append((t, np.array(x_hat), np.array(x_d), np.array(u), np.array(u_ff)))
        return u


def make_controller(name, params, tuning, config, nmpc_options=None):
    """The controller ``name`` of CONTROLLERS; "hinf" is the H-infinity controller of
    ``config.backend`` (None for a whole-loop backend such as c-loop: run_loop runs it)."""
    if name == "hinf":
        if config.backend in WHOLE_LOOP:
            return None
        return backends.make_controller(params, tuning, config)
    if name == "lqr":
        return LQRController(params, tuning)
    if name == "nmpc":
        return NMPCController(params, tuning, Ts=config.Ts, **(nmpc_options or {}))
    raise ValueError(f"controller must be one of {CONTROLLERS}; got {name!r}")


def run_one(spec: dict) -> dict:
    """One closed-loop run described by ``spec`` (picklable, for worker processes).

    Keys: scenario (Scenario), controller (name), params, tuning, config,
    filter_settings, disturbance_settings, seed, delta (fraction), noise (std or
    None), nmpc_options.
    Every run is ``experiment.run_scenario`` (a setpoint step to the target, the
    default cable geometry). Returns the spec's labels, the metrics and the time series.
    """
    sc, params, config = spec["scenario"], spec["params"], spec["config"]
    plant_params = plant_of(params, {"M": 100.0 * spec.get("delta", 0.0)})
    fs = spec.get("filter_settings")
    if spec.get("noise") is not None:
        config = dataclasses.replace(config, state_source="estimate")
        fs = dataclasses.replace(fs or FilterSettings(),
                                 meas_noise_std=np.full(3, float(spec["noise"])))
    inner = make_controller(spec["controller"], params, spec["tuning"], config,
                            spec.get("nmpc_options"))
    ctrl = None if inner is None else _Recorder(inner)
    label = {k: spec[k] for k in ("kind",) if k in spec}
    label.update(scenario=sc.name, controller=spec["controller"],
                 delta=float(spec.get("delta", 0.0)), noise=spec.get("noise"))
    tic = time.perf_counter()
    try:
        res = run_scenario(sc, params=params, plant_params=plant_params, tuning=spec["tuning"],
                           config=config, filter_settings=fs, seed=spec.get("seed", 0),
                           controller=ctrl, geom=cables.CableGeometry(),
                           disturbance_settings=spec.get("disturbance_settings"),
                           name=f"{sc.name}/{spec['controller']}")
    except CraneError as exc:  # divergence, or a Riccati failure under policy "raise"
        return {**label, **_partial(ctrl, exc), "wall": time.perf_counter() - tic}
    run = res.run
    series = {"t": run.t, "x": run.x, "x_hat": run.x_hat, "x_d": run.x_d, "u": run.u,
              "u_ff": run.u_ff, "step_times": run.step_times}
    m = metrics(res, config.Ts, u_hold=np.array([0.0, (params.M + params.m) * params.g]))
    m.update(failures=len(run.riccati_failures), diverged=False)
    return {**label, "metrics": m, "series": series, "error": "",
            "wall": time.perf_counter() - tic, "failure_list": list(run.riccati_failures)}


def _partial(ctrl, exc) -> dict:
    """What a diverged run leaves: the controller's recorded inputs (none for the C loop)."""
    rows = ctrl.rows if ctrl is not None else []
    n = len(rows)
    series = {"t": np.array([r[0] for r in rows]), "x": np.full((n, 6), np.nan),
              "x_hat": np.array([r[1] for r in rows]).reshape(n, 6),
              "x_d": np.array([r[2] for r in rows]).reshape(n, 6),
              "u": np.array([r[3] for r in rows]).reshape(n, 2),
              "u_ff": np.array([r[4] for r in rows]).reshape(n, 2),
              "step_times": np.full(n, np.nan)}
    m = {k: float("nan") for k in METRIC_KEYS}
    held = list(ctrl.failures) if ctrl is not None else []
    m.update(converged=False, diverged=True, failures=len(held))
    return {"metrics": m, "series": series, "error": str(exc).splitlines()[0][:300],
            "failure_list": held}


def write_series(path, series) -> None:
    """CSV with SERIES_COLUMNS, one row per sample, 10 significant digits (``%.10g``)."""
    n = len(series["t"])
    cols = [series["t"].reshape(n, 1), series["x"], series["x_hat"], series["x_d"],
            series["u"], series["u_ff"], np.asarray(series["step_times"]).reshape(n, 1)]
    data = np.hstack(cols) if n else np.zeros((0, len(SERIES_COLUMNS)))
    np.savetxt(path, data, delimiter=",", header=",".join(SERIES_COLUMNS), comments="",
               fmt="%.10g")


def read_series(path) -> dict:
    """Inverse of write_series: dict of arrays keyed as in RunResult."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {"t": data[:, 0], "x": data[:, 1:7], "x_hat": data[:, 7:13], "x_d": data[:, 13:19],
            "u": data[:, 19:21], "u_ff": data[:, 21:23], "step_times": data[:, 23]}


def _series_name(r) -> str:
    kind = r.get("kind", "nominal")
    tag = (f"_dM{r['delta'] * 100:.0f}" if kind == "mass" else
           f"_noise{r['noise']:g}" if kind == "noise" else "")
    return f"series_{kind}_{r['scenario']}_{r['controller']}{tag}.csv"


# ------------------------------------------------------------- comparison ----
def _fmt(v, nd=3):
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "—"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{nd}g}" if abs(v) >= 1e3 else f"{v:.{nd}f}"


def _largest(results, key):
    """Per controller: the largest sweep value with all smaller values converged."""
    out = {}
    for c in CONTROLLERS:
        rs = sorted((r for r in results if r["controller"] == c), key=lambda r: r[key])
        best = None
        for r in rs:
            if not r["metrics"]["converged"]:
                break
            best = r[key]
        out[c] = (best, rs)
    return out


def run_comparison(scenario_list, out_dir, *, params: Params | None = None, tuning=None,
                   config=None, filter_settings=None, seed: int = 0, quick: bool = False,
                   controllers=CONTROLLERS, robust_scenario=None, deltas=None,
                   noise_levels=None, nmpc_options=None, jobs: int = 1,
                   disturbance_settings=None,
                   plot: bool = True, t_min: dict | None = None) -> str:
    """Run the comparison; write CSVs, metrics.csv/json and plots into out_dir.

    Parameters
    ----------
    scenario_list : list of scenarios.Scenario (None/empty: all built-in; with
        ``quick``: QUICK_SCENARIOS)
    out_dir : folder for the outputs (created)
    params, tuning, config, filter_settings, seed, disturbance_settings : as for
        ``loop.run_loop``;
        config default ``LoopConfig(state_source="true", riccati_policy="hold")``
    quick : shorter runs (QUICK_DURATION), fewer sweep points
    robust_scenario : scenario for the mass/noise sweeps (default: the first)
    deltas : cart-mass changes in % (default DELTAS or QUICK_DELTAS)
    noise_levels : measurement noise std (default NOISE_LEVELS or QUICK_NOISE);
        (the filter is always available)
    jobs : worker processes (runs are independent)
    t_min : {scenario name: minimum time (s)} (:func:`minimum_times`), optional:
        adds Table C (settling per controller and its ratio to T_min), also
        written to ``tables.json`` as the sim writes its tables

    Returns
    -------
    str : a markdown section with the tables (numbers from these runs).
    """
    t_start = time.perf_counter()
    params = params or Params()
    tuning = tuning or Tuning()
    config = config or LoopConfig(state_source="true", riccati_policy="hold")
    if config.mass_estimate != "none":  # the baselines have no model to move
        raise ValueError(f"the comparison runs every controller on the same loop; "
                         f"mass_estimate={config.mass_estimate!r} is for the H-infinity "
                         "controller only: compare with mass_estimate = \"none\"")
    if quick:
        config = dataclasses.replace(config, duration=min(config.duration, QUICK_DURATION))
    scenario_list = scenario_list or default_scenarios(quick)
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"controllers must be a subset of {CONTROLLERS}; got {c!r}")
    deltas = tuple(deltas if deltas is not None else (QUICK_DELTAS if quick else DELTAS))
    noise_levels = tuple(noise_levels if noise_levels is not None
                         else (QUICK_NOISE if quick else NOISE_LEVELS))
    robust = robust_scenario or scenario_list[0]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = {"params": params, "tuning": tuning, "config": config,
            "filter_settings": filter_settings, "disturbance_settings": disturbance_settings,
            "seed": seed, "nmpc_options": nmpc_options}
    specs = _run_specs(base, scenario_list, controllers, robust, deltas, noise_levels)
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            results = list(pool.map(run_one, specs))
    else:
        results = [run_one(s) for s in specs]
    if 0 in deltas and robust.name in [sc.name for sc in scenario_list]:
        # Delta = 0 of the mass sweep is the nominal run of the robust scenario.
        results += [{**r, "kind": "mass", "delta": 0.0, "alias": True} for r in results
                    if r["kind"] == "nominal" and r["scenario"] == robust.name]

    wall = time.perf_counter() - t_start
    _write_outputs(out, results, {
        "wall_seconds": wall, "quick": quick, "jobs": jobs, "duration": config.duration,
        "Ts": config.Ts, "state_source": config.state_source, "backend": config.backend,
        "feedforward": config.feedforward, "riccati_policy": config.riccati_policy,
        "robust_scenario": robust.name, "deltas_pct": list(deltas),
        "noise_levels": list(noise_levels),
        "nmpc_options": nmpc_options or {}, "r": tuning.r, "rho": tuning.rho,
        "Q_diag": np.diag(tuning.Q).tolist()})
    table_c = settling_table(results, t_min) if t_min else None
    if table_c is not None:
        report_mod.write_json({"C": table_c.as_dict()}, out / "tables.json")
    if plot:
        plot_comparison(results, out, scenario_list[0].name, robust.name)
    return report(results, config=config, robust=robust.name, wall=wall,
                  quick=quick, table_c=table_c)


def default_scenarios(quick: bool) -> list:
    """The scenarios of a comparison that names none: all built-in, or QUICK_SCENARIOS."""
    return scenarios.get(list(QUICK_SCENARIOS) if quick else None)


def _run_specs(base: dict, scenario_list, controllers, robust, deltas, noise_levels) -> list:
    """The comparison's runs: every controller on every scenario (nominal), then on the
    robust scenario per cart-mass change (Delta = 0 only if the robust scenario is not
    among the nominal ones) and per measurement-noise level."""
    names = [s.name for s in scenario_list]
    specs = [{**base, "kind": "nominal", "scenario": s, "controller": c}
             for s in scenario_list for c in controllers]
    specs += [{**base, "kind": "mass", "scenario": robust, "controller": c, "delta": d / 100}
              for d in deltas if d != 0 or robust.name not in names for c in controllers]
    specs += [{**base, "kind": "noise", "scenario": robust, "controller": c, "noise": s}
              for s in noise_levels for c in controllers]
    return specs


def _write_outputs(out: Path, results, run_info: dict) -> None:
    """One CSV per run, metrics.csv, failures.json and run_info.json into ``out``."""
    rows = []
    for r in results:
        if not r.get("alias"):
            write_series(out / _series_name(r), r["series"])
        rows.append({"kind": r["kind"], "scenario": r["scenario"], "controller": r["controller"],
                     "delta_pct": round(r["delta"] * 100, 6),
                     "noise": "" if r["noise"] is None else r["noise"],
                     "series": _series_name(r if not r.get("alias") else {**r, "kind": "nominal"}),
                     **r["metrics"], "error": r["error"]})
    keys = list(rows[0].keys())
    with open(out / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    fails = [{"scenario": r["scenario"], "controller": r["controller"], "kind": r["kind"],
              "delta": r["delta"], "noise": r["noise"], **f}
             for r in results if not r.get("alias") for f in r["failure_list"]]
    (out / "failures.json").write_text(json.dumps(fails, indent=1))
    (out / "run_info.json").write_text(json.dumps(run_info, indent=1))


def report(results, *, config, robust, wall, quick, table_c=None) -> str:
    """The markdown section: the setup, the nominal table, Table C (``settling_table``,
    if given), the runs that stopped, the cart-mass and noise tables
    (``ROBUSTNESS_TABLES``)."""
    L = ["## Comparison: H-infinity vs LQR vs nonlinear MPC", ""]
    L.append(f"Measured by `crane_ctrl.compare` ({'quick' if quick else 'full'} run, "
             f"{wall:.0f} s wall time): Ts = {config.Ts} s, {config.duration} s per run, "
             f"state source `{config.state_source}`, feedforward `{config.feedforward}`, "
             f"H-infinity Riccati policy `{config.riccati_policy}`, backend "
             f"`{config.backend}` (its step times are in the table). "
             "Converged = settled (position within ±1 cm of the target, swing within "
             f"±0.01 rad until the end) for at least the last {CONV_WINDOW} s. "
             "Settling = that time (s, n/s: not settled); t_conv = latest 2 % band time "
             "of x_R, y_R, theta (the older rule). "
             "Effort = ∫|u|² dt; effort_dev = ∫|u − u_hold|² dt (without the gravity "
             "load). Tension violations: samples where a cable would be slack or over "
             "T_max (default geometry).")
    L.append("")
    L += _nominal_table(results)
    if table_c is not None:
        L += [table_c.markdown(), ""]
    L += _stopped_runs(results)
    L += _robustness_table(results, "mass", robust)
    L += _robustness_table(results, "noise", robust)
    return "\n".join(L)


def _nominal_table(results) -> list:
    """Markdown lines: one row per nominal run."""
    L = []
    L.append("| scenario | ctrl | RMSE x_R (m) | RMSE y_R (m) | RMSE θ (rad) | settling (s) | "
             "t_conv (s) | peak θ (rad) | effort (N²s) | effort_dev (N²s) | peak |F1| (N) | "
             "peak |F2| (N) | step ms med / max | failures | tension viol. | converged |")
    L.append("|" + "---|" * 16)
    for r in results:
        if r["kind"] != "nominal":
            continue
        m = r["metrics"]
        conv = "diverged" if m["diverged"] else _fmt(m["converged"])
        L.append(f"| {r['scenario']} | {r['controller']} | {_fmt(m['rmse_x1'])} | "
                 f"{_fmt(m['rmse_x3'])} | {_fmt(m['rmse_x5'])} | "
                 f"{'n/s' if np.isnan(m['settling_time']) else _fmt(m['settling_time'], 2)} | "
                 f"{_fmt(m['t_conv'], 2)} | "
                 f"{_fmt(m['peak_swing'])} | {_fmt(m['effort'], 4)} | "
                 f"{_fmt(m['effort_dev'], 4)} | {_fmt(m['peak_u1'], 1)} | "
                 f"{_fmt(m['peak_u2'], 1)} | {_fmt(m['step_ms_median'], 2)} / "
                 f"{_fmt(m['step_ms_max'], 1)} | {_fmt(m['failures'])} | "
                 f"{_fmt(m['tension_violations'])} | {conv} |")
    L.append("")
    return L


def minimum_times(scenario_list, params: Params, geom, config: LoopConfig,
                  planner: dict) -> dict:
    """{scenario name: T_min (s)}: the duration of each scenario's minimum-time planned
    move under ``[planner]`` (``experiment.scenario_reference``, the same plan as the
    sim's Table S), the limit Table C's ratios are taken against."""
    # the move's own minimum time: a weighing (planner.weigh_time) would plan in the run
    planner = {**planner, "reference": "mintime", "weigh_time": 0.0}
    out = {}
    for sc in scenario_list:
        try:
            out[sc.name] = float(scenario_reference(sc, params, geom, config,
                                                    planner).T_min_time)
        except PlannerError:  # no transfer within the limits: Table C says so
            out[sc.name] = None
    return out


def settling_table(results, t_min: dict) -> report_mod.Table:
    """Table C: the defined settling time (``crane_ctrl.settling``) of every controller's
    nominal step run per scenario, and its ratio to the scenario's minimum time."""
    nominal = {(r["scenario"], r["controller"]): r for r in results if r["kind"] == "nominal"}
    ctrls = [c for c in CONTROLLERS if any(k[1] == c for k in nominal)]
    rows = []
    for name, T in t_min.items():
        times = []
        for c in ctrls:
            r = nominal.get((name, c))
            t = None if r is None or r["error"] else r["metrics"]["settling_time"]
            times.append(None if t is None or np.isnan(t) else t)
        ratios = [None if t is None or T is None else t / T for t in times]
        rows.append([name, "no plan" if T is None else f"{T:.3f}",
                     *(report_mod.fmt_num(t, 2) for t in times),
                     *("-" if T is None else report_mod.fmt_num(q, 2) for q in ratios)])
    return report_mod.Table(
        "Table C (ours): settling time (s) per controller, step setpoints, and its ratio "
        "to T_min",
        ["scenario", "T_min", *ctrls, *(f"{c}/T_min" for c in ctrls)], rows,
        "Settling: the cart within ±1 cm of the target and |theta| within ±0.01 rad to "
        "the end (crane_ctrl.settling; n/c: never), each controller on the same plant, "
        "state source and setpoint step (crane_ctrl.compare). T_min: the scenario's "
        "minimum-time move (crane_ctrl.planner, [planner] limits), as in Table S.")


def _stopped_runs(results) -> list:
    """Markdown lines: the runs that raised, with their messages."""
    L = []
    stopped = [r for r in results if r["error"] and not r.get("alias")]
    if stopped:
        L.append("Runs that stopped early (metrics shown as —):")
        L.append("")
        for r in stopped:
            tag = (f", Δ = {r['delta'] * 100:.0f} %" if r["kind"] == "mass" else
                   f", σ = {r['noise']:g}" if r["kind"] == "noise" else "")
            L.append(f"- {r['scenario']} / {r['controller']} ({r['kind']}{tag}): "
                     f"{r['error'][:160]}")
        L.append("")
    return L


#: The robustness tables: kind -> (swept key, intro, label of the best column,
#: column header of a value, the best value as text, a converged cell's text).
ROBUSTNESS_TABLES = {
    "mass": ("delta",
             "**Cart-mass disturbance** (scenario `{robust}`, plant M × (1 + Δ), controllers "
             "keep the nominal model): final position error (max over the last window, m) "
             "per Δ; ✗ = not converged.",
             "largest converged Δ", lambda d: f"Δ={d * 100:.0f}%", lambda d: f"{d * 100:.0f} %",
             lambda m: f"{m['final_pos_err']:.3f}"),
    "noise": ("noise",
              "**Measurement noise** (scenario `{robust}`, state from the H-infinity Kalman "
              "filter, noise std on x_R, y_R, theta): RMSE x_R, y_R (m) / final position "
              "error (m); ✗ = not converged.",
              "largest converged std", lambda s: f"σ={s:g}", lambda s: f"{s:g}",
              lambda m: f"{m['rmse_x1']:.3f}, {m['rmse_x3']:.3f} / {m['final_pos_err']:.3f}"),
}


def _robustness_table(results, kind: str, robust: str) -> list:
    """Markdown lines of one robustness sweep (``ROBUSTNESS_TABLES``): per controller
    the largest converged value and a cell per value; none if the sweep has no run."""
    key, intro, label, head, best_text, cell = ROBUSTNESS_TABLES[kind]
    runs = [r for r in results if r["kind"] == kind]
    if not runs:
        return []
    values = sorted({r[key] for r in runs})
    L = [intro.format(robust=robust), "",
         f"| ctrl | {label} | " + " | ".join(head(v) for v in values) + " |",
         "|" + "---|" * (len(values) + 2)]
    for c, (best, rs) in _largest(runs, key).items():
        if not rs:
            continue
        cells = ["diverged" if m["diverged"] else cell(m) + ("" if m["converged"] else " ✗")
                 for m in (r["metrics"] for r in rs)]
        L.append(f"| {c} | {'none' if best is None else best_text(best)} | "
                 + " | ".join(cells) + " |")
    return L + [""]


def _pyplot():
    """pyplot on Agg (files only, never a window), imported only when a figure is
    drawn: matplotlib costs about a second of start-up to every command importing it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_comparison(results, out: Path, scenario: str, robust: str) -> None:
    """comparison_<scenario>.png (errors and inputs overlaid) and robustness_mass.png."""
    plt = _pyplot()
    nom = [r for r in results if r["kind"] == "nominal" and r["scenario"] == scenario]
    fig, axs = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    labels = ["x_R - x_R,d (m)", "y_R - y_R,d (m)", "theta (rad)", "F1 (N)", "F2 (N)"]
    for r in nom:
        s = r["series"]
        x = s["x"] if np.all(np.isfinite(s["x"])) else s["x_hat"]
        e = x - s["x_d"]
        for ax, y in zip(axs, (e[:, 0], e[:, 2], e[:, 4], s["u"][:, 0], s["u"][:, 1])):
            ax.plot(s["t"], y, label=r["controller"])
    for ax, lab in zip(axs, labels):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axs[0].legend()
    axs[-1].set_xlabel("t (s)")
    axs[0].set_title(f"scenario {scenario}: H-infinity vs LQR vs NMPC")
    fig.tight_layout()
    fig.savefig(out / f"comparison_{scenario}.png", dpi=110)
    plt.close(fig)
    mass = [r for r in results if r["kind"] == "mass"]
    if mass:
        fig, ax = plt.subplots(figsize=(6, 4))
        for c in CONTROLLERS:
            rs = sorted((r for r in mass if r["controller"] == c), key=lambda r: r["delta"])
            if rs:
                ax.plot([r["delta"] * 100 for r in rs],
                        [r["metrics"]["final_pos_err"] for r in rs], "o-", label=c)
        ax.axhline(settling.POS_TOL, color="k", ls="--", lw=0.8, label="1 cm")
        ax.set_xlabel("cart mass change Δ (%)")
        ax.set_ylabel("final position error (m)")
        ax.set_title(f"robustness to cart mass, scenario {robust}")
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "robustness_mass.png", dpi=110)
        plt.close(fig)


# -------------------------------------------------------------------- CLI ----
#: The comparison's own defaults where no --config is given: every controller on the
#: true state, the H-infinity one holding its gain on a sample without a solution.
COMPARE_DEFAULTS = {"state_source": "true", "riccati_policy": "hold"}


def _refuse_unused(cfg, source) -> None:
    """ConfigError for config settings the comparison would otherwise ignore silently."""
    if cfg.rho_factor is not None:
        raise ConfigError(f"{source}: tuning.rho_factor is not used by compare (one rho for "
                          "every scenario); give tuning.rho")
    if cfg.plant != cfg.params:
        raise ConfigError(f"{source}: [plant] is not used by compare (it runs the model's "
                          "crane and sweeps the masses itself); remove the [plant] keys")


def main(argv=None) -> int:
    """CLI entry point; returns the exit status (user errors: one line)."""
    ap = argparse.ArgumentParser(prog="python -m crane_ctrl.compare",
                                 description="H-infinity vs LQR vs NMPC on the same scenarios.")
    ap.add_argument("--out", required=True,
                    help="output folder (CSV, plots, metrics), replaced as a whole when the "
                         "comparison is complete")
    ap.add_argument("--config", metavar="FILE.toml",
                    help="TOML config as for the sim (crane, tuning, loop, filter); without "
                         "it: the defaults with state_source 'true' and riccati_policy 'hold'")
    ap.add_argument("--scenario", action="append", default=None,
                    help="scenario name (repeatable; default all, or the quick subset)")
    ap.add_argument("--quick", action="store_true",
                    help=f"{QUICK_DURATION:g} s runs, scenarios {', '.join(QUICK_SCENARIOS)} "
                         "unless given, fewer sweep points")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    ap.add_argument("--nominal-only", action="store_true",
                    help="only the nominal runs and Table C (no cart-mass or noise sweep)")
    ap.add_argument("--robust-scenario", default=None,
                    help="scenario for the mass and noise sweeps (default: the first)")
    settings.add_cli_options(ap)  # --seed, --rho, --duration, --state-source, --backend, ...
    args = ap.parse_args(argv)
    try:
        out = outputs.check_folder(args.out)
        cfg = config_mod.load(args.config)
        _refuse_unused(cfg, args.config)
        over = settings.cli_overrides(args)
        loop_over = {} if args.config else dict(COMPARE_DEFAULTS)
        loop_over.update({k.split(".")[1]: v for k, v in over.items() if k.startswith("loop.")})
        lc = dataclasses.replace(cfg.loop, **loop_over)
        tuning = (cfg.tuning if "tuning.rho" not in over
                  else dataclasses.replace(cfg.tuning, rho=over["tuning.rho"]))
        scs = scenarios.get(args.scenario) if args.scenario else None
        rob = scenarios.get([args.robust_scenario])[0] if args.robust_scenario else None
        if args.jobs < 1:
            raise ValueError(f"--jobs must be >= 1; got {args.jobs}")
        if args.nominal_only and rob is not None:
            raise ValueError("--robust-scenario names the sweeps' scenario; --nominal-only "
                             "runs no sweep: drop one of the two")
        sweeps = {"deltas": (), "noise_levels": ()} if args.nominal_only else {}
        with outputs.staged(out, "crane_ctrl.compare report") as stage:
            run_list = scs or default_scenarios(args.quick)
            t_min = minimum_times(run_list, cfg.params, cfg.geom, lc,
                                  cfg.raw.get("planner", {}))
            md = run_comparison(run_list, stage, params=cfg.params, tuning=tuning, config=lc,
                                filter_settings=cfg.filter_settings,
                                seed=over.get("seed", cfg.seed), quick=args.quick,
                                robust_scenario=rob, jobs=args.jobs,
                                disturbance_settings=cfg.disturbance_settings, t_min=t_min,
                                **sweeps)
            (stage / "comparison.md").write_text(md)
    except ValueError as exc:  # CraneError is a ValueError
        raise SystemExit(f"error: {exc}") from None
    if not args.quiet:
        sys.stdout.write(md + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
