import numpy as np
import pytest

from nmes.signals.sensors import EncoderSensor
from nmes.stimulation import Stimulation


def test_pulse_ticks_at_30_hz():
    s = Stimulation(frequency_hz=30.0)
    ticks = s.pulse_ticks(1000, 1e-3)
    idx = np.flatnonzero(ticks)
    assert len(idx) == 30  # 30 pulses in one second
    # Pulse k falls at k/30 s: the tick at or just after it.
    np.testing.assert_array_equal(idx, np.ceil(np.arange(30) / 30 * 1000 - 1e-6).astype(int))


def test_clamp_lower_limit_and_cap_and_no_negative_stimulation():
    s = Stimulation(lower=10.0, upper=60.0)
    out = s.clamp(np.array([-20.0, 0.0, 5.0, 35.0, 100.0, np.nan]))
    np.testing.assert_array_equal(out, [10.0, 10.0, 10.0, 35.0, 60.0, 10.0])
    with pytest.raises(ValueError):
        Stimulation(lower=50.0, upper=10.0)


def test_encoder_quantises_and_differentiates():
    enc = EncoderSensor(counts_per_rev=4096, velocity_cutoff_hz=1e6)
    res = 2 * np.pi / 4096
    q0 = np.array([[0.3]])
    st = enc.init(1, q0)
    y, st = enc.read(st, np.array([[0.3 + 10.4 * res]]), None, None, None, 1e-3)
    assert (y.q[0, 0] / res) == pytest.approx(np.round(0.3 / res) + 10)
    # Nearly unfiltered velocity = the backward difference of quantised angles.
    assert y.dq[0, 0] == pytest.approx(10 * res / 1e-3, rel=1e-3)
    assert np.isnan(y.ddq[0, 0])  # no acceleration unless asked for
