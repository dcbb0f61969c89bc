"""Tests for crane_ctrl.hkf: the H-infinity Kalman filter of Eqs 70-71.

Reference implementations here are written independently of the module: the
EKF uses the textbook gain ``K = P C'(C P C' + R)^-1`` with the Joseph update,
its own RK4 on ``model.xdot`` and ``scipy.linalg.expm``; the H-infinity
reference evaluates Eq 70 literally with explicit matrix inverses.
"""

import pickle

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sl

from crane_ctrl import model
from crane_ctrl.errors import FilterError
from crane_ctrl.hkf import (
    C_MEAS,
    FilterSettings,
    HInfKalmanFilter,
    estimation_rmse,
    measure,
    measure_arguments,
    measure_unchecked,
)

SEED = 20260513
PARAMS = model.Params()
TS = 0.01
SUBSTEPS = 4
C_REF = np.array([[1.0, 0, 0, 0, 0, 0], [0, 0, 1.0, 0, 0, 0], [0, 0, 0, 0, 1.0, 0]])


# -- independent helpers ------------------------------------------------------------

def input_at(k):
    """Holding input [0, (M+m) g] plus small sinusoids: the cart moves and the load swings."""
    t = k * TS
    return np.array([0.5 * np.sin(2.0 * t), (PARAMS.M + PARAMS.m) * PARAMS.g + 0.5 * np.cos(3 * t)])


def simulate_plant(x0, N):
    """True plant: N samples of SUBSTEPS rk4_step substeps under input_at (open loop).

    Returns X (N, 6): X[k] is the state at t = k Ts (before u(k) is applied).
    """
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", 4)
    xn = x
    for _ in range(SUBSTEPS):
        xn = model.function("rk4_step")(xn, u, p, TS / SUBSTEPS)
    step = ca.Function("plant_step", [x, u, p], [xn])
    U = np.array([input_at(k) for k in range(N - 1)]).T
    traj = step.mapaccum(N - 1)(x0, U, np.tile(PARAMS.vector()[:, None], (1, N - 1)))
    return np.vstack([np.asarray(x0, float)[None, :], np.asarray(traj).T])


def rk4_xdot(x, u, h, n):
    """Classical RK4 on model.xdot, n substeps of h (independent of the generated rk4_step)."""
    for _ in range(n):
        k1 = model.xdot(x, u, PARAMS)
        k2 = model.xdot(x + 0.5 * h * k1, u, PARAMS)
        k3 = model.xdot(x + 0.5 * h * k2, u, PARAMS)
        k4 = model.xdot(x + h * k3, u, PARAMS)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def white_accel_Q(q, Ts):
    """Process covariance of three double integrators driven by white acceleration of
    intensity q, by Van Loan's method (expm of [[-A, G G'], [0, A']] Ts) -- an independent
    truth for the closed form the module uses."""
    A = np.kron(np.eye(3), np.array([[0.0, 1.0], [0.0, 0.0]]))
    G = np.kron(np.eye(3), np.array([[0.0], [1.0]]))
    n = 6
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = q * G @ G.T
    M[n:, n:] = A.T
    E = sl.expm(M * Ts)
    Phi = E[n:, n:].T
    return Phi @ E[:n, n:]


def A_d(x, u):
    A, _ = model.linearize(x, u, PARAMS)
    return sl.expm(A * TS)


def noisy_measurements(X, std, seed):
    rng = np.random.default_rng(seed)
    return np.array([measure(x, rng, std) for x in X])


# -- theta_bar = 0 is the EKF ---------------------------------------------------------

def test_theta_zero_is_exactly_the_ekf():
    """Along a 300-step trajectory with a wrong initial estimate, the filter with
    theta_bar = 0 matches a textbook EKF (Joseph form) to ~1e-10."""
    N = 300
    X = simulate_plant(np.array([0.1, 0.0, -0.05, 0.0, 0.08, 0.0]), N)
    std = np.array([1e-3, 2e-3, 1.5e-3])
    Y = noisy_measurements(X, std, SEED)
    Q = np.diag([1e-6, 1e-3, 2e-6, 2e-3, 1e-6, 5e-4])
    R = np.diag(std**2)
    P0 = np.diag([0.01, 0.1, 0.02, 0.1, 0.01, 0.2])
    x0 = np.zeros(6)
    f = HInfKalmanFilter(PARAMS, x0, FilterSettings(theta_bar=0.0, Qf=Q, Rf=R, P0=P0,
                                                    meas_noise_std=std, substeps=SUBSTEPS),
                         Ts=TS)
    xr, Pr = x0.copy(), P0.copy()
    worst_x = worst_P = 0.0
    for k in range(N):
        # reference measurement update (standard gain, Joseph form)
        S = C_REF @ Pr @ C_REF.T + R
        K = Pr @ C_REF.T @ np.linalg.inv(S)
        xr = xr + K @ (Y[k] - C_REF @ xr)
        IKC = np.eye(6) - K @ C_REF
        Pr = IKC @ Pr @ IKC.T + K @ R @ K.T
        xh = f.update(Y[k], k)
        worst_x = max(worst_x, np.max(np.abs(xh - xr)) / (1 + np.max(np.abs(xr))))
        worst_P = max(worst_P, np.linalg.norm(f.P - Pr) / np.linalg.norm(Pr))
        u = input_at(k)
        Ad = A_d(xr, u)
        xr = rk4_xdot(xr, u, TS / SUBSTEPS, SUBSTEPS)
        Pr = Ad @ Pr @ Ad.T + Q
        f.predict(u)
        worst_x = max(worst_x, np.max(np.abs(f.x_hat - xr)) / (1 + np.max(np.abs(xr))))
        worst_P = max(worst_P, np.linalg.norm(f.P - Pr) / np.linalg.norm(Pr))
    assert worst_x < 1e-10
    assert worst_P < 1e-10
    assert f.fallback_steps == []


def literal_hinf(Y, inputs, x0, P0, Q, R, W, theta, *, hold=False):
    """Eqs 70-71 evaluated literally (explicit inverses), nonlinear estimate propagation.

    Returns (estimates, min eigenvalue of P^-^-1 - theta W + C'R^-1 C per step, first
    bad step or None, fallback steps)."""
    Rinv = np.linalg.inv(R)
    x, P = x0.copy(), P0.copy()
    xs, mins, fallback = [], [], []
    first_bad = None
    for k, y in enumerate(Y):
        cond = np.linalg.inv(P) - theta * W + C_REF.T @ Rinv @ C_REF
        mins.append(np.linalg.eigvalsh(0.5 * (cond + cond.T))[0])
        th = theta
        if mins[-1] <= 0:
            if first_bad is None:
                first_bad = k
            if not hold:
                break
            fallback.append(k)
            th = 0.0
        D = np.linalg.inv(np.eye(6) - th * W @ P + C_REF.T @ Rinv @ C_REF @ P)  # Eq 70
        K = P @ D @ C_REF.T @ Rinv
        x = x + K @ (y - C_REF @ x)
        xs.append(x)
        u = inputs[k]
        Ad = A_d(x, u)
        P = Ad @ P @ D @ Ad.T + Q  # Eq 71
        P = 0.5 * (P + P.T)
        x = rk4_xdot(x, u, TS / SUBSTEPS, SUBSTEPS)
    return np.array(xs), np.array(mins), first_bad, fallback


def test_positive_theta_matches_literal_eq70():
    """theta_bar > 0 (admissible throughout): the filter equals Eq 70-71 written literally."""
    N = 200
    X = simulate_plant(np.array([0.0, 0.1, 0.0, 0.0, 0.05, 0.0]), N)
    settings = FilterSettings(theta_bar=300.0, P0=1e-4 * np.eye(6), substeps=SUBSTEPS,
                              W=np.diag([1.0, 2.0, 1.0, 0.5, 1.0, 1.0]))
    Y = noisy_measurements(X, settings.meas_noise_std, SEED + 1)
    inputs = [input_at(k) for k in range(N)]
    f = HInfKalmanFilter(PARAMS, X[0], settings, Ts=TS)
    xs_ref, mins, first_bad, _ = literal_hinf(Y, inputs, X[0], settings.P0, f.Q, f.R,
                                              settings.W, settings.theta_bar)
    assert first_bad is None and mins.min() > 0
    xs = []
    for k in range(N):
        xs.append(f.update(Y[k], k))
        f.predict(inputs[k])
    err = np.abs(np.array(xs) - xs_ref).max(axis=0) / (1 + np.abs(xs_ref).max(axis=0))
    assert err.max() < 1e-9
    # theta_bar > 0 does change the estimate (the test can tell the two apart)
    ekf = HInfKalmanFilter(PARAMS, X[0], FilterSettings(theta_bar=0.0, P0=1e-4 * np.eye(6)),
                           Ts=TS)
    xe = []
    for k in range(N):
        xe.append(ekf.update(Y[k], k))
        ekf.predict(inputs[k])
    assert np.abs(np.array(xe) - xs_ref).max() > 1e3 * np.abs(np.array(xs) - xs_ref).max()


# -- velocity reconstruction -----------------------------------------------------------

def test_velocities_reconstructed_within_derived_bound():
    """RMSE of x2, x4, x6 after the transient is within 25 % of the linear-theory value.

    Derivation. The true plant has no process noise and the filter's model is exact,
    so near the holding point (x = 0, u = [0, (M+m) g]; the sinusoids keep theta below
    0.04 rad) the estimation error of the steady-state filter obeys
    ``e(k) = (I - K C) A_d e(k-1) - K v(k)`` with ``v ~ N(0, R)``, ``R = sigma^2 I``.
    K is the steady-state gain from the DARE for (A_d, C, Q, R); the error covariance
    is the solution Sigma of the Lyapunov equation
    ``Sigma = (I-KC) A_d Sigma A_d' (I-KC)' + K R K'`` (both from SciPy here).
    With sigma = 1e-3 and the default q = 1e-2 this gives about 0.0105 m/s (rad/s),
    versus sqrt(2) sigma / Ts = 0.14 m/s for a finite difference of the raw measurement.
    The sample RMSE over 1200 correlated samples (correlation time ~ 1 / 32 rad/s =
    3 samples) fluctuates by a few percent, so the ratio RMSE / sqrt(Sigma_ii) must lie in
    [0.75, 1.25]: a two-sided check that both bounds the error and confirms the derivation.
    """
    N, transient = 1500, 300
    sigma = 1e-3
    Q = white_accel_Q(1e-2, TS)
    R = sigma**2 * np.eye(3)
    Ad = A_d(np.zeros(6), [0.0, (PARAMS.M + PARAMS.m) * PARAMS.g])
    Pm = sl.solve_discrete_are(Ad.T, C_REF.T, Q, R)
    K = Pm @ C_REF.T @ np.linalg.inv(C_REF @ Pm @ C_REF.T + R)
    IKC = np.eye(6) - K @ C_REF
    Sigma = sl.solve_discrete_lyapunov(IKC @ Ad, K @ R @ K.T)
    predicted = np.sqrt(np.diag(Sigma))

    X = simulate_plant(np.zeros(6), N)
    assert np.abs(X[:, 4]).max() > 0.02 and np.abs(X[:, 1]).max() > 0.1  # it moves/swings
    Y = noisy_measurements(X, [sigma] * 3, SEED + 2)
    f = HInfKalmanFilter(PARAMS, np.array([0.01, 0.1, -0.01, -0.1, 0.01, 0.1]),
                         FilterSettings(theta_bar=0.0, meas_noise_std=[sigma] * 3), Ts=TS)
    xs = []
    for k in range(N):
        xs.append(f.update(Y[k], k))
        f.predict(input_at(k))
    rmse = estimation_rmse(X[transient:], np.array(xs)[transient:])
    ratio = rmse / predicted
    for i in (1, 3, 5):
        assert 0.75 < ratio[i] < 1.25, (i, rmse[i], predicted[i])
    assert np.all(rmse[[1, 3, 5]] < 0.2 * np.sqrt(2) * sigma / TS)
    assert np.all(rmse[[0, 2, 4]] < sigma)  # filtered positions beat the raw sensor


# -- covariance health, too-large theta --------------------------------------------------

def test_covariance_stays_symmetric_positive_definite_10000_steps():
    N = 10_000
    X = simulate_plant(np.array([0.05, 0.0, 0.0, 0.0, 0.1, 0.0]), N)
    settings = FilterSettings()  # defaults, theta_bar > 0
    Y = noisy_measurements(X, settings.meas_noise_std, SEED + 3)
    f = HInfKalmanFilter(PARAMS, np.zeros(6), settings, Ts=TS)
    min_eig = np.inf
    for k in range(N):
        f.update(Y[k], k)
        for P in (f.P,):
            assert np.array_equal(P, P.T)
            min_eig = min(min_eig, np.linalg.eigvalsh(P)[0])
        f.predict(input_at(k))
        assert np.array_equal(f.P, f.P.T)
        np.linalg.cholesky(f.P)
    assert min_eig > 0
    assert np.all(np.isfinite(f.x_hat))
    assert f.fallback_steps == []
    # the estimate is still good at the end of the run
    assert np.abs(f.x_hat[[0, 2, 4]] - X[-1, [0, 2, 4]]).max() < 5e-3


# theta_bar = 800 with a tight prior: admissible for the first steps, inadmissible at a later
# one (the steady-state limit for these settings is between 700 and 800).
BAD = dict(theta_bar=800.0, P0=1e-4 * np.eye(6))


def _bad_case(N=100):
    X = simulate_plant(np.array([0.05, 0.0, 0.0, 0.0, 0.1, 0.0]), N)
    settings = FilterSettings(**BAD, substeps=SUBSTEPS)
    Y = noisy_measurements(X, settings.meas_noise_std, SEED + 4)
    inputs = [input_at(k) for k in range(N)]
    return X, settings, Y, inputs


def test_too_large_theta_detected_at_first_bad_step():
    X, settings, Y, inputs = _bad_case()
    f = HInfKalmanFilter(PARAMS, X[0], settings, Ts=TS)
    _, mins, first_bad, _ = literal_hinf(Y, inputs, X[0], settings.P0, f.Q, f.R, settings.W,
                                         settings.theta_bar)
    assert first_bad is not None and first_bad > 0  # not trivially at step 0
    # decided by a clear margin, not by round-off
    assert np.all(mins[:first_bad] > 1.0) and mins[first_bad] < -1.0
    with pytest.raises(FilterError, match=f"step {first_bad}") as info:
        for k in range(len(Y)):
            f.update(Y[k], k)
            assert np.all(np.isfinite(f.P)) and np.all(np.isfinite(f.x_hat))
            f.predict(inputs[k])
    assert info.value.step == first_bad
    assert info.value.theta_bar == settings.theta_bar
    assert "theta_bar = 800.0" in str(info.value)
    assert isinstance(info.value, ValueError) and isinstance(info.value, np.linalg.LinAlgError)


def test_hold_falls_back_to_theta_zero_and_records_steps():
    X, settings, Y, inputs = _bad_case()
    f = HInfKalmanFilter(PARAMS, X[0], settings, Ts=TS, on_failure="hold")
    xs_ref, _, first_bad, fallback_ref = literal_hinf(
        Y, inputs, X[0], settings.P0, f.Q, f.R, settings.W, settings.theta_bar, hold=True)
    xs = []
    for k in range(len(Y)):
        xs.append(f.update(Y[k], k))
        np.linalg.cholesky(f.P)
        f.predict(inputs[k])
    assert f.fallback_steps == fallback_ref
    assert f.fallback_steps[0] == first_bad
    err = np.abs(np.array(xs) - xs_ref).max() / (1 + np.abs(xs_ref).max())
    assert err < 1e-9
    assert np.abs(np.array(xs)[-10:, [0, 2, 4]] - X[-10:, [0, 2, 4]]).max() < 5e-3
    # without the fallback the same run raises at the first recorded step
    g = HInfKalmanFilter(PARAMS, X[0], settings, Ts=TS)
    with pytest.raises(FilterError) as info:
        for k in range(len(Y)):
            g.update(Y[k], k)
            g.predict(inputs[k])
    assert info.value.step == f.fallback_steps[0]


# -- propagation details -----------------------------------------------------------------

@pytest.mark.parametrize("thetadot", [0.0, 3.0, 400.0])  # 400 rad/s: ||A Ts||_1 > 2 branch
def test_predict_uses_expm_of_jacobian_and_nonlinear_step(thetadot):
    rng = np.random.default_rng(SEED + 5)
    x = np.array([0.3, -0.2, 0.1, 0.4, 0.6, thetadot])
    u = np.array([1.5, 19.0])
    P = rng.standard_normal((6, 6))
    P = P @ P.T + np.eye(6)
    Q = np.diag(rng.uniform(1e-4, 1e-2, 6))
    f = HInfKalmanFilter(PARAMS, x, FilterSettings(P0=P, Qf=Q, substeps=8), Ts=TS)
    f.predict(u)
    Ad = A_d(x, u)
    assert np.linalg.norm(f.P - (Ad @ P @ Ad.T + Q)) < 1e-12 * np.linalg.norm(f.P)
    x_ref = rk4_xdot(x, u, TS / 8, 8)
    assert np.abs(f.x_hat - x_ref).max() < 1e-12 * (1 + np.abs(x_ref).max())


def test_default_covariances():
    s = FilterSettings()
    np.testing.assert_allclose(s.measurement_covariance(), np.diag(s.meas_noise_std**2))
    np.testing.assert_allclose(s.process_covariance(TS), white_accel_Q(s.q_accel, TS),
                               rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(s.process_covariance(0.05), white_accel_Q(s.q_accel, 0.05),
                               rtol=1e-12, atol=1e-20)
    np.testing.assert_array_equal(s.W, np.eye(6))
    np.linalg.cholesky(s.P0)
    zero = FilterSettings(meas_noise_std=[0.0, 0.0, 0.0])
    assert np.all(np.diag(zero.measurement_covariance()) > 0)


def test_pickle_round_trip():
    f = HInfKalmanFilter(PARAMS, np.zeros(6))
    f.update([0.01, 0.0, 0.0], 0)
    g = pickle.loads(pickle.dumps(f))
    u = [0.5, 20.0]
    f.predict(u)
    g.predict(u)
    np.testing.assert_array_equal(f.x_hat, g.x_hat)
    np.testing.assert_array_equal(f.P, g.P)


# -- measurements and RMSE -----------------------------------------------------------------

def test_measure_noise_statistics_and_reproducibility():
    x = np.array([0.4, 1.0, -0.3, 2.0, 0.2, -3.0])
    std = np.array([1e-3, 5e-3, 2e-4])
    a = np.array([measure(x, np.random.default_rng(SEED), std) for _ in range(3)])
    assert np.array_equal(a[0], a[1])
    rng = np.random.default_rng(SEED)
    Y = np.array([measure(x, rng, std) for _ in range(10_000)])
    e = Y - x[[0, 2, 4]]
    # standard error of the mean: std / sqrt(n) = 1 % of std; of the std: 0.7 %
    assert np.all(np.abs(e.mean(axis=0)) < 4 * std / np.sqrt(len(Y)))
    np.testing.assert_allclose(e.std(axis=0), std, rtol=0.03)
    assert abs(np.corrcoef(e.T)[0, 1]) < 0.05
    exact = measure(x, np.random.default_rng(1), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(exact, x[[0, 2, 4]])
    np.testing.assert_array_equal(C_MEAS, C_REF)


def test_estimation_rmse_closed_form():
    xt = np.zeros((4, 6))
    xh = np.zeros((4, 6))
    xh[:, 0] = [1.0, -1.0, 1.0, -1.0]  # RMSE 1
    xh[:, 3] = [3.0, 0.0, 0.0, 4.0]  # sqrt(25 / 4) = 2.5
    np.testing.assert_allclose(estimation_rmse(xt, xh), [1.0, 0, 0, 2.5, 0, 0])


# -- input validation ------------------------------------------------------------------------

def _sym(n, rng, shift=1.0):
    A = rng.standard_normal((n, n))
    return A @ A.T + shift * np.eye(n)


RNG = np.random.default_rng(SEED + 9)
NONSYM = _sym(6, RNG) + np.triu(np.ones((6, 6)), 1)
INDEF = np.diag([1.0, 1.0, -1e-3, 1.0, 1.0, 1.0])


@pytest.mark.parametrize("kwargs, name", [
    (dict(theta_bar=-0.1), "theta_bar"),
    (dict(theta_bar=float("nan")), "theta_bar"),
    (dict(theta_bar="big"), "theta_bar"),
    (dict(W=np.eye(5)), "W"),
    (dict(W=NONSYM), "W"),
    (dict(W=-np.eye(6)), "W"),
    (dict(Qf=np.eye(3)), "Qf"),
    (dict(Qf=NONSYM), "Qf"),
    (dict(Qf=INDEF), "Qf"),
    (dict(Qf=np.zeros((6, 6))), "Qf"),
    (dict(Rf=np.eye(6)), "Rf"),
    (dict(Rf=np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]])), "Rf"),
    (dict(Rf=np.diag([1.0, 0.0, 1.0])), "Rf"),
    (dict(P0=np.eye(6)[:, :5]), "P0"),
    (dict(P0=NONSYM), "P0"),
    (dict(P0=INDEF), "P0"),
    (dict(P0=np.full((6, 6), np.inf)), "P0"),
    (dict(meas_noise_std=[1e-3, -1e-3, 1e-3]), "meas_noise_std"),
    (dict(meas_noise_std=[1e-3, 1e-3]), "meas_noise_std"),
    (dict(substeps=0), "substeps"),
    (dict(substeps=2.5), "substeps"),
    (dict(q_accel=0.0), "q_accel"),
])
def test_settings_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        FilterSettings(**kwargs)


@pytest.mark.parametrize("call, name", [
    (lambda: HInfKalmanFilter(PARAMS, np.zeros(5)), "x0_hat"),
    (lambda: HInfKalmanFilter(PARAMS, [0, 0, 0, 0, np.nan, 0]), "x0_hat"),
    (lambda: HInfKalmanFilter([1.0, 1.0, 0.5], np.zeros(6)), "params"),
    (lambda: HInfKalmanFilter(PARAMS, np.zeros(6), Ts=0.0), "Ts"),
    (lambda: HInfKalmanFilter(PARAMS, np.zeros(6), on_failure="ignore"), "on_failure"),
    (lambda: HInfKalmanFilter(PARAMS, np.zeros(6), settings={"theta_bar": 0}), "settings"),
    (lambda: HInfKalmanFilter(PARAMS, np.zeros(6)).update(np.zeros(2), 0), "y"),
    (lambda: HInfKalmanFilter(PARAMS, np.zeros(6)).update(np.zeros(3), 1.5), "k"),
    (lambda: HInfKalmanFilter(PARAMS, np.zeros(6)).predict(np.zeros(3)), "u"),
    (lambda: measure(np.zeros(6), np.random.default_rng(0), [1, -1, 1]), "std"),
    (lambda: measure(np.zeros(4), np.random.default_rng(0), [1, 1, 1]), "x_true"),
    (lambda: measure(np.zeros(6), 0, [1, 1, 1]), "rng"),
    (lambda: estimation_rmse(np.zeros((3, 6)), np.zeros((4, 6))), "x_hat"),
    (lambda: estimation_rmse(np.zeros((3, 5)), np.zeros((3, 5))), "x_true"),
])
def test_call_validation(call, name):
    with pytest.raises(ValueError, match=name):
        call()


# -- the fused CasADi update / predict equal the NumPy/LAPACK path -------------------------

@pytest.mark.parametrize("theta_bar, Ts", [(0.5, TS), (0.0, TS), (0.5, 0.05)])
def test_fused_calls_equal_numpy_path_along_a_trajectory(theta_bar, Ts):
    """fused=True (one CasADi call per update and per predict) gives the NumPy/LAPACK
    filter's estimates and covariances to 1e-12 along 400 samples with a wrong initial
    estimate; at Ts = 0.05 ||A Ts||_1 > 2, so predict takes scipy's expm either way."""
    N = 400
    X = simulate_plant(np.array([0.05, 0.0, 0.0, 0.0, 0.1, 0.0]), N)
    settings = FilterSettings(theta_bar=theta_bar, substeps=SUBSTEPS)
    Y = noisy_measurements(X, settings.meas_noise_std, SEED + 7)
    x0 = X[0] + np.array([0.02, 0.1, -0.01, 0.0, 0.03, 0.2])
    fused = HInfKalmanFilter(PARAMS, x0, settings, Ts=Ts)
    plain = HInfKalmanFilter(PARAMS, x0, settings, Ts=Ts, fused=False)
    fused._update_numpy = None  # the fused update must take every sample here
    if Ts == TS:
        fused._prop_eval = None  # and the fused predict (||A Ts||_1 <= 2 at Ts = 0.01)

    worst_x = worst_P = 0.0
    for k in range(N):
        a, b = fused.update(Y[k], k), plain.update(Y[k], k)
        worst_x = max(worst_x, np.abs(a - b).max() / (1 + np.abs(b).max()))
        worst_P = max(worst_P, np.abs(fused.P - plain.P).max() / np.abs(plain.P).max())
        fused.predict(input_at(k))
        plain.predict(input_at(k))
        worst_x = max(worst_x, np.abs(fused.x_hat - plain.x_hat).max()
                      / (1 + np.abs(plain.x_hat).max()))
        worst_P = max(worst_P, np.abs(fused.P - plain.P).max() / np.abs(plain.P).max())
    assert worst_x < 1e-12 and worst_P < 1e-12


def test_fused_hold_and_raise_follow_the_numpy_path():
    """Where the condition of Eq 70 fails the fused filter records the same fallback
    steps (hold) and raises at the same step (raise) as fused=False."""
    X, settings, Y, inputs = _bad_case()
    runs = {}
    for fused in (True, False):
        f = HInfKalmanFilter(PARAMS, X[0], settings, Ts=TS, on_failure="hold", fused=fused)
        xs = []
        for k in range(len(Y)):
            xs.append(f.update(Y[k], k))
            f.predict(inputs[k])
        runs[fused] = (f.fallback_steps, np.array(xs))
    assert runs[True][0] == runs[False][0] and len(runs[True][0]) > 0
    assert np.abs(runs[True][1] - runs[False][1]).max() < 1e-12
    g = HInfKalmanFilter(PARAMS, X[0], settings, Ts=TS)
    with pytest.raises(FilterError) as info:
        for k in range(len(Y)):
            g.update(Y[k], k)
            g.predict(inputs[k])
    assert info.value.step == runs[True][0][0]


def test_fused_flag_is_validated():
    with pytest.raises(ValueError, match="fused must be True or False"):
        HInfKalmanFilter(PARAMS, np.zeros(6), fused=1)


def test_the_loops_unchecked_measurement_is_measure():
    """run_loop checks std and the generator once (measure_arguments) and draws with
    measure_unchecked: from the same generator state the same y as measure, bit for bit,
    and measure_arguments refuses what measure refuses."""
    rng_a, rng_b = np.random.default_rng(SEED), np.random.default_rng(SEED)
    std = [1e-3, 2e-3, 0.0]
    x = np.array([0.3, 0.1, 1.2, -0.2, 0.05, 0.4])
    x_c, std_c = measure_arguments(x, rng_b, std)
    for _ in range(50):
        np.testing.assert_array_equal(measure_unchecked(x_c, rng_b, std_c),
                                      measure(x, rng_a, std))
    for args, name in (((x, rng_a, [1, -1, 1]), "std"), ((np.zeros(4), rng_a, std), "x_true"),
                       ((x, 0, std), "rng"), ((x * np.nan, rng_a, std), "x_true")):
        for fn in (measure, measure_arguments):
            with pytest.raises(ValueError, match=name):
                fn(*args)
