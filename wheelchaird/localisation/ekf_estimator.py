"""The paper's EKF (eq. 7-18) behind the estimator interface, with the gate watch on its consistency."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wheelchaird.chairconfig import ChairConfig
from wheelchaird.localisation.base import Estimator, initial_cov
from wheelchaird.localisation.ekf import Ekf, EkfParams, UpdateReport
from wheelchaird.localisation.watch import GateWatch
from wheelchaird.mapfile import MapModel


class EkfEstimator(Estimator):
    """`Ekf` with `suspect` from the share of sonar rows its gate refuses (watch.GateWatch)."""

    method = "ekf"

    def __init__(self, params: EkfParams, chair: ChairConfig, building: MapModel) -> None:
        self.params = params
        self.ekf = Ekf(params, chair, building)
        self.watch = GateWatch()
        self.last_report: UpdateReport | None = None

    def reset(self, pose: Sequence[float], sd_xy_m: float | None = None, sd_theta_rad: float | None = None) -> None:
        self.ekf.reset(pose, initial_cov(self.params.p0, sd_xy_m, sd_theta_rad))
        self.watch.clear()
        self.last_report = None

    def predict(self, v_left_m_s: float, v_right_m_s: float, dt_s: float) -> None:
        self.ekf.predict(v_left_m_s, v_right_m_s, dt_s)

    def update(self, ranges_m: Sequence[float | None], ages_s: Sequence[float] | None = None) -> None:
        # the ranges are already carried to the present (sonar_age.to_present): ages unused
        report = self.ekf.update_ranges(list(ranges_m))
        gated = sum(1 for o in report.outcomes if o == "gate")
        self.watch.record(gated + sum(1 for o in report.outcomes if o == "used"), gated)
        self.last_report = report

    @property
    def pose(self) -> np.ndarray:
        return self.ekf.pose

    @property
    def cov(self) -> np.ndarray:
        return self.ekf.cov

    @property
    def suspect(self) -> bool:
        return self.watch.suspect
