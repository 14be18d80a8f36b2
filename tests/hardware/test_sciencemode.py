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


def test_get_stimulation_mode_is_the_documents_frame():
    # [SM2] (the document's own example): GetStimulationMode #3 is F0 81 5C 81 57 03 0A 0F.
    # The command 0x0A is not a constant of table 6, so it goes out as it is.
    assert sm.simple(3, sm.Command.GET_STIMULATION_MODE) == bytes.fromhex("F0815C8157030A0F")
    assert sm.decode_frame(bytes.fromhex("F0815C8157030A0F")) == sm.Packet(3, 10, b"")


def test_only_start_stop_and_stuffing_bytes_are_escaped():
    # [SM2] 2.2: every constant of table 6 except the stuffing key; "this start byte
    # (0xF0) is stuffed to 0x81, 0xA5".
    assert sm.escape(bytes((0xF0, 0x0F, 0x81, 0x55, 0x0A, 0x00))) == bytes(
        (0x81, 0xA5, 0x81, 0x5A, 0x81, 0xD4, 0x55, 0x0A, 0x00)
    )


def test_escaped_current_round_trip():
    # 10 mA = 0x0A and 85 mA = 0x55 go out as they are; a pulse width of 240 us = 0xF0
    # and 129 mA = 0x81 are escaped.
    settings_ = [sm.ChannelSetting(10, 0x55 * 2), sm.ChannelSetting(129, 240),
                 sm.ChannelSetting(85, 15)]
    frame = sm.start_channel_list_mode(7, settings_)
    body = frame[5:-1]
    assert bytes((0x81, 0xA5)) in body and bytes((0x81, 0xD4)) in body
    assert bytes((0x00, 0xAA, 0x0A)) in body and bytes((0x00, 0x81, 0x5A, 0x55)) in body
    p = sm.FrameReader().feed(frame)[0]
    assert sm.parse_start_channel_list_mode(p) == settings_


def test_decoder_accepts_an_escape_before_any_byte():
    # pysciencemode escapes 0x55 and 0x0A as well; the checksum covers what was sent.
    body = bytes((4, 32, 0, 0, 100, 0x81, 0x5F, 0x81, 0x00))  # 0x0A and 0x55 escaped
    frame = bytes((0xF0, 0x81, sm.crc8(body) ^ 0x55, 0x81, len(body) ^ 0x55)) + body + b"\x0f"
    assert sm.FrameReader().feed(frame) == [sm.Packet(4, 32, bytes((0, 0, 100, 0x0A, 0x55)))]


def test_bad_checksum_or_length_yields_the_frames_number_and_command():
    # [SM2] 5.2: the device answers such a frame with the command's ack carrying -1, so
    # the reader reports the number and command it read, in stream order.
    good = sm.simple(9, sm.Command.STOP_CHANNEL_LIST_MODE)
    bad_crc = bytearray(sm.simple(7, sm.Command.GET_STIMULATION_MODE))
    bad_crc[2] ^= 0x01
    bad_len = bytearray(sm.simple(8, sm.Command.INIT_CHANNEL_LIST_MODE))
    bad_len[4] ^= 0x03
    r = sm.FrameReader()
    items = r.feed_items(bytes(bad_crc) + bytes(bad_len) + good)
    assert [(type(i).__name__, i.number, i.command) for i in items] == [
        ("BadFrame", 7, 10), ("BadFrame", 8, 30), ("Packet", 9, 34)]
    assert "checksum" in items[0].why and "length" in items[1].why
    assert r.errors >= 2
    assert sm.FrameReader().feed(bytes(bad_crc)) == []  # feed() drops them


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
