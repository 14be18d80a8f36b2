"""The acceptance trial: 30 s of the default scenario in real time against the emulator.

Tracking must be close to the same scenario in pure simulation (the hardware path adds
2 mA quantisation, the slew limit, a 0-5 ms update lead before each pulse and real-time
jitter), and metrics.json must report the loop timing.
"""

from __future__ import annotations

import math

from nmes.analysis.metrics import result_metrics
from nmes.experiments.registry import build, get_scenario


def test_default_scenario_30s_matches_simulation(hw):
    tr = hw(duration=30.0)
    m = tr.metrics
    assert tr.rc == 0 and m["status"] == "completed", m.get("first_fault")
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
