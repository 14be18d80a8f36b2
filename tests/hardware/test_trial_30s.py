"""The acceptance trial: 30 s of the default scenario in real time against the emulator.

Tracking must be close to the same scenario in pure simulation (the hardware path adds
2 mA quantisation, the slew limit, a 0-5 ms update lead before each pulse and real-time
jitter), and metrics.json must report the loop timing. The sensor scale and sign checks
(R8 S1-S3, issue 17) must never stop it: ``NMES_HW_TRIAL_REPEAT=20`` runs it 20 times.
"""

from __future__ import annotations

import math
import os

import pytest

from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import build, get_scenario
from nmes.hardware.supervisor import STEP_CHECK_MAX_DT_S

REPEAT = int(os.environ.get("NMES_HW_TRIAL_REPEAT", "1") or 1)


@pytest.mark.parametrize("rep", range(REPEAT))
def test_default_scenario_30s_matches_simulation(hw, rep):
    # this test judges tracking: a trial the machine's stall ended (a timing fault, the
    # supervisor doing its job) is run again, with a MachineStallWarning
    tr = hw(duration=30.0, host_stalls=True)
    m = tr.metrics
    assert tr.rc == 0 and m["status"] == "completed", m.get("first_fault")
    # the known posture passed, S2 rejected no sample (stale rejects after a machine
    # stall are R8's freshness rule, not a scale check), and the largest step mismatch
    # and posture error are printed as the margin to their tolerances
    posture = [r for r in tr.log if r["k"] == "posture"]
    assert len(posture) == 1 and posture[0]["ok"]
    assert not [r for r in tr.log if r["k"] == "reject" and r["why"] == "inconsistent velocity"]
    smp = [r for r in tr.log if r["k"] == "sample" and r["ok"]]
    worst = max(
        (abs((b["q"] - a["q"]) - 0.5 * (a["dq"] + b["dq"]) * dt), dt)
        for a, b in zip(smp, smp[1:])
        if 0 < (dt := b["ts"] - a["ts"]) <= STEP_CHECK_MAX_DT_S
    )
    print(f"S2 mismatch max {math.degrees(worst[0]):.3f} deg (at {worst[1] * 1e3:.1f} ms "
          f"spacing); posture {posture[0]['q_deg']:.3f} deg (known {posture[0]['rest_deg']})")
    sim = result_metrics(build(get_scenario("rise-dual-period")).simulate(), settle_s=4.0)[0]
    hw_t = m["tracking"]
    print("hardware:", {k: round(v, 3) for k, v in hw_t.items()}, m["loop"])
    print("simulation:", {k: round(v, 3) for k, v in sim.items() if isinstance(v, float)})
    assert abs(hw_t["rms_error_deg"] - sim["rms_error_deg"]) <= 1.0
    assert hw_t["max_steady_state_error_deg"] <= sim["max_steady_state_error_deg"] + 3.0
    assert abs(hw_t["rms_input"] - sim["rms_input"]) <= 0.15 * sim["rms_input"]
    loop = m["loop"]
    for key in ("median_lateness_ms", "p99_lateness_ms", "overruns", "max_gap_ms"):
        assert key in loop and math.isfinite(loop[key])
    assert loop["ticks"] > 0.95 * 30_000
    assert m["device"]["skipped_updates"] <= 5  # one update per stimulation period
