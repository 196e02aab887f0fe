"""The EKF (wheelchaird.ekf, eq. 7-18) behind the three calls the cycle makes: reset, predict, update."""

from __future__ import annotations

from typing import Any

import numpy as np

from wheelchaird.chairconfig import ChairConfig
from wheelchaird.config import DaemonConfig
from wheelchaird.ekf import Ekf
from wheelchaird.mapfile import MapModel

Pose = tuple[float, float, float]


class Localiser:
    """The EKF (wheelchaird.ekf, eq. 7-18) behind the three calls the cycle makes."""

    def __init__(self, config: DaemonConfig, chair: ChairConfig, building: MapModel) -> None:
        self.p0 = np.diag(config.ekf.p0)
        self.ekf = Ekf(config.ekf, chair, building)

    def reset(self, pose: Pose) -> None:
        self.ekf.reset(pose, self.p0)

    def predict(self, v_left_m_s: float, v_right_m_s: float, dt_s: float) -> None:
        self.ekf.predict(v_left_m_s, v_right_m_s, dt_s)

    def update(self, ranges_m: list[float | None]) -> Any:
        return self.ekf.update_ranges(ranges_m)

    @property
    def pose(self) -> np.ndarray:
        return self.ekf.pose

    @property
    def cov(self) -> np.ndarray:
        return self.ekf.cov
