"""The emulator's time: lock-step virtual seconds, or the same paced by the wall clock.

`LockstepClock` is virtual time from 0 that only the emulator moves forward;
nothing in lock-step mode reads the wall clock, so a run is a pure function of
its inputs. `RealtimeClock` keeps the same virtual time but lets the emulator
wait until the wall clock has reached a target first. This module is the only
place in sim_hw that reads the wall clock.
"""

from __future__ import annotations

import time

_INF = float("inf")


class ClockError(ValueError):
    """Time asked to run backwards, or a non-finite time."""


class LockstepClock:
    """Virtual seconds from `start_s`; `advance_to` moves it forward, nothing else does."""

    realtime = False

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = float(start_s)

    def now(self) -> float:
        """The emulator's current time, seconds."""
        return self._now_s

    def advance_to(self, t_s: float) -> None:
        """Set the time to `t_s` (not earlier than now)."""
        if not self._now_s <= t_s < _INF:  # one test for the usual case; NaN fails it too
            if not t_s == t_s or t_s in (_INF, -_INF):
                raise ClockError(f"clock: time must be finite, got {t_s!r}")
            raise ClockError(f"clock: cannot go back from {self._now_s!r} s to {t_s!r} s")
        self._now_s = float(t_s)

    def wait_until(self, t_s: float) -> None:
        """Lock-step: there is nothing to wait for; virtual time jumps."""

    def wall_now(self) -> float:
        """Lock-step has no wall clock: the present is the virtual now."""
        return self._now_s


class RealtimeClock(LockstepClock):
    """Virtual time paced by the wall clock: `wait_until(t)` sleeps until t seconds have really passed."""

    realtime = True

    def __init__(self, start_s: float = 0.0) -> None:
        super().__init__(start_s)
        self._wall_origin_s = time.monotonic() - float(start_s)

    def wall_now(self) -> float:
        """Seconds of wall time since the clock started (plus its start offset)."""
        return time.monotonic() - self._wall_origin_s

    def wait_until(self, t_s: float) -> None:
        """Sleep until the wall clock has reached `t_s` (returns at once if it has)."""
        while True:
            remaining_s = t_s - self.wall_now()
            if remaining_s <= 0.0:
                return
            time.sleep(remaining_s)
