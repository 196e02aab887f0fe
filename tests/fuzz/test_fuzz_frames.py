"""Fuzz the frame decoders with mutated valid frames: only the protocol's own errors, bounded buffers."""

from __future__ import annotations

from hypothesis import example, given
from hypothesis import strategies as st

from firmware_protocol.errors import CrcError, FrameError, ModbusException, ProtocolError
from firmware_protocol.frames import (
    MAX_FRAME,
    ReadRequest,
    ReadResponse,
    RequestDecoder,
    ResponseDecoder,
    decode_request,
    decode_response,
    encode,
)
from tests.firmware_protocol import strategies as fs
from tests.fuzz.budget import fuzz_settings
from tests.fuzz.mutate import apply_edits, mutated_bytes

FUZZ = fuzz_settings(150)

_edits = st.lists(
    st.tuples(
        st.sampled_from(["flip", "set", "insert", "delete", "duplicate"]),
        st.floats(0.0, 1.0),
        st.integers(0, 255),
        st.integers(1, 16),
    ),
    min_size=1,
    max_size=6,
)

@FUZZ
@given(fs.requests, _edits)
@example(ReadRequest(1, 4, 0, 14), [("flip", 0.5, 3, 1)])
def test_mutated_request_raises_only_its_documented_errors(request, edits) -> None:  # type: ignore[no-untyped-def]
    raw = apply_edits(encode(request), edits)
    try:
        decoded = decode_request(raw)
    except (CrcError, FrameError) as err:
        assert str(err)
    except ModbusException as err:
        # The slave must be able to answer: it knows whom and with which code.
        assert err.address == raw[0] and err.code == 0x03 and err.function == raw[1]
    else:
        # Whatever decodes re-encodes to the same bytes: nothing half-parsed is accepted.
        assert encode(decoded) == raw


@FUZZ
@given(fs.responses, _edits, st.booleans())
def test_mutated_response_raises_only_its_documented_errors(response, edits, with_expect) -> None:  # type: ignore[no-untyped-def]
    raw = apply_edits(encode(response), edits)
    expect = ReadRequest(response.address, 4, 0, 14) if with_expect else None
    try:
        decoded = decode_response(raw, expect)
    except (CrcError, FrameError) as err:
        assert str(err)
    else:
        assert encode(decoded) == raw
        if expect is not None:
            assert decoded.address == expect.address
            if isinstance(decoded, ReadResponse):
                assert decoded.function == 4 and len(decoded.values) == 14


@FUZZ
@given(st.lists(fs.requests, min_size=1, max_size=6), _edits, st.integers(1, 40), st.booleans())
def test_request_stream_of_mutated_frames_stays_bounded(requests, edits, chunk, silence) -> None:  # type: ignore[no-untyped-def]
    wire = apply_edits(b"".join(encode(r) for r in requests), edits)
    decoder = RequestDecoder(max_pending=4)
    out = []
    for i in range(0, len(wire), chunk):
        decoder.receive_data(wire[i : i + chunk])
        assert decoder.buffered <= MAX_FRAME and decoder.pending <= 4
        while True:
            try:
                frame = decoder.next_frame()
            except ModbusException as err:
                assert err.address is not None
                continue
            if frame is None:
                break
            out.append(frame)
    if silence:
        decoder.end_of_frame()
        assert decoder.buffered == 0
    # Every frame that came out is CRC-valid: it re-encodes to bytes that were on the wire.
    for frame in out:
        assert encode(frame) in wire


@FUZZ
@given(st.lists(fs.responses, min_size=1, max_size=6), _edits, st.integers(1, 40))
def test_response_stream_of_mutated_frames_only_raises_frame_errors(responses, edits, chunk) -> None:  # type: ignore[no-untyped-def]
    wire = apply_edits(b"".join(encode(r) for r in responses), edits)
    decoder = ResponseDecoder(max_pending=4)
    expect = ReadRequest(responses[0].address, 4, 0, 14)
    for i in range(0, len(wire), chunk):
        decoder.receive_data(wire[i : i + chunk])
        assert decoder.buffered <= MAX_FRAME
        while True:
            try:
                frame = decoder.next_frame(expect)
            except FrameError:
                continue
            if frame is None:
                break
            # A frame accepted against `expect` really answers it.
            assert frame.address == expect.address
            if isinstance(frame, ReadResponse):
                assert len(frame.values) == 14
    decoder.end_of_frame()
    assert decoder.buffered == 0


@FUZZ
@given(mutated_bytes(bytes.fromhex("01100100000306FF3800FA00073645"), max_edits=4))
def test_mutated_command_frame_never_decodes_to_another_command(raw: bytes) -> None:
    """The wheel command of the spec's test vector: a mutation is refused, or it is the very same bytes."""
    try:
        decoded = decode_request(raw)
    except ProtocolError:
        return
    # A CRC collision on a mutated frame is possible in principle (2^-16) but then it must be framed whole.
    assert encode(decoded) == raw
