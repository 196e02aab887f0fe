"""Register maps as data and the typed helpers: spans, ranges, 32-bit wrap-around, signed values, status bits."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol.errors import ProtocolError, RegisterError
from firmware_protocol.frames import ExceptionCode, encode
from firmware_protocol.registers import (
    CB405_BOARD_ID,
    CB405_HOLDING,
    CB405_INPUTS,
    FW_VERSION,
    PIC_HOLDING,
    PIC_INPUTS,
    SENSOR_MISSING,
    Cb405Inputs,
    Cb405Status,
    Mode,
    PicInputs,
    PicStatus,
    decode_cb405_inputs,
    decode_pic_inputs,
    encode_cb405_inputs,
    encode_pic_inputs,
    range_m,
    range_mm,
    read_cb405_inputs_request,
    read_holding_request,
    read_pic_inputs_request,
    wheel_command_request,
    wheel_command_values,
    write_holding_request,
    write_mode_request,
)
from tests.firmware_protocol.vectors import REQUESTS, frame


def test_maps_match_the_spec_tables() -> None:
    assert [(r.address, r.name) for r in CB405_INPUTS][:4] == [(0, "BOARD_ID"), (1, "FW_VERSION"), (2, "STATUS"), (3, "TICK_MS")]
    assert CB405_INPUTS.by_address(4).name == "TICK_MS"  # low word of the u32
    assert CB405_INPUTS.by_name("ENC_RIGHT").address == 7
    assert CB405_INPUTS.by_name("MODE_ACTIVE").address == 13
    assert list(CB405_INPUTS.addresses()) == list(range(14))
    mode = CB405_HOLDING.by_name("MODE")
    assert (mode.address, mode.minimum, mode.maximum, mode.reset) == (0x103, 0, 2, 0)
    assert CB405_HOLDING.reset_values() == {
        "CMD_LEFT": 0, "CMD_RIGHT": 0, "CMD_SEQ": 0, "MODE": 0, "WATCHDOG_MS": 1500, "ACCEL_LIMIT": 250, "JOY_DEADBAND": 100,
    }
    assert PIC_INPUTS.by_name("RANGE_0").address == 16 and PIC_INPUTS.by_name("AGE_7").address == 31
    assert list(PIC_INPUTS.addresses()) == list(range(32))
    assert PIC_HOLDING.by_name("MAX_RANGE_MM").minimum == 430 and PIC_HOLDING.by_name("MAX_RANGE_MM").maximum == 11000


def test_span_check_names_the_undefined_address() -> None:
    CB405_INPUTS.check_span(0, 14)
    with pytest.raises(RegisterError) as caught:
        CB405_INPUTS.check_span(10, 5)
    assert caught.value.code == ExceptionCode.ILLEGAL_DATA_ADDRESS
    assert "0x00E" in str(caught.value)
    with pytest.raises(RegisterError):
        CB405_HOLDING.check_span(0xFF, 2)
    PIC_INPUTS.check_span(7, 9)  # reserved registers are defined (they read 0)


def test_write_validation_is_all_or_nothing_input() -> None:
    assert CB405_HOLDING.check_write(0x100, [0xFF38, 250, 7]) == {"CMD_LEFT": -200, "CMD_RIGHT": 250, "CMD_SEQ": 7}
    with pytest.raises(RegisterError) as caught:
        CB405_HOLDING.check_write(0x100, [0, 1001, 7])  # right out of range
    assert caught.value.code == ExceptionCode.ILLEGAL_DATA_VALUE
    with pytest.raises(RegisterError) as caught:
        CB405_HOLDING.check_write(0x105, [250, 100, 0])  # runs past 0x106
    assert caught.value.code == ExceptionCode.ILLEGAL_DATA_ADDRESS
    with pytest.raises(RegisterError):
        CB405_HOLDING.check_write(0x104, [99])  # watchdog below 100 ms
    with pytest.raises(RegisterError):
        CB405_HOLDING.check_write(0x103, [3])


def test_signed_i16_bounds() -> None:
    left = CB405_HOLDING.by_name("CMD_LEFT")
    assert left.from_words([0xFC18]) == -1000
    assert left.to_words(-1000) == (0xFC18,)
    with pytest.raises(RegisterError):
        left.check(left.from_words([0xFC17]))


def _cb405(**changes: object) -> Cb405Inputs:
    base = dict(board_id=CB405_BOARD_ID, fw_version=FW_VERSION, status=Cb405Status(0), tick_ms=0, enc_left=0,
                enc_right=0, joy_x=0, joy_y=0, battery_mv=24000, cmd_seq_applied=0, mode_active=Mode.STOP)
    base.update(changes)
    return Cb405Inputs(**base)  # type: ignore[arg-type]


def test_cb405_block_layout_high_word_first() -> None:
    values = encode_cb405_inputs(_cb405(tick_ms=0x12345678, enc_left=-2, enc_right=0x7FFFFFFF, joy_x=-1000))
    assert values[3:5] == [0x1234, 0x5678]
    assert values[5:7] == [0xFFFF, 0xFFFE]
    assert values[7:9] == [0x7FFF, 0xFFFF]
    assert values[9] == 0xFC18
    assert values[0] == 0xCB05


def test_cb405_counters_wrap_like_the_board() -> None:
    # A u32 tick past 2^32 and an i32 encoder past 2^31 wrap, as the board's registers do.
    values = encode_cb405_inputs(_cb405(tick_ms=2**32 + 5, enc_left=2**31, enc_right=-(2**31) - 1))
    decoded = decode_cb405_inputs(values)
    assert decoded.tick_ms == 5
    assert decoded.enc_left == -(2**31)
    assert decoded.enc_right == 2**31 - 1


def test_status_bits_decode_to_flags() -> None:
    values = encode_cb405_inputs(_cb405())
    values[2] = (1 << 3) | (1 << 5)
    status = decode_cb405_inputs(values).status
    assert Cb405Status.WATCHDOG_TRIPPED in status and Cb405Status.ESTOP in status
    assert Cb405Status.MOTORS_ENABLED not in status
    assert PicStatus(3) == PicStatus.RANGING | PicStatus.BUS_FAULT


def test_unknown_mode_is_a_register_error() -> None:
    values = encode_cb405_inputs(_cb405())
    values[13] = 7
    with pytest.raises(RegisterError):
        decode_cb405_inputs(values)


def test_wrong_block_length_is_a_register_error() -> None:
    with pytest.raises(RegisterError):
        decode_cb405_inputs([0] * 13)
    with pytest.raises(RegisterError):
        decode_pic_inputs([0] * 31)


i32 = st.integers(-(2**31), 2**31 - 1)


@given(st.integers(0, 2**32 - 1), i32, i32, st.integers(-1000, 1000), st.integers(-1000, 1000),
       st.integers(0, 127), st.sampled_from(list(Mode)), st.integers(0, 0xFFFF))
def test_cb405_block_round_trip(tick, left, right, x, y, status, mode, seq) -> None:  # type: ignore[no-untyped-def]
    inputs = _cb405(tick_ms=tick, enc_left=left, enc_right=right, joy_x=x, joy_y=y, status=Cb405Status(status),
                    mode_active=mode, cmd_seq_applied=seq)
    values = encode_cb405_inputs(inputs)
    assert all(0 <= v <= 0xFFFF for v in values)
    assert decode_cb405_inputs(values) == inputs


@given(st.lists(st.integers(0, 0xFFFF), min_size=8, max_size=8), st.lists(st.integers(0, 0xFFFF), min_size=8, max_size=8),
       st.integers(0, 0xFFFF), st.integers(0, 2**32 - 1))
def test_pic_block_round_trip(ranges, ages, seq, tick) -> None:  # type: ignore[no-untyped-def]
    inputs = PicInputs(0x0877, FW_VERSION, PicStatus.RANGING, 4, seq, tick, tuple(ranges), tuple(ages))
    values = encode_pic_inputs(inputs)
    assert values[7:16] == [0] * 9
    assert values[16:24] == ranges
    assert decode_pic_inputs(values) == inputs


def test_range_conversion_distinguishes_no_echo_from_missing() -> None:
    assert range_m(0) is None
    assert range_m(0xFFFF) is SENSOR_MISSING
    assert range_m(1234) == pytest.approx(1.234)
    assert range_mm(None, 3000) == 0
    assert range_mm(3.2, 3000) == 0  # beyond MAX_RANGE_MM: no echo
    assert range_mm(0.0001, 3000) == 1  # never reads as "no echo"
    assert range_mm(1.2344, 3000) == 1234


def test_wheel_command_values_round_and_check() -> None:
    assert wheel_command_values(-0.2, 0.25, 7) == [0xFF38, 250, 7]
    assert wheel_command_values(0.0004, -0.0006, 65536 + 3) == [0, 0xFFFF, 3]
    for bad in (math.nan, math.inf, -math.inf, 1.0006, -1.2):
        with pytest.raises(RegisterError):
            wheel_command_values(bad, 0.0, 1)
        with pytest.raises(RegisterError):
            wheel_command_values(0.0, bad, 1)
    assert issubclass(RegisterError, ValueError) and issubclass(RegisterError, ProtocolError)


def test_standard_requests_are_the_spec_vectors() -> None:
    assert encode(read_cb405_inputs_request()) == frame(REQUESTS["read CB405 inputs 0..13"])
    assert encode(read_pic_inputs_request()) == frame(REQUESTS["read PIC inputs 0..31"])
    assert encode(wheel_command_request(-0.2, 0.25, 7)) == frame(REQUESTS["command L=-200 R=250 seq=7"])
    assert encode(write_mode_request(Mode.AUTO)) == frame(REQUESTS["write MODE=AUTO"])
    with pytest.raises(RegisterError):
        write_mode_request(3)


def test_holding_helpers() -> None:
    request = read_holding_request(1, CB405_HOLDING)
    assert (request.start, request.count) == (0x100, 7)
    write = write_holding_request(2, PIC_HOLDING, "MAX_RANGE_MM", 4000)
    assert (write.address, write.register, write.value) == (2, 0x101, 4000)  # type: ignore[union-attr]
    with pytest.raises(RegisterError):
        write_holding_request(2, PIC_HOLDING, "MAX_RANGE_MM", 400)
