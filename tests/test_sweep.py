"""Sweeps: Dask vs serial rows, failures recorded, resume after a kill, strict config."""

import csv
import itertools
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from crane_ctrl import sweep
from crane_ctrl.errors import ConfigError

SMALL = """
[sweep]
scenarios = ["s1_right", "s2_up"]
duration = 1.5
seed = 3
state_source = "true"
riccati_policy = "raise"
rho_fallback = []
reference = "step"
[grid]
plant_M_pct = [0, 100, -50]
rho_factor = [0.5, 2.0]
"""
SCENARIOS = ["s1_right", "s2_up"]
M_PCT = [0, 100, -50]
RHO_FACTOR = [0.5, 2.0]


def _write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k not in sweep.TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    d = tmp_path_factory.mktemp("serial")
    cfg = _write(d, SMALL)
    # rho_factor 0.5 has no Riccati solution: those runs fail, so the exit code is 1
    assert sweep.main(["--config", str(cfg), "--workers", "0", "--out", str(d / "out"),
                       "--no-plots"]) == 1
    return cfg, d / "out"


def test_dask_cluster_gives_the_serial_rows_in_order(serial, tmp_path):
    from dask.distributed import LocalCluster

    cfg, serial_out = serial
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert sweep.main(["--config", str(cfg), "--scheduler", cluster.scheduler_address,
                           "--out", str(tmp_path / "out"), "--no-plots"]) == 1
    a = _rows(serial_out / "results.csv")
    b = _rows(tmp_path / "out" / "results.csv")
    assert len(a) == 12
    assert _without_timing(a) == _without_timing(b)
    # Deterministic run order: scenarios outermost, then the grid in file order.
    expected = list(itertools.product(SCENARIOS, M_PCT, RHO_FACTOR))
    got = [(r["scenario"], float(r["plant_M_pct"]), float(r["rho_factor"])) for r in a]
    assert got == [(s, float(m), float(f)) for s, m, f in expected]
    assert [int(r["index"]) for r in a] == list(range(12))
    # Percentages resolve against the controller's model (M = 1 kg nominal).
    for r in a:
        assert float(r["plant_M"]) == pytest.approx(1.0 * (1 + float(r["plant_M_pct"]) / 100))
        assert float(r["rho"]) == pytest.approx(float(r["rho_factor"]) * float(r["min_rho"]))


def test_failing_runs_are_recorded_and_the_rest_complete(serial):
    _, out = serial
    rows = _rows(out / "results.csv")
    for r in rows:
        if float(r["rho_factor"]) < 1:
            # rho below the smallest feasible rho at the start: the first solve must fail.
            assert r["completed"] == "false" and r["success"] == "false"
            assert r["error"].startswith("RiccatiError") and "k=0" in r["error"]
            assert r["rmse_x_R"] == ""
        else:
            assert r["completed"] == "true", r["error"]
            assert r["error"] == ""
            assert np.isfinite(float(r["rmse_pos"])) and float(r["effort"]) > 0
    summary = (out / "summary.md").read_text()
    assert "RiccatiError x6" in summary


def test_run_metrics_match_an_independent_computation():
    from crane_ctrl import loop, planner, refs, scenarios
    from crane_ctrl.model import Params

    s = scenarios.get(["s7_damp_swing"])[0]
    Q = np.diag([20.0, 1.0, 20.0, 1.0, 8.0, 0.5])
    # the default reference: the planned move of the controller's (nominal) model
    plan = sweep.parse_sweep({"sweep": {"scenarios": ["s7_damp_swing"], "duration": 2.0,
                                        "state_source": "true"},
                              "grid": {"plant_m_pct": [50], "q5": [8.0]}}, "t")
    row = sweep.run_one(plan.runs[0])
    assert row["completed"] and row["error"] is None
    move = planner.plan_transfer(s.x0(), s.target, Params(), Ts=0.01)
    res = loop.run_loop(move, s.x0(), params=Params(), plant_params=Params(m=1.5),
                        tuning=loop.Tuning(Q=Q),
                        config=loop.LoopConfig(duration=2.0, state_source="true"))
    err = res.x - res.x_d
    assert row["rmse_theta"] == pytest.approx(np.sqrt(np.mean(err[:, 4] ** 2)), rel=1e-12)
    # settled: the cart within 1 cm of the target and |theta| within 0.01 rad to the end
    inside = (np.abs(res.x[:, 0] - s.target[0]) <= 0.01) & \
        (np.abs(res.x[:, 2] - s.target[1]) <= 0.01) & (np.abs(res.x[:, 4]) <= 0.01)
    first = len(inside) - np.argmin(inside[::-1]) if not inside.all() else 0
    assert 0 < first < len(inside)
    assert row["settling_time"] == pytest.approx(res.t[first], abs=1e-12)
    # the setpoint step
    plan = sweep.parse_sweep({"sweep": {"scenarios": ["s7_damp_swing"], "duration": 1.0,
                                        "state_source": "true", "reference": "step"},
                              "grid": {"plant_m_pct": [50], "q5": [8.0]}}, "t")
    row = sweep.run_one(plan.runs[0])
    assert row["completed"] and row["error"] is None
    res = loop.run_loop(refs.Setpoint(*s.target, Params()), s.x0(), params=Params(),
                        plant_params=Params(m=1.5), tuning=loop.Tuning(Q=Q),
                        config=loop.LoopConfig(duration=1.0, state_source="true"))
    err = res.x - res.x_d
    assert row["rmse_theta"] == pytest.approx(np.sqrt(np.mean(err[:, 4] ** 2)), rel=1e-12)
    assert row["peak_swing"] == pytest.approx(0.3)  # starts swung out by 0.3 rad
    # integral of |u|^2 with u held over each sample of 0.01 s
    effort = sum(0.01 * (u[0] ** 2 + u[1] ** 2) for u in res.u)
    assert row["effort"] == pytest.approx(effort, rel=1e-12)
    e_end = res.x[-1] - res.x_d[-1]
    assert row["final_pos_error"] == pytest.approx(np.hypot(e_end[0], e_end[2]), rel=1e-12)
    # 1 s after release from a 0.3 rad swing the payload still swings: not converged.
    assert np.max(np.abs(res.x[:, 4])) > 0.05 and row["converged"] is False


def test_interrupted_sweep_resumes_without_redoing_runs(tmp_path):
    text = SMALL.replace("duration = 1.5", "duration = 1.0")
    cfg = _write(tmp_path, text)
    out = tmp_path / "out"
    csv_path = out / "results.csv"
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "crane_ctrl.sweep", "--config", str(cfg),
                             "--workers", "0", "--out", str(out), "--no-plots"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        while proc.poll() is None:
            if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 1 + 4:
                break
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait()
    before = _rows(csv_path)
    assert 4 <= len(before) < 12, "the sweep finished before it could be interrupted"
    # A row cut short mid-write by the kill is dropped, not trusted.
    with open(csv_path, "a") as fh:
        fh.write("deadbeefdeadbeef,7,s2_up,0,0.5")
    assert sweep.main(["--config", str(cfg), "--workers", "0", "--out", str(out),
                       "--no-plots"]) == 1  # the rho_factor 0.5 runs fail
    after = _rows(csv_path)
    plan = sweep.load_sweep(cfg)
    assert [r["run_id"] for r in after] == [r["run_id"] for r in plan.runs]
    assert len({r["run_id"] for r in after}) == 12
    by_id = {r["run_id"]: r for r in after}
    for r in before:  # finished rows kept verbatim (compute_time would differ if redone)
        assert by_id[r["run_id"]] == r
    # A second restart has nothing to do and changes nothing.
    assert sweep.main(["--config", str(cfg), "--workers", "0", "--out", str(out),
                       "--no-plots"]) == 1
    assert _rows(csv_path) == after


def test_monte_carlo_draws_are_seeded_and_inside_their_ranges():
    data = {"sweep": {"scenarios": ["s1_right"], "seed": 5},
            "grid": {"rho_factor": [2.0, 3.0]},
            "montecarlo": {"n": 20, "plant_m_pct": {"uniform": [-50, 100]},
                           "r": {"loguniform": [0.01, 1.0]}}}
    a = sweep.parse_sweep(data, "t")
    b = sweep.parse_sweep(data, "t")
    assert [r["run_id"] for r in a.runs] == [r["run_id"] for r in b.runs]
    assert len(a.runs) == 40
    m = np.array([r["values"]["plant_m_pct"] for r in a.runs])
    r_ = np.array([r["values"]["r"] for r in a.runs])
    assert np.all((m >= -50) & (m <= 100)) and np.all((r_ >= 0.01) & (r_ <= 1.0))
    # The same draws at every grid point (common random numbers), distinct seeds per draw.
    assert np.array_equal(m[:20], m[20:])
    assert len({r["values"]["seed"] for r in a.runs[:20]}) == 20
    data["sweep"]["seed"] = 6
    c = sweep.parse_sweep(data, "t")
    assert not np.array_equal(m, [r["values"]["plant_m_pct"] for r in c.runs])


@pytest.mark.parametrize("body, key", [
    ("[sweep]\nscenarios = ['s1_right']\n[grid]\nplant_X_pct = [0]\n", "plant_X_pct"),
    ("[sweep]\nscenarios = ['s1_right']\ncolour = 'red'\n[grid]\nrho = [4]\n", "colour"),
    ("[sweep]\nscenarios = ['s1_right']\n[grid]\n", "[grid]"),
    ("[sweep]\nscenarios = ['s1_right']\n[grid]\nplant_M_pct = [0, -150]\n", "plant_M_pct"),
    ("[sweep]\nscenarios = ['s1_right']\n[grid]\nplant_m_pct = [-100]\n", "plant_m_pct"),
    ("[montecarlo]\nn = 3\nplant_M_pct = { uniform = [-120, 0] }\n", "plant_M_pct"),
    ("[sweep]\nduration = 'long'\n[grid]\nrho = [4]\n", "duration"),
    ("[grid]\nrho = 4\n", "rho"),
    ("[grid]\nrho = [4, 'x']\n", "rho"),
    ("[grid]\nrho = [4]\nrho_factor = [2]\n", "rho_factor"),
    ("[sweep]\nscenarios = ['nowhere']\n[grid]\nrho = [4]\n", "nowhere"),
    ("[sweep]\nscenarios = ['s1_right']\n", "nothing to sweep"),
    ("[grid]\nQ_diag = [[1, 2, 3]]\n", "Q_diag"),
    ("[montecarlo]\nn = 0\nr = { uniform = [0.1, 1] }\n", "montecarlo.n"),
    # [montecarlo] distribution tables
    ("[montecarlo]\nn = 3\nr = 3\n", "montecarlo.r must be one of { uniform"),
    ("[montecarlo]\nn = 3\nr = { gamma = [1, 2] }\n", "montecarlo.r: unknown distribution 'gamma'"),
    ("[montecarlo]\nn = 3\nr = { uniform = [0.1, 1], normal = [1, 2] }\n",
     "montecarlo.r must be one distribution table; got 2 entries: uniform, normal"),
    ("[montecarlo]\nn = 3\nr = { uniform = 0.5 }\n", "montecarlo.r.uniform must be a list"),
    ("[montecarlo]\nn = 3\nr = { uniform = [0.1] }\n", "must be two numbers; got [0.1]"),
    ("[montecarlo]\nn = 3\nr = { uniform = [0.1, inf] }\n", "must be two numbers"),
    ("[montecarlo]\nn = 3\nr = { normal = [1, -0.1] }\n", "normal std must be >= 0"),
    ("[montecarlo]\nn = 3\nr = { uniform = [1, 0.1] }\n", "needs lo < hi; got [1, 0.1]"),
    ("[montecarlo]\nn = 3\nplant_m_pct = { loguniform = [-10, 10] }\n", "needs lo > 0"),
    ("[montecarlo]\nn = 3\nr = { choice = [0.1, -1] }\n", "montecarlo.r must be a finite"),
    # a normal entry's draws (r must be > 0)
    ("[montecarlo]\nn = 20\nr = { normal = [0.5, 1] }\n", "of 20 (sweep.seed 0): montecarlo.r"),
    ("[montecarlo]\nr = { uniform = [0.1, 1] }\n", "montecarlo.n (number of draws) is missing"),
    ("[montecarlo]\nn = 3\n", "[montecarlo] has no key to draw (only n)"),
    # the file's structure
    ("[sweep]\nscenarios = []\n[grid]\nrho = [4]\n", "sweep.scenarios must be a non-empty"),
    ("[sweep]\nscenarios = ['s1_right', 's1_right']\n[grid]\nrho = [4]\n",
     "lists a scenario twice"),
    ("grid = 3\n", "[grid] must be a table"),
    ("[sweep]\nrho = 4\n[grid]\nrho = [5]\n", "rho is given twice (sweep.rho and grid.rho)"),
    ("[sweep]\nplot = ['rho', 'r', 'q1']\n[grid]\nrho = [4]\n", "sweep.plot must list one or two"),
    ("[sweep]\nplot = ['nope']\n[grid]\nrho = [4]\n", "sweep.plot must list one or two"),
    ("[grid]\nrho = [4, 4]\n", "the sweep lists the same run more than once"),
    # config-form keys
    ("[loop]\nstate_source = 'true'\n[grid]\n\"tuning.Q_diag[4]\" = ['x']\n",
     "grid.tuning.Q_diag[4] must be a finite number; got 'x'"),
    ("[loop]\nstate_source = 'true'\n[grid]\n\"tuning.Q_diag[9]\" = [1.0]\n",
     "'tuning.Q_diag[9]' is not an element of a vector setting"),
    ("[loop]\nstate_source = 'true'\n[grid]\nscenario = ['s1_right', 'nowhere']\n",
     "grid.scenario: unknown scenario 'nowhere'"),
    ("[loop]\nstate_source = 'true'\n[tuning]\nQ = [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], "
     "[0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]\n"
     "[grid]\n\"tuning.Q_diag[4]\" = [2.0]\n", "needs tuning.Q_diag (the config gives the full"),
])
def test_invalid_sweep_files_give_one_clear_error(tmp_path, body, key, capsys):
    cfg = _write(tmp_path, body, "bad.toml")
    with pytest.raises(SystemExit) as info:
        sweep.main(["--config", str(cfg), "--workers", "0", "--out", str(tmp_path / "o")])
    msg = str(info.value.code)
    assert msg.startswith(f"error: {cfg}: ") and "\n" not in msg
    assert key in msg
    assert not (tmp_path / "o").exists()  # nothing ran


def test_normal_draws_outside_a_keys_range_are_refused_before_any_run():
    """A normal entry has no bounds to check when the file is read; its draws are
    checked instead, and the error names the lowest draw (found here by numpy directly)."""
    data = {"sweep": {"scenarios": ["s1_right"], "seed": 3},
            "montecarlo": {"n": 50, "r": {"normal": [0.5, 0.4]}}}
    draws = np.random.default_rng(3).normal(0.5, 0.4, 50)
    assert draws.min() < 0  # the test's premise: some draw is invalid
    with pytest.raises(ConfigError) as info:
        sweep.parse_sweep(data, "t.toml")
    j = int(np.argmin(draws))
    lowest = float(draws[j])
    assert str(info.value).startswith(f"t.toml: draw {j + 1} of 50 (sweep.seed 3): "
                                      f"montecarlo.r must be a finite number > 0; got {lowest!r}")
    data["montecarlo"]["r"] = {"normal": [0.5, 0.01]}  # narrow enough: every draw > 0
    plan = sweep.parse_sweep(data, "t.toml")
    assert min(r["values"]["r"] for r in plan.runs) > 0


def test_example_sweep_files_are_valid():
    data_dir = Path(sweep.__file__).parent / "data"
    files = sorted(data_dir.glob("sweep_*.toml"))
    assert files
    for f in files:
        plan = sweep.load_sweep(f)
        assert plan.runs


@pytest.mark.needs_cc
@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="gcc not installed")
def test_c_backend_gives_the_python_rows(tmp_path):
    """backend = "c-loop" runs every run through cbackend.run_loop_c: the same metrics as
    the Python loop (estimate and true state, offset-free, a failing run included)."""
    text = """
[sweep]
scenarios = ["s1_right", "s2_up"]
duration = 2.0
seed = 3
state_source = "estimate"
backend = "BACKEND"
rho_fallback = []
[grid]
plant_M_pct = [0, 60]
rho_factor = [0.5, 2.0]
"""
    rows = {}
    for backend in ("fast", "c-loop"):
        cfg = _write(tmp_path, text.replace("BACKEND", backend), f"{backend}.toml")
        out = tmp_path / backend
        assert sweep.main(["--config", str(cfg), "--workers", "0", "--out", str(out),
                           "--no-plots"]) == 1  # rho_factor 0.5 fails in both
        rows[backend] = _rows(out / "results.csv")
    assert len(rows["c-loop"]) == len(rows["fast"]) == 8
    numeric = ["rmse_pos", "t_conv", "settling_time", "final_pos_error", "peak_swing", "effort"]
    for a, b in zip(rows["fast"], rows["c-loop"]):
        assert (a["scenario"], a["plant_M_pct"], a["rho_factor"]) == \
               (b["scenario"], b["plant_M_pct"], b["rho_factor"])
        assert a["completed"] == b["completed"] and a["success"] == b["success"]
        assert bool(a["error"]) == bool(b["error"])  # rho_factor 0.5: no solution in both
        for col in numeric:
            if a[col] and b[col]:
                x, y = float(a[col]), float(b[col])
                assert (np.isnan(x) and np.isnan(y)) or abs(x - y) <= 1e-8 * max(1.0, abs(x)), \
                    (col, x, y)
            else:
                assert a[col] == b[col], col
    # a failing and a completed run on both (2 s runs are too short to converge)
    assert any(r["error"] for r in rows["c-loop"]) and any(r["completed"] == "true"
                                                        for r in rows["c-loop"])


def test_mass_estimate_setting_reaches_the_runs(tmp_path):
    """sweep.mass_estimate is validated and passed to LoopConfig (a payload 50 % lighter
    on s1_right gives a different run with the payload estimate)."""
    bad = _write(tmp_path, "[sweep]\nscenarios = [\"s1_right\"]\nmass_estimate = \"pay\"\n",
                 "bad.toml")
    with pytest.raises(SystemExit, match="sweep.mass_estimate must be one of"):
        sweep.main(["--config", str(bad), "--workers", "0", "--out", str(tmp_path / "b"),
                    "--no-plots"])
    rows = {}
    for me in ("none", "payload"):
        cfg = _write(tmp_path, f"""
[sweep]
scenarios = ["s1_right"]
duration = 4.0
state_source = "true"
mass_estimate = "{me}"
[grid]
plant_m_pct = [-50]
""", f"{me}.toml")
        assert sweep.main(["--config", str(cfg), "--workers", "0", "--out",
                           str(tmp_path / me), "--no-plots"]) == 0
        rows[me] = _rows(tmp_path / me / "results.csv")[0]
    assert rows["none"]["rmse_pos"] != rows["payload"]["rmse_pos"]  # the setting took effect


def test_old_sweep_spellings_warn_and_mean_the_new_ones():
    """sweep.state and backend = "python" (before crane_ctrl.settings) still work, with a
    DeprecationWarning, and give the same plan as state_source / "fast"."""
    new = {"sweep": {"scenarios": ["s1_right"], "state_source": "true", "backend": "fast"},
           "grid": {"rho": [5.0, 10.0]}}
    old = {"sweep": {"scenarios": ["s1_right"], "state": "true", "backend": "python"},
           "grid": {"rho": [5.0, 10.0]}}
    with pytest.warns(DeprecationWarning) as caught:
        plan_old = sweep.parse_sweep(old, "old")
    text = " ".join(str(w.message) for w in caught)
    assert "use sweep.state_source" in text and "use 'fast'" in text
    assert [r["run_id"] for r in plan_old.runs] == \
        [r["run_id"] for r in sweep.parse_sweep(new, "new").runs]
    both = {"sweep": {**new["sweep"], "state": "true"}, "grid": new["grid"]}
    with pytest.warns(DeprecationWarning), pytest.raises(ConfigError, match="give one"):
        sweep.parse_sweep(both, "both")


TABLE_II_CONFIG = """
[loop]
duration = 1.0
[sweep]
scenario = "s3_down_left"
delta_percent = [0, 30]
payload_percent = [0]
link_percent = [0]
[transfer]
enabled = false
"""


def test_config_sweep_reproduces_the_sims_table_ii_rows(tmp_path):
    """An ordinary config file plus [grid] plant.M_pct = [...] through
    `python -m crane_ctrl.sweep` gives the sim's Table II rows exactly (same runs,
    bitwise: both are experiment.run_scenario of the same config)."""
    import json

    from crane_ctrl import report, sim

    base = _write(tmp_path, TABLE_II_CONFIG, "t2.toml")
    grid = _write(tmp_path, TABLE_II_CONFIG + "[grid]\nplant.M_pct = [0, 30]\n", "t2g.toml")
    assert sim.main(["--config", str(base), "--scenario", "s3_down_left", "--out",
                     str(tmp_path / "sim"), "--no-plots", "--jobs", "1"]) == 0
    assert sweep.main(["--config", str(grid), "--workers", "0", "--out", str(tmp_path / "sw"),
                       "--no-plots"]) == 0
    table = json.loads((tmp_path / "sim" / "results.json").read_text())["tables"]["II"]
    rows = _rows(tmp_path / "sw" / "results.csv")
    names = ["x_R", "xdot_R", "y_R", "ydot_R", "theta", "thetadot"]
    assert [r["plant.M_pct"] for r in rows] == ["0.0", "30.0"]
    mine = [[f"{float(r['plant.M_pct']):g}%"] + [report.fmt_num(float(r[f"rmse_{n}"]))
                                                   for n in names] for r in rows]
    assert mine == table["rows"]
    runs = json.loads((tmp_path / "sim" / "results.json").read_text())["runs"]
    for r, key in zip(rows, ("s3_down_left", "sweep_s3_down_left_da30")):
        assert [float(r[f"rmse_{n}"]) for n in names] == runs[key]["rmse"]  # bitwise


def test_config_sweep_rejects_unknown_dotted_keys(tmp_path, capsys):
    bad = _write(tmp_path, "[grid]\ncrane.MM = [1.0, 2.0]\n", "bad.toml")
    with pytest.raises(SystemExit, match="crane.MM.*did you mean 'crane.M'"):
        sweep.main(["--config", str(bad), "--workers", "0", "--out", str(tmp_path / "o")])
    bad = _write(tmp_path, "[grid]\nloop.backend = [\"fast\", \"cc\"]\n", "bad2.toml")
    with pytest.raises(SystemExit, match="loop.backend must be one of"):
        sweep.main(["--config", str(bad), "--workers", "0", "--out", str(tmp_path / "o")])


TINY = """
[sweep]
scenarios = ["s2_up"]
duration = 0.3
state_source = "true"
[grid]
plant_M_pct = [0, 20]
"""


def test_edited_sweep_reuses_rows_and_moves_the_others(tmp_path):
    out = tmp_path / "o"
    args = ["--workers", "0", "--out", str(out), "--no-plots", "--quiet"]
    assert sweep.main(["--config", str(_write(tmp_path, TINY))] + args) == 0
    first = {r["run_id"]: r for r in _rows(out / "results.csv")}
    edited = TINY.replace("[0, 20]", "[20, 40]")
    assert sweep.main(["--config", str(_write(tmp_path, edited))] + args) == 0
    now = {r["run_id"]: r for r in _rows(out / "results.csv")}
    kept = set(first) & set(now)
    assert len(kept) == 1 and now[kept.pop()] == first[[k for k in first if k in now][0]]
    moved = _rows(out / "superseded.csv")
    assert [r["plant_M_pct"] for r in moved] == ["0"]  # the dropped grid point, not deleted
    assert moved[0] == first[moved[0]["run_id"]]
    # a sweep with other columns (rho_factor swept): the whole earlier file moves
    other = edited.replace("[grid]", "[grid]\nrho_factor = [3.0]")
    assert sweep.main(["--config", str(_write(tmp_path, other))] + args) == 0
    assert len(_rows(out / "superseded.csv")) == 3
    assert [r["rho_factor"] for r in _rows(out / "results.csv")] == ["3.0", "3.0"]


def test_row_of_a_lost_worker_is_rerun_on_resume(tmp_path):
    out = tmp_path / "o"
    cfg = _write(tmp_path, TINY)
    args = ["--config", str(cfg), "--workers", "0", "--out", str(out), "--no-plots", "--quiet"]
    assert sweep.main(args) == 0
    rows = _rows(out / "results.csv")
    lost = dict(rows[0], completed="false", success="false", lost="true",
                error="KilledWorker: worker died", rmse_pos="")
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows([lost, rows[1]])
    assert sweep.main(args) == 0
    again = _rows(out / "results.csv")
    assert again[0]["lost"] == "false" and again[0]["completed"] == "true"
    assert again[0]["rmse_pos"] == rows[0]["rmse_pos"]
    assert again[1] == rows[1]  # the finished row is not redone


def test_all_failed_sweep_exits_nonzero(tmp_path, capsys):
    text = TINY.replace("[grid]", "riccati_policy = \"raise\"\nrho_fallback = []\n[grid]\n"
                                    "rho_factor = [0.5]")
    code = sweep.main(["--config", str(_write(tmp_path, text)), "--workers", "0",
                       "--out", str(tmp_path / "o"), "--no-plots", "--quiet"])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: 2 of 2 runs failed (RiccatiError x2)"), err


@pytest.mark.parametrize("make, expect", [
    (lambda d: d / "a_file", "is a file"),
    (lambda d: d / "a_file" / "sub", "cannot be created"),
    (lambda d: "", "--out is empty"),
])
def test_bad_sweep_out_is_one_line(tmp_path, make, expect):
    (tmp_path / "a_file").write_text("keep")
    with pytest.raises(SystemExit, match=expect):
        sweep.main(["--config", str(_write(tmp_path, TINY)), "--workers", "0",
                    "--out", str(make(tmp_path)), "--no-plots"])
    assert (tmp_path / "a_file").read_text() == "keep"


def test_chunk_size_amortises_dask_and_keeps_workers_busy():
    assert sweep.chunk_size(1000, 2) == sweep.MAX_CHUNK
    assert sweep.chunk_size(12, 2) == 1  # few runs: a task each
    assert sweep.chunk_size(48, 2) == 3  # at least 8 tasks per worker
    assert sweep.chunk_size(5, 0) == 1


def test_chunked_dask_sweep_gives_the_serial_rows(tmp_path):
    from dask.distributed import LocalCluster

    text = TINY.replace("[0, 20]", str(list(range(0, 48))))
    cfg = _write(tmp_path, text)
    assert sweep.chunk_size(48, 2) > 1  # the case exercises chunks
    assert sweep.main(["--config", str(cfg), "--workers", "0", "--out", str(tmp_path / "a"),
                       "--no-plots", "--quiet"]) == 0
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert sweep.main(["--config", str(cfg), "--scheduler", cluster.scheduler_address,
                           "--out", str(tmp_path / "b"), "--no-plots", "--quiet"]) == 0
    a = _rows(tmp_path / "a" / "results.csv")
    b = _rows(tmp_path / "b" / "results.csv")
    assert len(a) == 48 and _without_timing(a) == _without_timing(b)


def test_flat_keys_mean_what_the_config_keys_mean():
    """The flat form is a translation onto the config form: absolute plant values, the
    model's masses, rho_factor, one element of Q and the position noise, given as flat
    keys, give the run a hand-built run_loop gives (rho from hinf.min_rho at the start)."""
    from crane_ctrl import hinf, loop, model, refs, scenarios
    from crane_ctrl.hkf import FilterSettings
    from crane_ctrl.model import Params

    plan = sweep.parse_sweep({
        "sweep": {"scenarios": ["s1_right"], "duration": 1.0, "model_M": 1.2, "seed": 4,
                  "reference": "step"},
        "grid": {"plant_L3": [0.6], "q3": [12.0], "rho_factor": [2.5],
                 "meas_noise_pos": [0.004]}}, "t")
    row = sweep.run_one(plan.runs[0])
    assert row["completed"] and row["error"] is None
    s = scenarios.get(["s1_right"])[0]
    params = Params(M=1.2)
    Q = np.diag([20.0, 1.0, 12.0, 1.0, 5.0, 0.5])
    x0 = s.x0()
    A, B = model.linearize(x0, model.holding_input(x0, params), params)
    rho = 2.5 * hinf.min_rho(A, B, Q, r=0.05)
    res = loop.run_loop(refs.Setpoint(*s.target, params), x0, params=params,
                        plant_params=Params(M=1.2, L3=0.6), seed=4,
                        tuning=loop.Tuning(Q=Q, rho=rho),
                        filter_settings=FilterSettings(meas_noise_std=(0.004, 0.004, 1e-3)),
                        config=loop.LoopConfig(duration=1.0))
    assert row["rho"] == pytest.approx(rho, rel=1e-12)
    assert (row["plant_L3"], row["model_M"], row["q3"]) == (0.6, 1.2, 12.0)
    assert (row["meas_noise_pos"], row["meas_noise_theta"]) == (0.004, 1e-3)
    err = res.x - res.x_d
    assert row["rmse_x_R"] == pytest.approx(np.sqrt(np.mean(err[:, 0] ** 2)), rel=1e-12)


def test_flat_and_config_spellings_give_the_same_rows():
    flat = sweep.parse_sweep({"sweep": {"scenarios": ["s2_up"], "duration": 0.5,
                                        "state_source": "true", "Ts": 0.02},
                              "grid": {"plant_M_pct": [0, 40], "q5": [2.0]}}, "flat")
    dotted = sweep.parse_config_sweep({"loop": {"duration": 0.5, "state_source": "true",
                                                "Ts": 0.02},
                                       "sweep": {"scenario": "s2_up"},
                                       "grid": {"plant.M_pct": [0, 40],
                                                "tuning.Q_diag[4]": [2.0]}}, "config")
    metrics = [c for c in sweep.METRICS if c not in sweep.TIMING_COLUMNS]
    for a, b in zip(flat.runs, dotted.runs, strict=True):
        ra, rb = sweep.run_one(a), sweep.run_one(b)
        assert ra["completed"] and rb["completed"]
        for cols in (metrics, sweep.RESOLVED):  # as results.csv writes them (nan == nan)
            assert {c: sweep._cell(ra[c]) for c in cols} == {c: sweep._cell(rb[c]) for c in cols}


@pytest.mark.parametrize("body, needle", [
    ('[grid]\n"tuning.Q_diag[7]" = [1.0]\n', "'tuning.Q_diag[7]' is not an element"),
    ('[grid]\n"tuning.Q_diag[4]" = [-1.0]\n', "grid.tuning.Q_diag[4] = -1.0: [tuning]: Q must"),
    ('[grid]\n"tuning.r[0]" = [1.0]\n', "is not an element of a vector setting"),
    ('[loop]\nstate_source = "true"\n[grid]\n"noise.meas_std[0]" = [0.01]\n',
     "grid.noise.meas_std[0] needs state_source = \"estimate\""),
    ("[grid]\nplant.M = [1.2]\nplant.M_pct = [3]\n", "plant.M and grid.plant.M_pct set the same"),
    ("[grid]\ntuning.rho_factor = [2.0]\ntuning.rho = [3.0]\n", "set the same quantity"),
    ("[sweep]\nscenarios = ['s1_right']\n[grid]\nq5 = [-1]\n", "grid.q5 = -1: [tuning]: Q must"),
    ("[sweep]\nscenarios = ['s1_right']\nstate_source = 'true'\n[grid]\nmeas_noise_pos = [0.1]\n",
     "grid.meas_noise_pos needs state_source"),
    ("[sweep]\nscenarios = ['s1_right']\n[grid]\nplant_M = [1.0]\nplant_M_pct = [3]\n",
     "grid.plant_M and grid.plant_M_pct set the same quantity"),
])
def test_sweep_values_are_checked_by_the_config_schema(tmp_path, body, needle):
    cfg = _write(tmp_path, body, "bad.toml")
    with pytest.raises(SystemExit) as info:
        sweep.main(["--config", str(cfg), "--workers", "0", "--out", str(tmp_path / "o")])
    msg = str(info.value.code)
    assert msg.startswith(f"error: {cfg}: ") and "\n" not in msg
    assert needle in msg, msg
    assert not (tmp_path / "o").exists()


def test_keys_lists_each_flat_key_with_the_config_keys_it_sets(capsys):
    assert sweep.main(["--keys"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(sweep.FLAT_KEYS)
    assert any(line.split()[:3] == ["meas_noise_pos", "noise.meas_std[0],",
                                    "noise.meas_std[1]:"] for line in lines)


def test_a_resumed_sweep_reruns_the_rows_of_other_code(tmp_path, monkeypatch):
    """Run ids include experiment.code_id (the runtime's sources, which hold the
    defaults): a sweep resumed after the code changed re-runs every run and moves the
    old rows to superseded.csv, instead of reporting them as this code's results."""
    out = tmp_path / "o"
    args = ["--workers", "0", "--out", str(out), "--no-plots", "--quiet"]
    cfg = str(_write(tmp_path, TINY))
    assert sweep.main(["--config", cfg] + args) == 0
    first = {r["run_id"]: r for r in _rows(out / "results.csv")}
    assert sweep.main(["--config", cfg] + args) == 0  # the same code: every row reused
    assert {r["run_id"] for r in _rows(out / "results.csv")} == set(first)
    assert not (out / "superseded.csv").exists()
    monkeypatch.setattr(sweep, "code_id", lambda: b"other code")
    assert sweep.main(["--config", cfg] + args) == 0
    now = {r["run_id"]: r for r in _rows(out / "results.csv")}
    assert len(now) == 2 and not set(now) & set(first)
    assert {r["run_id"] for r in _rows(out / "superseded.csv")} == set(first)


def test_torque_limit_reaches_the_runs_and_its_column():
    """The flat key torque_limit (loop.torque_limit) reaches the run: s8_swing_and_move's
    setpoint step takes 8.4 N m without it; with it the row counts the samples the limit
    shaped, the same count run_loop gives with the setting."""
    from crane_ctrl import loop, refs, scenarios
    from crane_ctrl.cables import CableGeometry
    from crane_ctrl.model import Params

    rows = {}
    for on in (False, True):
        plan = sweep.parse_sweep({"sweep": {"scenarios": ["s8_swing_and_move"],
                                            "duration": 1.5, "state_source": "true",
                                            "reference": "step", "torque_limit": on},
                                  "grid": {"seed": [0]}}, "t")
        rows[on] = sweep.run_one(plan.runs[0])
        assert rows[on]["completed"] and rows[on]["error"] is None
    assert rows[False]["torque_limited"] == 0
    s = scenarios.get(["s8_swing_and_move"])[0]
    res = loop.run_loop(refs.Setpoint(*s.target, Params()), s.x0(), params=Params(),
                        geom=CableGeometry(),
                        config=loop.LoopConfig(duration=1.5, state_source="true",
                                               torque_limit=True))
    assert rows[True]["torque_limited"] == res.extra["torque_limited"].size >= 3


def test_heat_maps_keep_each_value_of_a_text_key(tmp_path):
    """A grid over a numeric and a text key (loop.mass_estimate): one cell per value
    pair, counted here from the rows directly. Before, every text value parsed as NaN
    and the two rows of the map were drawn as one, labelled "nan"."""
    plan = sweep.load_sweep(Path(sweep.__file__).parent / "data" / "sweep_planned_payload.toml")
    assert list(plan.grid) == ["plant.m_pct", "loop.mass_estimate"]
    rng = np.random.default_rng(4)
    rows = []
    for m in ("-50.0", "100.0"):
        for est in ("none", "payload"):
            for _ in range(3):
                ok = bool(rng.integers(2)) or est == "none"
                rows.append({"plant.m_pct": m, "loop.mass_estimate": est,
                             "success": "true" if ok else "false",
                             "rmse_pos": f"{rng.uniform(0.01, 0.1):.6g}"})
    la, lb, S, E = sweep.heat_map_cells(rows, "plant.m_pct", "loop.mass_estimate")
    assert la == ["-50", "100"] and lb == ["none", "payload"]
    for i, est in enumerate(lb):
        for j, m in enumerate(("-50.0", "100.0")):
            cell = [r for r in rows if r["plant.m_pct"] == m and r["loop.mass_estimate"] == est]
            good = [float(r["rmse_pos"]) for r in cell if r["success"] == "true"]
            assert S[i, j] == sum(r["success"] == "true" for r in cell) / len(cell)
            if good:
                assert E[i, j] == np.median(good)
            else:
                assert np.isnan(E[i, j])
    written = sweep.plot(plan, rows, tmp_path / "plots")
    assert [p.name for p in written] == ["success_plant.m_pct_loop.mass_estimate.png",
                                         "rmse_plant.m_pct_loop.mass_estimate.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in written)


def test_a_monte_carlo_sweep_plots_its_draws(tmp_path):
    """One drawn key: a scatter of the runs over it (success and failures)."""
    plan = sweep.parse_sweep({"sweep": {"scenarios": ["s1_right"]},
                              "montecarlo": {"n": 6, "r": {"uniform": [0.05, 0.2]}}}, "t")
    rows = [{"r": f"{run['values']['r']:.6g}", "success": "true" if k % 3 else "false",
             "rmse_pos": "0.01"} for k, run in enumerate(plan.runs)]
    written = sweep.plot(plan, rows, tmp_path / "plots")
    assert [p.name for p in written] == ["success_r.png"]
    assert written[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
