"""References (crane_ctrl/refs.py): rest-to-rest polynomial, flat transfer, feedforward.

Truths used: the Hermite conditions solved as a linear system in the test,
finite differences of at() against the nonlinear model xdot, the payload
geometry, and open-loop simulation of the plant with the generated RK4 step.
"""

import numpy as np
import pytest

from crane_ctrl import model, refs
from crane_ctrl.cables import CableGeometry
from crane_ctrl.errors import WorkspaceError
from crane_ctrl.model import Params

SEED = 7
P = Params()
G = CableGeometry()
START, END = (-0.5, 1.0), (0.5, 1.5)
TS, NSUB = 0.01, 10  # sample time and RK4 substeps per sample

# Bounds for the open-loop feedforward test (nominal model, 2 s transfer of
# 1.1 m, then 2 s at rest): measured max |x - x_d| ~ 5e-6, swing ~ 1e-7 rad.
FF_TRACK_BOUND = 1e-4  # max |x - x_d| over every state component
FF_SWING_BOUND = 1e-5  # max |theta| after arrival (rad)


def hermite_coefficients():
    """Degree-9 s with s(0)=0, s(1)=1 and derivatives 1..4 zero at both ends."""
    A, b = [], []
    for tau, val in ((0.0, 0.0), (1.0, 1.0)):
        for k in range(5):
            row = [0.0] * 10
            for n in range(k, 10):
                c = np.prod(np.arange(n - k + 1, n + 1)) if k else 1.0
                row[n] = c * tau ** (n - k)  # 0.0 ** 0 == 1
            A.append(row)
            b.append(val if k == 0 else 0.0)
    return np.linalg.solve(np.array(A), np.array(b))


def test_rest_to_rest_polynomial_boundary_conditions():
    c = np.polynomial.Polynomial(hermite_coefficients())
    rng = np.random.default_rng(SEED)
    tau = np.concatenate([rng.uniform(0, 1, 50), [1e-9, 1 - 1e-9]])
    S = refs.rest_to_rest(tau)
    for k in range(5):
        np.testing.assert_allclose(S[k], c.deriv(k)(tau) if k else c(tau), atol=1e-9)
    # Derivatives 1..4 vanish at the ends (the independent polynomial, evaluated there).
    for k in range(1, 5):
        assert abs(c.deriv(k)(0.0)) < 1e-9 and abs(c.deriv(k)(1.0)) < 1e-9
    # ... and ours goes to 0 approaching the ends from inside, like eps^(5 - k)
    # (126 * 5! / (5 - k)! * eps^(5 - k) <= 15120 eps^(5 - k)): continuous up to order 4.
    eps = 1e-4
    S = np.abs(refs.rest_to_rest([eps, 1 - eps]))
    for k in range(1, 5):
        assert np.all(S[k] < 2e4 * eps ** (5 - k)), (k, S[k])
    np.testing.assert_allclose(refs.rest_to_rest([-1.0, 0.0, 1.0, 2.0])[0], [0, 0, 1, 1])


def test_payload_jet_derivatives_consistent_and_rest_at_ends():
    tr = refs.flat_transfer(START, END, 2.0, P, t0=0.5)
    h = 1e-5
    for t in (0.7, 1.3, 2.2):
        Y = tr.payload_jet(t)
        fd = (tr.payload_jet(t + h) - tr.payload_jet(t - h)) / (2 * h)
        np.testing.assert_allclose(fd[:, :4], Y[:, 1:], rtol=1e-5, atol=1e-5)
    for t, cart in ((0.5, START), (2.5, END), (-1.0, START), (9.0, END)):
        Y = tr.payload_jet(t)
        np.testing.assert_allclose(Y[:, 0], [cart[0], cart[1] - P.L3], atol=1e-12)
        np.testing.assert_allclose(Y[:, 1:], 0.0, atol=1e-12)
        x, u = tr.at(t)
        np.testing.assert_allclose(x, [cart[0], 0, cart[1], 0, 0, 0], atol=1e-12)
        np.testing.assert_allclose(u, [0.0, (P.M + P.m) * P.g], atol=1e-10)


@pytest.mark.parametrize("params", [Params(), Params(M=2.0, m=0.5, L3=0.8, g=9.81)])
def test_flat_reference_satisfies_nonlinear_model(params):
    tr = refs.flat_transfer((0.3, 0.8), (-0.6, 1.7), 1.8, params, t0=0.2)
    rng = np.random.default_rng(SEED)
    h = 1e-5
    for t in rng.uniform(0.25, 1.95, 12):
        x, u = tr.at(t)
        # Payload geometry: the flat output is the payload position.
        Y = tr.payload_jet(t)
        np.testing.assert_allclose(
            [x[0] + params.L3 * np.sin(x[4]), x[2] - params.L3 * np.cos(x[4])], Y[:, 0],
            atol=1e-12)
        dxdt = (tr.at(t + h)[0] - tr.at(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(model.xdot(x, u, params), dxdt, rtol=1e-6, atol=1e-6)
    # The vectorised sample() agrees with at().
    t = np.array([0.4, 1.1])
    X, U = tr.sample(t)
    for k in range(2):
        np.testing.assert_allclose(X[k], tr.at(t[k])[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(U[k], tr.at(t[k])[1], rtol=1e-12, atol=1e-12)


def open_loop(ref, t_final, *, vectorised=False):
    """Plant under u_d(t) alone: generated RK4, NSUB substeps per TS, u_d at each
    substep midpoint. Returns sample times (N,) and states (N, 6)."""
    rk4 = model.function("rk4_step")
    h = TS / NSUB
    n = int(round(t_final / TS))
    t_mid = (np.arange(n * NSUB) + 0.5) * h
    if vectorised:
        U = ref.sample(t_mid)[1]
    else:
        U = np.array([ref.at(t)[1] for t in t_mid])
    x = ref.at(0.0)[0]
    p = P.vector()
    X = [x]
    for k in range(n):
        for j in range(NSUB):
            x = np.asarray(rk4(x, U[k * NSUB + j], p, h)).ravel()
        X.append(x)
    return np.arange(n + 1) * TS, np.array(X)


@pytest.fixture(scope="module")
def runs():
    flat = refs.flat_transfer(START, END, 2.0, P, t0=0.5, cables=G)
    naive = refs.CartPolynomialTransfer(START, END, 2.0, P, t0=0.5)
    t, Xf = open_loop(flat, 4.5, vectorised=True)
    _, Xn = open_loop(naive, 4.5)
    return {"t": t, "flat": flat, "naive": naive, "Xf": Xf, "Xn": Xn}


def test_feedforward_alone_tracks_the_flat_transfer(runs):
    t, flat, Xf = runs["t"], runs["flat"], runs["Xf"]
    Xd = flat.sample(t)[0]
    err = np.abs(Xf - Xd).max()
    after = t >= flat.t_end
    swing = np.abs(Xf[after, 4]).max()
    assert err < FF_TRACK_BOUND, f"max |x - x_d| = {err:.3g}"
    assert swing < FF_SWING_BOUND, f"residual swing {swing:.3g} rad"
    np.testing.assert_allclose(Xf[-1, [0, 2]], END, atol=FF_TRACK_BOUND)
    # The transfer really moves and really swings the payload mid-way.
    assert np.abs(Xf[:, 4]).max() > 0.05


def test_naive_cart_polynomial_transfer_swings_more(runs):
    """Comparison: the NAIVE transfer (cart-position polynomial, theta_d = 0,
    u_d = (M + m) a + gravity) open loop leaves the payload swinging."""
    t, flat, Xf, Xn = runs["t"], runs["flat"], runs["Xf"], runs["Xn"]
    after = t >= flat.t_end
    swing_flat = np.abs(Xf[after, 4]).max()
    swing_naive = np.abs(Xn[after, 4]).max()
    assert swing_naive > 0.1  # measured ~0.43 rad
    assert swing_naive > 1e3 * max(swing_flat, 1e-9)
    # Residual energy of the swing in the naive run: thetadot keeps oscillating.
    assert np.abs(Xn[after, 5]).max() > 0.1


def test_setpoint():
    sp = refs.Setpoint(0.4, 1.2, P)
    x, u = sp.at(3.0)
    np.testing.assert_array_equal(x, [0.4, 0, 1.2, 0, 0, 0])
    np.testing.assert_allclose(u, [0.0, 20.0])
    np.testing.assert_allclose(model.xdot(x, u, P), 0.0, atol=1e-12)  # equilibrium
    with pytest.raises(ValueError, match="setpoint"):
        refs.Setpoint(float("nan"), 1.0, P)


def test_too_short_T_refused_for_u_max():
    with pytest.raises(ValueError, match=r"T = 1 s.*\|u_2\| <= u_max = 25") as info:
        refs.flat_transfer(START, END, 1.0, P, u_max=25.0)
    min_T = info.value.min_T
    assert min_T is not None and min_T > 1.0
    # Independent check of the claim: at 1 s some |u_i| really exceeds 25 N,
    # at the suggested T none does, and a little below it one does again.
    grid = np.linspace(0, 1, 801)

    def peak(T):
        tr = refs.FlatTransfer(START, END, T, P)
        return max(np.abs(tr.at(T * s)[1]).max() for s in grid)

    assert peak(1.0) > 25.0 and peak(min_T) <= 25.0 and peak(0.99 * min_T) > 25.0
    refs.flat_transfer(START, END, min_T, P, u_max=25.0)  # accepted


def test_too_short_T_refused_for_cable_tension():
    with pytest.raises(ValueError, match=r"T = 0\.9 s.*cable \d tension .*T_(max|min)"):
        refs.flat_transfer((-1.0, 2.0), (1.0, 2.2), 0.9, P, cables=G)
    # Generous T: accepted, and every tension along it is within limits.
    tr = refs.flat_transfer((-1.0, 2.0), (1.0, 2.2), 4.0, P, cables=G)
    from crane_ctrl.cables import tensions
    X, U = tr.sample(np.linspace(0, 4.0, 401))
    T1, T2 = tensions(X[:, 0], X[:, 2], U, G)
    assert min(T1.min(), T2.min()) >= G.T_min and max(T1.max(), T2.max()) <= G.T_max


def test_transfer_endpoints_outside_workspace_refused():
    with pytest.raises(WorkspaceError, match=r"transfer end.*\(0, 3\.2\)"):
        refs.flat_transfer((0.0, 1.0), (0.0, 3.2), 3.0, P, cables=G)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"T": 0.0}, "T must be"), ({"T": float("nan")}, "T must be"),
     ({"start": (0.0, float("inf"))}, "start"), ({"end": (1.0,)}, "end"),
     ({"params": [1, 1, 0.5, 10]}, "params"), ({"u_max": -1.0}, "u_max")],
)
def test_bad_transfer_arguments(kwargs, match):
    args = {"start": START, "end": END, "T": 2.0, "params": P}
    args.update(kwargs)
    u_max = args.pop("u_max", None)
    with pytest.raises(ValueError, match=match):
        refs.flat_transfer(args["start"], args["end"], args["T"], args["params"], u_max=u_max)


def _payload_y_acceleration(tr, T, n=4001):
    """The payload's vertical acceleration along a transfer, by central differences of
    its height y_R - L3 cos(theta) from x_d (not from the flat output's jets)."""
    t = np.linspace(0.0, T, n)
    X = np.array([tr.at(s)[0] for s in t])
    y = X[:, 2] - P.L3 * np.cos(X[:, 4])
    h = t[1] - t[0]
    return (y[2:] - 2 * y[1:-1] + y[:-2]) / h**2


def test_too_short_T_refused_where_the_payload_would_fall_faster_than_g():
    """A fast descent: the link would have to push (payload acceleration below -g); the
    suggested T is feasible by an independent finite-difference check, a little less
    is not."""
    start, end = (0.0, 2.0), (0.0, 0.8)
    with pytest.raises(ValueError, match=r"T = 0\.5 s.*violates link tension") as info:
        refs.flat_transfer(start, end, 0.5, P)
    min_T = info.value.min_T
    assert _payload_y_acceleration(refs.FlatTransfer(start, end, 0.5, P), 0.5).min() < -P.g
    assert _payload_y_acceleration(refs.FlatTransfer(start, end, min_T, P), min_T).min() > -P.g
    slower = 0.99 * min_T
    assert _payload_y_acceleration(refs.FlatTransfer(start, end, slower, P), slower).min() < -P.g
    refs.flat_transfer(start, end, min_T, P)  # accepted


def test_too_short_T_refused_above_T_max():
    """A lower T_max (20 N): the transfer's peak tension, recomputed with
    cables.tensions on a finer grid, is above it at 1 s and within it at the
    suggested T."""
    from crane_ctrl.cables import tensions

    geom = CableGeometry(T_max=20.0)
    with pytest.raises(ValueError, match=r"T = 1 s.*cable 2 tension <= T_max = 20 N") as info:
        refs.flat_transfer(START, END, 1.0, P, cables=geom)
    min_T = info.value.min_T

    def peak(T):
        X, U = refs.FlatTransfer(START, END, T, P).sample(np.linspace(0.0, T, 4001))
        return max(np.max(Ti) for Ti in tensions(X[:, 0], X[:, 2], U, geom))

    assert peak(1.0) > 20.0 and peak(min_T) <= 20.0 + 1e-9 and peak(0.99 * min_T) > 20.0
