"""The EKF (wheelchaird.ekf, eq. 7-18) behind the calls the cycle makes, and a watch on its consistency.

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
from typing import Any

import numpy as np

from wheelchaird.chairconfig import ChairConfig
from wheelchaird.config import DaemonConfig
from wheelchaird.ekf import Ekf
from wheelchaird.mapfile import MapModel

Pose = tuple[float, float, float]

# The consistency watch: cycles looked back over, rows needed, and the gated share that is suspect.
WINDOW = 10
MIN_ROWS = 6
MAX_GATED = 0.6


class Localiser:
    """The EKF (wheelchaird.ekf, eq. 7-18) behind the three calls the cycle makes."""

    def __init__(self, config: DaemonConfig, chair: ChairConfig, building: MapModel) -> None:
        self.p0 = np.diag(config.ekf.p0)
        self.ekf = Ekf(config.ekf, chair, building)
        self._rows: deque[tuple[int, int]] = deque(maxlen=WINDOW)  # (associated, gated) per cycle

    def reset(self, pose: Pose) -> None:
        self.ekf.reset(pose, self.p0)
        self._rows.clear()

    def predict(self, v_left_m_s: float, v_right_m_s: float, dt_s: float) -> None:
        self.ekf.predict(v_left_m_s, v_right_m_s, dt_s)

    def update(self, ranges_m: list[float | None]) -> Any:
        report = self.ekf.update_ranges(ranges_m)
        gated = sum(1 for o in report.outcomes if o == "gate")
        self._rows.append((gated + sum(1 for o in report.outcomes if o == "used"), gated))
        return report

    @property
    def suspect(self) -> bool:
        """Whether the map has kept disagreeing with the sonars lately (see the module doc)."""
        rows = sum(a for a, _ in self._rows)
        return rows >= MIN_ROWS and sum(g for _, g in self._rows) > MAX_GATED * rows

    @property
    def pose(self) -> np.ndarray:
        return self.ekf.pose

    @property
    def cov(self) -> np.ndarray:
        return self.ekf.cov
