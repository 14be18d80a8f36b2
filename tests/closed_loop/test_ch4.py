"""Ch. 4 bands on the ch. 4 subject (pulse-width modulated, fatigue-prone):
NN backstepping within +-0.5 deg with fatigue for both periods; RISE degrades over the trial.
"""

import numpy as np
import pytest

from nmes.experiments.registry import build, get_scenario

DEG = 180.0 / np.pi


def _run(name):
    r = build(get_scenario(name)).simulate()
    assert r.status == ["completed"]
    return r, r.t, (r.q_des[:, 0, 0] - r.q[0, :, 0]) * DEG


@pytest.mark.parametrize("period", [6, 2])
def test_nn_backstepping_within_half_degree_while_fatiguing(period):
    r, t, e = _run(f"nn-backstepping-fatigue-{period}s")
    assert np.max(np.abs(e[t >= 10.0])) < 0.5  # ch. 4.5, Figs. 4-2, 4-3, 4-7: +-0.5 deg
    phi = r.x[0, :, r.state_names.index("fatigue")]
    assert phi[-1] < 0.8  # the muscle did fatigue during the trial (Fig. 4-8)


def test_rise_gets_worse_on_the_fatiguing_plant():
    _, t, e = _run("rise-fatigue-6s")

    def rms(a, b):
        return np.sqrt(np.mean(e[(t >= a) & (t < b)] ** 2))

    # Fig. 4-6: clear degradation later in the trial, here at least 20 % in RMS error.
    assert rms(t[-1] - 10.0, t[-1] + 1.0) > 1.2 * rms(10.0, 20.0)
