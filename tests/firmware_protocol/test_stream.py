"""The streaming decoders, pymodbus test_framer style: every frame whole, in halves, byte by byte,
after garbage, after a bad CRC; silence framing; bounded buffers; counters."""

from __future__ import annotations

import random

import pytest

from firmware_protocol.crc import with_crc
from firmware_protocol.errors import ModbusException
from firmware_protocol.frames import (
    MAX_FRAME,
    ExceptionCode,
    FunctionCode,
    ReadResponse,
    RequestDecoder,
    ResponseDecoder,
    UnknownRequest,
    check_request,
    check_response,
    decode_request,
    decode_response,
    encode,
)
from tests.firmware_protocol.vectors import REQUESTS, RESPONSES, frame

REQUEST_FRAMES = [frame(t) for t in REQUESTS.values()]
RESPONSE_FRAMES = [frame(t) for t in RESPONSES.values()] + [
    encode(ReadResponse(1, FunctionCode.READ_INPUT, tuple(range(14)))),
    encode(ReadResponse(2, FunctionCode.READ_INPUT, tuple(range(32)))),
    encode(ReadResponse(1, FunctionCode.READ_HOLDING, (0xFFFF,) * 125)),
]
CASES = [(RequestDecoder, decode_request, raw) for raw in REQUEST_FRAMES] + [
    (ResponseDecoder, decode_response, raw) for raw in RESPONSE_FRAMES
]
IDS = [raw.hex() for _, _, raw in CASES]
# Garbage of each kind: bytes that cannot start a frame, headers whose announced length runs into the
# real frame and fails its CRC, a truncated copy of a real frame, a header announcing a long frame.
GARBAGE = [b"\x00", b"\xff", b"\xfe\xfd\xfc", b"\x01\x03\x00", b"\x01\x04\x00\x00\x00", b"\x02\x06",
           b"\x01\x10\x00\x00\x00\x01\xf0", b"\x01\x03\x0c\x00"]
# Garbage that cannot start a frame at all (address above 247) resynchronises at once, without silence.
UNFRAMEABLE = [b"\xff", b"\xfe\xfd\xfc", b"\xf8\x00\x80"]


def _feed(decoder: RequestDecoder | ResponseDecoder, chunks: list[bytes]) -> list[bytes]:
    out = []
    for chunk in chunks:
        decoder.receive_data(chunk)
        while (raw := decoder.next_frame_bytes()) is not None:
            out.append(raw)
    return out


@pytest.mark.parametrize(("cls", "decode", "raw"), CASES, ids=IDS)
def test_whole(cls, decode, raw: bytes) -> None:  # type: ignore[no-untyped-def]
    decoder = cls()
    decoder.receive_data(raw)
    assert decoder.next_frame() == decode(raw)
    assert decoder.next_frame() is None
    assert (decoder.frames, decoder.crc_errors, decoder.discarded_bytes, decoder.buffered) == (1, 0, 0, 0)


@pytest.mark.parametrize(("cls", "decode", "raw"), CASES, ids=IDS)
def test_in_halves(cls, decode, raw: bytes) -> None:  # type: ignore[no-untyped-def]
    decoder = cls()
    half = len(raw) // 2
    decoder.receive_data(raw[:half])
    assert decoder.next_frame() is None
    assert decoder.buffered == half
    decoder.receive_data(raw[half:])
    assert decoder.next_frame() == decode(raw)


@pytest.mark.parametrize(("cls", "decode", "raw"), CASES, ids=IDS)
def test_byte_by_byte(cls, decode, raw: bytes) -> None:  # type: ignore[no-untyped-def]
    decoder = cls()
    for i in range(len(raw) - 1):
        decoder.receive_data(raw[i : i + 1])
        assert decoder.next_frame() is None, f"framed after {i + 1} of {len(raw)} bytes"
    decoder.receive_data(raw[-1:])
    assert decoder.next_frame() == decode(raw)


@pytest.mark.parametrize("garbage", GARBAGE, ids=[g.hex() for g in GARBAGE])
@pytest.mark.parametrize(("cls", "decode", "raw"), CASES, ids=IDS)
def test_after_garbage(cls, decode, raw: bytes, garbage: bytes) -> None:  # type: ignore[no-untyped-def]
    # Garbage, the frame, then the line's silence: a header in the garbage may announce a frame longer
    # than what follows, and only the silence tells that it never came.
    decoder = cls()
    got = _feed(decoder, [garbage + raw])
    decoder.end_of_frame()
    got += _feed(decoder, [b""])
    assert got == [raw]
    assert decoder.discarded_bytes == len(garbage)
    assert decoder.buffered == 0


@pytest.mark.parametrize("garbage", UNFRAMEABLE, ids=[g.hex() for g in UNFRAMEABLE])
@pytest.mark.parametrize(("cls", "decode", "raw"), CASES, ids=IDS)
def test_after_unframeable_garbage_without_silence(cls, decode, raw: bytes, garbage: bytes) -> None:  # type: ignore[no-untyped-def]
    decoder = cls()
    assert _feed(decoder, [garbage + raw]) == [raw]
    assert decoder.discarded_bytes == len(garbage)
    assert decoder.crc_errors == 0


@pytest.mark.parametrize(("cls", "decode", "raw"), CASES, ids=IDS)
def test_after_bad_crc(cls, decode, raw: bytes) -> None:  # type: ignore[no-untyped-def]
    decoder = cls()
    bad = raw[:-1] + bytes((raw[-1] ^ 0x5A,))
    assert _feed(decoder, [bad]) == []
    decoder.end_of_frame()  # the line's silence after the bad frame
    assert _feed(decoder, [raw]) == [raw]
    assert decoder.crc_errors == 1
    assert decoder.discarded_bytes == len(bad)
    # and the frame after it still decodes in sync
    assert _feed(decoder, [raw]) == [raw]
    assert decoder.crc_errors == 1


@pytest.mark.parametrize(("cls", "decode", "raw"), CASES, ids=IDS)
def test_back_to_back_frames_in_odd_chunks(cls, decode, raw: bytes) -> None:  # type: ignore[no-untyped-def]
    stream = raw * 5
    chunks = [stream[i : i + 3] for i in range(0, len(stream), 3)]
    decoder = cls()
    assert _feed(decoder, chunks) == [raw] * 5
    assert decoder.frames == 5


def test_truncated_frame_then_silence_is_dropped_and_the_next_frame_decodes() -> None:
    raw = frame(REQUESTS["command L=-200 R=250 seq=7"])
    decoder = RequestDecoder()
    decoder.receive_data(raw[:9])
    decoder.end_of_frame()
    assert decoder.buffered == 0
    assert decoder.next_frame() is None
    assert decoder.discarded_bytes == 9
    decoder.receive_data(raw)
    assert decoder.next_frame_bytes() == raw


def test_unknown_function_is_framed_by_silence() -> None:
    raw = with_crc(bytes.fromhex("01 41 DE AD BE EF"))
    decoder = RequestDecoder()
    decoder.receive_data(raw)
    assert check_request(raw) == 0  # the length of 0x41 is unknown: only silence frames it
    assert decoder.next_frame() is None
    decoder.end_of_frame()
    assert decoder.next_frame() == UnknownRequest(1, 0x41, bytes.fromhex("DE AD BE EF"))


def test_standard_but_unimplemented_function_is_framed_by_its_length() -> None:
    raw = with_crc(bytes.fromhex("01 01 00 00 00 08"))  # Read Coils
    decoder = RequestDecoder()
    decoder.receive_data(raw)
    assert decoder.next_frame() == UnknownRequest(1, 0x01, bytes.fromhex("00 00 00 08"))


def test_silence_recovers_a_frame_after_garbage_that_looked_like_a_long_frame() -> None:
    raw = frame(REQUESTS["write MODE=AUTO"])
    garbage = bytes.fromhex("01 10 00 00 00 01 F0")  # announces 240 value bytes
    decoder = RequestDecoder()
    decoder.receive_data(garbage + raw)
    assert decoder.next_frame() is None
    decoder.end_of_frame()
    assert decoder.next_frame_bytes() == raw
    assert decoder.buffered == 0


def test_bad_count_frame_raises_modbus_exception_and_decoding_goes_on() -> None:
    bad = with_crc(bytes((1, 4, 0, 0, 0, 0)))
    good = frame(REQUESTS["read CB405 inputs 0..13"])
    decoder = RequestDecoder()
    decoder.receive_data(bad + good)
    with pytest.raises(ModbusException) as caught:
        decoder.next_frame()
    assert (caught.value.code, caught.value.address) == (ExceptionCode.ILLEGAL_DATA_VALUE, 1)
    assert decoder.next_frame() == decode_request(good)


def test_response_decoder_checks_the_expected_request() -> None:
    decoder = ResponseDecoder()
    decoder.receive_data(frame(RESPONSES["command response"]))
    request = decode_request(frame(REQUESTS["command L=-200 R=250 seq=7"]))
    assert decoder.next_frame(expect=request) is not None


def test_response_decoder_discards_requests_it_cannot_frame() -> None:
    # A master never hears a function other than 03/04/06/10 or an exception: 0x01 is garbage.
    assert check_response(with_crc(bytes.fromhex("01 01 01 FF"))) == -1


def test_buffer_bounded_under_endless_unknown_function() -> None:
    decoder = RequestDecoder()
    rng = random.Random(7)
    for _ in range(200):
        # address 1, unknown function 0x41, then bytes that never end the frame
        decoder.receive_data(bytes((1, 0x41)) + rng.randbytes(50))
        assert decoder.buffered <= MAX_FRAME
    assert decoder.discarded_bytes > 0


def test_pending_frames_are_bounded() -> None:
    raw = frame(REQUESTS["write MODE=AUTO"])
    decoder = RequestDecoder(max_pending=4)
    decoder.receive_data(raw * 10)
    assert decoder.pending == 4
    assert decoder.dropped_frames == 6
    assert decoder.frames == 10


def test_reset_forgets_buffered_bytes() -> None:
    raw = frame(REQUESTS["write MODE=AUTO"])
    decoder = RequestDecoder()
    decoder.receive_data(raw[:5])
    decoder.reset()
    decoder.receive_data(raw)
    assert decoder.next_frame_bytes() == raw
