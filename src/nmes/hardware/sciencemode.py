"""ScienceMode2 (Hasomed RehaStim2) byte protocol: pure encode/decode functions.

Nothing here touches a port or a clock; the driver (``rehastim2.py``) and the emulator
(``emulator.py``) both build and parse packets with these functions, so the emulator
checks exactly the bytes a real device would receive.

Sources for the constants (cited next to each one):

[SM2]  Hasomed, "ScienceMode2 - Description and Protocol", version 1.24 (2012-12-12):
       2.1 serial settings, 2.2 packet structure and stuffing, 2.3 timeouts, 4.1-4.3
       command layouts, 5.1-5.2 error codes and error detection. It decides every
       question on which the other sources disagree.
[PSM]  pysciencemode 1.1.5 (PyPI), files ``enums.py`` (command numbers), ``utils.py``
       (packet construction: CRC-8 via crccheck's ``Crc8``, byte stuffing),
       ``acks.py`` (result and stimulation-error codes), ``rehastim2_interface.py``
       (channel-list data layout) and ``sciencemode.py`` (serial settings, 69-byte
       maximum packet length, protocol version 1).
[RSP]  O. Yanez-Suarez's independent RehaStim2 packet class (2021/2022), which agrees with
       [SM2] on the frame layout: ``F0 81 stuff(crc) 81 stuff(len) payload 0F``.

Frame on the wire::

    START | STUFF | stuff(crc8) | STUFF | stuff(length) | escaped(payload) | STOP

where ``payload = [packet number, command, data...]``, ``crc8`` and ``length`` are taken
over the escaped payload as transmitted ([SM2] 2.2: "computed from the stuffed packet
number, the command and the command data"), and ``stuff(b) = b XOR 0x55``. A payload
byte equal to one of the constants of [SM2] table 6 except the stuffing key (START,
STOP, STUFF) is sent as ``STUFF, b XOR 0x55``. The decoder accepts an escape before any
byte, so frames of [PSM], which also escapes 0x55 and 0x0A, decode too.

The driver's packet counter skips the three escaped values, so the header of every
frame it sends has the fixed layout of [SM2] 4 ("The First Bytes"); [PSM] instead XORs
such header bytes in place, without the escape byte, which changes the number or the
command on the wire (a bug we do not copy; tests/hardware/test_pysciencemode.py).
"""

from __future__ import annotations

import collections
import enum
from dataclasses import dataclass

# --- framing ([SM2] 2.2 tables 5 and 6; the same in [PSM] and [RSP]) ---------------
START_BYTE = 0xF0
STOP_BYTE = 0x0F
STUFFING_BYTE = 0x81
STUFFING_KEY = 0x55
MAX_PACKET_BYTES = 69  # longest frame the device accepts [PSM]
# Bytes escaped inside the payload: "every constant from table 6, except the stuffing
# key" [SM2] 2.2. ([PSM] also escapes 0x55 and 0x0A; a device unescapes whatever
# follows STUFF, so its frames are still read, but its GetStimulationMode is not the
# document's: [SM2]'s frame is F0 81 5C 81 57 03 0A 0F.)
ESCAPED_BYTES = frozenset({START_BYTE, STOP_BYTE, STUFFING_BYTE})

# --- serial settings ([SM2] 2.1 table 4; [PSM] sciencemode.py) --------------------------
BAUD_RATE = 460800  # 8 data bits, even parity, 1 stop bit, no flow control
# Data byte of the device's Init ([SM2] 4.1: "current version number of the protocol";
# the document does not print the number, [PSM] and [RSP] use 1). A host that does not
# accept it answers InitAck -5 ([SM2] 5.1).
PROTOCOL_VERSION = 0x01

# --- timing ([SM2] 2.3 table 7) ----------------------------------------------------------
DEVICE_WATCHDOG_S = 1.2  # WatchdogTimeout: no valid packet for 1200 ms stops stimulation
DEVICE_MAX_REPLY_S = 0.100  # MaxResponseTime 100 ms (average under 20 ms)
INIT_REPETITION_S = 0.500  # InitRepetitionTime: the device repeats Init until answered

# --- ranges ([SM2] 1.2 table 1 and 4.3) ------------------------------------------------
MAIN_TIME_MIN_MS = 8.0  # "in the current software version the minimum ... is 8 ms"
MAIN_TIME_MAX_MS = 1025.0  # [0, 2048] * 0.5 ms + 1 ms
GROUP_TIME_MIN_MS = 2.0  # inter-pulse interval [2, 129] ms, coded (t - 1.5) * 2
GROUP_TIME_MAX_MS = 129.0
N_FACTOR_MAX = 7  # low-frequency factor [0, 7]
PULSE_WIDTH_MAX_US = 500  # [0, 500] us; below 20 us the device silently uses 20 us
PULSE_WIDTH_MIN_US = 20
CURRENT_MAX_MA = 130  # [SM2] 1.2 table 1 and 4.3: [0, 130] mA, any integer
# The driver's own policy, not the protocol's: it sends only even currents because the
# RehaStim2 manual gives 2 mA steps (shared/reference/safety.md). The emulator, which
# follows [SM2], accepts every integer in [0, 130].
CURRENT_STEP_MA = 2
N_CHANNELS = 8


class Command(enum.IntEnum):
    """Command numbers ([SM2] 3.1-3.3; the same in [PSM] ``Rehastim2Commands``)."""

    INIT = 1  # device -> PC, data [version]
    INIT_ACK = 2  # PC -> device, data [result]
    UNKNOWN_COMMAND = 3  # device -> PC
    WATCHDOG = 4  # PC -> device, no data, no reply
    GET_STIMULATION_MODE = 10
    GET_STIMULATION_MODE_ACK = 11  # data [result, mode]
    INIT_CHANNEL_LIST_MODE = 30
    INIT_CHANNEL_LIST_MODE_ACK = 31  # data [result]
    START_CHANNEL_LIST_MODE = 32  # also the update command: resend with new values
    START_CHANNEL_LIST_MODE_ACK = 33  # data [result]
    STOP_CHANNEL_LIST_MODE = 34
    STOP_CHANNEL_LIST_MODE_ACK = 35  # data [result]
    SINGLE_PULSE = 36
    SINGLE_PULSE_ACK = 37
    STIMULATION_ERROR = 38  # device -> PC, data [error code]


class Result(enum.IntEnum):
    """Signed result byte of an acknowledgement ([SM2] 5.1)."""

    OK = 0
    TRANSFER_ERROR = -1  # checksum or data length does not match the packet
    PARAMETER_ERROR = -2
    WRONG_MODE = -3
    INCOMPATIBLE_VERSION = -5  # sent by the PC in InitAck ([SM2] 4.1, 5.1)
    BUSY = -8


class StimulationErrorCode(enum.IntEnum):
    """Data of a StimulationError packet ([SM2] 4.3)."""

    EMERGENCY_SWITCH = -1  # "Emergency switch activated/not connected"
    ELECTRODE_ERROR = -2
    STIMULATION_MODULE_ERROR = -3


class StimulationMode(enum.IntEnum):
    """Mode byte of GetStimulationModeAck ([SM2] 4.2)."""

    START = 0
    INITIALIZED = 1
    STARTED = 2


class PulseMode(enum.IntEnum):
    """Per-channel pulse mode of StartChannelListMode ([SM2] 4.3: 0, 1, 2 only; [PSM]
    sends 3 for ``mode=None``, which a device answers with a parameter error)."""

    SINGLE = 0
    DOUBLET = 1
    TRIPLET = 2


ACK_OF = {
    Command.GET_STIMULATION_MODE: Command.GET_STIMULATION_MODE_ACK,
    Command.INIT_CHANNEL_LIST_MODE: Command.INIT_CHANNEL_LIST_MODE_ACK,
    Command.START_CHANNEL_LIST_MODE: Command.START_CHANNEL_LIST_MODE_ACK,
    Command.STOP_CHANNEL_LIST_MODE: Command.STOP_CHANNEL_LIST_MODE_ACK,
    Command.SINGLE_PULSE: Command.SINGLE_PULSE_ACK,
}


class ProtocolError(ValueError):
    """A frame or a field that does not follow the protocol (one-line message)."""


class TransferError(ProtocolError):
    """A complete frame whose checksum or data length does not match ([SM2] 5.2: the
    device answers such a command with its acknowledgement carrying -1)."""


@dataclass(frozen=True, slots=True)
class Packet:
    """A decoded packet: number (0..255), command byte and unescaped data."""

    number: int
    command: int
    data: bytes = b""

    @property
    def result(self) -> int:
        """The signed first data byte (result of an ack, code of a StimulationError)."""
        if not self.data:
            raise ProtocolError(f"packet {self.command} carries no result byte")
        return to_signed(self.data[0])


@dataclass(frozen=True, slots=True)
class ChannelSetting:
    """One channel of a StartChannelListMode (update) packet, in device units."""

    current_ma: int
    pulse_width_us: int
    mode: int = PulseMode.SINGLE


# --- checksum ----------------------------------------------------------------------


def _crc8_table() -> tuple[int, ...]:
    table = []
    for b in range(256):
        c = b
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


_CRC8 = _crc8_table()


def crc8(data: bytes) -> int:
    """CRC-8, polynomial 0x07, init 0, no reflection, no final XOR.

    These are the parameters of crccheck's ``Crc8`` used by [PSM] and [RSP]; the check
    value for ``b"123456789"`` is 0xF4.
    """
    c = 0
    for b in data:
        c = _CRC8[c ^ b]
    return c


def to_signed(b: int) -> int:
    return b - 256 if b > 127 else b


def to_byte(v: int) -> int:
    """Two's-complement byte of a signed result/error code in [-128, 127]."""
    if not -128 <= v <= 127:
        raise ProtocolError(f"signed byte out of range: {v}")
    return v & 0xFF


# --- framing -----------------------------------------------------------------------


def escape(payload: bytes) -> bytes:
    out = bytearray()
    for b in payload:
        if b in ESCAPED_BYTES:
            out += bytes((STUFFING_BYTE, b ^ STUFFING_KEY))
        else:
            out.append(b)
    return bytes(out)


def unescape(body: bytes) -> bytes:
    out = bytearray()
    it = iter(body)
    for b in it:
        if b == STUFFING_BYTE:
            nxt = next(it, None)
            if nxt is None:
                raise ProtocolError("frame ends inside an escape sequence")
            out.append(nxt ^ STUFFING_KEY)
        else:
            out.append(b)
    return bytes(out)


def encode_packet(number: int, command: int, data: bytes = b"") -> bytes:
    """One complete frame. Raises ProtocolError for out-of-range fields or length."""
    if not (isinstance(number, int) and 0 <= number <= 255):
        raise ProtocolError(f"packet number must be an int in [0, 255] (got {number!r})")
    if not (isinstance(command, int) and 0 <= command <= 255):
        raise ProtocolError(f"command must be an int in [0, 255] (got {command!r})")
    body = escape(bytes((number, command)) + bytes(data))
    frame = (
        bytes((START_BYTE, STUFFING_BYTE, crc8(body) ^ STUFFING_KEY, STUFFING_BYTE))
        + bytes((len(body) ^ STUFFING_KEY,))
        + body
        + bytes((STOP_BYTE,))
    )
    if len(frame) > MAX_PACKET_BYTES:
        raise ProtocolError(f"frame of {len(frame)} bytes exceeds {MAX_PACKET_BYTES}")
    return frame


def decode_frame(frame: bytes) -> Packet:
    """Parse one frame (START..STOP inclusive). Raises ProtocolError, nothing else."""
    if len(frame) < 8:
        raise ProtocolError(f"frame too short ({len(frame)} bytes)")
    if len(frame) > MAX_PACKET_BYTES:
        raise ProtocolError(f"frame too long ({len(frame)} bytes)")
    if frame[0] != START_BYTE or frame[-1] != STOP_BYTE:
        raise ProtocolError("frame does not start with 0xF0 and end with 0x0F")
    if frame[1] != STUFFING_BYTE or frame[3] != STUFFING_BYTE:
        raise ProtocolError("checksum/length fields are not stuffed")
    body = bytes(frame[5:-1])
    if (frame[4] ^ STUFFING_KEY) != len(body):
        raise TransferError(f"length field {frame[4] ^ STUFFING_KEY} != payload {len(body)}")
    if (frame[2] ^ STUFFING_KEY) != crc8(body):
        raise TransferError("checksum mismatch")
    payload = unescape(body)
    if len(payload) < 2:
        raise ProtocolError("payload lacks packet number and command")
    return Packet(payload[0], payload[1], payload[2:])


@dataclass(frozen=True, slots=True)
class BadFrame:
    """A complete frame rejected for its checksum or length ([SM2] 5.2), with the packet
    number and command read from it as received (None where the frame is too short)."""

    number: int | None
    command: int | None
    why: str


class FrameReader:
    """Incremental splitter of a byte stream into packets; never raises.

    ``feed`` returns decoded packets; rejected frames and stray bytes are counted in
    ``errors`` (and described in ``last_error``) and otherwise ignored: a corrupt frame
    changes no state of the reader's user (safety.md fault matrix: "corrupt bytes, bad
    checksum: parser rejects without crashing or changing state"). A START byte inside a
    frame restarts the frame there, so the reader resynchronises after garbage
    ([SM2] 5.2 "packet frame error"). ``feed_items`` also returns, in stream order, a
    :class:`BadFrame` for each frame with a wrong checksum or length (the device side
    answers those, [SM2] 5.2).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._in_frame = False
        self._escaped = False
        self.errors = 0
        self.last_error = ""

    def _reject(self, why: str) -> None:
        self.errors += 1
        self.last_error = why

    def feed(self, chunk: bytes) -> list[Packet]:
        return [p for p in self.feed_items(chunk) if isinstance(p, Packet)]

    def feed_items(self, chunk: bytes) -> list[Packet | BadFrame]:
        out: list[Packet | BadFrame] = []
        todo = collections.deque(chunk)
        while todo:
            b = todo.popleft()
            n = len(self._buf)
            if not self._in_frame:
                if b == START_BYTE:
                    self._buf = bytearray((b,))
                    self._in_frame = True
                    self._escaped = False
                else:
                    self._reject("byte outside a frame")
                continue
            if n in (2, 4):
                # Stuffed checksum and length are data whatever their value (they may
                # well equal 0x0F or 0xF0).
                self._buf.append(b)
            elif n in (1, 3):
                self._buf.append(b)
                if b != STUFFING_BYTE:
                    self._resync(todo, "checksum/length fields are not stuffed")
            elif b == START_BYTE:
                # Never legal inside a payload (escapes XOR it), so this frame is broken.
                # The checksum and length fields may hold a START value, so the real
                # frame may have begun earlier: rescan everything after this frame's
                # start byte, this byte included (a truncated copy followed by a good
                # frame must not cost the good one).
                todo.appendleft(b)
                self._resync(todo, "frame interrupted by a new start byte")
            elif self._escaped:
                self._escaped = False
                self._buf.append(b)
            else:
                self._buf.append(b)
                if b == STUFFING_BYTE:
                    self._escaped = True
                elif b == STOP_BYTE:
                    try:
                        out.append(decode_frame(bytes(self._buf)))
                        self._in_frame = False
                        self._buf.clear()
                    except TransferError as e:
                        out.append(_bad_frame(bytes(self._buf), str(e)))
                        self._resync(todo, str(e))
                    except ProtocolError as e:
                        self._resync(todo, str(e))
            if self._in_frame and len(self._buf) >= MAX_PACKET_BYTES:
                self._resync(todo, "frame longer than the protocol maximum")
        return out

    def _resync(self, todo: collections.deque, why: str) -> None:
        # Reject this frame and rescan what followed its start byte: a truncated frame
        # followed by a good one must not cost the good one.
        self._reject(why)
        rest = self._buf[1:]
        self._buf = bytearray()
        self._in_frame = False
        self._escaped = False
        todo.extendleft(reversed(rest))


def _bad_frame(frame: bytes, why: str) -> BadFrame:
    try:
        payload = unescape(frame[5:-1])
    except ProtocolError:
        payload = b""
    if len(payload) < 2:
        return BadFrame(None, None, why)
    return BadFrame(payload[0], payload[1], why)


# --- command builders ([SM2] 4.1-4.3 layouts) -------------------------------------------


def _half_ms_code(what: str, t_ms: float, lo: float, hi: float, offset_ms: float) -> int:
    """(t - offset) / 0.5 ms for a time the protocol allows in [lo, hi] ms."""
    if not (lo <= t_ms <= hi):
        raise ProtocolError(f"{what} must be in [{lo}, {hi}] ms (got {t_ms})")
    return int(round((t_ms - offset_ms) * 2.0))


def main_time_code(interval_ms: float) -> int:
    """Coded main stimulation interval: (t - 1 ms) / 0.5 ms, t in [8, 1025] ms."""
    return _half_ms_code("stimulation interval", interval_ms, MAIN_TIME_MIN_MS,
                         MAIN_TIME_MAX_MS, 1.0)


def main_time_ms(code: int) -> float:
    return code * 0.5 + 1.0


def group_time_code(interval_ms: float) -> int:
    """Coded inter-pulse interval of doublets/triplets: (t - 1.5 ms) * 2, t in [2, 129]."""
    return _half_ms_code("group time", interval_ms, GROUP_TIME_MIN_MS, GROUP_TIME_MAX_MS, 1.5)


def channel_mask(channels: tuple[int, ...] | list[int]) -> int:
    """Bit (k - 1) set for each channel k in 1..8 ([PSM] ``calc_electrode_number``)."""
    mask = 0
    for c in channels:
        if not (isinstance(c, int) and 1 <= c <= N_CHANNELS):
            raise ProtocolError(f"channel must be an int in [1, {N_CHANNELS}] (got {c!r})")
        mask |= 1 << (c - 1)
    return mask


def mask_channels(mask: int) -> tuple[int, ...]:
    return tuple(k + 1 for k in range(N_CHANNELS) if mask & (1 << k))


def init_channel_list_mode(
    number: int,
    *,
    channels: tuple[int, ...],
    interval_ms: float,
    low_frequency_channels: tuple[int, ...] = (),
    n_factor: int = 0,
    group_time_ms: float = 2.0,
) -> bytes:
    """InitChannelListMode: [n_factor, channel mask, low-frequency mask, group time code,
    main time MSB, main time LSB, channel execution 0 = fixed interval] ([SM2] 4.3)."""
    if not channels:
        raise ProtocolError("at least one channel is needed")
    if not (isinstance(n_factor, int) and 0 <= n_factor <= N_FACTOR_MAX):
        raise ProtocolError(f"n_factor must be an int in [0, {N_FACTOR_MAX}]")
    mt = main_time_code(interval_ms)
    data = bytes(
        (
            n_factor,
            channel_mask(channels),
            channel_mask(low_frequency_channels),
            group_time_code(group_time_ms),
            mt >> 8,
            mt & 0xFF,
            0,
        )
    )
    return encode_packet(number, Command.INIT_CHANNEL_LIST_MODE, data)


@dataclass(frozen=True, slots=True)
class ChannelListInit:
    n_factor: int
    channels: tuple[int, ...]
    low_frequency_channels: tuple[int, ...]
    group_time_ms: float
    interval_ms: float


def parse_init_channel_list_mode(p: Packet) -> ChannelListInit:
    if p.command != Command.INIT_CHANNEL_LIST_MODE or len(p.data) != 7:
        raise ProtocolError("not an InitChannelListMode packet of 7 data bytes")
    n, stim, lf, gt, msb, lsb, _mode = p.data
    code = (msb << 8) | lsb
    if n > N_FACTOR_MAX or stim == 0 or code > 2048:
        raise ProtocolError("InitChannelListMode field out of range")
    interval = main_time_ms(code)
    if interval < MAIN_TIME_MIN_MS:
        raise ProtocolError(f"stimulation interval {interval} ms below {MAIN_TIME_MIN_MS}")
    return ChannelListInit(n, mask_channels(stim), mask_channels(lf), gt / 2.0 + 1.5, interval)


def start_channel_list_mode(number: int, settings: list[ChannelSetting]) -> bytes:
    """StartChannelListMode / update: per channel [mode, PW MSB, PW LSB, current].

    Fields are checked here against the protocol's ranges only (integers, pulse width
    0..500 us, current 0..130 mA); the driver checks the safety limits before this.
    """
    data = bytearray()
    for s in settings:
        if not (isinstance(s.current_ma, int) and 0 <= s.current_ma <= CURRENT_MAX_MA):
            raise ProtocolError(
                f"current must be an int in [0, {CURRENT_MAX_MA}] mA (got {s.current_ma!r})"
            )
        pw = s.pulse_width_us
        if not (isinstance(pw, int) and 0 <= pw <= PULSE_WIDTH_MAX_US):
            raise ProtocolError(
                f"pulse width must be an int in [0, {PULSE_WIDTH_MAX_US}] us (got {pw!r})"
            )
        if s.mode not in (0, 1, 2):
            raise ProtocolError(f"pulse mode must be 0, 1 or 2 (got {s.mode!r})")
        data += bytes((int(s.mode), pw >> 8, pw & 0xFF, s.current_ma))
    return encode_packet(number, Command.START_CHANNEL_LIST_MODE, bytes(data))


def parse_start_channel_list_mode(p: Packet) -> list[ChannelSetting]:
    """Raw per-channel settings as received (values not range-checked: the emulator
    records what arrived and rejects out-of-range values itself)."""
    if p.command != Command.START_CHANNEL_LIST_MODE or len(p.data) % 4 or not p.data:
        raise ProtocolError("StartChannelListMode data must be 4 bytes per channel")
    out = []
    for k in range(0, len(p.data), 4):
        mode, msb, lsb, cur = p.data[k : k + 4]
        out.append(ChannelSetting(current_ma=cur, pulse_width_us=(msb << 8) | lsb, mode=mode))
    return out


def simple(number: int, command: Command) -> bytes:
    """Commands without data: Watchdog, GetStimulationMode, StopChannelListMode."""
    return encode_packet(number, command)


def ack(number: int, command: Command, result: int, *extra: int) -> bytes:
    """An acknowledgement (device side) with a signed result and optional bytes."""
    return encode_packet(number, command, bytes((to_byte(result), *extra)))


def init(number: int) -> bytes:
    return encode_packet(number, Command.INIT, bytes((PROTOCOL_VERSION,)))


def init_ack(number: int, result: int = Result.OK) -> bytes:
    return encode_packet(number, Command.INIT_ACK, bytes((to_byte(result),)))


def stimulation_error(number: int, code: int) -> bytes:
    return encode_packet(number, Command.STIMULATION_ERROR, bytes((to_byte(code),)))


def describe(p: Packet) -> str:
    try:
        name = Command(p.command).name
    except ValueError:
        name = f"command {p.command}"
    return f"#{p.number} {name} {p.data.hex()}"
