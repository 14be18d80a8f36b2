"""Ch. 4 bands: NN backstepping within +-0.5 deg with fatigue; RISE degrades over the trial."""

import numpy as np
import pytest

from nmes.experiments.registry import build, get_scenario

DEG = 180.0 / np.pi


def _run(name):
    r = build(get_scenario(name)).simulate()
    assert r.status == ["completed"]
    return r.t, (r.q_des[:, 0, 0] - r.q[0, :, 0]) * DEG


def test_nn_backstepping_6s_within_half_degree():
    t, e = _run("nn-backstepping-fatigue-6s")
    assert np.max(np.abs(e[t >= 10.0])) < 0.5  # ch. 4.5: within +-0.5 deg


@pytest.mark.xfail(
    strict=True,
    reason="default gains not yet tuned for the 2 s period: max steady-state error 0.73 deg",
)
def test_nn_backstepping_2s_within_half_degree():
    t, e = _run("nn-backstepping-fatigue-2s")
    assert np.max(np.abs(e[t >= 10.0])) < 0.5


def test_rise_gets_worse_on_the_fatiguing_plant():
    t, e = _run("rise-fatigue-6s")

    def rms(a, b):
        return np.sqrt(np.mean(e[(t >= a) & (t < b)] ** 2))

    assert rms(t[-1] - 10.0, t[-1] + 1.0) > rms(10.0, 20.0)
