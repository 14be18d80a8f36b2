"""The default scenario (Table 3-2's dual-period RISE trial) inside its stated band."""

import numpy as np
import pytest

from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import build, get_scenario


@pytest.fixture(scope="module")
def default_result():
    return build(get_scenario("rise-dual-period"), seed=0).simulate()


def test_default_scenario_tracks_within_the_dissertations_worst_case(default_result):
    m = result_metrics(default_result, settle_s=4.0)[0]
    assert m["status"] == "completed"
    # Table 3-2: RMS errors 2.00-3.47 deg, maximum steady-state errors 4.25-7.55 deg.
    assert m["rms_error_deg"] <= 3.5
    assert m["max_steady_state_error_deg"] <= 8.0
    # Voltages of the size the dissertation reports (RMS about 25-40 V).
    assert 15.0 <= m["rms_input"] <= 50.0


def test_zero_stimulation_leaves_a_large_error():
    res = build(get_scenario("open-loop-dual-period"), seed=0).simulate()
    assert result_metrics(res)[0]["rms_error_deg"] > 10.0


def test_same_seed_same_result_and_seeds_differ():
    sc = get_scenario("rise-trial-15s", ["sim.duration_s=3.0"])  # noise + disturbance
    a = build(sc, seed=7).simulate()
    b = build(sc, seed=7).simulate()
    c = build(sc, seed=8).simulate()
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.u_cmd, b.u_cmd)
    assert not np.array_equal(a.q, c.q)


def test_batch_equals_subjects_run_one_at_a_time():
    from nmes.experiments.components import knee_from_config

    sc = get_scenario("rise-dual-period", ["sim.duration_s=2.0"])
    masses = np.array([4.0, 4.3, 4.8])
    batch = build(sc, batch=3, plant=knee_from_config(sc.plant, {"m": masses})).simulate()
    for b, m in enumerate(masses):
        alone = build(sc, batch=1, plant=knee_from_config(sc.plant, {"m": m})).simulate()
        np.testing.assert_allclose(batch.q[b], alone.q[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.u_cmd[b], alone.u_cmd[0], rtol=0, atol=1e-12)
    assert np.ptp(batch.q[:, -1, 0]) > 0  # the subjects really differ


def test_noisy_subject_does_not_depend_on_its_batch_mates():
    from nmes.experiments.components import knee_from_config

    sc = get_scenario("rise-trial-15s", ["sim.duration_s=2.0"])
    a = build(sc, batch=3, seed=11,
              plant=knee_from_config(sc.plant, {"m": np.array([4.3, 4.0, 4.8])})).simulate()
    b = build(sc, batch=3, seed=11,
              plant=knee_from_config(sc.plant, {"m": np.array([4.3, 5.5, 3.9])})).simulate()
    np.testing.assert_array_equal(a.q[0], b.q[0])
    assert not np.array_equal(a.q[1], b.q[1])
