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
    """The mixture of the module doc with the filter's own parameters.

    `evaluate` runs once a sweep over every particle: it is written as few array
    operations as the mixture allows, each in place where it can be (the cloud
    is a few hundred particles, so numpy's cost per call, not per element,
    dominates), with the same arithmetic, term by term, as the formulas above.
    """

    def __init__(self, params: PfParams, max_range_m: np.ndarray) -> None:
        self.p = params
        self.max_range_m = np.asarray(max_range_m, dtype=float)  # (S,) per sensor
        self._norm = 1.0 / (params.sigma_m * math.sqrt(2.0 * math.pi))
        self._r_max = self.max_range_m[:, None]  # a column: a row of `expected` is a sensor
        lam = params.lambda_short_per_m
        self._no_surface_den = 1.0 - math.exp(-lam * float(self.max_range_m.max(initial=0.0)))

    def evaluate(self, z: np.ndarray, expected: np.ndarray) -> BeamLikelihood:
        """z: (S,) readings, NaN = no echo; expected: (S, N) predicted ranges, a row a sensor, inf = none."""
        p = self.p
        lam = p.lambda_short_per_m
        r_max = self._r_max
        z = np.asarray(z, dtype=float)[:, None]
        has = np.isfinite(z)
        zr = np.where(has, z, 0.0)
        predicted = expected < r_max
        # where nothing is predicted the range is the sensor's cap; a sensor inside a wall (a particle
        # in the furniture) predicts 0: keep the short term finite. fmin: a NaN prediction is no echo.
        zs = np.fmin(expected, r_max)
        np.maximum(zs, MIN_RANGE_M, out=zs)
        diff = zr - zs
        hit = diff / p.sigma_m
        np.square(hit, out=hit)
        hit *= -0.5
        np.exp(hit, out=hit)
        hit *= p.z_hit * self._norm
        short = np.multiply(zs, -lam)
        np.exp(short, out=short)
        np.subtract(1.0, short, out=short)
        np.divide(p.z_short * lam * np.exp(-lam * zr), short, out=short)
        hit += np.where(zr < zs, short, 0.0)
        rand = p.z_rand / r_max
        hit += rand
        hit *= 1.0 - p.p_lost  # the echo's density where the map predicts a surface
        no_surface = p.p_unmapped * (lam * np.exp(-lam * zr) / self._no_surface_den * p.z_short + rand)
        # an echo: its density; no echo: lost where a surface is predicted, else heard nothing rightly
        prob = np.where(predicted, np.where(has, hit, p.p_lost), np.where(has, no_surface, 1.0 - p.p_unmapped))
        near = np.abs(diff, out=diff) <= np.where(has, EXPLAINED_SIGMAS * p.sigma_m, -1.0)
        near &= predicted
        # summed sensor by sensor in their order (row after row), as a sum along a particle's row would be
        return BeamLikelihood(np.log(prob, out=prob).sum(axis=0), near.sum(axis=0), int(has.sum()))
