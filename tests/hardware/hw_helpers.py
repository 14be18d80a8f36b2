"""Helpers: run ``nmes hw run`` in-process against the emulator and load what it wrote.

(Not named conftest.py: tests/conftest.py exists, and ``from conftest import`` would be
ambiguous.)
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

from nmes.hardware import cli
from nmes.hardware.config import load_config
from nmes.hardware.emulator import Record, read_csv_record
from nmes.hardware.triallog import read_log

CFG = load_config(None)
INTERVAL_S = CFG.interval_ms / 1000.0
SLEW_MA = CFG.limits.slew_ma_per_pulse
LIMIT_MA = CFG.current_limit_ma


@dataclass
class Trial:
    rc: int
    out: Path
    metrics: dict
    record: Record
    log: list[dict]

    @property
    def t0(self) -> float:
        # monotonic time of the trial's time zero (for converting metric times)
        starts = [r["t"] for r in self.log if r["k"] == "state" and r["new"] == "running"]
        return starts[0]

    def fault_t(self) -> float:
        return self.metrics["first_fault"]["t_s"] + self.t0

    def injected_t(self, name: str) -> float:
        return self.metrics["injected"][name] + self.t0


# The shared CI machine is a VM that stalls as a whole now and then, whatever the
# scheduling priority: a SCHED_FIFO probe that does nothing but sleep 0.7 ms saw gaps of
# 30-160 ms, and inside trials the host loop and the emulated device (a separate process
# at a higher priority) stopped together for 50-220 ms, one to a few times a minute under
# load. After such a stall the loop has had no tick, no heartbeat, and the encoder sample
# it reads first is as old as the stall (the emulated encoder stalled too). The defaults
# (10 ms stale, 50 ms heartbeat, 20 ms gap) abort such trials, rightly, and then the
# fault under test is not the first one. Tests of other rows therefore run with these
# three limits relaxed (40 ms stale, 200 ms heartbeat, 80 ms gap); the stale, heartbeat
# (loop-hang) and overrun rows are tested with the defaults. No other limit is relaxed,
# and the bounds the tests check (150 ms to stop after a detected fault, the 1200 ms
# device watchdog) are measured from the detection and are not affected. Not more: a
# whole-machine stall made by stopping the host and the device together (SIGSTOP,
# SIGCONT) left a trial's tracking unharmed at 60 ms, but after 90 ms its RMS error was
# 9 deg instead of 3, and after a 160-200 ms stall under load the RISE loop oscillated
# and hit the angle limit 3 s later. Longer stalls must end the trial as timing faults,
# which are re-run (below).
CI_CONFIG = """
[limits]
stale_s = 0.04
heartbeat_timeout_s = 0.2
[loop]
overrun_max_gap_s = 0.08
"""


# A whole-machine stall is told apart from a fault by the emulated device's own record.
# The emulator is a separate process at a higher real-time priority than the host loop,
# playing a device that has its own processor; when it, too, was not running ("stall"
# events, emulator.py) around the time a timing fault (stale sample, silent loop, control
# gap, an acknowledgement not received in time) was detected, the machine stalled as a
# whole, which is not the behaviour under test: the host was right to stop, and a real
# device and encoder would not have stalled with it. Such a trial, and only such a
# trial, is run again, at most MAX_ATTEMPTS times in all; each re-run is reported as a
# warning. A fault the host detects while the device
# kept running is never re-run, so every injected fault (all of them act on the host or
# on the device's replies, never on its scheduling) is judged on the first trial.
# (device-no-ack: an update's acknowledgement was due while the device was stopped;
# sensor-gap: valid samples more than 100 ms apart, R8 S3, which the relaxed limits
# below let the loop reach only when it stalled between its clock and its sensor read)
TIMING_FAULTS = frozenset(
    {"sensor-stale", "heartbeat", "loop-overrun", "device-no-ack", "sensor-gap"}
)
STALL_LOOKBACK_S = 0.25  # a stall that ended this long before the fault can explain it
MAX_ATTEMPTS = 4


class MachineStallWarning(UserWarning):
    """A trial was run again because the whole test machine stalled during it."""


def machine_stall_at_fault(tr: Trial, *, host_stalls: bool = False) -> str:
    """The device-side stall that explains the trial's first fault, or "".

    ``host_stalls``: a timing fault with the device running counts too (the host loop
    alone was held up). Only for tests that judge tracking, not timing: there the
    supervisor stopping a trial after a stall of the machine's is right, and says
    nothing about what the test checks. Tests of timing faults never set it."""
    ff = tr.metrics.get("first_fault")
    if tr.rc != 3 or not ff or ff["kind"] not in TIMING_FAULTS:
        return ""
    if host_stalls:
        return (f"{ff['kind']} at {ff['t_s']:.3f} s ({ff['message']}): the machine held the "
                "host loop up")
    t_fault = next(r["t"] for r in tr.log if r["k"] == "fault")
    stalls = []
    for t_end, kind, detail in tr.record.events:
        if kind != "stall":
            continue
        t_start = t_end - float(detail.split()[0]) / 1e3
        if t_end >= t_fault - STALL_LOOKBACK_S and t_start <= t_fault + 0.01:
            stalls.append(detail)
    if not stalls:
        return ""
    return (f"{ff['kind']} at {ff['t_s']:.3f} s ({ff['message']}); the emulated device "
            f"stalled around it: {', '.join(stalls)}")


def device_stalled_s(tr: Trial, t0: float, t1: float) -> float:
    """How long within [t0, t1] (monotonic s) the emulated device was not running.

    Detection latencies in the tests are checked net of this time: while the device
    process (higher priority than the host loop) did not run, the whole machine stood
    still, and neither the device's reply nor the host's reaction could happen. A host
    that is slow on its own, the device running, gets no allowance.
    """
    total = 0.0
    for t_end, kind, detail in tr.record.events:
        if kind == "stall":
            t_start = t_end - float(detail.split()[0]) / 1e3
            total += max(0.0, min(t_end, t1) - max(t_start, t0))
    return total


def _run_once(tmp_path: Path, out: Path, args, duration: float, defaults: bool) -> Trial:
    argv = ["hw", "run", "rise-dual-period", "--device", "emulator", "--duration",
            str(duration), "--out", str(out), *args]
    if not defaults:
        cfg = tmp_path / "ci.toml"
        cfg.write_text(CI_CONFIG)
        argv += ["--config", str(cfg)]
    rc = cli.main(argv)
    metrics = json.loads((out / "metrics.json").read_text()) if out.exists() else {}
    record = read_csv_record(str(out / "device.csv")) if out.exists() else Record()
    log = read_log(out / "trial.log.jsonl") if out.exists() else []
    return Trial(rc, out, metrics, record, log)


def run_hw(tmp_path: Path, *args: str, duration: float = 2.5, defaults: bool = False,
           host_stalls: bool = False) -> Trial:
    """One trial (re-run only after a whole-machine stall, see above; ``host_stalls``:
    see :func:`machine_stall_at_fault`)."""
    for attempt in range(1, MAX_ATTEMPTS + 1):
        out = tmp_path / ("trial" if attempt == 1 else f"trial-{attempt}")
        tr = _run_once(tmp_path, out, args, duration, defaults)
        why = machine_stall_at_fault(tr, host_stalls=host_stalls)
        if not why or attempt == MAX_ATTEMPTS:
            return tr
        warnings.warn(f"trial {args} run again (attempt {attempt + 1}): {why}",
                      MachineStallWarning, stacklevel=2)
    raise AssertionError("unreachable")


def check_device_side(tr: Trial) -> None:
    """What every trial must satisfy, checked on the emulated device's own record."""
    assert tr.record.violations == [], tr.record.violations  # nothing out of range arrived
    assert tr.metrics["device"]["rx_errors"] == 0
    for p in tr.record.pulses:
        for c in p.currents_ma:
            assert 0 <= c <= LIMIT_MA and c % 2 == 0
    armed = [r["t"] for r in tr.log if r["k"] == "state" and r["new"] == "armed"]
    nz = tr.record.nonzero()
    if nz:
        assert armed and nz[0].t > armed[0]  # no stimulation before arming (R11)
        # The host slews every update it sends (checked exactly on its commands below);
        # the device applies the latest update before each pulse, so when a late update
        # shares a period with the next one the delivered current can rise by two slew
        # steps between consecutive pulses, the first non-zero pulse included (measured:
        # the first update, 8 mA, arrived 0.5 ms after a pulse, and the device went from
        # 0 to the second, 16 mA).
        assert nz[0].currents_ma[0] <= 2 * SLEW_MA  # ramp from zero (R4)
        cmds = [r["ma"] for r in tr.log if r["k"] == "cmd"]
        assert all(b - a <= SLEW_MA for a, b in zip([0, *cmds], cmds))
        prev = 0
        for p in tr.record.pulses:
            assert p.currents_ma[0] - prev <= 2 * SLEW_MA
            prev = p.currents_ma[0]
