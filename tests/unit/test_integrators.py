import numpy as np
import pytest

from nmes.sim.integrators import rk4_step, substeps_per_sample


def _integrate(h, T=2.0):
    # Damped oscillator x'' + 0.4 x' + 4 x = 0 with a closed-form solution.
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])

    def f(t, x):
        return x @ A.T

    x = np.array([[1.0, 0.0]])
    n = int(round(T / h))
    for k in range(n):
        x = rk4_step(f, k * h, x, h)
    wd = np.sqrt(4.0 - 0.04)
    exact = np.exp(-0.2 * T) * (np.cos(wd * T) + 0.2 / wd * np.sin(wd * T))
    return abs(x[0, 0] - exact)


def test_rk4_measured_order_is_four():
    hs = [0.1, 0.05, 0.025, 0.0125]
    errs = [_integrate(h) for h in hs]
    orders = [np.log2(errs[i] / errs[i + 1]) for i in range(len(hs) - 1)]
    assert all(abs(o - 4.0) <= 0.3 for o in orders), orders


def test_substeps_integer_multiple_rule():
    assert substeps_per_sample(1e-3, 1e-3) == 1
    assert substeps_per_sample(1e-3, 2.5e-4) == 4
    with pytest.raises(ValueError, match="integer multiple"):
        substeps_per_sample(1e-3, 3e-4)
    with pytest.raises(ValueError, match="dt_s"):
        substeps_per_sample(0.0, 1e-3)
