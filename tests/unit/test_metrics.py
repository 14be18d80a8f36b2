"""The tracking metrics have one source: the engine's accumulators. A trial's metrics
from its traces (analysis.metrics) equal its streaming metrics to the bit, and both
equal the per-definition reference of tests/oracle/metrics.py."""

from __future__ import annotations

import numpy as np
import pytest

from nmes.analysis.metrics import compute_metrics, result_metrics
from nmes.experiments.registry import build, get_scenario, list_scenarios
from oracle.metrics import metrics as reference

NAMES = ("rms_error_deg", "max_steady_state_error_deg", "rms_steady_state_error_deg",
         "rms_input", "max_steady_state_input", "max_abs_input", "settle_s",
         "rms_applied_input", "rms_error_extension_deg", "rms_error_flexion_deg")


def _traces(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    qd = 0.6 + 0.4 * np.sin(2.0 * t)
    return (t, qd, qd + rng.normal(0.0, 0.05, n), rng.normal(20.0, 10.0, n),
            0.8 * np.cos(2.0 * t), rng.normal(20.0, 10.0, n))


@pytest.mark.parametrize("n, settle", [(5000, 4.0), (5000, 0.0), (5000, 9.0), (1, 0.0)])
def test_compute_metrics_equals_the_reference(n, settle):
    t, qd, q, u, dqd, ua = _traces(n)
    got = compute_metrics(t, qd, q, u, settle_s=settle, dq_des=dqd, u_applied=ua)
    want = reference(t, qd, q, u, settle_s=settle, dq_des=dqd, u_applied=ua)
    for k in NAMES:
        if np.isnan(want[k]):
            assert np.isnan(got[k]), k
        else:
            assert got[k] == pytest.approx(want[k], rel=1e-12, abs=0.0), k
    assert not np.isnan(got["rms_error_deg"])


def test_hand_worked_metrics():
    # e = 1, -2, 3 deg at t = 0, 1, 2 s; u = 1, -4, 2; settling at 1 s; q_d' > 0 at t = 2
    t = np.array([0.0, 1.0, 2.0])
    q = -np.deg2rad([1.0, -2.0, 3.0])
    m = compute_metrics(t, np.zeros(3), q, np.array([1.0, -4.0, 2.0]), settle_s=1.0,
                        dq_des=np.array([0.0, -1.0, 1.0]), u_applied=np.array([2.0, 0, 0]))
    assert m["rms_error_deg"] == pytest.approx(np.sqrt(14.0 / 3.0), rel=1e-15)
    assert m["max_steady_state_error_deg"] == pytest.approx(3.0, rel=1e-15)
    assert m["rms_steady_state_error_deg"] == pytest.approx(np.sqrt(13.0 / 2.0), rel=1e-15)
    assert m["rms_input"] == pytest.approx(np.sqrt(7.0), rel=1e-15)
    assert m["max_steady_state_input"] == 2.0 and m["max_abs_input"] == 4.0
    assert m["rms_applied_input"] == pytest.approx(np.sqrt(4.0 / 3.0), rel=1e-15)
    assert m["rms_error_extension_deg"] == pytest.approx(3.0, rel=1e-15)
    assert m["rms_error_flexion_deg"] == pytest.approx(2.0, rel=1e-15)


def test_no_samples_and_no_steady_state_give_nan():
    e = np.zeros(0)
    m = compute_metrics(e, e, e, e, settle_s=0.0)
    assert all(np.isnan(m[k]) for k in ("rms_error_deg", "max_abs_input", "rms_input"))
    t, qd, q, u, _, _ = _traces(100)
    m = compute_metrics(t, qd, q, u, settle_s=1.0)
    assert np.isnan(m["max_steady_state_error_deg"]) and np.isnan(m["max_steady_state_input"])
    assert np.isfinite(m["rms_error_deg"])
    assert "rms_applied_input" not in m and "rms_error_extension_deg" not in m


def test_a_nan_sample_makes_the_metrics_it_enters_nan():
    t, qd, q, u, dqd, ua = _traces(2000)
    u = u.copy()
    u[1500] = np.nan  # in the steady state (t >= 1 s)
    m = compute_metrics(t, qd, q, u, settle_s=1.0, dq_des=dqd, u_applied=ua)
    for k in ("rms_input", "max_steady_state_input", "max_abs_input"):
        assert np.isnan(m[k]), k
    assert np.isfinite(m["rms_error_deg"]) and np.isfinite(m["rms_applied_input"])
    q = q.copy()
    q[10] = np.nan  # before the steady state: the maximum after it stays finite
    m = compute_metrics(t, qd, q, ua, settle_s=1.0)
    assert np.isnan(m["rms_error_deg"]) and np.isfinite(m["max_steady_state_error_deg"])


def test_mismatched_lengths_are_refused():
    t, qd, q, u, _, _ = _traces(10)
    with pytest.raises(ValueError, match="u has 9 samples, t has 10"):
        compute_metrics(t, qd, q, u[:9])


@pytest.mark.parametrize("name", [s["name"] for s in list_scenarios()])
def test_traces_give_the_streaming_metrics_to_the_bit(name):
    built = build(get_scenario(name, ["sim.duration_s=1.0"]), batch=2)
    res = built.simulate()
    for mine, theirs in zip(res.extras["metrics"], result_metrics(res, settle_s=built.settle_s)):
        # the scenario's steady state (per joint: settle_s_j1, ...)
        assert all(v == built.settle_s for k, v in mine.items() if k.startswith("settle_s"))
        for k, v in mine.items():
            if k != "status":
                assert v == theirs[k] or (np.isnan(v) and np.isnan(theirs[k])), k
