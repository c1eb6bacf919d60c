"""Property tests of the STM32 link codec (COBS, CRC frames, stream decoder, messages)."""

from __future__ import annotations

import itertools
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmrtrack.drivers.cobs import CobsError, cobs_decode, cobs_encode
from wmrtrack.drivers.protocol import (
    MAX_ENCODED_LEN,
    MAX_PAYLOAD,
    Ack,
    Arm,
    BoardState,
    ClearFault,
    Disarm,
    FaultMsg,
    Frame,
    FrameDecoder,
    Heartbeat,
    Hello,
    HelloAck,
    Nack,
    ParamGet,
    ParamSet,
    ParamValue,
    ProtocolError,
    TelemetryMsg,
    Torque,
    crc16,
    decode_message,
    encode_frame,
    encode_message,
    seq_newer,
)

STATES = st.sampled_from([int(s) for s in BoardState])

frames_st = st.builds(
    Frame,
    version=st.just(1),
    msg_type=st.integers(0, 255),
    seq=st.integers(0, 0xFFFF),
    payload=st.binary(max_size=MAX_PAYLOAD),
)


def wire(frames: list[Frame]) -> bytes:
    return b"".join(encode_frame(f.msg_type, f.seq, f.payload) for f in frames)


def chunked(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in itertools.pairwise(edges)]


# ----------------------------------------------------------------------------- COBS


@given(st.binary(max_size=1200) | st.integers(0, 700).map(bytes))
def test_cobs_round_trip_has_no_zero_and_bounded_overhead(data: bytes) -> None:
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@pytest.mark.parametrize(
    ("raw", "enc"),
    [
        (b"", b"\x01"),
        (b"\x00", b"\x01\x01"),
        (b"\x00\x00", b"\x01\x01\x01"),
        (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
        (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
        (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
        (bytes(range(0, 255)), b"\x01\xff" + bytes(range(1, 255))),
        (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    ],
)
def test_cobs_matches_published_examples(raw: bytes, enc: bytes) -> None:
    # the examples of the COBS paper / Wikipedia article; the C codec checks the same
    assert cobs_encode(raw) == enc
    assert cobs_decode(enc) == raw


@pytest.mark.parametrize("bad", [b"", b"\x05\x11", b"\x03\x11\x00", b"\x02\x11\x04"])
def test_cobs_rejects_invalid_blocks(bad: bytes) -> None:
    with pytest.raises(CobsError):
        cobs_decode(bad)


# ----------------------------------------------------------------------------- frames


def test_crc_is_ccitt_false() -> None:
    assert crc16(b"123456789") == 0x29B1


@given(st.lists(frames_st, max_size=12), st.lists(st.integers(0, 10_000), max_size=40))
def test_round_trip_under_random_chunking(frames: list[Frame], cuts: list[int]) -> None:
    dec = FrameDecoder()
    got = [f for piece in chunked(wire(frames), cuts) for f in dec.feed(piece)]
    assert got == frames
    assert dec.stats.dropped == 0


@given(
    st.lists(st.tuples(st.binary(max_size=300), frames_st), min_size=1, max_size=6),
    st.binary(max_size=300),
    st.lists(st.integers(0, 10_000), max_size=20),
)
def test_garbage_before_and_between_frames_never_hides_the_next_frame(
    pairs: list[tuple[bytes, Frame]], trailing: bytes, cuts: list[int]
) -> None:
    stream = b"".join(g + wire([f]) for g, f in pairs) + trailing
    dec = FrameDecoder()
    got = [f for piece in chunked(stream, cuts) for f in dec.feed(piece)]
    sent = [f for _, f in pairs]
    # every sent frame arrives, in order; garbage may (rarely) pass as an extra frame only if
    # it happens to carry a valid header, length and CRC, so look for the sent ones in order
    it = iter(got)
    assert all(any(g == f for g in it) for f in sent)
    assert len(got) - len(sent) <= sum(1 for g, _ in pairs if len(g) >= 8) + (len(trailing) >= 8)


def _flip_everywhere(stream: bytes):
    for i in range(len(stream)):
        for bit in range(8):
            flipped = bytearray(stream)
            flipped[i] ^= 1 << bit
            yield bytes(flipped)


@pytest.mark.parametrize(
    "msgs",
    [
        [Torque(0.5, -0.25), Heartbeat()],
        [TelemetryMsg(123456, 1.5, -2.0, 0.1, 0.2, 1, 0, 77, 3)],
        [Hello(), Arm(), ParamSet(1, 2.5)],
        [FaultMsg(0, 0, 0), Ack(0, 0)],  # mostly zero bytes: many COBS code bytes to hit
    ],
)
def test_every_single_bit_flip_yields_no_unsent_frame(msgs: list) -> None:
    sent = [encode_message(m, seq) for seq, m in enumerate(msgs)]
    sent_frames = {f for w in sent for f in FrameDecoder().feed(w)}
    n_flips = 0
    for flipped in _flip_everywhere(b"".join(sent)):
        n_flips += 1
        for frame in FrameDecoder().feed(flipped):
            assert frame in sent_frames
    assert n_flips == 8 * sum(len(w) for w in sent)


@settings(max_examples=300)
@given(st.lists(frames_st, min_size=1, max_size=4), st.data())
def test_random_single_bit_flip_yields_no_unsent_frame(frames: list[Frame], data) -> None:
    stream = bytearray(wire(frames))
    i = data.draw(st.integers(0, len(stream) - 1))
    stream[i] ^= 1 << data.draw(st.integers(0, 7))
    for frame in FrameDecoder().feed(bytes(stream)):
        assert frame in frames


@pytest.mark.parametrize("n", [0, 1, 2, 7, 30, MAX_PAYLOAD])
def test_all_zero_payloads_round_trip(n: int) -> None:
    w = encode_frame(0x05, 0, bytes(n))
    assert w.count(0) == 2  # only the two delimiters
    assert FrameDecoder().feed(w) == [Frame(1, 0x05, 0, bytes(n))]


def test_megabytes_without_a_delimiter_keep_memory_bounded() -> None:
    dec = FrameDecoder()
    block = bytes((i % 255) + 1 for i in range(65536))  # no 0x00 anywhere
    for _ in range(64):  # 4 MiB
        assert dec.feed(block) == []
        assert dec.buffered <= MAX_ENCODED_LEN
    good = Frame(1, 0x06, 9, b"")
    assert dec.feed(wire([good])) == [good]
    assert dec.stats.overflow == 1  # one overlong block, counted once


def test_corrupt_frames_are_dropped_and_counted_by_kind() -> None:
    good = encode_frame(0x06, 1, b"abc")
    bad_version = encode_frame(0x06, 1, b"abc", version=2)
    body = bytearray(cobs_decode(good[1:-1]))
    body[-1] ^= 0xFF
    bad_crc = b"\x00" + cobs_encode(bytes(body)) + b"\x00"
    body = bytearray(cobs_decode(good[1:-1]))
    body[4] = 7  # length field disagrees with the frame
    bad_len = b"\x00" + cobs_encode(bytes(body)) + b"\x00"
    bad_cobs = b"\x00\x09\x01\x02\x00"
    dec = FrameDecoder()
    got = dec.feed(bad_version + bad_crc + bad_len + bad_cobs + good)
    assert [f.seq for f in got] == [1]
    s = dec.stats
    assert (s.bad_version, s.bad_crc, s.bad_length, s.bad_cobs) == (1, 1, 1, 1)
    assert s.dropped == 4


def test_oversized_payload_is_refused() -> None:
    with pytest.raises(ProtocolError):
        encode_frame(0x05, 0, bytes(MAX_PAYLOAD + 1))


# ----------------------------------------------------------------------------- messages

f32 = st.floats(width=32, allow_nan=False)
u8, u16, u32 = st.integers(0, 0xFF), st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF)
MESSAGES = [
    st.builds(Hello, u8),
    st.just(Arm()),
    st.just(Disarm()),
    st.just(ClearFault()),
    st.builds(Torque, f32, f32),
    st.just(Heartbeat()),
    st.builds(ParamGet, u8),
    st.builds(ParamSet, u8, f32),
    st.builds(HelloAck, u8, u8, u8, u8, u32),
    st.builds(Ack, u16, u8),
    st.builds(Nack, u16, u8, u8),
    st.builds(TelemetryMsg, u32, f32, f32, f32, f32, STATES, u16, u16, u32),
    st.builds(FaultMsg, u32, u16, u16),
    st.builds(ParamValue, u8, f32),
]


@given(st.one_of(MESSAGES), u16)
def test_every_message_round_trips(msg, seq: int) -> None:
    (frame,) = FrameDecoder().feed(encode_message(msg, seq))
    assert frame.seq == seq
    assert decode_message(frame) == msg


def test_non_finite_torque_survives_the_codec_for_the_board_to_judge() -> None:
    (frame,) = FrameDecoder().feed(encode_message(Torque(math.nan, math.inf), 0))
    got = decode_message(frame)
    assert math.isnan(got.right_nm) and got.left_nm == math.inf


@pytest.mark.parametrize(
    ("msg_type", "payload", "reason"),
    [(0x05, b"\x00" * 7, "length"), (0x84, b"", "length"), (0x42, b"", "type")],
)
def test_malformed_messages_raise(msg_type: int, payload: bytes, reason: str) -> None:
    with pytest.raises(ProtocolError) as err:
        decode_message(Frame(1, msg_type, 0, payload))
    assert err.value.reason == reason


@given(st.integers(3, 255))
def test_a_telemetry_with_an_undefined_state_is_malformed(state: int) -> None:
    """A state byte no firmware defines says nothing about the motors: reject the frame."""
    wire = encode_message(TelemetryMsg(1, 0.0, 0.0, 0.0, 0.0, 1, 0, 0, 0), 0)
    (frame,) = FrameDecoder().feed(wire)
    payload = bytearray(frame.payload)
    payload[20] = state  # the state byte (docs/protocol.md, TELEMETRY offset 20)
    with pytest.raises(ProtocolError) as err:
        decode_message(Frame(1, 0x84, 0, bytes(payload)))
    assert err.value.reason == "value" and str(state) in str(err.value)


@pytest.mark.parametrize(
    ("a", "b", "newer"), [(5, 5, True), (6, 5, True), (4, 5, False), (1, 0xFFFF, True)]
)
def test_sequence_comparison_wraps(a: int, b: int, newer: bool) -> None:
    assert seq_newer(a, b) is newer


def test_torque_layout_is_two_little_endian_f32() -> None:
    (frame,) = FrameDecoder().feed(encode_message(Torque(1.5, -2.0), 0x1234))
    assert frame.payload == struct.pack("<ff", 1.5, -2.0)
