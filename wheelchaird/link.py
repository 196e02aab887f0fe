"""The daemon's serial link to one board: Modbus RTU transactions with timeouts, retries and counters.

A `BoardLink` opens its port by URL (`/dev/ttyUSB0`, `sim://cb405`, a pty
path) and does one transaction at a time: write the request, collect the reply
with the protocol's streaming decoder, check it answers this request. A reply
that does not come in `timeout_s` is retried up to `retries` times. The two
boards are polled concurrently without threads by `transact_all`: all
requests are written first, then each reply is collected, so the two lines
run in parallel in wire time. Errors form a small tree under `LinkError`; a
lost port (`LinkLost`) stays lost until `reopen()` succeeds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import serial

from firmware_protocol.errors import ProtocolError
from firmware_protocol.frames import (
    ExceptionResponse,
    ReadRequest,
    ResponseDecoder,
    WriteMultipleRequest,
    WriteSingleRequest,
    decode_response,
    encode,
)
from wheelchaird.clock import Clock

# Shortest frame a board can send: an exception response (address, function, code, CRC).
_MIN_REPLY_BYTES = 5


class LinkError(Exception):
    """Something went wrong talking to a board; `board` names which."""

    def __init__(self, board: str, message: str) -> None:
        self.board = board
        super().__init__(f"{board}: {message}")


class LinkTimeout(LinkError, TimeoutError):
    """The board did not answer in time (after every retry)."""


class LinkCorrupt(LinkError):
    """Only garbled or mismatched replies came back (after every retry)."""


class LinkLost(LinkError, ConnectionError):
    """The port is gone (unplugged, closed, cannot be opened); call `reopen()`."""


class BoardException(LinkError):
    """The board refused the request with a Modbus exception code (not retried)."""

    def __init__(self, board: str, function: int, code: int) -> None:
        self.function = function
        self.code = code
        super().__init__(board, f"Modbus exception 0x{code:02X} to function 0x{function:02X}")


class LinkHealth(StrEnum):
    OK = "ok"
    DEGRADED = "degraded"
    LOST = "lost"


@dataclass
class LinkCounters:
    """Per-board counts since the link was made (attempts, not transactions, unless said)."""

    requests: int = 0
    replies: int = 0
    timeouts: int = 0
    crc_errors: int = 0
    mismatches: int = 0
    exceptions: int = 0
    retries: int = 0
    lost: int = 0
    consecutive_failures: int = 0  # transactions in a row that ended in an error other than BoardException


def expected_reply_bytes(request: object) -> int:
    """Length of the normal reply to `request` on the wire."""
    if isinstance(request, ReadRequest):
        return 5 + 2 * request.count
    if isinstance(request, (WriteSingleRequest, WriteMultipleRequest)):
        return 8
    raise TypeError(f"not a request this link sends: {request!r}")


@dataclass
class _Attempt:
    request: Any
    raw: bytes
    deadline_s: float
    number: int  # 0 = first try


class BoardLink:
    """One board's port and its transactions."""

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 19200,
        parity: str = "E",
        clock: Clock,
        timeout_s: float = 0.1,
        retries: int = 2,
        name: str = "board",
        lost_after: int = 3,
        open_now: bool = True,
    ) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"link {name}: timeout_s must be > 0, got {timeout_s!r}")
        if retries < 0:
            raise ValueError(f"link {name}: retries must be >= 0, got {retries!r}")
        self.url = url
        self.baudrate = baudrate
        self.parity = parity
        self.clock = clock
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.name = name
        self.lost_after = int(lost_after)
        self.counters = LinkCounters()
        self._port: Any = None
        self._last_retried = False
        if open_now:
            self.open()

    # ----- the port
    def open(self) -> None:
        """Open the port; raises LinkLost if it cannot be opened."""
        if self._port is not None:
            return
        try:
            self._port = serial.serial_for_url(
                self.url,
                baudrate=self.baudrate,
                parity=self.parity,
                bytesize=serial.EIGHTBITS,
                stopbits=serial.STOPBITS_ONE,
                timeout=self.timeout_s,
                write_timeout=self.timeout_s,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            self._port = None
            raise LinkLost(self.name, f"cannot open {self.url}: {exc}") from exc

    def reopen(self) -> None:
        """Close whatever is left of the port and open it again (raises LinkLost if still gone)."""
        self.close()
        self.open()
        self.counters.consecutive_failures = 0

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def __enter__(self) -> BoardLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _lose(self, exc: BaseException) -> LinkLost:
        self.counters.lost += 1
        self.close()
        return LinkLost(self.name, f"port {self.url} lost: {exc}")

    # ----- health
    @property
    def health(self) -> LinkHealth:
        if self._port is None or self.counters.consecutive_failures >= self.lost_after:
            return LinkHealth.LOST
        if self.counters.consecutive_failures > 0 or self._last_retried:
            return LinkHealth.DEGRADED
        return LinkHealth.OK

    def summary(self) -> dict[str, object]:
        """Health and counters, for telemetry and the status command."""
        # The counters are flat ints: their __dict__ is what asdict() would build, at a tenth of its cost.
        return {"name": self.name, "url": self.url, "health": str(self.health), **vars(self.counters)}

    # ----- transactions
    def transact(self, request: object) -> Any:
        """One request, its reply (retrying timeouts and garbled replies); raises a LinkError."""
        result = transact_all([(self, request)])[0]
        if isinstance(result, LinkError):
            raise result
        return result

    def _begin(self, request: object, number: int) -> _Attempt:
        """Write one attempt of `request` (stale input dropped first)."""
        if self._port is None:
            raise LinkLost(self.name, f"port {self.url} is not open (reopen() it)")
        raw = encode(request)
        try:
            self._port.reset_input_buffer()
            self._port.write(raw)
        except (serial.SerialException, OSError) as exc:
            raise self._lose(exc) from exc
        self.counters.requests += 1
        if number > 0:
            self.counters.retries += 1
        return _Attempt(request, raw, self.clock.now() + self.timeout_s, number)

    def _collect(self, attempt: _Attempt) -> Any:
        """Read until the reply to `attempt` is decoded, or its deadline passes."""
        port = self._port
        if port is None:
            raise LinkLost(self.name, f"port {self.url} is not open (reopen() it)")
        decoder = ResponseDecoder()
        expected = expected_reply_bytes(attempt.request)
        received = 0
        crc_before = decoder.crc_errors
        try:
            while True:
                raw = decoder.next_frame_bytes()
                if raw is not None:
                    try:
                        frame = decode_response(raw, expect=attempt.request)
                    except ProtocolError:  # a stale reply, another board's, a nonsense exception code
                        self.counters.mismatches += 1
                        continue
                    self.counters.replies += 1
                    return frame
                if decoder.crc_errors != crc_before:
                    self.counters.crc_errors += decoder.crc_errors - crc_before
                    raise LinkCorrupt(self.name, "reply failed its CRC")
                remaining_s = attempt.deadline_s - self.clock.now()
                if remaining_s <= 0.0:
                    waiting = port.in_waiting
                    if waiting:
                        received += waiting
                        decoder.receive_data(port.read(waiting))
                        continue
                    self.counters.timeouts += 1
                    raise LinkTimeout(self.name, f"no reply within {self.timeout_s * 1000:.0f} ms")
                target = _MIN_REPLY_BYTES if received < _MIN_REPLY_BYTES else expected
                want = max(target - received, port.in_waiting, 1)
                port.timeout = remaining_s
                data = port.read(want)
                if data:
                    received += len(data)
                    decoder.receive_data(data)
        except LinkError:
            raise  # LinkTimeout is an OSError too (TimeoutError): not a lost port
        except (serial.SerialException, OSError) as exc:
            raise self._lose(exc) from exc


def transact_all(pairs: Sequence[tuple[BoardLink, object]]) -> list[Any]:
    """Send every request, then collect every reply: each entry is the response or the LinkError.

    Lines run in parallel: a poll of both boards takes about the longer of the
    two transactions, not their sum. A failed attempt is retried for that link
    alone (in a second round, again written together), up to its `retries`.
    A Modbus exception is a result (a BoardException), not retried.
    """
    links = [link for link, _ in pairs]
    if len(set(map(id, links))) != len(links):
        raise ValueError("transact_all: one request per link at a time")
    results: list[Any] = [None] * len(pairs)
    pending = list(range(len(pairs)))
    tries = [0] * len(pairs)
    number = 0
    while pending:
        started: list[tuple[int, _Attempt]] = []
        for i in pending:
            link, request = pairs[i]
            tries[i] = number + 1
            try:
                started.append((i, link._begin(request, number)))
            except LinkError as exc:
                results[i] = exc
        retry: list[int] = []
        for i, attempt in started:
            link = pairs[i][0]
            try:
                results[i] = link._collect(attempt)
            except (LinkTimeout, LinkCorrupt) as exc:
                if number < link.retries:
                    retry.append(i)
                else:
                    results[i] = exc
            except LinkError as exc:
                results[i] = exc
        pending = retry
        number += 1
    for i, (link, _) in enumerate(pairs):
        result = results[i]
        if isinstance(result, ExceptionResponse):
            link.counters.exceptions += 1
            result = results[i] = BoardException(link.name, int(result.function), int(result.code))
        link._last_retried = tries[i] > 1
        if isinstance(result, LinkError) and not isinstance(result, BoardException):
            link.counters.consecutive_failures += 1
        else:
            link.counters.consecutive_failures = 0
    return results
