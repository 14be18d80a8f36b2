"""Closed-loop bands of issue 3 for ch. 5 (robot) and ch. 6 (RISE + DCAL).

Robot gains (tuned in simulation by grid search, see the scenario files): the
compensated controllers use fixed gains; each baseline starts from the same gains and is
lowered by powers of two until its trial completes under the 240 / 20 N m limits (the
experiments' procedure, ch. 5.4). The whole batch of reductions runs as one simulation.
"""

import numpy as np
import pytest

from nmes.controllers.baseline import pd_like_compensated, pid_like_compensated
from nmes.controllers.predictor import PDCompensated, PIDCompensated
from nmes.controllers.rise_dcal import RiseDcal
from nmes.plants.delayed import SinX1, StateDelayedPlant, X1SqCosX2
from nmes.plants.two_link import TwoLinkPlant
from nmes.signals.references import SumOfSines
from nmes.sim.loop import simulate

DEG = np.pi / 180
REF = SumOfSines(offset=0.0, amplitudes=(20 * DEG,), omegas=(1.5,), window_c=0.01, n=2)
PLANT = TwoLinkPlant()
SCALES = 0.5 ** np.arange(10)
PD_GAINS = dict(k_b=np.array([1600.0, 160.0]), alpha=np.array([10.0, 20.0]))
PID_GAINS = {
    0.001: (np.array([800.0, 80.0]), 20.0, 2.0),
    0.05: (np.array([800.0, 80.0]), 20.0, 2.0),
    0.1: (np.array([400.0, 40.0]), 10.0, 2.0),
    0.2: (np.array([400.0, 40.0]), 10.0, 2.0),
}


def _rms(ctrl, tau, batch):
    r = simulate(
        PLANT,
        ctrl,
        REF,
        dt=1e-3,
        duration_s=20.0,
        input_delay_s=tau,
        batch=batch,
        input_limit=(240.0, 20.0),
        limit_policy="abort",
    )
    e = r.q_des[None, :, 0, :] - r.q
    rms = np.sqrt((e**2).mean(axis=1)) / DEG
    ok = np.array([s == "completed" for s in r.status])
    return rms, ok


def _lowered(make, tau):
    rms, ok = _rms(make(SCALES[:, None]), tau, len(SCALES))
    assert ok.any(), "no reduction of the baseline gains completes"
    i = int(np.flatnonzero(ok)[0])
    return rms[i], SCALES[i]


def _pd_pair(tau):
    comp, ok = _rms(
        PDCompensated(B=PLANT.inverse_inertia(np.zeros((1, 2)))[0], delay_s=tau, **PD_GAINS), tau, 1
    )
    assert ok[0]
    base, _ = _lowered(
        lambda s: pd_like_compensated(s * PD_GAINS["k_b"], PD_GAINS["alpha"], n_out=2), tau
    )
    return comp[0], base


def _pid_pair(tau):
    ka, a1, a2 = PID_GAINS[tau]
    comp, ok = _rms(
        PIDCompensated(
            k_a=ka, alpha1=a1, alpha2=a2, delay_s=tau, inertia=PLANT.params
        ),
        tau,
        1,
    )
    assert ok[0]
    base, _ = _lowered(lambda s: pid_like_compensated(s * ka, a1, a2, n_out=2), tau)
    return comp[0], base


@pytest.mark.parametrize("tau", [0.05, 0.1, 0.2])
def test_pd_compensator_beats_pd_on_both_links(tau):
    comp, base = _pd_pair(tau)
    assert np.all(comp < base), (comp, base)


@pytest.mark.parametrize("tau", [0.05, 0.1, 0.2])
def test_pid_compensator_beats_pid_on_both_links(tau):
    comp, base = _pid_pair(tau)
    assert np.all(comp < base), (comp, base)


def test_about_equal_at_1ms():
    # Table 5-1 at 1 ms: 0.077/0.083 vs 0.077/0.076 deg (PD), 0.106/0.089 vs 0.109/0.087 (PID).
    for comp, base in (_pd_pair(0.001), _pid_pair(0.001)):
        assert np.all(np.abs(comp - base) < 0.05), (comp, base)


@pytest.mark.parametrize("tau", [3.0, 10.0])
def test_dcal_steady_state_error_and_bounded_input(tau):
    ref = SumOfSines(offset=0.0, amplitudes=(0.5, 0.5), omegas=(1.0, 0.5))
    c = RiseDcal(
        ks=10.0,
        beta=5.0,
        alphas=(7.0, 6.0),
        gamma1=0.5,
        gamma2=[2.0, 10.0],
        regressor1=SinX1(),
        regressor2=X1SqCosX2(),
        dt=1e-3,
    )
    r = simulate(StateDelayedPlant(tau_s=tau), c, ref, dt=1e-3, duration_s=2.5 * tau + 5.0)
    assert r.status == ["completed"]
    e = r.q[0, :, 0] - r.q_des[:, 0, 0]
    ss = r.t >= 5.0
    assert np.max(np.abs(e[ss])) < 0.003  # ch. 6.5: within +-0.003 rad
    assert np.max(np.abs(r.u_cmd[0, :, 0])) < 10.0  # bounded input (Figs. 6-2, 6-5)
