"""The fixed control period on an injected clock: deadlines t0 + k*T, no drift, no catch-up bursts.

`CycleTimer` hands out deadlines. Cycle k is due at t0 + k*T, computed from
t0 each time (never by adding T to the last wake-up, so rounding and late
wake-ups do not accumulate). When a cycle ends after one or more later
deadlines have already passed, those cycles are not run late one after the
other: they are counted as overruns and the next cycle waits for the next
deadline still in the future.

`wait_until(clock, deadline, wake)` sleeps on the clock until the deadline or
until `wake` is set (a `stop` request must act at once, not at the next
deadline); it reads time only through the Clock. Under lock-step emulation
sleeping is what advances the emulated world, so it sleeps in slices.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from wheelchaird.clock import Clock

# Longest single sleep while a wake-up may be pending: a stop request waits at
# most this long (real or emulated seconds) before the cycle thread sees it.
WAKE_SLICE_S = 0.05


@dataclass
class CycleStats:
    """Counts for the status reply and the logs."""

    cycles: int = 0
    overruns: int = 0  # cycles ending after the next deadline
    skipped: int = 0  # deadlines skipped because they had already passed
    worst_lateness_s: float = 0.0


class CycleTimer:
    """Deadlines t0 + k*T for k = 0, 1, 2, ...; `advance(now)` picks the next future one."""

    def __init__(self, t0: float, period_s: float) -> None:
        if not (math.isfinite(t0) and math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"need a finite t0 and a period > 0, got {t0}, {period_s}")
        self.t0 = float(t0)
        self.period_s = float(period_s)
        self.k = 0
        self.stats = CycleStats()

    def deadline(self, k: int | None = None) -> float:
        """When cycle k (default: the current one) is due."""
        return self.t0 + (self.k if k is None else k) * self.period_s

    def advance(self, now: float) -> tuple[int, int]:
        """The current cycle is done at `now`: move to the next cycle due after now.

        Returns (k of the next cycle, how many deadlines were skipped). A cycle
        that ends exactly on the next deadline is on time.
        """
        self.stats.cycles += 1
        following = self.k + 1
        skipped = 0
        if now > self.deadline(following):
            # the next k whose deadline is >= now
            following = max(following, math.ceil((now - self.t0) / self.period_s - 1e-9))
            if self.deadline(following) < now:
                following += 1
            skipped = following - (self.k + 1)
            self.stats.overruns += 1
            self.stats.skipped += skipped
            self.stats.worst_lateness_s = max(self.stats.worst_lateness_s, now - self.deadline(self.k + 1))
        self.k = following
        return following, skipped


def wait_until(clock: Clock, deadline: float, wake: threading.Event | None = None,
               slice_s: float = WAKE_SLICE_S) -> bool:
    """Sleep on `clock` until `deadline`, or until `wake` is set; True if woken early.

    Does not clear `wake`: the caller does that once it has handled the cause.
    """
    while True:
        if wake is not None and wake.is_set():
            return clock.now() < deadline
        now = clock.now()
        if now >= deadline:
            return False
        clock.sleep_until(deadline if wake is None else min(deadline, now + slice_s))
