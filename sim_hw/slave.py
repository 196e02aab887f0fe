"""The Modbus RTU slave side of an emulated board: raw frames in, raw replies out, and the register
dispatch (reads, all-or-nothing writes, exception codes) both boards share.

`ModbusSlave.on_frame` is what a line calls with each frame it has framed: silence on a bad CRC, on
another address and on address 0 (broadcast is not used); 0x01 for a function the boards lack;
otherwise the board's answer, encoded.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping

from firmware_protocol.crc import crc_ok
from firmware_protocol.errors import FrameError, ModbusException, RegisterError
from firmware_protocol.frames import (
    ExceptionCode,
    ExceptionResponse,
    FunctionCode,
    ReadRequest,
    ReadResponse,
    Request,
    Response,
    UnknownRequest,
    WriteMultipleRequest,
    WriteMultipleResponse,
    WriteSingleRequest,
    WriteSingleResponse,
    decode_request,
    encode,
)
from firmware_protocol.registers import RegisterMap


class RegisterBoard(ABC):
    """A board as a Modbus server: input and holding blocks, time passed in.

    Subclasses give the register words and apply validated writes; this class answers each request
    with a normal response or the exception the spec prescribes (0x02 undefined address, 0x03 count
    or value out of range, nothing written on a refused multiple write).
    """

    inputs_map: RegisterMap
    holding_map: RegisterMap

    @abstractmethod
    def advance(self, t: float) -> None:
        """Run the board's own behaviour up to time `t` (seconds)."""

    @abstractmethod
    def input_words(self, t: float) -> Mapping[int, int] | list[int]:
        """{address: raw u16} of every input register, as read now (or a list of them, address 0 first)."""

    @abstractmethod
    def holding_words(self) -> Mapping[int, int]:
        """{address: raw u16} of every holding register."""

    @abstractmethod
    def write_holding(self, values: dict[str, int], t: float) -> None:
        """Apply validated writes {name: value}, all or nothing: raise ModbusException / RegisterError
        before changing anything when the board refuses them."""

    def handle(self, request: Request, t: float) -> Response | None:
        """The board's answer to a decoded request addressed to it, at time `t`."""
        self.advance(t)
        address = request.address
        try:
            if isinstance(request, ReadRequest):
                start, count = request.start, request.count
                if request.function == FunctionCode.READ_INPUT:
                    block, words = self.inputs_map, self.input_words(t)
                else:
                    block, words = self.holding_map, self.holding_words()
                block.check_span(start, count)
                if isinstance(words, list):  # registers from 0, in address order
                    return ReadResponse(address, request.function, tuple(words[start : start + count]))
                return ReadResponse(address, request.function, tuple(map(words.__getitem__, range(start, start + count))))
            if isinstance(request, WriteSingleRequest):
                self.write_holding(self.holding_map.check_write(request.register, [request.value]), t)
                return WriteSingleResponse(address, request.register, request.value)
            if isinstance(request, WriteMultipleRequest):
                self.write_holding(self.holding_map.check_write(request.start, request.values), t)
                return WriteMultipleResponse(address, request.start, len(request.values))
            return ExceptionResponse(address, request.function, ExceptionCode.ILLEGAL_FUNCTION)
        except (RegisterError, ModbusException) as refusal:
            return ExceptionResponse(address, _function_of(request), refusal.code)


def _function_of(request: Request) -> int:
    if isinstance(request, (ReadRequest, UnknownRequest)):
        return request.function
    if isinstance(request, WriteSingleRequest):
        return FunctionCode.WRITE_SINGLE
    return FunctionCode.WRITE_MULTIPLE


class ModbusSlave:
    """One board behind its slave address: a whole frame in, the reply bytes (or silence) out."""

    def __init__(self, address: int, board: RegisterBoard) -> None:
        if not 1 <= address <= 247:
            raise ValueError(f"slave address must be 1..247, got {address!r}")
        self.address = address
        self.board = board
        self.requests = 0  # frames for this address with a good CRC
        self.crc_errors = 0  # frames dropped for a bad CRC
        self.ignored = 0  # good frames for another address (or broadcast)
        self.exceptions = 0  # exception responses sent
        # Requests decoded from the bytes that carried them (a master polls with the same bytes every
        # cycle; a decoded request is a frozen dataclass, so one object serves every time).
        self._decoded: dict[bytes, Request] = {}

    def on_frame(self, raw: bytes, t: float, *, crc_checked: bool = False) -> bytes | None:
        """The reply to one framed request heard at time `t`, or None for silence. `crc_checked`: the
        caller framed `raw` with a RequestDecoder, which hands out CRC-valid frames only."""
        if not crc_checked and not crc_ok(raw):
            self.crc_errors += 1
            return None
        if raw[0] != self.address:
            self.ignored += 1
            return None
        self.requests += 1
        try:
            key = raw if raw.__class__ is bytes else bytes(raw)
            request = self._decoded.get(key) or self._decode(key)
        except ModbusException as refusal:
            self.board.advance(t)
            self.exceptions += 1
            return encode(ExceptionResponse(self.address, refusal.function, refusal.code))
        except FrameError:
            return None
        if isinstance(request, UnknownRequest):
            self.board.advance(t)
            response: Response | None = ExceptionResponse(self.address, request.function, ExceptionCode.ILLEGAL_FUNCTION)
        else:
            response = self.board.handle(request, t)
        if response is None:
            return None
        if isinstance(response, ExceptionResponse):
            self.exceptions += 1
        return encode(response)

    def _decode(self, raw: bytes) -> Request:
        request = decode_request(raw, crc_checked=True)  # checked in on_frame or by the caller's decoder
        if len(self._decoded) >= 64:  # the few requests a master repeats; a stream of new ones starts over
            self._decoded.clear()
        self._decoded[raw] = request
        return request
