"""The fit's damped Gauss-Newton polish, on a residual whose minimum is known."""

import numpy as np

from nmes.identification.fit import _levenberg_marquardt


def _problem():
    # r(z) = A z - b + a curved term in z0 z1, with two correlated columns (a valley like
    # k1-k3's) and data a small misfit away from a point (residuals at the noise, as in a
    # fit to recordings)
    rng = np.random.default_rng(5)
    A = rng.normal(size=(40, 3))
    A[:, 1] = A[:, 0] + 0.3 * rng.normal(size=40)
    b = A @ np.array([0.3, -0.2, 0.4]) + 0.01 * rng.normal(size=40)

    def resid(Z):
        Z = np.atleast_2d(Z)
        return Z @ A.T - b[None, :] + 0.05 * (Z[:, :1] * Z[:, 1:2])

    return A, b, resid


def test_a_fixed_parameter_stays_and_the_rest_reach_the_conditional_minimum():
    A, b, resid = _problem()
    lo, hi = np.full(3, -1e3), np.full(3, 1e3)
    z0 = np.array([0.5, -0.5, 0.7])
    z, cost, steps = _levenberg_marquardt(resid, z0, lo, hi, 200, fixed=2)
    assert z[2] == 0.7 and steps > 0
    # the conditional minimum over the free coordinates, solved tightly by scipy
    from scipy.optimize import least_squares

    exact = least_squares(lambda v: resid(np.array([v[0], v[1], 0.7]))[0], z0[:2],
                          xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert cost <= exact.cost * (1.0 + 1e-6), (cost, exact.cost)
    np.testing.assert_allclose(z[:2], exact.x, rtol=1e-3)
    # and the free polish moves the third coordinate too, to a lower cost still
    z_all, cost_all, _ = _levenberg_marquardt(resid, z0, lo, hi, 200)
    assert z_all[2] != 0.7 and cost_all < cost
