"""Where the chair is: odometry, the paper's EKF, and the estimator the cycle runs (`make_estimator`).

`[localisation] method` chooses the estimator; every one offers
`base.Estimator`, so the rest of the daemon does not care which runs.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from pydantic import ConfigDict, Field, field_validator

from wheelchaird.localisation.base import Calibration, Confidence, Estimator
from wheelchaird.localisation.pf_settings import PfParams

if TYPE_CHECKING:
    from wheelchaird.chairconfig import ChairConfig
    from wheelchaird.config import DaemonConfig
    from wheelchaird.mapfile import MapModel

__all__ = ["Calibration", "Confidence", "Estimator", "LocalisationSettings", "make_estimator"]


class LocalisationSettings(PfParams):
    """The `[localisation]` table: which estimator runs, where it keeps its state, and the particle filter's tuning."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    method: Literal["ekf", "pf"] = Field("pf", description="ekf: the paper's EKF ([ekf] table); pf: the particle filter")
    # The learnt odometry calibration lives here (systemd StateDirectory=wheelchaird). None: not kept.
    state_dir: Path | None = Path("/var/lib/wheelchaird")
    # The particle filter's precomputed map tables. None: the state directory.
    cache_dir: Path | None = None
    # An unsure chair standing still turns on the spot, under the governor, to gather echoes.
    gather_turn: bool = True

    @field_validator("state_dir", "cache_dir", mode="before")
    @classmethod
    def _path(cls, value: object) -> object:
        if value is not None and not isinstance(value, (str, Path)):
            raise ValueError(f"must be a path (a string), not {type(value).__name__}")
        return value


def make_estimator(config: DaemonConfig, chair: ChairConfig, building: MapModel) -> Estimator:
    """The estimator `[localisation] method` names, built for this chair and map."""
    from wheelchaird.localisation.ekf_estimator import EkfEstimator

    settings = config.localisation
    method = settings.method
    if method == "ekf":
        return EkfEstimator(config.ekf, chair, building)
    if method == "pf":
        from wheelchaird.localisation.calibration import load_calibration
        from wheelchaird.localisation.pf import ParticleFilter

        p0 = config.ekf.p0  # one configured start uncertainty for either estimator
        return ParticleFilter(
            PfParams.model_validate(settings.model_dump(include=set(PfParams.model_fields))),
            chair, building, sd_xy_m=math.sqrt(max(p0[0], p0[1])), sd_theta_rad=math.sqrt(p0[2]),
            calibration=load_calibration(settings.state_dir),
            cache_dir=settings.cache_dir or settings.state_dir,
        )
    raise ValueError(f"localisation.method: unknown method {method!r}")
