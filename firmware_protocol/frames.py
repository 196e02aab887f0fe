"""Modbus RTU frames of the two boards: dataclasses, encode, decode, and streaming decoders for both directions.

A frame is `address | function | data | CRC (low byte first)`. The streaming decoders work like
Klipper's msgblock_check: a pure check of the buffer answers "need more bytes" (0), "a frame of n
bytes" (n > 0) or "discard n bytes" (-n), the length being inferred from the function code and byte
count, so resynchronisation after garbage or a bad CRC comes free (discard one byte, retry). Bytes in,
frames out (like h11): no I/O here.
"""

from __future__ import annotations

import functools
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import TypeAlias, Union

from firmware_protocol.crc import Buffer, crc16, with_crc
from firmware_protocol.errors import CrcError, FrameError, ModbusException

MAX_FRAME = 256  # the longest RTU frame (MODBUS over Serial Line V1.02, 2.5.1.1)
MAX_READ_COUNT = 125
MAX_WRITE_COUNT = 123
MAX_ADDRESS = 247  # 248..255 are reserved; 0 is broadcast


class FunctionCode(IntEnum):
    """The function codes both boards implement."""

    READ_HOLDING = 0x03
    READ_INPUT = 0x04
    WRITE_SINGLE = 0x06
    WRITE_MULTIPLE = 0x10


class ExceptionCode(IntEnum):
    """Modbus exception codes a board answers with."""

    ILLEGAL_FUNCTION = 0x01
    ILLEGAL_DATA_ADDRESS = 0x02
    ILLEGAL_DATA_VALUE = 0x03
    SERVER_DEVICE_FAILURE = 0x04


_READS = (FunctionCode.READ_HOLDING, FunctionCode.READ_INPUT)


@dataclass(frozen=True, slots=True)
class ReadRequest:
    """0x03 / 0x04: read `count` registers from `start`."""

    address: int
    function: int
    start: int
    count: int


@dataclass(frozen=True, slots=True)
class WriteSingleRequest:
    """0x06: write `value` (raw u16) to `register`."""

    address: int
    register: int
    value: int


@dataclass(frozen=True, slots=True)
class WriteMultipleRequest:
    """0x10: write raw u16 `values` to consecutive registers from `start`."""

    address: int
    start: int
    values: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class UnknownRequest:
    """A CRC-valid request with a function code the boards do not implement (answered with 0x01)."""

    address: int
    function: int
    data: bytes


@dataclass(frozen=True, slots=True)
class ReadResponse:
    """Normal response to 0x03 / 0x04: the raw u16 register values."""

    address: int
    function: int
    values: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class WriteSingleResponse:
    """Normal response to 0x06: the echo of the request."""

    address: int
    register: int
    value: int


@dataclass(frozen=True, slots=True)
class WriteMultipleResponse:
    """Normal response to 0x10: where and how many registers were written."""

    address: int
    start: int
    count: int


@dataclass(frozen=True, slots=True)
class ExceptionResponse:
    """Exception response: `function` is the request's function code (the wire carries function + 0x80)."""

    address: int
    function: int
    code: int


Request: TypeAlias = Union[ReadRequest, WriteSingleRequest, WriteMultipleRequest, UnknownRequest]
Response: TypeAlias = Union[ReadResponse, WriteSingleResponse, WriteMultipleResponse, ExceptionResponse]
Frame: TypeAlias = Union[Request, Response]


# ---------------------------------------------------------------------------------------------- encode


def _check_u8(name: str, value: int) -> None:
    if not isinstance(value, int) or not 0 <= value <= 0xFF:
        raise FrameError(f"{name} must be an integer 0..255, got {value!r}")


def _check_u16(name: str, value: int) -> None:
    if not isinstance(value, int) or not 0 <= value <= 0xFFFF:
        raise FrameError(f"{name} must be an integer 0..65535, got {value!r}")


def _check_values(values: tuple[int, ...], most: int) -> None:
    if not 1 <= len(values) <= most:
        raise FrameError(f"register count must be 1..{most}, got {len(values)}")
    # The common case in C: only plain ints (a bool or an int subclass takes the long way), all in range.
    if set(map(type, values)) == {int} and min(values) >= 0 and max(values) <= 0xFFFF:
        return
    for i, value in enumerate(values):
        _check_u16(f"values[{i}]", value)


@functools.cache
def _layout(head: str, words: int) -> struct.Struct:
    """The big-endian layout of the fields `head` (struct codes) then `words` u16 words, made once
    per pair (a few dozen at most: the register counts are bounded)."""
    return struct.Struct(f">{head}{words}H")


def _read_response_body(frame: ReadResponse) -> bytes:
    if frame.function not in _READS:
        raise FrameError(f"a read response uses function 0x03 or 0x04, got {frame.function!r}")
    _check_values(frame.values, MAX_READ_COUNT)
    n = len(frame.values)
    return _layout("BBB", n).pack(frame.address, frame.function, 2 * n, *frame.values)


def encode(frame: Frame) -> bytes:
    """The wire bytes of `frame`, CRC included. Raises FrameError for a frame the protocol cannot carry."""
    _check_u8("address", frame.address)
    if frame.__class__ is ReadResponse:  # a board's most frequent answer, tested first
        return with_crc(_read_response_body(frame))
    if isinstance(frame, ReadRequest):
        if frame.function not in _READS:
            raise FrameError(f"a read uses function 0x03 or 0x04, got {frame.function!r}")
        _check_u16("start", frame.start)
        if not isinstance(frame.count, int) or not 1 <= frame.count <= MAX_READ_COUNT:
            raise FrameError(f"read count must be 1..{MAX_READ_COUNT}, got {frame.count!r}")
        body = struct.pack(">BBHH", frame.address, frame.function, frame.start, frame.count)
    elif isinstance(frame, (WriteSingleRequest, WriteSingleResponse)):
        _check_u16("register", frame.register)
        _check_u16("value", frame.value)
        body = struct.pack(">BBHH", frame.address, FunctionCode.WRITE_SINGLE, frame.register, frame.value)
    elif isinstance(frame, WriteMultipleRequest):
        _check_u16("start", frame.start)
        _check_values(frame.values, MAX_WRITE_COUNT)
        n = len(frame.values)
        body = struct.pack(f">BBHHB{n}H", frame.address, FunctionCode.WRITE_MULTIPLE, frame.start, n, 2 * n, *frame.values)
    elif isinstance(frame, UnknownRequest):
        _check_u8("function", frame.function)
        body = bytes((frame.address, frame.function)) + bytes(frame.data)
        if len(body) + 2 > MAX_FRAME:
            raise FrameError(f"frame longer than {MAX_FRAME} bytes")
    elif isinstance(frame, ReadResponse):
        body = _read_response_body(frame)
    elif isinstance(frame, WriteMultipleResponse):
        _check_u16("start", frame.start)
        if not isinstance(frame.count, int) or not 1 <= frame.count <= MAX_WRITE_COUNT:
            raise FrameError(f"write count must be 1..{MAX_WRITE_COUNT}, got {frame.count!r}")
        body = struct.pack(">BBHH", frame.address, FunctionCode.WRITE_MULTIPLE, frame.start, frame.count)
    elif isinstance(frame, ExceptionResponse):
        if not isinstance(frame.function, int) or not 1 <= frame.function <= 0x7F:
            raise FrameError(f"exception function must be 1..127, got {frame.function!r}")
        _check_u8("code", frame.code)
        body = bytes((frame.address, frame.function | 0x80, frame.code))
    else:
        raise FrameError(f"not a frame: {frame!r}")
    return with_crc(body)


# ---------------------------------------------------------------------------------------------- decode


def _exception_code(code: int) -> int:
    try:
        return ExceptionCode(code)
    except ValueError:
        return code


# FunctionCode(f) by a dict lookup (an Enum call costs a microsecond on every frame)
_FUNCTION_CODES: dict[int, FunctionCode] = {int(f): f for f in FunctionCode}


def _function_code(function: int) -> int:
    return _FUNCTION_CODES.get(function, function)


def _checked(raw: Buffer, crc_checked: bool = False) -> bytes:
    frame = bytes(raw)
    if len(frame) < 4:
        raise FrameError(f"a frame has at least 4 bytes, got {len(frame)}")
    if len(frame) > MAX_FRAME:
        raise FrameError(f"a frame has at most {MAX_FRAME} bytes, got {len(frame)}")
    if not crc_checked and crc16(frame) != 0:
        raise CrcError(f"bad CRC in frame {frame.hex(' ')}")
    return frame


def decode_request(raw: Buffer, *, crc_checked: bool = False) -> Request:
    """Decode one whole request frame as a slave hears it.

    Raises CrcError (the slave stays silent), FrameError (not a frame), or ModbusException with the
    code the slave must answer (0x03 for a count out of range or a byte count that does not match).
    A CRC-valid frame with a function the boards do not implement decodes to UnknownRequest.
    `crc_checked`: the caller has already checked the CRC (a decoder's `next_frame_bytes()`, `crc_ok`).
    """
    frame = _checked(raw, crc_checked)
    address, function = frame[0], frame[1]
    data = frame[2:-2]

    def refuse(message: str) -> ModbusException:
        return ModbusException(ExceptionCode.ILLEGAL_DATA_VALUE, function, message, address=address)

    if function in _READS:
        if len(data) != 4:
            raise refuse(f"read request carries 4 data bytes, got {len(data)}")
        start, count = struct.unpack(">HH", data)
        if not 1 <= count <= MAX_READ_COUNT:
            raise refuse(f"read count must be 1..{MAX_READ_COUNT}, got {count}")
        return ReadRequest(address, _FUNCTION_CODES[function], start, count)
    if function == FunctionCode.WRITE_SINGLE:
        if len(data) != 4:
            raise refuse(f"write single carries 4 data bytes, got {len(data)}")
        register, value = struct.unpack(">HH", data)
        return WriteSingleRequest(address, register, value)
    if function == FunctionCode.WRITE_MULTIPLE:
        if len(data) < 5:
            raise refuse(f"write multiple carries at least 5 data bytes, got {len(data)}")
        start, count, bytecount = struct.unpack(">HHB", data[:5])
        if not 1 <= count <= MAX_WRITE_COUNT:
            raise refuse(f"write count must be 1..{MAX_WRITE_COUNT}, got {count}")
        if bytecount != 2 * count or len(data) != 5 + bytecount:
            raise refuse(f"byte count {bytecount} does not match count {count} and {len(data) - 5} value bytes")
        return WriteMultipleRequest(address, start, struct.unpack(f">{count}H", data[5:]))
    return UnknownRequest(address, function, data)


def decode_response(raw: Buffer, expect: Request | None = None, *, crc_checked: bool = False) -> Response:
    """Decode one whole response frame as the master hears it.

    With `expect` (the request it answers), a response from another address, to another function, of
    another length or echoing other registers raises FrameError. An exception response decodes to
    ExceptionResponse (the caller decides whether to raise ModbusException). `crc_checked`: as for
    decode_request.
    """
    frame = _checked(raw, crc_checked)
    address, function = frame[0], frame[1]
    data = frame[2:-2]
    response: Response
    if function & 0x80:
        if len(data) != 1:
            raise FrameError(f"exception response carries 1 data byte, got {len(data)}")
        response = ExceptionResponse(address, _function_code(function & 0x7F), _exception_code(data[0]))
    elif function in _READS:
        if len(data) < 1 or data[0] != len(data) - 1 or data[0] % 2 or not 2 <= data[0] <= 2 * MAX_READ_COUNT:
            raise FrameError(f"read response byte count does not match its {len(data) - 1} value bytes")
        response = ReadResponse(address, _FUNCTION_CODES[function], _layout("", data[0] // 2).unpack(data[1:]))
    elif function == FunctionCode.WRITE_SINGLE:
        if len(data) != 4:
            raise FrameError(f"write single response carries 4 data bytes, got {len(data)}")
        response = WriteSingleResponse(address, *struct.unpack(">HH", data))
    elif function == FunctionCode.WRITE_MULTIPLE:
        if len(data) != 4:
            raise FrameError(f"write multiple response carries 4 data bytes, got {len(data)}")
        response = WriteMultipleResponse(address, *struct.unpack(">HH", data))
    else:
        raise FrameError(f"unknown response function 0x{function:02X}")
    if expect is not None:
        _match(response, expect)
    return response


def _match(response: Response, request: Request) -> None:
    if response.address != request.address:
        raise FrameError(f"response from address {response.address}, expected {request.address}")
    function = _request_function(request)
    if isinstance(response, ExceptionResponse):
        if response.function != function:
            raise FrameError(f"exception to function 0x{response.function:02X}, expected 0x{function:02X}")
        return
    if isinstance(request, ReadRequest):
        ok = isinstance(response, ReadResponse) and response.function == request.function and len(response.values) == request.count
    elif isinstance(request, WriteSingleRequest):
        ok = isinstance(response, WriteSingleResponse) and (response.register, response.value) == (request.register, request.value)
    elif isinstance(request, WriteMultipleRequest):
        ok = isinstance(response, WriteMultipleResponse) and (response.start, response.count) == (request.start, len(request.values))
    else:
        ok = False
    if not ok:
        raise FrameError(f"{response!r} does not answer {request!r}")


def _request_function(request: Request) -> int:
    if isinstance(request, ReadRequest):
        return request.function
    if isinstance(request, WriteSingleRequest):
        return FunctionCode.WRITE_SINGLE
    if isinstance(request, WriteMultipleRequest):
        return FunctionCode.WRITE_MULTIPLE
    return request.function


# ---------------------------------------------------------------------------------------------- check

# Request lengths of the standard public function codes (MODBUS Application Protocol V1.1b3), so that a
# request for a function the boards do not implement is still framed by its length (and answered 0x01),
# and a garbage byte before a frame costs one discarded byte, not a wait for silence.
_FIXED_REQUEST_LENGTH = {
    0x01: 8, 0x02: 8, 0x03: 8, 0x04: 8, 0x05: 8, 0x06: 8,
    0x07: 4, 0x0B: 4, 0x0C: 4, 0x11: 4, 0x16: 10, 0x18: 6,
}
# Requests whose length is (offset of the byte count) + 1 + byte count + CRC.
_BYTECOUNT_REQUEST_OFFSET = {0x0F: 6, 0x10: 6, 0x14: 2, 0x15: 2, 0x17: 10}


def request_length(buf: Buffer) -> int:
    """Length of the request starting at buf[0], from its function code and byte count: 0 = cannot tell
    yet (need more bytes, or an unknown function code that only silence can frame), -1 = not the start
    of a request. Does not look at the CRC."""
    n = len(buf)
    if n == 0:
        return 0
    if buf[0] > MAX_ADDRESS:
        return -1
    if n < 2:
        return 0
    function = buf[1]
    if function == 0 or function & 0x80:
        return -1
    length = _FIXED_REQUEST_LENGTH.get(function)
    if length is not None:
        return length
    offset = _BYTECOUNT_REQUEST_OFFSET.get(function)
    if offset is None:
        return -1 if n >= MAX_FRAME else 0
    if n <= offset:
        return 0
    length = offset + 3 + buf[offset]
    return -1 if length > MAX_FRAME else length


def response_length(buf: Buffer) -> int:
    """Length of the response starting at buf[0]: 0x03/0x04 are 5 + byte count bytes, 0x06/0x10 are 8,
    exceptions 5; 0 = need more bytes, -1 = not the start of a response. Does not look at the CRC."""
    n = len(buf)
    if n == 0:
        return 0
    if buf[0] == 0 or buf[0] > MAX_ADDRESS:
        return -1
    if n < 2:
        return 0
    function = buf[1]
    if function == 0x03 or function == 0x04:
        if n < 3:
            return 0
        bytecount = buf[2]
        if bytecount == 0 or bytecount & 1 or bytecount > 2 * MAX_READ_COUNT:
            return -1
        return 5 + bytecount
    if function == 0x06 or function == 0x10:
        return 8
    if function & 0x80 and function != 0x80:
        return 5
    return -1


def _check(length_of: Callable[[Buffer], int], buf: Buffer) -> int:
    length = length_of(buf)
    if length <= 0 or len(buf) < length:
        return min(length, 0)
    return length if crc16(buf[:length]) == 0 else -1


def check_request(buf: Buffer) -> int:
    """Look at the start of a slave's receive buffer (Klipper's msgblock_check): 0 = need more bytes,
    n > 0 = a CRC-valid frame of n bytes, -n = discard n bytes (garbage or a bad CRC)."""
    return _check(request_length, buf)


def check_response(buf: Buffer) -> int:
    """Like check_request, for a master's receive buffer."""
    return _check(response_length, buf)


# ---------------------------------------------------------------------------------------------- streams


class _StreamDecoder:
    """Bytes in, whole frames out. The receive buffer never holds more than MAX_FRAME bytes, and at most
    `max_pending` framed-but-unread frames wait (the oldest is dropped and counted beyond that)."""

    _length_of: Callable[[Buffer], int]
    _silence_frames_unknown = False

    def __init__(self, max_pending: int = 64) -> None:
        self._buffer = bytearray()
        self._pending: deque[bytes] = deque()
        self._max_pending = max_pending
        self._in_sync = True
        self.frames = 0  # CRC-valid frames framed
        self.crc_errors = 0  # frames that failed their CRC where a frame was expected to start
        self.discarded_bytes = 0  # bytes thrown away while resynchronising or at silence
        self.dropped_frames = 0  # frames lost because nobody read them (pending queue full)

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame (at most MAX_FRAME)."""
        return len(self._buffer)

    @property
    def pending(self) -> int:
        """Frames framed and not yet read (at most max_pending)."""
        return len(self._pending)

    def receive_data(self, data: Buffer) -> None:
        """Feed bytes from the line, in any chunks."""
        if len(data) <= MAX_FRAME:
            self._buffer += data
            self._scan()
            return
        view = memoryview(data).cast("B")
        for i in range(0, len(view), MAX_FRAME):
            self._buffer += view[i : i + MAX_FRAME]
            self._scan()

    def end_of_frame(self) -> None:
        """The line has been silent 3.5 character times: judge whatever is buffered as one frame
        (a request with an unknown function code is framed this way), then drop it. Frames found
        inside a buffer that fails as a whole are still taken (resynchronisation)."""
        buf = self._buffer
        while buf:
            if self._silence_frames_unknown and len(buf) >= 4 and buf[0] <= MAX_ADDRESS and crc16(buf) == 0:
                self._push(bytes(buf))
                buf.clear()
                break
            if self._in_sync and len(buf) >= 4:
                self.crc_errors += 1
            self._discard(1)
            self._scan()
        self._in_sync = True

    def next_frame_bytes(self) -> bytes | None:
        """The raw bytes of the next whole, CRC-valid frame, or None when none is complete yet."""
        return self._pending.popleft() if self._pending else None

    def reset(self) -> None:
        """Forget everything buffered (a port reopened, a board reset); counters are kept."""
        self._buffer.clear()
        self._pending.clear()
        self._in_sync = True

    def _scan(self) -> None:
        buf = self._buffer
        length_of = type(self)._length_of
        while buf:
            length = length_of(buf)
            if length == 0 or len(buf) < length:
                break
            if length > 0 and crc16(buf[:length]) == 0:
                self._push(bytes(buf[:length]))
                del buf[:length]
                self._in_sync = True
                continue
            if length > 0 and self._in_sync:
                self.crc_errors += 1
            self._discard(1)

    def _discard(self, n: int) -> None:
        del self._buffer[:n]
        self.discarded_bytes += n
        self._in_sync = False

    def _push(self, frame: bytes) -> None:
        self.frames += 1
        if len(self._pending) >= self._max_pending:
            self._pending.popleft()
            self.dropped_frames += 1
        self._pending.append(frame)


class RequestDecoder(_StreamDecoder):
    """A slave's view of the line: frames requests (whatever their address) out of a byte stream."""

    _length_of = staticmethod(request_length)
    _silence_frames_unknown = True

    def next_frame(self) -> Request | None:
        """The next decoded request, or None. Raises ModbusException (frame consumed) for a request the
        slave must refuse: check its `.address` before answering."""
        raw = self.next_frame_bytes()
        return None if raw is None else decode_request(raw, crc_checked=True)


class ResponseDecoder(_StreamDecoder):
    """A master's view of the line: frames responses out of a byte stream."""

    _length_of = staticmethod(response_length)

    def next_frame(self, expect: Request | None = None) -> Response | None:
        """The next decoded response, or None. With `expect`, a response that does not answer it
        raises FrameError (frame consumed)."""
        raw = self.next_frame_bytes()
        return None if raw is None else decode_response(raw, expect, crc_checked=True)
