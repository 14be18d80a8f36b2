"""The emulated subject of the hardware loop integrates with the engine's RK4 over the
plant's compiled law: equal to the per-equation oracle plant and a numpy RK4."""

from __future__ import annotations

import numpy as np
import pytest

import oracle
from nmes.engine.build import plant_step
from nmes.experiments.registry import build, get_scenario
from nmes.hardware.emulator import StandInKnee
from oracle.integrators import rk4_step


def _case(name):
    if name == "stand-in":
        p = StandInKnee()
        return p, p, np.array([[0.1, 0.2, 5.0]])
    plant = build(get_scenario(name)).plant
    x = plant.initial_state(1) + 0.05
    return plant, oracle.plant(plant), x


@pytest.mark.parametrize("name", ["stand-in", "rise-dual-period", "rise-fatigue-6s",
                                  "robot-pd-comp-100ms"])
def test_steps_equal_a_numpy_rk4_of_the_oracle(name):
    plant, ref, x = _case(name)
    u = np.full((1, plant.n_u), 25.0 if plant.n_u == 1 else 3.0)
    w = np.full((1, plant.n_q), 0.2)
    h = 1e-3
    step = plant_step(plant)
    got, want = x.copy(), x.copy()
    for k in range(50):
        got = step(k * h, h, 1, got, u, w)
        want = rk4_step(lambda t, xx: ref.derivative(t, xx, u, w, xx), k * h, want, h)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    # n steps in one call are the same steps; the interpreted form is the same source
    np.testing.assert_allclose(step(0.0, h, 50, x, u, w), got, rtol=1e-12, atol=1e-14)
    slow = plant_step(plant, compiled=False)
    np.testing.assert_allclose(slow(0.0, h, 50, x, u, w), got, rtol=1e-10, atol=1e-12)
