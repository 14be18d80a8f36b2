"""Virtual subjects: replayable from their own seeds, plausible, with trial variation."""

import numpy as np

from nmes.population import generate, trial_variation


def test_same_seed_same_cohort_and_any_subject_replays_alone():
    a = generate(6, seed=3)
    b = generate(6, seed=3)
    alone = generate(1, seed=3, first=4)
    for k, v in a.columns().items():
        np.testing.assert_array_equal(v, b.columns()[k])
        np.testing.assert_array_equal(v[8:10], alone.columns()[k])
    assert not np.array_equal(a.muscle["F_max"], generate(6, seed=4).muscle["F_max"])


def test_parameters_stay_in_their_documented_ranges():
    c = generate(400, seed=0)
    # thresholds above the stimulator's 10 V floor, median near the nominal 15 V
    assert np.all((c.muscle["V_min"] >= 10) & (c.muscle["V_min"] <= 45))
    assert 13.5 < np.median(c.muscle["V_min"]) < 16.5
    # the span V_max - V_min is the subject's: a threshold shifts the whole curve
    span = c.muscle["V_max"] - c.muscle["V_min"]
    np.testing.assert_allclose(span[0::2], span[1::2])
    assert 0.07 < np.std(span) / np.mean(span) < 0.13
    assert np.all((c.delay_s >= 0.02) & (c.delay_s <= 0.15))
    assert abs(np.median(c.delay_s) - 0.070) < 0.003
    cv = np.std(c.muscle["F_max"]) / np.mean(c.muscle["F_max"])
    assert 0.08 < cv < 0.15  # [calibrated: Table 3-2], docs/population.md
    left, right = c.muscle["F_max"][0::2], c.muscle["F_max"][1::2]
    assert not np.array_equal(left, right)  # legs differ ...
    assert np.corrcoef(left, right)[0, 1] > 0.6  # ... but belong to one person
    np.testing.assert_array_equal(c.knee["k1"][0::2], c.knee["k1"][1::2])


def test_trials_differ_and_replay():
    c = generate(2, seed=5)
    t0, t0b = trial_variation(c, trial=0), trial_variation(c, trial=0)
    t1 = trial_variation(c, trial=1)
    np.testing.assert_array_equal(t0.disturbance.phases, t0b.disturbance.phases)
    assert not np.array_equal(t0.disturbance.phases, t1.disturbance.phases)
    rms = np.sqrt(np.sum(t0.disturbance.amplitudes**2, axis=1) / 2)
    np.testing.assert_allclose(rms, c.spasticity_rms_nm)
