"""CLI conventions (#16 item 3): --version, --quiet, --only, --no-plots, hints, extras."""

import importlib.util
import json

import pytest

from crane_ctrl import __main__ as crane_main
from crane_ctrl import __version__, bench, compare, config, sim, sweep


@pytest.mark.parametrize("main", [sim.main, sweep.main, compare.main, bench.main])
def test_version_on_every_command(main, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip().endswith(__version__)


def test_only_runs_exactly_one_scenario_quietly_without_figures(tmp_path, capsys):
    out = tmp_path / "o"
    assert sim.main(["--only", "s2_up", "--duration", "0.2", "--out", str(out), "--no-plots",
                     "--quiet", "--jobs", "1", "--state-source", "true"]) == 0
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == ""
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert list(runs) == ["s2_up"]  # no Table II sweep, no flat transfer
    assert not (out / "fig").exists()
    assert "not run (--only)" in (out / "report.md").read_text()


def one_line(capsys, main, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code not in (0, None)
    err = capsys.readouterr().err.strip().splitlines()
    text = err[-1] if err else str(exc.value.code)
    assert "Traceback" not in text
    return text


def test_rho_factor_must_exceed_one(tmp_path, capsys):
    msg = one_line(capsys, sim.main, ["--rho-factor", "0.5", "--only", "s2_up",
                                      "--out", str(tmp_path / "o")])
    assert "--rho-factor must be a number > 1" in msg and "0.5" in msg
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("main", [sim.main, compare.main])
def test_choice_options_suggest_the_closest(main, capsys, tmp_path):
    msg = one_line(capsys, main, ["--backend", "c_loop", "--out", str(tmp_path)])
    assert "did you mean 'c-loop'" in msg


def test_sim_scenario_hint(capsys, tmp_path):
    msg = one_line(capsys, sim.main, ["--only", "s7_damp_swng", "--out", str(tmp_path)])
    assert "did you mean 's7_damp_swing'" in msg


def test_sweep_on_workers_without_dask_is_one_line(monkeypatch, capsys, tmp_path):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name.split(".")[0] == "dask" else real(name, *a))
    with pytest.raises(SystemExit) as exc:
        sweep.main(["--config", "sweep_example", "--workers", "2", "--out", str(tmp_path)])
    assert "crane-hinf[sweep]" in str(exc.value.code) and "--workers 0" in str(exc.value.code)
    assert not (tmp_path / "results.csv").exists()  # nothing ran


def test_builtin_configs_resolve_from_any_folder(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    for name in ("sweep_cart_mass", "builtin:sweep_cart_mass", "sweep_cart_mass.toml"):
        assert sweep.load_sweep(name).source.endswith("sweep_cart_mass.toml")
    assert config.load("builtin:default").loop == config.load().loop
    with pytest.raises(config.ConfigError, match="did you mean 'sweep_example'"):
        config.resolve("builtin:sweep_exampel")


def test_python_m_crane_ctrl_lists_and_dispatches(capsys):
    assert crane_main.main([]) == 0
    text = capsys.readouterr().out
    for name in crane_main.COMMANDS:
        assert name in text
    assert crane_main.main(["sim", "--list"]) == 0
    assert "s1_right" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="did you mean 'sweep'"):
        crane_main.main(["swep"])


def test_non_utf8_config_is_one_line_error_in_sim_and_sweep(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_bytes(b"# caf\xe9\n[loop]\nduration = 1.0\n")
    with pytest.raises(SystemExit):
        sim.main(["--config", str(cfg), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not UTF-8 text (byte 0xe9 at offset 5)" in err[0], err
    with pytest.raises(SystemExit, match="not UTF-8 text"):
        sweep.main(["--config", str(cfg), "--workers", "0"])
