"""The fixed period: deadlines without drift, overruns counted, no catch-up bursts, wake-ups."""

from __future__ import annotations

import threading

import pytest
from hypothesis import given
from hypothesis import strategies as st

from wheelchaird.cycle import CycleTimer, wait_until


class VirtualClock:
    """A clock whose time moves only when slept on (what the emulator's clock does)."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t
        self.sleeps: list[float] = []
        self.on_sleep = None

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.sleeps.append(t)
        self.t = max(self.t, t)
        if self.on_sleep is not None:
            self.on_sleep(self.t)


def test_deadlines_are_t0_plus_k_periods_without_drift() -> None:
    timer = CycleTimer(t0=10.0, period_s=0.1)
    deadlines = []
    now = 10.0
    for _ in range(1000):
        deadlines.append(timer.deadline())
        now = timer.deadline() + 0.03  # each cycle takes 30 ms
        timer.advance(now)
    assert deadlines[-1] == pytest.approx(10.0 + 999 * 0.1, abs=1e-9)
    assert timer.stats.overruns == 0 and timer.stats.skipped == 0


def test_late_cycle_skips_to_the_next_future_deadline() -> None:
    timer = CycleTimer(t0=0.0, period_s=1.0)
    timer.advance(0.2)  # cycle 0 done on time
    assert timer.k == 1
    k, skipped = timer.advance(3.5)  # cycle 1 ran until 3.5 s: deadlines 2 and 3 passed
    assert (k, skipped) == (4, 2)
    assert timer.deadline() == 4.0
    assert timer.stats.overruns == 1 and timer.stats.skipped == 2
    assert timer.stats.worst_lateness_s == pytest.approx(1.5)


def test_cycle_ending_exactly_on_the_next_deadline_is_on_time() -> None:
    timer = CycleTimer(t0=0.0, period_s=1.0)
    assert timer.advance(1.0) == (1, 0)
    assert timer.stats.overruns == 0


@given(st.lists(st.floats(0.0, 5.0), min_size=1, max_size=50))
def test_never_a_deadline_in_the_past_and_never_backwards(durations: list[float]) -> None:
    timer = CycleTimer(t0=0.0, period_s=1.0)
    now = 0.0
    last_k = 0
    for duration in durations:
        now = max(now, timer.deadline()) + duration
        k, _ = timer.advance(now)
        assert k > last_k
        assert timer.deadline() >= now - 1e-9
        # the next deadline is the first one not yet passed: no burst of catch-up cycles
        assert timer.deadline(k - 1) < now or k == last_k + 1
        last_k = k


def test_wait_until_sleeps_to_the_deadline() -> None:
    clock = VirtualClock(0.0)
    assert wait_until(clock, 1.0) is False
    assert clock.now() == 1.0
    assert clock.sleeps == [1.0]


def test_wait_until_wakes_early_on_the_event() -> None:
    clock = VirtualClock(0.0)
    wake = threading.Event()

    def press_stop_at_0_3(t: float) -> None:
        if t >= 0.3:
            wake.set()

    clock.on_sleep = press_stop_at_0_3
    assert wait_until(clock, 1.0, wake, slice_s=0.05) is True
    assert clock.now() == pytest.approx(0.3)
    assert max(clock.sleeps) < 1.0
    assert wake.is_set()  # left for the caller to clear


def test_wait_until_with_event_already_set_returns_at_once() -> None:
    clock = VirtualClock(5.0)
    wake = threading.Event()
    wake.set()
    assert wait_until(clock, 6.0, wake) is True
    assert clock.sleeps == []


def test_invalid_timer() -> None:
    with pytest.raises(ValueError):
        CycleTimer(0.0, 0.0)
