"""NN+RISE: the compiled weight update equals the numpy reference, and stays pure.

On the projection boundary (||theta||^2 == bound to rounding) the two forms may take
different branches of the projection after a last-bit difference in the norm, so the
one-step comparisons use weights clearly inside or clearly outside the balls and the
trial comparison keeps the default bounds (inactive there).
"""

import numpy as np
import pytest

from nmes.controllers import nn_rise
from nmes.controllers.base import Measurement
from nmes.controllers.nn_rise import NNRise, update_loops, update_numpy

numba = pytest.importorskip("numba")


@pytest.mark.parametrize("radius", [0.3, 3.0])  # inside / outside the balls
@pytest.mark.parametrize("B", [1, 3])
def test_one_update_compiled_equals_numpy(radius, B):
    W_B, U_B = 3.0, 20.0
    rng = np.random.default_rng(int(radius * 10) + B)
    fn = nn_rise._compiled_update()
    for _ in range(30):
        W = rng.normal(0, 1, (B, 26, 1))
        U = rng.normal(0, 1, (B, 4, 25))
        W *= np.sqrt(radius * W_B / np.einsum("bij,bij->b", W, W))[:, None, None]
        U *= np.sqrt(radius * U_B / np.einsum("bij,bij->b", U, U))[:, None, None]
        ref = rng.normal(0, 2, (5, 1))
        e2 = rng.normal(0, 2, (B, 1))
        W0, U0 = W.copy(), U.copy()
        want = update_numpy(W, U, ref, e2, 0.01, 1e3, 1e2, W_B, U_B)
        for update in (fn, update_loops):
            got = update(W, U, ref, e2, 0.01, 1e3, 1e2, W_B, U_B)
            assert np.array_equal(W, W0) and np.array_equal(U, U0)  # inputs not written
            for g, w in zip(got, want):
                assert g.shape == w.shape
                np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)


def test_step_compiled_and_numpy_agree_over_a_trial_and_are_pure(monkeypatch):
    c = NNRise(
        ks=np.array([[4.0], [6.0]]),
        beta=1.0,
        alpha1=np.array([[2.0], [3.0]]),
        alpha2=2.0,
        dt=1e-3,
        gamma1=50.0,
        gamma2=0.5,
    )
    rng = np.random.default_rng(3)
    ys = [
        Measurement(rng.normal(0.4, 0.2, (2, 1)), rng.normal(0, 1, (2, 1)), np.full((2, 1), np.nan))
        for _ in range(200)
    ]
    refs = [rng.normal(0, 1, (5, 1)) for _ in range(200)]

    def trial():
        s = c.init(2, 0.0, ys[0], refs[0])
        us = []
        for y, r in zip(ys, refs):
            leaves = [s.W.copy(), s.U.copy(), s.rise.nu.copy()]
            u, s_new = c.step(s, 0.0, c.dt, y, r)
            assert np.array_equal(s.W, leaves[0]) and np.array_equal(s.U, leaves[1])
            assert np.array_equal(s.rise.nu, leaves[2])
            us.append(u)
            s = s_new
        return np.concatenate(us), s

    u_fast, s_fast = trial()
    assert np.abs(s_fast.W).max() > 1e-3  # the network learned something
    monkeypatch.setattr(nn_rise, "_COMPILED", [None])  # as without numba
    u_np, s_np = trial()
    np.testing.assert_allclose(u_fast, u_np, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s_fast.W, s_np.W, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s_fast.U, s_np.U, rtol=1e-12, atol=1e-12)
