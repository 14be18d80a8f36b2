"""pysciencemode 1.1.5's RehaStim2 client driving a (emulated) RehaStim2: run as a script.

    python psm_client.py session PORT SECONDS   # init, channel list, updates, stop
    python psm_client.py hang PORT PHASE_S       # the watchdog hazard (docs/hardware.md)

Run in a child process by tests/hardware/test_pysciencemode.py, with a timeout: the
client's reads spin until a packet arrives and its threads are not daemon threads, so
only a separate process can be bounded. Prints one JSON line of monotonic timestamps
(the emulator records on the same clock) and what was sent.
"""

from __future__ import annotations

import json
import sys
import time

INTERVAL_MS = 25  # the device's main stimulation interval: 40 Hz
HANG_S = 3.0  # the hung control loop of hazard 1
KEEPALIVE_PERIOD_S = 0.8  # pysciencemode's _watchdog thread: sleep(0.8), sends after 0.8 s


def _channel(ma: int):
    from pysciencemode import Channel, Device

    return [Channel(mode="Single", no_channel=1, amplitude=ma, pulse_width=100,
                    device_type=Device.Rehastim2)]


def session(port: str, seconds: float) -> dict:
    from pysciencemode import Rehastim2

    st = Rehastim2(port)
    out = {"connected": time.monotonic(), "updates": []}
    st.init_channel(stimulation_interval=INTERVAL_MS, list_channels=_channel(0))
    t_end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < t_end:
        ma = 10 + (k * 3) % 13  # 10..22 mA, odd values included (the document allows them)
        out["updates"].append((time.monotonic(), ma))
        st.start_stimulation(upd_list_channels=_channel(ma))
        k += 1
        time.sleep(0.1)
    out["stop"] = time.monotonic()
    st.end_stimulation()
    out["stopped"] = time.monotonic()
    st.disconnect()
    st.close_port()
    return out


def hang(port: str, phase_s: float) -> dict:
    """Stimulate at 20 mA, then send a last update ``phase_s`` after one of the keep-alive
    thread's checks and hang for 3 s: the thread's first Watchdog then comes
    1.6 - phase_s after the last update (it sends only after 0.8 s of silence, and checks
    every 0.8 s), i.e. before the device's 1.2 s watchdog when phase_s > 0.4."""
    from pysciencemode import Rehastim2

    st = Rehastim2(port)
    t0 = time.monotonic()  # the keep-alive thread started with the InitAck just sent
    st.init_channel(stimulation_interval=INTERVAL_MS, list_channels=_channel(0))
    for _ in range(5):
        st.start_stimulation(upd_list_channels=_channel(20))
        time.sleep(0.1)
    now = time.monotonic()
    k = int((now - t0 - phase_s) / KEEPALIVE_PERIOD_S) + 1
    time.sleep(max(0.0, t0 + k * KEEPALIVE_PERIOD_S + phase_s - time.monotonic()))
    t_last = time.monotonic()
    st.start_stimulation(upd_list_channels=_channel(20))
    time.sleep(HANG_S)  # the control loop hangs: no update, no stop
    t_resume = time.monotonic()
    st.end_stimulation()  # answered by the device, or by its next Init after a reset
    st.disconnect()
    st.close_port()
    return {"t0": t0, "t_last": t_last, "t_resume": t_resume, "phase_s": phase_s}


if __name__ == "__main__":
    mode, port, arg = sys.argv[1], sys.argv[2], float(sys.argv[3])
    res = session(port, arg) if mode == "session" else hang(port, arg)
    print(json.dumps(res), flush=True)
