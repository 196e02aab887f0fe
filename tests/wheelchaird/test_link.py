"""The daemon's link over sim:// ports: transactions, retries, counters, health, every line fault, concurrency."""

from __future__ import annotations

import pytest

from firmware_protocol.frames import ReadResponse, WriteSingleRequest
from firmware_protocol.registers import read_cb405_inputs_request, read_pic_inputs_request
from sim_hw.line import ByteFilter, Corrupt, Delay, Drop, Silence, Unplug
from tests.sim_hw.emulated import running_emulator, url
from wheelchaird.clock import Clock, MonotonicClock
from wheelchaird.link import (
    BoardException,
    BoardLink,
    LinkCorrupt,
    LinkError,
    LinkHealth,
    LinkLost,
    LinkTimeout,
    transact_all,
)

READ_CB405 = read_cb405_inputs_request()
READ_PIC = read_pic_inputs_request()
CHAR_S = 11 / 19200


def make_link(emulator, name: str, board: str = "cb405", **kwargs) -> BoardLink:  # type: ignore[no-untyped-def]
    kwargs.setdefault("timeout_s", 0.1)
    kwargs.setdefault("retries", 2)
    return BoardLink(url(board, name), baudrate=19200, parity="E", clock=emulator.daemon_clock(), name=board, **kwargs)


def test_the_clocks_satisfy_the_protocol() -> None:
    clock = MonotonicClock()
    assert isinstance(clock, Clock)
    t0 = clock.now()
    clock.sleep_until(t0 + 0.001)
    assert clock.now() >= t0 + 0.001
    with running_emulator() as (emulator, _):
        emulated = emulator.daemon_clock()
        assert isinstance(emulated, Clock)
        emulated.sleep_until(2.5)
        assert emulated.now() == emulator.now() == 2.5


def test_a_clean_transaction_counts_one_request_and_one_reply() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name)
        reply = link.transact(READ_CB405)
        assert isinstance(reply, ReadResponse) and len(reply.values) == 14
        c = link.counters
        assert (c.requests, c.replies, c.timeouts, c.retries, c.crc_errors) == (1, 1, 0, 0, 0)
        assert link.health is LinkHealth.OK
        assert link.summary()["health"] == "ok"


def test_a_dropped_reply_is_retried_and_the_link_is_degraded() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name)
        emulator.line("cb405").add_fault(Drop("reply", count=1))
        reply = link.transact(READ_CB405)
        assert len(reply.values) == 14
        c = link.counters
        assert (c.requests, c.replies, c.timeouts, c.retries) == (2, 1, 1, 1)
        assert c.consecutive_failures == 0
        assert link.health is LinkHealth.DEGRADED
        # the first try waited its whole timeout, in virtual time
        assert emulator.now() == pytest.approx(0.1 + 8 * CHAR_S + 0.005 + 33 * CHAR_S)
        link.transact(READ_CB405)
        assert link.health is LinkHealth.OK


def test_a_dropped_request_is_retried_too() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name)
        emulator.line("cb405").add_fault(Drop("request", count=2))
        link.transact(READ_CB405)
        assert (link.counters.timeouts, link.counters.retries) == (2, 2)


def test_a_board_that_never_answers_times_out_after_every_retry() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name, retries=2, lost_after=2)
        emulator.line("cb405").add_fault(Silence())
        with pytest.raises(LinkTimeout) as caught:
            link.transact(READ_CB405)
        assert isinstance(caught.value, TimeoutError) and caught.value.board == "cb405"
        assert emulator.now() == pytest.approx(3 * 0.1)
        assert (link.counters.requests, link.counters.timeouts, link.counters.consecutive_failures) == (3, 3, 1)
        assert link.health is LinkHealth.DEGRADED
        with pytest.raises(LinkTimeout):
            link.transact(READ_CB405)
        assert link.health is LinkHealth.LOST


def test_garbled_replies_count_crc_errors() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name, retries=1)
        # one flipped bit in the last byte of the reply: a whole frame that fails its CRC
        emulator.line("cb405").add_fault(
            __import__("sim_hw.line", fromlist=["ByteFilter"]).ByteFilter(
                lambda direction, data, t: data[:-1] + bytes([data[-1] ^ 0x01]) if direction == "reply" else data
            )
        )
        t0 = emulator.now()
        with pytest.raises(LinkCorrupt):
            link.transact(READ_CB405)
        c = link.counters
        assert c.replies == 0 and c.timeouts == 0
        assert c.crc_errors == c.requests  # every try's reply failed its CRC
        # a garbled reply is whole: retried at once, so the budget of two timeouts holds more than two tries
        assert c.requests > 2 and c.retries == c.requests - 1
        assert emulator.now() - t0 <= link.budget_s


def test_a_garbled_reply_is_retried_at_once_not_after_the_timeout() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name, retries=1)
        hit = []

        def first_reply_garbled(direction: str, data: bytes, t: float) -> bytes:
            if direction != "reply" or hit:
                return data
            hit.append(t)
            return bytes([data[0] ^ 0xFF]) + data[1:]  # the address: the decoder cannot even frame it

        emulator.line("cb405").add_fault(ByteFilter(first_reply_garbled))
        reply = link.transact(READ_CB405)
        assert len(reply.values) == 14
        c = link.counters
        assert (c.requests, c.replies, c.crc_errors, c.timeouts) == (2, 1, 1, 0)
        # two whole exchanges and the t3.5 silence after the garbled one: no 0.1 s timeout waited
        exchange_s = 8 * CHAR_S + 0.005 + 33 * CHAR_S
        assert emulator.now() == pytest.approx(2 * exchange_s + link.silence_s)
        assert link.health is LinkHealth.DEGRADED


class _StoppedClock:
    """A clock whose time never moves (a broken lock-step wiring)."""

    def now(self) -> float:
        return 0.0

    def sleep_until(self, t: float) -> None:
        pass


def test_a_clock_that_does_not_advance_raises_instead_of_spinning() -> None:
    with running_emulator() as (emulator, name):
        link = BoardLink(url("cb405", name), clock=_StoppedClock(), timeout_s=0.1, retries=0, name="cb405")
        emulator.line("cb405").add_fault(Silence())
        with pytest.raises(LinkTimeout, match="time does not advance"):
            link.transact(READ_CB405)
        assert link.counters.requests == 1


def test_line_noise_is_survived_by_retries_and_is_the_same_every_run() -> None:
    def run() -> tuple[int, int, int, list[bool]]:
        with running_emulator() as (emulator, name):
            link = make_link(emulator, name, retries=3)
            emulator.line("cb405").add_fault(Corrupt(0.02, seed=11))
            outcomes = []
            for _ in range(40):
                try:
                    link.transact(READ_CB405)
                    outcomes.append(True)
                except LinkError:
                    outcomes.append(False)
            c = link.counters
            return c.retries, c.crc_errors + c.timeouts, c.replies, outcomes

    first = run()
    assert first == run()
    retries, errors, replies, outcomes = first
    assert retries > 0 and errors > 0
    assert sum(outcomes) >= 35


def test_a_delay_within_the_timeout_is_fine_and_beyond_it_times_out() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name, timeout_s=0.1, retries=0)
        delay = emulator.line("cb405").add_fault(Delay(0.03))
        link.transact(READ_CB405)
        delay.extra_s = 0.2
        with pytest.raises(LinkTimeout):
            link.transact(READ_CB405)
        delay.extra_s = 0.0
        # the late reply of the timed-out try must not be taken for the next one's
        emulator.advance_to(emulator.now() + 0.5)
        reply = link.transact(WriteSingleRequest(1, 0x103, 0))
        assert reply.register == 0x103


def test_unplug_raises_link_lost_and_reopen_works_once_plugged_back() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name)
        link.transact(READ_CB405)
        emulator.line("cb405").add_fault(Unplug(start_s=1.0, end_s=3.0))
        emulator.advance_to(1.5)
        with pytest.raises(LinkLost) as caught:
            link.transact(READ_CB405)
        assert isinstance(caught.value, ConnectionError)
        assert link.health is LinkHealth.LOST and not link.is_open
        with pytest.raises(LinkLost, match="not open"):
            link.transact(READ_CB405)
        with pytest.raises(LinkLost, match="cannot open"):
            link.reopen()
        emulator.advance_to(3.0)
        link.reopen()
        assert len(link.transact(READ_CB405).values) == 14
        assert link.health is LinkHealth.OK
        assert link.counters.lost == 1


def test_a_board_reset_mid_reply_costs_one_retry() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name)
        # reset the board while its reply is on the wire
        emulator.schedule.add(8 * CHAR_S + 0.005 + 10 * CHAR_S, "reset", lambda t: emulator.reset_board("cb405", t))
        reply = link.transact(READ_CB405)
        assert len(reply.values) == 14
        assert link.counters.retries == 1


def test_a_modbus_exception_is_raised_not_retried() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name)
        with pytest.raises(BoardException) as caught:
            link.transact(WriteSingleRequest(1, 0x103, 7))  # MODE 7 does not exist
        assert caught.value.code == 0x03 and caught.value.function == 0x06
        c = link.counters
        assert (c.requests, c.exceptions, c.retries, c.consecutive_failures) == (1, 1, 0, 0)
        assert link.health is LinkHealth.OK


def test_both_boards_are_polled_in_the_time_of_the_longer_transaction() -> None:
    with running_emulator() as (emulator, name):
        cb405, pic = make_link(emulator, name, "cb405"), make_link(emulator, name, "pic")
        t0 = emulator.now()
        cb405.transact(READ_CB405)
        t_cb405 = emulator.now() - t0
        t0 = emulator.now()
        pic.transact(READ_PIC)
        t_pic = emulator.now() - t0
        t0 = emulator.now()
        results = transact_all([(cb405, READ_CB405), (pic, READ_PIC)])
        t_both = emulator.now() - t0
        assert [len(r.values) for r in results] == [14, 32]
        assert t_both == pytest.approx(max(t_cb405, t_pic))
        assert t_both < 0.75 * (t_cb405 + t_pic)


def test_transact_all_retries_each_link_on_its_own() -> None:
    with running_emulator() as (emulator, name):
        cb405, pic = make_link(emulator, name, "cb405"), make_link(emulator, name, "pic")
        emulator.line("pic").add_fault(Drop("reply", count=1))
        emulator.line("cb405").add_fault(Silence())
        results = transact_all([(cb405, READ_CB405), (pic, READ_PIC)])
        assert isinstance(results[0], LinkTimeout)
        assert len(results[1].values) == 32
        assert (cb405.counters.requests, pic.counters.requests) == (3, 2)
        assert (cb405.counters.consecutive_failures, pic.counters.consecutive_failures) == (1, 0)


def test_transact_all_refuses_two_requests_on_one_link() -> None:
    with running_emulator() as (emulator, name):
        link = make_link(emulator, name)
        with pytest.raises(ValueError, match="one request per link"):
            transact_all([(link, READ_CB405), (link, READ_CB405)])


def test_a_link_that_cannot_open_says_which_url() -> None:
    with running_emulator() as (emulator, name):
        with pytest.raises(LinkLost, match="sim://cb405\\?emulator=nobody"):
            BoardLink("sim://cb405?emulator=nobody", clock=emulator.daemon_clock(), name="cb405")


@pytest.mark.skipif(not hasattr(__import__("os"), "openpty"), reason="needs ptys")
def test_parity_a_pty_refuses_is_a_one_line_link_error_naming_the_port_and_the_setting() -> None:
    import os
    import termios
    import tty

    master, slave = os.openpty()
    tty.setraw(slave, termios.TCSANOW)
    name = os.ttyname(slave)
    try:
        problems = []
        for _ in range(2):  # Linux takes PARENB on a pty's first open and refuses it (EINVAL) after:
            try:  # at the open, or when the first transaction changes the timeout (a tcsetattr)
                with BoardLink(name, parity="E", clock=MonotonicClock(), timeout_s=0.05, name="cb405") as link:
                    link.transact(read_pic_inputs_request())
            except LinkLost as exc:
                problems.append(str(exc))
            except LinkError:
                pass  # nobody answers on this pty: a timeout, the settings were taken
        assert len(problems) == 2, problems
        for problem in problems:
            assert name in problem and "parity E" in problem and "\n" not in problem, problem
    finally:
        os.close(master)
        os.close(slave)


class _VanishingPort:
    """A port whose every call fails the way a closed pty does in pyserial's posix port."""

    def __init__(self, error: BaseException) -> None:
        self.error = error
        self.closed = False
        self.timeout = 0.1
        self.in_waiting = 0

    def reset_input_buffer(self) -> None:
        raise self.error

    def write(self, data: bytes) -> int:
        raise self.error

    def read(self, n: int) -> bytes:
        raise self.error

    def close(self) -> None:
        self.closed = True
        raise self.error


@pytest.mark.parametrize(
    "error",
    [__import__("termios").error(5, "Input/output error"), OSError(5, "Input/output error"),
     __import__("serial").SerialException("device reports readiness to read but returned no data"),
     __import__("serial").PortNotOpenError()],
)
def test_every_way_a_port_vanishes_is_link_lost(error: BaseException) -> None:
    link = BoardLink("/dev/does-not-matter", clock=MonotonicClock(), name="pic", open_now=False)
    link._port = _VanishingPort(error)  # what serial_for_url returned before the adapter went
    with pytest.raises(LinkLost, match="pic: port /dev/does-not-matter lost"):
        link.transact(read_pic_inputs_request())
    assert not link.is_open and link.health == LinkHealth.LOST and link.counters.lost == 1
