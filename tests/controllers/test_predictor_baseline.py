"""Predictor PID (5-8), PD + compensator (5-37), (5-42) and the baselines: hand-worked steps."""

import numpy as np
import pytest

from nmes.controllers.base import Measurement, check_controller
from nmes.controllers.baseline import PD, PID, pd_like_compensated, pid_like_compensated
from nmes.controllers.predictor import PDCompensated, PIDCompensated


def _y(q, dq):
    q = np.array([[q]], float)
    return Measurement(q, np.array([[dq]], float), np.full_like(q, np.nan))


def _ref(qd, dqd):
    r = np.zeros((5, 1))
    r[0, 0], r[1, 0] = qd, dqd
    return r


def test_pd_compensated_hand_sequence():
    # 1 channel, dt = 0.1, assumed delay 0.2 s -> d = 2 samples; B = 0.5, k_b = 2, alpha = 3.
    c = PDCompensated(k_b=2.0, alpha=3.0, B=0.5, delay_s=0.2, dt=0.1, n_out=1)
    assert c.assumed_delay_samples == 2
    s = c.init(1, 0.0, _y(0, 0), _ref(0, 0))
    seq = [
        (0.0, 0.0, 0.1, 0.0),
        (0.01, 0.2, 0.1, 0.0),
        (0.03, 0.1, 0.12, 0.1),
        (0.05, 0.0, 0.1, 0.0),
    ]
    past = [0.0, 0.0]  # u_{k-1}, u_{k-2}
    for q, dq, qd, dqd in seq:
        e1, de1 = qd - q, dqd - dq
        integral = 0.1 * (past[0] + past[1])
        u_hand = 2.0 * (de1 + 3.0 * e1 - 0.5 * integral)
        u, s = c.step(s, 0.0, 0.1, _y(q, dq), _ref(qd, dqd))
        assert u[0, 0] == pytest.approx(u_hand, abs=1e-12)
        past = [u_hand, past[0]]


def test_pd_compensated_bias_and_delivered_input_hand_sequence():
    # As above, with a resting command u_0 = 1 and delivered-input limits [0.5, 1.5]:
    # u = u_0 + k_b e2, and the predictor integrates clip(u) - u_0 (the stored history
    # starts at u_0, an empty integral).
    c = PDCompensated(
        k_b=2.0, alpha=3.0, B=0.5, delay_s=0.2, dt=0.1, n_out=1, bias=1.0, u_min=0.5, u_max=1.5
    )
    s = c.init(1, 0.0, _y(0, 0), _ref(0, 0))
    seq = [
        (0.0, 0.0, 0.1, 0.0),
        (0.01, 0.2, 0.1, 0.0),
        (0.03, 0.1, 0.12, 0.1),
        (0.05, -0.3, 0.1, 0.0),
        (0.3, 0.5, 0.1, 0.0),
        (0.02, 0.0, 0.1, 0.0),
        (0.02, 0.0, 0.1, 0.0),
    ]
    past = [1.0, 1.0]  # u_{k-1}, u_{k-2} as commanded
    seen = []

    def delivered(u):
        return min(max(u, 0.5), 1.5)

    for q, dq, qd, dqd in seq:
        e1, de1 = qd - q, dqd - dq
        integral = 0.1 * ((delivered(past[0]) - 1.0) + (delivered(past[1]) - 1.0))
        u_hand = 1.0 + 2.0 * (de1 + 3.0 * e1 - 0.5 * integral)
        u, s = c.step(s, 0.0, 0.1, _y(q, dq), _ref(qd, dqd))
        assert u[0, 0] == pytest.approx(u_hand, abs=1e-12)
        seen.append(u_hand)
        past = [u_hand, past[0]]
    assert max(seen) > 1.5 and min(seen) < 0.5  # both limits were exercised


def test_pid_compensated_hand_sequence():
    # known "inertia" M = 2 (M^-1 = 0.5), d = 1 sample, k_a = 4, alpha1 = 1, alpha2 = 2.
    c = PIDCompensated(
        k_a=4.0,
        alpha1=1.0,
        alpha2=2.0,
        delay_s=0.1,
        dt=0.1,
        n_out=1,
        inertia=2.0,  # M = 2: M^-1 = 0.5
    )
    y0, r0 = _y(0.0, 0.0), _ref(0.1, 0.0)
    s = c.init(1, 0.0, y0, r0)
    e2_0 = 0.0 + 1.0 * 0.1
    seq = [(0.0, 0.0, 0.1, 0.0), (0.02, 0.1, 0.11, 0.05), (0.05, 0.2, 0.12, 0.0)]
    integral, u_prev, u_prev2 = 0.0, 0.0, 0.0  # u_{k-1}, u_{k-1-d}
    for q, dq, qd, dqd in seq:
        e2 = (dqd - dq) + 1.0 * (qd - q)
        integral += 0.1 * (2.0 * e2 + 0.5 * (u_prev2 - u_prev))
        u_hand = 4.0 * (e2 + integral) - 4.0 * e2_0
        u, s = c.step(s, 0.0, 0.1, _y(q, dq), _ref(qd, dqd))
        assert u[0, 0] == pytest.approx(u_hand, abs=1e-12)
        u_prev2, u_prev = u_prev, u_hand


def test_zero_assumed_delay_reduces_pd_comp_to_the_baseline():
    rng = np.random.default_rng(0)
    pdc = PDCompensated(k_b=[3.0, 1.0], alpha=[2.0, 4.0], B=np.eye(2), delay_s=0.0, n_out=2,
                        dt=1e-3)
    pd = pd_like_compensated(np.array([3.0, 1.0]), np.array([2.0, 4.0]), n_out=2, dt=1e-3)
    y0 = Measurement(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    r0 = np.zeros((5, 2))
    states = [c.init(1, 0.0, y0, r0) for c in (pdc, pd)]
    for _ in range(10):
        y = Measurement(rng.normal(size=(1, 2)), rng.normal(size=(1, 2)), np.zeros((1, 2)))
        ref = rng.normal(size=(5, 2))
        outs = []
        for i, c in enumerate((pdc, pd)):
            u, states[i] = c.step(states[i], 0.0, 1e-3, y, ref)
            outs.append(u)
        assert np.allclose(outs[0], outs[1])


def test_pid_like_compensated_gains():
    pid = pid_like_compensated(5.0, 2.0, 1.5, n_out=2, dt=1e-3)
    assert (pid.kp, pid.ki, pid.kd) == (5.0 * 3.5, 5.0 * 3.0, 5.0)


def test_pid_baseline_hand_sequence():
    c = PID(kp=2.0, ki=0.5, kd=0.1, dt=0.1)
    s = c.init(1, 0.0, _y(0, 0), _ref(0, 0))
    integ = 0.0
    for q, dq, qd, dqd in [(0.0, 0.0, 0.2, 0.1), (0.05, 0.1, 0.25, 0.1)]:
        e, de = qd - q, dqd - dq
        integ += 0.1 * e
        u, s = c.step(s, 0.0, 0.1, _y(q, dq), _ref(qd, dqd))
        assert u[0, 0] == pytest.approx(2.0 * e + 0.5 * integ + 0.1 * de)
    pd = PD(kp=2.0, kd=0.1, dt=0.1)
    u, _ = pd.step(pd.init(1, 0.0, _y(0, 0), _ref(0, 0)), 0.0, 0.1, _y(0.1, 0.0), _ref(0.3, 0.2))
    assert u[0, 0] == pytest.approx(2.0 * 0.2 + 0.1 * 0.2)


def test_conformance():
    from nmes.plants.two_link import TwoLinkParams

    for c in (
        PDCompensated(k_b=2.0, alpha=3.0, B=np.eye(2), delay_s=0.005, n_out=2, dt=1e-3),
        PIDCompensated(k_a=2.0, alpha1=1.0, alpha2=1.0, delay_s=0.005,
                       inertia=TwoLinkParams(), dt=1e-3),
        PD(kp=1.0, kd=1.0, n_out=2, dt=1e-3),
        PID(kp=1.0, ki=1.0, kd=1.0, n_out=2, dt=1e-3),
    ):
        assert check_controller(c)


def _run(ctrl, batch, q, dq, qd, dqd):
    """Drive a controller through given (T, B, n) measurement and reference sequences."""
    n = q.shape[2]
    ref0 = np.zeros((5, n))
    st = ctrl.init(batch, 0.0, Measurement(q[0], dq[0], np.full_like(q[0], np.nan)), ref0)
    out = []
    for k in range(q.shape[0]):
        ref = np.zeros((5, n))
        ref[0], ref[1] = qd[k], dqd[k]
        u, st = ctrl.step(st, k * ctrl.dt, ctrl.dt,
                          Measurement(q[k], dq[k], np.full_like(q[k], np.nan)), ref)
        out.append(np.array(u, copy=True))
    return np.array(out)  # (T, B, n)


@pytest.mark.parametrize("kind", ["pd", "pid"])
def test_per_member_assumed_delay_and_B_equal_members_alone(kind):
    # Tables 5-2 / 5-3 run their mismatch settings as one batch: member b with its own
    # assumed delay (and, for the PD, its own B) must give exactly what it gives alone.
    rng = np.random.default_rng(3)
    T, n = 60, 2
    delays = np.array([0.0, 0.004, 0.01, 0.007])
    Bs = np.array([np.eye(2) * s + 0.1 for s in (0.5, 1.0, 2.0, 0.25)])
    q, dq = rng.normal(size=(T, 4, n)), rng.normal(size=(T, 4, n))
    qd, dqd = rng.normal(size=(T, n)), rng.normal(size=(T, n))
    from nmes.plants.two_link import TwoLinkParams

    def make(d, B):
        if kind == "pd":
            return PDCompensated(k_b=np.array([3.0, 2.0]), alpha=4.0, B=B, delay_s=d, dt=1e-3)
        return PIDCompensated(k_a=np.array([3.0, 2.0]), alpha1=4.0, alpha2=1.5, delay_s=d,
                              inertia=TwoLinkParams(), dt=1e-3)

    together = _run(make(delays, Bs), 4, q, dq, qd, dqd)
    for b in range(4):
        alone = _run(make(float(delays[b]), Bs[b]), 1, q[:, b:b + 1], dq[:, b:b + 1], qd, dqd)
        np.testing.assert_allclose(together[:, b], alone[:, 0], rtol=1e-12, atol=1e-12)
    # and the members do differ, so the comparison is not vacuous
    assert np.abs(together[:, 1] - together[:, 2]).max() > 1e-3


def test_per_member_delay_shape_is_checked():
    c = PDCompensated(k_b=1.0, alpha=1.0, B=1.0, delay_s=np.array([0.01, 0.02]), dt=1e-3)
    with pytest.raises(ValueError, match=r"controller.delay_s.*shape \(3,\)"):
        c.init(3, 0.0, Measurement(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2))),
               np.zeros((5, 2)))


# ------------------------------------------------- discretisation of the finite integrals


def test_pd_compensated_implicit_hand_sequence():
    # d = 2, dt = 0.1, k_b = 2, alpha = 3, B = 0.5: the trapezoid over (t - tau, t],
    # dt (u_k/2 + u_{k-1} + u_{k-2}/2), solved for u_k:
    # u_k (1 + k_b B dt / 2) = k_b (e1' + alpha e1 - B dt (u_{k-1} + u_{k-2}/2)).
    c = PDCompensated(k_b=2.0, alpha=3.0, B=0.5, delay_s=0.2, dt=0.1, n_out=1,
                      discretisation="implicit")
    s = c.init(1, 0.0, _y(0, 0), _ref(0, 0))
    past = [0.0, 0.0]
    for q, dq, qd, dqd in [(0.0, 0.0, 0.1, 0.0), (0.01, 0.2, 0.1, 0.0), (0.03, 0.1, 0.12, 0.1)]:
        e = (dqd - dq) + 3.0 * (qd - q)
        u_hand = 2.0 * (e - 0.5 * 0.1 * (past[0] + 0.5 * past[1])) / (1.0 + 2.0 * 0.5 * 0.1 / 2)
        u, s = c.step(s, 0.0, 0.1, _y(q, dq), _ref(qd, dqd))
        assert u[0, 0] == pytest.approx(u_hand, abs=1e-12)
        # the solved u_k satisfies the implicit equation itself
        integral = 0.1 * (u_hand / 2 + past[0] + past[1] / 2)
        assert u_hand == pytest.approx(2.0 * (e - 0.5 * integral), abs=1e-12)
        past = [u_hand, past[0]]


def test_pid_compensated_implicit_hand_sequence():
    # M^-1 = 0.5, d = 1, dt = 0.1, k_a = 4, alpha1 = 1, alpha2 = 2; integrand
    # f_k = alpha2 e2_k + M^-1 (u_{k-1} - u_k), integral by the trapezoid rule.
    c = PIDCompensated(k_a=4.0, alpha1=1.0, alpha2=2.0, delay_s=0.1, dt=0.1, n_out=1,
                       inertia=2.0,
                       discretisation="implicit")
    s = c.init(1, 0.0, _y(0.0, 0.0), _ref(0.1, 0.0))
    e2_0, integral, f_prev, u_prev = 0.1, 0.0, 0.0, 0.0
    for q, dq, qd, dqd in [(0.0, 0.0, 0.1, 0.0), (0.02, 0.1, 0.11, 0.05), (0.05, 0.2, 0.12, 0.0)]:
        e2 = (dqd - dq) + (qd - q)
        # u = 4 (e2 + I + 0.05 (2 e2 + 0.5 u_prev - 0.5 u + f_prev)) - 4 e2_0, solved for u
        u_hand = (4.0 * (e2 + integral + 0.05 * (2 * e2 + 0.5 * u_prev + f_prev)) - 4 * e2_0) \
            / (1.0 + 4.0 * 0.05 * 0.5)
        u, s = c.step(s, 0.0, 0.1, _y(q, dq), _ref(qd, dqd))
        assert u[0, 0] == pytest.approx(u_hand, abs=1e-12)
        f = 2 * e2 + 0.5 * (u_prev - u_hand)
        integral += 0.05 * (f + f_prev)
        f_prev, u_prev = f, u_hand


def _impulse_response(c, steps, n=1):
    """The predictor's own loop: a unit error at k = 0 only, measurements held at zero."""
    st = c.init(1, 0.0, Measurement(np.zeros((1, n)), np.zeros((1, n)), np.zeros((1, n))),
                np.zeros((5, n)))
    out = []
    for k in range(steps):
        ref = np.zeros((5, n))
        ref[1] = 1.0 if k == 0 else 0.0
        u, st = c.step(st, 0.0, c.dt, Measurement(np.zeros((1, n)), np.zeros((1, n)),
                                                  np.zeros((1, n))), ref)
        out.append(u[0, 0])
    return np.array(out)


@pytest.mark.parametrize("c_gain", [1.279, 2.56])
def test_implicit_form_is_stable_where_the_explicit_is_not(c_gain):
    # c = lambda(k_b B dt) = 1.279 is the old 100 ms gain set's; d = 100 samples.
    d = 100
    explicit = np.abs(np.roots(np.r_[1.0, np.full(d, c_gain)])).max()
    implicit = np.abs(np.roots(np.r_[1.0 + c_gain / 2, np.full(d - 1, c_gain),
                                     c_gain / 2])).max()
    assert explicit > 1.005 and implicit < 1.0
    if c_gain == 1.279:
        assert explicit == pytest.approx(1.00567, abs=1e-5)
    # and the controllers behave as their polynomials say (k_b = c / (B dt))
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ex = PDCompensated(k_b=c_gain / 1e-3, alpha=0.0, B=1.0, delay_s=0.1, n_out=1, dt=1e-3)
        im = PDCompensated(k_b=c_gain / 1e-3, alpha=0.0, B=1.0, delay_s=0.1, n_out=1,
                           discretisation="implicit", dt=1e-3)
        with np.errstate(over="ignore", invalid="ignore"):
            ue, ui = _impulse_response(ex, 1500), _impulse_response(im, 1500)
    late = np.abs(ue[-200:])
    assert not np.all(np.isfinite(late)) or late.max() > 10 * np.abs(ue[:200]).max()  # grows
    assert np.abs(ui[200:]).max() <= np.abs(ui[:200]).max()  # does not grow


def test_pd_own_loop_has_no_root_at_one():
    # p(z) = z^d + c (z^(d-1) + ... + 1) has p(1) = 1 + c d: z = 1 is not a root
    d, c_gain = 100, 1.279
    assert np.abs(np.roots(np.r_[1.0, np.full(d, c_gain)]) - 1.0).min() > 1e-3
    assert np.polyval(np.r_[1.0, np.full(d, c_gain)], 1.0) == pytest.approx(1 + c_gain * d)


def test_explicit_form_warns_when_lambda_max_reaches_one():
    from nmes.controllers.predictor import ExplicitSumUnstable

    y0 = Measurement(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)))
    r0 = np.zeros((5, 1))
    big = PDCompensated(k_b=1100.0, alpha=1.0, B=1.0, delay_s=0.1, n_out=1, dt=1e-3)  # c = 1.1
    assert big.own_loop_gain() == pytest.approx(1.1)
    with pytest.warns(ExplicitSumUnstable, match=r"controller.k_b: lambda_max = 1.1 >= 1"):
        big.init(1, 0.0, y0, r0)
    pid = PIDCompensated(k_a=2000.0, alpha1=1.0, alpha2=1.0, delay_s=0.1, n_out=1,
                         inertia=2.0, dt=1e-3)
    with pytest.warns(ExplicitSumUnstable, match=r"controller.k_a: lambda_max = 1 >= 1"):
        pid.init(1, 0.0, y0, r0)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning: below 1, implicit, or no delay
        PDCompensated(k_b=900.0, alpha=1.0, B=1.0, delay_s=0.1, n_out=1,
                      dt=1e-3).init(1, 0.0, y0, r0)
        PDCompensated(k_b=1100.0, alpha=1.0, B=1.0, delay_s=0.1, n_out=1,
                      discretisation="implicit", dt=1e-3).init(1, 0.0, y0, r0)
        PDCompensated(k_b=1100.0, alpha=1.0, B=1.0, delay_s=0.0, n_out=1,
                      dt=1e-3).init(1, 0.0, y0, r0)


def test_unknown_discretisation_is_refused():
    with pytest.raises(ValueError, match=r"controller.discretisation: must be one of "
                                         r"explicit, implicit \(got 'euler'\)"):
        PDCompensated(k_b=1.0, alpha=1.0, B=1.0, delay_s=0.1, discretisation="euler", dt=1e-3)


def _random_inputs(seed: int, T: int, members: int = 4, n: int = 2):
    """Measured (q, q') per member and the reference (q_d, q_d'): standard normals."""
    rng = np.random.default_rng(seed)
    q, dq = rng.normal(size=(T, members, n)), rng.normal(size=(T, members, n))
    return q, dq, rng.normal(size=(T, n)), rng.normal(size=(T, n))


@pytest.mark.parametrize("kind", ["pd", "pid"])
def test_implicit_per_member_delays_equal_members_alone(kind):
    T = 40
    delays = np.array([0.0, 0.004, 0.01, 0.001])
    q, dq, qd, dqd = _random_inputs(4, T)
    from nmes.plants.two_link import TwoLinkParams

    def make(d):
        if kind == "pd":
            return PDCompensated(k_b=np.array([30.0, 20.0]), alpha=4.0,
                                 B=np.array([[1.5, 0.2], [0.2, 0.8]]),
                                 delay_s=d, dt=1e-3, discretisation="implicit")
        return PIDCompensated(k_a=np.array([30.0, 20.0]), alpha1=4.0, alpha2=1.5, delay_s=d,
                              inertia=TwoLinkParams(), dt=1e-3,
                              discretisation="implicit")

    together = _run(make(delays), 4, q, dq, qd, dqd)
    for b in range(4):
        alone = _run(make(float(delays[b])), 1, q[:, b:b + 1], dq[:, b:b + 1], qd, dqd)
        np.testing.assert_allclose(together[:, b], alone[:, 0], rtol=1e-12, atol=1e-12)
    # with no assumed delay the implicit PD is the traditional PD
    if kind == "pd":
        base = pd_like_compensated(np.array([30.0, 20.0]), 4.0, n_out=2, dt=1e-3)
        np.testing.assert_allclose(together[:, 0], _run(base, 1, q[:, :1], dq[:, :1], qd,
                                                        dqd)[:, 0], atol=1e-12)


@pytest.mark.parametrize("kind", ["pd", "pid"])
def test_history_ring_equals_the_shift_register_over_many_windows(kind):
    # The laws keep their past commands in a ring (and the PD its window sum running,
    # summed afresh every d ticks); the test suite's reference shifts the whole history
    # and sums it every tick. Members with different assumed delays (0, 3, 7, 11
    # samples), a bias outside the delivered-input limits and commands that hit both
    # limits, over 40 windows of the longest delay.
    from nmes.plants.two_link import TwoLinkParams
    from oracle import predictor as ref_pred

    T = 440
    delays = np.array([0.0, 0.003, 0.007, 0.011])
    q, dq, qd, dqd = _random_inputs(11, T)
    if kind == "pd":
        kw = dict(k_b=np.array([3.0, 2.0]), alpha=4.0, B=np.eye(2) * 40.0, delay_s=delays,
                  bias=np.array([2.5, -0.2]), u_min=-2.0, u_max=2.0, dt=1e-3)
        ours, theirs = PDCompensated(**kw), ref_pred.PDCompensated(**kw)
    else:
        kw = dict(k_a=np.array([3.0, 2.0]), alpha1=4.0, alpha2=1.5, delay_s=delays, dt=1e-3)
        ours = PIDCompensated(inertia=TwoLinkParams(), **kw)
        theirs = ref_pred.PIDCompensated(inverse_inertia=ours.inverse_inertia, **kw)
    got, want = _run(ours, 4, q, dq, qd, dqd), _run(theirs, 4, q, dq, qd, dqd)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    if kind == "pd":  # the limits and the compensation were both exercised
        assert np.abs(got).max() > 2.0 and np.abs(got[:, 3] - got[:, 0]).max() > 1e-2


@pytest.mark.parametrize("B, n, says", [
    (np.eye(3), 2, "got shape (3, 3)"),
    (np.ones(2), 2, "got shape (2,)"),
    ([[1.0, 2.0], [3.0]], 2, "got rows of unequal length"),
    (np.eye(2), 1, "a 1 x 1 matrix (the plant has 1 input)"),
    (np.full((2, 2), np.nan), 2, "must be finite"),
])
def test_pd_compensated_refuses_a_B_of_the_wrong_shape(B, n, says):
    from nmes.errors import ConfigError

    with pytest.raises(ConfigError, match=r"^controller\.B: ") as err:
        PDCompensated(k_b=1.0, alpha=1.0, B=B, delay_s=0.01, dt=1e-3, n_out=n)
    assert says in str(err.value)


@pytest.mark.parametrize("B", [2.0, np.eye(2), np.stack([np.eye(2)] * 3)])
def test_pd_compensated_takes_a_number_a_matrix_or_one_per_member(B):
    c = PDCompensated(k_b=1.0, alpha=1.0, B=B, delay_s=0.01, dt=1e-3, n_out=2)
    assert c.gains(3).shape[1] == 3
