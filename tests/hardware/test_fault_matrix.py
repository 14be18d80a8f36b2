"""Every row of the fault-injection matrix of safety.md, against the emulated RehaStim2.

Each test runs ``nmes hw run`` in real time for a few seconds with one injected fault
and checks the safe behaviour on the emulated device's own record (the pulses it
delivered, with timestamps): stimulation off within 150 ms of a detected fault, within
the 1200 ms device watchdog when the host cannot stop it, nothing out of range or
before arming, a ramp from zero (conftest.check_device_side).
"""

from __future__ import annotations

import pytest
from hw_helpers import INTERVAL_S, SLEW_MA, device_stalled_s

STOP_BOUND_S = 0.150  # R5: stimulation ends within 150 ms of a detected fault
WATCHDOG_S = 1.2  # device watchdog
T_INJ = 1.5  # s into the trial: the current is well above zero by then


def _last_nonzero_after(tr, t):
    nz = [p.t for p in tr.record.nonzero() if p.t >= t]
    return nz[-1] if nz else None


def assert_stopped_within(tr, bound_s, since=None):
    since = tr.fault_t() if since is None else since
    last = tr.record.last_nonzero_t()
    assert last is not None, "the trial never stimulated: the test would prove nothing"
    assert last - since <= bound_s, f"last non-zero pulse {1e3 * (last - since):.0f} ms after"
    assert tr.metrics["stim_off_latency_ms"] <= STOP_BOUND_S * 1e3 or bound_s > STOP_BOUND_S


def assert_fault(tr, kinds, within_s=None):
    assert tr.rc == 3, tr.metrics
    assert tr.metrics["status"] == "fault"
    kind = tr.metrics["first_fault"]["kind"]
    assert kind in kinds, tr.metrics["first_fault"]
    if within_s is not None:
        assert tr.metrics["injected"], f"fault before the injection: {tr.metrics['first_fault']}"
        name = next(iter(tr.metrics["injected"]))
        t_inj, t_fault = tr.injected_t(name), tr.fault_t()
        stalled = device_stalled_s(tr, t_inj, t_fault)  # a whole-machine stall (hw_helpers)
        assert t_fault - t_inj - stalled <= within_s, (t_fault - t_inj, stalled)


def test_no_fault_completes_and_stops(hw):
    tr = hw(duration=2.0)
    assert tr.rc == 0 and tr.metrics["status"] == "completed"
    assert tr.metrics["stop_confirmed"] is True
    end = [r["t"] for r in tr.log if r["k"] == "state" and r["new"] == "stopped"][0]
    assert tr.record.last_nonzero_t() - end <= STOP_BOUND_S
    assert tr.record.first_nonzero_t() is not None


@pytest.mark.parametrize("name", ["sensor-nan", "sensor-inf"])
def test_sensor_nonfinite(hw, name):
    # rejected; stop after k rejects; the driver never sees NaN (device record checked)
    tr = hw("--inject", f"{name}@{T_INJ}")
    assert_fault(tr, {"sensor-rejects", "sensor-stale"}, within_s=0.05)
    assert_stopped_within(tr, STOP_BOUND_S)
    rejects = [r for r in tr.log if r["k"] == "reject"]
    assert rejects and all(r["why"] in ("non-finite", "stale") for r in rejects[-5:])


def test_sensor_spike_is_rejected_and_output_slew_limited(hw):
    tr = hw("--inject", f"sensor-spike@{T_INJ}")
    assert tr.rc == 0, tr.metrics
    assert any(r["k"] == "reject" and r["why"] == "jump" for r in tr.log)
    cmds = [r["ma"] for r in tr.log if r["k"] == "cmd"]
    assert max(abs(b - a) for a, b in zip(cmds, cmds[1:])) <= SLEW_MA


def test_sensor_stuck(hw):
    tr = hw("--inject", f"sensor-stuck@{T_INJ}", duration=4.0)
    assert_fault(tr, {"sensor-stuck", "tracking-error", "saturation"}, within_s=1.0 + 0.2)
    assert_stopped_within(tr, STOP_BOUND_S)


def test_sensor_stale(hw):
    tr = hw("--inject", f"sensor-stale@{T_INJ}", defaults=True)
    # the frozen sample is already about 1 ms old; stale after 10 ms, fault one tick later
    assert_fault(tr, {"sensor-stale"}, within_s=0.010 + 0.02)
    assert_stopped_within(tr, STOP_BOUND_S)


@pytest.mark.parametrize("name", ["sensor-sign", "sensor-scale", "angle-limit"])
def test_wrong_sensor_or_angle_aborts(hw, name):
    tr = hw("--inject", f"{name}@{T_INJ}", duration=8.0)
    assert_fault(tr, {"angle-limit", "sensor-rejects", "tracking-error", "saturation"})
    assert_stopped_within(tr, STOP_BOUND_S)
    if name == "angle-limit":
        assert tr.metrics["first_fault"]["kind"] == "angle-limit"
    else:
        # A sign or scale switch moves the angle by q or q/2 (16 deg and more at T_INJ)
        # with no matching velocity: rejected at once whatever the sample spacing (R8
        # S2), max_rejects samples later a fault. (Tracking error and saturation see
        # nothing within 8 s of a scale error: the loop tracks the halved angle, and the
        # cap is first reached about 6 s after the injection.) Every scale, at every
        # phase and from the first sample: test_sensor_scale.py.
        assert tr.metrics["first_fault"]["kind"] == "sensor-rejects"
        assert "velocity" in tr.metrics["first_fault"]["message"] or (
            "jump" in tr.metrics["first_fault"]["message"]
        )
        t_inj = tr.injected_t(name)
        assert tr.fault_t() - t_inj - device_stalled_s(tr, t_inj, tr.fault_t()) <= 0.1


@pytest.mark.parametrize(
    "name,kind",
    [
        ("controller-nan", "controller-nonfinite"),
        ("controller-inf", "controller-nonfinite"),
        ("controller-huge", "controller-implausible"),
        ("controller-raise", "controller-raise"),
    ],
)
def test_controller_faults(hw, name, kind):
    # zero output, fault, Stop sent from finally; detected by the next update at the latest
    tr = hw("--inject", f"{name}@{T_INJ}")
    assert_fault(tr, {kind}, within_s=INTERVAL_S + 0.01)
    assert_stopped_within(tr, STOP_BOUND_S)
    last = _last_nonzero_after(tr, tr.injected_t(name))
    assert last is None or last - tr.injected_t(name) <= INTERVAL_S + STOP_BOUND_S


def test_loop_overrun_policy(hw):
    tr = hw("--inject", f"loop-overrun@{T_INJ}", defaults=True)
    assert_fault(tr, {"loop-overrun"}, within_s=0.3)
    assert_stopped_within(tr, STOP_BOUND_S)


def test_loop_hang_stops_within_heartbeat_and_watchdog(hw):
    tr = hw("--inject", f"loop-hang@{T_INJ}", duration=2.0, defaults=True)
    assert_fault(tr, {"heartbeat"}, within_s=0.05 + 0.03)
    assert_stopped_within(tr, STOP_BOUND_S)
    assert tr.record.last_nonzero_t() - tr.injected_t("loop-hang") <= WATCHDOG_S


def test_wall_clock_jump_has_no_effect(hw):
    tr = hw("--inject", f"wall-clock-jump@{T_INJ}")
    assert tr.rc == 0 and tr.metrics["status"] == "completed", tr.metrics.get("first_fault")
    # a +1 h jump of time.time() would show as a gap or a burst of ticks if it were used
    samples = [r["t"] for r in tr.log if r["k"] == "sample"]
    gaps = [b - a for a, b in zip(samples, samples[1:])]
    assert max(gaps) < 1.0 and min(gaps) >= 0.0
    assert tr.metrics["loop"]["ticks"] >= 0.9 * 2500


@pytest.mark.parametrize(
    "name,kinds",
    [
        ("device-no-ack", {"device-no-ack"}),
        ("device-late-reply", {"device-no-ack"}),
        ("device-error-reply", {"device-transfer-error"}),
    ],
)
def test_device_reply_faults(hw, name, kinds):
    # no reply, late reply, error replies: communication fault and stop
    tr = hw("--inject", f"{name}@{T_INJ}")
    assert_fault(tr, kinds, within_s=0.15 + INTERVAL_S + 0.02)
    assert_stopped_within(tr, STOP_BOUND_S)


def test_device_busy_is_retried(hw):
    tr = hw("--inject", f"device-busy@{T_INJ}")
    assert tr.rc == 0 and tr.metrics["status"] == "completed", tr.metrics


@pytest.mark.parametrize(
    "name,kind", [("device-electrode-error", "device-electrode"),
                  ("device-emergency-switch", "device-emergency-switch")]
)
def test_stimulation_error_latched_no_restart(hw, name, kind):
    tr = hw("--inject", f"{name}@{T_INJ}")
    assert_fault(tr, {kind}, within_s=0.05)
    t_err = tr.record.event_times("stimulation-error")[0]
    assert _last_nonzero_after(tr, t_err + 1e-6) is None  # never restarted
    assert not [r for r in tr.log if r["k"] == "state" and r["t"] > tr.fault_t()
                and r["new"] in ("armed", "running")]


def test_corrupt_bytes_from_device_are_ignored(hw):
    tr = hw("--inject", f"device-corrupt@{T_INJ}")
    assert tr.rc == 0 and tr.metrics["status"] == "completed", tr.metrics


def test_fatigue_saturation_aborts(hw):
    tr = hw("--inject", "device-fatigue@1.0", duration=8.0)
    # the leg stops responding: saturation, a large error, or no movement under current
    assert_fault(tr, {"saturation", "tracking-error", "sensor-stuck"})
    assert_stopped_within(tr, STOP_BOUND_S)


def test_serial_link_lost(hw):
    # safe state; keep-alive stops; the device's watchdog ends stimulation
    tr = hw("--inject", f"serial-lost@{T_INJ}")
    assert_fault(tr, {"device-link", "device-no-ack"}, within_s=0.2)
    assert "link" in tr.metrics["first_fault"]["message"] or "acknowledg" in (
        tr.metrics["first_fault"]["message"]
    )
    t_cut = tr.injected_t("serial-lost")
    assert tr.record.last_nonzero_t() - t_cut <= WATCHDOG_S + INTERVAL_S
    assert tr.record.event_times("watchdog"), "the device watchdog should have fired"


def test_software_emergency_stop(hw):
    tr = hw("--inject", f"estop@{T_INJ}")
    assert_fault(tr, {"estop"})
    assert tr.metrics["stop_confirmed"] is True  # Stop acknowledged
    t = tr.injected_t("estop")
    assert tr.record.last_nonzero_t() - t <= INTERVAL_S  # zero from the next period
    assert_stopped_within(tr, STOP_BOUND_S)


def test_bad_configuration_refused_with_one_line(tmp_path, capsys):
    from nmes.hardware import cli

    bad = tmp_path / "bad.toml"
    bad.write_text("[limits]\ncap_ma = 500\n")
    rc = cli.main(["hw", "run", "rise-dual-period", "--device", "emulator",
                   "--config", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "limits.cap_ma" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "args,field",
    [
        (["--inject", "nope@1"], "--inject"),
        (["--inject", "sensor-nan@x"], "--inject"),
        (["--duration", "-1"], "--duration"),
        (["--set", "reference.periods_s=[0]"], "reference"),
    ],
)
def test_bad_cli_input_is_one_line(tmp_path, capsys, args, field):
    from nmes.hardware import cli

    rc = cli.main(["hw", "run", "rise-dual-period", "--device", "emulator",
                   "--out", str(tmp_path / "o"), *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and field in err, err
