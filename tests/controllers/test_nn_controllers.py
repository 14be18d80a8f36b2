"""NN+RISE (3-54)...(3-58) and NN backstepping (4-15)...(4-41): hand-worked steps, properties."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmes.controllers.base import Measurement, check_controller
from nmes.controllers.nn_backstepping import NNBackState, NNBackstepping
from nmes.controllers.nn_rise import NNRise


def _sig(z):
    return 1.0 / (1.0 + math.exp(-z))


def _meas(q, dq, ddq=float("nan")):
    return Measurement(np.array([[q]]), np.array([[dq]]), np.array([[ddq]]))


def test_nn_rise_hand_worked_steps():
    dt = 0.01
    ks, beta, a1, a2, g1, g2 = 5.0, 2.0, 3.0, 1.5, 4.0, 0.5
    c = NNRise(
        ks=ks,
        beta=beta,
        alpha1=a1,
        alpha2=a2,
        dt=dt,
        gamma1=g1,
        gamma2=g2,
        n_hidden=2,
        W_B=1e6,
        U_B=1e6,
        init_seed=1,
    )
    ref0 = np.array([[0.5], [0.1], [0.0], [0.0], [0.0]])
    s = c.init(1, 0.0, _meas(0.4, 0.0), ref0)
    U = s.U[0].tolist()  # 4 x 2, drawn from the seed: reuse as the hand starting point
    W = [0.0, 0.0, 0.0]
    e2_0 = (0.1 - 0.0) + a1 * (0.5 - 0.4)
    nu = 0.0
    seq = [
        (0.4, 0.0, [0.5, 0.1, -0.2, 0.3]),
        (0.41, 0.05, [0.52, 0.12, -0.1, 0.2]),
        (0.43, 0.1, [0.53, 0.11, 0.0, 0.1]),
    ]
    for q, dq, rd in seq:
        ref = np.array([[rd[0]], [rd[1]], [rd[2]], [rd[3]], [0.0]])
        xd = [1.0, rd[0], rd[1], rd[2]]
        dxd = [0.0, rd[1], rd[2], rd[3]]
        z = [sum(U[i][j] * xd[i] for i in range(4)) for j in range(2)]
        h = [_sig(zj) for zj in z]
        sig = [1.0] + h
        f_hat = sum(W[i] * sig[i] for i in range(3))
        e2 = (rd[1] - dq) + a1 * (rd[0] - q)
        mu = (ks + 1) * (e2 - e2_0) + nu
        u_hand = f_hat + mu
        # updates (3-57): sigma' = [0; diag(h (1 - h))]
        d = [hj * (1 - hj) for hj in h]
        Ux = [sum(U[i][j] * dxd[i] for i in range(4)) for j in range(2)]
        rate_W = [0.0] + [g1 * d[j] * Ux[j] * e2 for j in range(2)]
        sWe = [d[j] * W[j + 1] * e2 for j in range(2)]
        rate_U = [[g2 * dxd[i] * sWe[j] for j in range(2)] for i in range(4)]
        u, s = c.step(s, 0.0, dt, _meas(q, dq), ref)
        assert u[0, 0] == pytest.approx(u_hand, rel=1e-12, abs=1e-12)
        W = [W[i] + dt * rate_W[i] for i in range(3)]
        U = [[U[i][j] + dt * rate_U[i][j] for j in range(2)] for i in range(4)]
        nu += dt * ((ks + 1) * a2 * e2 + beta * math.copysign(1.0, e2))
        assert np.allclose(s.W[0, :, 0], W, atol=1e-14)
        assert np.allclose(s.U[0], U, atol=1e-14)


def test_nn_backstepping_hand_worked_step():
    dt = 0.001
    p = dict(
        alpha=2.0,
        ks=0.1,
        k=5.0,
        gamma1=0.3,
        gamma2=0.2,
        w_hat=20.0,
        T_f_hat=30.0,
        T_r_hat=40.0,
        phi_min=0.2,
        V_min=10.0,
        V_max=100.0,
    )
    c = NNBackstepping(n_hidden=1, W_B=1e6, U_B=1e6, dt=dt, **p)
    U = [0.1, -0.2, 0.3, 0.05, 0.4, -0.1, 0.2]  # 7 x 1
    W = [0.2, 0.5]
    xh, ph = 0.3, 0.9
    state = NNBackState(
        x_hat=np.array([[xh]]),
        phi_hat=np.array([[ph]]),
        W=np.array([[[W[0]], [W[1]]]]),
        U=np.array([[[u] for u in U]]),
    )
    q, dq, ddq = 0.5, 0.2, -0.1
    qd, dqd, ddqd, d3qd = 0.6, 0.25, 0.05, -0.02
    ref = np.array([[qd], [dqd], [ddqd], [d3qd], [0.0]])
    # by hand
    a, ks, k = 2.0, 0.1, 5.0
    e, de = qd - q, dqd - dq
    r = de + a * e
    dr = ddqd - ddq + a * de
    y = [1.0, q, dq, ddqd, e, r, xh]
    z = sum(U[i] * y[i] for i in range(7))
    sg = _sig(z)
    d = sg * (1 - sg)
    S = W[0] + W[1] * sg
    rate_W = [0.3 * r, 0.3 * sg * r]
    rate_U = [0.2 * y[i] * d * W[1] * r for i in range(7)]
    x_d = (S + ks * r) / ph
    e_x = xh - x_d
    dphi = (0.2 - ph) * xh / 30.0 + (1 - ph) * (1 - xh) / 40.0
    # x_d' = a0 + (g/ph) x^', x^' = x_d' + ph r - k e_x
    dy0 = [0.0, dq, ddq, d3qd, de, dr, 0.0]
    dUy0 = sum(rate_U[i] * y[i] for i in range(7)) + sum(U[i] * dy0[i] for i in range(7))
    dS0 = rate_W[0] + rate_W[1] * sg + W[1] * d * dUy0
    a0 = (dS0 + ks * dr) / ph - dphi * (S + ks * r) / ph**2
    g = W[1] * d * U[6]
    dxh = (a0 + ph * r - k * e_x) / (1 - g / ph)
    dxd = a0 + g / ph * dxh
    V_hand = (100.0 - 10.0) * (dxd + 10.0 * xh + ph * r - k * e_x) / 10.0 + 10.0
    # the fixed point: x_d' computed with this x^' is consistent
    dy = dy0[:6] + [dxh]
    dUy = sum(rate_U[i] * y[i] for i in range(7)) + sum(U[i] * dy[i] for i in range(7))
    dS = rate_W[0] + rate_W[1] * sg + W[1] * d * dUy
    assert (dS + ks * dr) / ph - dphi * (S + ks * r) / ph**2 == pytest.approx(dxd, rel=1e-12)
    V, new = c.step(state, 0.0, dt, _meas(q, dq, ddq), ref)
    assert V[0, 0] == pytest.approx(V_hand, rel=1e-12)
    sat = min(max((V_hand - 10.0) / 90.0, 0.0), 1.0)
    assert new.x_hat[0, 0] == pytest.approx(sat + (xh - sat) * math.exp(-10.0 * dt), rel=1e-12)
    assert np.allclose(new.W[0, :, 0], [W[0] + dt * rate_W[0], W[1] + dt * rate_W[1]])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), dt=st.floats(1e-4, 0.2))
def test_backstepping_estimates_stay_in_range(seed, dt):
    """x^ in [0, 1] and phi^ in [phi_min, 1] (so > 0) under random measurements."""
    rng = np.random.default_rng(seed)
    c = NNBackstepping(dt=dt, W_B=2.0, U_B=10.0)
    y0 = Measurement(np.zeros((4, 1)), np.zeros((4, 1)), np.zeros((4, 1)))
    s = c.init(4, 0.0, y0, np.zeros((5, 1)))
    for _ in range(30):
        y = Measurement(*(rng.normal(0, 3, (4, 1)) for _ in range(3)))
        V, s = c.step(s, 0.0, dt, y, rng.normal(0, 3, (5, 1)))
        assert np.all((s.x_hat >= 0) & (s.x_hat <= 1))
        assert np.all((s.phi_hat >= c.phi_min - 1e-12) & (s.phi_hat <= 1 + 1e-12))
        assert np.all(np.einsum("bij,bij->b", s.W, s.W) <= c.W_B * (1 + 1e-12))
        assert np.all(np.einsum("bij,bij->b", s.U, s.U) <= c.U_B * (1 + 1e-12))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_nn_rise_weights_stay_in_their_balls(seed):
    rng = np.random.default_rng(seed)
    c = NNRise(
        ks=5.0, beta=1.0, alpha1=2.0, alpha2=2.0, dt=0.01, gamma1=1e4, gamma2=1e3, W_B=3.0, U_B=20.0
    )
    y0 = Measurement(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros((2, 1)))
    s = c.init(2, 0.0, y0, np.zeros((5, 1)))
    for _ in range(30):
        y = Measurement(rng.normal(0, 2, (2, 1)), rng.normal(0, 2, (2, 1)), np.zeros((2, 1)))
        _, s = c.step(s, 0.0, 0.01, y, rng.normal(0, 2, (5, 1)))
        assert np.all(np.einsum("bij,bij->b", s.W, s.W) <= 3.0 * (1 + 1e-12))
        assert np.all(np.einsum("bij,bij->b", s.U, s.U) <= 20.0 * (1 + 1e-12))


def test_conformance():
    assert check_controller(NNRise(ks=5.0, beta=1.0, alpha1=2.0, alpha2=2.0, dt=1e-3))
    assert check_controller(NNBackstepping(dt=1e-3))
    assert NNBackstepping(dt=1e-3).needs_acceleration


@pytest.mark.parametrize("bounds", [(1e6, 1e6), (0.3, 1.5)])  # projection idle / active
def test_nn_backstepping_carried_norms_equal_a_fresh_sum(bounds):
    """The step leaves ||W||^2, ||U||^2 in the state for the next sample's projection;
    stepping on from them gives the same bits as summing them afresh (norms NaN)."""
    W_B, U_B = bounds
    c = NNBackstepping(n_hidden=10, W_B=W_B, U_B=U_B, gamma1=50.0, gamma2=5.0, dt=1e-3)
    rng = np.random.default_rng(3)
    y = Measurement(np.array([[0.4]]), np.array([[0.3]]), np.array([[-0.2]]))
    ref = np.array([[0.9], [0.5], [0.1], [0.0], [0.0]])
    s = c.init(1, 0.0, y, ref)
    assert np.all(np.isnan(s.norms))
    for k in range(50):
        y = Measurement(np.array([[0.4 + 0.01 * rng.standard_normal()]]), np.array([[0.3]]),
                        np.array([[-0.2]]))
        u, s_next = c.step(s, k * c.dt, c.dt, y, ref)
        u_fresh, s_fresh = c.step(s._replace(norms=np.full((1, 2), np.nan)), k * c.dt, c.dt, y,
                                  ref)
        np.testing.assert_array_equal(u, u_fresh)
        for a, b in zip(s_next, s_fresh, strict=True):
            np.testing.assert_array_equal(a, b)
        s = s_next
    np.testing.assert_allclose(s.norms[0], [np.sum(s.W ** 2), np.sum(s.U ** 2)], rtol=1e-13)
    if U_B < 1e6:  # the active case: the weights sit on the ball's surface
        assert np.sum(s.U ** 2) == pytest.approx(U_B, rel=1e-9)


def test_nn_backstepping_default_norms_are_shared_read_only():
    """A state built without norms (as the hand-worked step above builds it) steps like one
    whose norms are unknown, and the shared default cannot be written through it."""
    c = NNBackstepping(n_hidden=2, dt=1e-3)
    y = Measurement(np.array([[0.4]]), np.array([[0.3]]), np.array([[-0.2]]))
    ref = np.array([[0.9], [0.5], [0.1], [0.0], [0.0]])
    s = c.init(1, 0.0, y, ref)
    bare = NNBackState(x_hat=s.x_hat, phi_hat=s.phi_hat, W=s.W, U=s.U)
    with pytest.raises(ValueError):
        bare.norms[:] = 1.0
    u1, s1 = c.step(s, 0.0, c.dt, y, ref)
    u2, s2 = c.step(bare, 0.0, c.dt, y, ref)
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_array_equal(s1.norms, s2.norms)
    assert np.all(np.isfinite(s2.norms))


@pytest.mark.parametrize("size", range(0, 12))
def test_nn_backstepping_norm_sums_four_partial_sums(size):
    """||theta||^2 is summed as four partial sums over j mod 4, added (p0 + p1) + (p2 + p3):
    exactly that order (written out here), and equal to the plain sum to rounding."""
    from nmes.controllers.nn_backstepping import _norm2

    rng = np.random.default_rng(size)
    theta = rng.standard_normal(size + 3)
    p = [0.0, 0.0, 0.0, 0.0]
    for j in range(size):
        p[j % 4] += theta[2 + j] * theta[2 + j]
    assert _norm2(theta, 2, size) == (p[0] + p[1]) + (p[2] + p[3])
    assert _norm2(theta, 2, size) == pytest.approx(np.sum(theta[2:2 + size] ** 2), rel=1e-14)


def test_nn_rise_gains_per_member_equal_each_member_alone():
    """A batch of NN+RISE settings (Gamma1, Gamma2 and the W bound per member, one bound
    tight enough to act; a U bound that acts for all) gives each member the commands it
    gets alone: the batch law reads every gain of its own member, not of the first
    member of its block."""
    import dataclasses

    from nmes.experiments.registry import build, get_scenario

    sc = get_scenario("nn-rise-dual-period", ["sim.duration_s=0.6"])
    g1, g2, wb = np.array([5.0, 1.0, 20.0]), np.array([0.05, 0.5, 0.01]), np.array([5e4, 1.0, 1e3])
    b3 = build(sc, batch=3)
    r3 = dataclasses.replace(b3, controller=dataclasses.replace(
        b3.controller, gamma1=g1, gamma2=g2, W_B=wb, U_B=20.0)).simulate()
    assert np.ptp(r3.u_cmd[:, :, 0], axis=0).max() > 0.1  # the settings do differ (V)
    for i in range(3):
        b1 = build(sc, batch=1)
        c1 = dataclasses.replace(b1.controller, gamma1=float(g1[i]), gamma2=float(g2[i]),
                                 W_B=float(wb[i]), U_B=20.0)
        r1 = dataclasses.replace(b1, controller=c1).simulate()
        np.testing.assert_array_equal(r3.u_cmd[i], r1.u_cmd[0])


def test_nn_backstepping_gains_per_member_equal_each_member_alone():
    """A batch of NN backstepping settings gives each member the commands it gets alone:
    the batch law copies each subject's state column into unit-stride scratch, runs the
    lone subject's loops on it and copies it back, with the member's own gains."""
    import dataclasses

    from nmes.experiments.registry import build, get_scenario

    sc = get_scenario("nn-backstepping-fatigue-2s", ["sim.duration_s=0.6"])
    g1, kk, wb = np.array([3.0, 0.5, 8.0]), np.array([10.0, 4.0, 16.0]), np.array([4.0, 0.5, 9.0])
    b3 = build(sc, batch=3)
    r3 = dataclasses.replace(b3, controller=dataclasses.replace(
        b3.controller, gamma1=g1, k=kk, W_B=wb)).simulate()
    assert np.ptp(r3.u_cmd[:, :, 0], axis=0).max() > 0.1  # the settings do differ (V)
    for i in range(3):
        b1 = build(sc, batch=1)
        c1 = dataclasses.replace(b1.controller, gamma1=float(g1[i]), k=float(kk[i]),
                                 W_B=float(wb[i]))
        r1 = dataclasses.replace(b1, controller=c1).simulate()
        np.testing.assert_array_equal(r3.u_cmd[i], r1.u_cmd[0])


def test_nn_backstepping_batch_law_refuses_a_one_column_scratch():
    """The batch form needs room for a state copy after the scratch rows: a scratch of one
    column for two subjects is refused, not written past its end."""
    from nmes.controllers.base import reference_row
    from nmes.engine import jit
    from nmes.engine.layout import cached_gains, flatten

    c = NNBackstepping(dt=1e-3)
    y = Measurement(np.full((2, 1), 0.4), np.full((2, 1), 0.1), np.full((2, 1), 0.0))
    ref = np.array([[0.5], [0.0], [0.0], [0.0], [0.0]])
    S = flatten(c.init(2, 0.0, y, ref), 2)
    U = np.empty((1, 2))
    scr = np.empty((c.scratch_rows, 1))
    with pytest.raises(ValueError, match="two columns"):
        jit.compiled(c.law)(0, 2, 0.0, 1e-3, y.rows(), reference_row(c, ref),
                            cached_gains(c, 2), S, U, scr)
