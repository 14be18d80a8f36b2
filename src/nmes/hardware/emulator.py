"""A RehaStim2 that speaks the real ScienceMode2 bytes, with a simulated knee behind it.

The emulator runs in its own process (so that the host's 1 kHz loop and the device never
share an interpreter lock, as on real hardware) and owns the master side of a
pseudo-terminal; the host opens the slave side with pyserial exactly as it would open
``/dev/ttyUSB0``. The device behaviour modelled (sciencemode.py cites the sources):

- the Init / InitAck handshake, GetStimulationMode, InitChannelListMode,
  StartChannelListMode (start and update), StopChannelListMode, Watchdog, with the
  acknowledgement result codes (0, -1 transfer, -2 parameter, -3 wrong mode, -8 busy);
- checksums and framing: a corrupt frame is counted and otherwise ignored;
- the 1200 ms watchdog: without a valid packet for 1.2 s the stimulation stops;
- one update per stimulation period: the latest update received before a pulse is the
  one applied; earlier ones in the same period are skipped (and counted);
- stimulation errors (electrode, emergency switch) sent as StimulationError packets, after
  which stimulation stays off until the host initialises again;
- injected link faults: no acknowledgements, late replies, error replies, busy replies,
  corrupt bytes, the serial link lost (the device keeps pulsing until its watchdog fires,
  as a real one would when the cable is pulled).

It records every pulse it delivers (monotonic timestamp, current per channel, pulse
width), every protocol violation it saw (out-of-range values, bad checksums) and its
events, to memory and to an optional CSV file flushed per pulse (so a test can read it
even after the host was killed).

Behind the device a simulated subject turns the delivered current into knee motion: the
current is mapped back to the controller's volts with the subject's calibration, delayed
by the electromechanical delay (about 70 ms, dissertation Fig. 5-5), held between pulses,
and drives a plant (any ``nmes.plants`` Plant; a small stand-in knee otherwise). The
encoder samples are published through shared memory at 1 kHz with their timestamps.
"""

from __future__ import annotations

import collections
import math
import multiprocessing as mp
import os
import select
import time
import tty
from dataclasses import dataclass, field
from typing import Any

import numpy as np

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

    def derivative(self, t, x, u, w, x_delayed):
        q, dq, a = x[:, 0], x[:, 1], x[:, 2]
        ddq = (
            -self.damping * dq
            - self.stiffness * q
            - self.mgl * np.sin(q)
            + self.torque_per_volt * a
            + w[:, 0]
        ) / self.inertia
        da = (u[:, 0] - a) / self.tau_activation_s
        return np.stack([dq, ddq, da], axis=1)


@dataclass(frozen=True, slots=True, kw_only=True)
class SubjectModel:
    """What stands behind the emulated device (picklable; built by the host)."""

    calibration: Calibration
    plant: Any = None  # a Plant with volts input; None -> StandInKnee()
    x0: Any = None  # (1, n_x) initial state; None -> plant.initial_state(1)
    input_delay_s: float = 0.070  # electromechanical delay (Fig. 5-5: about 70 ms)
    integration_step_s: float = 0.001
    channel: int = 0  # which stimulation channel drives the muscle (index in the list)


@dataclass(slots=True)
class Pulse:
    t: float
    currents_ma: tuple[int, ...]
    pulse_width_us: tuple[int, ...]


@dataclass(slots=True)
class Record:
    """Everything the emulated device saw and did (returned to the host by ``records``)."""

    pulses: list[Pulse] = field(default_factory=list)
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


class _Device:
    """The protocol state machine and the pulse generator (one process, one thread)."""

    def __init__(self, master: int, subject: SubjectModel, shared, csv_path: str | None):
        self.fd: int | None = master
        self.reader = sm.FrameReader()
        self.rec = Record()
        self.subject = subject
        self.shared = shared
        self.csv = open(csv_path, "w", buffering=1) if csv_path else None  # noqa: SIM115
        if self.csv:
            self.csv.write("kind,t,a,b\n")
        self.mode = sm.StimulationMode.START
        self.connected = False
        self.channels: tuple[int, ...] = ()
        self.interval_s = 0.0
        self.active: list[sm.ChannelSetting] | None = None
        self.pending: list[sm.ChannelSetting] | None = None
        self.next_pulse = 0.0
        self.last_valid_rx = time.monotonic()
        self.last_init_tx = 0.0
        self.number = 0
        # injected faults
        self.no_ack = False
        self.reply_delay_s = 0.0
        self.error_replies = 0
        self.error_code = int(sm.Result.TRANSFER_ERROR)
        self.busy_replies = 0
        self.delayed: collections.deque[tuple[float, bytes]] = collections.deque()
        # the subject
        plant = subject.plant if subject.plant is not None else StandInKnee()
        self.plant = plant
        x0 = subject.x0 if subject.x0 is not None else plant.initial_state(1)
        self.x = np.array(x0, dtype=float).reshape(1, -1)
        self.h = max(float(subject.integration_step_s), 0.0005)
        self.t_sim = time.monotonic()
        self.t0 = self.t_sim
        self.drive: collections.deque[tuple[float, float]] = collections.deque([(0.0, 0.0)])
        self.w = np.zeros((1, plant.n_q))
        self.nu = plant.n_u
        self._publish()

    # -- io --
    def event(self, kind: str, detail: str = "") -> None:
        t = time.monotonic()
        self.rec.events.append((t, kind, detail))
        if self.csv:
            self.csv.write(f"event,{t:.6f},{kind},{detail.replace(',', ';')}\n")

    def violation(self, what: str) -> None:
        t = time.monotonic()
        self.rec.violations.append((t, what))
        if self.csv:
            self.csv.write(f"violation,{t:.6f},{what.replace(',', ';')},\n")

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
        if self.no_ack:
            return
        self.send(sm.ack(p.number, cmd, result, *extra))

    # -- protocol --
    def handle(self, p: sm.Packet) -> None:
        self.rec.rx_packets += 1
        self.last_valid_rx = time.monotonic()
        c = p.command
        if c == sm.Command.INIT_ACK:
            self.connected = True
            self.event("connected")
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
            self.reply(p, ack, sm.Result.WRONG_MODE)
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
            self.mode = sm.StimulationMode.START
            self.reply(p, ack, sm.Result.OK)
            if was is sm.StimulationMode.STARTED:
                self.event("stopped", "StopChannelListMode")
        else:
            self.reply(p, ack, sm.Result.WRONG_MODE)

    def _init_clm(self, p: sm.Packet, ack: sm.Command) -> None:
        if self.mode is sm.StimulationMode.STARTED:
            self.reply(p, ack, sm.Result.WRONG_MODE)
            return
        try:
            cfg = sm.parse_init_channel_list_mode(p)
        except sm.ProtocolError as e:
            self.violation(f"InitChannelListMode: {e}")
            self.reply(p, ack, sm.Result.PARAMETER_ERROR)
            return
        self.channels = cfg.channels
        self.interval_s = cfg.interval_ms / 1000.0
        self.rec.interval_ms = cfg.interval_ms
        self.mode = sm.StimulationMode.INITIALIZED
        self.event("initialised", f"channels {cfg.channels} interval {cfg.interval_ms} ms")
        self.reply(p, ack, sm.Result.OK)

    def _start_clm(self, p: sm.Packet, ack: sm.Command) -> None:
        if self.mode not in (sm.StimulationMode.INITIALIZED, sm.StimulationMode.STARTED):
            self.violation("StartChannelListMode before InitChannelListMode")
            self.reply(p, ack, sm.Result.WRONG_MODE)
            return
        try:
            settings = sm.parse_start_channel_list_mode(p)
        except sm.ProtocolError as e:
            self.violation(f"StartChannelListMode: {e}")
            self.reply(p, ack, sm.Result.PARAMETER_ERROR)
            return
        bad = ""
        if len(settings) != len(self.channels):
            bad = f"{len(settings)} channel settings for {len(self.channels)} channels"
        for s in settings:
            if s.current_ma > sm.CURRENT_MAX_MA:
                bad = f"current {s.current_ma} mA above {sm.CURRENT_MAX_MA}"
            elif s.current_ma % sm.CURRENT_STEP_MA:
                bad = f"current {s.current_ma} mA not on the 2 mA grid"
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
        self.event("stimulation-error", code.name)
        self.send(sm.stimulation_error(self._next_number(), int(code)))

    def _next_number(self) -> int:
        self.number = (self.number + 1) % 256
        return self.number

    # -- time --
    def tick(self, now: float) -> None:
        while self.delayed and self.delayed[0][0] <= now:
            self._write(self.delayed.popleft()[1])
        if not self.connected and self.fd is not None and now - self.last_init_tx > 0.1:
            # The device announces itself until the host acknowledges ([PSM]: the host
            # waits for Init and answers InitAck with the same packet number).
            self.last_init_tx = now
            self._write(sm.init(self._next_number()))
        if self.mode is sm.StimulationMode.STARTED or self.connected:
            if now - self.last_valid_rx > sm.DEVICE_WATCHDOG_S:
                if self.mode is sm.StimulationMode.STARTED:
                    self.event("watchdog", "no valid packet for 1200 ms")
                self._halt("watchdog")
                self.mode = sm.StimulationMode.START
                self.connected = False
                self.last_valid_rx = now
        if self.mode is sm.StimulationMode.STARTED and now >= self.next_pulse:
            if self.pending is not None:
                self.active, self.pending = self.pending, None
            if self.active is not None:
                cur = tuple(s.current_ma for s in self.active)
                pw = tuple(s.pulse_width_us for s in self.active)
                self.rec.pulses.append(Pulse(now, cur, pw))
                if self.csv:
                    self.csv.write(f"pulse,{now:.6f},{' '.join(map(str, cur))},{pw[0]}\n")
                ma = cur[self.subject.channel] if self.subject.channel < len(cur) else 0
                self._set_drive(now, self.subject.calibration.to_volts(ma))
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
            self.x = _rk4(self.plant, t, self.x, u, self.w, h)
            self.t_sim += h
        if n:
            self._publish()

    def _publish(self) -> None:
        with self.shared.get_lock():
            self.shared[1] = self.t_sim
            self.shared[2] = float(self.x[0, 0])
            self.shared[3] = float(self.x[0, self.plant.n_q])
            self.shared[0] += 1.0


def _rk4(plant, t, x, u, w, h):
    def f(tt, xx):
        return plant.derivative(tt, xx, u, w, xx)

    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _device_main(conn, shared, subject: SubjectModel, csv_path: str | None) -> None:
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo, no line discipline: bytes pass unchanged
    conn.send(("port", os.ttyname(slave)))
    dev = _Device(master, subject, shared, csv_path)
    dev.event("powered")
    try:
        _serve(dev, conn)
    finally:
        if dev.csv:
            dev.csv.close()
        for fd in (dev.fd, slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass


def _serve(dev: _Device, conn) -> None:
    period = 0.001
    next_tick = time.monotonic()
    while True:
        now = time.monotonic()
        timeout = max(0.0, next_tick - now)
        ready: list = []
        if dev.fd is None:
            time.sleep(timeout)
        else:
            try:
                ready, _, _ = select.select([dev.fd], [], [], timeout)
            except (OSError, ValueError):
                ready = []
        if ready:
            try:
                chunk = os.read(dev.fd, 4096)
            except OSError:
                chunk = b""
            if chunk:
                before = dev.reader.errors
                for p in dev.reader.feed(chunk):
                    dev.handle(p)
                if dev.reader.errors != before:
                    dev.rec.rx_errors = dev.reader.errors
                    dev.violation(f"rejected frame: {dev.reader.last_error}")
            else:
                time.sleep(0.0005)  # EIO/empty: no host on the slave side for now
        now = time.monotonic()
        if now >= next_tick:
            dev.tick(now)
            next_tick += period
            if next_tick < now:
                next_tick = now + period
        while conn.poll(0):
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if not _control(dev, conn, msg):
                return


def _control(dev: _Device, conn, msg) -> bool:
    kind = msg[0]
    if kind == "shutdown":
        conn.send(("record", dev.rec))
        return False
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
        elif name == "reset-faults":
            dev.no_ack = False
            dev.reply_delay_s = 0.0
            dev.error_replies = dev.busy_replies = 0
        conn.send(("ok", name))
    return True


# ----------------------------------------------------------------------------------
# Host side
# ----------------------------------------------------------------------------------


class EmulatedEncoder:
    """AngleSensor over the emulator's shared memory (non-blocking, timestamped)."""

    def __init__(self, shared) -> None:
        self._shared = shared

    def read(self) -> AngleSample:
        with self._shared.get_lock():
            t, q, dq = self._shared[1], self._shared[2], self._shared[3]
        return AngleSample(t, q, dq)


class EmulatedRehastim2:
    """Start an emulated RehaStim2 process; ``port`` is the path to open with pyserial.

    Use as a context manager. ``inject(name)`` triggers a device-side fault; ``record()``
    returns the device's :class:`Record`; ``close()`` shuts it down and returns it.
    """

    DEVICE_FAULTS = (
        "no-ack",
        "late-reply",
        "error-reply",
        "busy",
        "electrode-error",
        "emergency-switch",
        "corrupt",
        "serial-lost",
        "reset-faults",
    )

    def __init__(self, subject: SubjectModel, *, csv_path: str | None = None) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.shared = ctx.Array("d", [0.0, time.monotonic(), 0.0, 0.0])
        self._proc = ctx.Process(
            target=_device_main,
            args=(child, self.shared, subject, csv_path),
            name="nmes-rehastim2-emulator",
            daemon=False,
        )
        self._proc.start()
        if not self._conn.poll(20.0):
            self._proc.kill()
            raise RuntimeError("the emulator did not start within 20 s")
        tag, self.port = self._conn.recv()
        self.encoder = EmulatedEncoder(self.shared)
        self._final: Record | None = None
        self.pid = self._proc.pid

    def __enter__(self) -> EmulatedRehastim2:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _ask(self, msg, timeout: float = 5.0):
        self._conn.send(msg)
        if not self._conn.poll(timeout):
            raise RuntimeError(f"the emulator did not answer {msg[0]!r}")
        return self._conn.recv()[1]

    def inject(self, name: str, arg: Any = None) -> None:
        if name not in self.DEVICE_FAULTS:
            raise ValueError(f"unknown device fault {name!r}; allowed: {self.DEVICE_FAULTS}")
        self._ask(("inject", name, arg))

    def record(self) -> Record:
        if self._final is not None:
            return self._final
        return self._ask(("records",))

    def close(self) -> Record | None:
        if self._final is None and self._proc.is_alive():
            try:
                self._final = self._ask(("shutdown",))
            except (RuntimeError, OSError, EOFError):
                pass
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout=2.0)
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
    return rec


def pulses_between(rec: Record, t0: float, t1: float = math.inf) -> list[Pulse]:
    return [p for p in rec.pulses if t0 <= p.t <= t1]
