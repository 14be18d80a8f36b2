import numpy as np
import pytest

from examples.oscillator import Oscillator
from nmes.controllers.constant import Constant
from nmes.signals.references import SumOfSines
from nmes.sim.integrators import substeps_per_sample
from nmes.sim.loop import simulate


def _engine_error(h, T=2.0):
    # Damped oscillator x'' + 0.4 x' + 4 x = 0 (no input) with a closed-form solution,
    # integrated by the engine's RK4 with step h inside one 0.1 s control sample.
    dt = 0.1
    ref = SumOfSines(offset=0.0, amplitudes=(0.0,), omegas=(1.0,))
    res = simulate(Oscillator(), Constant(value=0.0, dt=dt), ref, dt=dt, duration_s=T + dt,
                   integration_step_s=h)
    x = res.q[0, -1, 0]  # the state at t = T
    wd = np.sqrt(4.0 - 0.04)
    exact = np.exp(-0.2 * T) * (np.cos(wd * T) + 0.2 / wd * np.sin(wd * T))
    return abs(x - exact)


def test_engine_rk4_measured_order_is_four():
    hs = [0.1, 0.05, 0.025, 0.0125]
    errs = [_engine_error(h) for h in hs]
    orders = [np.log2(errs[i] / errs[i + 1]) for i in range(len(hs) - 1)]
    assert all(abs(o - 4.0) <= 0.3 for o in orders), orders
def test_substeps_integer_multiple_rule():
    assert substeps_per_sample(1e-3, 1e-3) == 1
    assert substeps_per_sample(1e-3, 2.5e-4) == 4
    with pytest.raises(ValueError, match="integer multiple"):
        substeps_per_sample(1e-3, 3e-4)
    with pytest.raises(ValueError, match="dt_s"):
        substeps_per_sample(0.0, 1e-3)
