"""A watch on an estimator's consistency: an estimate the map keeps contradicting is suspect.

An EKF can be confidently wrong: after a wrong wall match the estimate sits
metres off with a small covariance (the soak: 1.9 m off, SD 0.18 m), and
everything that trusts the map at that pose (the walls the governor checks,
the echoes the map explains, the escape) trusts the wrong place. The sign of
it is that the map keeps disagreeing with the sonars: most rows the
association finds fail the chi-square gate. `suspect` is raised when, over
the last `WINDOW` cycles, at least `MIN_ROWS` rows were associated and more
than `MAX_GATED` of them were gated; the daemon then treats the estimate as
unsure. A person in front of a wall gates a row now and then; a lost
estimate gates nearly all of them.
"""

from __future__ import annotations

from collections import deque

# The consistency watch: cycles looked back over, rows needed, and the gated share that is suspect.
WINDOW = 10
MIN_ROWS = 6
MAX_GATED = 0.6


class GateWatch:
    """Counts, per cycle, the sonar rows matched to the map and those the gate refused."""

    def __init__(self) -> None:
        self._rows: deque[tuple[int, int]] = deque(maxlen=WINDOW)  # (associated, gated) per cycle

    def clear(self) -> None:
        self._rows.clear()

    def record(self, associated: int, gated: int) -> None:
        self._rows.append((associated, gated))

    @property
    def suspect(self) -> bool:
        """Whether the map has kept disagreeing with the sonars lately (see the module doc)."""
        rows = sum(a for a, _ in self._rows)
        return rows >= MIN_ROWS and sum(g for _, g in self._rows) > MAX_GATED * rows
