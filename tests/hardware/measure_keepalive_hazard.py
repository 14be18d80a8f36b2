"""Measure hazard 1 of pysciencemode 1.1.5 against the emulator (docs/hardware.md).

    PYTHONPATH=src python tests/hardware/measure_keepalive_hazard.py [PHASE_S ...]

For each phase (time from one of the keep-alive thread's checks to the client's last
update, default 0.0 0.1 ... 0.8 s) the client stimulates at 20 mA and then hangs for 3 s;
printed: the first device watchdog after the last update (or none), and how long after
the last update the last 20 mA pulse of the hang came.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from test_pysciencemode import _emulator, _run_client  # noqa: E402


def main(phases: list[float]) -> None:
    print("phase_s  watchdog_after_last_update_s  last_pulse_after_last_update_s  hang_s")
    for ph in phases:
        with _emulator() as emu:
            out = _run_client(emu, "hang", ph)
            rec = emu.close()
        t_last, t_res = out["t_last"], out["t_resume"]
        nz = [p.t for p in rec.nonzero() if t_last < p.t < t_res]
        wd = [t - t_last for t in rec.event_times("watchdog") if t > t_last]
        print(f"{ph:7.2f}  {wd[0] if wd else float('nan'):28.3f}  "
              f"{(nz[-1] - t_last) if nz else float('nan'):30.3f}  {t_res - t_last:6.3f}")


if __name__ == "__main__":
    main([float(a) for a in sys.argv[1:]] or [round(0.1 * k, 1) for k in range(9)])
