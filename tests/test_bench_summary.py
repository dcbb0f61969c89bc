"""benchmarks/summary.py: the targets and the README speed block come from the result
files of one make bench run, copied, never computed elsewhere."""

import json

import pytest


@pytest.fixture(scope="module")
def summary():
    from benchmarks import summary
    return summary


def _results(naive=2e-3, p50=10.0, p999=15.0, cap=35.0, own_max=30.0, ext=1.5, ctyp=4.0):
    machine = {"date": "2026-12-16T15:00:00+00:00", "cpu": "CPU", "cpus": 2,
               "load_average": [0.5, 0.5, 0.5], "load_average_end": [0.6, 0.5, 0.5]}
    paths = ("naive", "fast (fast.FastHinfController)", "C (cbackend.CHinfController)")
    pct = {"steps": 100000, "p50": p50, "p99": 12.0, "p999": p999, "max": 40.0,
           "own_p50": p50, "own_p999": p999, "own_max": own_max, "cap_us": cap}
    bench = {"machine": machine,
             "step": {p: {"median": naive / k} for p, k in zip(paths, (1, 20, 100))},
             "step_filter": {p: {"median": naive / k} for p, k in zip(paths, (1, 10, 30))},
             "closed_loop": {"estimate": {"naive": {"median": 2.0},
                                          "fast (fast.FastHinfController)": {"median": 0.4},
                                          "C (cbackend.run_loop_c)": {"median": 0.02}}},
             "pure_c_step": {"median_us": [1.0, 2.0, 3.0]}, "pure_c_percentiles": pct,
             "c_call_overhead": {"overhead_extension_us": ext, "overhead_ctypes_us": ctyp,
                                 "overhead_ratio": ext / ctyp}}
    f32 = {"open_loop": [{"P_rel_max": 1e-4, "u_rel_max": 2e-4, "float_not_ok": 0}],
           "closed_loop": [{"max_rel_diff": 3e-5}], "filter": [{"P_rel_max": 2e-5}],
           "timing": {"float": {"p50": 4.0}, "double": {"p50": 7.0}}}
    return {"bench": bench, "float32": f32,
            "sweep_scaling": {"scaling_1_to_2_chunked": 1.85,
                              "growth": {"counts": [10, 1000]}},
            "sim_time": {"runs": {"figures drawn": 20.0, "figure + plan cache": 2.5,
                                  "no figures": 4.0, "no figures, plan cache": 2.0}}}


def test_targets_are_judged_on_the_copied_numbers(summary):
    f = summary.figures(_results(naive=2e-3, p50=10.0, p999=15.0, cap=50.0))
    met = {name: ok for name, _, ok in summary.targets(f)}
    assert f["pure_c_ratio"] == pytest.approx(1000.0)  # 2 ms / median of 1, 2, 3 us
    # with (naive pass, C run) pairs recorded, the ratio is the median within the pairs
    # (the VM's speed drifts between the phases of one run), not across the run
    paired = _results(naive=2e-3)
    paired["bench"]["pure_c_step"]["paired_ratio"] = [900.0, 1100.0, 1500.0]
    assert summary.figures(paired)["pure_c_ratio"] == pytest.approx(1100.0)
    assert met["pure C median >= 1000x naive"] is False  # the percentile p50 is 200x
    assert met["p99.9 <= 2x median"] is True
    assert met["max <= the documented cap"] is True
    assert met["step + filter from Python >= 25x naive"] is False  # 10x
    assert met["make sim <= 3 s after set-up"] is False  # drawn 20 s
    assert met["Dask 1 -> 2 workers >= 1.8x"] is True
    assert met["Python -> C overhead halved"] is True  # 1.5 / 4.0 us
    half = {n: ok for n, _, ok in summary.targets(summary.figures(_results(ext=2.1)))}
    assert half["Python -> C overhead halved"] is False  # 0.525x
    # the bounded-time targets are judged on the step's own time: a first call's wall
    # clock above the cap (40 us, preemption) does not decide, an own max above it does
    preempted = {n: ok for n, _, ok in summary.targets(summary.figures(_results(cap=35.0)))}
    assert preempted["max <= the documented cap"] is True
    over = {n: ok for n, _, ok in
            summary.targets(summary.figures(_results(cap=35.0, own_max=36.0)))}
    assert over["max <= the documented cap"] is False
    tail = {n: ok for n, _, ok in summary.targets(summary.figures(_results(p999=21.0)))}
    assert tail["p99.9 <= 2x median"] is False  # own 2.1x


def test_a_missing_entry_names_it(summary, tmp_path):
    res = _results()
    del res["bench"]["pure_c_percentiles"]
    with pytest.raises(SystemExit, match="pure_c_percentiles"):
        summary.figures(res)
    with pytest.raises(SystemExit, match="bench.json not found"):
        summary.load(tmp_path)


def test_write_readme_replaces_only_the_speed_block(summary, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("a\n```\nSpeed (make bench, old)\nx\n```\nb\n```\nTable I\n```\n")
    block = summary.speed_block(summary.figures(_results()))
    summary.write_readme(block, readme)
    text = readme.read_text()
    assert text == "a\n```\n" + block + "```\nb\n```\nTable I\n```\n"
    assert "naive (SymPy + SciPy)  2 ms" in block and "(20x)" in block and "1.85x" in block
    assert "extension 1.5 us, ctypes 4 us (0.38x)" in block


def test_result_files_round_trip(summary, tmp_path):
    for name, data in _results().items():
        (tmp_path / f"{name}.json").write_text(json.dumps(data))
    assert summary.figures(summary.load(tmp_path))["dask"] == 1.85


def test_the_planned_moves_run_is_printed_not_judged(summary):
    """The percentile run along the planned moves (bench.json since 2026-12-18) appears
    beside the tail target and in the speed block; the target is judged on the setpoint
    steps' run alone, and results without it still summarise."""
    res = _results(p50=10.0, p999=15.0)
    plain = summary.figures(res)
    assert plain["pct_planned"] is None
    assert "planned" not in summary.speed_block(plain)
    res["bench"]["pure_c_percentiles_planned"] = {
        "steps": 104000, "own_p50": 10.0, "own_p999": 40.0, "own_max": 60.0, "budget": 13}
    f = summary.figures(res)
    rows = {name: (value, ok) for name, value, ok in summary.targets(f)}
    value, ok = rows["p99.9 <= 2x median"]
    assert ok is True  # 1.5x on the setpoint steps; the planned moves' 4x is printed
    assert "along the planned moves own 4.00x (max 60.0 us, 13 budget exhausted)" in value
    block = summary.speed_block(f)
    assert ("max 40 us; planned moves: own p50 10, p99.9 40 us (4.00x), max 60 us, budget "
            "exhausted 13 of 104000\n") in block  # on the pure-C line: no line added
    assert len(block.splitlines()) == len(summary.speed_block(plain).splitlines())
