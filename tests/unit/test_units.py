"""Durations in whole samples: rounded half to even, the same for a number and an array,
and refused in one line when negative, non-finite or too many to count."""

import numpy as np
import pytest

from nmes.units import whole_samples


def test_a_number_and_an_array_round_alike():
    secs = [0.0, 0.07, 0.0765, 0.0005, 0.0015, 0.0025, 2, 5]
    want = [0, 70, 76, 0, 2, 2, 2000, 5000]  # 0.5 and 2.5 samples round to even
    assert [whole_samples(s, 1e-3, "x") for s in secs] == want
    assert whole_samples(np.array(secs, dtype=float), 1e-3, "x").tolist() == want
    assert type(whole_samples(0.07, 1e-3, "x")) is int


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), np.array([0.1, -1.0])])
def test_negative_or_non_finite_is_refused(bad):
    with pytest.raises(ValueError, match=r"^sim.input_delay_s: must be finite numbers >= 0"):
        whole_samples(bad, 1e-3, "sim.input_delay_s")


@pytest.mark.parametrize("big", [1e300, np.array([0.1, 1e300])])
def test_more_samples_than_can_be_counted_is_refused(big):
    with pytest.raises(ValueError, match="more samples of 0.001 s than can be counted"):
        whole_samples(big, 1e-3, "sim.input_delay_s")
