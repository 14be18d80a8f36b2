"""The emulated RehaStim2 against Hasomed's ScienceMode2 document, byte by byte, and the
driver's fixes of issue 13 against the emulator (real time, a few seconds in all).

Each test talks to the emulator's pseudo-terminal either through the driver or by hand
(``RawLink``), so the emulator's answers are checked as bytes, not through our driver's
interpretation of them.
"""

from __future__ import annotations

import os
import select
import statistics
import time

import pytest

from nmes.hardware import rehastim2
from nmes.hardware import sciencemode as sm
from nmes.hardware.config import load_config
from nmes.hardware.emulator import EmulatedRehastim2, SubjectModel
from nmes.hardware.interfaces import DeviceError
from nmes.hardware.rehastim2 import Rehastim2

CFG = load_config(None)
PERIOD_S = CFG.interval_ms / 1000.0


def _emu(**kw):
    return EmulatedRehastim2(SubjectModel(calibration=CFG.calibration_map()), **kw)


class RawLink:
    """The host side of the pseudo-terminal, by hand: raw bytes in and out."""

    def __init__(self, port: str):
        import termios
        import tty

        self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        termios.tcflush(self.fd, termios.TCIOFLUSH)
        self.reader = sm.FrameReader()
        self.number = 0

    def send(self, frame: bytes) -> None:
        os.write(self.fd, frame)

    def packets(self, timeout_s: float, until=None) -> list[tuple[float, sm.Packet]]:
        """Packets received within timeout_s (stops early once ``until(packet)``)."""
        out = []
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            if select.select([self.fd], [], [], left)[0]:
                try:
                    chunk = os.read(self.fd, 4096)
                except BlockingIOError:
                    continue
                for p in self.reader.feed(chunk):
                    out.append((time.monotonic(), p))
                    if until is not None and until(p):
                        return out
        return out

    def reply_to(self, number: int, command: int, timeout_s: float = 0.5) -> sm.Packet:
        got = self.packets(timeout_s, until=lambda p: p.number == number and p.command == command)
        match = [p for _, p in got if p.number == number and p.command == command]
        assert match, f"no reply #{number} {command}: {got}"
        return match[-1]

    def connect(self) -> None:
        init = [p for _, p in self.packets(1.5, until=lambda p: p.command == sm.Command.INIT)]
        assert init and init[-1].command == sm.Command.INIT
        self.send(sm.init_ack(init[-1].number))
        time.sleep(0.02)

    def command(self, command: int, data: bytes = b"") -> sm.Packet:
        self.number += 1
        self.send(sm.encode_packet(self.number, command, data))
        return self.reply_to(self.number, sm.ACK_OF[command])

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def raw():
    with _emu() as emu:
        link = RawLink(emu.port)
        try:
            yield emu, link
        finally:
            link.close()


def test_init_is_repeated_every_500_ms_until_answered(raw):
    emu, link = raw
    inits = [t for t, p in link.packets(1.8) if p.command == sm.Command.INIT]
    assert len(inits) >= 3
    gaps = [b - a for a, b in zip(inits, inits[1:])]
    # [SM2] 2.3 InitRepetitionTime 500 ms (band: scheduling on a shared machine)
    assert 0.45 <= statistics.median(gaps) <= 0.60, gaps
    link.connect()
    assert not [p for _, p in link.packets(0.7) if p.command == sm.Command.INIT]


@pytest.mark.parametrize("field", ["checksum", "length"])
def test_bad_checksum_or_length_is_answered_with_the_commands_ack_carrying_minus_1(raw, field):
    emu, link = raw
    link.connect()
    frame = bytearray(sm.simple(42, sm.Command.GET_STIMULATION_MODE))
    frame[2 if field == "checksum" else 4] ^= 0x01
    link.send(bytes(frame))
    p = link.reply_to(42, sm.Command.GET_STIMULATION_MODE_ACK)
    assert p.data == bytes((0xFF,))  # -1 transfer error, nothing else ([SM2] 4.2, 5.2)
    rec = emu.record()
    assert rec.rx_errors >= 1 and "transfer-error" in [k for _, k, _ in rec.events]


def test_get_stimulation_mode_in_the_documents_bytes_is_answered(raw):
    emu, link = raw
    link.connect()
    link.send(bytes.fromhex("F0815C8157030A0F"))  # the document's GetStimulationMode #3
    p = link.reply_to(3, sm.Command.GET_STIMULATION_MODE_ACK)
    assert p.data == bytes((0, int(sm.StimulationMode.START)))


def test_odd_currents_are_accepted_as_the_document_allows(raw):
    # [SM2] 4.3: current [0, 130] mA. The 2 mA grid is the driver's policy, not the
    # device's: the emulator must deliver 21 mA when asked.
    emu, link = raw
    link.connect()
    data = sm.decode_frame(sm.init_channel_list_mode(0, channels=(1,), interval_ms=25.0)).data
    assert link.command(sm.Command.INIT_CHANNEL_LIST_MODE, data).data == b"\x00"
    upd = sm.decode_frame(sm.start_channel_list_mode(0, [sm.ChannelSetting(21, 100)])).data
    assert link.command(sm.Command.START_CHANNEL_LIST_MODE, upd).data == b"\x00"
    time.sleep(0.1)
    assert link.command(sm.Command.STOP_CHANNEL_LIST_MODE).data == b"\x00"
    rec = emu.record()
    assert rec.violations == []
    assert rec.nonzero() and {p.currents_ma for p in rec.nonzero()} == {(21,)}
    assert link.command(sm.Command.START_CHANNEL_LIST_MODE, upd).data == bytes((0xFD,))  # -3


def test_commands_before_the_handshake_are_not_answered(raw):
    # Not in the document; the emulator's assumption (docs/hardware.md).
    emu, link = raw
    link.send(sm.simple(5, sm.Command.GET_STIMULATION_MODE))
    got = link.packets(0.3)
    assert all(p.command == sm.Command.INIT for _, p in got)


def test_protocol_version_mismatch_fails_the_connection_with_initack_minus_5():
    with _emu(protocol_version=2) as emu:
        with pytest.raises(DeviceError) as ei:
            Rehastim2(emu.port, CFG, connect_timeout_s=1.5)
        assert ei.value.kind == "protocol-version"
        time.sleep(0.05)
        rec = emu.record()
    kinds = [(k, d) for _, k, d in rec.events]
    assert ("init-refused", "InitAck result -5") in kinds
    assert "connected" not in [k for k, _ in kinds] and rec.pulses == []


def _poll_for(d: Rehastim2, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        d.poll()
        d.keep_alive()
        time.sleep(0.002)


def test_busy_then_newer_never_delivers_the_older_current():
    # The reproduction: update A (30 mA) answered busy after the newer B (0 mA)
    # was sent. Before the fix the driver re-sent A and the device delivered 30 mA for
    # 0.5 s while the driver's record said 0 mA.
    with _emu() as emu:
        d = Rehastim2(emu.port, CFG)
        d.arm()
        d.set_intensity((0,))
        _poll_for(d, 0.1)
        emu.inject("busy-then-newer")
        d.set_intensity((30,))  # A: its busy reply is held by the device
        time.sleep(0.01)
        d.set_intensity((0,))  # B: the device answers busy(A), then acknowledges B
        _poll_for(d, 0.5)
        assert d.stop() is True
        d.close()
        rec = emu.record()
    assert d.superseded_busy == 1 and d.sent_currents == (0,)
    assert rec.nonzero() == []  # 30 mA never delivered
    got = [(u.currents_ma, u.result) for u in rec.updates]
    assert got == [((0,), 0), ((30,), int(sm.Result.BUSY)), ((0,), 0)]  # A never re-sent
    assert rec.violations == []


def test_a_lost_ack_is_detected_at_the_next_update_and_names_its_command():
    with _emu() as emu:
        d = Rehastim2(emu.port, CFG)
        d.arm()
        d.set_intensity((0,))
        _poll_for(d, 0.1)
        emu.inject("lose-ack", 1)
        d.set_intensity((2,))
        lost = d._outstanding[-1].number
        time.sleep(PERIOD_S)
        d.set_intensity((4,))  # one period later: its acknowledgement comes first
        with pytest.raises(rehastim2.CommandFailed) as ei:
            _poll_for(d, 1.0)
        d.stop()
        d.close()
    e = ei.value
    assert e.number == lost and e.command == sm.Command.START_CHANNEL_LIST_MODE
    # found by the order of the replies when B's acknowledgement came, one period after
    # A, not by A's 150 ms deadline
    assert "answered the later" in str(e)


def test_a_device_record_that_cannot_be_written_does_not_stop_the_device(tmp_path):
    # a device has no record of its own to fail on: where device.csv cannot be written
    # (a full disk, here a folder in its place) the emulated one still answers (it
    # stopped before the handshake, and the host saw an internal EOFError)
    with _emu(csv_path=str(tmp_path)) as emu:
        link = RawLink(emu.port)
        try:
            link.connect()
            p = link.command(sm.Command.GET_STIMULATION_MODE)
            assert p.data == bytes((0, int(sm.StimulationMode.START)))
        finally:
            link.close()


def test_the_shared_sample_outlasts_a_writer_stopped_half_way(tmp_path):
    # A loaded machine can stop the emulator's writer between the two halves of a
    # sample; the read gave up after 1,000 spins and returned NaN, which the supervisor
    # took for a broken sensor ("non-finite sample at rest", a flaky CI failure)
    import struct

    from nmes.hardware.emulator import _SharedSample

    path = tmp_path / "sample"
    path.write_bytes(bytes(_SharedSample.SIZE))
    writer, reader = _SharedSample(str(path)), _SharedSample(str(path))
    try:
        writer.write(1.5, 0.25, -0.5)
        assert reader.read() == (1.5, 0.25, -0.5)
        seq = struct.unpack_from("d", writer._m, 0)[0]
        struct.pack_into("d", writer._m, 0, seq + 1.0)  # a write begun, never finished
        struct.pack_into("ddd", writer._m, 8, 9.0, 9.0, 9.0)
        assert reader.read() == (1.5, 0.25, -0.5)  # the last whole sample, with its time
        struct.pack_into("d", writer._m, 0, seq + 2.0)  # finished
        assert reader.read() == (9.0, 9.0, 9.0)
    finally:
        writer.close()
        reader.close()
