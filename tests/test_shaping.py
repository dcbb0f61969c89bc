"""ZV / ZVD shapers: the residual-vibration closed form, and the nonlinear pendulum."""

import math

import numpy as np
import pytest

from crane_ctrl import shaping
from crane_ctrl.model import Params

P = Params()


def _residual(shaper, omega):
    """Residual amplitude of a unit impulse sequence on an undamped oscillator (closed form)."""
    return abs(sum(a * np.exp(1j * omega * t) for a, t in zip(shaper.amplitudes, shaper.times)))


def test_zero_vibration_at_the_design_frequency_and_zvd_flat():
    w = shaping.swing_frequency(P)
    assert w == pytest.approx(math.sqrt(10.0 / 0.5))
    zv, zvd = shaping.zv(w), shaping.zvd(w)
    assert sum(zv.amplitudes) == pytest.approx(1.0) and sum(zvd.amplitudes) == pytest.approx(1.0)
    assert _residual(zv, w) < 1e-12 and _residual(zvd, w) < 1e-12
    # ZVD: zero derivative in omega -> residual O(eps^2); ZV: O(eps)
    for eps in (0.05, 0.1, 0.2):
        assert _residual(zvd, w * (1 + eps)) < 0.5 * _residual(zv, w * (1 + eps))
    h = 1e-5 * w
    assert abs(_residual(zvd, w + h) - _residual(zvd, w - h)) / (2 * h) < 1e-6
    assert zvd.duration == pytest.approx(2 * math.pi / w)


def test_shaped_small_move_leaves_no_swing_on_the_pendulum():
    w = shaping.swing_frequency(P)
    def run(shaper, L3):
        mv = shaping.ShapedCartMove(np.array([0.0, 1.0]), np.array([0.01, 1.0]), 0.3, shaper)
        return shaping.residual_swing(lambda t: mv.cart(t, 2)[0], mv.duration, L3, P.g)
    unshaped = shaping.Shaper((1.0,), (0.0,))
    base = run(unshaped, P.L3)
    assert base > 1e-3
    assert run(shaping.zv(w), P.L3) < 1e-2 * base  # small move: the linear theory holds
    assert run(shaping.zvd(w), P.L3) < 1e-2 * base
    for L3 in (0.4, 0.6):  # +-20 % link length: ZVD is the robust one
        assert run(shaping.zvd(w), L3) < run(shaping.zv(w), L3)


def test_bad_input():
    with pytest.raises(ValueError, match="omega must be"):
        shaping.zv(0.0)
    with pytest.raises(ValueError, match="zeta must be in"):
        shaping.zvd(1.0, zeta=1.0)
    with pytest.raises(ValueError, match="params must be"):
        shaping.swing_frequency([1, 1, 0.5, 10])


def test_a_planned_move_from_an_initial_swing_leaves_none_at_the_nominal_length():
    """s7_damp_swing starts with the payload at rest at 0.3 rad; its planned move takes the
    swing out. The independent pendulum (DOP853) driven by the plan's cart acceleration
    from that start leaves ~0 at the true link length, and a large swing from rest: the
    comparison with ZVD (planner --shaping) must start every move from the scenario's
    swing (it did not before 2026-12-16: s7 and s8 showed 0.28 / 0.33 rad at 0 % error)."""
    from crane_ctrl import planner, scenarios

    sc = scenarios.get(["s7_damp_swing"])[0]
    ref = planner.plan_transfer(sc.x0(), sc.target, P)
    acc = planner.plan_cart_acceleration(ref, P)
    # ~0: 7.7e-5 rad measured, the spline's resolution of the plan's accelerations
    # (planner.CART_ACC_SAMPLES); from rest: 0.40 rad
    assert shaping.residual_swing(acc, ref.duration, P.L3, P.g, theta0=sc.theta0) < 3e-4
    assert shaping.residual_swing(acc, ref.duration, P.L3, P.g) > 0.3
