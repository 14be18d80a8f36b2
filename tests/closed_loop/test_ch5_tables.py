"""Tables 5-2 and 5-3 (robot, 100 ms delay) with the scenario's gains.

Every trial of both tables completed in the experiments; with the gains of
robot-pd-comp-100ms (chosen so that they do, docs/experiments.md) the hardest cases
complete here too: B -75 % and +100 %, the assumed delay -90 % and +100 %. The RMS error
(sum of both links) grows with the size of an overestimate of the delay:
0 % < +50 % < +100 %, as in Table 5-3.
"""

from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import build, get_scenario


def _rms(overrides):
    b = build(get_scenario("robot-pd-comp-100ms", overrides))
    r = b.simulate()
    m = result_metrics(r, settle_s=0.0)[0]
    return r.status[0], m["rms_error_deg_j1"], m["rms_error_deg_j2"]


def test_table_5_2_hardest_b_errors_complete():
    runs = {p: _rms([f"controller.B_scale={1 + p / 100}"]) for p in (-75, 100)}
    assert all(s == "completed" for s, _, _ in runs.values()), runs


def test_table_5_3_delay_uncertainty():
    runs = {p: _rms([f"controller.delay_s={0.1 * (1 + p / 100):.4f}"])
            for p in (-90, 0, 50, 100)}
    assert all(s == "completed" for s, _, _ in runs.values()), runs
    tot = {p: j1 + j2 for p, (_, j1, j2) in runs.items()}
    assert tot[0] < tot[50] < tot[100]
