"""Property tests: decode(encode(x)) == x for every valid frame; random bytes never raise anything but
the protocol's own errors and never grow the decoders' buffers beyond their bound."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_protocol.errors import ProtocolError
from firmware_protocol.frames import (
    MAX_FRAME,
    RequestDecoder,
    ResponseDecoder,
    check_request,
    check_response,
    decode_request,
    decode_response,
    encode,
)
from tests.firmware_protocol import strategies as fs


@given(fs.requests)
def test_request_round_trip(request) -> None:  # type: ignore[no-untyped-def]
    raw = encode(request)
    assert decode_request(raw) == request
    assert decode_request(raw, crc_checked=True) == request  # a caller that checked the CRC skips the pass
    assert check_request(raw) == len(raw)


@given(fs.unknown_requests)
def test_unknown_request_round_trip(request) -> None:  # type: ignore[no-untyped-def]
    assert decode_request(encode(request)) == request


@given(fs.responses)
def test_response_round_trip(response) -> None:  # type: ignore[no-untyped-def]
    raw = encode(response)
    assert decode_response(raw) == response
    assert decode_response(raw, crc_checked=True) == response
    assert check_response(raw) == len(raw)


@given(st.lists(fs.requests, min_size=1, max_size=5), st.integers(1, 40))
def test_request_stream_round_trip_in_any_chunks(requests, chunk) -> None:  # type: ignore[no-untyped-def]
    stream = b"".join(encode(r) for r in requests)
    decoder = RequestDecoder()
    out = []
    for i in range(0, len(stream), chunk):
        decoder.receive_data(stream[i : i + chunk])
        while (frame := decoder.next_frame()) is not None:
            out.append(frame)
    assert out == requests


@given(st.lists(fs.responses, min_size=1, max_size=5), st.integers(1, 40))
def test_response_stream_round_trip_in_any_chunks(responses, chunk) -> None:  # type: ignore[no-untyped-def]
    stream = b"".join(encode(r) for r in responses)
    decoder = ResponseDecoder()
    out = []
    for i in range(0, len(stream), chunk):
        decoder.receive_data(stream[i : i + chunk])
        while (frame := decoder.next_frame()) is not None:
            out.append(frame)
    assert out == responses


@settings(derandomize=True)  # a chance CRC match inside garbage is possible (2^-16): keep runs repeatable
@given(st.binary(max_size=24), fs.requests)
def test_silence_after_garbage_then_frame_recovers_the_frame(garbage: bytes, request) -> None:  # type: ignore[no-untyped-def]
    decoder = RequestDecoder()
    decoder.receive_data(garbage + encode(request))
    decoder.end_of_frame()
    frames = []
    while (raw := decoder.next_frame_bytes()) is not None:
        frames.append(raw)
    assert frames[-1] == encode(request)
    assert decoder.buffered == 0


def _drain(decoder: RequestDecoder | ResponseDecoder) -> None:
    while decoder.pending:
        try:
            decoder.next_frame()
        except ProtocolError:
            pass


@given(st.lists(st.tuples(st.binary(max_size=600), st.booleans()), max_size=12))
def test_random_bytes_only_raise_protocol_errors_and_stay_bounded(chunks) -> None:  # type: ignore[no-untyped-def]
    for decoder in (RequestDecoder(max_pending=8), ResponseDecoder(max_pending=8)):
        for data, silence in chunks:
            decoder.receive_data(data)
            assert decoder.buffered <= MAX_FRAME
            assert decoder.pending <= 8
            if silence:
                decoder.end_of_frame()
                assert decoder.buffered == 0
            _drain(decoder)


@given(st.binary(max_size=300))
def test_whole_frame_decoders_only_raise_protocol_errors(data: bytes) -> None:
    for decode in (decode_request, decode_response):
        try:
            decode(data)
        except ProtocolError:
            pass
