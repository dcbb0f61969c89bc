"""Tests of ``python -m crane_ctrl.sim`` (crane_ctrl/sim.py, report.py, config.py).

The metrics in results.json are recomputed here from the CSV time series with
an independent implementation (plain numpy) of the definitions: RMSE per state,
the 2 % convergence band of loop.convergence_times' docstring, and the
estimate RMSE of Table III.
"""

import csv
import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from crane_ctrl import config, loop, report, scenarios, sim
from crane_ctrl.errors import ConfigError, WorkspaceError

# The paper lives in shared/ beside the checkout (the CI lays a copy there too).
PAPER = next((p for p in (Path(__file__).resolve().parents[2] / "shared" / "paper.txt",
                          Path("/work/shared/paper.txt")) if p.exists()),
             Path("/work/shared/paper.txt"))


read_csv = report.read_csv  # its round trip: test_csv_round_trip_is_exact


def test_csv_round_trip_is_exact(tmp_path):
    """report.write_csv writes every float so that report.read_csv (and Python's csv
    module, which it uses) gets the same bits back: repr of each float."""
    from types import SimpleNamespace

    rng = np.random.default_rng(20)
    n = 7
    arr = rng.normal(size=(n, 23)) * 10.0 ** rng.integers(-300, 300, size=(n, 23))
    arr[0, :4] = [1 / 3, -0.0, 5e-324, 1.7976931348623157e308]
    run = SimpleNamespace(t=arr[:, 0], x=arr[:, 1:7], x_hat=arr[:, 7:13], x_d=arr[:, 13:19],
                          u=arr[:, 19:21], u_ff=arr[:, 21:23])
    report.write_csv(run, tmp_path / "r.csv")
    back = read_csv(tmp_path / "r.csv")
    assert list(back) == report.CSV_COLUMNS
    got = np.column_stack(list(back.values()))
    assert got.tobytes() == arr.tobytes()  # -0.0 and the extremes included
    with open(tmp_path / "r.csv", newline="") as fh:  # a plain csv reader agrees
        rows = list(csv.reader(fh))
    assert rows[0] == report.CSV_COLUMNS and len(rows) == n + 1


def conv_times_reference(t, err):
    """Independent transcription of the docstring: per state, the time of the last
    entry into the band max(2 % of max |e|, floor); nan if outside at the end.
    Floors: 1 mm, 2 cm/s, 1 mm, 2 cm/s, 2 mrad, 0.05 rad/s."""
    floors = [1e-3, 2e-2, 1e-3, 2e-2, 2e-3, 5e-2]
    out = []
    for i in range(err.shape[1]):
        e = np.abs(err[:, i])
        band = max(0.02 * e.max(), floors[i])
        last_out = None
        for k in range(len(t)):
            if e[k] > band:
                last_out = k
        if last_out is None:
            out.append(t[0])
        elif last_out == len(t) - 1:
            out.append(np.nan)
        else:
            out.append(t[last_out + 1])
    return np.array(out)


def nan_of(values):
    return np.array([np.nan if v is None else v for v in values], dtype=float)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """Two scenarios, 2 s, with plots, in-process: the shared end-to-end run."""
    out = tmp_path_factory.mktemp("sim")
    code = sim.main(["--scenario", "s1_right", "--scenario", "s7_damp_swing", "--duration", "2",
                     "--out", str(out), "--jobs", "1", "--seed", "3"])
    return code, out


def test_end_to_end_files(short_run):
    code, out = short_run
    assert code == 0
    for rel in ("report.md", "results.json", "csv/s1_right.csv", "csv/s7_damp_swing.csv",
                "fig/s1_right_states.png", "fig/s1_right_inputs_errors.png",
                "fig/s7_damp_swing_states.png", "fig/s7_damp_swing_inputs_errors.png",
                "fig/workspace.png"):
        assert (out / rel).stat().st_size > 0, rel
    assert (out / "fig/s1_right_states.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "report.md").read_text()
    for needle in ("Table I (ours)", "Table II (ours)", "Table III (ours)", "Table IV (ours)",
                   "as printed in the paper", "fig/s1_right_states.png", "What differs"):
        assert needle in text
    data = json.loads((out / "results.json").read_text())
    assert data["settings"]["duration"] == 2.0 and data["settings"]["seed"] == 3
    header = read_csv(out / "csv/s1_right.csv").keys()
    assert list(header) == report.CSV_COLUMNS


@pytest.mark.parametrize("name", ["s1_right", "s7_damp_swing", "sweep_s1_right_da30"])
def test_metrics_match_csv(short_run, name):
    _, out = short_run
    rec = json.loads((out / "results.json").read_text())["runs"][name]
    d = read_csv(out / rec["csv"])
    t = d["t"]
    x = np.column_stack([d[f"x{i}"] for i in range(1, 7)])
    xh = np.column_stack([d[f"xhat{i}"] for i in range(1, 7)])
    xd = np.column_stack([d[f"xd{i}"] for i in range(1, 7)])
    assert len(t) == 200 and np.allclose(np.diff(t), 0.01)
    np.testing.assert_allclose(rec["rmse"], np.sqrt(((x - xd) ** 2).mean(axis=0)), rtol=1e-12)
    np.testing.assert_allclose(rec["estimation_rmse"], np.sqrt(((x - xh) ** 2).mean(axis=0)),
                               rtol=1e-12)
    np.testing.assert_array_equal(nan_of(rec["convergence_times"]),
                                  conv_times_reference(t, x - xd))
    u = np.column_stack([d["u1"], d["u2"]])
    np.testing.assert_allclose(rec["u_peak"], np.abs(u).max(axis=0), rtol=1e-12)


def test_sweep_changes_only_the_plant(short_run):
    _, out = short_run
    runs = json.loads((out / "results.json").read_text())["runs"]
    nominal = read_csv(out / runs["s1_right"]["csv"])
    heavy_plain = read_csv(out / runs["sweep_s1_right_da60_noof"]["csv"])
    heavy = read_csv(out / runs["sweep_s1_right_da60"]["csv"])
    # Same reference and feedforward (controller keeps the nominal model: the move is
    # planned on it) ...
    np.testing.assert_array_equal(nominal["uff2"], heavy_plain["uff2"])
    assert nominal["uff2"][-1] == pytest.approx(20.0, rel=1e-9)  # (M + m) g at rest
    # ... but without offset-free tracking a heavier cart sags below the nominal run,
    assert heavy_plain["x3"][-1] < nominal["x3"][-1] - 1e-3
    # and with it (the default) it does not.
    assert heavy["x3"][-1] > heavy_plain["x3"][-1] + 1e-3


def test_table_ii_rows_come_from_the_runs(short_run):
    _, out = short_run
    data = json.loads((out / "results.json").read_text())
    rows = data["tables"]["II"]["rows"]
    assert [r[0] for r in rows] == ["0%", "10%", "20%", "30%", "40%", "50%", "60%"]
    r30 = data["runs"]["sweep_s1_right_da30"]["rmse"]
    assert rows[3][1:] == [f"{v:.4f}" for v in r30]
    assert rows[0][1:] == [f"{v:.4f}" for v in data["runs"]["s1_right"]["rmse"]]


def test_flat_transfer_swings_less_than_step(short_run):
    _, out = short_run
    runs = json.loads((out / "results.json").read_text())["runs"]
    if "flat_s1_right" not in runs:
        pytest.skip("refs/cables not available")
    d = read_csv(out / runs["flat_s1_right"]["csv"])
    step = read_csv(out / runs["s1_right"]["csv"])
    assert np.abs(d["x5"]).max() == pytest.approx(runs["flat_s1_right"]["transfer_metrics"]
                                                  ["peak_swing"], rel=1e-12)
    assert np.abs(d["x5"]).max() < 0.5 * np.abs(step["x5"]).max()
    # u_ff = u_d of the flat reference: not the constant holding input.
    assert np.ptp(d["uff1"]) > 0.1


def test_cables_recorded(short_run):
    _, out = short_run
    rec = json.loads((out / "results.json").read_text())["runs"]["s1_right"]
    if rec["cables"] is None:
        pytest.skip("crane_ctrl.cables not available")
    from crane_ctrl import cables

    d = read_csv(out / rec["csv"])
    T1, T2 = cables.tensions(d["x1"], d["x3"], np.column_stack([d["u1"], d["u2"]]))
    assert rec["cables"]["T_max_seen"] == pytest.approx(max(T1.max(), T2.max()), rel=1e-9)
    g = cables.CableGeometry()
    slack = int((T1 < g.T_min).sum() + (T2 < g.T_min).sum())
    assert rec["cables"]["slack_samples"] == slack


def test_run_scenario_api():
    sc = scenarios.get(["s2_up"])[0]
    cfg = loop.LoopConfig(duration=0.5, state_source="true")
    res = sim.run_scenario(sc, config=cfg)
    assert res.run.x.shape == (50, 6)
    np.testing.assert_allclose(res.metrics["rmse"], np.sqrt(((res.run.x - res.run.x_d) ** 2)
                                                           .mean(axis=0)))
    np.testing.assert_array_equal(res.run.x_hat, res.run.x)  # true state: no filter
    assert res.metrics["estimation_rmse"].max() == 0.0
    # y_R moves up towards the 1.5 m target from 0.5 m
    assert res.run.x[-1, 2] > 0.6


def test_sampled_reference_matches_flat_transfer():
    refs = pytest.importorskip("crane_ctrl.refs")
    from crane_ctrl.model import Params

    ft = refs.flat_transfer((0.0, 1.0), (1.0, 1.5), 3.0, Params())
    sr = sim.SampledReference(ft, 0.01, 400)
    for t in (0.0, 0.37, 1.5, 2.99, 3.5, 0.123456):  # grid instants and one off-grid time
        xd, ud = sr.at(t)
        xr, ur = ft.at(t)
        np.testing.assert_allclose(xd, xr, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ud, ur, rtol=1e-12, atol=1e-12)


def test_run_scenario_rejects_target_outside_workspace():
    pytest.importorskip("crane_ctrl.cables")
    from crane_ctrl.cables import CableGeometry

    bad = scenarios.Scenario("bad", "", start=(0.0, 1.0), target=(0.0, 3.5))
    with pytest.raises(WorkspaceError, match="target"):
        sim.run_scenario(bad, config=loop.LoopConfig(duration=0.1, state_source="true"),
                         geom=CableGeometry())


def test_min_rho_option_and_factor(tmp_path, capsys):
    out = tmp_path / "o"
    code = sim.main(["--scenario", "s2_up", "--duration", "0.3", "--out", str(out),
                     "--no-plots", "--jobs", "1", "--rho-factor", "1.5", "--state-source", "true"])
    assert code == 0
    data = json.loads((out / "results.json").read_text())
    mr = data["min_rho"]["s2_up"]
    # independent: SciPy's extended CARE at the initial operating point, bisected here
    from scipy.linalg import solve_continuous_are

    from crane_ctrl import model
    from crane_ctrl.model import Params

    p = Params()
    sc = scenarios.get(["s2_up"])[0]
    A, B = model.linearize(sc.x0(), [0.0, 20.0], p)
    tun = loop.Tuning()

    def feasible(rho):
        Bx = np.hstack([B, tun.L])
        R = np.diag([tun.r / 2] * 2 + [-rho**2] * 6)
        try:
            P = solve_continuous_are(A, Bx, tun.Q, R)
        except (np.linalg.LinAlgError, ValueError):
            return False
        S = (2 / tun.r) * B @ B.T - tun.L @ tun.L.T / rho**2
        ok = np.all(np.linalg.eigvalsh(0.5 * (P + P.T)) > 0)
        return bool(ok and np.all(np.linalg.eigvals(A - S @ P).real < 0))

    assert feasible(mr * 1.001) and not feasible(mr * 0.98)
    assert data["runs"]["s2_up"]["rho"] == pytest.approx(1.5 * mr)
    assert "min rho" in (out / "report.md").read_text()


def test_csv_written_for_every_run_and_no_plots(tmp_path):
    out = tmp_path / "np"
    assert sim.main(["--scenario", "s3_down_left", "--duration", "0.2", "--out", str(out),
                     "--no-plots", "--jobs", "1", "--state-source", "true"]) == 0
    data = json.loads((out / "results.json").read_text())
    assert data["settings"]["state_source"] == "true"
    for rec in data["runs"].values():
        assert (out / rec["csv"]).stat().st_size > 0
        assert rec["figures"] == []
    assert not list((out / "fig").glob("*.png"))
    d = read_csv(out / "csv/s3_down_left.csv")
    np.testing.assert_array_equal(d["xhat1"], d["x1"])  # --state true


def test_failed_run_is_reported_not_a_traceback(tmp_path, capsys):
    # rho = 0.5 is below the smallest feasible rho at the first sample (about 2),
    # and with no earlier gain to hold (and rho scheduling off) the run fails cleanly at k=0.
    out = tmp_path / "ff"
    cfg = tmp_path / "low_rho.toml"
    cfg.write_text("[tuning]\nrho = 0.5\n[loop]\nrho_fallback = []\n")
    code = sim.main(["--scenario", "s2_up", "--duration", "0.2", "--out", str(out),
                     "--no-plots", "--jobs", "1", "--config", str(cfg)])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "s2_up" in err[-1] and "Traceback" not in err[-1]
    rec = json.loads((out / "results.json").read_text())["runs"]["s2_up"]
    assert "RiccatiError" in rec["error"] and "k=0" in rec["error"]
    assert "Failed runs" in (out / "report.md").read_text()


# -- CLI: help, list, errors --------------------------------------------------------

def test_help(capsys):
    with pytest.raises(SystemExit) as exc:
        sim.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "python -m crane_ctrl.sim" in text
    for opt in ("--scenario", "--list", "--config", "--no-plots", "--seed", "--feedforward",
                "--state", "--duration", "--backend", "--compare", "--min-rho", "--rho-factor"):
        assert opt in text


def test_list(capsys):
    assert sim.main(["--list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split()[0] for ln in lines] == [s.name for s in scenarios.get()]


def one_line_error(capsys, argv):
    with pytest.raises(SystemExit) as exc:
        sim.main(argv)
    assert exc.value.code not in (0, None)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: ") and "Traceback" not in err[0]
    return err[0]


def test_unknown_scenario_lists_valid(capsys, tmp_path):
    msg = one_line_error(capsys, ["--scenario", "s2_uq", "--out", str(tmp_path)])
    assert "'s2_uq'" in msg and "did you mean 's2_up'" in msg
    for s in scenarios.get():
        assert s.name in msg


@pytest.mark.parametrize("text, expect", [
    ("crane = 5\n", "crane is a section: write [crane]"),
    ("[sweep]\ndelta_percent = [-100]\n", "sweep.delta_percent must be a non-empty list of "
                                          "percentages > -100"),
    ("[sweep]\npayload_percent = [-200]\n", "sweep.payload_percent must be"),
    ("[loop]\nduration = 0.005\n", "a run needs at least 2 samples"),
    ("[loop]\nduration = 1e9\n", "GiB of time series; this machine has"),
])
def test_config_values_that_used_to_crash_are_one_line_errors(tmp_path, capsys, text, expect):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    msg = one_line_error(capsys, ["--config", str(cfg), "--out", str(tmp_path / "o"),
                                  "--no-plots"])
    assert expect in msg
    assert not (tmp_path / "o").exists()  # refused before any run


@pytest.mark.parametrize("text,key", [
    ("[tuning]\nrhoo = 3.0\n", "rhoo"),
    ("[loop]\nduratoin = 3.0\n", "duratoin"),
    ("[cranes]\nM = 2.0\n", "cranes"),
    ("sed = 1\n", "sed"),
])
def test_unknown_config_key_names_key_and_file(capsys, tmp_path, text, key):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    msg = one_line_error(capsys, ["--config", str(path), "--out", str(tmp_path / "o")])
    assert str(path) in msg and f"'{key}'" in msg
    assert not (tmp_path / "o").exists()  # nothing written, nothing run


@pytest.mark.parametrize("text,needle", [
    ("[tuning]\nr = -1.0\n", "tuning.r"),
    ("[crane]\nM = \"heavy\"\n", "crane.M"),
    ("[loop]\nfeedforward = \"yes\"\n", "loop.feedforward"),
    ("[tuning]\nQ_diag = [1, 2]\n", "tuning.Q_diag"),
    ("[filter]\nRf = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\n", "filter"),
    ("[crane\nM = 1\n", "invalid TOML"),
])
def test_bad_config_values(capsys, tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    msg = one_line_error(capsys, ["--config", str(path), "--out", str(tmp_path / "o")])
    assert str(path) in msg and needle in msg


def test_mistyped_sweep_scenario_is_an_error(capsys, tmp_path):
    """[sweep] scenario = "s9_nope" used to run Table II on s1_right while results.json
    recorded "s9_nope"; now it is one line naming the file, the key and the closest name."""
    path = tmp_path / "typo.toml"
    path.write_text('[sweep]\nscenario = "s3_down_lft"\n')
    msg = one_line_error(capsys, ["--config", str(path), "--out", str(tmp_path / "o")])
    assert str(path) in msg and "sweep.scenario" in msg and "did you mean 's3_down_left'" in msg
    assert not (tmp_path / "o").exists()


def test_config_overrides_apply(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("seed = 7\n[crane]\nM = 2.0\n[tuning]\nrho = 9.0\n[loop]\nduration = 1.5\n"
                    "[noise]\nmeas_std = [0.0, 0.0, 0.0]\n")
    cfg = config.load(path)
    assert cfg.params.M == 2.0 and cfg.params.m == 1.0
    assert cfg.tuning.rho == 9.0 and cfg.tuning.r == loop.DEFAULT_R
    assert cfg.loop.duration == 1.5 and cfg.seed == 7
    np.testing.assert_array_equal(cfg.filter_settings.meas_noise_std, 0.0)
    assert cfg.sources == (config.DEFAULT_SOURCE, str(path))


def test_default_toml_matches_code_defaults():
    cfg = config.load()
    from crane_ctrl.hkf import FilterSettings

    fs = FilterSettings()
    np.testing.assert_array_equal(cfg.tuning.Q, loop.Tuning().Q)
    assert cfg.tuning.r == loop.Tuning().r
    # one default per setting (crane_ctrl.settings): the file and the API agree
    assert cfg.tuning.rho == 10.0 and loop.Tuning().rho == 10.0
    assert cfg.loop == loop.LoopConfig()
    assert cfg.filter_settings.theta_bar == fs.theta_bar
    assert cfg.filter_settings.q_accel == fs.q_accel
    assert cfg.filter_settings.substeps == fs.substeps
    np.testing.assert_allclose(cfg.filter_settings.P0, fs.P0, rtol=1e-15)
    np.testing.assert_array_equal(cfg.filter_settings.meas_noise_std, fs.meas_noise_std)
    assert (cfg.params.M, cfg.params.m, cfg.params.L3, cfg.params.g) == (1.0, 1.0, 0.5, 10.0)
    # every default key is in the schema, and every schema key is documented
    raw = tomllib.loads(Path(config.__file__).with_name("data").joinpath("default.toml")
                        .read_text())
    text = Path(config.__file__).with_name("data").joinpath("default.toml").read_text()
    for sec, keys in config.SCHEMA.items():
        for k in keys:
            assert re.search(rf"^#?\s*{k}\s*=", text, re.M) or k in ("Q", "P0", "W", "Qf",
                                                                       "Rf"), (sec, k)
    assert set(raw) <= set(config.SCHEMA) | set(config.SCHEMA[""])


def test_unwritable_out_dir(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    msg = one_line_error(capsys, ["--out", str(blocker / "sub"), "--scenario", "s1_right"])
    assert "cannot be created" in msg and str(blocker / "sub") in msg


def test_target_outside_workspace_is_one_line(capsys, tmp_path, monkeypatch):
    pytest.importorskip("crane_ctrl.cables")
    bad = scenarios.Scenario("s_bad", "", start=(0.0, 1.0), target=(0.0, 2.99))
    monkeypatch.setattr(scenarios, "builtin_scenarios", lambda: {"s_bad": bad})
    msg = one_line_error(capsys, ["--out", str(tmp_path / "o"), "--no-plots", "--jobs", "1"])
    assert "s_bad" in msg and "target" in msg and "workspace" in msg
    assert not list((tmp_path / "o" / "csv").glob("*.csv"))  # nothing ran


def test_compare_section_appended(tmp_path, monkeypatch):
    import types

    calls = {}

    def run_comparison(scs, out_dir, *, params, tuning, config, filter_settings, seed,
                       disturbance_settings, t_min):
        # the comparison writes into the report's staged folder, a hidden sibling of --out;
        # Table C's T_min comes from Table S's planned move
        calls.update(names=[s.name for s in scs], out=out_dir.parent, seed=seed,
                     duration=config.duration, staged=out_dir.name.startswith(".c.partial-"),
                     t_min=t_min)
        return "| baseline | RMSE |\n|---|---|\n| lqr | 0.1 |"

    fake = types.SimpleNamespace(run_comparison=run_comparison)
    monkeypatch.setattr(sim, "compare", fake)
    out = tmp_path / "c"
    assert sim.main(["--compare", "--scenario", "s2_up", "--duration", "0.2", "--out", str(out),
                     "--no-plots", "--jobs", "1", "--seed", "5"]) == 0
    planned = json.loads((out / "results.json").read_text())["runs"]["s2_up"]  # the default
    assert calls == {"names": ["s2_up"], "out": out.parent, "seed": 5, "duration": 0.2,
                     "staged": True, "t_min": {"s2_up": planned["T_min_time"]}}
    assert "## Comparison" in (out / "report.md").read_text()
    assert "| lqr | 0.1 |" in (out / "report.md").read_text()


# -- the paper's tables as printed ---------------------------------------------------

@pytest.mark.skipif(not PAPER.exists(), reason="paper text not available")
@pytest.mark.parametrize("name", ["I", "II", "III", "IV"])
def test_paper_tables_copied_verbatim(name):
    text = PAPER.read_text()
    start = text.index(f"Table {name} - Nonlinear optimal control")
    block = text[start:].split("\n\n")[0].strip().splitlines()[3:]
    subscripts = "\u2080\u2081\u2082\u2083\u2084\u2085\u2086\u2087\u2088\u2089"
    printed = []
    for ln in block:
        parts = [p.strip() for p in ln.split("\t")]
        label = parts[0]
        if label.startswith("test"):
            label = "test" + str(subscripts.index(label.split()[1]))
        printed.append([label] + parts[1:])
    assert printed == report.PAPER_TABLES[name][1]


def test_configerror_is_cranerror():
    assert issubclass(ConfigError, ValueError)


def test_numerical_failure_inside_a_run_is_reported(tmp_path, capsys, monkeypatch):
    """A run that dies numerically (here: a diverged filter) is listed as failed,
    the other runs complete, and there is no traceback."""
    from crane_ctrl.plant import DivergenceError

    real = sim.run_scenario

    def flaky(scenario, **kw):
        if scenario.name == "s2_up":
            raise DivergenceError("sample k=7 (t=0.07 s): the filter's estimate became "
                                  "non-finite (the closed loop diverged)")
        return real(scenario, **kw)

    monkeypatch.setattr(sim, "run_scenario", flaky)
    out = tmp_path / "div"
    code = sim.main(["--scenario", "s1_right", "--scenario", "s2_up", "--duration", "0.3",
                     "--out", str(out), "--no-plots", "--jobs", "1"])
    assert code == 1
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert "DivergenceError" in runs["s2_up"]["error"]
    assert "error" not in runs["s1_right"]
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("argv,words", [
    (["--compare", "--mass-estimate", "payload"], "baselines"),
    (["--no-offset-free", "--mass-estimate", "cart"], "needs offset_free"),
    (["--mass-estimate", "pay"], "invalid choice"),
])
def test_mass_estimate_option_errors(capsys, tmp_path, argv, words):
    if words == "invalid choice":  # argparse's own message and exit code 2
        with pytest.raises(SystemExit) as exc:
            sim.main(argv + ["--out", str(tmp_path)])
        assert exc.value.code == 2 and words in capsys.readouterr().err
        return
    assert words in one_line_error(capsys, argv + ["--out", str(tmp_path)])


def test_config_rho_factor_and_absolute_plant_values_reach_the_runs(tmp_path):
    """tuning.rho_factor in a config file is the sim's --rho-factor; plant.M gives the
    true cart mass itself (and replaces the default plant.M_pct)."""
    import json

    from crane_ctrl import hinf, model, scenarios
    from crane_ctrl.model import Params

    cfg = tmp_path / "c.toml"
    cfg.write_text("[loop]\nduration = 0.5\n[tuning]\nrho_factor = 3.0\n[plant]\nM = 1.3\n"
                   "[transfer]\nenabled = false\n")
    assert sim.main(["--config", str(cfg), "--only", "s1_right", "--out", str(tmp_path / "o"),
                     "--no-plots", "--jobs", "1", "--quiet"]) == 0
    out = json.loads((tmp_path / "o" / "results.json").read_text())
    s = scenarios.get(["s1_right"])[0]
    x0 = s.x0()
    A, B = model.linearize(x0, model.holding_input(x0, Params()), Params())
    bound = hinf.min_rho(A, B, np.diag([20.0, 1.0, 20.0, 1.0, 5.0, 0.5]), r=0.05)
    assert out["runs"]["s1_right"]["rho"] == pytest.approx(3.0 * bound, rel=1e-12)
    assert out["settings"]["plant"]["M"] == 1.3


def test_compare_refuses_config_settings_it_would_ignore(tmp_path, capsys):
    from crane_ctrl import compare

    for body, needle in (("[plant]\nM_pct = 30\n", "[plant] is not used by compare"),
                         ("[tuning]\nrho_factor = 2.0\n", "tuning.rho_factor is not used")):
        cfg = tmp_path / "c.toml"
        cfg.write_text(body)
        with pytest.raises(SystemExit) as exc:
            compare.main(["--config", str(cfg), "--out", str(tmp_path / "o"), "--quick"])
        assert needle in str(exc.value.code) and "\n" not in str(exc.value.code)
        assert not (tmp_path / "o").exists()


def _short_run():
    sc = scenarios.get(["s7_damp_swing"])[0]
    return sim.run_scenario(sc, config=loop.LoopConfig(duration=0.5)).run


def test_csv_is_what_csv_writer_writes(tmp_path):
    """report.write_csv formats the rows itself; the stdlib csv writer is the truth."""
    run = _short_run()
    report.write_csv(run, tmp_path / "a.csv")
    with open(tmp_path / "b.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(report.CSV_COLUMNS)
        for row in np.column_stack([run.t, run.x, run.x_hat, run.x_d, run.u, run.u_ff]):
            w.writerow([repr(float(v)) for v in row])
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_cached_figure_is_the_drawn_figure(tmp_path):
    """A figure drawn twice from the same data has the same bytes, so the copy that
    cached_figure makes from the previous report equals a fresh drawing."""
    run = _short_run()
    key = report.states_key(run, "t")
    for d in ("a", "b", "c"):
        (tmp_path / d).mkdir()
    report.plot_states(run, tmp_path / "a" / "f.png", "t", key=key)
    report.plot_states(run, tmp_path / "b" / "f.png", "t", key=key)
    fresh = (tmp_path / "a" / "f.png").read_bytes()
    assert fresh == (tmp_path / "b" / "f.png").read_bytes()
    assert report.png_text(tmp_path / "a" / "f.png")[report.FIGURE_KEY] == key

    def must_not_draw(path, key):
        raise AssertionError("drawn although the key matched")
    assert report.cached_figure(tmp_path / "c" / "f.png", key, tmp_path / "a", must_not_draw)
    assert (tmp_path / "c" / "f.png").read_bytes() == fresh
    # other data (the estimate), other title: other keys, drawn
    run.x_hat[3, 0] += 1e-9
    drawn = []
    assert report.states_key(run, "t") != key != report.states_key(_short_run(), "u")
    assert not report.cached_figure(tmp_path / "c" / "g.png", report.states_key(run, "t"),
                                    tmp_path / "a", lambda p, k: drawn.append(k))
    assert drawn and report.png_text(tmp_path / "nothing.png") == {}


def test_a_reused_figure_layout_draws_what_a_new_one_draws(tmp_path, monkeypatch):
    """plot_states / plot_inputs_errors reuse one figure per layout in a process: a
    figure drawn after others (another run, other limits, another title) has the bytes
    of the same figure drawn on a new layout, so a report does not depend on which runs a
    worker process drew before (and --jobs 1 equals --jobs 2)."""
    from crane_ctrl.cables import CableGeometry

    geom = CableGeometry()
    runs = [_short_run(), sim.run_scenario(scenarios.get(["s3_down_left"])[0],
                                           config=loop.LoopConfig(duration=1.0)).run]

    def draw(run, d, title):
        (tmp_path / d).mkdir(exist_ok=True)
        report.plot_states(run, tmp_path / d / "s.png", title)
        report.plot_inputs_errors(run, tmp_path / d / "i.png", title, geom=geom)
        report.plot_inputs_errors(run, tmp_path / d / "n.png", title)
        return {f: (tmp_path / d / f).read_bytes() for f in ("s.png", "i.png", "n.png")}

    monkeypatch.setattr(report, "_LAYOUTS", {})
    after = draw(runs[0], "a", "first") and draw(runs[1], "b", "second")
    monkeypatch.setattr(report, "_LAYOUTS", {})  # a new process: nothing drawn before
    assert draw(runs[1], "c", "second") == after
    assert after != draw(runs[0], "d", "first")  # (the figures do show the data)


def test_sim_reuses_unchanged_figures(tmp_path, monkeypatch):
    """The second identical sim copies every figure from the report it replaces;
    --no-figure-cache and changed data draw again."""
    args = ["--only", "s1_right", "--duration", "0.5", "--jobs", "1", "--quiet",
            "--out", str(tmp_path / "o")]
    assert sim.main(args) == 0
    figs = sorted((tmp_path / "o" / "fig").glob("*.png"))
    first = {f.name: f.read_bytes() for f in figs}
    assert len(first) == 3
    drawn = []
    for name in ("plot_states", "plot_inputs_errors", "plot_workspace"):
        real = getattr(report, name)
        monkeypatch.setattr(report, name, lambda *a, _real=real, _n=name, **k: (
            drawn.append(_n), _real(*a, **k)))
    assert sim.main(args) == 0
    assert drawn == []
    assert {f.name: f.read_bytes() for f in (tmp_path / "o" / "fig").glob("*.png")} == first
    assert sim.main(args + ["--no-figure-cache"]) == 0
    assert sorted(drawn) == ["plot_inputs_errors", "plot_states", "plot_workspace"]
    drawn.clear()
    assert sim.main(args + ["--seed", "5"]) == 0  # other noise: the run's figures change
    assert sorted(drawn) == ["plot_inputs_errors", "plot_states"]


def test_table_s_runs_each_scenario_along_its_planned_move(tmp_path):
    """With reference = "step" the sim also runs every scenario along its minimum-time
    move (tension projection on): Table S puts its settling time beside the step's,
    against T_min from an independent planner call; planner.moves_table = false drops
    it."""
    import json

    from crane_ctrl import planner
    from crane_ctrl.model import Params

    cfg = tmp_path / "c.toml"
    body = ("[loop]\nduration = 2.0\nstate_source = \"true\"\n[transfer]\n"
            "enabled = false\n[sweep]\ndelta_percent = [0]\npayload_percent = [0]\n"
            "link_percent = [0]\n[planner]\nreference = \"step\"\n")
    cfg.write_text(body)
    assert sim.main(["--config", str(cfg), "--scenario", "s1_right", "--out",
                     str(tmp_path / "o"), "--no-plots", "--jobs", "1", "--quiet"]) == 0
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    rec = res["runs"]["planned_s1_right"]
    assert rec["reference"] == "mintime" and rec["tension_projected"] is not None
    s = scenarios.get(["s1_right"])[0]
    plan = planner.plan_transfer(s.x0(), s.target, Params(), Ts=0.01)
    assert rec["T_min_time"] == pytest.approx(plan.T_min_time, rel=1e-9)
    (row,) = res["tables"]["S"]["rows"]
    assert row[0] == "s1_right" and float(row[3]) == pytest.approx(plan.T_min_time, abs=5e-4)
    # the step has not settled after 2 s (it takes 2.9 s); the planned move has (~1 s)
    assert res["runs"]["s1_right"]["settling"]["settling_time"] is None and row[1] == "n/c"
    assert float(row[2]) == pytest.approx(rec["settling"]["settling_time"], abs=5e-3)
    assert float(row[4]) == pytest.approx(float(row[2]) / plan.T_min_time, abs=1e-2)
    cfg.write_text(body + "moves_table = false\n")
    assert sim.main(["--config", str(cfg), "--scenario", "s1_right", "--out",
                     str(tmp_path / "o2"), "--no-plots", "--jobs", "1", "--quiet"]) == 0
    res = json.loads((tmp_path / "o2" / "results.json").read_text())
    assert "planned_s1_right" not in res["runs"] and "S" not in res["tables"]


def test_table_s_with_reference_mintime_runs_the_step(tmp_path):
    """With reference = "mintime" the main runs are the planned moves and Table S's extra
    runs are the setpoint steps (``step_<scenario>``): the two runs along each reference
    are the same runs as with reference = "step" (CSV files byte-identical), and so is
    Table S; the transfer table's step row is the step run."""
    import json

    body = ("[loop]\nduration = 2.0\nstate_source = \"true\"\n[transfer]\nT = 1.5\n"
            "[sweep]\ndelta_percent = [0]\npayload_percent = [0]\nlink_percent = [0]\n")
    res = {}
    for ref in ("step", "mintime"):
        cfg = tmp_path / f"{ref}.toml"
        cfg.write_text(body + f"[planner]\nreference = \"{ref}\"\n")
        assert sim.main(["--config", str(cfg), "--scenario", "s2_up", "--out",
                         str(tmp_path / ref), "--no-plots", "--jobs", "1", "--quiet"]) == 0
        res[ref] = json.loads((tmp_path / ref / "results.json").read_text())
    step, mint = res["step"]["runs"], res["mintime"]["runs"]
    sweep = "sweep_s2_up_da0_noof"  # the other offset-free mode, along the main reference
    assert set(step) == {"s2_up", "planned_s2_up", "flat_s2_up", sweep}
    assert set(mint) == {"s2_up", "step_s2_up", "flat_s2_up", sweep}
    assert step[sweep]["reference"] == "step" and mint[sweep]["reference"] == "mintime"
    assert mint["s2_up"]["reference"] == "mintime" and mint["step_s2_up"]["reference"] == "step"
    csv = {ref: tmp_path / ref / "csv" for ref in res}
    for a, b in (("s2_up", "step_s2_up"), ("planned_s2_up", "s2_up"),
                 ("flat_s2_up", "flat_s2_up")):
        assert (csv["step"] / f"{a}.csv").read_bytes() == (csv["mintime"] / f"{b}.csv").read_bytes()
    for table in ("S", "transfer"):
        assert res["mintime"]["tables"][table] == res["step"]["tables"][table]
    assert res["mintime"]["tables"]["transfer"]["rows"][0][1] == "step"


def test_plan_cache_reuses_the_moves_of_the_report_it_replaces(tmp_path, monkeypatch):
    """A second sim into the same folder loads every planned move from the first report's
    plans/ (the planner is not called: it would raise) and writes byte-identical CSV files
    and the same results but for the plan sources; --no-plan-cache, or a changed planner
    limit, plans again."""
    import json

    from crane_ctrl import experiment, planner

    cfg = tmp_path / "c.toml"
    cfg.write_text("[loop]\nduration = 1.5\n[transfer]\nenabled = false\n[sweep]\n"
                   "delta_percent = [0, 30]\npayload_percent = [0]\nlink_percent = [0]\n")
    out = tmp_path / "o"
    args = ["--config", str(cfg), "--scenario", "s2_up", "--scenario", "s6_lower", "--out",
            str(out), "--no-plots", "--jobs", "1", "--quiet"]

    def run(extra=()):
        experiment._PLANS.clear()  # a fresh process's memory
        assert sim.main(args + list(extra)) == 0
        res = json.loads((out / "results.json").read_text())
        csvs = {p.name: p.read_bytes() for p in (out / "csv").iterdir()}
        return res, csvs, (out / "report.md").read_text()

    first, csv1, _ = run()
    from crane_ctrl.cables import CableGeometry
    from crane_ctrl.model import Params

    keys = {experiment.plan_key(tuple(map(float, sc.x0())), tuple(map(float, sc.target)),
                                Params(), CableGeometry(), planner.PlannerLimits(), 0.01, 10)
            for sc in scenarios.get(["s2_up", "s6_lower"])}
    assert {p.name for p in (out / "plans").iterdir()} == {f"{k}.npz" for k in keys}
    assert {r.get("plan_source") for r in first["runs"].values()} == {"planned", "memory",
                                                                       None}

    def no_planning(*a, **k):
        raise AssertionError("planned although the plan cache has the move")

    monkeypatch.setattr(planner, "plan_transfer", no_planning)
    second, csv2, text = run()
    assert csv2 == csv1
    assert _without_timings(second) == _without_timings(first)
    assert {r.get("plan_source") for r in second["runs"].values()} == {"cache", "memory", None}
    assert "0 planned in this run, 2 loaded from the plan cache" in text
    assert len(list((out / "plans").glob("*.npz"))) == 2  # kept for the next report
    monkeypatch.undo()  # the planner back
    for f in (out / "plans").iterdir():  # a damaged cache: counted, planned again
        f.write_bytes(b"not a plan")
    third, csv3, text = run()
    assert csv3 == csv1 and "2 cached plan file(s) could not be read" in text
    assert {r.get("plan_source") for r in third["runs"].values()} == {"planned", "memory",
                                                                       None}
    monkeypatch.setattr(planner, "plan_transfer", no_planning)
    with pytest.raises(AssertionError, match="planned although"):
        run(["--no-plan-cache"])
    with pytest.raises(AssertionError, match="planned although"):
        run(["--theta-max", "0.19"])  # other limits: another key


def test_planned_transfer_saves_and_loads_bit_for_bit(tmp_path):
    """PlannedTransfer.save / load: X, U, the spline bit for bit, the same at(t) at and
    between samples, T_min_time, the model and the stats (as JSON)."""
    from crane_ctrl import planner, report
    from crane_ctrl.model import Params

    s = scenarios.get(["s2_up"])[0]
    plan = planner.plan_transfer(s.x0(), s.target, Params(m=1.2), Ts=0.01)
    plan.save(tmp_path / "p.npz")
    back = planner.PlannedTransfer.load(tmp_path / "p.npz")
    for name in ("X", "U", "spline"):
        assert np.array_equal(getattr(back, name), getattr(plan, name)), name
    assert (back.Ts, back.t0, back.params, back.T_min_time) == (
        plan.Ts, plan.t0, plan.params, plan.T_min_time)
    assert back.stats == report._jsonable(plan.stats)
    for t in (-0.1, 0.0, 0.123, 0.305, plan.duration, plan.duration + 1.0):
        for a, b in zip(back.at(t), plan.at(t)):
            assert np.array_equal(a, b), t
    assert list(tmp_path.iterdir()) == [tmp_path / "p.npz"]  # no temporary left


def test_plan_key_names_every_input():
    """plan_key: the same for equal inputs, another for any input changed."""
    from crane_ctrl.cables import CableGeometry
    from crane_ctrl.experiment import plan_key
    from crane_ctrl.model import Params
    from crane_ctrl.planner import PlannerLimits

    base = dict(x0=(0.0,) * 6, target=(0.5, 1.0), params=Params(), geom=CableGeometry(),
                limits=PlannerLimits(), Ts=0.01, substeps=10)
    key = plan_key(**base)
    assert plan_key(**dict(base)) == key
    for name, other in (("x0", (0.0,) * 5 + (1e-12,)), ("target", (0.5, 1.0 + 1e-12)),
                        ("params", Params(L3=0.5000001)), ("geom", CableGeometry(T_max=90.0)),
                        ("limits", PlannerLimits(theta_max=0.19)), ("Ts", 0.02),
                        ("substeps", 11)):
        assert plan_key(**{**base, name: other}) != key, name


def _without_timings(obj):
    """results.json without the wall-clock fields (the only ones that may differ)."""
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items()
                if k not in ("timing", "plan_source")
                and not k.startswith(("wall_time", "step_time"))}
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


def test_parallel_and_serial_sims_write_identical_outputs(tmp_path):
    """--jobs 2 (the pool's tasks, the runs longest first) and --jobs 1 (the jobs in
    order in one process) write byte-identical CSV files and the same results.json but
    the wall-clock times, with either main reference (with "step" the planned moves
    share one task)."""
    for ref, extra in (("mintime", "step_s2_up.csv"), ("step", "planned_s2_up.csv")):
        cfg = tmp_path / f"{ref}.toml"
        cfg.write_text("[loop]\nduration = 1.5\n[sweep]\ndelta_percent = [0, 30]\n"
                       f"payload_percent = [0]\nlink_percent = [0]\n[planner]\n"
                       f"reference = \"{ref}\"\n")
        outs = {}
        for jobs in ("1", "2"):
            outs[jobs] = tmp_path / f"{ref}{jobs}"
            assert sim.main(["--config", str(cfg), "--scenario", "s2_up", "--out",
                             str(outs[jobs]), "--no-plots", "--jobs", jobs, "--quiet"]) == 0
        csvs = sorted(p.name for p in (outs["1"] / "csv").iterdir())
        assert csvs == sorted(p.name for p in (outs["2"] / "csv").iterdir())
        assert {extra, "flat_s2_up.csv", "sweep_s2_up_da30.csv"} <= set(csvs)
        for name in csvs:
            assert (outs["1"] / "csv" / name).read_bytes() == \
                (outs["2"] / "csv" / name).read_bytes()
        res = [json.loads((outs[j] / "results.json").read_text()) for j in ("1", "2")]
        assert res[0]["timing"]["workers"] == 1 and res[1]["timing"]["workers"] == 2
        res[1]["settings"]["config_sources"] = res[0]["settings"]["config_sources"]
        assert _without_timings(res[0]) == _without_timings(res[1])


def test_pool_tasks_put_the_planned_moves_together_longest_first():
    """Every job in exactly one task; with 2 workers the planned moves form the first
    task, then the runs drawing figures, the flat transfers, the other runs, each in
    their order; with 4 workers the planned moves are split into 2 tasks."""
    sc = scenarios.get()
    jobs = ([sim.Job(s.name, "scenario", s) for s in sc[:3]]
            + [sim.Job(f"planned_{s.name}", "planned", s) for s in sc[:5]]
            + [sim.Job(f"flat_{s.name}", "transfer", s, transfer_T=2.0) for s in sc[:3]]
            + [sim.Job(f"fig_{s.name}", "scenario", s, plots=True) for s in sc[:2]])
    tasks = sim.pool_tasks(jobs, 2)
    assert [j.kind for j in tasks[0]] == ["planned"] * 5
    assert [[j.name for j in t] for t in tasks[1:]] == (
        [[f"fig_{s.name}"] for s in sc[:2]] + [[f"flat_{s.name}"] for s in sc[:3]]
        + [[s.name] for s in sc[:3]])
    for n_workers in (1, 2, 3, 4, 7):
        tasks = sim.pool_tasks(jobs, n_workers)
        assert sorted(j.name for t in tasks for j in t) == sorted(j.name for j in jobs)
    four = sim.pool_tasks(jobs, 4)
    assert [len(t) for t in four[:2]] == [3, 2] and four[2][0].plots
    assert sim.pool_tasks(jobs[:3], 2) == [[j] for j in jobs[:3]]  # no planned move


def test_workspace_figure_drawn_beside_the_runs_in_the_pool(tmp_path):
    """With --jobs 2 the workspace figure is a task of the pool: every figure (the
    workspace's too) byte-identical to the in-process run's, and linked in report.md."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[loop]\nduration = 0.5\n[transfer]\nenabled = false\n[planner]\n"
                   "moves_table = false\n[sweep]\ndelta_percent = [0]\n"
                   "payload_percent = [0]\nlink_percent = [0]\n")
    figs = {}
    for jobs in ("1", "2"):
        out = tmp_path / f"o{jobs}"
        assert sim.main(["--config", str(cfg), "--scenario", "s1_right", "--out", str(out),
                         "--jobs", jobs, "--quiet"]) == 0
        figs[jobs] = {p.name: p.read_bytes() for p in (out / "fig").glob("*.png")}
        assert "![workspace](fig/workspace.png)" in (out / "report.md").read_text()
        res = json.loads((out / "results.json").read_text())
        assert res["timing"]["workers"] == int(jobs)
    assert sorted(figs["1"]) == ["s1_right_inputs_errors.png", "s1_right_states.png",
                                 "workspace.png"]
    assert figs["1"] == figs["2"]


def test_a_run_without_offset_free_tracking_plans_without_the_weighing(tmp_path):
    """Table II's other mode (offset-free off) cannot weigh (the weight comes from d_hat):
    with planner.weigh_time on, such a run plans on the model and the report counts it;
    the offset-free run of the same scenario weighs."""
    path = tmp_path / "c.toml"
    path.write_text("[planner]\nweigh_time = 1.0\n[loop]\nduration = 2.5\n")
    cfg = config.load(path)
    (sc,) = scenarios.get(["s2_up"])
    off = sim._execute(sim.Job("sweep_s2_up_dm0_noof", "sweep", sc, offset_free=False),
                       cfg, tmp_path)
    on = sim._execute(sim.Job("s2_up", "scenario", sc), cfg, tmp_path)
    assert "error" not in off and off["weighing_skipped"] and not off.get("weighed")
    assert "error" not in on and on["weighed"] and not on.get("weighing_skipped")
    (line,) = sim._weighing_line([off, on], cfg.raw["planner"])
    assert "1 run(s) weighed; 1 run(s) without offset-free tracking" in line
    assert "split" not in line  # weigh_mass "payload": no split to identify
    assert sim._weighing_line([off, on], {"weigh_time": 0.0}) == []


def test_the_report_counts_the_identified_splits():
    def rec(**split):
        return {"weighed": True, "weighing": {"split": split}}

    records = [rec(identified=True, m=0.5, attempts=1, clipped=True),
               rec(identified=True, m=1.9, attempts=3, clipped=False),
               rec(identified=False, reason="standard error"), {"weighing_skipped": True}]
    (line,) = sim._weighing_line(records, {"weigh_time": 1.5, "weigh_mass": "both"})
    assert "3 run(s) weighed; 1 run(s) without offset-free" in line
    assert ("The split identified in 2 of 3 (payload 0.5-1.9 kg, at most 3 attempt(s), 1 "
            "bounded by `planner.split_mass_range`); the others kept the scaled split") in line
    (line,) = sim._weighing_line(records[:2], {"weigh_time": 1.5, "weigh_mass": "both"})
    assert line.endswith("bounded by `planner.split_mass_range`).")
    known = rec(identified=False, known=True, reason="the prior ...")
    (line,) = sim._weighing_line([*records[:2], known],
                                 {"weigh_time": 1.5, "weigh_mass": "both"})
    assert line.endswith("bounded by `planner.split_mass_range`); 1 known from the prior "
                         "(`planner.split_mass_range` leaves the weighed total one split).")
