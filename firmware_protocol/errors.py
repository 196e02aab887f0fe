"""The protocol's own error tree: everything firmware_protocol raises on bad input is a ProtocolError."""

from __future__ import annotations


class ProtocolError(Exception):
    """Base of every error raised by firmware_protocol on bad bytes, frames or register values."""


class CrcError(ProtocolError):
    """A frame whose CRC does not match its contents (a slave stays silent)."""


class FrameError(ProtocolError):
    """Bytes that do not form a frame of this protocol (too short, wrong length, unknown layout)."""


class ModbusException(ProtocolError):
    """A request the board must refuse with a Modbus exception code (or a refusal the master received).

    `code` is the ExceptionCode, `function` the request's function code (without 0x80),
    `address` the slave address of the frame when known.
    """

    def __init__(self, code: int, function: int, message: str = "", address: int | None = None) -> None:
        self.code = code
        self.function = function
        self.address = address
        text = f"Modbus exception 0x{int(code):02X} to function 0x{int(function):02X}"
        super().__init__(f"{text}: {message}" if message else text)


class RegisterError(ProtocolError, ValueError):
    """A register address outside the map (-> exception 0x02) or a value outside its range (-> 0x03)."""

    def __init__(self, message: str, code: int = 0x03) -> None:
        self.code = code
        super().__init__(message)
