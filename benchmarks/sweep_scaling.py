"""``python -m benchmarks.sweep_scaling [--quick] [--json FILE]``: Dask scaling of a sweep.

Runs the same planned sweep runs (``sweep.parse_sweep`` + ``sweep.run_one``, what
``python -m crane_ctrl.sweep`` executes per run) three ways and reports runs per
second:

- serially in this process (no Dask), the cost of the runs themselves;
- on a local Dask cluster with 1 worker and with 2 workers (one process, one thread
  each, as ``sweep`` starts them), with the cluster started and every worker warmed
  up (modules imported, C library loaded) before the clock starts, so the 1 -> 2
  scaling is that of the sweep, not of the start-up (reported separately);
- the same with a Dask task per ``sweep.chunk_size`` runs (``sweep.run_chunk``, what
  ``sweep`` submits), REPEATS passes with 1 and 2 workers in turn, each on a cluster
  of its own (started and warmed up untimed, closed after the pass: an idle cluster
  beside it would take CPU from the 2-worker pass), the scaling from the medians; the
  task-per-run variant shows how much of the per-run cost is Dask's scheduling (a run
  of the C loop takes milliseconds, a task round trip is of the same order);
- the machine's own ceiling: the same runs split over 1 and over 2 forked processes
  without Dask (each warmed up, started together at a barrier, the slower one's time;
  interleaved passes, the ratio of the medians): what two processes gain on this
  machine at all (shared caches, a VM's sibling CPUs), against which Dask's 1 -> 2
  scaling is its own overhead;
- with 2 workers on growing run counts, chunked as ``sweep`` does, fitted as
  ``t = a + b n``: ``a`` is the fixed
  cost of a sweep on a running cluster, ``b`` the cost per run.

A run is a short Monte Carlo closed loop (``DURATION`` s of s1_right, true state,
plant payload mass drawn uniformly in +-20 %) on ``BACKEND`` (the fastest backend:
runs are then short and the per-run overhead of Dask is visible). The machine's CPU
and load averages are printed: with fewer free cores than workers the scaling says
more about the load than about the sweep.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import statistics
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one BLAS thread per worker process

from crane_ctrl import bench, sweep  # noqa: E402

BACKEND = "c-loop"
DURATION = 2.0
SCENARIO = "s1_right"
REPEATS = 5  # interleaved 1- and 2-worker passes of the chunked sweep (median of each)


def plan_runs(n: int, backend: str = BACKEND, seed: int = 0) -> list:
    """``n`` run specs of one Monte Carlo sweep (distinct seeded draws)."""
    plan = sweep.parse_sweep({
        # reference "step": the workload of the earlier runs (a planned move would add
        # one plan per worker process, a constant the scaling should not measure)
        "sweep": {"scenarios": [SCENARIO], "duration": DURATION, "state_source": "true",
                  "seed": seed, "backend": backend, "reference": "step"},
        "montecarlo": {"n": n, "plant_m_pct": {"uniform": [-20, 20]}}},
        source="<sweep_scaling>")
    return plan.runs


def _check(rows) -> None:
    bad = [r for r in rows if not r.get("completed")]
    if bad:
        raise SystemExit(f"error: {len(bad)} of {len(rows)} runs did not complete; first: "
                         f"{bad[0].get('error')}")


def time_serial(specs) -> float:
    """Seconds for ``specs`` run one after the other in this process."""
    sweep.run_one(specs[0])  # warm-up: imports, C library, cached CasADi graphs
    tic = time.perf_counter()
    rows = [sweep.run_one(s) for s in specs]
    elapsed = time.perf_counter() - tic
    _check(rows)
    return elapsed


def _ceiling_child(specs, barrier, queue) -> None:
    """One forked process of :func:`time_independent`: warm up, wait, run, report."""
    sweep.run_one(specs[0])  # warm-up, untimed
    barrier.wait()
    tic = time.perf_counter()
    rows = [sweep.run_one(s) for s in specs]
    queue.put((time.perf_counter() - tic, sum(1 for r in rows if r.get("completed"))))


def time_independent(specs, n_procs: int) -> float:
    """Seconds for ``specs`` split over ``n_procs`` forked processes without Dask, all
    started together after their warm-up: the slowest process's time."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    barrier, queue = ctx.Barrier(n_procs), ctx.Queue()
    procs = [ctx.Process(target=_ceiling_child, args=(specs[i::n_procs], barrier, queue))
             for i in range(n_procs)]
    for proc in procs:
        proc.start()
    results = [queue.get() for _ in procs]
    for proc in procs:
        proc.join()
    if sum(done for _, done in results) != len(specs):
        raise SystemExit("error: runs of the ceiling measurement did not complete")
    return max(t for t, _ in results)


class Cluster:
    """A local Dask cluster of ``n`` single-threaded worker processes, warmed up."""

    def __init__(self, n: int, warm_spec: dict):
        from dask.distributed import Client, LocalCluster

        tic = time.perf_counter()
        self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                    dashboard_address=":0",  # no fixed port
                                    silence_logs=logging.CRITICAL)  # e.g. shutdown chatter
        self.client = Client(self.cluster)
        self.client.wait_for_workers(n)
        self.start_s = time.perf_counter() - tic
        # every worker runs one run first (imports, library load, graph caches)
        workers = list(self.client.scheduler_info()["workers"])
        futs = [self.client.submit(sweep.run_one, warm_spec, workers=[w], pure=False,
                                   allow_other_workers=False) for w in workers]
        self.client.gather(futs)
        self.warm_s = time.perf_counter() - tic - self.start_s

    def time_runs(self, specs, chunk: int = 1) -> float:
        """Seconds from submitting ``specs`` to the last result back in this process:
        one Dask task per run (``chunk=1``), or per ``chunk`` consecutive runs
        (``sweep.run_chunk``, what ``sweep`` submits)."""
        from dask.distributed import as_completed

        tic = time.perf_counter()
        if chunk == 1:
            futs = self.client.map(sweep.run_one, specs, pure=False)
        else:
            futs = self.client.map(sweep.run_chunk, [specs[i:i + chunk]
                                                     for i in range(0, len(specs), chunk)],
                                   pure=False)
        rows = []
        for f in as_completed(futs):
            res = f.result()
            rows += res if chunk > 1 else [res]
        elapsed = time.perf_counter() - tic
        _check(rows)
        for f in futs:
            f.release()
        return elapsed

    def close(self):
        self.client.close()
        self.cluster.close()


@contextlib.contextmanager
def _cluster(n: int, warm_spec: dict):
    """A warmed-up :class:`Cluster` of ``n`` workers, closed on exit (also on error)."""
    cl = Cluster(n, warm_spec)
    try:
        yield cl
    finally:
        # closing a cluster restores distributed's log level (silence_logs), and the
        # next one's shutdown would then log at INFO
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        cl.close()


def fit_line(ns, ts):
    """Least-squares (a, b) of t = a + b n."""
    mn, mt = statistics.fmean(ns), statistics.fmean(ts)
    b = sum((n - mn) * (t - mt) for n, t in zip(ns, ts)) / sum((n - mn) ** 2 for n in ns)
    return mt - b * mn, b


def run(quick: bool = False, out=print) -> dict:
    n_runs = 200 if quick else 1000
    counts = [n_runs // 4, n_runs // 2, n_runs]
    info = bench.machine_info()
    for line in bench.machine_lines(info):
        out(line)
    out(f"sweep runs: {DURATION:g} s of {SCENARIO}, true state, backend {BACKEND!r}, "
        f"plant m +-20 % (Monte Carlo); {n_runs} runs{' (quick)' if quick else ''}")
    specs = plan_runs(n_runs)
    res = {"machine": info, "quick": quick, "n_runs": n_runs, "backend": BACKEND,
           "duration_s": DURATION}

    t = time_serial(specs)
    res["serial"] = {"seconds": t, "runs_per_s": n_runs / t}
    out(f"\nserial, in-process (no Dask): {t:.2f} s, {n_runs / t:.1f} runs/s")

    # the machine's ceiling, before any Dask thread exists in this process (fork);
    # half the runs: the ratio, not the count, is what it measures
    half = specs[:n_runs // 2]
    ceiling = {1: [], 2: []}
    for _ in range(REPEATS):
        for n_procs in (1, 2):
            ceiling[n_procs].append(time_independent(half, n_procs))
    c1, c2 = statistics.median(ceiling[1]), statistics.median(ceiling[2])
    res["independent"] = {"runs": len(half), "passes_s": ceiling, "scaling_1_to_2": c1 / c2}
    out(f"without Dask, {len(half)} runs in 1 / 2 forked processes: median {c1:.2f} / "
        f"{c2:.2f} s of {REPEATS} interleaved passes: {c1 / c2:.2f}x (the machine's ceiling)")

    per = {}
    for n_workers in (1, 2):
        with _cluster(n_workers, specs[0]) as cl:
            t = cl.time_runs(specs)
        per[n_workers] = {"seconds": t, "runs_per_s": n_runs / t,
                          "runs_per_s_per_worker": n_runs / t / n_workers,
                          "cluster_start_s": cl.start_s, "warm_up_s": cl.warm_s}
        out(f"Dask, {n_workers} worker(s), a task per run: {t:.2f} s, "
            f"{n_runs / t:.1f} runs/s, {n_runs / t / n_workers:.1f} runs/s per worker "
            f"(cluster start {cl.start_s:.1f} s and warm-up {cl.warm_s:.1f} s not "
            "included)")
    # as sweep submits them (sweep.chunk_size runs per task), 1 and 2 workers in
    # turn, REPEATS times: this VM's speed drifts by tens of per cent within a minute
    # (one 1-worker pass took 7.7-11.9 s on 2026-12-17), so the scaling is the
    # ratio of the medians of interleaved passes, not of one pass each. Each pass has
    # its cluster to itself: an idle cluster kept up beside it takes about 7 % of a core
    # (its worker's heartbeats and monitors, its scheduler; 0.35 + 0.38 s of CPU in 10 s
    # idle, 2026-12-18), which the 2-worker pass, with both cores busy, pays and the
    # 1-worker pass does not.
    times = {1: [], 2: []}
    for _ in range(REPEATS):
        for n_workers in (1, 2):
            with _cluster(n_workers, specs[0]) as cl:
                times[n_workers].append(cl.time_runs(
                    specs, chunk=sweep.chunk_size(n_runs, n_workers)))
    for n_workers in (1, 2):
        size = sweep.chunk_size(n_runs, n_workers)
        tc = statistics.median(times[n_workers])
        per[n_workers].update(chunked_seconds=tc, chunked_runs_per_s=n_runs / tc,
                              chunk=size, chunked_passes_s=times[n_workers])
        out(f"Dask, {n_workers} worker(s), a task per {size} runs: median {tc:.2f} s of "
            f"{REPEATS} interleaved passes ({', '.join(f'{t:.2f}' for t in times[n_workers])}"
            f" s), {n_runs / tc:.1f} runs/s, {n_runs / tc / n_workers:.1f} runs/s per "
            "worker")
    # the smaller sweeps on one running 2-worker cluster, chunked as sweep does
    with _cluster(2, specs[0]) as cl:
        growth = {n: cl.time_runs(specs[:n], chunk=sweep.chunk_size(n, 2))
                  for n in counts[:-1]}
    growth[n_runs] = per[2]["chunked_seconds"]
    res["dask"] = per
    scaling = per[2]["runs_per_s"] / per[1]["runs_per_s"]
    res["scaling_1_to_2"] = scaling
    chunked = per[2]["chunked_runs_per_s"] / per[1]["chunked_runs_per_s"]
    res["scaling_1_to_2_chunked"] = chunked
    out(f"1 -> 2 workers: {chunked:.2f}x the throughput in tasks of sweep.chunk_size runs "
        f"(as sweep submits them), {scaling:.2f}x with a task per run; without Dask "
        f"{res['independent']['scaling_1_to_2']:.2f}x")
    a, b = fit_line(list(growth), list(growth.values()))
    res["growth"] = {"counts": counts, "seconds": [growth[n] for n in counts],
                     "fixed_s": a, "per_run_s": b}
    out("cost vs number of runs, 2 workers, as sweep submits them: " + ", ".join(
        f"{n} runs {growth[n]:.2f} s" for n in counts)
        + f"; fit t = {a:.2f} s + {b * 1e3:.2f} ms x runs")
    res["machine"]["load_average_end"] = bench.load_average()
    out(f"load average at the end: {res['machine']['load_average_end']}")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sweep_scaling",
                                 description="Dask scaling of a sweep (runs/s, 1 -> 2 workers).")
    ap.add_argument("--quick", action="store_true", help="200 runs instead of 1000")
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = ap.parse_args(argv)
    sweep._need_dask()
    res = run(quick=args.quick)
    if args.json:
        bench.write_json(args.json, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
