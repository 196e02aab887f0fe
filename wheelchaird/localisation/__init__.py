"""Where the chair is: odometry, the paper's EKF, and the estimator the cycle runs (`make_estimator`).

`[localisation] method` chooses the estimator; every one offers
`base.Estimator`, so the rest of the daemon does not care which runs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from pydantic import BaseModel, ConfigDict, Field

from wheelchaird.localisation.base import Calibration, Confidence, Estimator

if TYPE_CHECKING:
    from wheelchaird.chairconfig import ChairConfig
    from wheelchaird.config import DaemonConfig
    from wheelchaird.mapfile import MapModel

__all__ = ["Calibration", "Confidence", "Estimator", "LocalisationSettings", "make_estimator"]


class LocalisationSettings(BaseModel):
    """The `[localisation]` table: which estimator runs."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    method: Literal["ekf"] = Field("ekf", description="ekf: the paper's EKF ([ekf] table)")


def make_estimator(config: DaemonConfig, chair: ChairConfig, building: MapModel) -> Estimator:
    """The estimator `[localisation] method` names, built for this chair and map."""
    from wheelchaird.localisation.ekf_estimator import EkfEstimator

    method = config.localisation.method
    if method == "ekf":
        return EkfEstimator(config.ekf, chair, building)
    raise ValueError(f"localisation.method: unknown method {method!r}")
