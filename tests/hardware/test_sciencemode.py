"""ScienceMode2 codec: known values, round trips, and a fuzzed decoder (R13 spirit)."""

from __future__ import annotations

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from nmes.hardware import sciencemode as sm


def test_crc8_check_value():
    # CRC-8 (poly 0x07, init 0): the standard check value for "123456789" is 0xF4.
    assert sm.crc8(b"123456789") == 0xF4
    assert sm.crc8(b"") == 0


def test_frame_layout_matches_published_drivers():
    # Watchdog #3: payload [3, 4]; F0 81 stuff(crc) 81 stuff(len=2) 03 04 0F.
    f = sm.simple(3, sm.Command.WATCHDOG)
    assert f[0] == 0xF0 and f[1] == 0x81 and f[3] == 0x81 and f[-1] == 0x0F
    assert f[2] == sm.crc8(bytes((3, 4))) ^ 0x55
    assert f[4] == 2 ^ 0x55
    assert f[5:-1] == bytes((3, 4))


def test_escaped_current_round_trip():
    # 10 mA = 0x0A and 84 mA avoid nothing; 0x0F = 15 is odd so never sent, but 0x0A is.
    settings_ = [sm.ChannelSetting(10, 0x55 * 2), sm.ChannelSetting(84, 240)]
    frame = sm.start_channel_list_mode(7, settings_)
    body = frame[5:-1]
    assert 0x0A not in body.replace(b"\x81\x5f", b"")  # 0x0A went out escaped
    p = sm.FrameReader().feed(frame)[0]
    assert sm.parse_start_channel_list_mode(p) == settings_


def test_header_bytes_that_look_like_framing_are_read_as_data():
    # Find a packet whose stuffed checksum equals the stop byte: the reader must not end
    # the frame there.
    for n in range(256):
        if n in sm.ESCAPED_BYTES:
            continue
        f = sm.simple(n, sm.Command.GET_STIMULATION_MODE)
        if f[2] in (sm.STOP_BYTE, sm.START_BYTE):
            assert sm.FrameReader().feed(f) == [sm.Packet(n, 10, b"")]
            break
    else:
        pytest.skip("no such packet number")


def test_init_channel_list_mode_fields():
    f = sm.init_channel_list_mode(1, channels=(1, 3), interval_ms=33.5)
    p = sm.decode_frame(f)
    assert p.command == sm.Command.INIT_CHANNEL_LIST_MODE
    cfg = sm.parse_init_channel_list_mode(p)
    assert cfg.channels == (1, 3) and cfg.interval_ms == 33.5
    assert p.data[1] == 0b101  # channel mask, bit k-1 for channel k
    code = (p.data[4] << 8) | p.data[5]
    assert code == 65  # (33.5 - 1) / 0.5


@pytest.mark.parametrize("bad", [7.0, 1026.0, float("nan")])
def test_interval_out_of_range_is_refused(bad):
    with pytest.raises(sm.ProtocolError):
        sm.main_time_code(bad)


@pytest.mark.parametrize(
    "setting",
    [
        sm.ChannelSetting(131, 100),
        sm.ChannelSetting(-2, 100),
        sm.ChannelSetting(10, 501),
        sm.ChannelSetting(10.0, 100),  # type: ignore[arg-type]
        sm.ChannelSetting(float("nan"), 100),  # type: ignore[arg-type]
    ],
)
def test_builder_refuses_out_of_range(setting):
    with pytest.raises(sm.ProtocolError):
        sm.start_channel_list_mode(1, [setting])


def test_corrupt_frames_are_rejected_and_counted():
    r = sm.FrameReader()
    good = sm.ack(5, sm.Command.STOP_CHANNEL_LIST_MODE_ACK, 0)
    bad = bytearray(good)
    bad[-2] ^= 0x01  # payload byte flipped: checksum mismatch
    got = r.feed(b"\x00\x13" + bytes(bad) + good[:3] + good)
    assert got == [sm.Packet(5, sm.Command.STOP_CHANNEL_LIST_MODE_ACK, b"\x00")]
    assert r.errors >= 3


@settings(max_examples=3000, deadline=None)
@given(st.binary(max_size=300))
def test_fuzz_reader_never_raises(data):
    r = sm.FrameReader()
    for p in r.feed(data):
        assert 0 <= p.number <= 255 and 0 <= p.command <= 255


@settings(max_examples=3000, deadline=None)
@given(st.binary(min_size=0, max_size=80))
def test_fuzz_decode_frame_raises_only_protocol_error(data):
    try:
        sm.decode_frame(b"\xf0" + data + b"\x0f")
    except sm.ProtocolError:
        pass


@settings(max_examples=2000, deadline=None)
@given(
    st.integers(0, 255),
    st.integers(0, 255),
    st.binary(max_size=25),
    st.binary(max_size=40),
    st.integers(0, 60),
)
@example(63, 206, b"\x08", b"", 4)  # its stuffed checksum is 0xF0: a START value
def test_round_trip_through_noise(number, command, data, noise, cut):
    frame = sm.encode_packet(number, command, data)
    r = sm.FrameReader()
    # noise before, a truncated copy, then the frame: exactly the frame is recovered last
    got = r.feed(noise + frame[:cut] + frame)
    assert got and got[-1] == sm.Packet(number, command, data)


@settings(max_examples=2000, deadline=None)
@given(st.binary(min_size=8, max_size=60), st.integers(0, 59), st.integers(1, 255))
def test_single_byte_corruption_never_yields_a_wrong_packet(data, pos, flip):
    frame = bytearray(sm.encode_packet(1, sm.Command.START_CHANNEL_LIST_MODE, data[:12]))
    pos %= len(frame)
    frame[pos] ^= flip
    for p in sm.FrameReader().feed(bytes(frame)):
        # CRC-8 catches every single-byte error in the payload; a flip in the header can
        # only make the frame invalid, never turn it into a different valid one.
        assert p == sm.Packet(1, sm.Command.START_CHANNEL_LIST_MODE, data[:12])
