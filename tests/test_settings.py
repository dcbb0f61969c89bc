"""crane_ctrl.settings: one declaration per knob, no copies, no import cycles."""

import ast
import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from crane_ctrl import settings
from crane_ctrl.errors import ConfigError

PKG = Path(settings.__file__).parent
DEFAULT_TOML = PKG / "data" / "default.toml"


def _modules():
    return sorted(p for p in PKG.rglob("*.py"))


def _imports(path):
    """crane_ctrl modules imported at module level by ``path`` (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    pkg = ".".join(("crane_ctrl",) + path.relative_to(PKG).with_suffix("").parts[:-1])
    out = set()
    for node in tree.body:  # module level only: function-level imports are counted apart
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.rsplit(".", node.level - 1)[0] if node.level > 1 else pkg
                mod = f"{base}.{node.module}" if node.module else base
                names = [f"{mod}.{a.name}" for a in node.names] if not node.module else []
                out |= {mod, *names}
            elif node.module and node.module.split(".")[0] == "crane_ctrl":
                out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "crane_ctrl"}
    return out


def _graph():
    names = {}
    for p in _modules():
        parts = p.relative_to(PKG).with_suffix("").parts
        mod = ".".join(("crane_ctrl",) + (parts[:-1] if parts[-1] == "__init__" else parts))
        names[mod] = p
    return {m: {i for i in _imports(p) if i in names and i != m} for m, p in names.items()}


def test_no_import_cycle():
    graph = _graph()
    state = {}

    def visit(m, stack):
        state[m] = "open"
        for n in sorted(graph[m]):
            if state.get(n) == "open":
                cycle = stack[stack.index(n):] + [n]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n, stack + [n])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_the_cycle_finder_finds_a_cycle(tmp_path, monkeypatch):
    """The walker above on a two-module cycle (so the test can fail)."""
    (tmp_path / "a.py").write_text("from . import b\n")
    (tmp_path / "b.py").write_text("from .a import x\n")
    monkeypatch.setattr(__import__(__name__), "PKG", tmp_path)
    with pytest.raises(pytest.fail.Exception, match="import cycle"):
        test_no_import_cycle()


def test_runtime_never_imports_sympy_or_derive():
    for p in _modules():
        for node in ast.walk(ast.parse(p.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            for n in names:
                assert n.split(".")[0] not in ("sympy", "derive"), (p.name, n)


def test_choice_tuples_are_declared_once():
    """No module other than settings.py spells a choice tuple out (a copy would drift)."""
    tuples = [settings.BACKENDS, settings.STATE_SOURCES, settings.RICCATI_POLICIES,
              settings.FEEDFORWARD, settings.MASS_ESTIMATES]
    for p in _modules():
        if p.name == "settings.py":
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and node.elts and all(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
                values = tuple(e.value for e in node.elts)
                for t in tuples:
                    assert set(values) != set(t), f"{p.name}:{node.lineno} copies {t}"


def test_default_literals_are_declared_once():
    """Default tuning/loop numbers appear only in settings.py (as declarations)."""
    needles = [r"20\.0, 1\.0, 20\.0, 1\.0, 5\.0, 0\.5", r"DEFAULT_RHO\s*=\s*10", r"rho\s*=\s*10\.0",
               r"duration\", 6\.0", r"\"state\", \"true\""]
    for p in _modules():
        if p.name == "settings.py":
            continue
        text = p.read_text()
        for n in needles:
            assert not re.search(n, text), (p.name, n)


def test_default_toml_equals_the_declarations():
    """default.toml documents exactly the declared defaults (and nothing else)."""
    data = tomllib.loads(DEFAULT_TOML.read_text())
    flat = {}
    for key, value in data.items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    declared = {s.key: s.default for s in settings.SETTINGS if s.default is not None}
    assert set(flat) == set(declared)
    for key, value in flat.items():
        assert value == declared[key], key
    text = DEFAULT_TOML.read_text()
    for s in settings.SETTINGS:  # the optional matrices are documented as comments
        if s.default is None:
            assert re.search(rf"\b{s.name}\b", text), s.key


def test_dataclass_defaults_come_from_the_declarations():
    from crane_ctrl.cables import CableGeometry
    from crane_ctrl.hkf import FilterSettings
    from crane_ctrl.offsetfree import DisturbanceSettings

    lc = settings.LoopConfig()
    for s in settings.SETTINGS:
        if s.section == "loop":  # a list setting is a tuple in the frozen dataclass
            v = getattr(lc, s.name)
            assert (list(v) if isinstance(v, tuple) else v) == s.default, s.key
    t = settings.Tuning()
    np.testing.assert_array_equal(np.diag(t.Q), settings.default("tuning.Q_diag"))
    assert (t.r, t.rho) == (settings.default("tuning.r"), settings.default("tuning.rho"))
    # the library classes keep their own defaults: the declarations must agree with them
    fs, ds, geom = FilterSettings(), DisturbanceSettings(), CableGeometry()
    assert fs.theta_bar == settings.default("filter.theta_bar")
    assert fs.q_accel == settings.default("filter.q_accel")
    assert fs.substeps == settings.default("filter.substeps")
    np.testing.assert_allclose(np.diag(fs.P0), settings.default("filter.P0_diag"), rtol=1e-15)
    np.testing.assert_array_equal(fs.meas_noise_std, settings.default("noise.meas_std"))
    assert ds.q_d == (settings.default("disturbance.q_x"), settings.default("disturbance.q_y"))
    assert ds.P0_d == (settings.default("disturbance.P0_x"),
                       settings.default("disturbance.P0_y"))
    assert ds.q_x_rest == settings.default("disturbance.q_x_rest")
    for name in ("x_a", "y_a", "x_b", "y_b", "T_min", "T_max", "drum_radius", "I_a", "I_b"):
        assert getattr(geom, name) == settings.default(f"cables.{name}"), name
    from crane_ctrl.planner import PlannerLimits  # [planner]'s limits, under other names
    pl = PlannerLimits()
    assert pl.theta_max == settings.default("planner.theta_max")
    assert pl.tension_margin == settings.default("planner.t_max_margin")
    assert pl.torque_margin == settings.default("planner.torque_margin")


@pytest.mark.parametrize("key,value,needle", [
    ("loop.backend", "cc", "did you mean 'c'"),
    ("loop.state_source", "estimat", "did you mean 'estimate'"),
    ("tuning.rho", -1.0, "> 0"),
    ("loop.substeps", 0, "integer >= 1"),
    ("tuning.Q_diag", [1, 2], "6 finite numbers"),
    ("loop.warm_start", 1, "true or false"),
])
def test_check_value_names_key_and_expectation(key, value, needle):
    with pytest.raises(ConfigError, match=re.escape(key)) as err:
        settings.check_value(key, value, "here")
    assert needle in str(err.value) and str(err.value).startswith("here: ")


def test_unknown_key_suggests_the_closest():
    with pytest.raises(ConfigError, match="did you mean 'loop.backend'"):
        settings.check_value("loop.backnd", "fast")


def test_deprecated_backend_spelling_warns_and_maps():
    with pytest.warns(DeprecationWarning, match="'fast'"):
        assert settings.check_value("loop.backend", "python") == "fast"
    with pytest.warns(DeprecationWarning):
        assert settings.LoopConfig(backend="python").backend == "fast"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        settings.LoopConfig(backend="c-loop")  # no warning for a current name


def test_loop_config_rejects_with_a_hint():
    with pytest.raises(ValueError, match="backend must be one of .*did you mean 'c-loop'"):
        settings.LoopConfig(backend="c_loop")


def test_cli_options_from_the_declarations():
    import argparse

    ap = argparse.ArgumentParser()
    settings.add_cli_options(ap)
    settings.add_deprecated_option(ap, "--state", "loop.state_source")
    args = ap.parse_args(["--backend", "c-loop", "--state-source", "true", "--rho", "7"])
    assert settings.cli_overrides(args) == {"loop.backend": "c-loop",
                                            "loop.state_source": "true", "tuning.rho": 7.0}
    with pytest.warns(DeprecationWarning, match="--state-source"):
        args = ap.parse_args(["--state", "estimate"])
    assert settings.cli_overrides(args) == {"loop.state_source": "estimate"}
    for s in settings.SETTINGS:
        if s.cli:
            assert s.option in ap.format_help()


def test_backend_table_covers_every_backend_name():
    from crane_ctrl import backends

    assert set(backends.CONTROLLERS) | set(backends.WHOLE_LOOP) | {backends.AUTO} \
        == set(settings.BACKENDS)
    assert not set(backends.CONTROLLERS) & set(backends.WHOLE_LOOP)
    assert backends.AUTO not in set(backends.CONTROLLERS) | set(backends.WHOLE_LOOP)


def test_docs_config_md_is_rendered_from_the_declarations():
    path = PKG.parent / "docs" / "config.md"
    assert path.read_text() == settings.config_reference(), \
        "docs/config.md is stale: write settings.config_reference() into it"


#: The layers of docs/architecture.md, bottom first. A module may import its own layer
#: or a lower one (apps -> driver -> loop -> backends -> library -> settings -> model).
LAYERS = [
    {"errors"}, {"checks"}, {"model"}, {"hinf"}, {"settings"},
    {"hkf", "offsetfree", "plant", "refs", "cables", "baselines", "metrics", "scenarios",
     "cbuild", "compiled", "planner", "settling", "shaping", "interop", "outputs", "tension",
     "weighing"},
    {"controller", "fast", "cbackend", "backends"},
    {"loop"},
    {"experiment"},
    {"config", "sim", "sweep", "compare", "bench", "report", "__main__"},
]


def test_imports_point_down_the_layers():
    level = {f"crane_ctrl.{m}": i for i, layer in enumerate(LAYERS) for m in layer}
    graph = _graph()
    assert set(graph) - {"crane_ctrl"} == set(level), "a module missing from LAYERS"
    for mod, deps in graph.items():
        for dep in deps:
            if mod in level and dep in level:
                assert level[dep] <= level[mod], f"{mod} (layer {level[mod]}) imports " \
                                                 f"{dep} (layer {level[dep]})"
