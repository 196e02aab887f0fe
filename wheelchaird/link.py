"""The daemon's serial link to one board: Modbus RTU transactions with timeouts, retries and counters.

A `BoardLink` opens its port by URL (`/dev/ttyUSB0`, `sim://cb405`, a pty
path) and does one transaction at a time: write the request, collect the reply
with the protocol's streaming decoder, check it answers this request. A
transaction may take (retries + 1) x timeout_s: a try the board does not answer
costs timeout_s, a reply that came back whole but garbled (it failed its CRC)
is retried at once, so noise gets more tries in the same time (see
`transact_all`). A lock-step clock that does not advance raises instead of
hanging. The two
boards are polled concurrently without threads by `transact_all`: all
requests are written first, then each reply is collected, so the two lines
run in parallel in wire time. Errors form a small tree under `LinkError`; a
lost port (`LinkLost`) stays lost until `reopen()` succeeds.
"""

from __future__ import annotations

import errno
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import serial

try:  # POSIX: pyserial's posix port lets termios.error (not an OSError) through
    from termios import error as _TermiosError
except ImportError:  # pragma: no cover - not POSIX
    class _TermiosError(Exception):  # type: ignore[no-redef]
        pass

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
# Tries of one transaction at most, per retry allowed (garbled replies are retried at once, so a
# transaction's time budget may hold several tries per timeout; this bounds them anyway).
_TRIES_PER_RETRY = 4
# What a port that went away may raise: pyserial's SerialException (of any kind), an OSError
# (EIO from a closed pty, ENODEV from an unplugged adapter) or termios.error (tcflush, tcsetattr).
PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, _TermiosError)
# Empty reads in a row at one instant of the clock before a try gives up: a lock-step clock that
# does not move would otherwise spin here for ever (a real port's read blocks for its timeout).
_MAX_READS_AT_ONE_INSTANT = 1000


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


def _describe(exc: BaseException) -> str:
    """An OS-level error in words: termios.error and OSError carry (errno, text)."""
    args = getattr(exc, "args", ())
    if len(args) == 2 and isinstance(args[0], int) and isinstance(args[1], str):
        return f"{args[1]} (errno {args[0]})"
    return str(exc) or type(exc).__name__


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
        # 8 data bits, the parity bit if any, one start and one stop bit
        self.char_s = (10 + (parity != "N")) / float(baudrate)
        # Modbus inter-frame silence t3.5 (1.75 ms fixed above 19200 baud)
        self.silence_s = 3.5 * self.char_s if baudrate <= 19200 else 1.75e-3
        self._port: Any = None
        self._last_retried = False
        self._encoded: tuple[object, bytes] | None = None  # the last request encoded and its bytes
        self._decoder = ResponseDecoder()  # one for every attempt, reset at its start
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
        except _TermiosError as exc:  # the port exists but refuses the line settings
            self._port = None
            raise LinkLost(
                self.name,
                f"cannot set {self.url} to {self.baudrate} baud, parity {self.parity}, 8 data bits, 1 stop bit: "
                f"{_describe(exc)} (a pseudo-terminal takes no parity: parity = \"N\" for a pty)",
            ) from exc
        except (serial.SerialException, OSError, ValueError) as exc:
            self._port = None
            raise LinkLost(self.name, f"cannot open {self.url}: {_describe(exc)}") from exc

    def reopen(self) -> None:
        """Close whatever is left of the port and open it again (raises LinkLost if still gone).
        The failure count stays: an open port is not an answering board (a silent board's port
        opens fine), and the link is healthy again only after a transaction succeeds."""
        self.close()
        self.open()

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except PORT_ERRORS:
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
        hint = ""
        args = getattr(exc, "args", ())
        if isinstance(exc, _TermiosError) and args[:1] == (errno.EINVAL,) and self.parity != "N":
            # pyserial re-applies the line settings when a timeout changes: a pty refuses PARENB
            hint = f" (the port refuses parity {self.parity}: a pseudo-terminal takes no parity, parity = \"N\")"
        return LinkLost(self.name, f"port {self.url} lost: {_describe(exc)}{hint}")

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
    @property
    def budget_s(self) -> float:
        """The longest one transaction may take, every try included: (retries + 1) x timeout_s."""
        return (self.retries + 1) * self.timeout_s

    @property
    def max_tries(self) -> int:
        """Tries of one transaction at most: 1 with retries = 0, else 1 + 4 x retries."""
        return 1 + _TRIES_PER_RETRY * self.retries

    def exchange_s(self, request: object) -> float:
        """Wire time of `request` and its normal reply, end to end (without the board's turnaround)."""
        return (len(self._encode(request)) + expected_reply_bytes(request)) * self.char_s

    def _encode(self, request: object) -> bytes:
        """encode(request), kept for the last request object only (frames are frozen, and the one kept
        is held, so the same object has the same bytes): one transaction's tries and `exchange_s`
        encode once. A link that sends nothing but its poll cycle after cycle (the PIC's) encodes
        that constant once for good; the CB405's sends a command after each poll, so each cycle
        encodes its poll again."""
        last = self._encoded
        if last is not None and last[0] is request:
            return last[1]
        raw = encode(request)
        self._encoded = (request, raw)
        return raw

    def transact(self, request: object) -> Any:
        """One request, its reply (retrying timeouts and garbled replies); raises a LinkError."""
        result = transact_all([(self, request)])[0]
        if isinstance(result, LinkError):
            raise result
        return result

    def _begin(self, request: object, number: int, budget_end_s: float = math.inf) -> _Attempt:
        """Write one attempt of `request` (stale input dropped first); its deadline is at most `budget_end_s`."""
        if self._port is None:
            raise LinkLost(self.name, f"port {self.url} is not open (reopen() it)")
        raw = self._encode(request)
        try:
            self._port.reset_input_buffer()
            self._port.write(raw)
        except PORT_ERRORS as exc:
            raise self._lose(exc) from exc
        self.counters.requests += 1
        if number > 0:
            self.counters.retries += 1
        return _Attempt(request, raw, min(self.clock.now() + self.timeout_s, budget_end_s), number)

    def _collect(self, attempt: _Attempt) -> Any:
        """Read until the reply to `attempt` is decoded, it came whole but garbled, or its deadline passes."""
        port = self._port
        if port is None:
            raise LinkLost(self.name, f"port {self.url} is not open (reopen() it)")
        decoder = self._decoder
        decoder.reset()  # what an earlier attempt left is not this reply
        expected = expected_reply_bytes(attempt.request)
        received = 0  # bytes since the request that may still be its reply
        crc_before = decoder.crc_errors
        idle_reads = 0
        try:
            while True:
                raw = decoder.next_frame_bytes()
                if raw is not None:
                    try:
                        frame = decode_response(raw, expect=attempt.request, crc_checked=True)  # framed by the decoder
                    except ProtocolError:  # a stale reply, another board's, a nonsense exception code
                        self.counters.mismatches += 1
                        received = max(0, received - len(raw))
                        continue
                    self.counters.replies += 1
                    return frame
                now = self.clock.now()
                remaining_s = attempt.deadline_s - now
                # As many bytes as the reply has came and none of them framed: noise hit it. Once the
                # line falls silent (t3.5) the reply is over: retry at once, not after the timeout.
                whole = received >= expected
                if whole or remaining_s <= 0.0:
                    waiting = port.in_waiting
                    if waiting:
                        received += waiting
                        decoder.receive_data(port.read(waiting))
                        continue
                    if whole and remaining_s > 0.0:
                        port.timeout = min(self.silence_s, remaining_s)
                        data = port.read(1)
                        if data:
                            received += len(data)
                            decoder.receive_data(data)
                            continue
                    if whole or decoder.crc_errors != crc_before:
                        self.counters.crc_errors += max(1, decoder.crc_errors - crc_before)
                        raise LinkCorrupt(self.name, "reply failed its CRC")
                    self.counters.timeouts += 1
                    raise LinkTimeout(self.name, f"no reply within {self.timeout_s * 1000:.0f} ms")
                target = _MIN_REPLY_BYTES if received < _MIN_REPLY_BYTES else expected
                want = max(target - received, port.in_waiting, 1)
                port.timeout = remaining_s
                data = port.read(want)
                if data:
                    idle_reads = 0
                    received += len(data)
                    decoder.receive_data(data)
                elif self.clock.now() == now:
                    idle_reads += 1
                    if idle_reads >= _MAX_READS_AT_ONE_INSTANT:
                        self.counters.timeouts += 1
                        raise LinkTimeout(
                            self.name, f"{idle_reads} empty reads while the clock stood at t = {now!r} s: time does not advance"
                        )
        except LinkError:
            raise  # LinkTimeout is an OSError too (TimeoutError): not a lost port
        except PORT_ERRORS as exc:
            raise self._lose(exc) from exc


def transact_all(pairs: Sequence[tuple[BoardLink, object]]) -> list[Any]:
    """Send every request, then collect every reply: each entry is the response or the LinkError.

    Lines run in parallel: a poll of both boards takes about the longer of the
    two transactions, not their sum. A failed attempt is retried for that link
    alone (in a next round, again written together) while its transaction's
    time budget, (retries + 1) x timeout_s from now, can still carry one more
    whole exchange, and at most `max_tries` times: a board that does not answer
    gets retries + 1 tries, a garbled reply (retried at once) leaves time for
    more. A Modbus exception is a result (a BoardException), not retried.
    """
    links = [link for link, _ in pairs]
    if len(set(map(id, links))) != len(links):
        raise ValueError("transact_all: one request per link at a time")
    results: list[Any] = [None] * len(pairs)
    pending = list(range(len(pairs)))
    tries = [0] * len(pairs)
    budget_end_s = [link.clock.now() + link.budget_s for link in links]
    while pending:
        started: list[tuple[int, _Attempt]] = []
        for i in pending:
            link, request = pairs[i]
            try:
                started.append((i, link._begin(request, tries[i], budget_end_s[i])))
            except LinkError as exc:
                results[i] = exc
            tries[i] += 1
        retry: list[int] = []
        for i, attempt in started:
            link, request = pairs[i]
            try:
                results[i] = link._collect(attempt)
            except (LinkTimeout, LinkCorrupt) as exc:
                results[i] = exc
                left_s = budget_end_s[i] - link.clock.now()
                if tries[i] < link.max_tries and left_s >= link.exchange_s(request):
                    retry.append(i)
            except LinkError as exc:
                results[i] = exc
        pending = retry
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
