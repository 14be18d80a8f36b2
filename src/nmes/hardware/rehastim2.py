"""RehaStim2 driver speaking ScienceMode2 directly over pyserial (no pysciencemode).

The project owns, here, everything safety.md lists as hazards of the published driver
(pysciencemode 1.1.5):

1. No background keep-alive thread. ``keep_alive`` is called only by the supervisor's
   heartbeat, i.e. by the control loop; a hung loop sends nothing and the device's
   1200 ms watchdog ends stimulation.
2. No threads at all, hence none that keep a crashed process alive; nothing uses
   ``atexit``. Stop is sent by the caller's ``finally`` and signal handlers (cli.py).
3. Every read is non-blocking or bounded: replies are due within 100 ms ([SM2]); an
   acknowledgement not received within ``ack_timeout_s`` (150 ms) is a fault.
4. Values are validated before any packet is built: exact integers, finite by
   construction, in range; NaN never reaches packet building.
5. Validation happens before anything is stored: a refused value changes no state.
6. Currents must already be on the 2 mA grid of the RehaStim2 manual (the driver's
   policy; the protocol takes any integer 0-130 mA); the supervisor quantises with
   rounding and a clamp; nothing is truncated with ``int()``.
7. The driver is tested against a protocol-level emulator (emulator.py), no device needed.

Error handling (R6, R10): any error reply, stimulation error, unexpected Init (device
reset) once armed, missing acknowledgement or serial exception raises
:class:`DeviceError`; the supervisor latches it. "Busy" (-8) is the only reply that is
retried, at most ``busy_retries`` times, and only ever with the newest values: a busy
update that a newer update has overtaken is dropped, never sent again (an older current
must never follow a newer one).

Acknowledgements ([SM2] 2.2: the device echoes the PC's packet number) are matched on
packet number and type. Every command in flight is kept with its number; an
acknowledgement that matches none (the late answer to a command given up on) is
ignored and counted in ``stale_acks``. The device answers in order, so when a later
command is acknowledged while an earlier one is not, the earlier acknowledgement is
lost: that is a fault at once, named after the earlier command and its number, without
waiting for its 150 ms deadline.

Before arming, the link may go quiet for longer than the device watchdog (1200 ms): the
host loads the controller, collects garbage, and nothing may feed the keep-alive but the
control loop (hazard 1). A device whose watchdog fired while connected resets its modes
and announces itself again with Init, every 500 ms until answered ([SM2] 2.3, 5.2).
What it answers to commands in between, the document does not say. So the decision to
re-handshake rests on the Init alone, never on a particular reply: while arming, a
command that fails (a refusal of any code, or no answer) after an Init arrived is sent
again once that Init has been answered, at most ``RECONNECTS_BEFORE_ARM`` times. A wait
also ends as soon as such an Init arrives (the device forgot the command). A device
that reports it is already stimulating is refused. Nothing can stimulate before
InitChannelListMode and the first update, so this reconnection is not a retry of a
refused stimulation command (R10 applies from arming on).

Init carries the protocol version; one other than :data:`sm.PROTOCOL_VERSION` is answered
InitAck -5 ([SM2] 4.1) and the connection fails with kind ``protocol-version``.
"""

from __future__ import annotations

import collections
import itertools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from . import sciencemode as sm
from .config import HardwareConfig
from .interfaces import DeviceError, DeviceStatus

ACK_TIMEOUT_S = sm.DEVICE_MAX_REPLY_S + 0.05  # R6: 100 ms plus margin
CONFIG_TIMEOUT_S = 1.0  # bounded wait for handshake/arm replies (nothing stimulates yet)
KEEP_ALIVE_AFTER_S = 0.5  # send Watchdog if nothing else was sent for this long
RECONNECTS_BEFORE_ARM = 2  # device re-initialisations tolerated while arming (module doc)
PYSERIAL_MISSING = 'pyserial is not installed; install the extra: pip install "nmes[hardware]"'


class CommandFailed(DeviceError):
    """A command refused by the device or not acknowledged in time, attributed to the
    command and its packet number."""

    def __init__(self, kind: str, message: str, command: sm.Command, number: int):
        super().__init__(kind, message)
        self.command = command
        self.number = number


@dataclass(slots=True)
class _Outstanding:
    number: int  # packet number sent; the acknowledgement echoes it ([SM2] 2.2)
    command: sm.Command
    ack: sm.Command
    data: bytes
    deadline: float
    retries: int
    cid: int  # the logical command: a busy retry keeps it
    reply: sm.Packet | None = None


_RESULT_KIND = {
    sm.Result.TRANSFER_ERROR: "transfer-error",
    sm.Result.PARAMETER_ERROR: "parameter-error",
    sm.Result.WRONG_MODE: "wrong-mode",
    sm.Result.BUSY: "busy",
}
_STIM_ERROR_KIND = {
    sm.StimulationErrorCode.EMERGENCY_SWITCH: "emergency-switch",
    sm.StimulationErrorCode.ELECTRODE_ERROR: "electrode",
    sm.StimulationErrorCode.STIMULATION_MODULE_ERROR: "stimulation-module",
}


def open_serial(port: str):
    """Open the port with the RehaStim2's settings ([SM2] 2.1: 460800 baud, 8E1)."""
    import serial  # optional dependency: nmes[hardware]

    return serial.serial_for_url(
        port,
        baudrate=sm.BAUD_RATE,
        bytesize=serial.EIGHTBITS,
        parity=serial.PARITY_EVEN,
        stopbits=serial.STOPBITS_ONE,
        timeout=0,  # non-blocking reads (hazard 3)
        write_timeout=0.05,
    )


class Rehastim2:
    """A RehaStim2 on a serial port (or anything pyserial's ``serial_for_url`` opens).

    Args:
        port: e.g. ``/dev/ttyUSB0``, ``COM3`` or the emulator's pseudo-terminal.
        cfg: the validated configuration (channels, pulse width, rate, limits).
        connect_timeout_s: bounded wait for the device's Init packet.
    """

    def __init__(
        self,
        port: str,
        cfg: HardwareConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        connect_timeout_s: float = 3.0,
        ack_timeout_s: float = ACK_TIMEOUT_S,
        busy_retries: int = 2,
        log: Callable[..., None] | None = None,
    ) -> None:
        self.cfg = cfg
        self.channels = tuple(cfg.stimulation.channels)
        self.n_channels = len(self.channels)
        self.pulse_width_us = int(cfg.stimulation.pulse_width_us)
        self.limit_ma = cfg.current_limit_ma
        self._clock = clock
        self._ack_timeout = ack_timeout_s
        self._busy_retries = busy_retries
        self._log = log
        self._lock = threading.RLock()
        self._reader = sm.FrameReader()
        self._outstanding: collections.deque[_Outstanding] = collections.deque()  # send order
        self._rx: collections.deque[sm.Packet] = collections.deque()  # decoded, unhandled
        self._cids = itertools.count(1)
        self._latest_update = 0  # cid of the newest update sent
        self._latest_update_data = b""
        self._inits_seen = 0  # Init packets received (the device (re)announcing itself)
        self.reconnects = 0  # re-handshakes with a device that re-initialised before arming
        self.stale_acks = 0  # acknowledgements matching no command in flight (ignored)
        self.superseded_busy = 0  # busy updates dropped because a newer one was sent
        self._number = 0
        self._last_tx = -1e9
        self._closed = False
        self._armed = False
        self.stimulating = False
        self.last_error = ""
        self.sent_currents: tuple[int, ...] = (0,) * self.n_channels
        try:
            self._port = open_serial(port)
        except ImportError:
            raise DeviceError("setup", PYSERIAL_MISSING) from None
        except Exception as e:  # noqa: BLE001 - pyserial raises several types
            raise DeviceError("link", f"cannot open {port}: {e}") from None
        try:
            self._handshake(connect_timeout_s)
        except BaseException:
            self.close()
            raise

    # -- low level -------------------------------------------------------------------

    def _next_number(self) -> int:
        # Skip numbers that would need an escape in the header (see sciencemode.py).
        n = self._number
        while True:
            n = (n + 1) % 256
            if n not in sm.ESCAPED_BYTES:
                self._number = n
                return n

    def _write(self, frame: bytes) -> None:
        if self._closed:
            raise DeviceError("link", "the link is closed (stopped or lost)")
        try:
            self._port.write(frame)
        except Exception as e:  # noqa: BLE001 - SerialException, OSError, timeouts
            self.last_error = f"serial write failed: {e}"
            raise DeviceError("link", f"serial link lost: {e}") from None
        self._last_tx = self._clock()

    def _read_packets(self) -> list[sm.Packet]:
        """Every packet received and not yet handled (non-blocking, hazard 3)."""
        if self._closed:
            return []
        try:
            n = self._port.in_waiting
            chunk = self._port.read(n if n else 1)
        except Exception as e:  # noqa: BLE001
            self.last_error = f"serial read failed: {e}"
            raise DeviceError("link", f"serial link lost: {e}") from None
        if chunk:
            self._rx.extend(self._reader.feed(chunk))
        out = list(self._rx)
        self._rx.clear()
        return out

    def _next_packet(self) -> sm.Packet | None:
        """One packet, keeping the rest of a chunk for later: a wait that returns on its
        acknowledgement never discards the packets that arrived after it."""
        if not self._rx:
            self._rx.extend(self._read_packets())
        return self._rx.popleft() if self._rx else None

    def _send_command(
        self,
        command: sm.Command,
        data: bytes = b"",
        *,
        retries: int = 0,
        cid: int | None = None,
        timeout_s: float | None = None,
    ) -> _Outstanding:
        number = self._next_number()
        self._write(sm.encode_packet(number, command, data))
        t_out = self._ack_timeout if timeout_s is None else timeout_s
        o = _Outstanding(
            number, command, sm.ACK_OF[command], data, self._clock() + t_out, retries,
            next(self._cids) if cid is None else cid,
        )
        self._outstanding.append(o)
        return o

    def _fail(self, kind: str, message: str, o: _Outstanding) -> CommandFailed:
        self.last_error = message
        return CommandFailed(kind, message, o.command, o.number)

    def _wait_for(
        self, o: _Outstanding, timeout_s: float, inits_since: int | None = None
    ) -> sm.Packet:
        """Bounded wait (R6) for the acknowledgement of ``o`` (or of its busy retry);
        other packets are processed. With ``inits_since``, an Init received after that
        count ends the wait at once: the device has reset and forgotten the command."""
        deadline = self._clock() + timeout_s
        while True:
            p = self._next_packet()
            if p is not None:
                got = self._handle(p)
                if got is not None and got.cid == o.cid:
                    return got.reply
            if inits_since is not None and self._inits_seen > inits_since:
                raise self._fail(
                    "no-ack", f"the device re-initialised while {o.command.name} #{o.number} "
                    "awaited its acknowledgement", o,
                )
            if self._clock() > deadline:  # checked even while packets keep arriving
                raise self._fail(
                    "no-ack", f"no {o.ack.name} for #{o.number} within {timeout_s * 1e3:.0f} ms",
                    o,
                )
            if p is None:
                time.sleep(0.0005)

    def _handle(self, p: sm.Packet) -> _Outstanding | None:
        """Process one incoming packet; return the command it completed, if any."""
        if p.command == sm.Command.STIMULATION_ERROR:
            code = _signed(p)
            kind = _STIM_ERROR_KIND.get(code, "stimulation-error")
            self.stimulating = False
            self.last_error = f"device reported {kind} (code {code})"
            raise DeviceError(kind, f"stimulation error from the device: {kind} (code {code})")
        if p.command == sm.Command.INIT:
            if self._armed:
                # The device restarted its protocol (power cycle or its watchdog fired).
                self.stimulating = False
                raise DeviceError("device-reset", "the device re-initialised (watchdog?)")
            version = p.data[0] if p.data else None
            if version != sm.PROTOCOL_VERSION:
                self._write(sm.init_ack(p.number, sm.Result.INCOMPATIBLE_VERSION))
                self.last_error = f"device protocol version {version}"
                raise DeviceError(
                    "protocol-version",
                    f"the device speaks ScienceMode2 protocol version {version}, this driver "
                    f"version {sm.PROTOCOL_VERSION}; answered InitAck -5",
                )
            self._inits_seen += 1
            self._write(sm.init_ack(p.number, sm.Result.OK))
            return None
        if p.command == sm.Command.UNKNOWN_COMMAND:
            echo = p.data[0] if p.data else None
            raise DeviceError(
                "protocol", f"the device did not understand command {echo} (#{p.number})"
            )
        k = next(
            (i for i, o in enumerate(self._outstanding)
             if o.number == p.number and o.ack == p.command),
            None,
        )
        if k is None:
            self.stale_acks += 1  # the answer to a command given up on: ignore
            return None
        if k > 0:
            # Replies come in order: an earlier command still unanswered lost its ack.
            e = self._outstanding[0]
            raise self._fail(
                "no-ack", f"no acknowledgement of {e.command.name} #{e.number}: the device "
                f"answered the later #{p.number} first", e,
            )
        o = self._outstanding.popleft()
        res = _signed(p)
        if res == sm.Result.OK:
            o.reply = p
            return o
        if res == sm.Result.BUSY:
            update = o.command == sm.Command.START_CHANNEL_LIST_MODE
            if update and o.cid != self._latest_update:
                # A newer update is already on its way: never send this older one again.
                self.superseded_busy += 1
                if self._log is not None:
                    self._log("device", self._clock(), event="busy-superseded", number=o.number)
                return None
            if o.retries < self._busy_retries:
                data = self._latest_update_data if update else o.data
                self._send_command(o.command, data, retries=o.retries + 1, cid=o.cid)
                return None
        kind = _RESULT_KIND.get(res, f"result-{res}")
        raise self._fail(kind, f"{o.command.name} #{o.number} refused by the device: {kind}", o)

    def _handshake(self, timeout_s: float) -> None:
        if not self._await_init(timeout_s):
            raise DeviceError("no-ack", f"no Init from the device within {timeout_s:.1f} s")
        self._query_mode()

    def _await_init(self, timeout_s: float, since: int | None = None) -> bool:
        """Bounded wait (R6) for an Init received after the count ``since`` (default: now);
        ``_handle`` answers it with InitAck. False if none came in time."""
        seen = self._inits_seen if since is None else since
        deadline = self._clock() + timeout_s
        while self._inits_seen <= seen:
            if self._clock() > deadline:  # checked even while packets keep arriving
                return False
            p = self._next_packet()
            if p is not None:
                self._handle(p)
            else:
                time.sleep(0.001)
        return True

    def _configure(self, command: sm.Command, data: bytes = b"") -> sm.Packet:
        """One command before arming, its wait bounded (R6); after a device reset it is
        sent again once the new Init has been answered (module doc)."""
        for _ in range(RECONNECTS_BEFORE_ARM + 1):
            inits = self._inits_seen
            o = self._send_command(command, data, timeout_s=CONFIG_TIMEOUT_S)
            try:
                return self._wait_for(o, CONFIG_TIMEOUT_S, inits_since=inits)
            except CommandFailed as e:
                self._reconnect(e, inits)
            finally:
                self._outstanding.clear()
        raise DeviceError("device-reset", "the device keeps re-initialising")

    def _query_mode(self) -> sm.StimulationMode:
        """GetStimulationMode (after a new handshake if the device forgot us)."""
        p = self._configure(sm.Command.GET_STIMULATION_MODE)
        try:
            return sm.StimulationMode(p.data[1])
        except (IndexError, ValueError):
            raise DeviceError("protocol", f"GetStimulationModeAck carries {p.data!r}") from None

    def _reconnect(self, failed: CommandFailed, since: int) -> None:
        """Before arming only (module doc; R10 applies from arming on): a command failed
        (refused with any code, or not answered). If the device re-initialised, its Init
        (received after the count ``since``, now or within CONFIG_TIMEOUT_S, R6) has been
        answered by ``_handle`` and the caller sends the command again; without one, or
        after RECONNECTS_BEFORE_ARM of them, the failure stands."""
        self._outstanding.clear()  # given up: a late answer to it is a stale ack
        if self.reconnects >= RECONNECTS_BEFORE_ARM or not self._await_init(
            CONFIG_TIMEOUT_S, since
        ):
            raise failed
        self.reconnects += 1
        # Answer every Init already received (a device repeats Init until answered), so
        # that one reset is not counted again for each of its announcements.
        deadline = self._clock() + CONFIG_TIMEOUT_S
        while self._clock() <= deadline and (p := self._next_packet()) is not None:
            self._handle(p)
        self.last_error = ""  # the failure was explained and answered by the new handshake
        if self._log is not None:
            self._log("device", self._clock(), event="reconnect", why=str(failed))

    # -- Stimulator interface ---------------------------------------------------------

    def arm(self) -> None:
        """InitChannelListMode with the configured channels and interval (no current)."""
        with self._lock:
            if self._closed:
                raise DeviceError("link", self.last_error or "the link is closed")
            data = sm.init_channel_list_mode(
                0, channels=self.channels, interval_ms=self.cfg.interval_ms
            )
            # rebuild with our numbering: init_channel_list_mode validated the fields
            payload = sm.decode_frame(data).data
            for _ in range(RECONNECTS_BEFORE_ARM + 1):
                # The link may have been quiet for longer than the device watchdog since
                # the handshake: make sure the device still knows us (module doc).
                if self._query_mode() is sm.StimulationMode.STARTED:
                    raise DeviceError(
                        "wrong-mode", "the device is already stimulating; refusing to arm"
                    )
                inits = self._inits_seen
                # Configuration happens before any current flows, so its bounded wait may
                # be longer than the 150 ms that applies once stimulating (R6).
                o = self._send_command(
                    sm.Command.INIT_CHANNEL_LIST_MODE, payload, timeout_s=CONFIG_TIMEOUT_S
                )
                try:
                    self._wait_for(o, CONFIG_TIMEOUT_S, inits_since=inits)
                    break
                except CommandFailed as e:
                    self._reconnect(e, inits)  # a reset device: ask its mode again
                finally:
                    self._outstanding.clear()
            else:
                raise DeviceError("device-reset", "the device keeps re-initialising")
            self._armed = True

    def set_intensity(self, currents_ma: tuple[int, ...]) -> None:
        """Send the currents for the next pulses (StartChannelListMode), non-blocking.

        Refuses (ValueError, nothing stored, nothing sent) unless there is one exact
        integer per channel, even, in [0, limit] (hazards 4-6).
        """
        with self._lock:
            vals = _validate_currents(currents_ma, self.n_channels, self.limit_ma)
            if not self._armed:
                raise DeviceError("wrong-mode", "set_intensity before arm")
            settings = [sm.ChannelSetting(c, self.pulse_width_us) for c in vals]
            data = sm.decode_frame(sm.start_channel_list_mode(0, settings)).data
            o = self._send_command(sm.Command.START_CHANNEL_LIST_MODE, data)
            self._latest_update, self._latest_update_data = o.cid, data
            self.sent_currents = vals
            self.stimulating = True

    def keep_alive(self) -> None:
        """Send a Watchdog packet if nothing was sent for 0.5 s (only the loop calls this)."""
        with self._lock:
            if self._closed:
                return
            if self._clock() - self._last_tx > KEEP_ALIVE_AFTER_S:
                self._write(sm.simple(self._next_number(), sm.Command.WATCHDOG))

    def poll(self) -> DeviceStatus:
        """Process replies without blocking; raise DeviceError on any error or timeout."""
        with self._lock:
            if self._closed:
                raise DeviceError("link", self.last_error or "the link is closed")
            self._rx.extend(self._read_packets())
            while self._rx:  # one at a time: an error leaves the later packets queued
                self._handle(self._rx.popleft())
            now = self._clock()
            for o in self._outstanding:
                if now > o.deadline:
                    raise self._fail(
                        "no-ack", f"no acknowledgement of {o.command.name} #{o.number} "
                        f"within {self._ack_timeout * 1e3:.0f} ms", o,
                    )
            return DeviceStatus(
                connected=True,
                stimulating=self.stimulating,
                error=self.last_error,
                pending_acks=len(self._outstanding),
            )

    def stop(self) -> bool:
        """StopChannelListMode and a bounded wait for its acknowledgement.

        Returns True if the device confirmed; False otherwise (the caller then closes the
        link so the device watchdog ends stimulation, R5). Never raises.
        """
        with self._lock:
            if self._closed:
                return False
            try:
                self._outstanding.clear()  # nothing else matters any more
                o = self._send_command(sm.Command.STOP_CHANNEL_LIST_MODE)
                deadline = self._clock() + self._ack_timeout
                while self._clock() <= deadline:  # checked for every packet
                    p = self._next_packet()
                    if p is None:
                        time.sleep(0.0005)
                    elif p.command == o.ack and p.number == o.number:
                        ok = _signed(p) == sm.Result.OK
                        if ok:
                            self.stimulating = False
                            self._armed = False
                            self._outstanding.clear()
                        return ok
                return False
            except (DeviceError, sm.ProtocolError):
                return False

    def close(self) -> None:
        """Stop all traffic and release the port. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._port.close()
            except Exception:  # noqa: BLE001
                pass

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def rx_errors(self) -> int:
        return self._reader.errors


def _signed(p: sm.Packet) -> int:
    return sm.to_signed(p.data[0]) if p.data else -128


def _validate_currents(currents, n: int, limit_ma: int) -> tuple[int, ...]:
    try:
        vals = tuple(currents)
    except TypeError:
        raise ValueError(f"currents must be a sequence of {n} ints (got {currents!r})") from None
    if len(vals) != n:
        raise ValueError(f"need {n} currents, one per channel (got {len(vals)})")
    out = []
    for v in vals:
        # Exact integers only: a float (NaN, 3.7) is refused, never truncated.
        if isinstance(v, bool) or not hasattr(v, "__index__"):
            raise ValueError(f"current must be an integer number of mA (got {v!r})")
        iv = v.__index__()
        if not 0 <= iv <= limit_ma:
            raise ValueError(f"current {iv} mA outside [0, {limit_ma}] mA")
        if iv % sm.CURRENT_STEP_MA:
            raise ValueError(f"current {iv} mA is not a multiple of {sm.CURRENT_STEP_MA} mA")
        out.append(int(iv))
    return tuple(out)
