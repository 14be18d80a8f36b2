"""The delay characterization of ch. 5.5.1 (Table 5-4) runs through the engine."""

import numpy as np

from nmes.experiments.studies.ch5_knee import IMPULSE_S, emd_trial, impulse_sequences


def test_impulse_sequences_by_hand():
    # dt 0.1 s: impulses of 0.2 s at 0.1 s (levels 3, 4) and 0.5 s (5, 6); 0 elsewhere
    v = impulse_sequences(np.array([[3.0, 5.0], [4.0, 6.0]]), [0.1, 0.5], 0.2, 0.1, 0.8)
    np.testing.assert_array_equal(v, [[0, 3, 3, 0, 0, 5, 5, 0], [0, 4, 4, 0, 0, 6, 6, 0]])


def test_the_threshold_search_and_the_mechanical_delay_run_on_a_virtual_leg():
    # (the study's open-loop stimulus once bypassed the engine's controller interface, and
    # table-5-4 -- with it `nmes reproduce all` -- stopped with a one-line refusal)
    out = emd_trial(n_subjects=1, seed=54, added_v=(10.0,), ramp_step_v=5.0)
    thr, tm = out["threshold_v"], out["t_mech_s"]
    assert thr.shape == (1,) and tm.shape == (1, 1)
    assert np.all(np.isfinite(thr)) and np.all((thr >= 10.0) & (thr <= 40.0))
    # the leg moves after the onset, within the impulse (no delay line in this trial)
    assert np.all(np.isfinite(tm)) and np.all((tm > 0.0) & (tm < IMPULSE_S))
