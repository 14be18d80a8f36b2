"""The phase-switched (hybrid) controller of ch. 7.2: hand-worked blending, state kept
per controller, and the closed loop equal to plain RISE when both phases use it."""

import dataclasses

import numpy as np
import pytest

from nmes.controllers.base import Measurement, check_controller
from nmes.controllers.constant import Constant
from nmes.controllers.phase_switched import PhaseSwitched
from nmes.controllers.rise import Rise
from nmes.errors import ConfigError
from nmes.experiments.registry import build, get_scenario


def _y(q=0.1, dq=0.0):
    return Measurement(np.array([[q]]), np.array([[dq]]), np.array([[np.nan]]))


def _ref(qd=0.1, dqd=0.0):
    r = np.zeros((5, 1))
    r[0, 0], r[1, 0] = qd, dqd
    return r


def test_blend_by_desired_velocity_hand_worked():
    # u_ext = 10, u_flex = 20, b = 0.2 rad/s; w = S9((q_d' + b) / 2b) with
    # S9(x) = 126 x^5 - 420 x^6 + 540 x^7 - 315 x^8 + 70 x^9:
    #   q_d' >= 0.2: w = 1 -> 10;  q_d' <= -0.2: w = 0 -> 20;  q_d' = 0: w = 1/2 -> 15;
    #   q_d' = 0.1: x = 3/4, S9 = 124659/131072 -> 10 w + 20 (1 - w) = 20 - 10 w.
    c = PhaseSwitched(extension=Constant(value=10.0, dt=1e-3),
                      flexion=Constant(value=20.0, dt=1e-3), blend_rad_s=0.2)
    st = c.init(1, 0.0, _y(), _ref())
    for dqd, want in [(0.5, 10.0), (0.2, 10.0), (-0.2, 20.0), (-3.0, 20.0), (0.0, 15.0),
                      (0.1, 20.0 - 10.0 * 124659 / 131072)]:
        u, st = c.step(st, 0.0, 1e-3, _y(), _ref(dqd=dqd))
        assert u.shape == (1, 1)
        assert u[0, 0] == pytest.approx(want, abs=1e-12), dqd


def test_each_controller_keeps_its_own_state():
    a = Rise(ks=10.0, beta=5.0, alpha1=4.0, alpha2=3.0, dt=1e-3)
    b = dataclasses.replace(a, ks=5.0, beta=1.0)
    c = PhaseSwitched(extension=a, flexion=b)
    assert check_controller(c)
    sa, sb, sc = a.init(1, 0, _y(), _ref()), b.init(1, 0, _y(), _ref()), c.init(1, 0, _y(), _ref())
    for k in range(5):
        y, r = _y(0.1 - 0.01 * k, 0.05), _ref(0.1, 0.3)  # extension: w = 1
        ua, sa = a.step(sa, k * 1e-3, 1e-3, y, r)
        _, sb = b.step(sb, k * 1e-3, 1e-3, y, r)
        uc, sc = c.step(sc, k * 1e-3, 1e-3, y, r)
        assert uc[0, 0] == pytest.approx(ua[0, 0], abs=1e-12)
    np.testing.assert_allclose(sc.extension.nu, sa.nu, atol=1e-15)
    np.testing.assert_allclose(sc.flexion.nu, sb.nu, atol=1e-15)  # integrated while idle
    assert not np.allclose(sc.extension.nu, sc.flexion.nu)


def test_same_controller_in_both_phases_is_that_controller():
    over = ["sim.duration_s=6.0"]
    # the hybrid's flexion set is ks = 10; plain RISE with the same gains
    rise = build(get_scenario("rise-dual-period", over + ["controller.ks=10.0"])).simulate()
    hyb = get_scenario("hybrid-rise-dual-period",
                       over + [f"controller.extension.ks={10.0}"])
    both = build(hyb).simulate()
    np.testing.assert_allclose(both.q, rise.q, atol=1e-9)
    # and the built-in scenario's extension gains do change the run
    other = build(get_scenario("hybrid-rise-dual-period", over)).simulate()
    assert np.abs(other.q - rise.q).max() > 1e-4


def test_mismatched_controllers_and_bad_configuration_are_refused():
    a = Rise(ks=10.0, beta=5.0, alpha1=4.0, alpha2=3.0, dt=1e-3)
    with pytest.raises(ValueError, match="same dt"):
        PhaseSwitched(extension=a, flexion=dataclasses.replace(a, dt=2e-3))
    with pytest.raises(ValueError, match="blend_rad_s"):
        PhaseSwitched(extension=a, flexion=a, blend_rad_s=0.0)
    for override, match in [("controller.extension.ks=-1", r"controller\.extension: ks"),
                            ("controller.flexion.kind=phase_switched", "unknown kind"),
                            ("controller.flexion.gain=3", "unknown key"),
                            ("controller.extension=3", "must be a table")]:
        with pytest.raises(ConfigError, match=match):
            get_scenario("hybrid-rise-dual-period", [override])


def test_batch_engine_runs_it_as_simulate_does():
    from nmes import batch

    built = build(get_scenario("hybrid-rise-dual-period", ["sim.duration_s=1.0"]))
    res = batch.run(batch.from_built(built))
    want = built.simulate().extras["metrics"][0]
    assert res.status == ["completed"]
    assert res.metrics["rms_error_deg"][0] == pytest.approx(want["rms_error_deg"], rel=1e-12)
