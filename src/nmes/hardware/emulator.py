"""A RehaStim2 that speaks the real ScienceMode2 bytes, with a simulated knee behind it.

The emulator runs in its own process (so that the host's 1 kHz loop and the device never
share an interpreter lock, as on real hardware) and owns the master side of a
pseudo-terminal; the host opens the slave side with pyserial exactly as it would open
``/dev/ttyUSB0``. The device behaviour modelled (sciencemode.py cites the sources):

- the Init / InitAck handshake (Init repeated every 500 ms until answered; an InitAck
  -5, "incompatible version", leaves it unconnected), GetStimulationMode,
  InitChannelListMode, StartChannelListMode (start and update), StopChannelListMode,
  Watchdog, with the acknowledgement result codes (0, -1 transfer, -2 parameter, -3 wrong
  mode, -8 busy) of the document's section 4;
- checksums and framing ([SM2] 5.2): a frame with a bad checksum or length is answered
  with the command's acknowledgement carrying -1; other garbage is counted and ignored;
- the 1200 ms watchdog: without a valid packet for 1.2 s the stimulation stops, the
  modes are reset and the device announces itself again with Init;
- one update per stimulation period: the latest update received before a pulse is the
  one applied; earlier ones in the same period are skipped (and counted);
- stimulation errors (electrode, emergency switch) sent as StimulationError packets, after
  which stimulation stays off until the host initialises again;
- injected link faults: no acknowledgements, late replies, error replies, busy replies,
  corrupt bytes, the serial link lost (the device keeps pulsing until its watchdog fires,
  as a real one would when the cable is pulled).

It records every pulse it delivers (monotonic timestamp, current per channel, pulse
width), every update it received (with the result it answered), every protocol
violation it saw (out-of-range values, bad checksums) and its events, to memory and to
an optional CSV file flushed per line (so a test can read it even after the host was
killed).

Where the document ([SM2], shared/reference/ScienceMode2_protocol.txt) is silent, the
emulator's choices are listed in docs/hardware.md ("What the emulator assumes").

Behind the device a simulated subject turns the delivered current into knee motion: the
current is mapped back to the controller's volts with the subject's calibration, delayed
by the electromechanical delay (about 70 ms, dissertation Fig. 5-5), held between pulses,
and drives a plant (any ``nmes.plants`` Plant; a small stand-in knee otherwise). The
encoder samples are published through shared memory at 1 kHz with their timestamps.
"""

from __future__ import annotations

import collections
import math
import mmap
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import tty
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from nmes.engine.build import plant_step

from . import sciencemode as sm
from .calibration import Calibration
from .interfaces import AngleSample


@dataclass(frozen=True, slots=True, kw_only=True)
class StandInKnee:
    """Minimal knee on a leg-extension machine (a stand-in for nmes.plants.knee).

    States [q (rad), dq (rad/s), a (activation, V)]; input volts. Form of (2-1):
    J q'' = -b q' - k q - m g l sin(q) + g_u a + tau_d, with first-order activation.
    """

    n_q: int = 1
    n_u: int = 1
    state_names: tuple[str, ...] = ("q [rad]", "dq [rad/s]", "a [V]")
    input_unit: str = "V"
    state_delay_s: float = 0.0
    inertia: float = 0.4  # kg m^2, shank + foot + LEM load
    damping: float = 0.8  # N m s/rad
    stiffness: float = 2.0  # N m/rad
    mgl: float = 9.0  # N m, m g l of shank and a 4.5 kg load
    torque_per_volt: float = 0.35  # N m/V
    tau_activation_s: float = 0.08

    def initial_state(self, batch: int) -> np.ndarray:
        return np.zeros((batch, 3))

    def packed(self, batch: int) -> np.ndarray:
        return np.repeat(np.array([[getattr(self, k)] for k in STANDIN_FIELDS], float),
                         batch, axis=1)

    @property
    def engine_rhs(self):
        return standin_rhs

    def derivative(self, t, x, u, w, x_delayed):
        """The law :func:`standin_rhs` (the one the emulator integrates) with numpy."""
        B = x.shape[0]
        z = np.zeros(B)
        f = standin_rhs(t, x[:, 0], x[:, 1], x[:, 2], z, u[:, 0], u[:, 0], w[:, 0], z, z, z,
                        z, self.packed(B))
        return np.stack([np.broadcast_to(f[c], (B,)) for c in range(3)], axis=1)


STANDIN_FIELDS = ("inertia", "damping", "stiffness", "mgl", "torque_per_volt",
                  "tau_activation_s")


def standin_rhs(t, q, dq, a, x3, u, u1, w, d0, d1, d2, d3, p):
    """J q'' = -b q' - k q - m g l sin q + g_u a + tau_d; a' = (u - a) / tau_a."""
    ddq = (-p[1] * dq - p[2] * q - p[3] * np.sin(q) + p[4] * a + w) / p[0]
    return dq, ddq, (u - a) / p[5], 0.0 * x3


@dataclass(frozen=True, slots=True, kw_only=True)
class SubjectModel:
    """What stands behind the emulated device (picklable; built by the host)."""

    calibration: Calibration
    plant: Any = None  # a Plant with volts input; None -> StandInKnee()
    x0: Any = None  # (1, n_x) initial state; None -> plant.initial_state(1)
    input_delay_s: float = 0.070  # electromechanical delay (Fig. 5-5: about 70 ms)
    integration_step_s: float = 0.001
    channel: int = 0  # which stimulation channel drives the muscle (index in the list)
    sensor: Any = None  # an nmes.signals sensor model (encoder); None -> exact q, q'


@dataclass(slots=True)
class Pulse:
    t: float
    currents_ma: tuple[int, ...]
    pulse_width_us: tuple[int, ...]


@dataclass(slots=True)
class Update:
    """A StartChannelListMode the device received, and the result it answered."""

    t: float
    number: int
    currents_ma: tuple[int, ...]
    result: int


@dataclass(slots=True)
class Record:
    """Everything the emulated device saw and did (returned to the host by ``records``)."""

    pulses: list[Pulse] = field(default_factory=list)
    updates: list[Update] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    violations: list[tuple[float, str]] = field(default_factory=list)
    rx_errors: int = 0
    rx_packets: int = 0
    skipped_updates: int = 0
    interval_ms: float = 0.0

    def nonzero(self) -> list[Pulse]:
        return [p for p in self.pulses if any(c > 0 for c in p.currents_ma)]

    def last_nonzero_t(self) -> float | None:
        nz = self.nonzero()
        return nz[-1].t if nz else None

    def first_nonzero_t(self) -> float | None:
        nz = self.nonzero()
        return nz[0].t if nz else None

    def event_times(self, kind: str) -> list[float]:
        return [t for t, k, _ in self.events if k == kind]


# ----------------------------------------------------------------------------------
# Device side (runs in the emulator process)
# ----------------------------------------------------------------------------------

# SCHED_FIFO priority of the emulator process where permitted (root or CAP_SYS_NICE).
# Above the host loop's default (config.py, loop.realtime_priority = 10): a real device
# has its own processor, so nothing the host does (a spinning loop, a busy-wait) may
# delay it. The emulator never spins (it sleeps in select() between 1 ms ticks), so it
# cannot starve the host either.
EMULATOR_PRIORITY = 20
# A gap longer than this between two passes of the emulator's service loop is recorded
# as a "stall" event: the device process was not running, which a real device never
# does. It happens when the whole test machine stalls (a virtual machine descheduled by
# its host); the test harness uses it to tell such stalls from faults (hw_helpers.py).
STALL_S = 0.010


class _Device:
    """The protocol state machine and the pulse generator (one process, one thread)."""

    def __init__(
        self, master: int, subject: SubjectModel, shared, csv_path: str | None,
        protocol_version: int = sm.PROTOCOL_VERSION,
    ):
        self.fd: int | None = master
        self.protocol_version = protocol_version
        self.reader = sm.FrameReader()
        self.rec = Record()
        self.subject = subject
        self.shared = shared
        self.csv = None
        if csv_path:
            try:
                self.csv = open(csv_path, "w", buffering=1)  # noqa: SIM115
            except OSError:
                pass  # no record (the host's own writes fail and say why)
        self._record("kind,t,a,b\n")
        self.mode = sm.StimulationMode.START
        # True after the device stopped on its own (stimulation error, watchdog): an
        # update already on its way from the host then meets a stopped device; that is
        # refused ("wrong mode") but is no protocol violation by the host.
        self.stopped_by_device = False
        self.connected = False
        self.channels: tuple[int, ...] = ()
        self.interval_s = 0.0
        self.active: list[sm.ChannelSetting] | None = None
        self.pending: list[sm.ChannelSetting] | None = None
        self.next_pulse = 0.0
        self.last_valid_rx = time.monotonic()
        self.last_init_tx = -math.inf  # announce at once on power-up
        self.number = 0
        # injected faults
        self.no_ack = False
        self.reply_delay_s = 0.0
        self.error_replies = 0
        self.error_code = int(sm.Result.TRANSFER_ERROR)
        self.busy_replies = 0
        self.hold_next_busy = False  # busy-then-newer: the next update's busy reply waits
        self.held_busy: tuple[float, bytes] | None = None
        self.lose_acks = 0  # acknowledgements to leave unsent (a lost reply)
        self.shutdown_requested = False
        self.shutdown_t0 = 0.0
        self.fatigue = 1.0  # fraction of the muscle's response left (injected fatigue)
        self.delayed: collections.deque[tuple[float, bytes]] = collections.deque()
        # the subject
        plant = subject.plant if subject.plant is not None else StandInKnee()
        self.plant = plant
        # the engine's RK4 over the plant's law (the simulator's sources), interpreted:
        # a compile here would delay the device's first answer by tens of seconds
        self._step = plant_step(plant, compiled=False)
        x0 = subject.x0 if subject.x0 is not None else plant.initial_state(1)
        self.x = np.array(x0, dtype=float).reshape(1, -1)
        self.h = max(float(subject.integration_step_s), 0.0005)
        self.t_sim = time.monotonic()
        self.t0 = self.t_sim
        self.drive: collections.deque[tuple[float, float]] = collections.deque([(0.0, 0.0)])
        self.w = np.zeros((1, plant.n_q))
        self.nu = plant.n_u
        self.sensor = subject.sensor
        nq = plant.n_q
        if self.sensor is not None:
            self.sensor_state = self.sensor.init(1, self.x[:, :nq])
        self.t_pub = self.t_sim
        self._publish()

    def warm_up(self) -> None:
        u = np.zeros((1, self.nu))
        for _ in range(3):
            self._step(0.0, self.h, 1, self.x, u, self.w)
        self._publish()
        self.t_sim = self.t_pub = time.monotonic()
        self.last_valid_rx = self.t_sim

    # -- io --
    def _record(self, line: str) -> None:
        """One line of the device record (device.csv). A device does not stop for its
        record: where it cannot be written (a full disk) it ends there."""
        if self.csv is None:
            return
        try:
            self.csv.write(line)
        except OSError:
            self.close_record()

    def close_record(self) -> None:
        csv, self.csv = self.csv, None
        if csv is not None:
            try:
                csv.close()
            except OSError:
                pass

    def event(self, kind: str, detail: str = "") -> None:
        t = time.monotonic()
        self.rec.events.append((t, kind, detail))
        self._record(f"event,{t:.6f},{kind},{detail.replace(',', ';')}\n")

    def violation(self, what: str) -> None:
        t = time.monotonic()
        self.rec.violations.append((t, what))
        self._record(f"violation,{t:.6f},{what.replace(',', ';')},\n")

    def send(self, frame: bytes) -> None:
        if self.fd is None:
            return
        if self.reply_delay_s > 0:
            self.delayed.append((time.monotonic() + self.reply_delay_s, frame))
            return
        self._write(frame)

    def _write(self, frame: bytes) -> None:
        if self.fd is None:
            return
        try:
            os.write(self.fd, frame)
        except OSError:
            pass  # nobody listening: the host is gone; the watchdog will stop us

    def reply(self, p: sm.Packet, cmd: sm.Command, result: int, *extra: int) -> None:
        if p.command == sm.Command.START_CHANNEL_LIST_MODE:
            self._record_update(p, result)
        if self.no_ack:
            return
        if self.lose_acks > 0:
            self.lose_acks -= 1
            self.event("ack-lost", f"#{p.number}")
            return
        self.send(sm.ack(p.number, cmd, result, *extra))

    def _record_update(self, p: sm.Packet, result: int) -> None:
        try:
            cur = tuple(s.current_ma for s in sm.parse_start_channel_list_mode(p))
        except sm.ProtocolError:
            cur = ()
        t = time.monotonic()
        self.rec.updates.append(Update(t, p.number, cur, int(result)))
        self._record(f"update,{t:.6f},{' '.join(map(str, cur))},{int(result)} {p.number}\n")

    def bad_frame(self, b: sm.BadFrame) -> None:
        """[SM2] 5.2: a checksum or length error is answered with the command's ack
        carrying the transfer error (-1); not a valid packet for the watchdog."""
        ack = sm.ACK_OF.get(b.command) if b.command is not None else None
        if ack is None or not self.connected:
            return  # no acknowledgement to carry it (or not connected: see handle)
        self.event("transfer-error", f"#{b.number} command {b.command}: {b.why}")
        if not self.no_ack:
            self.send(sm.ack(b.number, ack, sm.Result.TRANSFER_ERROR))

    def release_held_busy(self) -> None:
        if self.held_busy is not None:
            frame, self.held_busy = self.held_busy[1], None
            self.send(frame)

    # -- protocol --
    def handle(self, p: sm.Packet) -> None:
        self.rec.rx_packets += 1
        self.last_valid_rx = time.monotonic()
        # busy-then-newer: the held busy reply goes out just before the answer to the
        # next command (the host has sent a newer update meanwhile).
        self.release_held_busy()
        c = p.command
        if c == sm.Command.INIT_ACK:
            if self.connected:
                return  # an answer to a repeated Init
            result = sm.to_signed(p.data[0]) if p.data else None
            if result == sm.Result.OK:
                self.connected = True
                self.event("connected")
            else:  # -5: the host refused our protocol version; keep announcing
                self.event("init-refused", f"InitAck result {result}")
            return
        if c == sm.Command.WATCHDOG:
            return
        ack = sm.ACK_OF.get(c)
        if ack is None:
            self.violation(f"unknown command {c}")
            if not self.no_ack:
                self.send(sm.encode_packet(p.number, sm.Command.UNKNOWN_COMMAND, bytes((c,))))
            return
        if not self.connected:
            # The document does not say what a device answers before the handshake; this
            # one answers nothing (docs/hardware.md, "What the emulator assumes").
            self.event("ignored", f"#{p.number} command {c} before InitAck")
            return
        if (self.hold_next_busy and c == sm.Command.START_CHANNEL_LIST_MODE
                and self.mode is not sm.StimulationMode.START):
            self.hold_next_busy = False
            self._record_update(p, sm.Result.BUSY)
            self.held_busy = (time.monotonic(), sm.ack(p.number, ack, sm.Result.BUSY))
            self.event("busy-held", f"#{p.number}")
            return
        if self.busy_replies > 0:
            self.busy_replies -= 1
            self.reply(p, ack, sm.Result.BUSY)
            return
        if self.error_replies > 0:
            self.error_replies -= 1
            self.reply(p, ack, self.error_code)
            return
        if c == sm.Command.GET_STIMULATION_MODE:
            self.reply(p, ack, sm.Result.OK, int(self.mode))
        elif c == sm.Command.INIT_CHANNEL_LIST_MODE:
            self._init_clm(p, ack)
        elif c == sm.Command.START_CHANNEL_LIST_MODE:
            self._start_clm(p, ack)
        elif c == sm.Command.STOP_CHANNEL_LIST_MODE:
            was = self.mode
            self._halt("stop command")
            self.stopped_by_device = False
            self.mode = sm.StimulationMode.START
            self.reply(p, ack, sm.Result.OK)
            if was is sm.StimulationMode.STARTED:
                self.event("stopped", "StopChannelListMode")
        else:
            self.reply(p, ack, sm.Result.WRONG_MODE)

    def _parsed(self, parse, name: str, p: sm.Packet, ack: sm.Command):
        """``parse(p)``, or None after a protocol violation answered with
        PARAMETER_ERROR."""
        try:
            return parse(p)
        except sm.ProtocolError as e:
            self.violation(f"{name}: {e}")
            self.reply(p, ack, sm.Result.PARAMETER_ERROR)
            return None

    def _init_clm(self, p: sm.Packet, ack: sm.Command) -> None:
        if self.mode is sm.StimulationMode.STARTED:
            self.reply(p, ack, sm.Result.WRONG_MODE)
            return
        cfg = self._parsed(sm.parse_init_channel_list_mode, "InitChannelListMode", p, ack)
        if cfg is None:
            return
        self.channels = cfg.channels
        self.interval_s = cfg.interval_ms / 1000.0
        self.rec.interval_ms = cfg.interval_ms
        self.mode = sm.StimulationMode.INITIALIZED
        self.stopped_by_device = False
        self.event("initialised", f"channels {cfg.channels} interval {cfg.interval_ms} ms")
        self.reply(p, ack, sm.Result.OK)

    def _start_clm(self, p: sm.Packet, ack: sm.Command) -> None:
        if self.mode not in (sm.StimulationMode.INITIALIZED, sm.StimulationMode.STARTED):
            if self.stopped_by_device:
                self.event("refused", "update after the device stopped on its own")
            else:
                self.violation("StartChannelListMode before InitChannelListMode")
            self.reply(p, ack, sm.Result.WRONG_MODE)
            return
        settings = self._parsed(sm.parse_start_channel_list_mode, "StartChannelListMode", p,
                                ack)
        if settings is None:
            return
        bad = ""
        if len(settings) != len(self.channels):
            bad = f"{len(settings)} channel settings for {len(self.channels)} channels"
        for s in settings:
            # [SM2] 4.3: any integer current in [0, 130] mA (no 2 mA grid in the protocol)
            if s.current_ma > sm.CURRENT_MAX_MA:
                bad = f"current {s.current_ma} mA above {sm.CURRENT_MAX_MA}"
            elif s.pulse_width_us > sm.PULSE_WIDTH_MAX_US:
                bad = f"pulse width {s.pulse_width_us} us above {sm.PULSE_WIDTH_MAX_US}"
            elif s.mode > 2:
                bad = f"pulse mode {s.mode}"
        if bad:
            self.violation(bad)
            self.reply(p, ack, sm.Result.PARAMETER_ERROR)
            return
        if self.pending is not None:
            self.rec.skipped_updates += 1  # one update per period: the newer one wins
        self.pending = settings
        if self.mode is sm.StimulationMode.INITIALIZED:
            self.mode = sm.StimulationMode.STARTED
            self.next_pulse = time.monotonic()
            self.event("started")
        self.reply(p, ack, sm.Result.OK)

    def _halt(self, why: str) -> None:
        self.active = None
        self.pending = None
        self._set_drive(time.monotonic(), 0.0)

    def stim_error(self, code: sm.StimulationErrorCode) -> None:
        self._halt(code.name)
        self.mode = sm.StimulationMode.START
        self.stopped_by_device = True
        self.event("stimulation-error", code.name)
        self.send(sm.stimulation_error(self._next_number(), int(code)))

    def _next_number(self) -> int:
        self.number = (self.number + 1) % 256
        return self.number

    # -- time --
    def tick(self, now: float) -> None:
        while self.delayed and self.delayed[0][0] <= now:
            self._write(self.delayed.popleft()[1])
        if self.held_busy is not None and now - self.held_busy[0] > 0.080:
            self.release_held_busy()  # within MaxResponseTime (100 ms) in any case
        if (not self.connected and self.fd is not None
                and now - self.last_init_tx >= sm.INIT_REPETITION_S):
            # The device announces itself every InitRepetitionTime until the host answers
            # ([SM2] 2.3, 5.3).
            self.last_init_tx = now
            self._write(sm.encode_packet(
                self._next_number(), sm.Command.INIT, bytes((self.protocol_version,))))
        if self.mode is sm.StimulationMode.STARTED or self.connected:
            if now - self.last_valid_rx > sm.DEVICE_WATCHDOG_S:
                if self.mode is sm.StimulationMode.STARTED:
                    self.event("watchdog", "no valid packet for 1200 ms")
                else:  # connected but idle: forget the host, announce ourselves again
                    self.event("disconnected", "no valid packet for 1200 ms")
                self._halt("watchdog")
                if self.mode is sm.StimulationMode.STARTED:
                    self.stopped_by_device = True
                self.mode = sm.StimulationMode.START
                self.connected = False
                self.last_init_tx = -math.inf  # "RehaStim2 sends the Init command" at once
                self.last_valid_rx = now
        if self.mode is sm.StimulationMode.STARTED and now >= self.next_pulse:
            if self.pending is not None:
                self.active, self.pending = self.pending, None
            if self.active is not None:
                cur = tuple(s.current_ma for s in self.active)
                pw = tuple(s.pulse_width_us for s in self.active)
                self.rec.pulses.append(Pulse(now, cur, pw))
                self._record(f"pulse,{now:.6f},{' '.join(map(str, cur))},{pw[0]}\n")
                ma = cur[self.subject.channel] if self.subject.channel < len(cur) else 0
                self._set_drive(now, self.fatigue * self.subject.calibration.to_volts(ma))
            # next pulse on the device's own grid; never bunch up after a late tick
            self.next_pulse += self.interval_s
            if self.next_pulse < now:
                self.next_pulse = now + self.interval_s
        self._integrate(now)

    def _set_drive(self, t: float, volts: float) -> None:
        if self.drive and self.drive[-1][1] == volts:
            return
        self.drive.append((t, volts))

    def _u_at(self, t: float) -> float:
        # the held drive at time t (the last change at or before t)
        while len(self.drive) > 1 and self.drive[1][0] <= t:
            self.drive.popleft()
        return self.drive[0][1] if self.drive[0][0] <= t else 0.0

    def _integrate(self, now: float) -> None:
        h = self.h
        d = self.subject.input_delay_s
        n = int((now - self.t_sim) / h)
        if n > 200:  # the process was descheduled: do not integrate a huge backlog at once
            self.t_sim = now - 200 * h
            n = 200
        for _ in range(n):
            t = self.t_sim - self.t0
            u = np.full((1, self.nu), self._u_at(self.t_sim - d))
            self.x = self._step(t, h, 1, self.x, u, self.w)
            self.t_sim += h
        if n:
            self._publish()

    def _publish(self) -> None:
        nq = self.plant.n_q
        q, dq = self.x[:, :nq], self.x[:, nq : 2 * nq]
        if self.sensor is not None:
            # the encoder: quantised angle, filtered backward-difference velocity
            dt = max(self.t_sim - self.t_pub, 1e-6)
            m, self.sensor_state = self.sensor.read(
                self.sensor_state, q, dq, np.full_like(q, np.nan), None, dt
            )
            q, dq = m.q, m.dq
        self.t_pub = self.t_sim
        self.shared.write(self.t_sim, float(q[0, 0]), float(dq[0, 0]))


class _SharedSample:
    """Seqlock over a small mmap'ed file: [seq, t, q, dq] as doubles.

    A file mapping (not multiprocessing shared memory) so that no resource tracker is
    involved and either side may die without leaving the other blocked.
    """

    SIZE = 32
    WAIT_S = 0.002  # s, at most, for a writer stopped half-way through a sample

    def __init__(self, path: str) -> None:
        self._f = open(path, "r+b")  # noqa: SIM115 - lives as long as the mapping
        self._m = mmap.mmap(self._f.fileno(), self.SIZE)
        self._last = (math.nan, math.nan, math.nan)

    def write(self, t: float, q: float, dq: float) -> None:
        seq = struct.unpack_from("d", self._m, 0)[0]
        struct.pack_into("d", self._m, 0, seq + 1.0)  # odd: write in progress
        struct.pack_into("ddd", self._m, 8, t, q, dq)
        struct.pack_into("d", self._m, 0, seq + 2.0)

    def read(self) -> tuple[float, float, float]:
        """The latest whole sample. A writer that the scheduler stopped half-way through
        one (a loaded machine) gets up to :data:`WAIT_S` to finish; then the last whole
        sample read is returned, with its own time, so that the supervisor sees its age.
        (The read gave up after 1,000 spins and returned NaN, which the supervisor took
        for a broken sensor: a flaky "non-finite sample at rest" fault in CI.)"""
        deadline = None
        while True:
            s0 = struct.unpack_from("d", self._m, 0)[0]
            if int(s0) % 2 == 0:
                t, q, dq = struct.unpack_from("ddd", self._m, 8)
                if struct.unpack_from("d", self._m, 0)[0] == s0:
                    self._last = (t, q, dq)
                    return self._last
                continue
            now = time.monotonic()
            if deadline is None:
                deadline = now + self.WAIT_S
            elif now > deadline:
                return self._last
            time.sleep(1e-5)  # give the writer the core

    def close(self) -> None:
        try:
            self._m.close()
            self._f.close()
        except (OSError, ValueError, BufferError):
            pass


def _child_main() -> None:
    """Entry point of the emulator process (started by :class:`EmulatedRehastim2`)."""
    # A device does not receive the host's Ctrl-C or SIGTERM: it stops on Stop or on
    # its watchdog only.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # The subject's law runs interpreted here; compiled (every other engine) it raises no
    # floating-point warnings, and here neither: a state that overflows is the trial's
    # abort, reported by the host, not numpy's reports on the host's terminal.
    np.seterr(all="ignore")
    try:  # a device has its own processor: give the emulator the best chance at its timing
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(EMULATOR_PRIORITY))
    except (OSError, AttributeError):
        pass
    fd = int(os.environ["NMES_EMULATOR_FD"])
    conn = Connection(fd)
    subject, shared_path, csv_path, options = conn.recv()
    shared = _SharedSample(shared_path)
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line discipline: bytes pass unchanged
    dev = _Device(master, subject, shared, csv_path, **options)
    dev.warm_up()  # compile/allocate before the host connects: replies must be prompt
    conn.send(("port", os.ttyname(slave)))
    dev.event("powered")
    try:
        _serve(dev, conn)
    finally:
        dev.close_record()
        for f in (dev.fd, slave):
            if f is not None:
                try:
                    os.close(f)
                except OSError:
                    pass
    # Powered off: the record was sent and the files are closed. Skip the interpreter's
    # teardown (20-40 ms measured, more under load): the host waits for this process to
    # end, within the 1 s it has to exit after SIGINT/SIGTERM (R11).
    os._exit(0)


def _serve(dev: _Device, conn) -> None:
    period = 0.001
    next_tick = time.monotonic()
    orphan_since: float | None = None
    last_pass = next_tick
    while True:
        now = time.monotonic()
        if now - last_pass > STALL_S:
            dev.event("stall", f"{(now - last_pass) * 1e3:.1f} ms")
        last_pass = now
        timeout = max(0.0, next_tick - now)
        ready: list = []
        if dev.fd is None:
            time.sleep(timeout)
        else:
            try:
                ready, _, _ = select.select([dev.fd], [], [], timeout)
            except (OSError, ValueError):
                ready = []
        if ready and not _receive(dev):
            time.sleep(0.0005)  # EIO/empty: no host on the slave side for now
        now = time.monotonic()
        if now >= next_tick:
            # A real device handles its UART continuously: what arrived before a pulse
            # (a Stop, say) is handled before it, even if this process was descheduled
            # between the select() above and now.
            if dev.fd is not None and _readable(dev.fd) and _receive(dev):
                now = time.monotonic()
            dev.tick(now)
            next_tick += period
            if next_tick < now:
                next_tick = now + period
        if dev.shutdown_requested and (
            dev.mode is not sm.StimulationMode.STARTED or now - dev.shutdown_t0 > 3.0
        ):
            dev.event("power-off")
            try:
                conn.send(("record", dev.rec))
            except OSError:
                pass
            return
        if orphan_since is None:
            try:
                while conn.poll(0):
                    if not _control(dev, conn, conn.recv()):
                        return
            except (EOFError, OSError):
                # The host process is gone (killed?). A real device stays powered: keep
                # pulsing until the watchdog stops us, then power down.
                orphan_since = now
                dev.event("host-gone")
        elif dev.mode is not sm.StimulationMode.STARTED and now - orphan_since > 0.5:
            return
        elif now - orphan_since > 30.0:
            return


def _readable(fd: int) -> bool:
    try:
        return bool(select.select([fd], [], [], 0)[0])
    except (OSError, ValueError):
        return False


def _receive(dev: _Device) -> bool:
    """Read and handle what the host sent; False if nothing could be read."""
    try:
        chunk = os.read(dev.fd, 4096)
    except OSError:
        chunk = b""
    if not chunk:
        return False
    before = dev.reader.errors
    for item in dev.reader.feed_items(chunk):
        if isinstance(item, sm.Packet):
            dev.handle(item)
        else:
            dev.bad_frame(item)
    if dev.reader.errors != before:
        dev.rec.rx_errors = dev.reader.errors
        dev.violation(f"rejected frame: {dev.reader.last_error}")
    return True


def _control(dev: _Device, conn, msg) -> bool:
    kind = msg[0]
    if kind == "shutdown":
        # Power off only once not stimulating: a host that lost the link cannot stop a
        # real device either; the device's watchdog must end the stimulation first.
        dev.shutdown_requested = True
        dev.shutdown_t0 = time.monotonic()
        return True
    if kind == "records":
        conn.send(("record", dev.rec))
    elif kind == "inject":
        name, arg = msg[1], msg[2]
        dev.event("inject", name)
        if name == "no-ack":
            dev.no_ack = True
        elif name == "late-reply":
            dev.reply_delay_s = float(arg if arg is not None else 0.3)
        elif name == "error-reply":
            dev.error_replies = int(arg if arg is not None else 1000)
            dev.error_code = int(sm.Result.TRANSFER_ERROR)
        elif name == "busy":
            dev.busy_replies = int(arg if arg is not None else 1)
        elif name == "busy-then-newer":
            dev.hold_next_busy = True
        elif name == "lose-ack":
            dev.lose_acks = int(arg if arg is not None else 1)
        elif name == "electrode-error":
            dev.stim_error(sm.StimulationErrorCode.ELECTRODE_ERROR)
        elif name == "emergency-switch":
            dev.stim_error(sm.StimulationErrorCode.EMERGENCY_SWITCH)
        elif name == "corrupt":
            # garbage, a frame with a bad checksum, and a truncated frame
            good = sm.ack(0, sm.Command.START_CHANNEL_LIST_MODE_ACK, 0)
            bad = bytearray(good)
            bad[2] ^= 0xFF
            dev._write(b"\x00\x13\x37" + bytes(bad) + good[:4])
        elif name == "serial-lost":
            if dev.fd is not None:
                os.close(dev.fd)
                dev.fd = None
            dev.event("link-lost")
        elif name == "fatigue":
            dev.fatigue = float(arg if arg is not None else 0.2)
        elif name == "reset-faults":
            dev.no_ack = False
            dev.reply_delay_s = 0.0
            dev.error_replies = dev.busy_replies = dev.lose_acks = 0
            dev.hold_next_busy = False
        conn.send(("ok", name))
    return True


# ----------------------------------------------------------------------------------
# Host side
# ----------------------------------------------------------------------------------


class EmulatedEncoder:
    """AngleSensor over the emulator's shared sample (non-blocking, timestamped)."""

    def __init__(self, shared: _SharedSample) -> None:
        self._shared = shared

    def read(self) -> AngleSample:
        return AngleSample(*self._shared.read())


class EmulatedRehastim2:
    """Start an emulated RehaStim2 process; ``port`` is the path to open with pyserial.

    Use as a context manager. ``inject(name)`` triggers a device-side fault; ``record()``
    returns the device's :class:`Record`; ``close()`` shuts it down and returns it. The
    emulator is a separate program (``python -c ...``), so a host killed with SIGKILL
    leaves it running like a real device: it stops on its own watchdog.
    """

    DEVICE_FAULTS = (
        "no-ack",
        "late-reply",
        "error-reply",
        "busy",
        "busy-then-newer",
        "lose-ack",
        "electrode-error",
        "emergency-switch",
        "corrupt",
        "serial-lost",
        "fatigue",
        "reset-faults",
    )

    def __init__(
        self,
        subject: SubjectModel,
        *,
        csv_path: str | None = None,
        start_timeout_s: float = 30,
        protocol_version: int = sm.PROTOCOL_VERSION,
    ) -> None:
        fd, self._shared_path = tempfile.mkstemp(prefix="nmes-encoder-")
        os.write(fd, struct.pack("dddd", 0.0, time.monotonic(), 0.0, 0.0))
        os.close(fd)
        self._shared = _SharedSample(self._shared_path)
        parent, child = socket.socketpair()
        env = dict(os.environ, NMES_EMULATOR_FD=str(child.fileno()))
        self._proc = subprocess.Popen(
            [sys.executable, "-c", "from nmes.hardware.emulator import _child_main; _child_main()"],
            pass_fds=(child.fileno(),),
            env=env,
            stdin=subprocess.DEVNULL,
            start_new_session=True,  # not in the host's process group (Ctrl-C)
        )
        child.close()
        self._sock = parent
        self._conn = Connection(os.dup(parent.fileno()))
        self._conn.send(
            (subject, self._shared_path, csv_path, {"protocol_version": int(protocol_version)})
        )
        if not self._conn.poll(start_timeout_s):
            self._proc.kill()
            raise RuntimeError(f"the emulator did not start within {start_timeout_s} s")
        try:
            _tag, self.port = self._conn.recv()
        except EOFError:  # it ended before it was ready (its traceback is on stderr)
            raise RuntimeError(f"the emulator ended before it was ready (exit status "
                               f"{self._proc.wait(timeout=5.0)})") from None
        self.encoder = EmulatedEncoder(self._shared)
        self._final: Record | None = None
        self.pid = self._proc.pid

    def __enter__(self) -> EmulatedRehastim2:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _ask(self, msg, timeout: float = 5.0, want: str = ""):
        self._conn.send(msg)
        t_end = time.monotonic() + timeout
        while True:
            left = t_end - time.monotonic()
            if left <= 0 or not self._conn.poll(left):
                raise RuntimeError(f"the emulator did not answer {msg[0]!r}")
            tag, value = self._conn.recv()
            if not want or tag == want:
                return value  # (acknowledgements of earlier injections are skipped)

    def inject(self, name: str, arg: Any = None, *, wait: bool = True) -> None:
        """Trigger a device fault. ``wait=False`` (used from inside the control loop)
        does not block on the emulator's acknowledgement."""
        if name not in self.DEVICE_FAULTS:
            raise ValueError(f"unknown device fault {name!r}; allowed: {self.DEVICE_FAULTS}")
        if wait:
            self._ask(("inject", name, arg), want="ok")
        else:
            self._conn.send(("inject", name, arg))

    def record(self) -> Record:
        if self._final is not None:
            return self._final
        return self._ask(("records",), want="record")

    def close(self) -> Record | None:
        if self._final is None and self._proc.poll() is None:
            try:
                self._final = self._ask(("shutdown",), want="record")
            except (RuntimeError, OSError, EOFError):
                pass
        try:
            self._proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait(timeout=2.0)
        for c in (self._conn, self._sock):
            try:
                c.close()
            except OSError:
                pass
        self._shared.close()
        try:
            os.unlink(self._shared_path)
        except OSError:
            pass
        return self._final


def read_csv_record(path: str) -> Record:
    """Read the per-pulse CSV an emulator wrote (complete up to its last line)."""
    rec = Record()
    with open(path) as f:
        next(f, None)
        for line in f:
            parts = line.rstrip("\n").split(",")
            if len(parts) < 4:
                continue  # a line cut short
            kind, t = parts[0], float(parts[1])
            if kind == "pulse":
                cur = tuple(int(x) for x in parts[2].split())
                rec.pulses.append(Pulse(t, cur, (int(parts[3]),) * len(cur)))
            elif kind == "event":
                rec.events.append((t, parts[2], parts[3]))
            elif kind == "violation":
                rec.violations.append((t, parts[2]))
            elif kind == "update":
                cur = tuple(int(x) for x in parts[2].split())
                result, number = (int(x) for x in parts[3].split())
                rec.updates.append(Update(t, number, cur, result))
    return rec


def pulses_between(rec: Record, t0: float, t1: float = math.inf) -> list[Pulse]:
    return [p for p in rec.pulses if t0 <= p.t <= t1]
