"""Driver and device handshake: a link left quiet before arming, and what arming checks.

Between the driver's handshake and ``arm`` the host loads the controller and collects
garbage; nothing may feed the keep-alive then but the control loop (pysciencemode hazard
1, R5), so on a loaded machine the device watchdog (1200 ms) can fire while the device is
connected and idle. The device then forgets the connection and announces itself again
with Init, and answers "wrong mode" to anything else. ``arm`` must re-handshake (bounded,
R6) instead of failing the trial at t = 0, and must never arm a device that stimulates.
"""

from __future__ import annotations

import time

import pytest

from nmes.hardware import rehastim2
from nmes.hardware import sciencemode as sm
from nmes.hardware.config import load_config
from nmes.hardware.emulator import EmulatedRehastim2, SubjectModel
from nmes.hardware.interfaces import DeviceError
from nmes.hardware.rehastim2 import Rehastim2

CFG = load_config(None)


def test_arm_after_the_device_watchdog_fired_while_idle():
    with EmulatedRehastim2(SubjectModel(calibration=CFG.calibration_map())) as emu:
        d = Rehastim2(emu.port, CFG)
        time.sleep(sm.DEVICE_WATCHDOG_S + 0.3)  # the host busy before arming
        d.arm()
        assert d.reconnects >= 1
        d.set_intensity((0,))  # accepted: the device knows the host again
        assert d.stop() is True
        d.close()
        rec = emu.record()
    kinds = [k for _, k, _ in rec.events]
    assert "disconnected" in kinds  # the idle watchdog really fired before arming
    assert "initialised" in kinds and rec.violations == []
    assert rec.nonzero() == []


class ScriptedPort:
    """A pyserial stand-in: a device that answers from a script, one reply per command."""

    def __init__(self, script):
        self.script = list(script)  # per received command: a function of the packet
        self.rx = bytearray()
        self.reader = sm.FrameReader()
        self.commands: list[int] = []
        self.number = 100
        self._init()

    def _init(self):
        self.number += 1
        self.rx += sm.init(self.number)

    @property
    def in_waiting(self):
        return len(self.rx)

    def read(self, n):
        out, self.rx = bytes(self.rx[:n]), self.rx[n:]
        return out

    def write(self, frame):
        for p in self.reader.feed(frame):
            if p.command in (sm.Command.INIT_ACK, sm.Command.WATCHDOG):
                continue
            self.commands.append(p.command)
            reply = self.script.pop(0)(self, p) if self.script else b""
            self.rx += reply
        return len(frame)

    def close(self):
        pass


def _ok(port, p, *extra):
    return sm.ack(p.number, sm.ACK_OF[p.command], sm.Result.OK, *extra)


def _mode(mode):
    return lambda port, p: _ok(port, p, int(mode))


def _refused_then_init(port, p):
    # the device's watchdog fired just before the command arrived: "wrong mode", then
    # its Init on the next announcement
    reply = sm.ack(p.number, sm.ACK_OF[p.command], sm.Result.WRONG_MODE)
    port.number += 1
    return reply + sm.init(port.number)


def _open(monkeypatch, port):
    monkeypatch.setattr(rehastim2, "open_serial", lambda _p: port)
    return Rehastim2("scripted", CFG, connect_timeout_s=0.5)


def test_arm_reconnects_when_initchannellistmode_meets_a_reset_device(monkeypatch):
    G, ICLM = sm.Command.GET_STIMULATION_MODE, sm.Command.INIT_CHANNEL_LIST_MODE
    port = ScriptedPort([_mode(sm.StimulationMode.START),  # handshake
                         _mode(sm.StimulationMode.START), _refused_then_init,  # arm: reset
                         _mode(sm.StimulationMode.START), _ok])  # arm again
    d = _open(monkeypatch, port)
    d.arm()
    assert d.reconnects == 1
    assert port.commands == [G, G, ICLM, G, ICLM]


def test_arm_without_a_new_init_keeps_the_refusal(monkeypatch):
    # "wrong mode" with no Init after it: not a reset device; the refusal stands (R10)
    def refused(port, p):
        return sm.ack(p.number, sm.ACK_OF[p.command], sm.Result.WRONG_MODE)

    port = ScriptedPort([_mode(sm.StimulationMode.START), _mode(sm.StimulationMode.START),
                         refused])
    d = _open(monkeypatch, port)
    with pytest.raises(DeviceError, match="wrong-mode"):
        d.arm()
    assert d.reconnects == 0


def test_arm_refuses_a_device_that_is_already_stimulating(monkeypatch):
    port = ScriptedPort([_mode(sm.StimulationMode.START), _mode(sm.StimulationMode.STARTED)])
    d = _open(monkeypatch, port)
    with pytest.raises(DeviceError, match="already stimulating"):
        d.arm()
    assert sm.Command.INIT_CHANNEL_LIST_MODE not in port.commands


def test_reconnections_before_arming_are_bounded(monkeypatch):
    port = ScriptedPort([_mode(sm.StimulationMode.START)] + [_refused_then_init] * 20)
    d = _open(monkeypatch, port)
    with pytest.raises(DeviceError, match="wrong-mode"):
        d.arm()
    assert d.reconnects == rehastim2.RECONNECTS_BEFORE_ARM


def test_a_wait_keeps_the_packets_that_follow_its_acknowledgement(monkeypatch):
    # an acknowledgement and a StimulationError in one read: the error must not be lost
    def ok_then_error(port, p):
        return _ok(port, p) + sm.stimulation_error(port.number + 1, -2)

    port = ScriptedPort([_mode(sm.StimulationMode.START), _mode(sm.StimulationMode.START),
                         ok_then_error])
    d = _open(monkeypatch, port)
    d.arm()
    with pytest.raises(DeviceError, match="electrode"):
        d.poll()


# --- issue 13: acknowledgements by number, busy-then-newer, Init, deadlines ---------------


class FakeClock:
    """Monotonic seconds that advance only when told (deadlines without waiting)."""

    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


class RecordingPort(ScriptedPort):
    """ScriptedPort that also keeps every packet the driver sent."""

    def __init__(self, script):
        self.sent = []
        super().__init__(script)

    def write(self, frame):
        self.sent += sm.FrameReader().feed(frame)
        return super().write(frame)


def _armed_recording(monkeypatch, script, clock=None):
    port = RecordingPort([_mode(sm.StimulationMode.START), _mode(sm.StimulationMode.START),
                          _ok, *script])
    monkeypatch.setattr(rehastim2, "open_serial", lambda _p: port)
    kw = {"clock": clock} if clock else {}
    d = Rehastim2("scripted", CFG, connect_timeout_s=0.5, **kw)
    d.arm()
    return d, port


def _sent_currents(port):
    return [sm.parse_start_channel_list_mode(p)[0].current_ma for p in port.sent
            if p.command == sm.Command.START_CHANNEL_LIST_MODE]


def test_busy_then_newer_never_resends_the_older_update(monkeypatch):
    # The sequence: update A (30 mA) answered busy only after the newer update B
    # (0 mA) was sent; B acknowledged. The driver must not send A again.
    held = {}

    def hold(port, p):
        held["a"] = p.number
        return b""

    def busy_a_then_ok_b(port, p):
        return (sm.ack(held["a"], sm.Command.START_CHANNEL_LIST_MODE_ACK, sm.Result.BUSY)
                + _ok(port, p))

    d, port = _armed_recording(monkeypatch, [hold, busy_a_then_ok_b])
    d.set_intensity((30,))
    d.set_intensity((0,))
    d.poll()
    d.poll()
    assert _sent_currents(port) == [30, 0]  # nothing after B
    assert d.superseded_busy == 1 and d.sent_currents == (0,)
    assert d.poll().pending_acks == 0


def test_busy_on_the_latest_update_resends_the_latest_values(monkeypatch):
    def busy(port, p):
        return sm.ack(p.number, sm.ACK_OF[p.command], sm.Result.BUSY)

    d, port = _armed_recording(monkeypatch, [_ok, busy, _ok])
    d.set_intensity((10,))
    d.set_intensity((12,))
    d.poll()
    assert _sent_currents(port) == [10, 12, 12]
    assert d.poll().pending_acks == 0 and d.superseded_busy == 0


def test_a_lost_ack_is_caught_at_the_next_ack_and_attributed_to_its_command(monkeypatch):
    clock = FakeClock()
    lost = {}

    def drop(port, p):
        lost["n"] = p.number
        return b""

    d, port = _armed_recording(monkeypatch, [drop, _ok], clock=clock)
    d.set_intensity((10,))
    clock.t += CFG.interval_ms / 1000  # one period later, the next update
    d.set_intensity((12,))
    clock.t += 0.002
    with pytest.raises(rehastim2.CommandFailed) as ei:
        d.poll()  # 35.5 ms after the lost one: long before its 150 ms deadline
    e = ei.value
    assert e.kind == "no-ack" and e.command == sm.Command.START_CHANNEL_LIST_MODE
    assert e.number == lost["n"] and f"#{lost['n']}" in str(e)


def test_a_missing_ack_times_out_on_its_own_deadline(monkeypatch):
    clock = FakeClock()
    d, port = _armed_recording(monkeypatch, [lambda port, p: b""], clock=clock)
    d.set_intensity((10,))
    n = port.sent[-1].number
    clock.t += rehastim2.ACK_TIMEOUT_S - 0.001
    d.poll()  # not yet
    clock.t += 0.002
    with pytest.raises(rehastim2.CommandFailed, match=f"#{n} within 150 ms"):
        d.poll()


def test_stale_acks_are_ignored(monkeypatch):
    # A late answer to an earlier command (wrong number), here claiming "stimulating",
    # must neither complete the query nor make arming refuse.
    def stale_then_right(port, p):
        stale = sm.ack((p.number - 1) % 256, sm.Command.GET_STIMULATION_MODE_ACK, 0,
                       int(sm.StimulationMode.STARTED))
        return stale + _ok(port, p, int(sm.StimulationMode.START))

    port = ScriptedPort([_mode(sm.StimulationMode.START), stale_then_right, _ok])
    d = _open(monkeypatch, port)
    d.arm()
    assert d.stale_acks == 1


def test_a_stale_update_ack_does_not_complete_the_outstanding_update(monkeypatch):
    clock = FakeClock()

    def wrong_number(port, p):
        return sm.ack((p.number + 7) % 256, sm.Command.START_CHANNEL_LIST_MODE_ACK, 0)

    d, port = _armed_recording(monkeypatch, [wrong_number], clock=clock)
    d.set_intensity((10,))
    assert d.poll().pending_acks == 1 and d.stale_acks == 1
    clock.t += rehastim2.ACK_TIMEOUT_S + 0.001
    with pytest.raises(rehastim2.CommandFailed, match="no acknowledgement"):
        d.poll()


def test_protocol_version_mismatch_is_answered_initack_minus_5(monkeypatch):
    class OtherVersion(RecordingPort):
        def _init(self):
            self.number += 1
            self.rx += sm.encode_packet(self.number, sm.Command.INIT, b"\x02")

    port = OtherVersion([])
    monkeypatch.setattr(rehastim2, "open_serial", lambda _p: port)
    with pytest.raises(DeviceError, match="version 2") as ei:
        Rehastim2("scripted", CFG, connect_timeout_s=0.5)
    assert ei.value.kind == "protocol-version"
    acks = [p for p in port.sent if p.command == sm.Command.INIT_ACK]
    assert acks == [sm.Packet(port.number, sm.Command.INIT_ACK, bytes((0xFB,)))]  # -5
    assert not [p for p in port.sent if p.command != sm.Command.INIT_ACK]


def _silent_then_init(port, p):
    # a device that reset answers nothing until the handshake, then announces itself
    port.number += 1
    return sm.init(port.number)


def _ok_then_init(port, p):
    # a device that reset answers the query (start mode) and then announces itself
    port.number += 1
    return _ok(port, p, int(sm.StimulationMode.START)) + sm.init(port.number)


@pytest.mark.parametrize("reset,extra", [
    (_silent_then_init, []),
    (_refused_then_init, []),
    # answered, then the Init: the InitChannelListMode sent meanwhile is given up
    (_ok_then_init, [_ok]),
])
def test_reconnect_rests_on_the_init_whatever_the_reply(monkeypatch, reset, extra):
    # The document lists 0, -1, -8 for GetStimulationModeAck; what a reset device answers
    # before the new handshake is not stated. The driver re-handshakes on the Init alone.
    G, ICLM = sm.Command.GET_STIMULATION_MODE, sm.Command.INIT_CHANNEL_LIST_MODE
    port = ScriptedPort([_mode(sm.StimulationMode.START), reset, *extra,
                         _mode(sm.StimulationMode.START), _ok])
    d = _open(monkeypatch, port)
    t0 = time.monotonic()
    d.arm()
    assert time.monotonic() - t0 < rehastim2.CONFIG_TIMEOUT_S  # ended on the Init, not a timeout
    assert d.reconnects == 1
    assert port.commands[:2] == [G, G] and port.commands[-1] == ICLM


class FloodPort(ScriptedPort):
    """A device that never stops sending (stale acknowledgements), never its answer."""

    def __init__(self, clock, with_init=True):
        self.clock = clock
        super().__init__([])
        if not with_init:
            self.rx.clear()

    @property
    def in_waiting(self):
        self.clock.t += 0.0005  # every read takes a little time
        self.rx += sm.ack(250, sm.Command.STOP_CHANNEL_LIST_MODE_ACK, 0)
        return len(self.rx)


@pytest.mark.parametrize("with_init", [True, False])
def test_packet_loops_honour_their_deadline_while_packets_keep_arriving(
        monkeypatch, with_init):
    clock = FakeClock()
    port = FloodPort(clock, with_init)
    monkeypatch.setattr(rehastim2, "open_serial", lambda _p: port)
    t0 = clock.t
    with pytest.raises(DeviceError, match="no GET_STIMULATION_MODE_ACK|no Init"):
        Rehastim2("scripted", CFG, clock=clock, connect_timeout_s=0.5)
    # the handshake waits (0.5 s for Init, 1 s per query) ended on their deadlines
    assert clock.t - t0 < 0.5 + 3 * (rehastim2.CONFIG_TIMEOUT_S + 0.01)


def test_stop_honours_its_deadline_under_a_flood(monkeypatch):
    clock = FakeClock()
    d, port = _armed_recording(monkeypatch, [], clock=clock)
    flood = sm.ack(250, sm.Command.STOP_CHANNEL_LIST_MODE_ACK, 0)  # not our Stop's number

    class Flooding:
        def __get__(self, obj, typ=None):
            clock.t += 0.0005
            port.rx += flood
            return len(port.rx)

    monkeypatch.setattr(type(port), "in_waiting", Flooding())
    t0 = clock.t
    assert d.stop() is False
    assert clock.t - t0 <= rehastim2.ACK_TIMEOUT_S + 0.001


def test_missing_pyserial_names_the_extra(monkeypatch, tmp_path, capsys):
    import sys

    from nmes.hardware import cli

    monkeypatch.setitem(sys.modules, "serial", None)  # "import serial" raises ImportError
    rc = cli.main(["hw", "run", "rise-dual-period", "--device", "emulator",
                   "--duration", "1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert 'pip install "nmes[hardware]"' in err
    assert not (tmp_path / "o").exists()
