"""The worked example of docs/extending.md: a user controller, registered as a scenario
component, runs through simulate(), a cohort and the hardware emulator loop."""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest

from examples.oscillator import OffsetP
from nmes.controllers.base import check_controller
from nmes.experiments.registry import Strict, build, get_scenario, register_component

TOML = """
extends = "rise-dual-period"
name = "offset-p-dual-period"
title = "worked example: u = kp (q_d - q) + u_0"

[controller]
kind = "offset_p"
kp = 60.0
u0 = 25.0
"""


class OffsetPConfig(Strict):
    kind: Literal["offset_p"] = "offset_p"
    kp: float
    u0: float = 0.0


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    register_component("controller", "offset_p", OffsetPConfig,
                       lambda cfg, ctx: OffsetP(kp=cfg.kp, u0=cfg.u0, dt=ctx.dt))
    p = tmp_path_factory.mktemp("ext") / "offset_p.toml"
    p.write_text(TOML)
    return str(p)


def test_the_law_by_hand_and_the_interface():
    from nmes.controllers.base import Measurement

    c = OffsetP(kp=2.0, u0=0.5, dt=1e-3)
    assert check_controller(c)
    y = Measurement(np.array([[0.1]]), np.array([[0.0]]), np.array([[np.nan]]))
    ref = np.zeros((5, 1))
    ref[0] = 0.4
    s = c.init(1, 0.0, y, ref)
    u, s = c.step(s, 0.0, 1e-3, y, ref)
    assert u[0, 0] == pytest.approx(2.0 * 0.3 + 0.5) and s.n[0, 0] == 1.0


def test_simulate_and_a_cohort_run_the_same_law(scenario_file):
    from nmes.cohort.runner import ChunkTask, run_chunk

    built = build(get_scenario(scenario_file, ["sim.duration_s=2.0"]))
    res = built.simulate()
    assert res.status == ["completed"]
    m = res.extras["metrics"][0]
    assert 1.0 < m["rms_error_deg"] < 30.0  # a P law tracks, loosely
    out = run_chunk(ChunkTask(scenario=scenario_file, overrides=("sim.duration_s=2.0",),
                              n=2, variation=False))
    assert list(out["table"]["status"]) == ["completed"] * 4
    assert np.all(np.isfinite(out["table"]["rms_error_deg"]))


def test_the_hardware_emulator_loop_runs_it(scenario_file, tmp_path):
    pytest.importorskip("serial")
    import json

    from nmes.cli import main

    # A real-time trial: a stall of this shared machine can trip the loop's timing rules
    # (stale sensor, heartbeat, overrun), which say nothing about the controller, so such
    # a trial is run again (at most 3 attempts), as the hardware tests do.
    timing = {"sensor-stale", "heartbeat", "loop-overrun", "overrun", "sensor-gap"}
    for attempt in range(3):
        out = tmp_path / f"hw{attempt}"
        code = main(["hw", "run", scenario_file, "--device", "emulator", "--duration", "2",
                     "--out", str(out)])
        m = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() \
            else {}
        kind = (m.get("first_fault") or {}).get("kind")
        if code == 0 or kind not in timing:
            break
    assert code == 0, m.get("first_fault")
    assert m["status"] == "completed"
