"""The defined settling metric against closed-form crossing times."""

import math

import numpy as np
import pytest

from crane_ctrl.settling import payload_settling_time, settling, settling_time


def _decay(t, x_amp=0.1, th_amp=0.02):
    x = np.zeros((t.size, 6))
    x[:, 0] = 0.5 + x_amp * np.exp(-t)          # |x_R - 0.5| = 0.01 at t = ln(10 x_amp / 0.1)
    x[:, 2] = 1.0
    x[:, 4] = th_amp * np.exp(-t / 2)           # |theta| = 0.01 at t = 2 ln(100 th_amp)
    return x


def test_last_entry_into_the_bands_matches_the_closed_form():
    t = np.arange(0.0, 10.0, 1e-3)
    # position crosses 1 cm at ln 10 = 2.3026 s, theta 0.01 rad at 2 ln 2 = 1.386 s
    ts = settling_time(t, _decay(t), [0.5, 1.0])
    assert abs(ts - math.log(10.0)) <= 1e-3
    # swing dominates: theta 0.05 rad -> 2 ln 5 = 3.219 s
    ts = settling_time(t, _decay(t, th_amp=0.05), np.array([0.5, 0, 1.0, 0, 0, 0]))
    assert abs(ts - 2 * math.log(5.0)) <= 1e-3


def test_not_settled_is_nan_and_always_inside_is_t0():
    t = np.arange(0.0, 1.0, 1e-2)
    assert math.isnan(settling_time(t, _decay(t), [0.5, 1.0]))
    assert settling_time(t, _decay(t, x_amp=0.0, th_amp=0.0), [0.5, 1.0]) == 0.0
    # leaving the band again later counts: the LAST entry
    x = _decay(t, x_amp=0.0, th_amp=0.0)
    x[50, 2] += 0.02
    assert settling_time(t, x, [0.5, 1.0]) == pytest.approx(t[51])


def test_payload_band_uses_the_hook_position():
    t = np.arange(0.0, 8.0, 1e-3)
    x = np.zeros((t.size, 6))
    x[:, 0], x[:, 2] = 0.5, 1.0
    x[:, 4] = 0.3 * np.exp(-t) * np.cos(4 * t)  # payload x offset L3 sin(theta)
    L3 = 0.5
    tp = payload_settling_time(t, x, [0.5, 1.0], L3)
    # independent: last time |L3 sin(theta)| or the vertical offset exceeds 50 mm
    off = np.maximum(np.abs(L3 * np.sin(x[:, 4])), np.abs(L3 * (1 - np.cos(x[:, 4]))))
    k = np.flatnonzero(off > 0.05)[-1]
    assert tp == t[k + 1]


def test_settling_on_a_run_like_object():
    class Run:
        t = np.arange(0.0, 10.0, 1e-2)
        x = _decay(t)
        x_d = np.tile([0.5, 0, 1.0, 0, 0, 0], (t.size, 1))
    out = settling(Run(), L3=0.5)
    assert abs(out["settling_time"] - math.log(10.0)) <= 1e-2
    assert out["port_acceptance"] is True


@pytest.mark.parametrize("args, match", [
    ((np.arange(3.0), np.zeros((2, 6)), [0, 0]), "need t"),
    ((np.array([0.0, 0.0]), np.zeros((2, 6)), [0, 0]), "strictly increasing"),
    ((np.arange(2.0), np.zeros((2, 6)), [0, 0, 0]), "target must be"),
])
def test_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        settling_time(*args)
