"""The particle filter's sonar likelihood: a robust mixture around the range the map predicts in the cone.

For an echo at z where the map predicts an echo at z* (the nearest echoing
surface in the beam, from `raytable`), the density is the usual beam-model
mixture (Thrun, Burgard & Fox, ch. 6; AMCL's beam model): a Gaussian hit
around z*, an exponential "short" reading in front of it (an unmapped person
or chair), and a uniform random reading. An echo where the map predicts
nothing (beyond the sensor's range, or every surface specular) can only be
short or random; a reading lost where the map predicts an echo has
probability `p_lost`, one lost where the map predicts none `1 - p_unmapped`.
No branch is ever zero, so no single wrong echo can kill the right particle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wheelchaird.localisation.pf_settings import PfParams

# Shortest range the model predicts (m): a transducer reads its ring-down distance closer in.
MIN_RANGE_M = 0.03
# An echo within this many sigmas of the map's range is one the map explains (the watch counts them).
EXPLAINED_SIGMAS = 3.0


@dataclass(frozen=True)
class BeamLikelihood:
    """Log-likelihoods of one sweep for many particles, and which echoes each particle's map explains."""

    log_p: np.ndarray  # (N,) sum over sensors
    explained: np.ndarray  # (N,) number of echoes within EXPLAINED_SIGMAS of the prediction
    echoes: int  # echoes in the sweep (readings that are not None)


class BeamModel:
    """The mixture of the module doc with the filter's own parameters."""

    def __init__(self, params: PfParams, max_range_m: np.ndarray) -> None:
        self.p = params
        self.max_range_m = np.asarray(max_range_m, dtype=float)  # (S,) per sensor
        self._norm = 1.0 / (params.sigma_m * math.sqrt(2.0 * math.pi))

    def evaluate(self, z: np.ndarray, expected: np.ndarray) -> BeamLikelihood:
        """z: (S,) readings, NaN = no echo; expected: (N, S) predicted ranges, inf = none."""
        p = self.p
        has = np.isfinite(z)
        zr = np.where(has, z, 0.0)[None, :]
        predicted = expected < self.max_range_m[None, :]
        # a sensor inside a wall (a particle in the furniture) predicts 0: keep the short term finite
        zs = np.maximum(np.where(predicted, expected, self.max_range_m[None, :]), MIN_RANGE_M)
        r_max = self.max_range_m[None, :]
        lam = p.lambda_short_per_m
        hit = p.z_hit * self._norm * np.exp(-0.5 * ((zr - zs) / p.sigma_m) ** 2)
        short = np.where(zr < zs, p.z_short * lam * np.exp(-lam * zr) / (1.0 - np.exp(-lam * zs)), 0.0)
        rand = p.z_rand / r_max
        with_echo = (1.0 - p.p_lost) * (hit + short + rand)
        no_surface = p.p_unmapped * (lam * np.exp(-lam * zr) / (1.0 - math.exp(-lam * float(r_max.max()))) * p.z_short
                                     + rand)
        echo_p = np.where(predicted, with_echo, no_surface)
        lost_p = np.where(predicted, p.p_lost, 1.0 - p.p_unmapped)
        prob = np.where(has[None, :], echo_p, lost_p)
        explained = (has[None, :] & predicted & (np.abs(zr - zs) <= EXPLAINED_SIGMAS * p.sigma_m)).sum(axis=1)
        return BeamLikelihood(np.log(prob).sum(axis=1), explained, int(has.sum()))
