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
    runs = {}
    for backend in ("fast", "reference", "c", "c-loop"):
        cfg = LoopConfig(duration=1.0, state_source="true", backend=backend,
                         tension_projection=True)
        runs[backend] = loop.run_loop(ref, sc.x0(), params=P, config=cfg, geom=GEOM)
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
