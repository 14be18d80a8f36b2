"""RISE (3-17), (3-18) against a sequence of steps worked by hand with plain floats."""

import numpy as np
import pytest

from nmes.controllers.base import Measurement, check_controller
from nmes.controllers.rise import Rise


def _ref(qd, dqd):
    r = np.zeros((5, 1))
    r[0, 0], r[1, 0] = qd, dqd
    return r


def _y(q, dq):
    return Measurement(np.array([[q]]), np.array([[dq]]), np.array([[np.nan]]))


def test_rise_hand_worked_steps():
    ks, beta, a1, a2, dt = 10.0, 5.0, 4.0, 3.0, 0.001
    ctrl = Rise(ks=ks, beta=beta, alpha1=a1, alpha2=a2, dt=dt)
    samples = [  # (q_d, q_d', q, q')
        (0.10, 0.00, 0.10, 0.00),
        (0.12, 0.50, 0.10, 0.10),
        (0.15, 0.60, 0.11, 0.20),
        (0.15, 0.00, 0.16, 0.30),
    ]
    # By hand. e2 = (q_d' - q') + a1 (q_d - q):
    #   k=0: e2 = 0;                         k=1: e2 = 0.4 + 4*0.02  = 0.48
    #   k=2: e2 = 0.4 + 4*0.04 = 0.56;       k=3: e2 = -0.3 + 4*(-0.01) = -0.34
    # V_k = 11 (e2_k - e2_0) + nu_k,  nu_{k+1} = nu_k + dt (11*3 e2_k + 5 sgn e2_k):
    #   nu_0 = 0, V_0 = 0;               nu_1 = 0 + 0.001*(0 + 0)           = 0
    #   V_1 = 11*0.48 + 0      = 5.28;   nu_2 = 0.001*(33*0.48 + 5)          = 0.02084
    #   V_2 = 11*0.56 + 0.02084 = 6.18084; nu_3 = 0.02084 + 0.001*(33*0.56 + 5) = 0.04432
    #   V_3 = 11*(-0.34) + 0.04432 = -3.69568
    expected = [0.0, 5.28, 6.18084, -3.69568]
    state = ctrl.init(1, 0.0, _y(*samples[0][2:]), _ref(*samples[0][:2]))
    for k, (qd, dqd, q, dq) in enumerate(samples):
        v, state = ctrl.step(state, k * dt, dt, _y(q, dq), _ref(qd, dqd))
        assert v.shape == (1, 1)
        assert v[0, 0] == pytest.approx(expected[k], abs=1e-12)
    assert state.nu[0, 0] == pytest.approx(0.04432 + 0.001 * (33 * -0.34 - 5), abs=1e-12)


def test_rise_uses_e2_at_start():
    ctrl = Rise(ks=2.0, beta=1.0, alpha1=1.0, alpha2=1.0, dt=0.01)
    s = ctrl.init(1, 0.0, _y(0.0, 0.0), _ref(0.2, 0.1))
    assert s.e2_0[0, 0] == pytest.approx(0.1 + 0.2)
    v, _ = ctrl.step(s, 0.0, 0.01, _y(0.0, 0.0), _ref(0.2, 0.1))
    assert v[0, 0] == 0.0  # V(0) = 0 by (3-17)


def test_rise_conformance_and_batched_gains():
    assert check_controller(Rise(ks=10.0, beta=5.0, alpha1=4.0, alpha2=3.0, dt=1e-3))
    g = np.array([[1.0], [10.0]])
    ctrl = Rise(ks=g, beta=g, alpha1=g, alpha2=g, dt=1e-3)
    y = Measurement(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)))
    s = ctrl.init(2, 0.0, y, _ref(0.0, 0.0))
    v, s = ctrl.step(s, 0.0, 1e-3, y, _ref(0.1, 0.0))
    assert v[:, 0] == pytest.approx([2 * 0.1, 11 * 1.0])
