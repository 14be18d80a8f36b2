"""The kernels' vectorisable exp, sin, arctan, tanh agree with numpy to about an ulp."""

import numpy as np
import pytest

from nmes.batch import kernel as K
from nmes.batch import vmath

RNG = np.random.default_rng(0)
CASES = {
    "exp": (np.exp, np.concatenate([RNG.uniform(-50, 50, 2000), RNG.uniform(-740, 709, 500),
                                    [0.0, 1e-300, -1e-300, 709.78, -745.0, 800.0, -800.0]])),
    "sin": (np.sin, np.concatenate([RNG.uniform(-4, 4, 2000), RNG.uniform(-1e4, 1e4, 500),
                                    [0.0, -0.0, np.pi, np.pi / 2]])),
    "arctan": (np.arctan, np.concatenate([RNG.uniform(-4, 4, 2000), RNG.standard_cauchy(500),
                                          [0.0, 0.66, 2.4142135623730951, 1e300, -np.inf]])),
    "tanh": (np.tanh, np.concatenate([RNG.uniform(-4, 4, 2000), RNG.uniform(-1e-3, 1e-3, 500),
                                      [0.0, 0.625, -0.625, 40.0, -40.0, np.inf]])),
}


@pytest.mark.parametrize("name", list(CASES))
def test_python_form_within_two_ulp_of_numpy(name):
    ref_fn, xs = CASES[name]
    got = np.array([getattr(vmath, name)(np.float64(x)) for x in xs])
    ref = ref_fn(xs)
    fin = np.isfinite(ref) & (np.abs(ref) > 1e-300)
    ulp = np.abs(got[fin] - ref[fin]) / np.spacing(np.abs(ref[fin]))
    assert ulp.max() <= 2.0, (name, ulp.max())
    np.testing.assert_array_equal(got[~fin & (ref == 0)], ref[~fin & (ref == 0)])
    inf = np.isinf(ref)
    np.testing.assert_array_equal(got[inf], ref[inf])


@pytest.mark.skipif(not K.HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("name", list(CASES))
def test_compiled_form_equals_python_form(name):
    fn = getattr(K._COMPILED["np"], name)
    xs = CASES[name][1][:300]
    got = np.array([fn(float(x)) for x in xs])
    ref = np.array([getattr(vmath, name)(np.float64(x)) for x in xs])
    np.testing.assert_allclose(got, ref, rtol=4.5e-16, atol=1e-300)


@pytest.mark.skipif(not K.HAVE_NUMBA, reason="numba not installed")
def test_scalar_derivative_equals_knee_kernel_rhs():
    from nmes.plants import knee_kernel as kk
    from nmes.plants.knee import KneePlant

    d = K._COMPILED["derivative"]
    rng = np.random.default_rng(1)
    P = KneePlant(calcium=True, fatigue=True).packed(1)[:, 0]
    for calcium, fatigue in ((False, False), (True, False), (True, True)):
        for _ in range(20):
            x = np.array([rng.uniform(-0.4, 1.4), rng.uniform(-3, 3), rng.uniform(0, 1),
                          rng.uniform(0.2, 1)])
            u, w, t = rng.uniform(0, 90), rng.normal(), rng.uniform(0, 30)
            out = np.zeros(4)
            kk._rhs(t, x, u, w, P, calcium, fatigue, out)
            got = d(t, x[0], x[1], x[2], x[3], u, w, tuple(P), calcium, fatigue)
            np.testing.assert_allclose(got, out, rtol=1e-13, atol=1e-13)


def test_calcium_and_fatigue_helpers_equal_rhs():
    from nmes.plants import knee_kernel as kk
    from nmes.plants.knee import KneePlant

    rng = np.random.default_rng(2)
    P = KneePlant(calcium=True, fatigue=True).packed(1)[:, 0]
    for _ in range(20):
        x = np.array([0.5, 0.1, rng.uniform(0, 1), rng.uniform(0.2, 1)])
        u = rng.uniform(0, 90)
        out = np.zeros(4)
        kk._rhs(0.0, x, u, 0.0, P, True, True, out)
        assert kk.calcium_rate(x[2], u, P) == out[2]
        assert kk.fatigue_rate(x[2], x[3], P) == out[3]
