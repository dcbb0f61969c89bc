"""Property-based tests (hypothesis): any input gives a valid result or a
documented exception, never another exception and never NaN in an output.

Covered: the config loader (``config.validate`` + ``overlay`` + ``build`` on any
TOML-like mapping, and ``config.load`` on any TOML text), ``Params``,
``solve_hinf_are``, both filters (``HInfKalmanFilter``, ``DisturbanceFilter``) and the
cable projection (``tension.TensionProjection.at_state``: feasible, idempotent, nearest).
Documented exceptions: ConfigError (config), InputError / ValueError (bad
arguments), RiccatiError (no valid Riccati solution), FilterError (the filter's
condition or a non-finite propagation).

Budget: the default profile is derandomised (the same examples on every run)
and small (these tests add a few seconds); ``CRANE_HYPOTHESIS=large`` runs
20 times as many random examples (e.g. ``CRANE_HYPOTHESIS=large pytest
tests/test_properties.py``).
"""

import math
import os
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from crane_ctrl import config
from crane_ctrl.errors import ConfigError, FilterError, InputError, RiccatiError
from crane_ctrl.hinf import HinfResult, solve_hinf_are
from crane_ctrl.hkf import FilterSettings, HInfKalmanFilter
from crane_ctrl.model import Params
from crane_ctrl.offsetfree import DisturbanceFilter
from crane_ctrl.settings import SCHEMA

LARGE = os.environ.get("CRANE_HYPOTHESIS", "") == "large"


def budget(n):
    """settings for n examples (20 n, random, under CRANE_HYPOTHESIS=large)."""
    return settings(max_examples=20 * n if LARGE else n, deadline=None, derandomize=not LARGE,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
                    database=None)


# any float, weighted towards the awkward ones
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e300, -1.0, 1.0, 0.5, 10.0]))
numbers = st.one_of(floats, st.integers(-10**20, 10**20))
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=8),
                    st.complex_numbers(max_magnitude=1e3), st.none())


# ------------------------------------------------------------------ config loader

toml_values = st.recursive(
    st.one_of(numbers, st.booleans(), st.text(max_size=8)),
    lambda inner: st.lists(inner, max_size=7), max_leaves=40)


def _value_for(kind):
    """Plausible-but-wrong values for a schema kind, mixed with arbitrary ones."""
    if isinstance(kind, tuple) and kind[0] == "mat":
        rows = kind[1]
        return st.one_of(toml_values, st.lists(st.lists(numbers, min_size=1, max_size=7),
                                               min_size=rows, max_size=rows))
    if isinstance(kind, tuple) and kind[0] == "vec":
        return st.one_of(toml_values, st.lists(numbers, min_size=kind[1], max_size=kind[1]))
    if isinstance(kind, tuple) and kind[0] == "choice":
        return st.one_of(st.sampled_from(kind[1]), toml_values)
    return toml_values


KEYS = [(sec, key, kind) for sec, keys in SCHEMA.items() for key, kind in keys.items()]


@st.composite
def toml_mappings(draw):
    data = {}
    for sec, key, kind in draw(st.lists(st.sampled_from(KEYS), max_size=6)):
        value = draw(_value_for(kind))
        if sec:
            data.setdefault(sec, {})[key] = value
        else:
            data[key] = value
    if draw(st.booleans()):  # unknown keys and sections, a section given as a value
        data[draw(st.text(min_size=1, max_size=6))] = draw(
            st.one_of(toml_values, st.dictionaries(st.text(max_size=5), toml_values,
                                                   max_size=2)))
    return data


def _build(data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # deprecated spellings
        merged = config.overlay(config.default_values(), config.validate(data, "h.toml"))
        return config.build(merged, "h.toml")


@budget(150)
@given(toml_mappings())
def test_config_any_mapping_gives_a_config_or_config_error(data):
    try:
        cfg = _build(data)
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("h.toml")
        return
    assert isinstance(cfg, config.SimConfig)
    assert all(math.isfinite(v) and v > 0 for v in cfg.params.vector())


@budget(60)
@given(st.text(max_size=200))
def test_config_load_any_text_gives_a_config_or_config_error(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cfg") / "any.toml"
    path.write_text(text, encoding="utf-8")
    try:
        cfg = config.load(path)
    except ConfigError as exc:
        assert "\n" not in str(exc).strip() or "invalid TOML" in str(exc)
        return
    assert isinstance(cfg, config.SimConfig)


# ------------------------------------------------------------------ Params

@budget(100)
@given(st.fixed_dictionaries({}, optional={k: scalars for k in ("M", "m", "L3", "g")}))
def test_params_valid_or_input_error(fields):
    try:
        p = Params(**fields)
    except InputError as exc:
        assert "\n" not in str(exc) and "Params." in str(exc)
        return
    v = p.vector()
    assert v.dtype == np.float64 and np.all(np.isfinite(v)) and np.all(v > 0)
    for k, given_value in fields.items():
        assert not isinstance(given_value, (bool, str, complex)) and given_value is not None
        assert getattr(p, k) == float(given_value)


# ------------------------------------------------------------------ solve_hinf_are

def _matrix(n, m, elements):
    return st.lists(st.lists(elements, min_size=m, max_size=m), min_size=n, max_size=n) \
        .map(np.array)


moderate = st.floats(-50, 50, allow_nan=False)


@st.composite
def riccati_problems(draw):
    n, m = draw(st.integers(1, 4)), draw(st.integers(1, 2))
    wild = draw(st.integers(0, 5)) == 0  # 1 in 6: arbitrary entries (NaN, inf, huge)
    el = floats if wild else moderate
    A = draw(_matrix(n, n, el))
    B = draw(_matrix(n, m, el))
    G = draw(_matrix(n, n, el))
    Q = G @ G.T if not wild else G
    if draw(st.booleans()):
        Q = Q + draw(st.sampled_from([1e-11, 1e-6])) * np.triu(np.ones((n, n)), 1)
    r = draw(st.one_of(st.floats(1e-3, 1e3), scalars))
    rho = draw(st.one_of(st.floats(1e-2, 1e200), scalars))
    return A, B, Q, r, rho


@budget(60)
@given(riccati_problems())
def test_solve_hinf_are_valid_result_or_documented_error(problem):
    A, B, Q, r, rho = problem
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            res = solve_hinf_are(A, B, Q, r=r, rho=rho)
        except RiccatiError as exc:
            assert "\n" not in str(exc)
            return
        except InputError as exc:
            assert "\n" not in str(exc)
            return
    assert isinstance(res, HinfResult)
    for arr in (res.P, res.K, res.closed_loop_eigs, res.riccati_eigs):
        assert np.all(np.isfinite(arr))
    assert np.array_equal(res.P, res.P.T)
    assert np.linalg.eigvalsh(res.P)[0] > 0


# ------------------------------------------------------------------ filters

X0 = np.array([0.1, 0.0, 1.0, 0.0, 0.05, 0.0])
vec3 = st.lists(st.one_of(st.floats(-2, 2), floats), min_size=3, max_size=3).map(np.array)
vec2 = st.lists(st.one_of(st.floats(-50, 50), floats), min_size=2, max_size=2).map(np.array)


@st.composite
def filter_runs(draw):
    theta = draw(st.one_of(st.sampled_from([0.0, 0.5, 5.0, 1e4]), floats))
    hold = draw(st.booleans())
    steps = draw(st.lists(st.tuples(vec3, vec2), min_size=1, max_size=6))
    return theta, hold, steps


@pytest.mark.parametrize("cls", [HInfKalmanFilter, DisturbanceFilter])
@budget(40)
@given(run=filter_runs())
def test_filters_finite_or_documented_error(cls, run):
    theta, hold, steps = run
    try:
        fs = FilterSettings(theta_bar=theta)
    except InputError:
        assert not (math.isfinite(theta) and theta >= 0)
        return
    f = cls(Params(), X0, settings=fs, on_failure="hold" if hold else "raise")
    for k, (y, u) in enumerate(steps):
        try:
            x = f.update(y, k)
        except (InputError, FilterError) as exc:
            assert "\n" not in str(exc)
            return
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(f.P))
        try:
            f.predict(u)
        except (InputError, FilterError) as exc:
            assert "\n" not in str(exc)
            return
        P = np.asarray(f.P)
        assert np.all(np.isfinite(f.x_hat)) and np.all(np.isfinite(P))
        assert np.array_equal(P, P.T)


# -- the cable projection (crane_ctrl.tension) -----------------------------------------
_CART = st.tuples(st.floats(-1.8, 1.8), st.floats(-3.0, 3.0), st.floats(-0.5, 2.8),
                  st.floats(-3.0, 3.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0))
_FORCE = st.tuples(st.floats(-300.0, 300.0), st.floats(-300.0, 300.0))


@budget(60)
@given(_CART, _FORCE, st.booleans())
def test_the_projection_is_feasible_idempotent_and_no_point_is_closer(x, u, torque_limit):
    """For any state below the motor line and any input: the projected input meets the
    limits (tensions from cables.tensions, torques from cables.winch_torques with the
    model's cart acceleration), projecting it again changes nothing, and no feasible
    input on a grid around it is closer to u (the projection is the nearest point)."""
    from crane_ctrl import model
    from crane_ctrl.cables import CableGeometry, tensions, winch_torques
    from crane_ctrl.tension import TORQUE_INFEASIBLE, TensionProjection

    geom, p = CableGeometry(), Params().vector()
    proj = TensionProjection(geom, margin=0.5, torque_limit=torque_limit)
    x, u = np.array(x), np.array(u)
    v, what = proj.at_state(x, u, p)
    tmax = geom.drum_radius * proj.hi

    def slack(w):  # >= 0 where w meets every limit (scaled to N and N m)
        T = np.array(tensions(x[0], x[2], w, geom), dtype=float)
        s = min(T.min() - proj.lo, proj.hi - T.max())
        if torque_limit:
            tau = winch_torques(x, model.xdot(x, w, p)[[1, 3]], T, geom)
            s = min(s, (tmax - np.abs(tau).max()) / geom.drum_radius)
        return s

    if what & TORQUE_INFEASIBLE:
        return  # no feasible input: the tension projection (the other tests check it)
    assert slack(v) >= -1e-7
    v2, what2 = proj.at_state(x, v, p)
    assert what2 == 0 or np.allclose(v2, v, atol=1e-7, rtol=0)
    d = np.linalg.norm(v - u)
    for w in v + d * np.array([[c, s] for c, s in zip(np.cos(np.linspace(0, 6.2, 24)),
                                                      np.sin(np.linspace(0, 6.2, 24)))]) * 0.5:
        if slack(w) > 1e-9:  # a strictly feasible point half-way out from v
            assert np.linalg.norm(w - u) >= d - 1e-7
