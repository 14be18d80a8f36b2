"""Ch. 5.5.2 band on the default knee subject with its 76 ms delay: PD + compensator
(5-37), (5-42) with a scalar B beats the traditional PD (Table 5-5: 4.43 vs 6.03 deg RMS).
"""

from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import build, get_scenario


def _metrics(name):
    b = build(get_scenario(name))
    r = b.simulate()
    assert r.status == ["completed"]
    return result_metrics(r, settle_s=b.settle_s)[0]


def test_pd_compensator_beats_pd_on_the_knee():
    pd, comp = _metrics("knee-pd-2s"), _metrics("knee-pd-comp-2s")
    # Table 5-5: lower RMS error and lower maximum steady-state error, similar RMS voltage.
    assert comp["rms_steady_state_error_deg"] < 0.9 * pd["rms_steady_state_error_deg"]
    assert comp["rms_error_deg"] < pd["rms_error_deg"]
    assert comp["max_steady_state_error_deg"] < pd["max_steady_state_error_deg"]
    assert abs(comp["rms_applied_input"] / pd["rms_applied_input"] - 1.0) < 0.1
