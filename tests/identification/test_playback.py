"""The playback law: a hand-worked step, the conformance checks, the engine's commands."""

import numpy as np
import pytest

from nmes.controllers.base import Measurement, check_controller
from nmes.controllers.playback import Playback, breakpoints_to_samples


def _y(B):
    z = np.zeros((B, 1))
    return Measurement(z, z, z)


def test_hand_worked_steps():
    # values [5, 7, 9] at dt = 1 ms: t = 0 -> 5, t = 1 ms -> 7, t = 2 ms -> 9, then held 9.
    c = Playback(values=np.array([5.0, 7.0, 9.0]), dt=0.001)
    ref = np.zeros((5, 1))
    s = c.init(2, 0.0, _y(2), ref)
    for t, want in ((0.0, 5.0), (0.001, 7.0), (0.002, 9.0), (0.5, 9.0)):
        u, s = c.step(s, t, 0.001, _y(2), ref)
        assert u.shape == (2, 1)
        assert np.all(u == want)


def test_the_sample_follows_the_clock_not_the_step_interval():
    """The real-time loop passes the measured interval since its previous sample as dt;
    at t = 6 ms after a 4 ms interval the command is still sample 6 of a 1 ms sequence
    (it was sample rint(6 / 4) = 2 before, and a 0 of the sequence's start at larger
    intervals: the emulator's id-threshold ramp dropped to 0 V for single commands)."""
    c = Playback(values=np.arange(10.0), dt=0.001)
    ref = np.zeros((5, 1))
    for t, interval in ((0.006, 0.004), (0.006, 0.0011), (0.009, 0.033)):
        u, _ = c.step(c.init(1, 0.0, _y(1), ref), t, interval, _y(1), ref)
        assert u[0, 0] == round(t / 0.001), (t, interval)


def test_one_sequence_per_subject():
    c = Playback(values=np.array([[1.0, 2.0], [10.0, 20.0]]), dt=0.01)
    u, _ = c.step(c.init(2, 0.0, _y(2), np.zeros((5, 1))), 0.01, 0.01, _y(2), np.zeros((5, 1)))
    assert u[:, 0].tolist() == [2.0, 20.0]
    with pytest.raises(ValueError, match="one sequence per subject"):
        c.gains(3)


def test_conformance_and_bad_values():
    assert check_controller(Playback(values=np.linspace(0, 1, 10), dt=0.001), batch=3)
    with pytest.raises(ValueError, match="finite"):
        Playback(values=np.array([1.0, np.nan]), dt=0.001)


def test_breakpoints():
    v = breakpoints_to_samples([0.0, 1.0, 2.0], [0.0, 10.0, 10.0], dt=0.5, duration_s=3.0)
    assert v.tolist() == [0.0, 5.0, 10.0, 10.0, 10.0, 10.0]


def test_engine_sends_the_sequence():
    """Through the compiled tick: the command trace is the sampled protocol."""
    from nmes.experiments.registry import build, get_scenario

    sc = get_scenario("id-pendulum-drop", ["sim.duration_s=6.0"])
    b = build(sc)
    res = b.simulate()
    want = breakpoints_to_samples(sc.controller.times_s, sc.controller.values, dt=0.001,
                                  duration_s=6.0)
    np.testing.assert_array_equal(res.u_cmd[0, :, 0], want)
    # At the end of the 30 V hold the leg is near its static equilibrium for 30 V, where
    # tau = M_e + M_g: 28.7 deg for the nominal subject (solved with nmes.plants.muscle;
    # fatigue has taken little in 2.5 s); before the lift it rests at 3.98 deg.
    assert abs(np.rad2deg(res.q[0, 4990, 0]) - 28.73) < 0.5
    assert abs(np.rad2deg(res.q[0, 1900, 0]) - 3.98) < 0.05
