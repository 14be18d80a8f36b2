"""Measure each row of the fault matrix once (the latencies quoted in docs/safety.md).

    PYTHONPATH=src python tests/hardware/measure_fault_matrix.py [FAULT ...]

Runs ``nmes hw run rise-dual-period --device emulator`` with each fault injected, as
tests/hardware/test_fault_matrix.py does (same times, durations and limits; a trial is
re-run only after a whole-machine stall, hw_helpers.py), and prints: the outcome; the
detection latency (first fault minus injection); the last non-zero pulse the emulated
device delivered, relative to the detection (negative: none after it); the time from the
detection to the device's own stop (Stop acknowledged, stimulation error or its
watchdog, from the device's record); and the time from the injection to the last
non-zero pulse.
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from hw_helpers import run_hw  # noqa: E402

from nmes.hardware.faults import FAULTS  # noqa: E402

T = 1.5  # s, as in the tests
# fault -> (inject time, duration, defaults) as in test_fault_matrix.py
RUNS = {
    "sensor-stuck": (T, 4.0, False),
    "sensor-stale": (T, 2.5, True),
    "sensor-sign": (T, 8.0, False),
    "sensor-scale": (T, 8.0, False),
    "angle-limit": (T, 8.0, False),
    "loop-overrun": (T, 2.5, True),
    "loop-hang": (T, 2.0, True),
    "device-fatigue": (1.0, 8.0, False),
}


def measure(name: str) -> str:
    at, duration, defaults = RUNS.get(name, (T, 2.5, False))
    with tempfile.TemporaryDirectory() as d, warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        tr = run_hw(Path(d), "--inject", f"{name}@{at}", duration=duration, defaults=defaults)
        reruns = len(w)
    m = tr.metrics
    ff = m.get("first_fault")
    outcome = ff["kind"] if ff else m.get("status", f"rc {tr.rc}")
    det = last = stop = after = "-"
    t_last = tr.record.last_nonzero_t()
    if ff and m.get("injected"):
        t_f = tr.fault_t()
        det = f"{1e3 * (t_f - tr.injected_t(name)):.0f}"
        if t_last is not None:
            last = f"{1e3 * (t_last - t_f):.0f}"
        ends = [t for t, k, d in tr.record.events if t >= t_f - 0.05 and (
            k in ("watchdog", "stimulation-error") or (k == "stopped" and "Stop" in d))]
        stop = f"{1e3 * (ends[0] - t_f):.0f}" if ends else "-"
    if m.get("injected") and t_last is not None:
        after = f"{1e3 * (t_last - tr.injected_t(name)):.0f}"
    wd = "yes" if m.get("device", {}).get("watchdog_fired") else "no"
    return (f"{name:24s} {outcome:22s} {det:>9s} {last:>9s} {stop:>8s} {after:>11s}  {wd:3s}"
            f"  rc={tr.rc}{f' reruns={reruns}' if reruns else ''}")


def main(names: list[str]) -> None:
    print(f"{'fault':24s} {'outcome':22s} {'detect ms':>9s} {'last nz ms':>9s} "
          f"{'stop ms':>8s} {'inj->nz ms':>11s}  watchdog")
    import contextlib
    import io

    for n in names:
        with contextlib.redirect_stdout(io.StringIO()):  # the cli's one-line summaries
            row = measure(n)
        print(row, flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or list(FAULTS))
