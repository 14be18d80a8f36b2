"""Ch. 3 fidelity: trial conditions, the oscillation measure, the pre-trial voltage, the
sit-to-stand reference and the single source of the NN+RISE gains."""

import numpy as np
import pytest

from nmes.analysis.metrics import OSC_FLAG_DEG, oscillation, result_metrics
from nmes.controllers.base import Measurement
from nmes.controllers.rise import Rise
from nmes.experiments.registry import build, get_scenario, load_raw
from nmes.experiments.studies import ch3
from nmes.experiments.studies.sit_to_stand import SitToStandPlant
from nmes.experiments.studies.subjects import cohort, trial_disturbance
from nmes.experiments.studies.trials import PreTrialVoltage, knee_trial, scenario


def test_fig_3_13_reference_starts_at_zero_and_ends_at_90_deg():
    sc = scenario("rise-dual-period", ch3.F313_SECTIONS)
    built = build(sc, seed=0, plant=SitToStandPlant())
    q = built.reference.sample_many(np.array([0.0, 15.0]))[:, 0, 0] * ch3.DEG_PER_RAD
    assert q[0] == 0.0
    assert q[1] == pytest.approx(90.0)


def test_sit_to_stand_plant_resists_hyperextension_before_the_stop():
    p = SitToStandPlant()
    x = np.array([[np.pi / 2 + 0.02, 0.0]])  # 1.1 deg past straight, inside the stop
    acc = p.derivative(0.0, x, np.zeros((1, 1)), np.zeros((1, 1)), x)[0, 1]
    assert acc == pytest.approx(-p.hyperextension_stiffness * 0.02 / p.J)


def test_default_trial_has_quantisation_only_and_factors_are_independent():
    base = scenario("rise-trial-15s", ch3.TRIAL)
    assert base.sensor.noise_deg == 0.0 and base.disturbance.kind == "none"
    noise = scenario("rise-trial-15s", {**ch3.TRIAL, **ch3.FACTORS["encoder noise 0.05 deg"]})
    assert noise.sensor.noise_deg == 0.05 and noise.disturbance.kind == "none"
    dist = scenario("rise-trial-15s", {**ch3.TRIAL, **ch3.FACTORS["disturbance 0.5 N m"]})
    assert dist.sensor.noise_deg == 0.0 and dist.disturbance.kind == "spasticity"
    # the trial keys of Table 3-1 carry one factor each
    secs = [t.kwargs["sections"] for t in ch3._t31_trials()]
    assert sum(s["sensor"]["noise_deg"] > 0 and s["disturbance"]["kind"] == "none"
               for s in secs) == 4
    assert sum(s["sensor"]["noise_deg"] == 0 and s["disturbance"]["kind"] == "spasticity"
               for s in secs) == 4


def test_cohort_disturbance_honours_the_scenario_rms():
    c = cohort(3, 7)
    lvl = c.population.spasticity_rms_nm
    for rms_nm in (0.3, 0.5):
        d = trial_disturbance(c, 0, rms_nm=rms_nm)
        got = np.sqrt(np.sum(d.amplitudes**2, axis=1) / 2)
        np.testing.assert_allclose(got, rms_nm * lvl / 0.3)


def test_oscillation_flags_a_synthetic_limit_cycle_not_tracking_lag():
    t = np.arange(0.0, 30.0, 0.001)
    lag = 3.0 * np.sin(2 * np.pi * t / 4 + 0.4) + 2.0 * np.sin(2 * np.pi * t / 6)
    calm = oscillation(t, lag)
    assert not calm["oscillating"] and calm["oscillation_amplitude_deg"] < 0.1
    cyc = oscillation(t, lag + 2.0 * np.sin(2 * np.pi * 2.5 * t))
    assert cyc["oscillating"]
    assert cyc["oscillation_hz"] == pytest.approx(2.5, abs=0.05)
    assert cyc["oscillation_amplitude_deg"] == pytest.approx(2.0, rel=0.02)


def test_oscillation_on_simulated_trials():
    """The default RISE trial tracks; with ks = 20 the 70 ms delay makes a limit cycle."""
    ok = result_metrics(build(get_scenario("rise-dual-period")).simulate(), settle_s=4.0)[0]
    assert not ok["oscillating"] and ok["oscillation_amplitude_deg"] < 0.5 * OSC_FLAG_DEG
    bad = result_metrics(build(get_scenario("rise-dual-period", ["controller.ks=20"]))
                         .simulate(), settle_s=4.0)[0]
    assert bad["oscillating"] and 1.5 < bad["oscillation_hz"] < 4.0


def test_pre_trial_voltage_adds_v0_to_the_controller_output():
    inner = Rise(ks=6.0, beta=5.0, alpha1=4.0, alpha2=3.0, dt=0.001)
    v0 = np.array([[14.0], [21.0]])
    c = PreTrialVoltage(inner=inner, v0=v0)
    y = Measurement(np.zeros((2, 1)), np.zeros((2, 1)), np.full((2, 1), np.nan))
    ref = np.zeros((5, 1))
    s = c.init(2, 0.0, y, ref)
    v, _ = c.step(s, 0.0, 0.001, y, ref)
    np.testing.assert_array_equal(v, v0)  # RISE's own V(0) is 0 by (3-17)


def test_pre_trial_voltage_is_applied_in_a_cohort_trial():
    r = knee_trial(scenario_name="rise-dual-period", sections={"sim": {"duration_s": 0.2}},
                   cohort={"n_subjects": 2, "seed": 5, "legs": "both"}, every=1,
                   pre_trial=True)
    v_min = cohort(2, 5).overrides["V_min"]
    np.testing.assert_allclose(r["pre_trial_v"], v_min)
    np.testing.assert_allclose(r["u"][:, 0, 0], v_min)


def test_one_gamma2_for_the_nn_rise_trials():
    toml = load_raw("nn-rise-dual-period")["controller"]
    assert ch3.NNR == toml
    assert ch3.T36_SECTIONS["controller"] is ch3.NNR
    assert ch3.F313_SECTIONS["controller"] is ch3.NNR
    t35 = [t for t in ch3._t35_trials() if t.key.endswith("nnrise")][0]
    assert t35.kwargs["sections"]["controller"]["gamma2"] == toml["gamma2"]
    # the RISE feedback of NN+RISE is rise-dual-period's
    rise = load_raw("rise-dual-period")["controller"]
    assert all(toml[k] == rise[k] for k in ("ks", "beta", "alpha1", "alpha2"))


def test_table_3_6_load_is_added_at_the_15_deg_hold():
    sc = scenario("rise-steps-load", ch3.T36_SECTIONS)
    built = build(sc, seed=0)
    q = built.reference.sample_many(np.array([13.0, 15.0]))[:, 0, 0] * ch3.DEG_PER_RAD
    np.testing.assert_allclose(q, 15.0, atol=0.1)
    assert sc.plant.load_change_time_s == 13.0


def test_weiss_gain_hand_worked():
    from nmes.plants.muscle import weiss_gain

    assert weiss_gain(100.0, 200.0) == 1.0  # the curve is stated at 100 us
    assert weiss_gain(400.0, 200.0) == pytest.approx(3.0 / 1.5)  # (1 + 2) / (1 + 0.5)
    assert weiss_gain(400.0, 50.0) == pytest.approx(1.5 / 1.125)
