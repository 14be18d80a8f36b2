"""The engine's input delay line: a delay of d samples shifts the held input by d."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from examples.oscillator import OffsetP, Oscillator
from nmes.signals.references import SumOfSines
from nmes.sim.integrators import input_delay_samples
from nmes.sim.loop import simulate

DT = 1e-3
REF = SumOfSines(offset=0.2, amplitudes=(0.5, 0.2), omegas=(7.0, 23.0))


def _run(ds, n, kp):
    B = len(ds)
    return simulate(Oscillator(k=np.linspace(2.0, 6.0, B)), OffsetP(kp=kp, u0=0.3, dt=DT), REF,
                    dt=DT, duration_s=n * DT, input_delay_s=np.asarray(ds) * DT, batch=B)


@settings(max_examples=60, deadline=None)
@given(
    ds=st.lists(st.integers(min_value=0, max_value=30), min_size=1, max_size=4),
    n=st.integers(min_value=1, max_value=80),
    kp=st.floats(0.5, 20.0),
)
def test_each_subject_is_shifted_by_its_own_delay(ds, n, kp):
    res = _run(ds, n, kp)
    for b, d in enumerate(ds):
        expected = np.concatenate([np.zeros(min(d, n)), res.u_cmd[b, : max(n - d, 0), 0]])
        np.testing.assert_array_equal(res.u_applied[b, :, 0], expected)


def test_delay_samples_rounds_to_nearest_sample():
    assert input_delay_samples(0.070, 1e-3) == 70
    assert input_delay_samples(0.0764, 1e-3) == 76
    assert input_delay_samples(0.0, 1e-3) == 0
