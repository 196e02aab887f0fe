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

The filter does not evaluate the mixture per particle: `BeamTable` holds it,
already raised to the filter's likelihood power and logged, for every
reading in steps of `Z_STEP_M` (and none) against every range the map table
can predict (whole millimetres, and none), so weighing a sweep is one gather
per particle and sensor. The reading is rounded to the nearest step (5 mm at
most, against the sonar's 0.1 m sigma and the map table's 5 cm cells).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from wheelchaird.localisation.pf_settings import PfParams

# Shortest range the model predicts (m): a transducer reads its ring-down distance closer in.
MIN_RANGE_M = 0.03
# An echo within this many sigmas of the map's range is one the map explains (the watch counts them).
EXPLAINED_SIGMAS = 3.0
# The table's step in the reading (m), and how far past a sensor's range it reaches (a reading carried
# to the present can be a little longer than the sensor's range; one beyond is read as the last row).
Z_STEP_M = 0.01
Z_BEYOND_M = 0.5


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

    def __init__(self, params: PfParams, max_range_m: np.ndarray, longest_m: float | None = None) -> None:
        """`longest_m`: the longest range of the chair's sensors, which normalises the density of an echo
        where the map predicts none (None: the longest of `max_range_m`)."""
        self.p = params
        self.max_range_m = np.asarray(max_range_m, dtype=float)  # (S,) per sensor
        self._norm = 1.0 / (params.sigma_m * math.sqrt(2.0 * math.pi))
        self._r_max = self.max_range_m[:, None]  # a column: a row of `expected` is a sensor
        lam = params.lambda_short_per_m
        longest = float(self.max_range_m.max(initial=0.0)) if longest_m is None else float(longest_m)
        self._no_surface_den = 1.0 - math.exp(-lam * longest)

    def evaluate(self, z: np.ndarray, expected: np.ndarray) -> BeamLikelihood:
        """z: (S,) readings, NaN = no echo; expected: (S, N) predicted ranges, a row a sensor, inf = none."""
        prob, near = self.densities(z, expected)
        z = np.asarray(z, dtype=float)
        # summed sensor by sensor in their order (row after row)
        return BeamLikelihood(np.log(prob, out=prob).sum(axis=0), near.sum(axis=0), int(np.isfinite(z).sum()))

    def densities(self, z: np.ndarray, expected: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The mixture's density of each reading at each predicted range (S, N), and whether the map explains it."""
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
        return prob, near


class BeamTable:
    """The mixture (`BeamModel`) tabulated for the filter: log-likelihood (times the likelihood power) and
    "explained" for each sensor's reading, in `Z_STEP_M` steps or none, against each range column of the
    map table (whole millimetres 0..`cap_mm`, then column `cap_mm` + 1 for no echo)."""

    def __init__(self, params: PfParams, max_range_m: np.ndarray, cap_mm: int) -> None:
        ranges = tuple(float(r) for r in np.asarray(max_range_m, dtype=float))
        self.cap_mm = int(cap_mm)
        self.columns = self.cap_mm + 2
        groups = sorted(set(ranges))
        self._groups = [groups.index(r) for r in ranges]  # sensor -> its table
        # reading rows, the same for every table: Z_STEP_M steps to the longest range and beyond, then "no echo"
        self.rows = int(math.ceil((max(groups, default=0.0) + Z_BEYOND_M) / Z_STEP_M)) + 2
        tables = [_tabulate(params, r, max(groups), self.cap_mm, self.rows) for r in groups]
        self._log_p = np.concatenate([t[0].reshape(-1) for t in tables]) if tables else np.zeros(0)
        self._near = np.concatenate([t[1].reshape(-1) for t in tables]) if tables else np.zeros(0, dtype=bool)

    def offsets(self, z: np.ndarray) -> np.ndarray:
        """(S, 1) flat offset of each sensor's row for its reading z (NaN = no echo): add a range column."""
        last = self.rows - 2  # the last reading row; the one after it is "no echo"
        rows = [min(max(round(v / Z_STEP_M), 0), last) if math.isfinite(v) else last + 1 for v in map(float, z)]
        return np.array([(g * self.rows + r) * self.columns for g, r in zip(self._groups, rows)], dtype=np.intp)[:, None]

    def weigh(self, offsets: np.ndarray, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sum over the sensors (rows) of the log-likelihood, and the echoes explained, per particle (column)."""
        index = columns + offsets
        return self._log_p[index].sum(axis=0), self._near[index].sum(axis=0)


@functools.lru_cache(maxsize=8)
def _tabulate(params: PfParams, max_range_m: float, longest_m: float, cap_mm: int,
              rows: int) -> tuple[np.ndarray, np.ndarray]:
    """One sensor range's table: (rows, cap_mm + 2) log-likelihood times the power, and explained."""
    z = np.append(Z_STEP_M * np.arange(rows - 1), np.nan)
    expected = np.append(0.001 * np.arange(cap_mm + 1), np.inf)
    model = BeamModel(params, np.full(len(z), max_range_m), longest_m)
    prob, near = model.densities(z, np.broadcast_to(expected, (len(z), len(expected))))
    log_p = np.log(prob, out=prob)
    log_p *= params.likelihood_power
    return log_p, near
