"""Encode and decode of whole frames: the spec's vectors byte for byte, and the protocol's validation."""

from __future__ import annotations

import pytest

from firmware_protocol.crc import with_crc
from firmware_protocol.errors import CrcError, FrameError, ModbusException, ProtocolError
from firmware_protocol.frames import (
    ExceptionCode,
    ExceptionResponse,
    FunctionCode,
    ReadRequest,
    ReadResponse,
    UnknownRequest,
    WriteMultipleRequest,
    WriteMultipleResponse,
    WriteSingleRequest,
    WriteSingleResponse,
    decode_request,
    decode_response,
    encode,
)
from tests.firmware_protocol.vectors import REQUESTS, RESPONSES, frame

EXPECTED_REQUESTS = {
    "read CB405 inputs 0..13": ReadRequest(1, FunctionCode.READ_INPUT, 0, 14),
    "read PIC inputs 0..31": ReadRequest(2, FunctionCode.READ_INPUT, 0, 32),
    "command L=-200 R=250 seq=7": WriteMultipleRequest(1, 0x100, (0x10000 - 200, 250, 7)),
    "write MODE=AUTO": WriteSingleRequest(1, 0x103, 1),
    "Modbus spec example": ReadRequest(0x11, FunctionCode.READ_HOLDING, 0x6B, 3),
}
EXPECTED_RESPONSES = {
    "command response": WriteMultipleResponse(1, 0x100, 3),
    "write MODE=AUTO echo": WriteSingleResponse(1, 0x103, 1),
    "exception, bad address, 0x04": ExceptionResponse(1, FunctionCode.READ_INPUT, ExceptionCode.ILLEGAL_DATA_ADDRESS),
    "exception, bad value, 0x10": ExceptionResponse(1, FunctionCode.WRITE_MULTIPLE, ExceptionCode.ILLEGAL_DATA_VALUE),
}


@pytest.mark.parametrize("name", sorted(REQUESTS))
def test_request_vectors(name: str) -> None:
    raw = frame(REQUESTS[name])
    assert decode_request(raw) == EXPECTED_REQUESTS[name]
    assert encode(EXPECTED_REQUESTS[name]) == raw


@pytest.mark.parametrize("name", sorted(RESPONSES))
def test_response_vectors(name: str) -> None:
    raw = frame(RESPONSES[name])
    assert decode_response(raw) == EXPECTED_RESPONSES[name]
    assert encode(EXPECTED_RESPONSES[name]) == raw


def test_response_matched_to_its_request() -> None:
    request = EXPECTED_REQUESTS["command L=-200 R=250 seq=7"]
    assert decode_response(frame(RESPONSES["command response"]), expect=request) == WriteMultipleResponse(1, 0x100, 3)
    assert decode_response(frame(RESPONSES["exception, bad value, 0x10"]), expect=request).code == 3
    with pytest.raises(FrameError):
        decode_response(frame(RESPONSES["command response"]), expect=EXPECTED_REQUESTS["write MODE=AUTO"])
    with pytest.raises(FrameError):  # right function, wrong slave
        decode_response(encode(WriteMultipleResponse(2, 0x100, 3)), expect=request)
    read = EXPECTED_REQUESTS["read CB405 inputs 0..13"]
    with pytest.raises(FrameError):  # 13 values for a read of 14
        decode_response(encode(ReadResponse(1, FunctionCode.READ_INPUT, tuple(range(13)))), expect=read)
    assert decode_response(encode(ReadResponse(1, 4, tuple(range(14)))), expect=read).values == tuple(range(14))


def test_read_response_round_trip_with_byte_count() -> None:
    response = ReadResponse(1, FunctionCode.READ_HOLDING, (0, 0xFFFF, 0x1234))
    raw = encode(response)
    assert raw[:3] == bytes((1, 3, 6))
    assert raw[3:9] == bytes.fromhex("0000FFFF1234")
    assert decode_response(raw) == response


def test_bad_crc_raises_crc_error() -> None:
    raw = bytearray(frame(REQUESTS["write MODE=AUTO"]))
    raw[-1] ^= 1
    with pytest.raises(CrcError):
        decode_request(raw)
    with pytest.raises(CrcError):
        decode_response(raw)


def test_too_short_raises_frame_error() -> None:
    with pytest.raises(FrameError):
        decode_request(b"\x01\x03\x00")


@pytest.mark.parametrize("count", [0, 126, 0xFFFF])
def test_read_count_out_of_range_is_illegal_data_value(count: int) -> None:
    raw = with_crc(bytes((1, 4, 0, 0, count >> 8, count & 0xFF)))
    with pytest.raises(ModbusException) as caught:
        decode_request(raw)
    assert caught.value.code == ExceptionCode.ILLEGAL_DATA_VALUE
    assert caught.value.function == 4
    assert caught.value.address == 1


def test_write_multiple_bytecount_mismatch_is_illegal_data_value() -> None:
    raw = with_crc(bytes.fromhex("01 10 01 00 00 03 04 FF 38 00 FA"))  # 3 registers, 4 bytes
    with pytest.raises(ModbusException) as caught:
        decode_request(raw)
    assert caught.value.code == ExceptionCode.ILLEGAL_DATA_VALUE
    assert caught.value.function == FunctionCode.WRITE_MULTIPLE


def test_write_multiple_count_out_of_range_is_illegal_data_value() -> None:
    raw = with_crc(bytes.fromhex("01 10 01 00 00 00 00"))
    with pytest.raises(ModbusException) as caught:
        decode_request(raw)
    assert caught.value.code == ExceptionCode.ILLEGAL_DATA_VALUE


def test_unknown_function_decodes_to_unknown_request() -> None:
    raw = with_crc(bytes.fromhex("01 2B 0E 01 00"))
    assert decode_request(raw) == UnknownRequest(1, 0x2B, bytes.fromhex("0E 01 00"))
    assert encode(UnknownRequest(1, 0x2B, bytes.fromhex("0E 01 00"))) == raw


def test_exception_response_with_unknown_code_keeps_it() -> None:
    raw = with_crc(bytes((1, 0x83, 0x0B)))
    assert decode_response(raw) == ExceptionResponse(1, 3, 0x0B)


@pytest.mark.parametrize(
    "bad",
    [
        ReadRequest(1, FunctionCode.READ_INPUT, 0, 0),
        ReadRequest(1, FunctionCode.READ_INPUT, 0, 126),
        ReadRequest(1, FunctionCode.WRITE_SINGLE, 0, 1),
        ReadRequest(256, FunctionCode.READ_INPUT, 0, 1),
        ReadRequest(1, FunctionCode.READ_INPUT, 0x10000, 1),
        WriteSingleRequest(1, 0x103, -1),
        WriteSingleRequest(1, 0x103, 0x10000),
        WriteMultipleRequest(1, 0x100, ()),
        WriteMultipleRequest(1, 0x100, (0,) * 124),
        WriteMultipleRequest(1, 0x100, (-200,)),
        ReadResponse(1, FunctionCode.READ_INPUT, ()),
        ReadResponse(1, FunctionCode.READ_INPUT, (0,) * 126),
        WriteMultipleResponse(1, 0x100, 0),
        ExceptionResponse(1, 0x80, 1),
    ],
)
def test_encode_refuses_frames_the_protocol_cannot_carry(bad: object) -> None:
    with pytest.raises(FrameError):
        encode(bad)  # type: ignore[arg-type]


def test_errors_form_one_tree() -> None:
    for error in (CrcError, FrameError, ModbusException):
        assert issubclass(error, ProtocolError)
