"""The kernels' vectorisable exp, sin, arctan, tanh agree with numpy to about an ulp."""

import numpy as np
import pytest

from nmes.engine import vmath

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


@pytest.mark.parametrize("name", list(CASES) + ["cos"])
def test_compiled_form_equals_python_form(name):
    import numba as nb

    from nmes.engine import jit

    law = getattr(jit.FAST_NP, name)  # inlined into compiled callers only (no wrapper)

    @nb.njit
    def each(xs):
        out = np.empty_like(xs)
        for i in range(xs.size):
            out[i] = law(xs[i])
        return out

    xs = CASES[name if name != "cos" else "sin"][1][:300]
    got = each(np.ascontiguousarray(xs, dtype=float))
    ref = np.array([getattr(vmath, name)(np.float64(x)) for x in xs])
    np.testing.assert_allclose(got, ref, rtol=4.5e-16, atol=1e-300)


def test_cos_within_two_ulp_of_numpy():
    xs = np.concatenate([RNG.uniform(-4, 4, 2000), RNG.uniform(-1e4, 1e4, 500)])
    got = np.array([vmath.cos(np.float64(x)) for x in xs])
    ref = np.cos(xs)
    fin = np.abs(ref) > 1e-12
    ulp = np.abs(got[fin] - ref[fin]) / np.spacing(np.abs(ref[fin]))
    assert ulp.max() <= 2.0
