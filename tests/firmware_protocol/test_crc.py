"""CRC-16/MODBUS against the spec's check value and a bit-by-bit reference."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from firmware_protocol.crc import crc16, crc_ok, with_crc
from tests.firmware_protocol.vectors import REQUESTS, RESPONSES, frame


def _bitwise_crc(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def test_check_value() -> None:
    assert crc16(b"123456789") == 0x4B37


def test_every_vector_carries_a_correct_crc_low_byte_first() -> None:
    for text in [*REQUESTS.values(), *RESPONSES.values()]:
        raw = frame(text)
        assert crc_ok(raw), text
        assert with_crc(raw[:-2]) == raw, text
        crc = crc16(raw[:-2])
        assert raw[-2:] == bytes((crc & 0xFF, crc >> 8))


def test_a_flipped_bit_fails() -> None:
    raw = bytearray(frame(REQUESTS["read CB405 inputs 0..13"]))
    raw[3] ^= 0x10
    assert not crc_ok(raw)


def test_too_short_is_not_ok() -> None:
    assert not crc_ok(b"\xff\xff")
    assert not crc_ok(b"")


@given(st.binary(max_size=300))
def test_table_matches_bitwise_reference(data: bytes) -> None:
    assert crc16(data) == _bitwise_crc(data)
    assert crc16(with_crc(data)) == 0
