"""Tables 5-2 and 5-3 (robot, 100 ms delay): the claims tested.

Table 5-2: with B varied elementwise by 0, +-10, +-50, +100 and -75 % of M^-1, every trial
completes (no torque limit reached), and the -75 % underestimate has the largest link-1
RMS error. Table 5-3: with the assumed delay off by up to +-100 %, every trial completes,
and the RMS error (sum of both links) grows with the size of an overestimate:
0 % < +50 % < +100 %.
"""

import pytest

from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import build, get_scenario


def _rms(overrides):
    b = build(get_scenario("robot-pd-comp-100ms", overrides))
    r = b.simulate()
    m = result_metrics(r, settle_s=0.0)[0]
    return r.status[0], m["rms_error_deg_j1"], m["rms_error_deg_j2"]


@pytest.mark.xfail(
    strict=True,
    reason="open gap: the 100 ms gains (k_b = 1600, 160) are at the edge of stability; "
    "B +50 % and -75 % reach the torque limit",
)
def test_table_5_2_b_sensitivity():
    runs = {p: _rms([f"controller.B_scale={1 + p / 100}"]) for p in (0, -75, 100)}
    assert all(s == "completed" for s, _, _ in runs.values())
    assert runs[-75][1] > runs[0][1]


@pytest.mark.xfail(
    strict=True,
    reason="open gap: with the 100 ms gains a +-10 % delay mismatch reaches the torque limit",
)
def test_table_5_3_delay_uncertainty():
    runs = {p: _rms([f"controller.delay_s={0.1 * (1 + p / 100):.4f}"]) for p in (0, 50, 100)}
    assert all(s == "completed" for s, _, _ in runs.values())
    tot = {p: j1 + j2 for p, (_, j1, j2) in runs.items()}
    assert tot[0] < tot[50] < tot[100]
