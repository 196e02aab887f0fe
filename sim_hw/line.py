"""One emulated RS232 line between the master (the daemon) and one board's Modbus slave.

Wire time: a byte the master writes at `t` starts when the transmitter is free
and arrives `bits_per_char / baud` later (11 bits for 8E1/8O1, 10 for 8N1).
The board frames requests with the protocol's streaming decoder and by 3.5
characters of silence (1.75 ms fixed above 19200 baud); it answers after its
turnaround, and its reply bytes arrive at the master one character time apart.
The line holds no clock: the emulator asks `next_event_time()` and calls
`advance(t)` in time order. Faults (`line.faults`) are pluggable objects that
drop, corrupt, delay, silence or unplug; a board reset empties the line.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from firmware_protocol.frames import RequestDecoder

INF = math.inf

# Bytes the master's transmitter and receiver can hold (a UART driver's buffers).
TX_LIMIT_BYTES = 4096
RX_LIMIT_BYTES = 4096


class FrameHandler(Protocol):
    """The board side of a line: a Modbus slave answering one framed request."""

    def on_frame(self, raw: bytes, t: float, *, crc_checked: bool = False) -> bytes | None: ...


@dataclass(frozen=True)
class LineSettings:
    """Character format and board timing of one line."""

    baudrate: int = 19200
    parity: str = "E"
    bytesize: int = 8
    stopbits: float = 1
    turnaround_s: float = 0.005

    def __post_init__(self) -> None:
        if not (isinstance(self.baudrate, int) and self.baudrate > 0):
            raise ValueError(f"line: baudrate must be a positive integer, got {self.baudrate!r}")
        if self.parity not in ("N", "E", "O", "M", "S"):
            raise ValueError(f"line: parity must be one of N, E, O, M, S, got {self.parity!r}")
        if not self.turnaround_s >= 0.0:
            raise ValueError(f"line: turnaround_s must be >= 0, got {self.turnaround_s!r}")

    @property
    def bits_per_char(self) -> float:
        """Start bit + data bits + parity bit (if any) + stop bits."""
        return 1 + self.bytesize + (0 if self.parity == "N" else 1) + self.stopbits

    @property
    def char_time_s(self) -> float:
        """Seconds one character takes on the wire."""
        return self.bits_per_char / self.baudrate

    @property
    def silence_s(self) -> float:
        """Inter-frame silence t3.5: 3.5 characters, 1.75 ms fixed above 19200 baud."""
        return 3.5 * self.char_time_s if self.baudrate <= 19200 else 1.75e-3


# --------------------------------------------------------------------- faults


class Fault:
    """A pluggable line fault, active from `start_s` until `end_s`; the base class does nothing.

    Subclasses override the hooks they need. Every hook gets the time at which
    it acts, so a fault can be a window of a scenario event.
    """

    def __init__(self, start_s: float = 0.0, end_s: float = INF) -> None:
        self.start_s = float(start_s)
        self.end_s = float(end_s)

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s

    def filter_request(self, data: bytes, t: float) -> bytes:
        """Bytes the master writes, as they go onto the wire."""
        return data

    def filter_reply(self, data: bytes, t: float) -> bytes:
        """Bytes the board sends, as they go onto the wire."""
        return data

    def drop_request(self, t: float) -> bool:
        """True: the board never hears this framed request."""
        return False

    def drop_reply(self, t: float) -> bool:
        """True: the board's reply never reaches the wire (the board did act on the request)."""
        return False

    def delay_s(self, t: float) -> float:
        """Extra seconds before the board starts its reply."""
        return 0.0

    def silent(self, t: float) -> bool:
        """True: the board's serial port is dead both ways (it keeps running, deaf and mute)."""
        return False

    def unplugged(self, t: float) -> bool:
        """True: the cable is out; the master's port raises, every byte in flight is lost."""
        return False


class Drop(Fault):
    """Drop framed requests and/or replies: the next `count` ones, or each with `probability`."""

    def __init__(
        self,
        direction: str = "reply",
        *,
        count: int | None = 1,
        probability: float | None = None,
        seed: int = 0,
        start_s: float = 0.0,
        end_s: float = INF,
    ) -> None:
        super().__init__(start_s, end_s)
        if direction not in ("request", "reply", "both"):
            raise ValueError(f"Drop: direction must be request, reply or both, got {direction!r}")
        if probability is not None and not 0.0 <= probability <= 1.0:
            raise ValueError(f"Drop: probability must be in 0..1, got {probability!r}")
        self.direction = direction
        self.remaining = None if probability is not None else count
        self.probability = probability
        self._rng = random.Random(seed)
        self.dropped = 0

    def _decide(self, t: float, direction: str) -> bool:
        if not self.active(t) or self.direction not in (direction, "both"):
            return False
        if self.probability is not None:
            hit = self._rng.random() < self.probability
        elif self.remaining is None:
            hit = True
        else:
            hit = self.remaining > 0
            if hit:
                self.remaining -= 1
        self.dropped += hit
        return hit

    def drop_request(self, t: float) -> bool:
        return self._decide(t, "request")

    def drop_reply(self, t: float) -> bool:
        return self._decide(t, "reply")


class Corrupt(Fault):
    """Line noise: each byte is hit with `byte_error_rate` and gets one random bit flipped (seeded)."""

    def __init__(
        self,
        byte_error_rate: float,
        *,
        seed: int = 0,
        direction: str = "both",
        start_s: float = 0.0,
        end_s: float = INF,
    ) -> None:
        super().__init__(start_s, end_s)
        if not 0.0 <= byte_error_rate <= 1.0:
            raise ValueError(f"Corrupt: byte_error_rate must be in 0..1, got {byte_error_rate!r}")
        if direction not in ("request", "reply", "both"):
            raise ValueError(f"Corrupt: direction must be request, reply or both, got {direction!r}")
        self.byte_error_rate = byte_error_rate
        self.direction = direction
        self._rng = random.Random(seed)
        self.corrupted_bytes = 0

    def _noise(self, data: bytes, t: float, direction: str) -> bytes:
        if not self.active(t) or self.direction not in (direction, "both") or self.byte_error_rate == 0.0:
            return data
        out = bytearray(data)
        for i in range(len(out)):
            if self._rng.random() < self.byte_error_rate:
                out[i] ^= 1 << self._rng.randrange(8)
                self.corrupted_bytes += 1
        return bytes(out)

    def filter_request(self, data: bytes, t: float) -> bytes:
        return self._noise(data, t, "request")

    def filter_reply(self, data: bytes, t: float) -> bytes:
        return self._noise(data, t, "reply")


class Delay(Fault):
    """The board answers `delay_s` later than its turnaround."""

    def __init__(self, delay_s: float, *, start_s: float = 0.0, end_s: float = INF) -> None:
        super().__init__(start_s, end_s)
        if not delay_s >= 0.0:
            raise ValueError(f"Delay: delay_s must be >= 0, got {delay_s!r}")
        self.extra_s = float(delay_s)

    def delay_s(self, t: float) -> float:
        return self.extra_s if self.active(t) else 0.0


class Silence(Fault):
    """The board stops answering (and hearing); its firmware keeps running, so its watchdog trips."""

    def silent(self, t: float) -> bool:
        return self.active(t)


class Unplug(Fault):
    """The cable is pulled: the master's port raises SerialException until reopened after `end_s`."""

    def unplugged(self, t: float) -> bool:
        return self.active(t)


class ByteFilter(Fault):
    """A plain function as a fault: `fn(direction, data, t) -> bytes`, direction "request" or "reply"."""

    def __init__(self, fn: Callable[[str, bytes, float], bytes], *, start_s: float = 0.0, end_s: float = INF) -> None:
        super().__init__(start_s, end_s)
        self.fn = fn

    def filter_request(self, data: bytes, t: float) -> bytes:
        return bytes(self.fn("request", data, t)) if self.active(t) else data

    def filter_reply(self, data: bytes, t: float) -> bytes:
        return bytes(self.fn("reply", data, t)) if self.active(t) else data


# ----------------------------------------------------------------------- line


@dataclass
class LineStats:
    """What happened on a line, for tests and telemetry."""

    request_bytes: int = 0
    reply_bytes: int = 0
    requests_framed: int = 0
    replies_sent: int = 0
    requests_dropped: int = 0
    replies_dropped: int = 0
    unanswered: int = 0
    lost_bytes: int = 0
    overruns: int = 0


class _InFlight:
    """Bytes on the wire in one direction, as the chunks they were sent in.

    A chunk is `[start_s, char_s, data, first]`: byte i of `data` arrives at
    `start_s + (i + 1) * char_s` (the same expression, so the same float, as
    if each byte were stored with its own arrival time); bytes before `first`
    have been delivered. Whole frames go in and come out at once, while every
    question (how many bytes, when the k-th arrives, which have arrived by t)
    is still answered byte-exactly.
    """

    __slots__ = ("chunks", "count")

    def __init__(self) -> None:
        self.chunks: deque[list] = deque()
        self.count = 0  # bytes still in flight

    def __len__(self) -> int:
        return self.count

    def push(self, start_s: float, char_s: float, data: bytes) -> None:
        if data:
            self.chunks.append([start_s, char_s, data, 0])
            self.count += len(data)

    def clear(self) -> None:
        self.chunks.clear()
        self.count = 0

    def first_arrival(self) -> float:
        if not self.chunks:
            return INF
        start_s, char_s, _, first = self.chunks[0]
        return start_s + (first + 1) * char_s

    def last_arrival(self) -> float:
        start_s, char_s, data, _ = self.chunks[-1]
        return start_s + len(data) * char_s

    def arrival(self, k: int) -> float:
        """When the k-th byte still in flight (0-based) arrives; INF if there are not that many."""
        if k >= self.count:
            return INF
        for start_s, char_s, data, first in self.chunks:
            left = len(data) - first
            if k < left:
                return start_s + (first + k + 1) * char_s
            k -= left
        return INF  # not reached

    @staticmethod
    def _arrived(chunk: list, t: float) -> int:
        """Index one past the last byte of `chunk` that has arrived by `t` (not before `first`)."""
        start_s, char_s, data, first = chunk
        n = len(data)
        if start_s + n * char_s <= t:
            return n
        end = min(n, max(first, int((t - start_s) / char_s)))
        while end < n and start_s + (end + 1) * char_s <= t:
            end += 1
        while end > first and start_s + end * char_s > t:
            end -= 1
        return end

    def take_chunk(self, t: float) -> tuple[bytes, float]:
        """The bytes of the first chunk that have arrived by `t` and the arrival of the last of them
        (b"" if none)."""
        chunk = self.chunks[0]
        start_s, char_s, data, first = chunk
        end = self._arrived(chunk, t)
        if end == first:
            return b"", -INF
        out = data[first:end] if first or end < len(data) else data
        self.count -= end - first
        if end == len(data):
            self.chunks.popleft()
        else:
            chunk[3] = end
        return out, start_s + end * char_s

    def take_one(self) -> tuple[float, int]:
        """(arrival, byte) of the next byte."""
        chunk = self.chunks[0]
        start_s, char_s, data, first = chunk
        self.count -= 1
        if first + 1 == len(data):
            self.chunks.popleft()
        else:
            chunk[3] = first + 1
        return start_s + (first + 1) * char_s, data[first]

    def take_until(self, t: float) -> bytes:
        """Every byte that has arrived by `t`, across chunks."""
        parts = []
        while self.chunks:
            part, _ = self.take_chunk(t)
            if not part:
                break
            parts.append(part)
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def drop_after(self, t: float) -> None:
        """Forget every byte that would arrive after `t`."""
        while self.chunks:
            chunk = self.chunks[-1]
            keep = self._arrived(chunk, t)
            self.count -= len(chunk[2]) - keep
            if keep <= chunk[3]:
                self.chunks.pop()
                continue
            chunk[2] = chunk[2][:keep]
            break

    def waiting_after(self, t: float) -> int:
        """How many bytes arrive after `t`."""
        total = 0
        for chunk in self.chunks:
            total += len(chunk[2]) - self._arrived(chunk, t)
        return total


class Line:
    """One RS232 line: master writes in, the board's framed replies out, all in wire time.

    Bytes travel as whole chunks (what one write or one reply put on the wire)
    with computed arrival times; `advance(t)` hands the board every byte that
    has arrived by `t` at once and the master likewise, stopping only where
    the line falls silent for 3.5 characters (a frame ends). While a fault is
    on the line, bytes are delivered one at a time, each judged at its own
    arrival time.
    """

    def __init__(
        self,
        slave: FrameHandler,
        settings: LineSettings | None = None,
        *,
        name: str = "line",
        on_board_reset: Callable[[float], None] | None = None,
        wire_log: list[tuple[float, str, str, bytes]] | None = None,
    ) -> None:
        self.slave = slave
        self.settings = settings or LineSettings()
        self.name = name
        self.on_board_reset = on_board_reset
        self.faults: list[Fault] = []
        self.stats = LineStats()
        # Every chunk put on the wire: (t_start, line name, "request" | "reply", bytes).
        self.wire_log = wire_log
        self._decoder = RequestDecoder()
        self._to_board = _InFlight()  # arriving at the board
        self._to_master = _InFlight()  # arriving at the master
        self._master_tx_free_s = 0.0
        self._board_tx_free_s = 0.0
        self._last_board_rx_s: float | None = None  # last byte heard since the last silence
        self._rx = bytearray()  # what the master can read now
        # next_board_event_time() as last worked out; None when what it depends on (the bytes on the way
        # to the board, the last one heard, the silence) has changed since
        self._board_event_s: float | None = None

    # ----- configuration and faults
    @property
    def settings(self) -> LineSettings:
        """The character format and board timing now."""
        return self._settings

    @settings.setter
    def settings(self, settings: LineSettings) -> None:
        self._settings = settings
        self._char_s = settings.char_time_s
        self._silence_s = settings.silence_s
        self._board_event_s = None

    def configure(self, **changes: object) -> None:
        """Change baud, parity, bytesize, stopbits or turnaround (as a port's settings would)."""
        fields = {**self.settings.__dict__, **changes}
        self.settings = LineSettings(**fields)  # type: ignore[arg-type]

    def add_fault(self, fault: Fault) -> Fault:
        self.faults.append(fault)
        return fault

    def remove_fault(self, fault: Fault) -> None:
        if fault in self.faults:
            self.faults.remove(fault)

    def unplugged(self, t: float) -> bool:
        return bool(self.faults) and any(f.unplugged(t) for f in self.faults)

    def unplugged_between(self, t0: float, t1: float) -> bool:
        """Whether the cable was out at any time in [t0, t1] (a port that slept through it is dead too)."""
        if not self.faults:
            return False
        return any(
            isinstance(f, Unplug) and f.start_s <= t1 and f.end_s > t0 for f in self.faults
        ) or self.unplugged(t1)

    @property
    def master_tx_free_s(self) -> float:
        """When the master's transmitter will have sent everything written so far."""
        return self._master_tx_free_s

    def _silent(self, t: float) -> bool:
        return bool(self.faults) and any(f.silent(t) for f in self.faults)

    # ----- the master's side
    def master_write(self, data: bytes, t: float) -> int:
        """The master writes `data` at `t`; returns how many bytes the transmitter took."""
        if self.unplugged(t):
            return 0
        room = TX_LIMIT_BYTES - len(self._to_board)
        if room <= 0:
            self.stats.overruns += len(data)
            return 0
        taken = bytes(data[:room])
        if not taken:
            return 0
        wire = taken
        for fault in self.faults:
            wire = fault.filter_request(wire, t)
        char_s = self._char_s
        start_s = max(t, self._master_tx_free_s)
        self._to_board.push(start_s, char_s, wire)
        self._board_event_s = None
        self._master_tx_free_s = start_s + len(wire) * char_s
        self.stats.request_bytes += len(wire)
        if self.wire_log is not None:
            self.wire_log.append((start_s, self.name, "request", wire))
        return len(taken)

    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def master_read(self, size: int) -> bytes:
        """Take up to `size` bytes that have arrived at the master."""
        if size >= len(self._rx):
            out = bytes(self._rx)
            self._rx.clear()
            return out
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def reset_input(self) -> None:
        """Discard what the master has received and not read (not what is still on the wire)."""
        self._rx.clear()

    def reset_output(self, t: float) -> None:
        """Abort what the master has written and the wire has not carried yet."""
        self._to_board.drop_after(t + self._char_s)
        self._board_event_s = None
        self._master_tx_free_s = self._to_board.last_arrival() if self._to_board.chunks else t

    def out_waiting(self, t: float) -> int:
        return self._to_board.waiting_after(t)

    # ----- time
    def _silence_deadline(self) -> float:
        if self._last_board_rx_s is None:
            return INF
        return self._last_board_rx_s + self._silence_s

    def next_event_time(self) -> float:
        """The next time something happens on this line (INF when idle)."""
        return min(self._silence_deadline(), self._to_board.first_arrival(), self._to_master.first_arrival())

    def next_board_event_time(self) -> float:
        """When the board next acts: the silence that ends the burst of bytes now on the wire (INF if none).

        Bytes arriving at either end change nothing outside the line, so the
        emulator need not stop for each of them; `advance` delivers them.
        """
        cached = self._board_event_s
        if cached is not None:
            return cached
        cached = self._board_event_s = self._next_board_event_time()
        return cached

    def _next_board_event_time(self) -> float:
        silence_s = self._silence_s
        last = self._last_board_rx_s
        for start_s, char_s, data, first in self._to_board.chunks:
            arrival = start_s + (first + 1) * char_s
            if last is not None and arrival - last >= silence_s:
                break
            if 2.0 * char_s < silence_s:  # no silence inside a chunk: jump to its last byte
                last = start_s + len(data) * char_s
                continue
            for i in range(first, len(data)):  # characters slower than the silence (reconfigured line)
                arrival = start_s + (i + 1) * char_s
                if last is not None and arrival - last >= silence_s:
                    return last + silence_s
                last = arrival
        return INF if last is None else last + silence_s

    def arrival_time_of(self, count: int) -> float:
        """When the master will have `count` more bytes than now, from what is on the wire (INF if not)."""
        if count <= 0:
            return -INF
        return self._to_master.arrival(count - 1)

    def advance(self, t: float) -> None:
        """Run the line's events up to and including `t`, in time order.

        The board's side (bytes heard, frames ended by silence, replies queued)
        runs first, then the master's: nothing the master receives changes the
        board, and a reply queued at `t` arrives after `t`.
        """
        to_board = self._to_board
        if to_board.count or self._last_board_rx_s is not None:
            bulk = not self.faults and 2.0 * self._char_s < self._silence_s
            while True:
                t_board = to_board.first_arrival()
                t_silence = self._silence_deadline()
                if t_board <= t and t_board <= t_silence:  # a byte arriving on the deadline is not silence
                    self._board_event_s = None
                    if bulk and 2.0 * to_board.chunks[0][1] < self._silence_s:
                        data, last_s = to_board.take_chunk(t)
                        self._decoder.receive_data(data)
                        self._last_board_rx_s = last_s
                    else:
                        self._byte_to_board()
                elif t_silence <= t:
                    self._board_event_s = None
                    self._end_of_frame(t_silence)
                else:
                    break
        to_master = self._to_master
        if to_master.count and to_master.first_arrival() <= t:
            if self.faults:
                while to_master.count and to_master.first_arrival() <= t:
                    self._byte_to_master()
            else:
                data = to_master.take_until(t)
                room = RX_LIMIT_BYTES - len(self._rx)
                if len(data) > room:
                    self.stats.overruns += len(data) - max(room, 0)
                    data = data[: max(room, 0)]
                self._rx += data

    def _byte_to_board(self) -> None:
        t, byte = self._to_board.take_one()
        if self.unplugged(t) or self._silent(t):
            self.stats.lost_bytes += 1
            return
        self._decoder.receive_data(bytes((byte,)))
        self._last_board_rx_s = t

    def _byte_to_master(self) -> None:
        t, byte = self._to_master.take_one()
        if self.unplugged(t):
            self.stats.lost_bytes += 1
            return
        if len(self._rx) >= RX_LIMIT_BYTES:
            self.stats.overruns += 1
            return
        self._rx.append(byte)

    def _end_of_frame(self, t: float) -> None:
        """3.5 characters of silence: the board takes the frames it heard and answers each."""
        frame_end_s = self._last_board_rx_s if self._last_board_rx_s is not None else t
        self._last_board_rx_s = None
        self._decoder.end_of_frame()
        faults = self.faults
        while (raw := self._decoder.next_frame_bytes()) is not None:
            self.stats.requests_framed += 1
            if faults and any(f.drop_request(t) for f in faults):
                self.stats.requests_dropped += 1
                continue
            if faults and self._silent(t):
                self.stats.unanswered += 1
                continue
            reply = self.slave.on_frame(raw, t, crc_checked=True)  # the decoder's frames are CRC-valid
            if reply is None:
                self.stats.unanswered += 1
                continue
            if faults and any(f.drop_reply(t) for f in faults):
                self.stats.replies_dropped += 1
                continue
            self._send_reply(reply, frame_end_s, t)

    def _send_reply(self, reply: bytes, frame_end_s: float, t: float) -> None:
        turnaround_s = max(self._settings.turnaround_s, self._silence_s)
        faults = self.faults
        delay_s = sum(f.delay_s(t) for f in faults) if faults else 0
        start_s = max(frame_end_s + turnaround_s + delay_s, self._board_tx_free_s, t)
        wire = bytes(reply)
        for fault in faults:
            wire = fault.filter_reply(wire, start_s)
        char_s = self._char_s
        self._to_master.push(start_s, char_s, wire)
        self._board_tx_free_s = start_s + len(wire) * char_s
        self.stats.replies_sent += 1
        self.stats.reply_bytes += len(wire)
        if self.wire_log is not None:
            self.wire_log.append((start_s, self.name, "reply", wire))

    # ----- whole-line events
    def drop_in_flight(self) -> None:
        """Lose every byte on the wire and half-heard frame (a cable pulled, a board reset)."""
        self.stats.lost_bytes += len(self._to_board) + len(self._to_master)
        self._to_board.clear()
        self._to_master.clear()
        self._decoder = RequestDecoder()
        self._last_board_rx_s = None
        self._board_event_s = None

    def reset_board(self, t: float) -> None:
        """The board resets: it forgets the frame it was hearing and the reply it was sending."""
        self._to_master.clear()
        self._board_tx_free_s = t
        self._decoder = RequestDecoder()
        self._last_board_rx_s = None
        self._board_event_s = None
        if self.on_board_reset is not None:
            self.on_board_reset(t)
