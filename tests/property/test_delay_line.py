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


@settings(max_examples=100, deadline=None)
@given(
    ds=st.lists(st.integers(min_value=0, max_value=30), min_size=1, max_size=4),
    n=st.integers(min_value=1, max_value=80),
    seed=st.integers(min_value=0, max_value=2**31),
)
def test_per_subject_delays_shift_each_subject_by_its_own_d(ds, n, seed):
    B = len(ds)
    sig = np.random.default_rng(seed).normal(size=(n, B, 1))
    line = DelayLine(np.array(ds), (B, 1))
    out = np.array([line.push(s).copy() for s in sig])
    for b, d in enumerate(ds):
        expected = np.concatenate([np.zeros(min(d, n)), sig[: max(n - d, 0), b, 0]])
        np.testing.assert_array_equal(out[:, b, 0], expected)
