"""``python -m benchmarks.sim_time``: the wall time of ``make sim``'s job after set-up
(issue 22 item 5: "make sim after set-up ≤ 3 s").

Runs ``python -m crane_ctrl.sim --out DIR`` (what ``make sim`` runs once ``.venv``
exists) as a fresh process four times: with every figure drawn (no previous report),
again over that report (its figure and plan caches: unchanged figures are copied,
unchanged planned moves loaded), with ``--no-plots`` into a new folder, and again over
that one (its plan cache); each wall time includes the interpreter's start and the
imports, as a user sees it.
"""

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from crane_ctrl import bench

#: (label, extra sim arguments, output folder): a run into a folder used before replaces
#: that report, whose figures it may copy and whose planned moves it may load
RUNS = (("figures drawn", [], "sim"), ("figure + plan cache", [], "sim"),
        ("no figures", ["--no-plots"], "sim_no_plots"),
        ("no figures, plan cache", ["--no-plots"], "sim_no_plots"))


def _children_cpu() -> float:
    """CPU time (s, user + system) of the waited-for child processes so far."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def time_sim(out_dir: Path, extra: list) -> tuple[float, float]:
    """(wall, CPU) time (s) of one ``python -m crane_ctrl.sim --out out_dir`` process;
    CPU: user + system of it and its worker processes."""
    cmd = [sys.executable, "-m", "crane_ctrl.sim", "--out", str(out_dir), "--quiet", *extra]
    cpu0, tic = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - tic, _children_cpu() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"error: {' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    return wall, cpu


def run(out=print) -> dict:
    res = {"machine": bench.machine_info(), "runs": {}, "cpu_s": {}, "load_average_start": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra, folder in RUNS:
            load = bench.load_average()
            wall, cpu = time_sim(Path(tmp) / folder, extra)
            res["runs"][label], res["cpu_s"][label] = wall, cpu
            res["load_average_start"][label] = load
            out(f"make sim's job ({label}): {wall:.1f} s wall, {cpu:.1f} s CPU "
                f"(load average at the start {load})")
    res["machine"]["load_average_end"] = bench.load_average()
    out(f"load average at the end: {res['machine']['load_average_end']}")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.sim_time", description=__doc__)
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = ap.parse_args(argv)
    res = run()
    if args.json:
        bench.write_json(args.json, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
