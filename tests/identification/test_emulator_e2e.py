"""End to end on the emulated RehaStim2: the protocols through the supervised hardware
path (``nmes hw run ... --device emulator``), a fit of their trial logs, and the
prediction of a further emulator trial (RISE on the same emulated person).

Real time: about 50 s of trials. The emulated subject is the protocols' nominal knee
(calcium and fatigue on); the fatigue constants are left at their values (the short
trials hold no sustained stimulation). The currents sent (slew-limited by the supervisor)
are mapped back to volts through the configuration's calibration.
"""

import json

import pytest

from nmes.cli import main

# The relaxed timing limits of the other hardware tests (tests/hardware/hw_helpers.py):
# a loaded 2-core machine must not end a trial for a late tick.
CI_CONFIG = """
[limits]
stale_s = 0.04
heartbeat_timeout_s = 0.2
[loop]
overrun_max_gap_s = 0.08
"""
PARAMS = "I_com,k1,k2,k3,B1,B2,B3,V_min,F_max,w,delay_s"


def _hw(tmp_path, name, scenario, duration, *extra):
    cfg = tmp_path / "ci.toml"
    cfg.write_text(CI_CONFIG)
    out = tmp_path / name
    for attempt in range(3):  # a whole-machine stall ends a trial early: run it again
        d = out if attempt == 0 else tmp_path / f"{name}-{attempt}"
        rc = main(["hw", "run", scenario, "--device", "emulator", "--duration", str(duration),
                   "--out", str(d), "--config", str(cfg), *extra])
        if rc == 0:
            return d
    pytest.fail(f"{scenario} did not complete on the emulator (exit {rc})")


def test_protocols_on_emulator_fit_and_predict(tmp_path, capsys):
    drop = _hw(tmp_path, "drop", "id-pendulum-drop", 12.0)
    steps = _hw(tmp_path, "steps", "id-ramp-steps", 27.0)
    rise = _hw(tmp_path, "rise", "rise-dual-period", 10.0, "--set", "plant.calcium=true",
               "--set", "plant.fatigue=true")
    out = tmp_path / "fit"
    rc = main(["fit", str(drop), str(steps), "--validate", str(rise), "--params", PARAMS,
               "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    fit = json.loads((out / "fit.json").read_text())
    assert {p.name for p in out.iterdir()} == {"fit.json", "subject.toml", "figure.png"}
    assert fit["r2"] > 0.99
    pred = fit["prediction"]["rms_deg"]
    print(f"emulator: residual RMS {fit['residual_rms_deg']:.3f} deg, prediction of the RISE "
          f"trial {pred:.3f} deg, delay {fit['parameters']['delay_s']['estimate']:.4f} s")
    assert pred <= 1.5
    # the emulated person is the nominal knee: its threshold and delay come back
    assert abs(fit["parameters"]["V_min"]["estimate"] - 15.0) < 1.5
    assert abs(fit["parameters"]["delay_s"]["estimate"] - 0.070) < 0.02
    # subject.toml is a scenario nmes run accepts
    assert main(["run", str(out / "subject.toml"), "--set", "sim.duration_s=5",
                 "--set", "sim.settle_s=1", "--out", str(tmp_path / "run"), "--quiet"]) == 0


def test_threshold_on_emulator(tmp_path, capsys):
    """id-threshold through the supervised path: the ramp stops at the first movement and
    ``nmes threshold`` reads the emulated person's threshold (15 V) from the trial log,
    within the 2 mA current step (about 1.1 V on the calibration's 10-40 V segment)."""
    thr = _hw(tmp_path, "thr", "id-threshold", 12.0)
    capsys.readouterr()
    assert main(["threshold", str(thr)]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    print(line)
    est = float(line.split()[1])
    assert abs(est - 15.0) < 1.5, line
