"""The Modbus slave in front of each board: the spec's reply vectors byte for byte, silence, exception codes."""

from __future__ import annotations

import pytest

from firmware_protocol.crc import with_crc
from firmware_protocol.frames import RequestDecoder, decode_response, encode
from firmware_protocol.registers import Mode, read_pic_inputs_request, wheel_command_request, write_mode_request
from sim_hw.cb405 import Cb405Firmware
from sim_hw.pic import PicFirmware
from sim_hw.slave import ModbusSlave
from tests.firmware_protocol.vectors import REQUESTS, RESPONSES, frame
from tests.sim_hw.test_cb405 import FakeCb405Plant
from tests.sim_hw.test_pic import FakeSonars


@pytest.fixture
def plant() -> FakeCb405Plant:
    return FakeCb405Plant()


@pytest.fixture
def cb405(plant: FakeCb405Plant) -> ModbusSlave:
    return ModbusSlave(1, Cb405Firmware(plant))


def test_command_vector_answered_with_the_spec_bytes(cb405: ModbusSlave) -> None:
    reply = cb405.on_frame(frame(REQUESTS["command L=-200 R=250 seq=7"]), 0.0)
    assert reply == frame(RESPONSES["command response"])


def test_write_single_is_echoed_as_is(cb405: ModbusSlave) -> None:
    request = frame(REQUESTS["write MODE=AUTO"])
    assert cb405.on_frame(request, 0.0) == request


def test_bad_address_exception_vector(cb405: ModbusSlave) -> None:
    # read input register 14 (past MODE_ACTIVE): 01 84 02 C2 C1
    assert cb405.on_frame(with_crc(bytes.fromhex("01 04 00 0E 00 01")), 0.0) == frame(RESPONSES["exception, bad address, 0x04"])


def test_bad_value_exception_vector(cb405: ModbusSlave) -> None:
    # a command with CMD_LEFT = 1001 mm/s: 01 90 03 0C 01, and nothing applied
    request = with_crc(bytes.fromhex("01 10 01 00 00 03 06 03 E9 00 00 00 01"))
    assert cb405.on_frame(request, 0.0) == frame(RESPONSES["exception, bad value, 0x10"])
    assert cb405.board.holding("CMD_SEQ") == 0


def test_silence_on_bad_crc(cb405: ModbusSlave) -> None:
    request = bytearray(frame(REQUESTS["read CB405 inputs 0..13"]))
    request[4] ^= 0x01
    assert cb405.on_frame(bytes(request), 0.0) is None
    assert cb405.crc_errors == 1


def test_silence_for_another_address_and_broadcast(cb405: ModbusSlave) -> None:
    assert cb405.on_frame(frame(REQUESTS["read PIC inputs 0..31"]), 0.0) is None
    broadcast = with_crc(bytes.fromhex("00 06 01 03 00 01"))
    assert cb405.on_frame(broadcast, 0.0) is None
    assert cb405.board.mode == Mode.STOP  # the broadcast MODE write was not acted on
    assert cb405.ignored == 2


@pytest.mark.parametrize("body", ["01 41 DE AD", "01 01 00 00 00 08", "01 2B 0E 01 00"])
def test_unknown_function_is_illegal_function(cb405: ModbusSlave, body: str) -> None:
    raw = with_crc(bytes.fromhex(body))
    function = raw[1]
    assert cb405.on_frame(raw, 0.0) == with_crc(bytes((1, function | 0x80, 0x01)))


@pytest.mark.parametrize("count", [0, 126])
def test_read_count_out_of_range_is_illegal_data_value(cb405: ModbusSlave, count: int) -> None:
    raw = with_crc(bytes((1, 4, 0, 0, count >> 8, count & 0xFF)))
    assert cb405.on_frame(raw, 0.0) == with_crc(bytes((1, 0x84, 0x03)))


def test_bytecount_mismatch_is_illegal_data_value(cb405: ModbusSlave) -> None:
    raw = with_crc(bytes.fromhex("01 10 01 00 00 03 04 00 64 00 64"))
    assert cb405.on_frame(raw, 0.0) == with_crc(bytes((1, 0x90, 0x03)))


def test_device_failure_is_exception_4(cb405: ModbusSlave, plant: FakeCb405Plant) -> None:
    plant.fault = True
    assert cb405.on_frame(encode(write_mode_request(Mode.AUTO)), 0.0) == with_crc(bytes((1, 0x86, 0x04)))
    assert cb405.exceptions == 1


def test_pic_slave_answers_its_own_address_only() -> None:
    pic = ModbusSlave(2, PicFirmware(FakeSonars({0: 1.0}), 4))
    reply = pic.on_frame(encode(read_pic_inputs_request()), 1.0)
    assert reply is not None
    response = decode_response(reply, expect=read_pic_inputs_request())
    assert response.values[0] == 0x0877  # type: ignore[union-attr]
    assert pic.on_frame(frame(REQUESTS["read CB405 inputs 0..13"]), 1.0) is None


def test_slave_behind_the_streaming_decoder(cb405: ModbusSlave) -> None:
    # What a line does: frame the byte stream, hand each frame to the slave; an unknown function code
    # is framed by the silence after it.
    decoder = RequestDecoder()
    stream = (
        b"\xff"
        + encode(write_mode_request(Mode.AUTO))
        + encode(wheel_command_request(0.1, 0.1, 4))
        + with_crc(bytes.fromhex("01 41 00"))
    )
    replies = []
    for i in range(len(stream)):
        decoder.receive_data(stream[i : i + 1])
        while (raw := decoder.next_frame_bytes()) is not None:
            replies.append(cb405.on_frame(raw, 0.0))
    decoder.end_of_frame()
    while (raw := decoder.next_frame_bytes()) is not None:
        replies.append(cb405.on_frame(raw, 0.0))
    assert replies == [
        encode(write_mode_request(Mode.AUTO)),
        with_crc(bytes.fromhex("01 10 01 00 00 03")),
        with_crc(bytes.fromhex("01 C1 01")),
    ]
    assert cb405.board.applied_commands[-1].seq == 4


def test_slave_address_must_be_a_unicast_address() -> None:
    with pytest.raises(ValueError):
        ModbusSlave(0, Cb405Firmware(FakeCb405Plant()))
