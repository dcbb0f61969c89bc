"""``python -m crane_ctrl.sim``: the paper's Section 6 experiments as a reproducible report.

By default: the 8 setpoint scenarios on the nominal crane (Tables I, III, IV and
two figures each), a cart-mass sweep Delta a = 0..60 % on the plant only
(Table II, on one representative scenario, see ``[sweep]`` in the config) plus
payload-mass and link-length sweeps, each run with and without offset-free
tracking (``--no-offset-free`` turns it off for the main runs), and
(if ``crane_ctrl.refs`` / ``crane_ctrl.cables`` exist) cable tensions per run
and a step-vs-flat-transfer table. Output folder: ``report.md``,
``results.json``, ``csv/<run>.csv``, ``fig/<run>_*.png``.

Public API: :func:`run_scenario` (one closed-loop run -> :class:`ScenarioResult`).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__, cables, compare, outputs, report, scenarios, settings
from . import config as config_mod
from .errors import CraneError

# The experiment driver's API, re-exported: crane_ctrl.sim.run_scenario is public (DESIGN.md).
from .experiment import (  # noqa: F401
    PlanCache,
    SampledReference,
    ScenarioResult,
    cable_summary,
    initial_operating_point,
    min_rho_at_start,
    plant_of,
    run_scenario,
    scenario_reference,
    transfer_metrics,
)
from .model import Params
from .refs import flat_transfer

# -- jobs (run in worker processes) ------------------------------------------------

@dataclass(frozen=True)
class Job:
    name: str
    kind: str               # "scenario" | "sweep" | "transfer" | "planned" | "step"
    scenario: scenarios.Scenario
    delta: float = 0.0      # error of the plant's parameter ``param`` (percent)
    param: str = "M"        # "M" (cart mass), "m" (payload mass), "L3" (link length)
    offset_free: bool | None = None  # None: the config's loop.offset_free
    rho: float | None = None
    transfer_T: float | None = None
    plots: bool = False


PARAM_LABELS = {"M": "cart mass M", "m": "payload mass m", "L3": "link length L3"}
PARAM_TAGS = {"M": "da", "m": "dm", "L3": "dL"}


def plant_params(params: Params, job: Job) -> Params:
    """The plant of a job: ``params`` with ``job.param`` scaled by (1 + delta/100)."""
    return plant_of(params, {job.param: job.delta})


def sweep_name(scenario: str, param: str, delta: float, offset_free: bool,
               configured: bool) -> str:
    """Run name of a sweep point; the config's own mode keeps the plain name
    (``sweep_<s>_da30``), the other mode gets ``_of`` (on) or ``_noof`` (off)."""
    base = f"sweep_{scenario}_{PARAM_TAGS[param]}{delta:g}"
    return base if offset_free == configured else base + ("_of" if offset_free else "_noof")


def _execute(job: Job, cfg: config_mod.SimConfig, out: Path,
             previous: Path | None = None, plans: Path | None = None) -> dict:
    """Run one job, write its CSV (and figures); return its JSON-ready record.

    ``previous``: the figure folder of the previous report, or None; a figure whose
    key (its data, title and plotting code, ``report.figure_key``) is unchanged is
    copied from there instead of drawn. ``plans``: the previous report's plan folder,
    or None; a planned move whose inputs and code are unchanged is loaded from there
    (``experiment.PlanCache``) instead of planned. Every plan used goes into
    ``out/plans``."""
    lc = cfg.loop if job.offset_free is None else dataclasses.replace(
        cfg.loop, offset_free=job.offset_free,
        # the mass estimate comes from d_hat: off with the offset-free tracking
        mass_estimate=cfg.loop.mass_estimate if job.offset_free else "none")
    planner = cfg.raw.get("planner")
    if job.kind == "planned":  # Table S: the minimum-time move, cables kept taut
        lc = dataclasses.replace(lc, tension_projection=True)
        planner = {**(planner or {}), "reference": "mintime"}
    elif job.kind == "step":  # Table S with reference = "mintime": the setpoint step
        planner = {**(planner or {}), "reference": "step"}
    rec = {"name": job.name, "kind": job.kind, "scenario": job.scenario.name,
           "delta_percent": job.delta, "param": job.param, "offset_free": lc.offset_free,
           "reference": "flat" if job.transfer_T else "step"}
    if (planner or {}).get("weigh_time", 0.0) > 0 and not lc.offset_free:
        # the weight comes from d_hat: a run without offset-free tracking (Table II's
        # other mode) cannot weigh; it plans on the model, and the report counts it
        planner = {**planner, "weigh_time": 0.0}
        rec["weighing_skipped"] = True
    try:
        tuning = cfg.tuning if job.rho is None else dataclasses.replace(cfg.tuning, rho=job.rho)
        rec["rho"] = tuning.rho
        plant = plant_params(cfg.plant, job)
        reference = None
        if not job.transfer_T:  # planner.reference: the step, or the planned move
            cache = PlanCache(read=plans, write=out / PLANS)
            reference = scenario_reference(job.scenario, cfg.params, cfg.geom, lc, planner,
                                           cache)
            if cache.sources:  # where the plan came from: planned, cache or memory
                rec["plan_source"] = [k for k in cache.sources if k != "unreadable"][0]
                if "unreadable" in cache.sources:
                    rec["plan_cache_unreadable"] = True
            if reference is not None:
                rec["reference"] = "mintime"
                if getattr(reference, "weigh", None) is None:  # a weighed move plans in the run
                    rec["T_min_time"] = reference.T_min_time
        if job.transfer_T:
            reference = flat_transfer(job.scenario.start, job.scenario.target, job.transfer_T,
                                      cfg.params, cables=cfg.geom)
            reference = SampledReference(reference, cfg.loop.Ts, cfg.loop.n_samples)
        # the backend is lc.backend (loop.run_loop builds its controller, honouring
        # warm_start and the policy like every other setting of [loop])
        res = run_scenario(job.scenario, params=cfg.params, plant_params=plant, tuning=tuning,
                           config=lc, filter_settings=cfg.filter_settings, seed=cfg.seed,
                           reference=reference, geom=cfg.geom,
                           name=job.name, disturbance_settings=cfg.disturbance_settings)
    except (CraneError, ValueError, ArithmeticError) as exc:
        # A run that fails numerically (no Riccati solution, a diverged filter
        # or plant) is a result to report, not a crash of the whole sim.
        rec["error"] = f"{type(exc).__name__}: {exc}"
        return rec
    rec.update(res.metrics)
    if "weighing" in res.metrics:  # the move planned on the weighed model during the run
        rec["T_min_time"] = res.metrics["weighing"]["T_min_time"]
        rec["weighed"] = True
    if job.kind in ("scenario", "transfer", "step"):
        T_arr = job.transfer_T or cfg.transfer_T
        rec["transfer_metrics"] = transfer_metrics(res.run, job.scenario.x_target(), T_arr)
    csv_path = out / "csv" / f"{job.name}.csv"
    csv_path.parent.mkdir(exist_ok=True)  # workers write into the staged report folder
    report.write_csv(res.run, csv_path)
    rec["csv"] = str(csv_path.relative_to(out))
    rec["figures"] = []
    if job.plots:
        title = f"{job.name} ({job.scenario.description})"
        run = res.run
        for suffix, key, draw in (
                ("states", report.states_key(run, title),
                 lambda p, key: report.plot_states(run, p, title, key=key)),
                ("inputs_errors", report.inputs_errors_key(run, title, cfg.geom),
                 lambda p, key: report.plot_inputs_errors(run, p, title, geom=cfg.geom,
                                                          key=key))):
            p = out / "fig" / f"{job.name}_{suffix}.png"
            p.parent.mkdir(exist_ok=True)
            report.cached_figure(p, key, previous, draw)
            rec["figures"].append(str(p.relative_to(out)))
    return report._jsonable(rec)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m crane_ctrl.sim",
        description="Run the paper's simulation experiments (Tables I-IV, figures) and write "
                    "a report (report.md, results.json, CSV, PNG) into --out.")
    ap.add_argument("--out", default="out/sim",
                    help="output folder, replaced as a whole when the report is complete "
                         "(default: out/sim)")
    ap.add_argument("--scenario", action="append", metavar="NAME",
                    help="run only this scenario (repeatable; default: all, see --list)")
    ap.add_argument("--only", metavar="NAME",
                    help="run exactly this scenario once: no Table II sweep, no flat transfer")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    ap.add_argument("--config", metavar="FILE.toml",
                    help="TOML file overriding the defaults (every key checked); a built-in "
                         "one by name, e.g. 'default' or 'builtin:default' (docs/config.md)")
    ap.add_argument("--no-plots", action="store_true",
                    help="do not write PNG figures (no fig/ folder)")
    ap.add_argument("--no-figure-cache", action="store_true",
                    help="draw every figure (default: copy a figure of the report being "
                         "replaced when its data, title and plotting code are unchanged)")
    ap.add_argument("--no-plan-cache", action="store_true",
                    help="plan every move (default: load a planned move from the report "
                         "being replaced, its plans/ folder, when its inputs and the code are "
                         "unchanged)")
    ap.add_argument("--quiet", action="store_true",
                    help="print nothing but errors (no progress, no tables)")
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    settings.add_cli_options(ap)  # --seed, --duration, --state-source, --backend, ...
    settings.add_deprecated_option(ap, "--state", "loop.state_source")
    ap.add_argument("--no-offset-free", action="store_true",
                    help="main runs without the disturbance estimate (u = u_ff - K e with the "
                         "nominal masses); Table II shows both modes anyway")
    ap.add_argument("--compare", action="store_true",
                    help="append the comparison section of crane_ctrl.compare to the report")
    ap.add_argument("--min-rho", action="store_true",
                    help="report min rho (Eq 49 feasibility) at each scenario's initial "
                         "operating point")
    ap.add_argument("--rho-factor", type=float, metavar="F",
                    help="use rho = F * min_rho per scenario (implies --min-rho); F > 1")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="worker processes (default: number of CPUs; 1 runs in-process)")
    return ap


def _settings(cfg, args) -> dict:
    lc = cfg.loop
    return {"params": dataclasses.asdict(cfg.params), "plant": dataclasses.asdict(cfg.plant),
            "Ts": lc.Ts, "duration": lc.duration,
            "substeps": lc.substeps, "feedforward": lc.feedforward,
            "state_source": lc.state_source, "riccati_policy": lc.riccati_policy,
            "offset_free": lc.offset_free, "mass_estimate": lc.mass_estimate,
            "tension_projection": lc.tension_projection, "torque_limit": lc.torque_limit,
            "planner": cfg.raw.get("planner"),
            "sweep_payload": list(cfg.sweep_payload),
            "sweep_link": list(cfg.sweep_link),
            "Q_diag": np.diag(cfg.tuning.Q).tolist(), "r": cfg.tuning.r, "rho": cfg.tuning.rho,
            "seed": cfg.seed, "backend": lc.backend, "config_sources": list(cfg.sources),
            "sweep_scenario": cfg.sweep_scenario, "sweep_deltas": list(cfg.sweep_deltas),
            "transfer_T": cfg.transfer_T if cfg.transfer_enabled else None,
            "filter": None if cfg.filter_settings is None else {
                "theta_bar": cfg.filter_settings.theta_bar,
                "meas_noise_std": cfg.filter_settings.meas_noise_std.tolist(),
                "q_accel": cfg.filter_settings.q_accel},
            "disturbance": None if cfg.disturbance_settings is None else {
                "q_d": list(cfg.disturbance_settings.q_d),
                "P0_d": list(cfg.disturbance_settings.P0_d),
                "q_x_rest": cfg.disturbance_settings.q_x_rest,
                "motion_speed": cfg.disturbance_settings.motion_speed,
                "motion_rate": cfg.disturbance_settings.motion_rate}}


def _prepare(args):
    """Validate everything that can fail before any simulation starts."""
    cfg = config_mod.load(args.config)
    over = settings.cli_overrides(args)
    loop_over = {k.split(".")[1]: v for k, v in over.items() if k.startswith("loop.")}
    if args.no_offset_free:
        loop_over["offset_free"] = False
        loop_over.setdefault("mass_estimate", "none")
    try:
        lc = dataclasses.replace(cfg.loop, **loop_over)
        tuning = (cfg.tuning if "tuning.rho" not in over
                  else dataclasses.replace(cfg.tuning, rho=over["tuning.rho"]))
    except ValueError as exc:
        raise CraneError(f"option: {exc}") from None
    if args.rho_factor is None:  # the option, else the config's tuning.rho_factor
        args.rho_factor = cfg.rho_factor
    if args.rho_factor is not None and not (np.isfinite(args.rho_factor)
                                            and args.rho_factor > 1):
        raise CraneError(f"--rho-factor must be a number > 1 (tuning.rho_factor; rho = F x "
                         f"min rho, and min rho is the edge of feasibility); "
                         f"got {args.rho_factor}")
    if args.jobs < 1:
        raise CraneError(f"--jobs must be >= 1; got {args.jobs}")
    cfg = dataclasses.replace(cfg, loop=lc, tuning=tuning, seed=over.get("seed", cfg.seed))
    planner_over = {k.split(".")[1]: v for k, v in over.items() if k.startswith("planner.")}
    if planner_over:  # --reference / --theta-max / --t-max-margin over [planner]
        cfg = dataclasses.replace(cfg, raw={**cfg.raw, "planner": {
            **cfg.raw.get("planner", {}), **planner_over}})
    if args.only is not None and args.scenario:
        raise CraneError("--only runs one scenario; drop --scenario (or --only)")
    chosen = scenarios.get([args.only] if args.only is not None else args.scenario)
    out = outputs.check_folder(args.out)
    use_compare = None
    if args.compare:
        if cfg.loop.mass_estimate != "none":
            raise CraneError(f"--compare runs the LQR and NMPC baselines, which cannot use "
                             f"mass_estimate={cfg.loop.mass_estimate!r}; drop one of the two")
        use_compare = compare
    return cfg, chosen, out, use_compare


def _workspace_checks(cfg, jobs) -> None:
    if cfg.geom is None:
        return
    for job in jobs:
        plant = plant_params(cfg.plant, job)
        for what, pt in (("start", job.scenario.start), ("target", job.scenario.target)):
            extra = (f" (plant {PARAM_LABELS[job.param]} {job.delta:+g} %)" if job.delta
                     else "")
            cables.check_point(*pt, plant, cfg.geom,
                               what=f"scenario {job.scenario.name!r}: {what}{extra}")


def pool_tasks(jobs, n_workers: int) -> list[list[Job]]:
    """The jobs grouped into the worker pool's tasks, the longest first.

    The planned moves (Table S) go into ``ceil(n_workers / 2)`` tasks (one with 2
    workers): each process that plans pays the NLP's build with its first plan (0.52
    against 0.30 s CPU for a later one; 0.73 s while the spline basis came from
    scipy.interpolate, 2026-12-18, docs/planner.md), and with the default jobs the
    8 moves took a little longer than all the other runs together (8.5 s against
    6.6 s in one run at load 4, docs/speed.md), which the other workers share
    meanwhile; the moves' progress
    lines come when their task ends. Then the runs that draw figures (~1 s per figure
    drawn), the flat transfers (~2x a setpoint run), the other runs, each group in its
    order. Every job's result is independent of where and when it runs
    (tests/test_sim.py: the outputs of ``--jobs 1`` and ``--jobs 2`` are
    byte-identical)."""
    planned = [j for j in jobs if j.kind == "planned"]
    n_plan = min(len(planned), -(-n_workers // 2))
    tasks = [planned[i::n_plan] for i in range(n_plan)]
    rest = sorted((j for j in jobs if j.kind != "planned"),
                  key=lambda j: (not j.plots, j.kind != "transfer"))  # stable
    return tasks + [[j] for j in rest]


def _execute_task(task: list, cfg, out: Path, previous: Path | None,
                  plans: Path | None) -> list:
    """:func:`_execute` of each job of one pool task, in order (their records)."""
    return [_execute(job, cfg, out, previous, plans) for job in task]


def _run_jobs(jobs, cfg, out, n_workers, quiet: bool = False,
              previous: Path | None = None, side_tasks: tuple = (),
              plans: Path | None = None) -> dict:
    """Run the jobs (in-process with one worker, else in a process pool) and return
    their records by name in the jobs' order. ``side_tasks``: picklable callables
    without arguments run beside them (the workspace figure), before the jobs in the
    pool (the first free worker takes them), after them in-process."""
    records = {}
    t0 = time.perf_counter()

    def progress(i, rec):
        if quiet:
            return
        msg = rec.get("error") or (f"RMSE x1 {rec['rmse'][0]:.4f} m, x3 {rec['rmse'][2]:.4f} m, "
                                   f"run {rec['wall_time_s']:.2f} s")
        print(f"[{i}/{len(jobs)}] {rec['name']}: {msg} (elapsed {time.perf_counter() - t0:.1f} s)",
              file=sys.stderr, flush=True)

    if n_workers == 1:
        for i, job in enumerate(jobs, 1):
            records[job.name] = _execute(job, cfg, out, previous, plans)
            progress(i, records[job.name])
        for task in side_tasks:
            task()
    else:
        with ProcessPoolExecutor(max_workers=n_workers) as pool:
            sides = [pool.submit(task) for task in side_tasks]
            futs = [pool.submit(_execute_task, task, cfg, out, previous, plans)
                    for task in pool_tasks(jobs, n_workers)]
            i = 0
            for fut in as_completed(futs):
                for rec in fut.result():
                    i += 1
                    records[rec["name"]] = rec
                    progress(i, rec)
            for fut in sides:
                fut.result()  # its error, if any
    return {job.name: records[job.name] for job in jobs}


def main(argv=None) -> int:
    """CLI entry point; returns the exit status (user errors: one line, SystemExit(1))."""
    args = _parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if args.list:
        for s in scenarios.get():
            th = f", theta0 {s.theta0:g} rad" if s.theta0 else ""
            print(f"{s.name:20s} {s.start} -> {s.target}{th}: {s.description}")
        return 0
    try:
        return _main(args)
    except CraneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(1) from None


def _main(args) -> int:
    wall0 = time.perf_counter()
    cfg, chosen, out, compare = _prepare(args)

    rho_of, min_rhos = {}, {}
    if args.min_rho or args.rho_factor is not None:
        for s in chosen:
            min_rhos[s.name] = min_rho_at_start(s, cfg.params, cfg.tuning, cfg.loop)
            if args.rho_factor is not None:
                rho_of[s.name] = args.rho_factor * min_rhos[s.name]
    jobs, sweep_sc, transfer = plan_jobs(cfg, chosen, args, rho_of)
    _workspace_checks(cfg, jobs)

    say = (lambda *a, **k: None) if args.quiet else print
    n_workers = min(args.jobs, len(jobs))
    say(f"running {len(jobs)} closed-loop runs of {cfg.loop.duration:g} s "
        f"({n_workers} worker(s)) into {out}/", file=sys.stderr)
    previous = _previous_figures(out, args)
    plans = _previous_plans(out, args)
    with outputs.staged(out, "crane_ctrl.sim report") as stage:
        t_runs = time.perf_counter()
        # the workspace figure beside the runs (drawing it takes seconds)
        figure = (not args.no_plots and cfg.geom is not None)
        side = (functools.partial(_workspace_figure, stage, cfg, chosen, previous),) \
            if figure else ()
        records = _run_jobs(jobs, cfg, stage, n_workers, args.quiet, previous=previous,
                            side_tasks=side, plans=plans)
        t_runs = time.perf_counter() - t_runs
        ctx = {"cfg": cfg, "chosen": chosen, "records": records, "sweep_sc": sweep_sc,
               "min_rhos": min_rhos, "rho_of": rho_of, "transfer": transfer, "args": args,
               "workspace_figure": WORKSPACE_FIGURE if figure else None}
        tables = build_tables(ctx)
        for t in tables.values():
            say(t.text() + "\n")
        sections = []
        if compare is not None:
            say("running the comparison (crane_ctrl.compare)", file=sys.stderr)
            sections.append(compare.run_comparison(
                chosen, stage, params=cfg.params, tuning=cfg.tuning, config=cfg.loop,
                filter_settings=cfg.filter_settings, seed=cfg.seed,
                disturbance_settings=cfg.disturbance_settings,
                t_min=_minimum_times(records, chosen, cfg)))
        wall = time.perf_counter() - wall0
        timing = {"wall_time_s": wall, "runs_wall_time_s": t_runs, "workers": n_workers,
                  "n_runs": len(jobs),
                  "sum_run_time_s": sum(r.get("wall_time_s", 0.0) for r in records.values()),
                  "sum_step_time_s": sum(r.get("step_time_total_s", 0.0)
                                         for r in records.values())}
        _write_report(stage, ctx, tables, timing, sections)
    say(f"wrote {out / 'report.md'}, {out / 'results.json'} and {len(records)} CSV files "
        f"in {wall:.1f} s", file=sys.stderr)
    failed = [r for r in records.values() if "error" in r]
    if failed:
        print(f"error: {len(failed)} run(s) failed; first: {failed[0]['name']}: "
              f"{failed[0]['error']}", file=sys.stderr)
        return 1
    return 0


def main_reference(cfg) -> str:
    """The reference of the sim's main and sweep runs (planner.reference)."""
    return (cfg.raw.get("planner") or {}).get("reference", "step")


#: Table S's extra run of a scenario along the reference the main runs do not use:
#: main reference -> (job kind, run-name prefix)
TABLE_S_EXTRA = {"step": ("planned", "planned_"), "mintime": ("step", "step_")}


def runs_along(records, chosen, cfg, reference: str) -> list:
    """The record of each chosen scenario's run along ``reference`` ("step" or
    "mintime"), None where there is none: the main run when that is the config's
    reference, else Table S's extra run."""
    if reference == main_reference(cfg):
        return [records.get(s.name) for s in chosen]
    prefix = TABLE_S_EXTRA[main_reference(cfg)][1]
    return [records.get(prefix + s.name) for s in chosen]


def _minimum_times(records, chosen, cfg) -> dict | None:
    """{scenario: T_min} of the planned moves (Table S) for compare's Table C (None
    without them, or with a failed one)."""
    planned = runs_along(records, chosen, cfg, "mintime")
    if not all(r is not None and "T_min_time" in r for r in planned):
        return None
    return {s.name: r["T_min_time"] for s, r in zip(chosen, planned)}


def plan_jobs(cfg, chosen, args, rho_of) -> tuple[list, list, bool]:
    """The runs of a sim: (jobs, the scenarios of the Table II sweeps, flat transfers on?)."""
    plots = not args.no_plots
    jobs = [Job(s.name, "scenario", s, rho=rho_of.get(s.name), plots=plots) for s in chosen]
    if args.only is not None:
        sweep_sc = []  # exactly one run
    elif cfg.sweep_scenario == "all":
        sweep_sc = chosen
    else:
        named = [s for s in chosen if s.name == cfg.sweep_scenario]
        sweep_sc = named or chosen[:1]
    conf_of = cfg.loop.offset_free
    for s in sweep_sc:
        for param, deltas in (("M", cfg.sweep_deltas), ("m", cfg.sweep_payload),
                              ("L3", cfg.sweep_link)):
            for d in sorted(set(deltas) | {0}):
                for of in (conf_of, not conf_of):  # both modes, side by side in Table II
                    if d == 0 and (of == conf_of or param != "M"):
                        continue  # the nominal run of this mode exists once
                    jobs.append(Job(sweep_name(s.name, param, d, of, conf_of), "sweep", s,
                                    delta=d, param=param, offset_free=of,
                                    rho=rho_of.get(s.name)))
    if (cfg.raw.get("planner") or {}).get("moves_table") and args.only is None:
        kind, prefix = TABLE_S_EXTRA[main_reference(cfg)]
        jobs += [Job(prefix + s.name, kind, s, rho=rho_of.get(s.name)) for s in chosen]
    transfer = cfg.transfer_enabled and args.only is None
    if transfer:
        jobs += [Job(f"flat_{s.name}", "transfer", s, rho=rho_of.get(s.name),
                     transfer_T=cfg.transfer_T) for s in chosen]
    return jobs, sweep_sc, transfer


def _previous_folder(out: Path, name: str) -> Path | None:
    """Folder ``name`` of the report being replaced (a cache), or None when ``out`` holds
    no crane-hinf report or the report has no such folder."""
    folder = Path(out) / name
    return folder if (Path(out) / outputs.MARKER).exists() and folder.is_dir() else None


def _previous_figures(out: Path, args) -> Path | None:
    """The figure folder of the report being replaced (the figure cache), or None."""
    return None if args.no_plots or args.no_figure_cache else _previous_folder(out, "fig")


#: the report's folder of the planned moves its runs used (experiment.PlanCache)
PLANS = "plans"


def _previous_plans(out: Path, args) -> Path | None:
    """The plan folder of the report being replaced (the plan cache), or None."""
    return None if args.no_plan_cache else _previous_folder(out, PLANS)


#: the workspace figure's path in the report folder
WORKSPACE_FIGURE = "fig/workspace.png"


def _workspace_figure(stage: Path, cfg, chosen, previous: Path | None) -> None:
    """The cable workspace and the scenarios' moves into the staged report's
    ``WORKSPACE_FIGURE``: drawn, or copied from the figure cache (``previous``)."""
    (stage / "fig").mkdir(exist_ok=True)
    report.cached_figure(
        stage / WORKSPACE_FIGURE, report.workspace_key(cfg.params, cfg.geom, chosen),
        previous, lambda p, key: report.plot_workspace(cfg.params, cfg.geom, chosen, p,
                                                       key=key))


def _write_report(stage: Path, ctx, tables, timing, sections) -> None:
    """results.json and report.md into the staged folder."""
    cfg, chosen, args = ctx["cfg"], ctx["chosen"], ctx["args"]
    results = {"settings": {**_settings(cfg, args),
                            # what Table II ran on (the named one, or the first chosen
                            # scenario when --scenario leaves it out)
                            "sweep_scenarios_run": [sc.name for sc in ctx["sweep_sc"]]},
               "timing": timing,
               "scenarios": [dataclasses.asdict(s) for s in chosen],
               "min_rho": ctx["min_rhos"], "runs": ctx["records"],
               "tables": {k: t.as_dict() for k, t in tables.items()}}
    report.write_json(results, stage / "results.json")
    (stage / "report.md").write_text(render_markdown(ctx, tables, timing, sections))


# -- tables and report -----------------------------------------------------------

def _ok(records):
    return [r for r in records if "error" not in r]


def build_tables(ctx) -> dict:
    """Tables I-IV, Table II side by side, min rho, cables and transfers from the records."""
    cfg, records = ctx["cfg"], ctx["records"]
    main_runs = _ok(records[s.name] for s in ctx["chosen"])
    tables = {}
    tables["I"] = report.metric_table(
        "Table I (ours): tracking RMSE per state, nominal model", "scenario", main_runs, "rmse",
        note="Units: m, m/s, m, m/s, rad, rad/s; RMSE of x - x_d over the whole run.")
    # Table II: one row per delta; mean over the sweep scenarios.
    rows = []
    for d in cfg.sweep_deltas:
        recs = _ok(records[s.name] if d == 0 else records[f"sweep_{s.name}_da{d:g}"]
                   for s in ctx["sweep_sc"])
        if recs:
            rows.append([f"{d:g}%"] + [report.fmt_num(v) for v in
                                        np.mean([r["rmse"] for r in recs], axis=0)])
    which = (f"mean over {len(ctx['sweep_sc'])} scenarios" if len(ctx["sweep_sc"]) > 1
             else f"scenario {ctx['sweep_sc'][0].name}" if ctx["sweep_sc"]
             else "not run (--only)")
    tables["II"] = report.Table(
        f"Table II (ours): tracking RMSE with the plant's cart mass M (1 + Delta a), {which}",
        ["Delta a"] + [f"RMSE {s}" for s in report.STATE_LABELS], rows,
        "The controller and filter keep the nominal model (M = 1 kg); offset-free tracking "
        + ("on" if cfg.loop.offset_free else "off") + " (both modes: the side-by-side table).")
    side = offset_free_table(ctx)
    if side is not None:
        tables["II_of"] = side
    note3 = ("" if cfg.loop.state_source == "estimate"
             else "Run with --state true: the controller used the true state (no filter).")
    tables["III"] = report.metric_table(
        "Table III (ours): RMSE of the H-infinity Kalman filter's estimates", "scenario",
        main_runs, "estimation_rmse", note=note3)
    tables["IV"] = report.metric_table(
        "Table IV (ours): convergence time per state (s)", "scenario", main_runs,
        "convergence_times", digits=2,
        note="Last entry into the 2 % band of loop.convergence_times; n/c = still outside "
             "at the end of the run." + (
                 " Along planned moves the tracking error x - x_d stays small, so the band "
                 "is mostly its floor (1 mm, 2 cm/s, 2 mrad, 0.05 rad/s) and a time is the "
                 "last noise excursion past it, not the move's settling (see the Settling "
                 "table)." if main_reference(cfg) == "mintime" else ""))
    step_runs, planned = (_ok(r for r in runs_along(records, ctx["chosen"], cfg, ref)
                              if r is not None) for ref in ("step", "mintime"))
    tables["settling"] = settling_table(main_runs + (
        planned if main_reference(cfg) == "step" else step_runs))  # + Table S's extra runs
    if step_runs and planned:
        tables["S"] = step_vs_planned_table(step_runs, planned)
    if ctx["min_rhos"]:
        tables["rho"] = report.Table(
            "min rho at each scenario's initial operating point (Eq 49)",
            ["scenario", "min rho", "rho used"],
            [[n, f"{v:.4g}", f"{records[n].get('rho', float('nan')):.4g}"]
             for n, v in ctx["min_rhos"].items()])
    cab = [r for r in records.values() if r.get("cables") and "error" not in r["cables"]]
    if cab:
        # with loop.torque_limit: the samples it shaped, per run
        limited = all(r.get("torque_limited") is not None for r in cab)
        tables["cables"] = report.Table(
            "Cable tensions and winch torques per run",
            ["run", "T min (N)", "T max (N)", "slack samples", "over-limit samples",
             "peak torque 1 (N m)", "peak torque 2 (N m)"]
            + (["torque-limited samples"] if limited else []),
            [[r["name"], f"{r['cables']['T_min_seen']:.2f}", f"{r['cables']['T_max_seen']:.2f}",
              r["cables"]["slack_samples"], r["cables"]["over_limit_samples"],
              f"{r['cables']['peak_torque'][0]:.3f}", f"{r['cables']['peak_torque'][1]:.3f}"]
             + ([r["torque_limited"]] if limited else []) for r in cab],
            f"Limits: T_min = {cfg.geom.T_min:g} N (slack), T_max = {cfg.geom.T_max:g} N; "
            "tensions of the applied u (cart forces), torques with drum inertia (limit r T_max = "
            f"{cfg.geom.drum_radius * cfg.geom.T_max:g} N m; planned moves keep "
            "planner.torque_margin below it"
            + ("; loop.torque_limit holds the torque the model predicts at the estimate "
               "within r (T_max - projection_margin)" if limited else "") + ").")
    if ctx["transfer"]:
        rows = []
        for s in ctx["chosen"]:
            step = runs_along(records, [s], cfg, "step")[0]
            # the setpoint step (the main run or Table S's), else the main run as it is
            first = ("step", step) if step is not None else (main_reference(cfg),
                                                              records[s.name])
            for ref, r in (first, ("flat", records[f"flat_{s.name}"])):
                if "error" in r:
                    rows.append([s.name, ref] + ["failed"] * 6)
                    continue
                m = r["transfer_metrics"]
                rows.append([s.name, ref, report.fmt_num(m["peak_swing"]),
                             report.fmt_num(m["residual_swing"]),
                             report.fmt_num(m["settling_time"], 2), f"{m['u_peak'][0]:.2f}",
                             f"{m['u_peak'][1]:.2f}", f"{m['tracking_rmse']:.4f}"])
        tables["transfer"] = report.Table(
            f"Step vs flat transfer (T = {cfg.transfer_T:g} s, u_ff = u_d)",
            ["scenario", "reference", "peak swing (rad)", "residual swing (rad)",
             "settling (s)", "peak |u1| (N)", "peak |u2| (N)", "tracking RMSE (m)"], rows,
            f"Residual swing: max |theta| for t >= {cfg.transfer_T:g} s (arrival of the flat "
            "transfer), for both. Settling: latest convergence time of x_R, y_R, theta against "
            "the final target. Tracking RMSE: sqrt(mean(e1^2 + e3^2)) against the run's own "
            "reference.")
    return tables


def settling_table(runs) -> report.Table:
    """The defined settling metric of every main run (issue #20; crane_ctrl.settling)."""
    rows = []
    for r in runs:
        st = r["settling"]
        T_min = r.get("T_min_time")
        proj = r.get("tension_projected")
        slack = r["cables"]["slack_samples"] if r.get("cables") and "error" not in \
            r["cables"] else "n/a"
        rows.append([r["name"], r.get("reference", "step"),
                     report.fmt_num(st["settling_time"], 2),
                     report.fmt_num(st["payload_settling_time"], 2),
                     "yes" if st["port_acceptance"] else "no",
                     f"{T_min:.3f}" if T_min else "-",
                     f"{st['settling_time'] / T_min:.2f}" if T_min and isinstance(
                         st["settling_time"], float) and st["settling_time"] == st[
                         "settling_time"] else "-",
                     "off" if proj is None else proj, slack])
    return report.Table(
        "Settling (defined metric): cart within ±1 cm and |theta| within ±0.01 rad",
        ["scenario", "reference", "settling (s)", "hook ±50 mm (s)", "port (≤ 5 s)",
         "T_min (s)", "settling / T_min", "projected samples", "slack samples"], rows,
        "crane_ctrl.settling: the first sample after which the cart stays within ±1 cm of "
        "the target and |theta| within ±0.01 rad to the end of the run (n/c: never); hook: "
        "the payload within ±50 mm; port: hook settled within 5 s. T_min: the planned "
        "move's minimum time (reference mintime). Table IV's 2 % bands stay the paper's "
        "alternative.")


def step_vs_planned_table(step_runs, planned_runs) -> report.Table:
    """Table S: the defined settling time of the step and of the minimum-time planned move
    per scenario, against the planned move's minimum time (issue #20)."""
    planned = {r["scenario"]: r for r in planned_runs}
    rows = []
    for r in step_runs:
        p = planned.get(r["scenario"])
        if p is None:
            continue
        t_step, t_plan = r["settling"]["settling_time"], p["settling"]["settling_time"]
        T_min = p["T_min_time"]
        rows.append([r["scenario"], report.fmt_num(t_step, 2), report.fmt_num(t_plan, 2),
                     f"{T_min:.3f}", report.fmt_num(_ratio(t_plan, T_min), 2),
                     report.fmt_num(_ratio(t_step, T_min), 2), _slack(r), _slack(p),
                     p["riccati_failures"], _count_or_off(p.get("rho_raised"))])
    return report.Table(
        "Table S (ours): settling time (s), step vs minimum-time move",
        ["scenario", "step", "planned", "T_min", "planned/T_min", "step/T_min",
         "slack step", "slack planned", "held planned", "raised planned"], rows,
        "Settling: the cart within ±1 cm of the target and |theta| within ±0.01 rad to the "
        "end (crane_ctrl.settling). Planned: the minimum-time move (planner.theta_max, "
        "t_max_margin, torque_margin, winch limits) with the tension projection on; T_min "
        "its duration. "
        "Slack: samples with a cable below T_min or over T_max; held: samples where Eq 49 "
        "had no valid solution and the last gain was kept; raised: samples solved at a "
        "raised rho (loop.rho_fallback; off: rho scheduling off).")


def _count_or_off(n) -> str | int:
    """A per-run count of a feature that may be off (None): the count, or "off"."""
    return "off" if n is None else n


def _ratio(t, T_min: float):
    """t / T_min, or None when t is None (not settled: n/c)."""
    return None if t is None else t / T_min


def _plan_sources_line(records) -> list:
    """The report's line on where the runs' planned moves came from (none: no line)."""
    records = list(records)
    n = {src: sum(r.get("plan_source") == src for r in records)
         for src in ("planned", "cache", "memory")}
    bad = sum(bool(r.get("plan_cache_unreadable")) for r in records)
    if not any(n.values()):
        return []
    return [f"- Planned moves: {n['planned']} planned in this run, {n['cache']} loaded from "
            f"the plan cache (`{PLANS}/` of the report replaced, or of this one from another "
            f"worker; `--no-plan-cache` plans every move), {n['memory']} reused within a "
            "worker process" + (f"; {bad} cached plan file(s) could not be read and were "
                                "planned again" if bad else "") + "."]


def _weighing_line(records, planner: dict | None) -> list:
    """The report's line on the weighing before planned moves (off: no line)."""
    if not (planner or {}).get("weigh_time", 0.0) > 0:
        return []
    records = list(records)
    weighed = sum(bool(r.get("weighed")) for r in records)
    skipped = sum(bool(r.get("weighing_skipped")) for r in records)
    line = (f"- Weighing before the planned moves (`planner.weigh_time` = "
            f"{planner['weigh_time']:g} s, `weigh_mass` = "
            f"{planner.get('weigh_mass', 'payload')!r}): {weighed} run(s) weighed; "
            f"{skipped} run(s) without offset-free tracking (the weight comes from d_hat) "
            "planned on the model without weighing.")
    splits = [r["weighing"]["split"] for r in records
              if r.get("weighed") and "split" in (r.get("weighing") or {})]
    if splits:  # weigh_mass "both": the split of each weighed total, from its move
        found = [sp for sp in splits if sp.get("identified")]
        line += (f" The split identified in {len(found)} of {len(splits)}")
        if found:
            ms = [sp["m"] for sp in found]
            line += (f" (payload {min(ms):.3g}-{max(ms):.3g} kg, at most "
                     f"{max(sp.get('attempts', 1) for sp in found)} attempt(s), "
                     f"{sum(bool(sp.get('clipped')) for sp in found)} bounded by "
                     "`planner.split_mass_range`)")
        known = sum(bool(sp.get("known")) for sp in splits)
        if known:
            line += (f"; {known} known from the prior (`planner.split_mass_range` leaves the "
                     "weighed total one split)")
        line += ("." if len(found) + known == len(splits) else "; the others kept the scaled "
                 "split (why: `weighing.split.reason` of their run in results.json).")
    return [line]


def _raised_line(records, lc) -> str:
    """The report's line on rho scheduling: samples solved at a raised rho, in how many
    runs, the largest rho used (every record counts; records without it had it off)."""
    if not lc.rho_fallback:
        return ("- rho scheduling: off (loop.rho_fallback = []): a sample without a valid "
                "solution of Eq 49 is held or raised by loop.riccati_policy.")
    recs = [r for r in records if r.get("rho_raised") is not None]
    runs = [r for r in recs if r["rho_raised"]]
    peak = max((r["rho_peak"] for r in runs), default=None)
    backed_off = sum(r.get("rho_backed_off") or 0 for r in recs)
    return (f"- rho scheduling (loop.rho_fallback = {[float(f) for f in lc.rho_fallback]} x "
            f"rho): {sum(r['rho_raised'] for r in recs)} samples solved at a raised rho in "
            f"{len(runs)} of {len(recs)} runs"
            + (f" (largest rho {peak:g})" if peak is not None else "")
            + (f"; {backed_off} samples where rho itself solved, but not rho / (1 + "
               f"loop.rho_backoff = {lc.rho_backoff:g}), went to the ladder"
               if lc.rho_backoff else "") + ".")


def _slack(rec) -> str:
    cab = rec.get("cables")
    return str(cab["slack_samples"]) if cab and "error" not in cab else "n/a"


def sweep_record(ctx, scenario: str, param: str, delta: float, offset_free: bool):
    """The record of one sweep point (the nominal runs are shared), or None."""
    conf = ctx["cfg"].loop.offset_free
    if delta == 0:
        name = scenario if offset_free == conf else sweep_name(scenario, "M", 0, offset_free,
                                                                 conf)
    else:
        name = sweep_name(scenario, param, delta, offset_free, conf)
    rec = ctx["records"].get(name)
    return None if rec is None or "error" in rec else rec


def _settle(rec) -> float:
    """Latest convergence time of x_R, y_R, theta (nan if one is not converged)."""
    ct = np.array([np.nan if v is None else v for v in rec["convergence_times"]], dtype=float)
    return float(np.nan if np.any(np.isnan(ct[[0, 2, 4]])) else ct[[0, 2, 4]].max())


def _pos_rmse(rec) -> float:
    return float(np.hypot(rec["rmse"][0], rec["rmse"][2]))


def sweep_point(ctx, param, delta, offset_free) -> dict | None:
    """Mean over the sweep scenarios of position RMSE, |final offset|, settling time."""
    recs = [sweep_record(ctx, sc.name, param, delta, offset_free) for sc in ctx["sweep_sc"]]
    if not recs or any(r is None for r in recs):
        return None
    return {"pos_rmse": float(np.mean([_pos_rmse(r) for r in recs])),
            "offset": float(max(np.abs(r["final_offset"]).max() for r in recs)),
            "offset_mean": float(max(np.abs(r["final_offset_mean_1s"]).max() for r in recs)),
            "settle": float(np.mean([_settle(r) for r in recs]))}


def offset_free_table(ctx):
    """Table II side by side: each plant error without and with offset-free tracking."""
    cfg, rows = ctx["cfg"], []
    for param, deltas in (("M", cfg.sweep_deltas), ("m", cfg.sweep_payload),
                          ("L3", cfg.sweep_link)):
        for d in sorted(set(deltas) | {0}) if deltas else ():
            off, on = sweep_point(ctx, param, d, False), sweep_point(ctx, param, d, True)
            if off is None or on is None:
                continue
            rows.append([PARAM_LABELS[param], f"{d:+g}%",
                         f"{off['pos_rmse']:.4f}", f"{on['pos_rmse']:.4f}",
                         f"{off['offset']:.2e}", f"{on['offset']:.2e}",
                         f"{off['offset_mean']:.2e}", f"{on['offset_mean']:.2e}",
                         report.fmt_num(off["settle"], 2), report.fmt_num(on["settle"], 2)])
    if not rows:
        return None
    which = (f"mean over {len(ctx['sweep_sc'])} scenarios" if len(ctx["sweep_sc"]) > 1
             else f"scenario {ctx['sweep_sc'][0].name}")
    return report.Table(
        f"Table II (ours), side by side: plant errors without / with offset-free tracking, "
        f"{which}",
        ["plant error", "Delta", "pos. RMSE off (m)", "pos. RMSE on (m)",
         "|e| at end off (m)", "|e| at end on (m)", "|mean e| last 1 s off (m)",
         "|mean e| last 1 s on (m)", "settling off (s)", "settling on (s)"], rows,
        "pos. RMSE = sqrt(RMSE x_R^2 + RMSE y_R^2); |e| = largest |x_R - x_d|, |y_R - y_d| "
        "over the scenarios at the last sample, and of its mean over the last second (the "
        "mean removes the noise-driven wander); settling = latest convergence time of "
        "x_R, y_R, theta (n/c: not converged). 'on' estimates the input disturbance d "
        "(crane_ctrl.offsetfree) and applies u = u_ff - d_hat - K e.")


def offset_free_targets(ctx) -> list:
    """Issue 12's three targets, computed from the sweep records (markdown lines)."""
    cfg = ctx["cfg"]
    nom = sweep_point(ctx, "M", 0, True)
    worst_M = max(cfg.sweep_deltas, default=0)
    heavy = sweep_point(ctx, "M", worst_M, True) if worst_M else None
    nom_off = sweep_point(ctx, "M", 0, False)
    if nom is None or heavy is None or nom_off is None:
        return []
    pts = [(p, d, sweep_point(ctx, p, d, True))
           for p, ds in (("M", [d for d in cfg.sweep_deltas if d >= 0]),
                         ("m", cfg.sweep_payload)) for d in ds]
    pts = [x for x in pts if x[2] is not None]
    worst = max(pts, key=lambda x: x[2]["offset"])
    worst_mean = max(pts, key=lambda x: x[2]["offset_mean"])
    return [
        f"- Offset-free targets ({len(ctx['sweep_sc'])} sweep scenario(s), with measurement "
        f"noise): largest |position error| at the end over cart-mass and payload-mass errors "
        f"{worst[2]['offset']:.2e} m ({PARAM_LABELS[worst[0]]} {worst[1]:+g} %); of its mean "
        f"over the last second {worst_mean[2]['offset_mean']:.2e} m (target 1e-4 m; the "
        f"nominal run without offset-free tracking has {nom_off['offset_mean']:.2e} m, i.e. "
        "the floor is the 1 mm measurement noise).",
        f"- At +{worst_M:g} % cart mass with offset-free tracking: position RMSE "
        f"{_times(heavy['pos_rmse'], nom['pos_rmse'], 3)} nominal, settling "
        f"{_times(heavy['settle'], nom['settle'], 3)} nominal (targets <= 1.5).",
        f"- Nominal plant, offset-free on vs off: position RMSE "
        f"{_times(nom['pos_rmse'], nom_off['pos_rmse'], 4)}, settling "
        f"{_times(nom['settle'], nom_off['settle'], 4)} (target: within 10 %).",
    ]


def _times(a: float, b: float, digits: int) -> str:
    """"a/b x", or why there is no ratio (b = 0: e.g. a planned move on the true state
    whose error never leaves the convergence band, settling 0 s)."""
    return f"{a / b:.{digits}f} x" if b else f"n/a ({a:.{digits}g} against 0)"


def observations(ctx) -> list:
    """A few sentences whose numbers are computed from the records."""
    records, out = ctx["records"], offset_free_targets(ctx)
    main_recs = _ok(records[s.name] for s in ctx["chosen"])
    cab = [r for r in main_recs if r.get("cables") and "error" not in r["cables"]]
    if cab:
        slack = [r for r in cab if r["cables"]["slack_samples"]]
        worst = min(cab, key=lambda r: r["cables"]["T_min_seen"])
        projected = [r["tension_projected"] for r in cab if r.get("tension_projected") is not None]
        why = (f"The tension projection acted on {sum(projected)} samples of "
               f"{sum(1 for n in projected if n)} of them (loop.tension_projection)."
               if len(projected) == len(cab) else
               "The tension projection is off: the model's input is a cart force, so the "
               "controller does not know cables only pull.")
        limited = [r["torque_limited"] for r in cab if r.get("torque_limited") is not None]
        if len(limited) == len(cab):
            infeasible = sum(r.get("torque_infeasible") or 0 for r in cab)
            why += (f" The winch torque limit shaped {sum(limited)} of those samples, in "
                    f"{sum(1 for n in limited if n)} runs (loop.torque_limit; no tension in "
                    f"the band met it on {infeasible}).")
        out.append(f"- Cables: {len(slack)} of {len(cab)} step responses ask for a slack "
                   f"(or pushing) cable on some samples; the lowest tension asked for is "
                   f"{worst['cables']['T_min_seen']:.2f} N ({worst['name']}). {why}")
    if ctx["transfer"]:
        pairs = [(records[s.name], records[f"flat_{s.name}"]) for s in ctx["chosen"]]
        pairs = [(a, b) for a, b in pairs if "error" not in a and "error" not in b]
        if pairs:
            ps = np.mean([a["transfer_metrics"]["peak_swing"] for a, _ in pairs])
            pf = np.mean([b["transfer_metrics"]["peak_swing"] for _, b in pairs])
            us = np.mean([a["transfer_metrics"]["u_peak"][0] for a, _ in pairs])
            uf = np.mean([b["transfer_metrics"]["u_peak"][0] for _, b in pairs])
            out.append(f"- Flat transfers vs steps (mean over {len(pairs)} scenarios): peak "
                       f"swing {pf:.3f} vs {ps:.3f} rad, peak |u1| {uf:.2f} vs {us:.2f} N.")
    if len(main_recs) > 1:
        est = np.array([r["estimation_rmse"] for r in main_recs])
        spread = float(np.max(est.max(axis=0) - est.min(axis=0)))
        out.append(f"- Table III: every run uses the same seed, so the same measurement noise "
                   f"sequence; the estimate RMSE differs across scenarios by at most "
                   f"{spread:.2g}: the estimation error is set by the noise, not by the motion.")
    return out


def render_markdown(ctx, tables, timing, sections) -> str:
    """report.md: settings, scenarios, tables, observations, failures, timing, figures."""
    cfg, args, records = ctx["cfg"], ctx["args"], ctx["records"]
    lc = cfg.loop
    argv = " ".join(getattr(args, "argv", None) or [])
    lines = [
        "# Nonlinear H-infinity control of the two-cable 3-DOF crane: simulation report", "",
        f"Made by `python -m crane_ctrl.sim {argv}`".rstrip() + ". Every number below comes "
        "from the runs of this report, except the tables marked *as printed in the paper*.", "",
        "## Settings", "",
        f"- Crane (controller model): M = {cfg.params.M:g} kg, m = {cfg.params.m:g} kg, "
        f"L3 = {cfg.params.L3:g} m, g = {cfg.params.g:g} m/s^2; Ts = {lc.Ts:g} s, "
        f"duration {lc.duration:g} s, plant RK4 substeps {lc.substeps}.",
        f"- Tuning: Q = diag({', '.join(f'{v:g}' for v in np.diag(cfg.tuning.Q))}), "
        f"r = {cfg.tuning.r:g}, rho = {cfg.tuning.rho:g}"
        + (f" (per scenario: {args.rho_factor:g} x min rho)" if args.rho_factor else "") + ".",
        f"- Offset-free tracking (disturbance estimate, crane_ctrl.offsetfree) in the main "
        f"runs: {'on' if lc.offset_free else 'off (--no-offset-free)'}; Table II shows both.",
        f"- Feedforward `{lc.feedforward}`, controller state `{lc.state_source}`, Riccati "
        f"policy `{lc.riccati_policy}`, backend `{lc.backend}`, seed {cfg.seed}.",
        f"- Config: {', '.join(cfg.sources)}.",
        f"- Riccati holds (samples with no valid solution of Eq 49, last gain kept): "
        f"{sum(r.get('riccati_failures', 0) for r in records.values())} in total "
        f"(per run in the timing table).",
        _raised_line(records.values(), lc),
        f"- Wall time: {timing['wall_time_s']:.1f} s for {timing['n_runs']} runs on "
        f"{timing['workers']} worker(s) (sum of per-run times {timing['sum_run_time_s']:.1f} s, "
        f"of which controller + filter update steps {timing['sum_step_time_s']:.1f} s; the "
        "rest is the plant integration and the filter's time update).",
        *_plan_sources_line(records.values()),
        *_weighing_line(records.values(), cfg.raw.get("planner")), "",
        "## Scenarios", "",
        "| scenario | start (m) | target (m) | theta0 (rad) | description |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {s.name} | {s.start} | {s.target} | {s.theta0:g} | {s.description} |"
              for s in ctx["chosen"]]
    lines += ["", "Scenario i of our tables is *not* the paper's test i (the paper does not "
              "give its setpoints).", ""]
    for key, paper in (("I", "I"), ("II", "II"), ("III", "III"), ("IV", "IV")):
        lines += [f"## Table {key}", "", tables[key].markdown(), ""]
        if key == "II" and "II_of" in tables:
            lines += [tables["II_of"].markdown(), ""]
        lines += [report.paper_table(paper).markdown(), ""]
    if "settling" in tables:
        lines += ["## Settling (defined metric)", "", tables["settling"].markdown(), ""]
        if "S" in tables:
            lines += [tables["S"].markdown(), ""]
    lines += ["## What differs and why", "", report.differences(main_reference(ctx["cfg"])), ""]
    obs = observations(ctx)
    if obs:
        lines += ["## Observations (computed from the runs above)", ""] + obs + [""]
    for key, head in (("rho", "Attenuation level"), ("cables", "Cable tensions"),
                      ("transfer", "Step vs flat transfer")):
        if key in tables:
            lines += [f"## {head}", "", tables[key].markdown(), ""]
    failed = [r for r in records.values() if "error" in r]
    if failed:
        lines += ["## Failed runs", ""] + [f"- {r['name']}: {r['error']}" for r in failed] + [""]
    lines += ["## Per-run timing", "", "| run | run time (s) | mean step (ms) | max step (ms) |"
              " Riccati holds | rho raised | filter fallbacks |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['name']} | {r['wall_time_s']:.2f} | {1e3 * r['step_time_mean_s']:.3f} | "
              f"{1e3 * r['step_time_max_s']:.3f} | {r['riccati_failures']} | "
              f"{_count_or_off(r.get('rho_raised'))} | {r['filter_fallbacks']} |"
              for r in _ok(records.values())]
    lines += ["", "Step time = filter measurement update + linearisation + Riccati solve + "
              "control law (loop.RunResult.step_times).", ""]
    figs = [r for r in (records[s.name] for s in ctx["chosen"]) if r.get("figures")]
    if figs:
        lines += ["## Figures", ""]
        if ctx.get("workspace_figure"):
            lines += ["### Cable workspace and scenario moves", "",
                      f"![workspace]({ctx['workspace_figure']})", ""]
        for r in figs:
            lines += [f"### {r['name']}", ""] + [f"![{r['name']} {Path(f).stem}]({f})"
                                                 for f in r["figures"]] + [""]
    lines += [f"Time series: `csv/<run>.csv` (columns {', '.join(report.CSV_COLUMNS)}).", ""]
    for sec in sections:
        sec = sec.strip()
        lines += ([] if sec.startswith("#") else ["## Comparison", ""]) + [sec, ""]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
