import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from nmes.sim.delay import DelayLine, delay_samples


@settings(max_examples=200, deadline=None)
@given(
    d=st.integers(min_value=0, max_value=40),
    n=st.integers(min_value=1, max_value=120),
    batch=st.integers(min_value=1, max_value=3),
    seed=st.integers(min_value=0, max_value=2**31),
    initial=st.floats(-5, 5),
)
def test_delay_line_shifts_by_d(d, n, batch, seed, initial):
    sig = np.random.default_rng(seed).normal(size=(n, batch, 1))
    line = DelayLine(d, (batch, 1), initial=initial)
    out = np.array([line.push(s).copy() for s in sig])
    expected = np.concatenate([np.full((min(d, n), batch, 1), initial), sig[: max(n - d, 0)]])
    np.testing.assert_array_equal(out, expected)


def test_delay_samples_rounds_to_nearest_sample():
    assert delay_samples(0.070, 1e-3) == 70
    assert delay_samples(0.0764, 1e-3) == 76
    assert delay_samples(0.0, 1e-3) == 0
