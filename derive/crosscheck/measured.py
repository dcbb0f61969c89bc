"""Consequences of the paper's formula errors, measured on the derived model.

Everything here is numeric (NumPy/SciPy) on the derived model's linearisation
(``derive.lagrange.derive()``, lambdified); nothing comes from ``crane_ctrl``.
Every number is written with ``fmt`` / ``fmt_signed`` (machine independent).

The tuning is the project's default (README, "Tuning"); the paper gives none:
Q = diag(20, 1, 20, 1, 5, 0.5), r = 0.05, rho = 10, L = I.
"""

from functools import lru_cache

import numpy as np
import sympy as sp
from scipy.linalg import expm, solve_continuous_are

from ..lagrange import derive
from ..symbols import INPUT, L3, STATE, M, g, m
from .engine import P_NOMINAL, fmt, fmt_signed

Q_TUNING = np.diag([20.0, 1.0, 20.0, 1.0, 5.0, 0.5])
R_TUNING, RHO_TUNING = 0.05, 10.0
L_TUNING = np.eye(6)
U_HOVER = np.array([0.0, (P_NOMINAL[0] + P_NOMINAL[1]) * P_NOMINAL[3]])  # (M + m) g
SWING_X = np.array([0.2, 0.5, -0.3, -0.4, 0.6, 1.2])
SWING_U = np.array([1.5, 22.0])
MEASURED_ROWS = (0, 2, 4)  # x1, x3, x5 (Section 5.2)


@lru_cache(maxsize=1)
def _model_fns():
    d = derive()
    args = (STATE, INPUT, sp.Matrix([M, m, L3, g]))
    return tuple(sp.lambdify(args, e, "numpy", cse=True) for e in (d.xdot, d.A, d.B))


def linearize(x, u, p=P_NOMINAL):
    """(xdot, A, B) of the derived model at (x, u): shapes (6,), (6, 6), (6, 2)."""
    fx, fa, fb = _model_fns()
    return (np.asarray(fx(x, u, p), dtype=float).ravel(), np.asarray(fa(x, u, p), dtype=float),
            np.asarray(fb(x, u, p), dtype=float))


def riccati(A, B, Q, *, coef, rho, L):
    """P of A'P + PA + Q - P(coef BB' - rho^-2 LL')P = 0 (SciPy, R = diag(I/coef, -rho^2 I)),
    checked: symmetric, positive definite, relative residual < 1e-8."""
    m_, q_ = B.shape[1], L.shape[1]
    R = np.block([[np.eye(m_) / coef, np.zeros((m_, q_))],
                  [np.zeros((q_, m_)), -rho**2 * np.eye(q_)]])
    P = solve_continuous_are(A, np.hstack([B, L]), Q, R)
    S = coef * B @ B.T - L @ L.T / rho**2
    res = A.T @ P + P @ A + Q - P @ S @ P
    ok_res = np.linalg.norm(res) <= 1e-8 * (1 + np.linalg.norm(P))
    if not (ok_res and np.all(np.linalg.eigvalsh((P + P.T) / 2) > 0)):
        raise RuntimeError("crosscheck: Riccati solution failed its checks")
    return (P + P.T) / 2


def _eig_summary(Acl):
    ev = np.linalg.eigvals(Acl)
    return {"slowest_real": fmt_signed(float(np.max(ev.real))),
            "fastest_real": fmt_signed(float(np.min(ev.real))),
            "stable": bool(np.max(ev.real) < 0)}


@lru_cache(maxsize=1)
def gain_readings():
    """Closed-loop eigenvalues at hover for the readings of Eqs 48-49 and the min-max of Eq 47."""
    _, A, B = linearize(np.zeros(6), U_HOVER)
    r, rho, Q, L = R_TUNING, RHO_TUNING, Q_TUNING, L_TUNING
    P49 = riccati(A, B, Q, coef=2 / r, rho=rho, L=L)
    Pgame = riccati(A, B, Q, coef=1 / r, rho=rho, L=L)
    K_paper = B.T @ P49 / r  # Eq 48 with Eq 49's P
    K_saddle49 = 2 * B.T @ P49 / r  # the saddle-point gain of the game whose Riccati is Eq 49
    K_game = B.T @ Pgame / r  # the min-max of Eq 47 itself: Riccati with 1/r, K = (1/r) B'P
    out = {"setup": "hover x = 0, u = [0, (M + m) g], M = m = 1, L3 = 0.5, g = 10; "
                    "Q = diag(20, 1, 20, 1, 5, 0.5), r = 0.05, rho = 10, L = I"}
    for name, K in (("paper: Eq 49 (2/r) with K = (1/r) B'P", K_paper),
                    ("Eq 49 (2/r) with its saddle gain (2/r) B'P", K_saddle49),
                    ("min-max of Eq 47: 1/r Riccati, K = (1/r) B'P", K_game)):
        out[name] = dict(_eig_summary(A - B @ K), max_abs_gain=fmt(float(np.max(np.abs(K)))))
    out["ratio K_paper / K_saddle49"] = fmt(float(np.max(np.abs(K_paper))
                                                  / np.max(np.abs(K_saddle49))))
    out["_P49"], out["_A"], out["_B"], out["_K_paper"] = P49, A, B, K_paper
    return out


@lru_cache(maxsize=1)
def sag():
    """Steady tracking error at hover with the printed law u = -K e (no feedforward).

    With x* = x_d = 0 the error model is edot = A e + B (u - u*) (Eqs 38-43: the
    paper's d~ holds -B u*); u = -K e gives e_ss = (A - B K)^-1 B u*.
    """
    _, A, B = linearize(np.zeros(6), U_HOVER)
    out = {}
    for r in (R_TUNING, R_TUNING / 10):
        P = riccati(A, B, Q_TUNING, coef=2 / r, rho=RHO_TUNING, L=L_TUNING)
        K = B.T @ P / r
        e = np.linalg.solve(A - B @ K, B @ U_HOVER)
        out[f"r = {r:g}"] = {"y_R error (m)": fmt_signed(float(e[2])),
                             "max |e|": fmt(float(np.max(np.abs(e))))}
    out["|B u*| at hover (m/s^2)"] = fmt(float(np.linalg.norm(B @ U_HOVER)))
    return out


@lru_cache(maxsize=1)
def q_scaling():
    """Slowest closed-loop eigenvalue at hover for Q and 10 Q (paper's K with Eq 49)."""
    _, A, B = linearize(np.zeros(6), U_HOVER)
    out = {}
    for k in (1.0, 10.0):
        P = riccati(A, B, k * Q_TUNING, coef=2 / R_TUNING, rho=RHO_TUNING, L=L_TUNING)
        ev = np.linalg.eigvals(A - B @ (B.T @ P / R_TUNING))
        out[f"{k:g} Q"] = float(np.max(ev.real))
    return out


@lru_cache(maxsize=1)
def omega_e():
    """max e'Qe over {e'Pe <= c} is c * lambda_max(P^-1 Q): the set e'Qe <= c after Eq 69
    follows from e'Pe <= c only if lambda_max(P^-1 Q) <= 1."""
    gr = gain_readings()
    lam = float(np.max(np.linalg.eigvals(np.linalg.solve(gr["_P49"], Q_TUNING)).real))
    return {"lambda_max(P^-1 Q)": fmt(lam), "_lam": lam}


@lru_cache(maxsize=1)
def remark1_terms():
    """|f(x*) + g(x*) u*|, |... - A x*| (the paper's d~ without d~1) and the true
    affine term f(x*) + g(x*) u* - A x* - B u*, at hover and at a swinging state."""
    out = {}
    for name, (x, u) in {"hover x* = 0, u* = [0, (M + m) g]": (np.zeros(6), U_HOVER),
                         "swinging x* = [0.2, 0.5, -0.3, -0.4, 0.6, 1.2], u* = [1.5, 22]":
                         (SWING_X, SWING_U)}.items():
        xd, A, B = linearize(x, u)
        out[name] = {"|f + g u*|": fmt(float(np.linalg.norm(xd))),
                     "|f + g u* - A x*| (printed d~ - d~1)": fmt(float(np.linalg.norm(xd - A @ x))),
                     "|f + g u* - A x* - B u*| (true affine term)":
                         fmt(float(np.linalg.norm(xd - A @ x - B @ u)))}
    return out


@lru_cache(maxsize=1)
def ranks_at_hover():
    """Controllability of (A, B) and observability of (A, C) with C = rows x1, x3, x5."""
    _, A, B = linearize(np.zeros(6), U_HOVER)
    _, A0, B0 = linearize(np.zeros(6), np.zeros(2))
    C = np.eye(6)[list(MEASURED_ROWS)]

    def rank(Mx):
        s = np.linalg.svd(Mx, compute_uv=False)
        return int(np.sum(s > 1e-9 * s[0]))

    ctrb = lambda A_, B_: np.hstack([np.linalg.matrix_power(A_, k) @ B_ for k in range(6)])  # noqa
    obsv = np.vstack([C @ np.linalg.matrix_power(A, k) for k in range(6)])
    return {"rank ctrb(A, B) at hover": rank(ctrb(A, B)),
            "rank ctrb(A, B) at u = 0": rank(ctrb(A0, B0)),
            "rank obsv(A, C) at hover, C = rows x1, x3, x5": rank(obsv)}


def _zoh(A, B, c, Ts):
    n, m_ = B.shape
    Mx = np.zeros((n + m_ + 1, n + m_ + 1))
    Mx[:n, :n], Mx[:n, n:n + m_], Mx[:n, -1] = A, B, c
    E = expm(Mx * Ts)
    return E[:n, :n], E[:n, n:n + m_], E[:n, -1]


@lru_cache(maxsize=1)
def hkf_readings(n_steps=300, Ts=0.01, seed=20240531):
    """Eq 71 as printed (with the estimate for x(k)) against the prediction that keeps the
    affine term of the linearisation, on the exact hover linearisation (ZOH, Ts = 0.01 s).

    Plant: x(k+1) = Ad x + Bd u + cd with c = f(x*) + g(x*) u* - A x* - B u* (x* = 0,
    u* hover), u(k) = u* + [0.5 sin(2 t), 0.5 cos(3 t)], x(0) = [0.05, 0, -0.05, 0, 0.02, 0];
    y = x1, x3, x5 + N(0, 1e-3^2). Filter: Eq 70 with theta_bar = 0.5, W = I,
    R = 1e-6 I, Q = 1e-6 I, P^-(0) = 1e-2 I, xhat^-(0) = 0.
    """
    xs, A, B = linearize(np.zeros(6), U_HOVER)
    c = xs - A @ np.zeros(6) - B @ U_HOVER
    Ad, Bd, cd = _zoh(A, B, c, Ts)
    C = np.eye(6)[list(MEASURED_ROWS)]
    R, Qf, W, thb = 1e-6 * np.eye(3), 1e-6 * np.eye(6), np.eye(6), 0.5
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1e-3, (n_steps, 3))
    x = np.array([0.05, 0.0, -0.05, 0.0, 0.02, 0.0])
    est = {"printed Eq 71 (xhat for x(k), no affine term)": (np.zeros(6), 1e-2 * np.eye(6), False),
           "Eq 71 with the affine term of the linearisation": (np.zeros(6), 1e-2 * np.eye(6), True)}
    err = {k: [] for k in est}
    for k in range(n_steps):
        t = k * Ts
        u = U_HOVER + np.array([0.5 * np.sin(2 * t), 0.5 * np.cos(3 * t)])
        y = C @ x + noise[k]
        for name, (xm, Pm, affine) in est.items():
            D = np.linalg.inv(np.eye(6) - thb * W @ Pm + C.T @ np.linalg.solve(R, C) @ Pm)
            K = Pm @ D @ C.T @ np.linalg.inv(R)
            xh = xm + K @ (y - C @ xm)
            err[name].append(xh - x)
            xm_next = Ad @ xh + Bd @ u + (cd if affine else 0.0)
            Pm_next = Ad @ Pm @ D @ Ad.T + Qf
            est[name] = (xm_next, (Pm_next + Pm_next.T) / 2, affine)
        x = Ad @ x + Bd @ u + cd
    out = {"setup": "exact hover linearisation with its affine term, ZOH Ts = 0.01 s, "
                    f"{n_steps} steps, y = x1, x3, x5 + N(0, 1e-3^2) (seed {seed}), "
                    "theta_bar = 0.5, W = I, R = Q = 1e-6 I, P^-(0) = 1e-2 I"}
    for name, e in err.items():
        e = np.array(e)
        rmse = np.sqrt(np.mean(e**2, axis=0))
        out[name] = {"RMSE y_R (m)": fmt(float(rmse[2])),
                     "RMSE ydot_R (m/s)": fmt(float(rmse[3])),
                     "max RMSE over the 6 states": fmt(float(np.max(rmse)))}
    out["|cd| (affine term over one sample)"] = fmt(float(np.linalg.norm(cd)))
    return out


def public(d):
    """``d`` without the private (underscore) entries, for the JSON report."""
    return {k: (public(v) if isinstance(v, dict) else v) for k, v in d.items()
            if not k.startswith("_")}
