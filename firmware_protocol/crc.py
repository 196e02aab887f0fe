"""CRC-16/MODBUS (poly 0xA001 reflected, init 0xFFFF, no final XOR), table-driven, sent low byte first."""

from __future__ import annotations

from typing import TypeAlias

Buffer: TypeAlias = bytes | bytearray | memoryview


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _make_table()


def crc16(data: Buffer) -> int:
    """CRC-16/MODBUS of `data`. Over a whole frame (CRC included, low byte first) it is 0."""
    crc = 0xFFFF
    table = _TABLE
    if isinstance(data, memoryview):
        data = data.cast("B")
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc


def with_crc(body: Buffer) -> bytes:
    """`body` followed by its CRC, low byte first, as it goes on the wire."""
    crc = crc16(body)
    return bytes(body) + bytes((crc & 0xFF, crc >> 8))


def crc_ok(frame: Buffer) -> bool:
    """True when `frame` (at least address, function and CRC) ends in a correct CRC."""
    view = memoryview(frame).cast("B")
    return len(view) >= 4 and crc16(view) == 0
