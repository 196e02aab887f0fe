"""The spec's test vectors (shared/spec/firmware-interface.md), as hex strings copied from it."""

from __future__ import annotations

REQUESTS = {
    "read CB405 inputs 0..13": "01 04 00 00 00 0E 71 CE",
    "read PIC inputs 0..31": "02 04 00 00 00 20 F1 E1",
    "command L=-200 R=250 seq=7": "01 10 01 00 00 03 06 FF 38 00 FA 00 07 36 45",
    "write MODE=AUTO": "01 06 01 03 00 01 B9 F6",
    "Modbus spec example": "11 03 00 6B 00 03 76 87",
}
RESPONSES = {
    "command response": "01 10 01 00 00 03 81 F4",
    "write MODE=AUTO echo": "01 06 01 03 00 01 B9 F6",
    "exception, bad address, 0x04": "01 84 02 C2 C1",
    "exception, bad value, 0x10": "01 90 03 0C 01",
}


def frame(hex_text: str) -> bytes:
    """Bytes of a vector."""
    return bytes.fromhex(hex_text)
