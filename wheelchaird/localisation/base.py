"""The interface every pose estimator offers the control cycle (the EKF, the particle filter).

The cycle calls, in this order each period: `predict` with the wheel step the
encoders measured, `update` with the sonar ranges (already carried to the
instant of the poll, see wheelchaird/sonar_age.py) and their ages, then reads
`pose`, `cov` and `suspect`. `reset` places the estimate where a person says
the chair stands, as wide as they are unsure. The rest of the daemon does not
know which estimator runs.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

Pose = tuple[float, float, float]
Confidence = Literal["sure", "unsure", "suspect"]

# An estimate is sure enough to place the map's walls by when its position SD is at most this (m).
SURE_SD_M = 0.15


@dataclass(frozen=True)
class Calibration:
    """Odometry scale factors (true over configured): left and right wheel radius, track; with SDs."""

    left: float = 1.0
    right: float = 1.0
    track: float = 1.0
    sd_left: float = 0.0
    sd_right: float = 0.0
    sd_track: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """The telemetry's `calib` field: the three scale factors."""
        return {"left": self.left, "right": self.right, "track": self.track}


class Estimator(ABC):
    """A pose estimate driven by the encoders and corrected by the sonars against the map."""

    method: str = ""

    @abstractmethod
    def reset(self, pose: Sequence[float], sd_xy_m: float | None = None, sd_theta_rad: float | None = None) -> None:
        """Start again at `pose`, this unsure (SDs; None: the configured initial uncertainty)."""

    @abstractmethod
    def predict(self, v_left_m_s: float, v_right_m_s: float, dt_s: float) -> None:
        """Carry the estimate over one wheel step (speeds as the encoders measured them)."""

    @abstractmethod
    def update(self, ranges_m: Sequence[float | None], ages_s: Sequence[float] | None = None) -> None:
        """Correct it with one sweep's ranges (sensor order, None: no echo) and their ages (s)."""

    @property
    @abstractmethod
    def pose(self) -> np.ndarray:
        """[x, y, theta], world frame."""

    @property
    @abstractmethod
    def cov(self) -> np.ndarray:
        """The 3x3 covariance of `pose`."""

    @property
    @abstractmethod
    def suspect(self) -> bool:
        """Whether the sonars have kept contradicting the map at the estimate lately."""

    @property
    def calibration(self) -> Calibration | None:
        """The estimated odometry calibration, for an estimator that estimates one."""
        return None

    def confidence(self) -> Confidence:
        """sure (small position SD, not suspect), unsure, or suspect."""
        if self.suspect:
            return "suspect"
        cov = self.cov
        if not (np.isfinite(cov).all() and np.isfinite(self.pose).all()):
            return "unsure"  # max(0.0, nan) is 0.0: a NaN must never read as a small SD
        small = math.sqrt(max(0.0, float(cov[0, 0] + cov[1, 1]))) <= SURE_SD_M
        return "sure" if small else "unsure"


def initial_cov(p0: Sequence[float], sd_xy_m: float | None, sd_theta_rad: float | None) -> np.ndarray:
    """A diagonal initial covariance: the configured P0, with the SDs a person gave in its place."""
    d = [float(v) for v in p0]
    if sd_xy_m is not None:
        d[0] = d[1] = float(sd_xy_m) ** 2
    if sd_theta_rad is not None:
        d[2] = float(sd_theta_rad) ** 2
    return np.diag(d)
