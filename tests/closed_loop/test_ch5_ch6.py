"""Closed-loop bands of issue 3 for ch. 5 (robot) and ch. 6 (RISE + DCAL).

Robot gains: those of the scenario files (docs/experiments.md, "Robot (ch. 5.4): gains").
Each traditional baseline starts from the compensated controller's gains and has its Kp
(with Ki) and Kd lowered independently on the study's 5 x 5 grid (without its
refinement); the completing setting with the lowest summed RMS error is kept (ch. 5.4). The
whole grid runs as one batch.
"""

import dataclasses

import numpy as np
import pytest

from nmes.controllers.rise_dcal import RiseDcal
from nmes.experiments.registry import build, get_scenario
from nmes.experiments.studies import ch5_robot as rb
from nmes.plants.delayed import SinX1, StateDelayedPlant, X1SqCosX2
from nmes.signals.references import SumOfSines
from nmes.sim.loop import simulate

LOWER = rb.TRAD_SCALES  # the study's coarse grid, without its refinement


def _batch(name, ctrl, n, tau=None):
    b = build(get_scenario(name), batch=n, seed=0)
    b = dataclasses.replace(b, controller=ctrl, batch=n,
                            input_delay_s=b.input_delay_s if tau is None else tau)
    r = b.simulate()
    e = np.degrees(r.error)
    rms = np.sqrt((e**2).mean(axis=1))
    return rms, np.array([s == "completed" for s in r.status])


def _pair(name, family, tau=None):
    c = build(get_scenario(name), batch=1, seed=0).controller
    comp, ok = _batch(name, c if tau is None else dataclasses.replace(c, delay_s=tau), 1, tau)
    assert ok[0]
    pairs = [(a, b) for a in LOWER for b in LOWER]
    ones = np.ones((len(pairs), 4))
    trad = rb._trad_controller(family, c, ones, np.array([[a] for a, _ in pairs]),
                               np.array([[b] for _, b in pairs]))
    rms, ok = _batch(name, trad, len(pairs), tau)
    assert ok.any(), "no lowering of the baseline gains completes"
    i = min(np.flatnonzero(ok), key=lambda k: rms[k].sum())
    return comp[0], rms[i]


@pytest.mark.parametrize("name", ["robot-pd-comp-50ms", "robot-pd-comp-100ms",
                                  "robot-pd-comp-200ms"])
def test_pd_compensator_beats_pd_on_both_links(name):
    comp, base = _pair(name, "pd")
    assert np.all(comp < base), (comp, base)


@pytest.mark.xfail(strict=True, reason="measured gap: with gains low enough for every "
                   "Table 5-3 trial to complete (k_a = 25, 2.5), the traditional PID with "
                   "the same gains completes at 100 ms and tracks better (table-5-1 study)")
def test_pid_compensator_beats_pid_on_both_links_at_100ms():
    comp, base = _pair("robot-pid-comp-100ms", "pid")
    assert np.all(comp < base), (comp, base)


def test_comparable_at_1ms_without_retuning():
    # Table 5-1 at 1 ms: the traditional controllers ran with the compensated gains.
    for name, family in (("robot-pd-comp-100ms", "pd"), ("robot-pid-comp-100ms", "pid")):
        c = build(get_scenario(name), batch=1, seed=0).controller
        comp, ok = _batch(name, dataclasses.replace(c, delay_s=0.001), 1, 0.001)
        trad = rb._trad_controller(family, c, np.ones((1, 4)), np.ones((1, 1)),
                                   np.ones((1, 1)))
        base, ok2 = _batch(name, trad, 1, 0.001)
        assert ok[0] and ok2[0]
        assert np.all(comp[0] < 2 * base[0]) and np.all(base[0] < 2 * comp[0]), (comp, base)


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


def test_dcal_steady_state_error_grows_with_the_step():
    # why the 1 ms simulation sits 50-100x inside the published +-0.003 rad: at a 20 ms
    # step (control period = RK4 step) the chattering of the sgn term puts the error at
    # about 1.7e-3 rad, inside the band but ~50x the 1 ms value (3.3e-5, measured).
    dt = 0.02
    ref = SumOfSines(offset=0.0, amplitudes=(0.5, 0.5), omegas=(1.0, 0.5))
    c = RiseDcal(ks=10.0, beta=5.0, alphas=(7.0, 6.0), gamma1=0.5, gamma2=[2.0, 10.0],
                 regressor1=SinX1(), regressor2=X1SqCosX2(), dt=dt)
    r = simulate(StateDelayedPlant(tau_s=3.0), c, ref, dt=dt, duration_s=40.0)
    e = r.q[0, :, 0] - r.q_des[:, 0, 0]
    emax = np.max(np.abs(e[r.t >= 10.0]))
    assert 1e-3 < emax < 0.003, emax
