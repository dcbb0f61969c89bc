"""``python -m benchmarks.summary [--write-readme]``: the results of one ``make bench``
against the targets of issue 22, and the README's speed block.

Reads the JSON files ``make bench`` writes (``out/bench.json``, ``out/float32.json``,
``out/sweep_scaling.json``, ``out/sim_time.json``; ``--dir`` for another folder),
prints every target with the measured value and whether it is met, and with
``--write-readme`` replaces the README's fenced block whose first line starts with
``SPEED_TITLE`` by the block rendered from those files (atomically). The numbers are
only ever copied from the files: a missing file or entry is an error naming it.
"""

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
FILES = ("bench", "float32", "sweep_scaling", "sim_time")
SPEED_TITLE = "Speed (make bench"


def load(folder: Path) -> dict:
    """{name: parsed JSON} of the four result files; SystemExit naming a missing one."""
    out = {}
    for name in FILES:
        path = folder / f"{name}.json"
        if not path.exists():
            raise SystemExit(f"error: {path} not found: run `make bench` first")
        out[name] = json.loads(path.read_text())
    return out


def _get(data: dict, *keys):
    cur = data
    for k in keys:
        if not isinstance(cur, dict) or k not in cur:
            raise SystemExit(f"error: the benchmark results have no {'/'.join(keys)} "
                             "(an older or partial make bench run?)")
        cur = cur[k]
    return cur


def _t(sec: float) -> str:
    """A time to 3 significant digits with a unit chosen by its size."""
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "us")):
        if sec >= scale or unit == "us":
            return f"{sec / scale:.3g} {unit}"


def _us(v: float) -> str:
    """Microseconds to 3 significant digits (whole numbers from 1000 on)."""
    return f"{v:.0f}" if v >= 1000 else f"{v:.3g}"


def figures(res: dict) -> dict:
    """The figures the targets and the README block use, from the result files."""
    b = res["bench"]
    f = {"machine": _get(b, "machine")}
    for table in ("step", "step_filter"):
        f[table] = {path: _get(b, table, path, "median")
                    for path in ("naive", "fast (fast.FastHinfController)",
                                 "C (cbackend.CHinfController)")}
    loops = _get(b, "closed_loop", "estimate")
    f["loop"] = {path: loops[path]["median"] for path in loops}
    naive = f["step"]["naive"]
    pc = _get(b, "pure_c_step")
    f["pure_c"] = pc
    f["pure_c_median_s"] = statistics.median(_get(pc, "median_us")) * 1e-6
    pct = _get(b, "pure_c_percentiles")
    f["pct"] = pct
    # along the planned moves (recorded since 2026-12-18; printed, the targets are judged
    # on the setpoint steps of the percentile run)
    planned = b.get("pure_c_percentiles_planned", {})
    f["pct_planned"] = planned if "own_p50" in planned else None
    # the ratio within each (naive pass, C run) pair when recorded (bench._time_pure_c:
    # the VM's speed drifts by up to 2x between the phases of one run)
    f["pure_c_ratio"] = (statistics.median(pc["paired_ratio"]) if "paired_ratio" in pc
                         else naive / f["pure_c_median_s"])
    f["pct_ratio"] = naive / (_get(pct, "p50") * 1e-6)
    f["tail_ratio"] = _get(pct, "p999") / _get(pct, "p50")
    f["step_filter_ratio"] = f["step_filter"]["naive"] / f["step_filter"][
        "fast (fast.FastHinfController)"]
    f["step_filter_c_ratio"] = f["step_filter"]["naive"] / f["step_filter"][
        "C (cbackend.CHinfController)"]
    f32 = res["float32"]
    f["f32"] = {"P": max(r["P_rel_max"] for r in _get(f32, "open_loop")),
                "u": max(r["u_rel_max"] for r in f32["open_loop"]),
                "rmse": max(r["max_rel_diff"] for r in _get(f32, "closed_loop")),
                "filter_P": max(r["P_rel_max"] for r in _get(f32, "filter")),
                "not_ok": sum(r["float_not_ok"] for r in f32["open_loop"]),
                "t_float": _get(f32, "timing", "float", "p50"),
                "t_double": _get(f32, "timing", "double", "p50")}
    f["c_call"] = _get(b, "c_call_overhead")
    f["sim"] = _get(res["sim_time"], "runs")
    f["dask"] = _get(res["sweep_scaling"], "scaling_1_to_2_chunked")
    f["dask_runs"] = _get(res["sweep_scaling"], "growth", "counts")[-1]
    # the same runs in forked processes without Dask (recorded since 2026-12-18)
    f["dask_ceiling"] = res["sweep_scaling"].get("independent", {}).get("scaling_1_to_2")
    return f


def targets(f: dict) -> list:
    """(target, measured, met) of issue 22's Done-when, in its order."""
    pct = f["pct"]
    rows = [("pure C median >= 1000x naive",
             f"{f['pure_c_ratio']:.0f}x (closed_loop.c, s1_right); percentile run p50 "
             f"{f['pct_ratio']:.0f}x", f["pure_c_ratio"] >= 1000 and f["pct_ratio"] >= 1000),
            # judged on the step's own time (interference filtered: what a dedicated
            # core sees); the first call's wall clock on this shared VM is printed beside
            # it and includes preemption, which no cap on the step's work can bound
            ("p99.9 <= 2x median", f"own time {pct['own_p999'] / pct['own_p50']:.2f}x "
             f"({int(pct['steps'])} steps); first call (wall clock, preemption included) "
             f"{f['tail_ratio']:.2f}x" + _planned_note(f["pct_planned"]),
             pct["own_p999"] <= 2 * pct["own_p50"]),
            ("max <= the documented cap", f"own max {pct['own_max']:.1f} us, cap "
             f"{pct['cap_us']:.1f} us; first call max {pct['max']:.1f} us",
             pct["own_max"] <= pct["cap_us"])]
    cc = f["c_call"]
    rows += [("step + filter from Python >= 25x naive",
              f"fast {f['step_filter_ratio']:.1f}x; C step + C filter "
              f"{f['step_filter_c_ratio']:.1f}x", f["step_filter_ratio"] >= 25),
             ("Python -> C overhead halved", (
                 f"extension {cc['overhead_extension_us']:.2f} us vs ctypes "
                 f"{cc['overhead_ctypes_us']:.2f} us ({cc['overhead_ratio']:.2f}x)")
              if "overhead_ratio" in cc else f"extension not available: "
              f"{cc.get('extension_note')}", cc.get("overhead_ratio", 1.0) <= 0.5),
             ("float32 accuracy table", f"P {f['f32']['P']:.1e}, u {f['f32']['u']:.1e}, "
              f"filter P {f['f32']['filter_P']:.1e}, closed-loop RMSE (step and filter "
              f"in float) {f['f32']['rmse']:.1e} (relative)", True),
             ("make sim <= 3 s after set-up", ", ".join(f"{k} {v:.1f} s"
                                                      for k, v in f["sim"].items()),
              min(f["sim"].values()) <= 3.0 and f["sim"]["figures drawn"] <= 3.0),
             ("Dask 1 -> 2 workers >= 1.8x", f"{f['dask']:.2f}x ({f['dask_runs']} runs)" + (
                 f"; two processes without Dask {f['dask_ceiling']:.2f}x"
                 if f["dask_ceiling"] is not None else ""), f["dask"] >= 1.8)]
    return rows


def _planned_note(planned) -> str:
    """The planned moves' own-time tail beside the target's value ('' if not recorded)."""
    if planned is None:
        return ""
    return (f"; along the planned moves own {planned['own_p999'] / planned['own_p50']:.2f}x "
            f"(max {planned['own_max']:.1f} us, {int(planned['budget'])} budget exhausted)")


def _planned_block_note(planned) -> str:
    """The planned moves' run on the speed block's pure-C line ('' if not recorded; one
    line: the README is a front page of at most 250 lines)."""
    if planned is None:
        return ""
    return (f"; planned moves: own p50 {_us(planned['own_p50'])}, p99.9 "
            f"{_us(planned['own_p999'])} us ({planned['own_p999'] / planned['own_p50']:.2f}x), "
            f"max {_us(planned['own_max'])} us, budget exhausted {int(planned['budget'])} of "
            f"{int(planned['steps'])}")


def speed_block(f: dict) -> str:
    """The README's speed block (plain text, the first line SPEED_TITLE...)."""
    m = f["machine"]
    load = m.get("load_average", ["?"])[0]
    load_end = m.get("load_average_end", ["?"])[0]
    naive_step, naive_sf = f["step"]["naive"], f["step_filter"]["naive"]
    naive_loop = f["loop"]["naive"]
    lines = [f"{SPEED_TITLE}, {m['date'][:16].replace('T', ' ')} UTC, {m['cpu']}, "
             f"{m['cpus']} CPUs, load {load}-{load_end})"]
    rows = [["path", "control step", "step + filter", "10 s loop (estimate)"],
            ["naive (SymPy + SciPy)", _t(naive_step), _t(naive_sf), _t(naive_loop)]]
    for label, key, loop_key in (("fast (Python)", "fast (fast.FastHinfController)",
                                  "fast (fast.FastHinfController)"),
                                 ("C from Python", "C (cbackend.CHinfController)",
                                  "C (cbackend.run_loop_c)")):
        s, sf, lp = f["step"][key], f["step_filter"][key], f["loop"][loop_key]
        rows.append([label, f"{_t(s)} ({naive_step / s:.0f}x)",
                     f"{_t(sf)} ({naive_sf / sf:.1f}x)", f"{_t(lp)} ({naive_loop / lp:.0f}x)"])
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    pct = f["pct"]
    lines.append(f"pure C step: median {_t(f['pure_c_median_s'])} ({f['pure_c_ratio']:.0f}x"
                 f"{', paired' if 'paired_ratio' in f['pure_c'] else ''}); "
                 f"{int(pct['steps'])} warm steps, own time: p50 {_us(pct['own_p50'])}, "
                 f"p99.9 {_us(pct['own_p999'])} us ({pct['own_p999'] / pct['own_p50']:.2f}x), "
                 f"max {_us(pct['own_max'])} us (cap "
                 f"{_us(pct['cap_us'])}); first call: p99.9 {_us(pct['p999'])}, max "
                 f"{_us(pct['max'])} us" + _planned_block_note(f["pct_planned"]))
    cc = f["c_call"]
    if "overhead_ratio" in cc:
        lines.append(f"Python -> C overhead of the C step (step minus the C work): _pystep "
                     f"extension {_us(cc['overhead_extension_us'])} us, ctypes "
                     f"{_us(cc['overhead_ctypes_us'])} us ({cc['overhead_ratio']:.2f}x)")
    f32 = f["f32"]
    lines.append(f"float32 C step and filter vs double: step P {f32['P']:.1e}, u "
                 f"{f32['u']:.1e}; filter P {f32['filter_P']:.1e}; closed-loop RMSE "
                 f"{f32['rmse']:.1e} (relative); step {f32['t_float']:.3g} vs "
                 f"{f32['t_double']:.3g} us")
    lines.append("make sim: " + ", ".join(f"{v:.1f} s ({k})" for k, v in f["sim"].items())
                 + f"; Dask 1 -> 2 workers {f['dask']:.2f}x" + (
                     f" (without Dask {f['dask_ceiling']:.2f}x)"
                     if f["dask_ceiling"] is not None else ""))
    return "\n".join(lines) + "\n"


def write_readme(block: str, readme: Path = README) -> None:
    """Replace the README's speed block (the fenced block starting with SPEED_TITLE)."""
    text = readme.read_text(encoding="utf-8")
    start = text.find("```\n" + SPEED_TITLE)
    if start < 0:
        raise SystemExit(f"error: {readme} has no fenced block starting with {SPEED_TITLE!r}")
    start += 4
    end = text.index("```", start)
    tmp = readme.with_suffix(".md.tmp")
    tmp.write_text(text[:start] + block + text[end:], encoding="utf-8")
    os.replace(tmp, readme)  # atomic: never a half-written README


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.summary", description=__doc__)
    ap.add_argument("--dir", default=str(ROOT / "out"), help="folder of the result files")
    ap.add_argument("--write-readme", action="store_true",
                    help="replace the README's speed block by these results")
    args = ap.parse_args(argv)
    f = figures(load(Path(args.dir)))
    print("issue 22 targets (one make bench run):")
    for name, value, met in targets(f):
        print(f"  [{'met' if met else 'NOT met'}] {name}: {value}")
    block = speed_block(f)
    print("\n" + block, end="")
    if args.write_readme:
        write_readme(block)
        print(f"wrote the speed block of {README}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
