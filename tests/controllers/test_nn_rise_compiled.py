"""NN+RISE: the compiled law equals the numpy reference (tests/oracle), and stays pure.

On the projection boundary (||theta||^2 == bound to rounding) the two forms may take
different branches of the projection after a last-bit difference in the norm, so the
one-step comparisons use weights clearly inside or clearly outside the balls.
"""

import numpy as np
import pytest

import oracle
from nmes.controllers.base import Measurement
from nmes.controllers.nn_rise import NNRise, NNRiseState
from nmes.controllers.rise import RiseState
from oracle.nn_rise import update_numpy


@pytest.mark.parametrize("radius", [0.3, 3.0])  # inside / outside the balls
@pytest.mark.parametrize("B", [1, 3])
def test_one_update_equals_numpy(radius, B):
    W_B, U_B = 3.0, 20.0
    c = NNRise(ks=4.0, beta=1.0, alpha1=2.0, alpha2=2.0, dt=0.01, gamma1=1e3, gamma2=1e2,
               W_B=W_B, U_B=U_B)
    rng = np.random.default_rng(int(radius * 10) + B)
    for _ in range(30):
        W = rng.normal(0, 1, (B, 26, 1))
        U = rng.normal(0, 1, (B, 4, 25))
        W *= np.sqrt(radius * W_B / np.einsum("bij,bij->b", W, W))[:, None, None]
        U *= np.sqrt(radius * U_B / np.einsum("bij,bij->b", U, U))[:, None, None]
        ref = rng.normal(0, 2, (5, 1))
        y = Measurement(rng.normal(0, 1, (B, 1)), rng.normal(0, 1, (B, 1)),
                        np.full((B, 1), np.nan))
        e2 = (ref[1] - y.dq) + 2.0 * (ref[0] - y.q)
        s = NNRiseState(RiseState(np.zeros((B, 1)), np.zeros((B, 1))), W.copy(), U.copy())
        u, s_new = c.step(s, 0.0, 0.01, y, ref)
        assert np.array_equal(s.W, W) and np.array_equal(s.U, U)  # inputs not written
        f_hat, W_want, U_want = update_numpy(W, U, ref, e2, 0.01, 1e3, 1e2, W_B, U_B)
        mu = 5.0 * e2  # (ks + 1)(e2 - e2(0)) + nu with e2(0) = nu = 0
        np.testing.assert_allclose(u, f_hat + mu, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s_new.W, W_want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s_new.U, U_want, rtol=1e-12, atol=1e-12)


def test_step_equals_the_reference_over_a_trial_and_is_pure():
    c = NNRise(ks=np.array([[4.0], [6.0]]), beta=1.0, alpha1=np.array([[2.0], [3.0]]),
               alpha2=2.0, dt=1e-3, gamma1=50.0, gamma2=0.5)
    ref_c = oracle.controller(c)
    rng = np.random.default_rng(3)
    ys = [Measurement(rng.normal(0.4, 0.2, (2, 1)), rng.normal(0, 1, (2, 1)),
                      np.full((2, 1), np.nan)) for _ in range(200)]
    refs = [rng.normal(0, 1, (5, 1)) for _ in range(200)]

    def trial(ctrl):
        s = ctrl.init(2, 0.0, ys[0], refs[0])
        us = []
        for y, r in zip(ys, refs):
            leaves = [s.W.copy(), s.U.copy(), s.rise.nu.copy()]
            u, s_new = ctrl.step(s, 0.0, ctrl.dt, y, r)
            assert np.array_equal(s.W, leaves[0]) and np.array_equal(s.U, leaves[1])
            assert np.array_equal(s.rise.nu, leaves[2])
            us.append(u)
            s = s_new
        return np.concatenate(us), s

    u_fast, s_fast = trial(c)
    assert np.abs(s_fast.W).max() > 1e-3  # the network learned something
    u_np, s_np = trial(ref_c)
    np.testing.assert_allclose(u_fast, u_np, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(s_fast.W, s_np.W, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(s_fast.U, s_np.U, rtol=1e-10, atol=1e-10)
