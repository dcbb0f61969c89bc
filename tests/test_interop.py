"""python-control interop (crane_ctrl.interop): the linearisation as control.StateSpace
checked by finite differences, the LQR baseline's gain against control.lqr, and the
H-infinity gain in python-control's feedback / step_response at hover against an
independent SciPy computation."""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal

from crane_ctrl import interop, model
from crane_ctrl.baselines import LQRController
from crane_ctrl.loop import Tuning
from crane_ctrl.model import Params

control = pytest.importorskip("control", reason="python-control not installed "
                                                "(pip install 'crane-hinf[control]')")

HOVER = np.array([0.3, 0.0, 1.0, 0.0, 0.0, 0.0])


def hover_input(params):
    return model.holding_input(HOVER, params)


def test_linearization_is_a_named_state_space_with_the_jacobians():
    params = Params()
    x = np.array([0.2, 0.3, 0.9, -0.1, 0.25, 0.4])  # away from hover: A is not sparse
    u = np.array([1.5, 19.0])
    sys = interop.linearization(x, u, params)
    assert isinstance(sys, control.StateSpace) and sys.isctime()
    assert [sys.state_labels, sys.input_labels] == [list(interop.STATE_NAMES),
                                                    list(interop.INPUT_NAMES)]
    h = 1e-6  # central differences of xdot: an independent check of A and B
    p = params.vector()
    A_fd = np.column_stack([(model.xdot(x + h * e, u, p) - model.xdot(x - h * e, u, p))
                            / (2 * h) for e in np.eye(6)])
    B_fd = np.column_stack([(model.xdot(x, u + h * e, p) - model.xdot(x, u - h * e, p))
                            / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(sys.A, A_fd, rtol=0, atol=1e-7)
    np.testing.assert_allclose(sys.B, B_fd, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(sys.C, np.eye(6))


def test_lqr_baseline_gain_equals_control_lqr():
    params, tuning = Params(), Tuning()
    x_d = HOVER
    K_base, P_base = LQRController(params, tuning).gain(x_d)
    A, B = model.linearize(x_d, hover_input(params), params)
    K, P, E = control.lqr(A, B, tuning.Q, tuning.r / 2 * np.eye(2))
    np.testing.assert_allclose(K_base, K, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(P_base, P, rtol=1e-9, atol=1e-9)
    assert np.all(np.real(E) < 0)


def test_hinf_gain_in_python_control_feedback_and_step_response_at_hover():
    params, tuning = Params(), Tuning()
    loop = interop.frozen_hinf_loop(HOVER, hover_input(params), params, tuning)
    A, B = model.linearize(HOVER, hover_input(params), params)
    res = loop.riccati
    np.testing.assert_allclose(res.K, B.T @ res.P / tuning.r, rtol=1e-12, atol=1e-12)  # Eq 48
    Acl = A - B @ res.K
    # control.feedback's closed loop is A - B K (poles compared as sorted sets)
    np.testing.assert_allclose(np.sort_complex(control.poles(loop.closed_loop)),
                               np.sort_complex(np.linalg.eigvals(Acl)), rtol=1e-9, atol=1e-9)
    assert np.all(np.real(control.poles(loop.tracking)) < 0)

    # a 0.1 m step of the x_R setpoint: python-control against SciPy's lsim on the
    # closed loop built by hand, and the final value x_R -> 0.1, theta -> 0
    T = np.linspace(0.0, 8.0, 801)
    resp = control.step_response(0.1 * loop.tracking, T, input=0)
    x_pc = np.asarray(resp.outputs).reshape(6, len(T))
    _, y_sp, _ = scipy.signal.lsim((Acl, B @ res.K[:, [0]], np.eye(6), np.zeros((6, 1))),
                                   0.1 * np.ones_like(T), T)
    np.testing.assert_allclose(x_pc, y_sp.T, rtol=0, atol=1e-8)
    x_inf = -np.linalg.solve(Acl, B @ res.K[:, 0]) * 0.1  # the exact final value
    np.testing.assert_allclose(x_inf[[0, 2, 4]], [0.1, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(x_pc[:, -1], x_inf, atol=1e-3)  # settled within 8 s
    assert sla.norm(x_pc[4]) > 0  # the step does swing the payload


def test_interop_rejects_bad_input():
    with pytest.raises(ValueError, match="x"):
        interop.linearization(np.zeros(5), np.zeros(2), Params())
