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
