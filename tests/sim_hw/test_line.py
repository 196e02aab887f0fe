"""The emulated RS232 line: wire time, framing by silence, turnaround, bounded buffers and each fault."""

from __future__ import annotations

import math

import pytest

from firmware_protocol.frames import (
    FunctionCode,
    ReadRequest,
    ReadResponse,
    WriteSingleRequest,
    decode_request,
    decode_response,
    encode,
)
from sim_hw.line import (
    RX_LIMIT_BYTES,
    ByteFilter,
    Corrupt,
    Delay,
    Drop,
    Fault,
    Line,
    LineSettings,
    Silence,
    Unplug,
)

READ = ReadRequest(1, FunctionCode.READ_INPUT, 0, 14)


class CountingSlave:
    """A tiny slave of the test's own: answers reads of address 1 with 0, 1, 2, ...; counts what it heard."""

    def __init__(self) -> None:
        self.heard: list[tuple[bytes, float]] = []
        self.resets: list[float] = []

    def on_frame(self, raw: bytes, t: float, *, crc_checked: bool = False) -> bytes | None:
        self.heard.append((raw, t))
        request = decode_request(raw)
        if request.address != 1:
            return None
        if isinstance(request, ReadRequest):
            return encode(ReadResponse(1, request.function, tuple(range(request.count))))
        return raw  # a write single is echoed


def run_until_idle(line: Line, limit_s: float = 10.0) -> float:
    """Run the line's events until nothing is left; return the time of the last one."""
    last = 0.0
    while (t := line.next_event_time()) < limit_s:
        line.advance(t)
        last = t
    return last


def make_line(**settings: object) -> tuple[Line, CountingSlave]:
    slave = CountingSlave()
    return Line(slave, LineSettings(**settings), on_board_reset=slave.resets.append), slave  # type: ignore[arg-type]


def test_char_time_follows_the_character_format() -> None:
    assert LineSettings(baudrate=19200, parity="E").bits_per_char == 11
    assert LineSettings(baudrate=19200, parity="O").bits_per_char == 11
    assert LineSettings(baudrate=19200, parity="N").bits_per_char == 10
    assert LineSettings(baudrate=9600, parity="N").char_time_s == pytest.approx(10 / 9600)
    assert LineSettings(baudrate=19200, parity="E").silence_s == pytest.approx(3.5 * 11 / 19200)
    assert LineSettings(baudrate=115200).silence_s == pytest.approx(1.75e-3)


def test_bad_settings_are_refused_with_the_field_named() -> None:
    with pytest.raises(ValueError, match="parity"):
        LineSettings(parity="X")
    with pytest.raises(ValueError, match="baudrate"):
        LineSettings(baudrate=0)


@pytest.mark.parametrize("parity", ["E", "N"])
def test_a_transaction_takes_its_wire_time(parity: str) -> None:
    line, slave = make_line(baudrate=19200, parity=parity, turnaround_s=0.005)
    char_s = line.settings.char_time_s
    request = encode(READ)
    line.master_write(request, 1.0)
    # The board hears the frame only after 3.5 characters of silence.
    line.advance(1.0 + len(request) * char_s)
    assert slave.heard == []
    last = run_until_idle(line)
    assert len(slave.heard) == 1
    raw, heard_at = slave.heard[0]
    assert raw == request
    assert heard_at == pytest.approx(1.0 + len(request) * char_s + line.settings.silence_s)
    reply = line.master_read(100)
    assert decode_response(reply, expect=READ).values == tuple(range(14))
    assert last == pytest.approx(1.0 + len(request) * char_s + 0.005 + len(reply) * char_s)


def test_reply_bytes_arrive_one_character_apart() -> None:
    line, _ = make_line(turnaround_s=0.005)
    char_s = line.settings.char_time_s
    line.master_write(encode(READ), 0.0)
    first_byte_s = 8 * char_s + 0.005 + char_s
    line.advance(first_byte_s + 0.4 * char_s)
    assert line.in_waiting == 1
    line.advance(first_byte_s + 9.5 * char_s)
    assert line.in_waiting == 10


def test_turnaround_is_never_shorter_than_the_silence() -> None:
    line, slave = make_line(turnaround_s=0.0)
    line.master_write(encode(READ), 0.0)
    last = run_until_idle(line)
    char_s = line.settings.char_time_s
    assert last == pytest.approx(8 * char_s + line.settings.silence_s + 33 * char_s)


def test_a_pause_shorter_than_three_and_a_half_characters_keeps_one_frame() -> None:
    line, slave = make_line()
    char_s = line.settings.char_time_s
    request = encode(READ)
    line.master_write(request[:3], 0.0)
    line.advance(3 * char_s)
    line.master_write(request[3:], 3 * char_s + 2.0 * char_s)
    run_until_idle(line)
    assert [raw for raw, _ in slave.heard] == [request]


def test_a_pause_longer_than_the_silence_splits_the_frame_and_the_board_stays_silent() -> None:
    line, slave = make_line()
    char_s = line.settings.char_time_s
    request = encode(READ)
    line.master_write(request[:3], 0.0)
    line.advance(3 * char_s + 4.0 * char_s)
    line.master_write(request[3:], 3 * char_s + 4.0 * char_s)
    run_until_idle(line)
    assert slave.heard == []
    assert line.in_waiting == 0


def test_writes_queue_behind_each_other_on_the_transmitter() -> None:
    line, slave = make_line()
    char_s = line.settings.char_time_s
    line.master_write(encode(READ), 0.0)
    line.master_write(encode(READ), 0.0)  # back to back: one burst of two frames, both answered
    run_until_idle(line)
    assert len(slave.heard) == 2
    assert slave.heard[0][1] == pytest.approx(16 * char_s + line.settings.silence_s)
    assert line.in_waiting == 2 * 33


def test_another_address_gets_no_answer() -> None:
    line, slave = make_line()
    line.master_write(encode(ReadRequest(7, FunctionCode.READ_INPUT, 0, 1)), 0.0)
    run_until_idle(line)
    assert len(slave.heard) == 1
    assert line.in_waiting == 0
    assert line.stats.unanswered == 1


def test_drop_reply_loses_the_answer_but_the_board_heard_it() -> None:
    line, slave = make_line()
    drop = line.add_fault(Drop("reply", count=1))
    line.master_write(encode(READ), 0.0)
    run_until_idle(line)
    assert len(slave.heard) == 1 and line.in_waiting == 0
    line.master_write(encode(READ), 1.0)
    run_until_idle(line)
    assert line.in_waiting == 33
    assert drop.dropped == 1 and line.stats.replies_dropped == 1


def test_drop_request_means_the_board_never_hears_it() -> None:
    line, slave = make_line()
    line.add_fault(Drop("request", count=None))
    line.master_write(encode(READ), 0.0)
    run_until_idle(line)
    assert slave.heard == [] and line.in_waiting == 0
    assert line.stats.requests_dropped == 1


def test_corrupt_flips_bits_at_the_rate_and_is_seeded() -> None:
    def corrupted_reply(seed: int) -> bytes:
        line, _ = make_line()
        line.add_fault(Corrupt(0.2, seed=seed, direction="reply"))
        line.master_write(encode(READ), 0.0)
        run_until_idle(line)
        return line.master_read(100)

    clean_line, _ = make_line()
    clean_line.master_write(encode(READ), 0.0)
    run_until_idle(clean_line)
    clean = clean_line.master_read(100)
    first, again, other = corrupted_reply(3), corrupted_reply(3), corrupted_reply(4)
    assert first == again
    assert first != clean and other != first
    assert len(first) == len(clean)
    # each hit flips exactly one bit
    flipped_bits = sum(bin(a ^ b).count("1") for a, b in zip(first, clean))
    assert flipped_bits == sum(1 for a, b in zip(first, clean) if a != b)


def test_corrupt_requests_at_rate_one_leave_the_board_silent() -> None:
    line, slave = make_line()
    line.add_fault(Corrupt(1.0, direction="request"))
    line.master_write(encode(READ), 0.0)
    run_until_idle(line)
    assert slave.heard == [] and line.in_waiting == 0


def test_delay_postpones_the_reply() -> None:
    line, _ = make_line(turnaround_s=0.005)
    line.add_fault(Delay(0.030))
    line.master_write(encode(READ), 0.0)
    last = run_until_idle(line)
    char_s = line.settings.char_time_s
    assert last == pytest.approx(8 * char_s + 0.035 + 33 * char_s)


def test_silence_is_a_window_after_which_the_board_answers_again() -> None:
    line, slave = make_line()
    line.add_fault(Silence(start_s=0.0, end_s=0.5))
    line.master_write(encode(READ), 0.1)
    run_until_idle(line)
    assert line.in_waiting == 0 and slave.heard == []
    line.master_write(encode(READ), 0.6)
    run_until_idle(line)
    assert line.in_waiting == 33


def test_unplug_loses_bytes_in_flight_both_ways() -> None:
    line, slave = make_line()
    char_s = line.settings.char_time_s
    line.master_write(encode(READ), 0.0)
    # pulled while the reply is on the wire, back in 1 s
    pulled_s = 8 * char_s + 0.005 + 10.5 * char_s
    line.add_fault(Unplug(start_s=pulled_s, end_s=pulled_s + 1.0))
    run_until_idle(line)
    assert line.unplugged(pulled_s + 0.5) and not line.unplugged(pulled_s + 1.0)
    assert line.in_waiting == 10
    assert line.stats.lost_bytes == 33 - 10
    assert line.master_write(encode(READ), pulled_s + 0.1) == 0


def test_board_reset_forgets_the_reply_it_was_sending() -> None:
    line, slave = make_line()
    char_s = line.settings.char_time_s
    line.master_write(encode(READ), 0.0)
    mid_reply_s = 8 * char_s + 0.005 + 5.5 * char_s
    line.advance(mid_reply_s)
    line.reset_board(mid_reply_s)
    run_until_idle(line)
    assert line.in_waiting == 5
    assert slave.resets == [mid_reply_s]


def test_a_plain_function_is_a_fault_too() -> None:
    line, slave = make_line()
    seen: list[tuple[str, bytes]] = []

    def spy(direction: str, data: bytes, t: float) -> bytes:
        seen.append((direction, data))
        return data

    line.add_fault(ByteFilter(spy))
    line.master_write(encode(READ), 0.0)
    run_until_idle(line)
    assert [d for d, _ in seen] == ["request", "reply"]
    assert seen[0][1] == encode(READ)


def test_the_base_fault_changes_nothing() -> None:
    line, _ = make_line()
    line.add_fault(Fault())
    line.master_write(encode(WriteSingleRequest(1, 0x103, 1)), 0.0)
    run_until_idle(line)
    assert line.master_read(100) == encode(WriteSingleRequest(1, 0x103, 1))


def test_the_master_receive_buffer_is_bounded() -> None:
    line, _ = make_line()
    big = ReadRequest(1, FunctionCode.READ_INPUT, 0, 125)  # 255-byte replies
    t = 0.0
    for _ in range(RX_LIMIT_BYTES // 255 + 2):
        line.master_write(encode(big), t)
        t = run_until_idle(line) + 0.01
    assert line.in_waiting == RX_LIMIT_BYTES
    assert line.stats.overruns > 0
    assert math.isinf(line.next_event_time())


def test_bytes_delivered_in_one_advance_or_byte_by_byte_are_the_same_line() -> None:
    lines = []
    for _ in range(2):
        slave = CountingSlave()
        log: list[tuple[float, str, str, bytes]] = []
        line = Line(slave, LineSettings(), wire_log=log)
        line.master_write(encode(READ), 0.0)
        line.master_write(encode(READ), 0.001)  # queued behind the first: one burst, two frames
        lines.append((line, slave, log))
    (coarse, coarse_slave, _), (fine, fine_slave, fine_log) = lines
    coarse.advance(1.0)
    char_s = fine.settings.char_time_s
    t = 0.0
    while t < 0.1:  # a quarter character at a time
        t += char_s / 4
        fine.advance(t)
        # the master has exactly the reply bytes whose arrival time has passed
        arrived = sum(
            sum(1 for i in range(len(data)) if start + (i + 1) * char_s <= t)
            for start, _, direction, data in fine_log if direction == "reply"
        )
        assert fine.in_waiting == arrived
    assert len(coarse_slave.heard) == 2
    assert coarse_slave.heard == fine_slave.heard
    assert coarse.master_read(1000) == fine.master_read(1000)
    assert coarse.stats == fine.stats


def test_characters_slower_than_the_silence_are_heard_as_fragments() -> None:
    line, slave = make_line(baudrate=1200)  # 9.2 ms a character
    line.master_write(encode(READ), 0.0)
    line.configure(baudrate=38400)  # the silence is now 1.75 ms: every gap between the slow bytes ends a frame
    run_until_idle(line)
    assert slave.heard == [] and line.stats.replies_sent == 0
