"""Tension-aware feedback (crane_ctrl.tension): the projection against SciPy's bounded
least squares, and the closed loop equal across the four backends."""

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from crane_ctrl import loop, scenarios
from crane_ctrl.cables import CableGeometry, tensions
from crane_ctrl.errors import WorkspaceError
from crane_ctrl.model import Params
from crane_ctrl.refs import Setpoint
from crane_ctrl.settings import LoopConfig
from crane_ctrl.tension import TensionProjection

SEED = 20
GEOM = CableGeometry()
BACKENDS = ("fast", "reference", "c", "c-loop")


def _run_on_each_backend(ref, x0, P, **config) -> dict:
    """{backend: run_loop's result} of the same run on each of BACKENDS."""
    return {b: loop.run_loop(ref, x0, params=P, config=LoopConfig(backend=b, **config),
                             geom=GEOM) for b in BACKENDS}


def test_projection_is_the_closest_feasible_input():
    rng = np.random.default_rng(SEED)
    proj = TensionProjection(GEOM, margin=0.5)
    n_moved = 0
    for _ in range(300):
        x, y = rng.uniform(-1.8, 1.8), rng.uniform(0.0, 2.8)
        u = rng.normal(scale=40.0, size=2) + [0.0, 20.0]
        v, moved = proj(x, y, u)
        L = GEOM.motors - [x, y]
        E = (L / np.linalg.norm(L, axis=1)[:, None]).T  # columns e1, e2
        T0 = np.linalg.solve(E, u)
        inside = np.all((T0 >= proj.lo) & (T0 <= proj.hi))
        assert moved == (not inside)
        if inside:
            np.testing.assert_array_equal(v, u)
            continue
        n_moved += 1
        ref = lsq_linear(E, u, bounds=(proj.lo, proj.hi), method="bvls", tol=1e-14)
        np.testing.assert_allclose(v, E @ ref.x, atol=1e-9, rtol=0)
        T1, T2 = tensions(x, y, v, GEOM)
        assert proj.lo - 1e-9 <= min(T1, T2) and max(T1, T2) <= proj.hi + 1e-9
    assert n_moved > 100  # the draw exercises the projection, not only the inside


def test_projection_errors():
    with pytest.raises(ValueError, match="leaves no band"):
        TensionProjection(GEOM, margin=50.0)
    with pytest.raises(ValueError, match="margin must be a finite number >= 0"):
        TensionProjection(GEOM, margin=-1.0)
    with pytest.raises(WorkspaceError, match="line through the motors"):
        TensionProjection(GEOM)(0.0, 3.0, [0.0, 20.0])


def test_projection_equal_across_backends():
    """s3_down_left's step asks for -2.83 N without projection (issue #20); with it no
    sample leaves the band, and the four backends give the same inputs."""
    sc = scenarios.get(["s3_down_left"])[0]
    P = Params()
    ref = Setpoint(*sc.target, P)
    runs = _run_on_each_backend(ref, sc.x0(), P, duration=1.0, state_source="true",
                                tension_projection=True)
    base = runs["fast"]
    k = base.extra["tension_projected"]
    assert k.size >= 1
    T = np.column_stack(tensions(base.x[:, 0], base.x[:, 2], base.u, GEOM))
    assert T.min() >= GEOM.T_min - 1e-9 and T.max() <= GEOM.T_max + 1e-9
    assert base.solver_stats["tension_projected"] == k.size
    for name, run in runs.items():
        np.testing.assert_array_equal(run.extra["tension_projected"], k, err_msg=name)
        np.testing.assert_allclose(run.u, base.u, atol=1e-9, rtol=0, err_msg=name)
    off = loop.run_loop(ref, sc.x0(), params=P,
                        config=LoopConfig(duration=1.0, state_source="true",
                                          tension_projection=False))
    T_off = np.column_stack(tensions(off.x[:, 0], off.x[:, 2], off.u, GEOM))
    assert T_off.min() < GEOM.T_min  # without it the feedback asks a cable to push
    assert "tension_projected" not in off.extra


def test_every_backend_refuses_a_cart_on_the_motor_line():
    """A cart on the line through the motors has no tension map: every backend stops
    the run with WorkspaceError at the first sample (the C loop through its status)."""
    P = Params()
    x0 = np.array([0.5, 0.0, GEOM.y_a, 0.0, 0.0, 0.0])
    for backend in BACKENDS:
        cfg = LoopConfig(duration=0.5, state_source="true", backend=backend)
        with pytest.raises(WorkspaceError, match=r"^sample k=0 \(t=0\.00 s\): tension "
                           r"projection: the cart.* on the line through the motors"):
            loop.run_loop(Setpoint(0.0, 2.0, P), x0, params=P, config=cfg, geom=GEOM)


def test_the_baselines_project_like_the_hinf_controller():
    """LQR with the projection (on by default): on s3_down_left's step its tensions stay
    in the band; where it acted, the applied input is SciPy's bounded least-squares
    projection of the LQR law's own u (recomputed from the run, not from the code under
    test), and elsewhere the law's u itself."""
    from crane_ctrl.baselines import LQRController
    from crane_ctrl.settings import Tuning

    sc = scenarios.get(["s3_down_left"])[0]
    P = Params()
    ref = Setpoint(*sc.target, P)
    cfg = LoopConfig(duration=1.0, state_source="true", offset_free=False)
    assert cfg.tension_projection
    ctrl = LQRController(P, Tuning())
    run = loop.run_loop(ref, sc.x0(), params=P, config=cfg, geom=GEOM, controller=ctrl)
    k = run.extra["tension_projected"]
    assert k.size >= 1 and ctrl.stats["tension_projected"] == k.size
    T = np.column_stack(tensions(run.x[:, 0], run.x[:, 2], run.u, GEOM))
    margin = cfg.projection_margin
    assert T.min() >= GEOM.T_min + margin - 1e-9 and T.max() <= GEOM.T_max - margin + 1e-9
    K, _ = ctrl.gain(run.x_d[0])
    law = run.u_ff - (run.x - run.x_d) @ K.T  # u = u_ff - K e, every sample
    others = np.setdiff1d(np.arange(run.u.shape[0]), k)
    np.testing.assert_allclose(run.u[others], law[others], rtol=0, atol=1e-12)
    for j in k:
        x_R, y_R = run.x[j, 0], run.x[j, 2]
        E = np.column_stack([np.array([GEOM.x_a - x_R, GEOM.y_a - y_R]),
                             np.array([GEOM.x_b - x_R, GEOM.y_b - y_R])])
        E /= np.linalg.norm(E, axis=0)
        sol = lsq_linear(E, law[j], bounds=(GEOM.T_min + margin, GEOM.T_max - margin),
                         method="bvls", tol=1e-14)
        np.testing.assert_allclose(run.u[j], E @ sol.x, rtol=0, atol=1e-8)


def _affine_maps(x, p):
    """Tensions and winch torques as affine functions of the input at the state x, from
    the cable layer and the model (cables.tensions, cables.winch_torques, model.xdot):
    (Mt, ct, Mq, cq) with T = Mt v + ct, tau = Mq v + cq (exact: both are affine in v)."""
    from crane_ctrl import model
    from crane_ctrl.cables import winch_torques

    def tq(v):
        T = np.array(tensions(x[0], x[2], v, GEOM), dtype=float)
        a = model.xdot(x, v, p)[[1, 3]]
        return T, winch_torques(x, a, T, GEOM)

    (T0, q0), (T1, q1), (T2, q2) = tq([0.0, 0.0]), tq([1.0, 0.0]), tq([0.0, 1.0])
    return (np.column_stack([T1 - T0, T2 - T0]), T0, np.column_stack([q1 - q0, q2 - q0]), q0)


def test_torque_limit_is_the_closest_feasible_input():
    """With the winch torque limit the projection is the closest input (Euclidean) whose
    tensions are in the band and whose torques, from cables.winch_torques with the
    model's cart acceleration, are within r_d hi: against SciPy's SLSQP on the same
    constraints built from the cable layer, at random states and inputs; where no input
    meets both, SciPy's linprog finds the polygon empty too."""
    from scipy.optimize import linprog, minimize

    from crane_ctrl.tension import PROJECTED, TORQUE_INFEASIBLE, TORQUE_LIMITED

    rng = np.random.default_rng(SEED + 1)
    p = Params().vector()
    proj = TensionProjection(GEOM, margin=0.5, torque_limit=True)
    tmax = GEOM.drum_radius * proj.hi
    counts = {"kept": 0, "tension": 0, "torque": 0, "infeasible": 0}
    draws = [(np.array([rng.uniform(-1.5, 1.5), rng.normal(scale=1.5), rng.uniform(0.0, 2.6),
                        rng.normal(scale=1.5), rng.uniform(-0.5, 0.5), rng.normal()]),
              rng.normal(scale=40.0, size=2) + [0.0, 20.0]) for _ in range(300)]
    # 30 m/s across both cables: each needs Lddot ~ 160 m/s^2 (the velocity across the
    # cable squared over its length), more braking torque (I / r_d) Lddot than the band
    # leaves: no tension in the band meets the limit
    draws.append((np.array([0.0, 30.0, 1.0, 0.0, 0.0, 0.0]), np.array([0.0, 20.0])))
    for x, u in draws:
        v, what = proj.at_state(x, u, p)
        Mt, ct, Mq, cq = _affine_maps(x, p)
        A = np.vstack([Mt, -Mt, Mq, -Mq])
        b = np.concatenate([proj.hi - ct, ct - proj.lo, tmax - cq, tmax + cq])
        feasible_u = np.all(A @ u <= b + 1e-9)
        if what == 0:
            counts["kept"] += 1
            assert feasible_u
            np.testing.assert_array_equal(v, u)
            continue
        if what & TORQUE_INFEASIBLE:
            counts["infeasible"] += 1
            lp = linprog(np.zeros(2), A_ub=A, b_ub=b - 1e-7, bounds=[(None, None)] * 2)
            assert lp.status == 2, "the polygon is not empty"
            continue
        assert what & PROJECTED and not feasible_u
        counts["torque" if what & TORQUE_LIMITED else "tension"] += 1
        # from u (infeasible) so that SLSQP walks to the optimum itself
        ref = minimize(lambda w, u=u: 0.5 * np.sum((w - u) ** 2), u,
                       jac=lambda w, u=u: w - u, method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda w, A=A, b=b: b - A @ w,
                                     "jac": lambda w, A=A: -A}],
                       options={"ftol": 1e-13, "maxiter": 500})
        # status 8 ("positive directional derivative") is SLSQP's stop on the optimum
        # within round-off: accepted with its point feasible
        assert ref.status in (0, 8) and np.all(A @ ref.x <= b + 1e-7), ref.message
        np.testing.assert_allclose(v, ref.x, atol=1e-6, rtol=0)
        assert np.all(A @ v <= b + 1e-9 * (1 + np.abs(b)))  # the limits hold at v
    # the draw exercises every branch
    assert counts["torque"] > 50 and counts["tension"] > 20 and counts["kept"] > 20, counts
    assert counts["infeasible"] >= 1, counts  # the crafted draw at least


def test_torque_limit_equal_across_backends():
    """s4_long_diagonal's step takes 7.5 N m from the right winch (limit r_d T_max = 5 N m)
    without the torque limit; with it the torques of the applied input (true state: plant
    = model, so the model's prediction is the torque) stay within r_d (T_max - margin),
    and the four backends give the same inputs and the same limited samples."""
    from crane_ctrl.cables import winch_series

    sc = scenarios.get(["s4_long_diagonal"])[0]
    P = Params()
    ref = Setpoint(*sc.target, P)
    runs = _run_on_each_backend(ref, sc.x0(), P, duration=2.0, state_source="true",
                                torque_limit=True)
    base = runs["fast"]
    k = base.extra["torque_limited"]
    assert k.size >= 3 and base.solver_stats["torque_limited"] == k.size
    assert base.extra["torque_infeasible"].size == 0
    assert set(k) <= set(base.extra["tension_projected"])
    tau = winch_series(base.t, base.x, base.u, GEOM, params=P)["tau"]
    limit = GEOM.drum_radius * (GEOM.T_max - base.settings["projection_margin"])
    assert np.abs(tau).max() <= limit * (1 + 1e-9)
    for name, run in runs.items():
        for key in ("torque_limited", "torque_infeasible", "tension_projected"):
            np.testing.assert_array_equal(run.extra[key], base.extra[key], err_msg=name)
        np.testing.assert_allclose(run.u, base.u, atol=1e-9, rtol=0, err_msg=name)
    off = loop.run_loop(ref, sc.x0(), params=P,
                        config=LoopConfig(duration=2.0, state_source="true"), geom=GEOM)
    assert winch_series(off.t, off.x, off.u, GEOM, params=P)["tau"].max() > 7.0
    assert "torque_limited" not in off.extra


def test_torque_limit_needs_the_tension_projection():
    with pytest.raises(ValueError, match="torque_limit=True needs tension_projection=True"):
        LoopConfig(tension_projection=False, torque_limit=True)
    with pytest.raises(ValueError, match="torque_limit must be True or False"):
        LoopConfig(torque_limit=1)


def test_sim_cli_takes_the_torque_limit(tmp_path):
    """--torque-limit reaches the run through the settings (sim -> experiment -> loop): on
    s8_swing_and_move's setpoint step (8.4 N m without it) the peak torque of the applied
    input, from the report's cable metrics (cables.winch_series at the true state), stays
    within the limit; the counts are in results.json and the report's cable table."""
    import json

    from crane_ctrl import sim

    out = tmp_path / "o"
    assert sim.main(["--only", "s8_swing_and_move", "--duration", "1.5", "--out", str(out),
                     "--no-plots", "--quiet", "--jobs", "1", "--state-source", "true",
                     "--reference", "step", "--torque-limit"]) == 0
    data = json.loads((out / "results.json").read_text())
    rec = data["runs"]["s8_swing_and_move"]
    assert data["settings"]["torque_limit"] is True
    assert rec["torque_limited"] >= 3 and rec["torque_infeasible"] == 0
    limit = GEOM.drum_radius * (GEOM.T_max - LoopConfig().projection_margin)
    assert max(rec["cables"]["peak_torque"]) <= limit * (1 + 1e-9)
    report = (out / "report.md").read_text()
    assert "torque-limited samples" in report
    assert "| s8_swing_and_move | " in report


def _c_project(lib, lim, x, p, u):
    """crane_project_input through ctypes: (status, v, what)."""
    import ctypes

    x, p = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(p, dtype=float)
    v, what = np.array(u, dtype=float), ctypes.c_int(-1)
    st = lib.crane_project_input(ctypes.byref(lim), x.ctypes.data, p.ctypes.data,
                                 v.ctypes.data, ctypes.byref(what))
    return st, v, what.value


@pytest.mark.parametrize("torque_limit", [False, True])
def test_the_c_projection_equals_the_python_one(torque_limit):
    """csrc/crane_cables.c crane_project_input (the library's entry point for firmware
    that calls crane_hinf_step itself) against TensionProjection.at_state: the same
    bits and the same input to 1e-12 N on the draws of the SciPy comparison."""
    import ctypes

    from crane_ctrl import cbackend

    lib = cbackend.load_library()
    proj = TensionProjection(GEOM, margin=0.5, torque_limit=torque_limit)
    lim = cbackend.cable_limits(proj)
    assert lib.crane_cable_limits_check(ctypes.byref(lim)) == 0
    rng = np.random.default_rng(SEED + 2)
    p = Params().vector()
    draws = [(np.array([rng.uniform(-1.5, 1.5), rng.normal(scale=1.5), rng.uniform(0.0, 2.6),
                        rng.normal(scale=1.5), rng.uniform(-0.5, 0.5), rng.normal()]),
              rng.normal(scale=40.0, size=2) + [0.0, 20.0]) for _ in range(300)]
    # the crafted draw of the SciPy comparison: no tension in the band meets the limit
    draws.append((np.array([0.0, 30.0, 1.0, 0.0, 0.0, 0.0]), np.array([0.0, 20.0])))
    # an estimate so fast (3e305 m/s, a fuzzer's find) that the torque prediction
    # overflows: infeasible, u kept as the tension projection leaves it (here inside)
    draws.append((np.array([0.0, 3e305, 1.0, 0.0, 0.0, 0.0]), np.array([0.0, 20.0])))
    seen = set()
    for x, u in draws:
        v, what = proj.at_state(x, u, p)
        st, vc, wc = _c_project(lib, lim, x, p, u)
        assert st == 0 and wc == what
        np.testing.assert_allclose(vc, v, atol=1e-12, rtol=0)
        seen.add(what)
    assert seen == ({0, 1, 3, 4} if torque_limit else {0, 1})
    v, what = proj.at_state(*draws[-1], p)
    assert what == (4 if torque_limit else 0)
    np.testing.assert_array_equal(v, draws[-1][1])


def test_the_c_projection_refuses_bad_input():
    """Bad limits, pointers or values give CRANE_BAD_INPUT (3), a cart on the motor line
    CRANE_NO_SOLUTION (2); u is then untouched and what = 0."""
    import ctypes

    from crane_ctrl import cbackend

    lib = cbackend.load_library()
    p, x, u = Params().vector(), np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), [0.0, -50.0]
    good = cbackend.cable_limits(TensionProjection(GEOM, torque_limit=True))
    assert _c_project(lib, good, x, p, u)[0] == 0
    cases = []
    for field, value in (("tension_band", [5.0, 5.0]), ("tension_band", [np.nan, 9.0]),
                         ("tension_band", [-1.0, 9.0]),
                         ("motors", [np.inf, 3.0, 2.0, 3.0]), ("drum", [0.0, 0.01, 0.01]),
                         ("drum", [0.05, -1.0, 0.01]), ("torque_limit", 2)):
        lim = cbackend.cable_limits(TensionProjection(GEOM, torque_limit=True))
        if isinstance(value, list):
            getattr(lim, field)[:] = value
        else:
            setattr(lim, field, value)
        assert lib.crane_cable_limits_check(ctypes.byref(lim)) == 3, (field, value)
        cases.append((lim, x, p, u))
    cases += [(good, [0, 0, 1.0, np.nan, 0, 0], p, u), (good, x, p, [np.inf, 0.0]),
              (good, x, [1.0, 0.0, 0.5, 9.81], u)]
    for lim, xx, pp, uu in cases:
        st, v, what = _c_project(lib, lim, xx, pp, uu)
        assert st == 3 and what == 0
        np.testing.assert_array_equal(v, uu)
    # on the line through the motors (y = 3) and on a motor: no tension map
    for xx in ([0.0, 0.0, 3.0, 0.0, 0.0, 0.0], [2.0, 0.0, 3.0, 0.0, 0.0, 0.0]):
        st, v, what = _c_project(lib, good, xx, p, u)
        assert st == 2 and what == 0
        np.testing.assert_array_equal(v, u)
    assert lib.crane_cable_limits_check(None) == 3
    # finite values so large that the arithmetic overflows (a fuzzer's find): refused,
    # u untouched, not an infinite u; Python raises for the same
    for torque_limit in (False, True):
        # tensions of 1.5e308 N in both cables: their sum along y is beyond the doubles
        huge = TensionProjection(CableGeometry(T_min=1.5e308, T_max=1.7e308),
                                 torque_limit=torque_limit)
        st, v, what = _c_project(lib, cbackend.cable_limits(huge), x, p, u)
        assert st == 3 and what == 0
        np.testing.assert_array_equal(v, u)
        with pytest.raises(ValueError, match="cable projection: the arithmetic overflowed"):
            huge.at_state(x, np.array(u), p)
    tension_only = cbackend.cable_limits(TensionProjection(GEOM))
    assert _c_project(lib, tension_only, x, [0.0] * 4, u)[0] == 0  # p unused without torques


def test_a_huge_input_still_gets_a_feasible_one():
    """|u| = 1e200 N: every candidate's cost overflows to inf. The projection still
    returns a feasible input (before, none beat the initial inf and u became 0, with
    both tensions 0, outside the band), in Python and in C alike."""
    from crane_ctrl import cbackend

    lib = cbackend.load_library()
    x, p = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), Params().vector()
    for torque_limit in (False, True):
        proj = TensionProjection(GEOM, margin=0.05, torque_limit=torque_limit)
        for u in ([1e200, -1e200], [-1e300, 3e299], [0.0, 1e250]):
            v, what = proj.at_state(x, np.array(u), p)
            T = np.array(tensions(x[0], x[2], v, GEOM))
            assert what & 1 and np.all((T >= proj.lo - 1e-9) & (T <= proj.hi + 1e-9)), (u, T)
            st, vc, wc = _c_project(lib, cbackend.cable_limits(proj), x, p, u)
            assert st == 0 and wc == what
            np.testing.assert_array_equal(vc, v)


def test_the_documented_c_snippet_compiles_and_agrees(tmp_path):
    """docs/c-library.md's crane_project_input snippet, compiled as it stands by a plain
    C compiler (-std=c99 -pedantic -Werror) inside a main that supplies xhat, p and u,
    prints the input TensionProjection.at_state gives (to the printed 17 digits)."""
    import re
    import shutil
    import subprocess

    from crane_ctrl import cbuild

    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    doc = (cbuild.csrc_dir().parent / "docs" / "c-library.md").read_text()
    part = doc.split("**The cable limits after your own control step**", 1)[1]
    snippet = re.search(r"```c\n(.*?)```", part, re.S).group(1)
    x, p, u = [0.5, 1.0, 1.0, -0.5, 0.1, 0.0], [1.0, 1.0, 0.5, 10.0], [80.0, -40.0]
    src = tmp_path / "snippet.c"
    src.write_text("#include <stdio.h>\n#include \"crane_cables.h\"\nint main(void)\n{\n"
                   f"    double xhat[6] = {{{', '.join(map(repr, x))}}};\n"
                   f"    double p[4] = {{{', '.join(map(repr, p))}}};\n"
                   f"    double u[2] = {{{', '.join(map(repr, u))}}};\n"
                   + snippet + '    printf("%.17g %.17g %d\\n", u[0], u[1], what);\n'
                   "    return 0;\n}\n")
    srcs = [str(s) for s in cbuild.sources() if s.suffix == ".c"]
    incs = sorted({f"-I{s.parent}" for s in cbuild.sources()})
    exe = tmp_path / "snippet"
    proc = subprocess.run(["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
                           "-O1", *incs, str(src), *srcs, "-lm", "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    # the snippet's limits: the default motors, band [0.55, 99.95] N, drums, torque limit
    proj = TensionProjection(CableGeometry(), margin=0.05, torque_limit=True)
    v, what = proj.at_state(np.array(x), np.array(u), np.array(p))
    assert int(out[2]) == what and what & 1
    np.testing.assert_allclose([float(out[0]), float(out[1])], v, rtol=0, atol=1e-12)


def test_a_controller_counts_the_samples_where_no_tension_meets_the_torque_limit():
    """ProjectsInput (every controller's projection): a sample where no tension in the
    band meets the torque limit (the crafted draw above) is listed and counted, and u
    leaves as the tension projection gives it."""
    from crane_ctrl.tension import ProjectsInput

    class Controller(ProjectsInput):
        def __init__(self):
            self.projected, self.stats, self.p = [], {}, Params().vector()

    ctrl = Controller()
    ctrl.set_tension_projection(TensionProjection(GEOM, margin=0.5, torque_limit=True))
    x, u = np.array([0.0, 30.0, 1.0, 0.0, 0.0, 0.0]), np.array([0.0, 20.0])
    v = ctrl.project_input(x, u, 7)
    assert ctrl.torque_infeasible == [7] and ctrl.stats == {"torque_infeasible": 1}
    assert ctrl.torque_limited == [] and ctrl.projected == []
    np.testing.assert_array_equal(v, u)  # its tensions are in the band
