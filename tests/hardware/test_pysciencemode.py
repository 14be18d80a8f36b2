"""Third-party conformance: pysciencemode 1.1.5 (the published RehaStim2 client) against
our codec and our emulator (issue 13, findings 6 and 7).

- Its client, unmodified, drives the emulator through Init, InitChannelListMode,
  StartChannelListMode and a few seconds of updates, and StopChannelListMode; the
  emulator's own record of updates and pulses is checked.
- Frames it builds decode in our reader, and ours in its parser, except where it departs
  from Hasomed's document (each exception is asserted below, so a change shows):
  1. it XORs a header byte (packet number, command) that needs stuffing in place,
     without the stuffing byte; its GetStimulationMode (command 10 = 0x0A, which it
     treats as a stuffed value) therefore goes out as command 95;
  2. it stuffs 0x55 and 0x0A in the data too (harmless: a reader unescapes whatever
     follows 0x81);
  3. it reads fields at fixed offsets without unescaping, so a packet number the
     document requires to be stuffed (F0, 0F, 81) is misread;
  4. ``Channel(mode=None)`` sends pulse mode 3, which the document does not define
     (the emulator answers -2, parameter error);
  5. it never checks the checksum;
  6. its reads spin until a stop byte arrives: a silent port hangs it.
- The watchdog hazard of its keep-alive thread, measured (docs/hardware.md, hazard 1).

The client runs in a child process with a timeout (exceptions 6 and its non-daemon
threads), connected to the emulator's pseudo-terminal as to a real device.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

# a test dependency (the [test] extra): imported plainly, so CI fails rather than skips
from pysciencemode import acks as psm_acks
from pysciencemode import utils as psm_utils
from pysciencemode.rehastim2_interface import Rehastim2 as PsmRehastim2
from pysciencemode.sciencemode import RehastimGeneric

from nmes.hardware import sciencemode as sm
from nmes.hardware.config import load_config
from nmes.hardware.emulator import EmulatedRehastim2, SubjectModel

CFG = load_config(None)
CLIENT = Path(__file__).with_name("psm_client.py")
CLIENT_TIMEOUT_S = 60  # the whole client run; it cannot hang the test run
PSM_STUFFED = {0xF0, 0x0F, 0x81, 0x55, 0x0A}  # its STUFFED_BYTES
INTERVAL_S = 0.025  # psm_client.INTERVAL_MS


def _run_client(emu, mode: str, arg: float) -> dict:
    r = subprocess.run(
        [sys.executable, str(CLIENT), mode, emu.port, str(arg)],
        capture_output=True, text=True, timeout=CLIENT_TIMEOUT_S, stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _emulator():
    return EmulatedRehastim2(SubjectModel(calibration=CFG.calibration_map()))


# --- its client against our emulator -------------------------------------------------


def test_pysciencemode_client_drives_the_emulator():
    with _emulator() as emu:
        out = _run_client(emu, "session", 3.0)
        rec = emu.close()
    assert rec.violations == [] and rec.rx_errors == 0
    kinds = [k for _, k, _ in rec.events]
    assert kinds.count("connected") == 1 and "initialised" in kinds and "started" in kinds
    # every update it sent arrived, in order, and was accepted (odd currents included)
    sent = [ma for _, ma in out["updates"]]
    assert len(sent) >= 20 and any(ma % 2 for ma in sent)
    assert [(u.currents_ma, u.result) for u in rec.updates] == [((ma,), 0) for ma in sent]
    # each pulse carries the newest update received before it ([SM2] 1.3)
    t_stop = rec.event_times("stopped")[0]
    assert out["stop"] <= t_stop <= out["stopped"]
    t_first = rec.updates[0].t
    pulses = [p for p in rec.pulses if p.t >= t_first]
    for p in pulses:
        latest = [u for u in rec.updates if u.t <= p.t][-1]
        assert p.currents_ma == latest.currents_ma and p.pulse_width_us == (100,)
    assert {p.currents_ma[0] for p in pulses} == set(sent)
    # the device's own grid: 25 ms between pulses, from the first update to the Stop
    gaps = [b.t - a.t for a, b in zip(pulses, pulses[1:])]
    assert abs(statistics.median(gaps) - INTERVAL_S) < 0.001
    expected = (t_stop - t_first) / INTERVAL_S
    assert abs(len(pulses) - expected) <= 3, (len(pulses), expected)
    assert rec.last_nonzero_t() <= t_stop


@pytest.mark.parametrize("phase_s,holds", [(0.1, False), (0.7, True)])
def test_its_keepalive_thread_may_hold_the_link_through_a_hung_loop(phase_s, holds):
    # Hazard 1: the thread sends Watchdog only after 0.8 s of silence and looks every
    # 0.8 s, so its first Watchdog comes 0.8-1.6 s after the last update: before the
    # device's 1.2 s watchdog (stimulation goes on for the whole hang) or after it.
    with _emulator() as emu:
        out = _run_client(emu, "hang", phase_s)
        rec = emu.close()
    t_last, t_resume = out["t_last"], out["t_resume"]
    during = [p for p in rec.nonzero() if t_last < p.t < t_resume]
    assert during and all(p.currents_ma == (20,) for p in during)
    last = during[-1].t - t_last
    wd = [t - t_last for t in rec.event_times("watchdog")]
    if holds:
        assert wd == [] and last >= t_resume - t_last - 2 * INTERVAL_S  # the whole hang
    else:
        assert len(wd) == 1 and abs(wd[0] - sm.DEVICE_WATCHDOG_S) < 0.05
        assert sm.DEVICE_WATCHDOG_S - 2 * INTERVAL_S <= last <= wd[0]


# --- its frames in our reader --------------------------------------------------------


def _psm_frame(count: int, command: str, data=None) -> bytes:
    return psm_utils.packet_construction(count, command, data)


def _header(v: int) -> int:
    return v ^ 0x55 if v in PSM_STUFFED else v  # exception 1: XORed in place


ICLM_DATA = [0, 0b101, 0, 1, 0, 65, 0]  # channels 1 and 3, 33.5 ms, as it builds them
START_DATA = [0, 0, 240, 85, 0, 0, 10, 129, 0, 1, 244, 130]  # 0xF0, 0x55, 0x0A, 0x81, 500 us


@pytest.mark.parametrize("command,data", [
    ("InitAck", [0]), ("Watchdog", None), ("GetStimulationMode", None),
    ("InitChannelListMode", ICLM_DATA), ("StartChannelListMode", START_DATA),
    ("StopChannelListMode", None),
])
def test_frames_built_by_pysciencemode_decode_in_our_reader(command, data):
    code = psm_utils.Rehastim2Commands[command].value
    for count in range(256):
        frame = _psm_frame(count, command, list(data) if data else None)
        got = sm.FrameReader().feed(frame)
        assert got == [sm.Packet(_header(count), _header(code), bytes(data or ()))], count
        if count not in PSM_STUFFED and code not in PSM_STUFFED and not (
            set(data or ()) & {0x55, 0x0A}
        ):
            assert frame == sm.encode_packet(count, code, bytes(data or ()))  # same bytes
    if code == sm.Command.GET_STIMULATION_MODE:
        # exception 1: the document's GetStimulationMode #3 is F0 81 5C 81 57 03 0A 0F
        assert _psm_frame(3, command) != sm.simple(3, sm.Command.GET_STIMULATION_MODE)
        assert sm.decode_frame(_psm_frame(3, command)).command == 95


def test_its_start_frame_parses_to_the_settings_it_meant():
    st = PsmRehastim2.__new__(PsmRehastim2)
    st.packet_count = 7
    st.amplitude, st.pulse_width, st.mode = [21, 85, 10], [240, 500, 100], [0, 1, 2]
    p = sm.decode_frame(st._packet_start_stimulation())
    assert sm.parse_start_channel_list_mode(p) == [
        sm.ChannelSetting(21, 240, 0), sm.ChannelSetting(85, 500, 1), sm.ChannelSetting(10, 100, 2)]
    st.mode = [3]  # exception 4: what Channel(mode=None) sends
    st.amplitude, st.pulse_width = [20], [100]
    assert sm.parse_start_channel_list_mode(sm.decode_frame(st._packet_start_stimulation()))[
        0].mode == 3


def test_its_init_channel_list_frame_parses_to_the_configuration_it_meant():
    st = PsmRehastim2.__new__(PsmRehastim2)
    st.packet_count, st.inter_pulse_interval, st.low_frequency_factor = 1, 2, 0
    st.electrode_number, st.electrode_number_low_frequency = 0b101, 0
    st.stimulation_interval = 33.5
    cfg = sm.parse_init_channel_list_mode(sm.decode_frame(st._packet_init_stimulation()))
    assert cfg.channels == (1, 3) and cfg.interval_ms == 33.5 and cfg.n_factor == 0


# --- our frames in its parser --------------------------------------------------------


class _Port:
    """Bytes for RehastimGeneric._read_packet; raises once it has polled a silent port
    ``max_polls`` times (exception 6: it would spin for ever)."""

    def __init__(self, data: bytes, max_polls: int = 10_000):
        self.data, self.polls, self.max_polls = bytearray(data), 0, max_polls

    def inWaiting(self):  # noqa: N802 - its name
        self.polls += 1
        if self.polls > self.max_polls:
            raise TimeoutError("spinning")
        return len(self.data)

    def read(self, n):
        out, self.data = bytes(self.data[:n]), self.data[n:]
        return out


def _its_packets(data: bytes) -> list[bytes]:
    g = RehastimGeneric.__new__(RehastimGeneric)
    g.port = _Port(data)
    return g._read_packet()


def test_our_frames_parse_in_pysciencemode():
    C = sm.Command
    for number in (1, 2, 77, 200, 255):
        frames = [
            sm.init(number),
            sm.ack(number, C.GET_STIMULATION_MODE_ACK, 0, int(sm.StimulationMode.STARTED)),
            sm.ack(number, C.INIT_CHANNEL_LIST_MODE_ACK, 0),
            sm.ack(number, C.START_CHANNEL_LIST_MODE_ACK, sm.Result.BUSY),
            sm.ack(number, C.STOP_CHANNEL_LIST_MODE_ACK, 0),
            sm.stimulation_error(number, sm.StimulationErrorCode.ELECTRODE_ERROR),
        ]
        got = _its_packets(b"".join(frames))
        assert got == frames  # split exactly as we framed them
        init, mode, iclm, start, stop, err = got
        assert init[5] == number and init[6] == C.INIT and init[7] == sm.PROTOCOL_VERSION
        assert psm_acks.get_mode_ack(mode) == "Stimulation started"
        assert psm_acks.init_stimulation_ack(iclm) == "Stimulation initialized"
        assert psm_acks.start_stimulation_ack(start).strip() == "Busy error"
        assert psm_acks.stop_stimulation_ack(stop) == "Stimulation stopped"
        assert psm_acks.rehastim_error(psm_utils.signed_int(err[7:8])) == "Electrode error"


def test_its_parser_misreads_stuffed_numbers_and_ignores_the_checksum():
    # exception 3: the document stuffs a packet number 0x0F; it reads the stuffing byte
    frame = sm.ack(0x0F, sm.Command.STOP_CHANNEL_LIST_MODE_ACK, 0)
    assert frame[5:7] == bytes((0x81, 0x5A))
    (got,) = _its_packets(frame)
    assert got[5] == 0x81 and got[6] != sm.Command.STOP_CHANNEL_LIST_MODE_ACK
    # exception 5: a corrupt checksum, which our reader rejects, passes its parser
    bad = bytearray(sm.ack(5, sm.Command.STOP_CHANNEL_LIST_MODE_ACK, 0))
    bad[2] ^= 0x01
    assert sm.FrameReader().feed(bytes(bad)) == []
    (got,) = _its_packets(bytes(bad))
    assert psm_acks.stop_stimulation_ack(got) == "Stimulation stopped"


def test_its_reader_spins_on_a_silent_port():
    # exception 6: no bytes, no timeout: it polls until something ends with a stop byte
    g = RehastimGeneric.__new__(RehastimGeneric)
    g.port = _Port(b"")
    with pytest.raises(TimeoutError):
        g._read_packet()
    assert g.port.polls > g.port.max_polls
