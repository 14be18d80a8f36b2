"""RISE + DCAL (6-13)...(6-15): a hand-worked sequence, and no delay in the constructor."""

import dataclasses
import inspect
import math

import numpy as np
import pytest

from nmes.controllers.base import Measurement, check_controller
from nmes.controllers.rise_dcal import RiseDcal, filtered_error_coefficients, regressor_along
from nmes.plants.delayed import SinX1, X1SqCosX2


def _ctrl(dt=0.01):
    return RiseDcal(
        ks=10.0,
        beta=5.0,
        alphas=(7.0, 6.0),
        gamma1=0.5,
        gamma2=[2.0, 10.0],
        regressor1=SinX1(),
        regressor2=X1SqCosX2(),
        dt=dt,
    )


def test_constructor_takes_no_delay():
    names = {f.name for f in dataclasses.fields(RiseDcal)}
    assert not any("tau" in n or "delay" in n for n in names)
    assert "tau" not in inspect.signature(RiseDcal).parameters


def test_filtered_error_coefficients():
    # e2 = e1' + a1 e1; e3 = e2' + a2 e2 + e1 = e1'' + (a1 + a2) e1' + (a1 a2 + 1) e1
    assert np.allclose(filtered_error_coefficients((7.0, 6.0)), [7.0, 1.0])
    assert np.allclose(filtered_error_coefficients((2.0, 3.0, 4.0)), [7.0, 5.0, 1.0])


def _ref(t):
    # y_d = 0.5 (sin t + sin 0.5 t) (6-44) and its derivatives, by hand
    return np.array(
        [
            [0.5 * (math.sin(t) + math.sin(0.5 * t))],
            [0.5 * (math.cos(t) + 0.5 * math.cos(0.5 * t))],
            [0.5 * (-math.sin(t) - 0.25 * math.sin(0.5 * t))],
            [0.5 * (-math.cos(t) - 0.125 * math.cos(0.5 * t))],
            [0.5 * (math.sin(t) + 0.0625 * math.sin(0.5 * t))],
        ]
    )


def _hand_Y(r):
    y0, y1, y2, y3 = (float(r[i, 0]) for i in range(4))
    Y1, dY1 = math.sin(y0), math.cos(y0) * y1
    ddY1 = -math.sin(y0) * y1**2 + math.cos(y0) * y2
    Y2 = [y0**2, math.cos(y1)]
    dY2 = [2 * y0 * y1, -math.sin(y1) * y2]
    ddY2 = [2 * y1**2 + 2 * y0 * y2, -math.cos(y1) * y2**2 - math.sin(y1) * y3]
    return Y1, dY1, ddY1, Y2, dY2, ddY2


def test_hand_worked_sequence():
    dt = 0.01
    c = _ctrl(dt)
    traj = [(0.0, 0.02, 0.5), (0.01, 0.03, 0.6), (0.02, 0.035, 0.55), (0.03, 0.04, 0.5)]
    t0, q0, dq0 = traj[0]
    y0 = Measurement(np.array([[q0]]), np.array([[dq0]]), np.array([[np.nan]]))
    s = c.init(1, t0, y0, _ref(t0))
    r0 = _ref(t0)
    en0 = (dq0 - r0[1, 0]) + 7.0 * (q0 - r0[0, 0])
    _, dY1_0, _, _, dY2_0, _ = _hand_Y(r0)
    mu_int, i1, i2 = 0.0, 0.0, [0.0, 0.0]
    for t, q, dq in traj:
        r = _ref(t)
        en = (dq - r[1, 0]) + 7.0 * (q - r[0, 0])
        Y1, dY1, ddY1, Y2, dY2, ddY2 = _hand_Y(r)
        mu_int += dt * (11.0 * 6.0 * en + 5.0 * math.copysign(1.0, en))
        mu = 11.0 * (en - en0) + mu_int
        i1 += dt * (ddY1 * en - 6.0 * dY1 * en)
        i2 = [i2[j] + dt * (ddY2[j] * en - 6.0 * dY2[j] * en) for j in range(2)]
        th1 = 0.5 * (dY1 * en - dY1_0 * en0 - i1)
        th2 = [g * (dY2[j] * en - dY2_0[j] * en0 - i2[j]) for j, g in enumerate((2.0, 10.0))]
        u_hand = -Y1 * th1 - (Y2[0] * th2[0] + Y2[1] * th2[1]) - mu
        y = Measurement(np.array([[q]]), np.array([[dq]]), np.array([[np.nan]]))
        u, s = c.step(s, t, dt, y, r)
        assert u[0, 0] == pytest.approx(u_hand, rel=1e-12, abs=1e-12)
        assert s.theta2[0] == pytest.approx(th2, rel=1e-12, abs=1e-14)


def test_numerical_regressor_derivatives_match_analytic():
    class Numeric:
        p = 2

        def value(self, x):
            return X1SqCosX2().value(x)

    r = _ref(0.7)
    a = X1SqCosX2().along(r, 2)
    b = regressor_along(Numeric(), r, 2)
    for x, y in zip(a, b, strict=True):
        assert np.allclose(x, y, atol=1e-5)


def test_conformance_and_third_order_needs_acceleration():
    assert check_controller(_ctrl())
    c3 = RiseDcal(
        ks=1.0,
        beta=1.0,
        alphas=(1.0, 1.0, 1.0),
        gamma1=1.0,
        gamma2=1.0,
        regressor1=SinX1(),
        regressor2=X1SqCosX2(),
        dt=1e-3,
    )
    assert c3.needs_acceleration
