"""Codec: CRC, round trips of every frame type, strict decoding, the streaming reader, fuzzing."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aiml_robot.codec import (
    MAX_FRAME_BYTES,
    Arm,
    ErrorCode,
    ErrorReply,
    EStop,
    FrameError,
    FrameReader,
    Heartbeat,
    Identify,
    IdentifyReply,
    Read,
    SetPressures,
    State,
    StateReply,
    Vent,
    crc16_ccitt_false,
    decode,
    decode_reply,
    decode_request,
    encode,
    next_seq,
)

REQUESTS = [
    Identify(1),
    Arm(2),
    SetPressures(7, (2500, 0, 0, 5000, 1)),
    Read(65535),
    Heartbeat(42),
    Vent(100),
    EStop(9),
]
REPLIES = [
    IdentifyReply(1, "aiml-emu-0.1", 1, 5000, 500, 5, 2),
    StateReply(3, State.ARMED, (2500, 0, -12, 5000, 5301), (-12345, 67890), 4294967295, 0xF),
    StateReply(65535, State.FAULT_WD, (0, 0, 0, 0, 0), (0, 0), 0, 0),
    ErrorReply(4, ErrorCode.RANGE),
]


def frame(body: bytes) -> bytes:
    return body + b"*%04X\n" % crc16_ccitt_false(body)


def test_crc_check_value() -> None:
    assert crc16_ccitt_false(b"123456789") == 0x29B1


def test_spec_example_frame_crc_is_right() -> None:
    # The spec's example `P 7 2500 0 0 5000 1*A135`: its CRC is correct.
    assert crc16_ccitt_false(b"P 7 2500 0 0 5000 1") == 0xA135
    assert decode_request(b"P 7 2500 0 0 5000 1*A135\n") == SetPressures(7, (2500, 0, 0, 5000, 1))
    assert encode(SetPressures(7, (2500, 0, 0, 5000, 1))) == b"P 7 2500 0 0 5000 1*A135\n"


@pytest.mark.parametrize("request_frame", REQUESTS, ids=lambda f: type(f).__name__)
def test_request_round_trip(request_frame) -> None:
    wire = encode(request_frame)
    assert wire.endswith(b"\n") and len(wire) <= MAX_FRAME_BYTES
    assert decode_request(wire) == request_frame
    assert decode(wire, "request") == request_frame


@pytest.mark.parametrize("reply_frame", REPLIES, ids=lambda f: type(f).__name__)
def test_reply_round_trip(reply_frame) -> None:
    wire = encode(reply_frame)
    assert decode_reply(wire) == reply_frame
    assert encode(decode_reply(wire)) == wire


def test_identify_reply_wire_format() -> None:
    wire = encode(IdentifyReply(5, "fw-1.2"))
    assert wire.split(b"*")[0] == b"I 5 fw-1.2 proto=1 pmax=5000 wd_ms=500 nmus=5 njoint=2"


def test_state_reply_flags_are_uppercase_hex() -> None:
    wire = encode(StateReply(1, State.SAFE, (0,) * 5, (0, 0), 10, 0xB))
    assert wire.split(b"*")[0].endswith(b" 10 B")


def test_i_means_different_frames_each_way() -> None:
    assert isinstance(decode_request(encode(Identify(3))), Identify)
    with pytest.raises(FrameError) as info:
        decode_reply(encode(Identify(3)))  # an I reply needs fw and key=value fields
    assert info.value.reason == "bad_args"


def test_next_seq_wraps_to_one() -> None:
    assert next_seq(1) == 2
    assert next_seq(65535) == 1


@pytest.mark.parametrize(
    ("wire", "reason"),
    [
        (b"\n", "empty"),
        (b"R 1*1234", "framing"),  # no newline
        (b"R 1\n", "framing"),  # no CRC
        (b"R 1*12g4\n", "framing"),
        (b"R 1*%04x\n" % crc16_ccitt_false(b"R 1"), "framing"),  # lower-case CRC
        (b"R 1*0000\n", "crc"),
        (frame(b"R 1")[:-1] + b"\r\n", "charset"),
        (frame(b"R\t1"), "charset"),
        (frame(b"R  1"), "framing"),
        (frame(b" R 1"), "framing"),
        (frame(b"R"), "bad_seq"),
        (frame(b"R 0"), "bad_seq"),
        (frame(b"R 65536"), "bad_seq"),
        (frame(b"R 01"), "bad_seq"),
        (frame(b"Q 5"), "bad_op"),
        (frame(b"R 5 1"), "bad_args"),
        (frame(b"P 5 1 2 3 4"), "bad_args"),
        (frame(b"P 5 1 2 3 4 5 6"), "bad_args"),
        (frame(b"P 5 1 2 3 4 2.5"), "bad_args"),
        (frame(b"P 5 1 2 3 4 +5"), "bad_args"),
        (frame(b"P 5 1 2 3 4 05"), "bad_args"),
        (frame(b"P 5 1 2 3 4 -0"), "bad_args"),
        (frame(b"P 5 1 2 3 4 1_0"), "bad_args"),
        (frame(b"P 5 " + b"1" * 90), "overflow"),
    ],
)
def test_bad_requests_raise_frame_error(wire: bytes, reason: str) -> None:
    with pytest.raises(FrameError) as info:
        decode_request(wire)
    assert info.value.reason == reason


def test_bad_op_and_bad_args_carry_seq_and_code() -> None:
    with pytest.raises(FrameError) as info:
        decode_request(frame(b"Q 17"))
    assert (info.value.seq, info.value.code) == (17, ErrorCode.BAD_OP)
    with pytest.raises(FrameError) as info:
        decode_request(frame(b"P 18 1 2"))
    assert (info.value.seq, info.value.code) == (18, ErrorCode.BAD_ARGS)
    with pytest.raises(FrameError) as info:
        decode_request(b"P 19 1 2 3 4 5*0000\n")  # bad CRC: no seq to answer to
    assert (info.value.seq, info.value.code) == (None, None)


def test_out_of_range_setpoints_decode_for_the_firmware_to_reject() -> None:
    assert decode_request(frame(b"P 3 6000 -1 0 0 0")).pressures == (6000, -1, 0, 0, 0)


@pytest.mark.parametrize(
    "body",
    [
        b"S 1 BOGUS 0 0 0 0 0 0 0 0 0",
        b"S 1 SAFE 0 0 0 0 0 0 0 0 f",
        b"S 1 SAFE 0 0 0 0 0 0 0 0 0F",
        b"S 1 SAFE 0 0 0 0 0 0 0 -1 0",
        b"S 1 SAFE 0 0 0 0 0 0 0 4294967296 0",
        b"S 1 SAFE 0 0 0 0 0 0 0 0",
        b"E 1 WHATEVER",
        b"E 1",
        b"I 1 fw proto=1 pmax=5000 wd_ms=500 nmus=5",
        b"I 1 fw pmax=5000 proto=1 wd_ms=500 nmus=5 njoint=2",
        b"I 1 fw proto=x pmax=5000 wd_ms=500 nmus=5 njoint=2",
        b"X 1",
    ],
)
def test_bad_replies_raise_frame_error(body: bytes) -> None:
    with pytest.raises(FrameError):
        decode_reply(frame(body))


def test_identify_reply_decodes_other_protocol_versions() -> None:
    reply = decode_reply(frame(b"I 1 fw-9 proto=2 pmax=4000 wd_ms=200 nmus=5 njoint=2"))
    assert (reply.proto, reply.pmax, reply.wd_ms) == (2, 4000, 200)


def test_encode_refuses_invalid_frames() -> None:
    with pytest.raises(FrameError):
        SetPressures(1, (1, 2, 3))
    with pytest.raises(FrameError):
        SetPressures(1, (1, 2, 3, 4, 2.5))  # no silent rounding
    with pytest.raises(FrameError):
        Read(0)
    with pytest.raises(FrameError):
        IdentifyReply(1, "has space")
    with pytest.raises(FrameError) as info:
        encode(IdentifyReply(1, "x" * 80))
    assert info.value.reason == "overflow"


# --------------------------------------------------------------------------- reader


def test_reader_reassembles_frames_split_anywhere() -> None:
    stream = b"".join(encode(f) for f in REQUESTS)
    for size in (1, 2, 3, 7, 50, len(stream)):
        reader = FrameReader("request")
        got = []
        for i in range(0, len(stream), size):
            got.extend(reader.feed(stream[i : i + size]))
        assert got == REQUESTS
        assert reader.pending == 0


def test_reader_skips_garbage_and_resynchronises() -> None:
    reader = FrameReader("request")
    items = reader.feed(b"\x00\xffnoise\n" + encode(Read(1)) + b"R 2*0000\n" + encode(Heartbeat(3)))
    assert isinstance(items[0], FrameError) and items[0].reason == "charset"
    assert items[1] == Read(1)
    assert isinstance(items[2], FrameError) and items[2].reason == "crc"
    assert items[3] == Heartbeat(3)
    assert reader.counts == {"frames": 2, "charset": 1, "crc": 1}


def test_reader_discards_overlong_input_up_to_the_next_newline() -> None:
    reader = FrameReader("request")
    items = reader.feed(b"x" * 200)
    assert len(items) == 1 and isinstance(items[0], FrameError) and items[0].reason == "overflow"
    assert reader.feed(b"y" * 300) == []  # still discarding: nothing buffered, no repeated error
    assert reader.pending == 0
    # The tail of the overlong line, including a valid-looking frame, goes up to the newline.
    assert reader.feed(b"zz" + encode(Read(5))) == []
    assert reader.feed(encode(Read(6))) == [Read(6)]
    assert reader.counts == {"overflow": 1, "frames": 1}


def test_reader_limit_counts_the_newline() -> None:
    items = FrameReader("request").feed(b"a" * 96 + b"\n" + encode(Vent(8)))  # 97 bytes with newline
    assert isinstance(items[0], FrameError) and items[0].reason == "overflow"
    assert items[1] == Vent(8)
    items = FrameReader("request").feed(b"a" * 95 + b"\n" + encode(Vent(9)))  # 96 bytes: not overflow
    assert isinstance(items[0], FrameError) and items[0].reason == "framing"
    assert items[1] == Vent(9)


def test_reader_accepts_a_frame_of_exactly_the_limit() -> None:
    fw = "f" * 40
    reply = IdentifyReply(1, fw)
    wire = encode(reply)
    pad = MAX_FRAME_BYTES - len(wire)
    reply = IdentifyReply(1, fw + "f" * pad)
    wire = encode(reply)
    assert len(wire) == MAX_FRAME_BYTES
    assert FrameReader("reply").feed(wire) == [reply]


# --------------------------------------------------------------------------- fuzz

_SEQS = st.integers(1, 65535)
_INTS = st.integers(-(10**9), 10**9)
_FRAMES = st.one_of(
    st.builds(SetPressures, _SEQS, st.tuples(*[_INTS] * 5)),
    st.builds(
        StateReply,
        _SEQS,
        st.sampled_from(list(State)),
        st.tuples(*[st.integers(-99999, 99999)] * 5),
        st.tuples(*[_INTS] * 2),
        st.integers(0, 2**32 - 1),
        st.integers(0, 0xFFFF),
    ),
    st.builds(ErrorReply, _SEQS, st.sampled_from(list(ErrorCode))),
    st.builds(IdentifyReply, _SEQS, st.text("abcxyz-._=019", min_size=1, max_size=20), st.integers(0, 99)),
    *(st.builds(cls, _SEQS) for cls in (Identify, Arm, Read, Heartbeat, Vent, EStop)),
)


@settings(max_examples=300, deadline=None)
@given(_FRAMES)
def test_random_valid_frames_round_trip(frame_obj) -> None:
    wire = encode(frame_obj)
    direction = "reply" if isinstance(frame_obj, IdentifyReply | StateReply | ErrorReply) else "request"
    assert decode(wire, direction) == frame_obj
    assert FrameReader(direction).feed(wire[:5]) == []
    assert FrameReader(direction).feed(wire) == [frame_obj]


def _only_frames_or_errors(data: bytes, direction: str) -> None:
    reader = FrameReader(direction)  # type: ignore[arg-type]
    for item in reader.feed(data):
        if not isinstance(item, FrameError):
            assert encode(item) in data  # canonical: re-encodes to the very bytes that were read
    with contextlib.suppress(FrameError):
        decode(data, direction)  # type: ignore[arg-type]


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300), st.sampled_from(["request", "reply"]))
def test_fuzz_random_bytes_give_frames_or_frame_error(data: bytes, direction: str) -> None:
    _only_frames_or_errors(data, direction)


_ALPHABET = st.sampled_from([*"IAPRHVXSE 0123456789-=*ABCDEF_.+fx", "proto=", "pmax=", "wd_ms=", "SAFE", "ARMED"])


@settings(max_examples=400, deadline=None)
@given(st.lists(_ALPHABET, max_size=40).map("".join), st.sampled_from(["request", "reply"]))
def test_fuzz_bodies_with_a_valid_crc_give_frames_or_frame_error(body: str, direction: str) -> None:
    _only_frames_or_errors(frame(body.encode()), direction)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(REQUESTS + REPLIES), st.integers(0, 95), st.integers(0, 255))
def test_fuzz_mutated_valid_frames(frame_obj, index: int, value: int) -> None:
    wire = bytearray(encode(frame_obj))
    wire[index % len(wire)] = value
    for direction in ("request", "reply"):
        _only_frames_or_errors(bytes(wire), direction)
