"""The daemon's time: a Clock protocol everything receives, and the real monotonic clock.

This is the only wheelchaird module that reads `time.*`. Under `--emulate` the
daemon gets a clock backed by the emulator instead, so sleeping to the next
deadline is what moves the emulated world forward.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """Seconds on a monotonic time line, and a way to wait for a point on it."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """The real chair's clock: `time.monotonic()` seconds since this clock was made."""

    def __init__(self) -> None:
        self._origin_s = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._origin_s

    def sleep_until(self, t: float) -> None:
        while True:
            remaining_s = t - self.now()
            if remaining_s <= 0.0:
                return
            time.sleep(remaining_s)
