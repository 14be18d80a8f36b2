"""The noise floor that decides whether a refined fit is a local minimum."""

import numpy as np

from nmes.identification.fit import noise_floor
from nmes.identification.protocols import simulate_recording
from nmes.identification.recordings import Recording


def _rec(q, dt=0.001):
    return Recording(name="r", dt=dt, q=q, amplitude=np.zeros_like(q), frequency_hz=30.0)


def test_white_noise_on_a_swing_is_recovered():
    # a damped 1.5 Hz swing of 0.4 rad plus 1e-3 rad of white noise, 20 s at 1 kHz:
    # the swing adds (2 pi 1.5)^2 0.4 dt^2 = 3.6e-5 rad to the second differences, noise
    # sqrt(6) 1e-3: the estimate is the noise to about 1 %
    rng = np.random.default_rng(3)
    t = np.arange(20_000) * 0.001
    q = 0.4 * np.exp(-t / 5) * np.cos(2 * np.pi * 1.5 * t) + 1e-3 * rng.standard_normal(t.size)
    assert abs(noise_floor([_rec(q)]) / 1e-3 - 1.0) < 0.02


def test_protocol_recordings_give_the_encoders_noise():
    """0.05 deg of sensor noise and the encoder's quantisation: the floor the recovery
    study's converged fits reach (0.0514-0.0517 deg RMS)."""
    recs = [simulate_recording(p, seed=k) for k, p in enumerate(("id-pendulum-drop",
                                                                  "id-ramp-steps"))]
    assert 0.0505 < np.rad2deg(noise_floor(recs)) < 0.0525


def test_two_starts_at_the_same_cost_end_the_search():
    from nmes.identification.fit import _repeated

    assert not _repeated([0.0186])
    assert _repeated([0.0186, 0.0245, 0.0187])  # within 1 % of the lowest
    assert not _repeated([0.0096, 0.0186, 0.0204])
