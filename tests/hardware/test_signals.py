"""Ctrl-C, SIGTERM and SIGKILL against a running ``nmes hw run`` (subprocesses).

- SIGINT / SIGTERM: Stop is sent (the emulated device records the StopChannelListMode)
  and the process exits within 1 s (R11).
- SIGKILL: nothing can run in the killed process; the emulated device (a separate
  process, like a real one) stops stimulating within its 1200 ms watchdog, and the
  trial log is readable up to its last flush (R12).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hw_helpers import CI_CONFIG, INTERVAL_S

from nmes.hardware.emulator import read_csv_record
from nmes.hardware.triallog import read_log


def _start(tmp_path: Path) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "trial"
    cfg = tmp_path / "ci.toml"
    cfg.write_text(CI_CONFIG)
    p = subprocess.Popen(
        [sys.executable, "-m", "nmes.hardware.cli", "hw", "run", "rise-dual-period",
         "--device", "emulator", "--duration", "20", "--config", str(cfg), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    return p, out


def _partial_dir(out: Path) -> Path:
    for _ in range(200):
        cands = list(out.parent.glob(f".{out.name}.partial-*"))
        if cands:
            return cands[0]
        time.sleep(0.05)
    raise AssertionError("the trial never started")


def _wait_stimulating(partial: Path, timeout: float = 30.0) -> None:
    # wait until the device has delivered non-zero current for a while
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        csv = partial / "device.csv"
        if csv.exists():
            rec = read_csv_record(str(csv))
            nz = rec.nonzero()
            if len(nz) > 20:
                return
        time.sleep(0.1)
    raise AssertionError("no stimulation within the timeout")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_sigterm_send_stop_and_exit_within_1s(tmp_path, sig):
    p, out = _start(tmp_path)
    try:
        partial = _partial_dir(out)
        _wait_stimulating(partial)
        t_sig = time.monotonic()
        p.send_signal(sig)
        p.wait(timeout=5)
        t_exit = time.monotonic()
    finally:
        if p.poll() is None:
            p.kill()
    print(f"{sig.name}: exit after {1e3 * (t_exit - t_sig):.0f} ms")
    assert t_exit - t_sig < 1.0, f"exit took {t_exit - t_sig:.2f} s"
    assert p.returncode == 3
    # the complete directory appeared (metrics written), with status "interrupted"
    import json

    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["stop_confirmed"] is True
    rec = read_csv_record(str(out / "device.csv"))
    stops = [t for t, k, d in rec.events if k == "stopped" and "StopChannelListMode" in d]
    assert stops and stops[0] - t_sig < 1.0
    assert rec.last_nonzero_t() - t_sig <= 0.150 + INTERVAL_S
    assert not rec.event_times("watchdog")  # Stop, not the watchdog, ended it


def test_sigkill_device_watchdog_stops_and_log_is_readable(tmp_path):
    p, out = _start(tmp_path)
    try:
        partial = _partial_dir(out)
        _wait_stimulating(partial)
        t_kill = time.monotonic()
        os.kill(p.pid, signal.SIGKILL)
        p.wait(timeout=5)
    finally:
        if p.poll() is None:
            p.kill()
    # the emulated device keeps running on its own until its watchdog fires
    csv = partial / "device.csv"
    t_end = time.monotonic() + 5.0
    rec = read_csv_record(str(csv))
    while time.monotonic() < t_end and not rec.event_times("power-off"):
        time.sleep(0.1)
        rec = read_csv_record(str(csv))
    assert rec.event_times("watchdog"), "the device watchdog did not fire"
    last = rec.last_nonzero_t()
    print(f"SIGKILL: last non-zero pulse {1e3 * (last - t_kill):.0f} ms after the kill")
    assert last - t_kill <= 1.2 + INTERVAL_S, f"stimulated {last - t_kill:.3f} s after SIGKILL"
    # the log is readable up to its last flush (at most 100 ms before the kill)
    log = read_log(partial / "trial.log.jsonl")
    samples = [r["t"] for r in log if r["k"] == "sample"]
    assert samples and t_kill - samples[-1] <= 0.100 + 0.05
    assert not out.exists()  # an interrupted run never looks complete
