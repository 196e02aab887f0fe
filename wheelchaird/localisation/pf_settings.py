"""The particle filter's own configuration ([localisation] in wheelchaird.toml): its sonar beam, likelihood, cloud and calibration prior.

These are what the filter assumes, not the emulator's physics: the filter
must hold when the real sonars' beam width, specular cut-off and noise are
30 % away from them (docs/navigation.md, the particle filter).
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, model_validator


class PfParams(BaseModel):
    """Tuning of the particle filter (wheelchaird/localisation/pf.py); the defaults are what the daemon ships."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    # The beam the filter assumes. None: the chair file's half-angle (the widest mount's).
    beam_half_angle_rad: FiniteFloat | None = Field(None, gt=0.0, lt=math.pi / 2)
    specular_rad: FiniteFloat = Field(0.5, gt=0.0, le=math.pi / 2)
    sigma_m: FiniteFloat = Field(0.10, gt=0.0, le=1.0)
    # The robust mixture: a hit near the map's range, a short echo (an unmapped thing),
    # an echo where the map has none, a reading lost where the map has a surface, random.
    z_hit: FiniteFloat = Field(0.75, ge=0.0, le=1.0)
    z_short: FiniteFloat = Field(0.15, ge=0.0, le=1.0)
    z_rand: FiniteFloat = Field(0.10, ge=0.0, le=1.0)
    lambda_short_per_m: FiniteFloat = Field(1.0, gt=0.0, le=20.0)
    p_lost: FiniteFloat = Field(0.15, gt=0.0, lt=1.0)
    p_unmapped: FiniteFloat = Field(0.10, gt=0.0, lt=1.0)
    # The six rangers' errors are not independent (one table cell, one heading): each
    # cycle's log-likelihood is multiplied by this (< 1 flattens it).
    likelihood_power: FiniteFloat = Field(0.35, gt=0.0, le=1.0)
    # The cloud: adaptive count between these (KLD-sampling), resampled below this share of ESS.
    min_particles: int = Field(300, ge=50, le=20000)
    max_particles: int = Field(2000, ge=50, le=20000)
    resample_ess: FiniteFloat = Field(0.5, gt=0.0, le=1.0)
    kld_error: FiniteFloat = Field(0.05, gt=0.0, lt=1.0)
    kld_bin_xy_m: FiniteFloat = Field(0.1, gt=0.0)
    kld_bin_theta_rad: FiniteFloat = Field(0.1, gt=0.0)
    # Odometry noise per step: this fraction of each wheel's travel (1 SD), plus an absolute floor.
    odometry_sd_rel: FiniteFloat = Field(0.02, ge=0.0, le=0.5)
    odometry_sd_abs_m: FiniteFloat = Field(0.002, ge=0.0, le=0.5)
    # Calibration: the prior spread of the wheel and track scale factors (1 SD), and their random walk
    # per square root of a metre travelled.
    wheel_scale_sd: FiniteFloat = Field(0.02, gt=0.0, le=0.2)
    track_scale_sd: FiniteFloat = Field(0.03, gt=0.0, le=0.2)
    scale_walk_sd: FiniteFloat = Field(0.002, ge=0.0, le=0.05)
    # Recovery (AMCL's w_slow / w_fast): averaging rates per cycle, the largest share of the cloud
    # redrawn a cycle, and the spread of the redrawn particles around the estimate.
    alpha_slow: FiniteFloat = Field(0.02, gt=0.0, lt=1.0)
    alpha_fast: FiniteFloat = Field(0.3, gt=0.0, lt=1.0)
    max_recovery_share: FiniteFloat = Field(0.05, ge=0.0, le=0.5)
    recovery_sd_xy_m: FiniteFloat = Field(0.5, gt=0.0, le=5.0)
    recovery_sd_theta_rad: FiniteFloat = Field(0.3, gt=0.0, le=math.pi)
    # The precomputed map: grid cell (m).
    table_cell_m: FiniteFloat = Field(0.05, ge=0.01, le=0.25)
    seed: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _counts(self) -> PfParams:
        if self.min_particles > self.max_particles:
            raise ValueError(f"min_particles ({self.min_particles}) must not exceed max_particles ({self.max_particles})")
        return self
