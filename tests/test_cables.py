"""Cable layer: tensions, workspace, winch torques (crane_ctrl/cables.py).

Truths used: the 2x2 force balance rebuilt with numpy, closed-form symmetric
tensions, np.linalg.solve per grid point, finite differences of cable lengths,
and the power balance sum_i tau_i omega_i = u . v (massless drums).
"""

import numpy as np
import pytest

from crane_ctrl import cables
from crane_ctrl.cables import CableGeometry
from crane_ctrl.errors import WorkspaceError
from crane_ctrl.model import Params
from crane_ctrl.refs import Setpoint, flat_transfer

SEED = 20261213
P = Params()
G = CableGeometry()
W = (P.M + P.m) * P.g  # weight held at rest


def unit_vectors(x, y, geom):
    """Brute-force unit vectors cart -> motor (independent of cables.py)."""
    e1 = np.array([geom.x_a - x, geom.y_a - y])
    e2 = np.array([geom.x_b - x, geom.y_b - y])
    return e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2)


def test_tensions_reproduce_u_random_points():
    rng = np.random.default_rng(SEED)
    x = rng.uniform(-1.9, 1.9, 300)
    y = rng.uniform(-2.0, 2.9, 300)
    u = rng.normal(0.0, 20.0, (300, 2))
    T1, T2 = cables.tensions(x, y, u, G)
    for k in range(300):
        e1, e2 = unit_vectors(x[k], y[k], G)
        np.testing.assert_allclose(T1[k] * e1 + T2[k] * e2, u[k], rtol=1e-10, atol=1e-9)
        ref = np.linalg.solve(np.column_stack([e1, e2]), u[k])
        np.testing.assert_allclose([T1[k], T2[k]], ref, rtol=1e-9, atol=1e-9)
    # Scalar call agrees with the vectorised one.
    s = cables.tensions(x[0], y[0], u[0], G)
    assert isinstance(s[0], float)
    np.testing.assert_allclose(s, [T1[0], T2[0]], rtol=1e-14)


@pytest.mark.parametrize("y", [-1.0, 0.0, 1.0, 2.0, 2.5])
def test_symmetric_position_equal_tensions_closed_form(y):
    T1, T2 = cables.static_tensions(0.0, y, P, G)
    # 2 T sin(alpha) = W, sin(alpha) = (h - y) / L with L = hypot(2, h - y).
    L = np.hypot(2.0, 3.0 - y)
    expected = W * L / (2.0 * (3.0 - y))
    assert T1 == pytest.approx(T2, rel=1e-13)
    assert T1 == pytest.approx(expected, rel=1e-12)


def test_cable_lengths_eq1():
    L1, L2 = cables.cable_lengths(np.array([0.0, 1.0]), np.array([0.0, 2.0]), G)
    np.testing.assert_allclose(L1, [np.sqrt(4 + 9), np.sqrt(9 + 1)])
    np.testing.assert_allclose(L2, [np.sqrt(4 + 9), np.sqrt(1 + 1)])


def test_point_above_motor_line_refused_naming_point():
    ok, reason = cables.in_workspace(0.25, 3.5, P, G)
    assert not ok and "(0.25, 3.5)" in reason and "motor line" in reason
    with pytest.raises(WorkspaceError, match=r"setpoint.*\(0\.25, 3\.5\).*motor line"):
        cables.check_point(0.25, 3.5, P, G)


@pytest.mark.parametrize(
    "point, limit",
    [((0.0, 2.95), "T_max"),  # nearly horizontal cables: huge tensions
     ((2.5, 0.0), "T_min"),  # outside the motors: cable 1 would push
     ((-1.99, 2.0), "T_min")],  # under motor A: cable 2 goes slack
)
def test_point_outside_workspace_refused(point, limit):
    x, y = point
    with pytest.raises(WorkspaceError) as info:
        cables.check_point(x, y, P, G, what="goal")
    msg = str(info.value)
    assert f"({x:.6g}, {y:.6g})" in msg and "goal" in msg and limit in msg
    # Independent: the brute-force tensions really violate the named limit.
    e1, e2 = unit_vectors(x, y, G)
    T = np.linalg.solve(np.column_stack([e1, e2]), [0.0, W])
    assert T.max() > G.T_max if limit == "T_max" else T.min() < G.T_min


def test_aligned_cables_singular():
    # On the motor line between the motors: e1 = -e2.
    with pytest.raises(WorkspaceError, match=r"\(0.5, 3\).*aligned"):
        cables.tensions(0.5, 3.0, [0.0, W], G)
    # On a motor itself.
    with pytest.raises(WorkspaceError, match="on a motor"):
        cables.tensions(-2.0, 3.0, [0.0, W], G)


def test_default_workspace_covers_nominal_box():
    for x in np.linspace(-1.0, 1.0, 9):
        for y in np.linspace(0.0, 2.0, 9):
            ok, reason = cables.in_workspace(x, y, P, G)
            assert ok, reason


def brute_force_mask(params, geom, xs, ys):
    W_ = (params.M + params.m) * params.g
    mask = np.zeros((len(ys), len(xs)), dtype=bool)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            # Below the line through the motors (for non-vertical motor lines).
            y_line = geom.y_a + (geom.y_b - geom.y_a) * (x - geom.x_a) / (geom.x_b - geom.x_a)
            if not y < y_line:
                continue
            E = np.column_stack(unit_vectors(x, y, geom))
            if abs(np.linalg.det(E)) < 1e-9:
                continue
            T = np.linalg.solve(E, [0.0, W_])
            mask[j, i] = bool(np.all(T >= geom.T_min) and np.all(T <= geom.T_max))
    return mask


@pytest.mark.parametrize(
    "geom",
    [CableGeometry(),
     CableGeometry(x_a=-1.5, y_a=2.5, x_b=2.5, y_b=3.5, T_min=2.0, T_max=60.0)],
)
def test_workspace_grid_matches_brute_force(geom):
    xs = np.linspace(-2.7, 2.9, 83) + 1e-3 * np.pi
    ys = np.linspace(-1.3, 3.8, 71) + 1e-3 * np.e
    mask = cables.workspace_grid(P, geom, xs, ys)
    ref = brute_force_mask(P, geom, xs, ys)
    assert mask.shape == (ys.size, xs.size)
    assert 0.2 < ref.mean() < 0.9  # the grid straddles the boundary
    np.testing.assert_array_equal(mask, ref)
    # in_workspace agrees point by point on a sample.
    rng = np.random.default_rng(SEED)
    for _ in range(40):
        i, j = rng.integers(xs.size), rng.integers(ys.size)
        assert cables.in_workspace(xs[i], ys[j], P, geom)[0] == ref[j, i]


def test_tension_violations_lists_every_sample():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    T = np.array([[10.0, 10.0], [0.1, 10.0], [150.0, -3.0], [10.0, 100.0]])
    v = cables.tension_violations(t, T, G)
    assert [(d["t"], d["cable"], d["limit"]) for d in v] == [
        (0.1, 1, "slack"), (0.2, 1, "max"), (0.2, 2, "slack")]
    assert v[2]["tension"] == -3.0
    with pytest.raises(ValueError, match="T"):
        cables.tension_violations(t, T[:3], G)


def test_static_torque_is_radius_times_tension():
    x = np.array([0.3, 0.0, 1.2, 0.0, 0.0, 0.0])
    T = np.array(cables.static_tensions(0.3, 1.2, P, G))
    tau = cables.winch_torques(x, [0.0, 0.0], T, G)
    np.testing.assert_allclose(tau, G.drum_radius * T, rtol=1e-14)


def test_torque_sign_convention_winding_in_needs_more_torque():
    # Cart at rest, accelerating straight towards motor A: cable 1 winds in
    # with Lddot_1 = -k (Lddot_1 = r . a / L at zero velocity).
    x0, y0, k = 0.0, 1.0, 2.0
    e1, _ = unit_vectors(x0, y0, G)
    x = np.array([x0, 0.0, y0, 0.0, 0.0, 0.0])
    T = np.array([20.0, 20.0])
    tau = cables.winch_torques(x, k * e1, T, G)
    r = G.drum_radius
    assert tau[0] - r * T[0] == pytest.approx(G.I_a / r * k, rel=1e-12)
    assert tau[0] > r * T[0]  # positive torque winds the cable in


def synthetic_run(n=801):
    """Analytic cart path t -> (x, y) with velocities and accelerations."""
    t = np.linspace(0.0, 2.0, n)
    x = 0.5 * np.sin(1.3 * t)
    y = 1.0 + 0.4 * np.cos(0.9 * t)
    vx, vy = 0.65 * np.cos(1.3 * t), -0.36 * np.sin(0.9 * t)
    ax, ay = -0.845 * np.sin(1.3 * t), -0.324 * np.cos(0.9 * t)
    X = np.column_stack([x, vx, y, vy, np.zeros(n), np.zeros(n)])
    return t, X, np.column_stack([ax, ay])


def test_rates_and_accelerations_match_finite_differences():
    t, X, A = synthetic_run()
    L1, L2 = cables.cable_lengths(X[:, 0], X[:, 2], G)
    d1, d2 = cables.cable_rates(X, G)
    a1, a2 = cables.cable_accelerations(X, A, G)
    dt = t[1] - t[0]
    for L, d, a in ((L1, d1, a1), (L2, d2, a2)):
        fd1 = (L[2:] - L[:-2]) / (2 * dt)
        fd2 = (L[2:] - 2 * L[1:-1] + L[:-2]) / dt**2
        np.testing.assert_allclose(d[1:-1], fd1, atol=1e-5)
        np.testing.assert_allclose(a[1:-1], fd2, atol=1e-4)


def test_winch_series_power_balance_and_sign():
    t, X, A = synthetic_run()
    rng = np.random.default_rng(SEED)
    U = np.column_stack([rng.normal(0, 2, t.size), 20.0 + rng.normal(0, 2, t.size)])
    geom0 = CableGeometry(I_a=0.0, I_b=0.0)
    out = cables.winch_series(t, X, U, geom0)
    # Massless drums: motor power = power delivered to the cart, u . v.
    np.testing.assert_allclose(out["power"].sum(axis=1), U[:, 0] * X[:, 1] + U[:, 1] * X[:, 3],
                               rtol=1e-9, atol=1e-9)
    # omega > 0 exactly when the cable is winding in (L decreasing).
    L1 = out["L"][:, 0]
    winding_in = np.gradient(L1, t) < -1e-3
    assert winding_in.any() and np.all(out["omega"][winding_in, 0] > 0)
    # With drum inertia, finite-difference accelerations agree with the analytic ones.
    fd = cables.winch_series(t, X, U, G)
    a1, a2 = cables.cable_accelerations(X, A, G)
    np.testing.assert_allclose(fd["Lddot"][1:-1], np.column_stack([a1, a2])[1:-1], atol=2e-3)
    np.testing.assert_allclose(fd["peaks"]["tau_abs"], np.abs(fd["tau"]).max(axis=0))
    assert fd["peaks"]["T_min"].min() >= G.T_min and fd["violations"] == []


def test_winch_series_with_params_uses_model_accelerations():
    # At rest with the holding input: zero acceleration, tau = r T, zero power.
    t = np.linspace(0.0, 1.0, 11)
    X = np.tile([0.2, 0.0, 1.5, 0.0, 0.0, 0.0], (11, 1))
    U = np.tile([0.0, W], (11, 1))
    out = cables.winch_series(t, X, U, G, params=P)
    np.testing.assert_allclose(out["Lddot"], 0.0, atol=1e-12)
    np.testing.assert_allclose(out["tau"], G.drum_radius * out["T"], rtol=1e-12)
    np.testing.assert_allclose(out["power"], 0.0, atol=1e-12)


def test_check_trajectory():
    tr = flat_transfer((-0.8, 0.5), (0.8, 1.8), 3.0, P, cables=G)
    t = np.linspace(-0.5, 3.5, 81)
    info = cables.check_trajectory(tr, t, P, G)
    assert info["T"].shape == (81, 2) and G.T_min <= info["T_min_seen"] <= info["T_max_seen"]
    with pytest.raises(WorkspaceError, match=r"t = 0 s.*\(0, 2\.95\)"):
        cables.check_trajectory(Setpoint(0.0, 2.95, P), [0.0, 0.1], P, G)
    with pytest.raises(WorkspaceError, match="motor line"):
        cables.check_trajectory(Setpoint(0.0, 3.2, P), [0.0], P, G)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"T_min": 5.0, "T_max": 4.0}, "T_max"),
     ({"T_min": -1.0}, "T_min"),
     ({"drum_radius": 0.0}, "drum_radius"),
     ({"I_a": -0.1}, "I_a"),
     ({"I_b": float("inf")}, "I_b"),
     ({"x_a": float("nan")}, "x_a"),
     ({"y_b": "high"}, "y_b"),
     ({"x_b": -2.0}, "motors")],
)
def test_bad_geometry_raises_naming_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        CableGeometry(**kwargs)


def test_bad_inputs():
    with pytest.raises(ValueError, match="x_R"):
        cables.cable_lengths(float("nan"), 1.0, G)
    with pytest.raises(ValueError, match="u must have shape"):
        cables.tensions(0.0, 1.0, [1.0, 2.0, 3.0], G)
    with pytest.raises(ValueError, match="x must have shape"):
        cables.cable_rates(np.zeros(5), G)
    with pytest.raises(ValueError, match="geom"):
        cables.cable_lengths(0.0, 1.0, "default")
