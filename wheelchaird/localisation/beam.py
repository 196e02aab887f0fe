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
        self._rand = params.z_rand / self._r_max  # (S, 1): the random reading's density, per sensor
        # A sensor that heard nothing scores each particle one of two constants, whatever the range it
        # predicts: their logs once here (np.log, as on the whole array).
        self._log_lost, self._log_quiet = np.log(np.array([params.p_lost, 1.0 - params.p_unmapped]))

    def evaluate(self, z: np.ndarray, expected: np.ndarray) -> BeamLikelihood:
        """z: (S,) readings, NaN = no echo; expected: (S, N) predicted ranges, a row a sensor, inf = none."""
        p = self.p
        lam = p.lambda_short_per_m
        z = np.asarray(z, dtype=float)
        has = np.isfinite(z)
        rows = np.flatnonzero(has)  # the sensors that heard an echo
        predicted = expected < self._r_max
        # no echo: lost where a surface is predicted, else heard nothing rightly (a constant each)
        log_prob = np.where(predicted, self._log_lost, self._log_quiet)
        if len(rows) == 0:
            return BeamLikelihood(log_prob.sum(axis=0), np.zeros(expected.shape[1], dtype=np.intp), 0)
        # the rows with an echo: the mixture of the module doc, term by term
        every = len(rows) == len(z)
        r_max = self._r_max if every else self._r_max[rows]
        rand = self._rand if every else self._rand[rows]
        zr = z[rows][:, None]
        seen = predicted if every else predicted[rows]
        # where nothing is predicted the range is the sensor's cap; a sensor inside a wall (a particle
        # in the furniture) predicts 0: keep the short term finite. fmin: a NaN prediction is no echo.
        zs = np.fmin(expected if every else expected[rows], r_max)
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
        decay = np.exp(-lam * zr)
        np.divide(p.z_short * lam * decay, short, out=short)
        np.add(hit, short, out=hit, where=zr < zs)  # (elsewhere hit + 0.0 is hit)
        hit += rand
        hit *= 1.0 - p.p_lost  # the echo's density where the map predicts a surface
        no_surface = p.p_unmapped * (lam * decay / self._no_surface_den * p.z_short + rand)
        prob = np.where(seen, hit, no_surface)
        log_prob[rows] = np.log(prob, out=prob)
        near = np.abs(diff, out=diff) <= EXPLAINED_SIGMAS * p.sigma_m
        near &= seen
        # summed sensor by sensor in their order (row after row), as a sum along a particle's row would be
        return BeamLikelihood(log_prob.sum(axis=0), near.sum(axis=0), len(rows))
