"""The generated model against independent truths: energy, finite differences, statics."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crane_ctrl import model
from crane_ctrl.errors import GeneratedModelError
from crane_ctrl.model import Params
from tests.conftest import random_params, random_states


def integrate(x0, u, params, T):
    sol = solve_ivp(lambda t, x: model.xdot(x, u, params), (0, T), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13, dense_output=True)
    assert sol.success
    return sol


def test_energy_conserved_unforced(params):
    """u = 0, gravity on: cart and payload fall freely; K + P stays constant."""
    x0 = np.array([0.1, 0.3, 1.0, -0.2, 0.6, 1.5])
    sol = integrate(x0, np.zeros(2), params, 5.0)
    E = np.array([model.energy(x, params) for x in sol.sol(np.linspace(0, 5, 201)).T])
    scale = max(abs(E[0]), max(abs(model.energy(x * [0, 1, 0, 1, 0, 1], params)) for x in
                               sol.sol(np.linspace(0, 5, 21)).T))  # kinetic scale
    assert np.abs(E - E[0]).max() / scale < 1e-8


def test_energy_conserved_with_constant_holding_force(params):
    """A constant force u is the gradient of -u.q: E - u.q is conserved. With the
    holding force the cart stays up and the payload swings (a non-trivial run)."""
    u = np.array([0.0, (params.M + params.m) * params.g])
    x0 = np.array([0.0, 0.0, 1.0, 0.0, 0.9, 0.0])
    sol = integrate(x0, u, params, 5.0)
    X = sol.sol(np.linspace(0, 5, 201)).T
    H = np.array([model.energy(x, params) - u @ x[[0, 2]] for x in X])
    assert np.abs(X[:, 4]).max() > 0.8  # it really swings
    assert np.abs(H - H[0]).max() / abs(H[0]) < 1e-8


def test_jacobians_match_central_differences(rng):
    for x in random_states(rng, 60):
        p = random_params(rng)
        u = rng.uniform(-20, 40, 2)
        A, B = model.linearize(x, u, p)
        h = 1e-6
        A_fd = np.column_stack([(model.xdot(x + h * e, u, p) - model.xdot(x - h * e, u, p))
                                / (2 * h) for e in np.eye(6)])
        B_fd = np.column_stack([(model.xdot(x, u + h * e, p) - model.xdot(x, u - h * e, p))
                                / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6 * max(1, np.abs(A).max()))
        np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-9)


def test_holding_input_at_rest(rng):
    """At rest with theta = 0 the input that cancels every acceleration is
    [0, (M + m) g]: solved here from f and g, not taken from the code."""
    for _ in range(10):
        p = random_params(rng)
        x = np.array([rng.uniform(-1, 1), 0, rng.uniform(0, 2), 0, 0, 0])
        f, g = model.drift(x, p), model.input_matrix(x, p)
        u, *_ = np.linalg.lstsq(g[[1, 3, 5]], -f[[1, 3, 5]], rcond=None)
        np.testing.assert_allclose(u, [0, (p.M + p.m) * p.g], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(model.xdot(x, u, p), 0, atol=1e-12)
        np.testing.assert_allclose(model.holding_input(x, p), u, rtol=1e-12, atol=1e-12)


def test_mass_matrix_is_kinetic_energy_hessian(rng):
    for x in random_states(rng, 10):
        p = random_params(rng)
        Mq = model.mass_matrix(x, p)
        qd = x[[1, 3, 5]]
        K = model.energy(x, p) - model.energy(x * [1, 0, 1, 0, 1, 0], p)
        assert K == pytest.approx(0.5 * qd @ Mq @ qd, rel=1e-12)
        assert np.linalg.eigvalsh(Mq).min() > 0


@pytest.mark.parametrize("field,value", [("M", 0.0), ("m", -1.0), ("L3", float("nan")),
                                         ("g", float("inf")), ("M", "heavy")])
def test_params_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=f"Params.{field}"):
        Params(**{field: value})


def test_numpy_scalars_show_as_numbers_in_error_lines():
    """NumPy 2 writes repr(np.float64(-1.0)) as 'np.float64(-1.0)'; the messages give
    the number."""
    from crane_ctrl.settings import LoopConfig, Tuning

    for make, text in ((lambda: Params(M=np.float64(-1.0)), "got -1.0"),
                       (lambda: Tuning(rho=np.float32(-2.0)), "got -2.0"),
                       (lambda: LoopConfig(Ts=np.float64(-0.01)), "got -0.01")):
        with pytest.raises(ValueError) as exc:
            make()
        assert str(exc.value).endswith(text) and "np." not in str(exc.value)


@pytest.mark.parametrize("bad,match", [(np.zeros(5), r"x must have shape \(6,\)"),
                                       ([0, 0, np.nan, 0, 0, 0], "x must be finite")])
def test_xdot_rejects_bad_state(bad, match, params):
    with pytest.raises(ValueError, match=match):
        model.xdot(bad, [0, 20], params)


def test_xdot_rows_is_xdot_row_by_row(rng):
    p = random_params(rng)
    X = random_states(rng, 50)
    U = rng.normal(0, 10, (50, 2))
    expected = np.array([model.xdot(x, u, p) for x, u in zip(X, U)])
    np.testing.assert_array_equal(model.xdot_rows(X, U, p), expected)  # bitwise
    assert model.xdot_rows(X[:0], U[:0], p).shape == (0, 6)
    with pytest.raises(ValueError, match=r"X must have shape \(N, 6\) and U \(N, 2\)"):
        model.xdot_rows(X, U[:-1], p)
    X[3, 2] = np.nan
    with pytest.raises(ValueError, match="X must be finite"):
        model.xdot_rows(X, U, p)


def test_runtime_does_not_import_sympy():
    code = ("import sys, crane_ctrl.model as m, crane_ctrl.loop, crane_ctrl.hinf; "
            "m.linearize([0]*6, [0, 20], m.Params()); print('sympy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_incompatible_casadi_is_one_clear_line(monkeypatch):
    def broken_load(path):
        raise RuntimeError("deserialization failed: version mismatch")

    model.function.cache_clear()
    monkeypatch.setattr(model.ca.Function, "load", staticmethod(broken_load))
    try:
        with pytest.raises(GeneratedModelError) as err:
            model.function("xdot")
        msg = str(err.value)
        assert "\n" not in msg
        assert f"installed casadi {model.ca.__version__}" in msg
        assert "generated with casadi " + model.manifest()["versions"]["casadi"] in msg
    finally:
        model.function.cache_clear()


# -- verified generated files ---------------------------------------------------

@pytest.fixture
def generated_copy(tmp_path):
    import shutil
    copy = tmp_path / "generated"
    shutil.copytree(model.generated_dir(), copy, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def _flip_byte(path, offset):
    data = bytearray(path.read_bytes())
    data[offset % len(data)] ^= 0x01
    path.write_bytes(bytes(data))


def test_committed_generated_verifies():
    assert model.verify_generated(model.generated_dir())["files"]


def test_one_byte_anywhere_in_generated_is_refused(generated_copy, rng):
    """Every listed file, one flipped byte at a random offset: one clear line each."""
    import json
    names = sorted(json.loads((generated_copy / "MANIFEST.json").read_text())["files"])
    for name in names:
        path = generated_copy / name
        original = path.read_bytes()
        _flip_byte(path, int(rng.integers(0, len(original))))
        with pytest.raises(GeneratedModelError) as err:
            model.verify_generated(generated_copy)
        msg = str(err.value)
        assert "\n" not in msg and name.split("/")[-1] in msg and "make derive" in msg
        path.write_bytes(original)
    model.verify_generated(generated_copy)  # restored: accepted again


@pytest.mark.parametrize("damage", ["missing", "not json", "no files key", "not utf-8"])
def test_missing_or_corrupt_manifest_is_one_line(generated_copy, damage):
    man = generated_copy / "MANIFEST.json"
    if damage == "missing":
        man.unlink()
    elif damage == "not json":
        man.write_text('{"files": ')
    elif damage == "no files key":
        man.write_text("{}")
    else:
        man.write_bytes(b"\xff\xfe{}")
    with pytest.raises(GeneratedModelError) as err:
        model.verify_generated(generated_copy)
    assert "\n" not in str(err.value) and "MANIFEST.json" in str(err.value)


def test_a_file_copied_over_another_is_refused(generated_copy):
    import shutil
    shutil.copy(generated_copy / "casadi" / "f.casadi", generated_copy / "casadi" / "xdot.casadi")
    with pytest.raises(GeneratedModelError, match="xdot.casadi differs from MANIFEST.json"):
        model.verify_generated(generated_copy)


def test_another_casadi_version_is_refused(generated_copy, monkeypatch):
    monkeypatch.setattr(model.ca, "__version__", "0.0.1")
    with pytest.raises(GeneratedModelError, match=r"install casadi==3\.8\.2"):
        model.verify_generated(generated_copy)


def test_function_signature_is_checked_against_the_manifest(monkeypatch):
    """A loadable Function of the wrong signature (f where xdot is expected) is refused
    even if its bytes were accepted."""
    real_load = model.ca.Function.load
    monkeypatch.setattr(model.ca.Function, "load",
                        staticmethod(lambda path: real_load(path.replace("xdot", "f"))))
    model.function.cache_clear()
    try:
        with pytest.raises(GeneratedModelError, match="has signature"):
            model.function("xdot")
    finally:
        model.function.cache_clear()


def test_no_fallback_to_another_tree():
    """In a source checkout the model comes from that checkout's generated/ only."""
    from pathlib import Path
    root = Path(model.__file__).resolve().parent.parent
    assert model.generated_dir() == root / "generated"


@pytest.mark.parametrize("p", [[1.0, 1.0, 0.0, 10.0], [0.0, 1.0, 0.5, 10.0],
                               [-1.0, 1.0, 0.5, 10.0], [1.0, 1.0, 0.5, -10.0]])
def test_raw_parameter_vector_is_validated_like_params(p):
    for call in (lambda: model.xdot(np.zeros(6), [0, 20], p),
                 lambda: model.linearize(np.zeros(6), [0, 20], p)):
        with pytest.raises(ValueError, match=r"params = \[M, m, L3, g\] must all be positive"):
            call()
