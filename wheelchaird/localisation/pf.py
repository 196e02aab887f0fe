"""The particle filter over pose and odometry calibration (issue 11): the `pf` estimator.

Each particle is (x, y, theta, s_left, s_right, s_track): a pose and its own
odometry calibration (`motion.py`). A sweep weighs every particle by the beam
model (`beam.py`) against the ranges a precomputed table of the map predicts
for each sensor's cone (`raytable.py`), so an update is table lookups and a
few array operations, whatever the map. The cloud is resampled by the
low-variance sampler when its effective sample size falls below
`resample_ess` of its size, to as many particles as KLD-sampling asks for
(between `min_particles` and `max_particles`), and a few particles are
redrawn around the estimate when the short-term average likelihood falls
below the long-term one (AMCL's w_fast / w_slow recovery).

The estimate is the weighted mean (circular for theta) and the weighted
covariance of the cloud. The calibration is the weighted mean and SD of the
three scale factors. The watch: `suspect` when, over the last `WINDOW`
updates, at least `MIN_ECHOES` echoes came back and the cloud (by weight)
explained fewer than `MIN_EXPLAINED` of them — the particle filter's version
of the EKF's "most rows gated".

A chair standing still hears the same echoes again: feeding them again would
shrink the cloud on the same evidence every cycle, so a sweep is weighed only
after the chair moved `UPDATE_MIN_M` or turned `UPDATE_MIN_RAD` since the
last one (or after a reset).

The cycle reads the estimate several times (pose, cov, confidence, the
calibration for the telemetry and the status): each is computed once per
change of the cloud and kept until the next predict, update, resample or
reset; the cosines and sines of the particles' headings, which the sweep
needs, until the particles move (the pose reads them after an update that
only reweighed the cloud). Reading `particles` or `weights` from outside
drops what is kept, so a caller that writes into them is answered from the
changed cloud.

The cycle runs these a few hundred particles at a time, so numpy's cost per
call, not per element, is most of it: the arithmetic is written as few
calls as it allows, along the particles (a column of the cloud at a time,
never across its few columns, numpy's slow case), and each call computes
exactly what the plain formula would, so a run is the same to the bit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import structlog

from wheelchaird.chairconfig import ChairConfig
from wheelchaird.localisation.base import Calibration, Estimator
from wheelchaird.localisation.beam import BeamModel
from wheelchaird.localisation.calibration import CONVERGED_SD
from wheelchaird.localisation.motion import SL, SR, ST, TH, X, Y, sample_motion
from wheelchaird.localisation.pf_settings import PfParams
from wheelchaird.localisation.raytable import BINS, BeamGeometry, RayTable
from wheelchaird.mapfile import MapModel

log = structlog.get_logger(__name__)

# The watch: updates looked back over, echoes needed, and the explained share below which it is suspect.
WINDOW = 8
MIN_ECHOES = 8
MIN_EXPLAINED = 0.25
# Motion since the last weighed sweep before the next one is weighed.
UPDATE_MIN_M = 0.05
UPDATE_MIN_RAD = 0.05
# Log-weight of a particle whose axle is off the map or inside known furniture, per update.
OFF_MAP_LOG = -10.0
# Recovery starts when the short-term average likelihood falls below this share of the long-term one
# (AMCL redraws at any shortfall; a cycle's evidence varies by tens of percent in a sound cloud).
RECOVERY_RATIO = 0.8
# Smallest SD a loaded calibration starts with (a file is never trusted more than this).
MIN_LOADED_SD = 0.003
# The 0.99 quantile of the standard normal (KLD-sampling's z).
_Z99 = 2.3263478740408408


def kld_count(bins: np.ndarray | int, error: float, z: float = _Z99) -> np.ndarray:
    """Particles KLD-sampling needs for a cloud over `bins` occupied bins (Fox 2003; the Wilson-Hilferty form)."""
    k = np.maximum(np.asarray(bins, dtype=float) - 1.0, 1.0)
    a = 2.0 / (9.0 * k)
    return np.ceil(k / (2.0 * error) * (1.0 - a + np.sqrt(a) * z) ** 3)


def low_variance_indices(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n indices drawn by the low-variance (systematic) sampler: one random offset, n evenly spaced pointers.

    Pointer k draws the first particle whose cumulative weight exceeds it (the last one past the end);
    found from the particles' side, where each cumulative weight ends its run of pointers, which is
    a search of the N weights among the n pointers rather than of every pointer among the weights."""
    positions = np.add(rng.random(), np.arange(n, dtype=np.float64))
    positions /= n
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0
    ends = np.searchsorted(positions, cumulative, side="left")  # pointers below each cumulative weight
    ends[-1] = n
    runs = np.empty_like(ends)  # the pointers each particle draws: the differences of `ends`
    runs[0] = ends[0]
    np.subtract(ends[1:], ends[:-1], out=runs[1:])
    return np.repeat(np.arange(len(weights)), runs)


def _labels(keys: np.ndarray) -> tuple[np.ndarray, int]:
    """A label 0 .. B - 1 for each of the B distinct values of `keys` (by order of value), and B."""
    order = np.argsort(keys)
    ordered = keys[order]
    starts = np.empty(len(keys), dtype=np.intp)  # 1 where a new value starts in the sorted keys
    starts[0] = 0
    np.not_equal(ordered[1:], ordered[:-1], out=starts[1:])
    np.cumsum(starts, out=starts)
    label = np.empty(len(keys), dtype=np.intp)
    label[order] = starts
    return label, int(starts[-1]) + 1


class ParticleFilter(Estimator):
    """The `pf` estimator: predict from the wheel step, update from the ranges; pose, cov, suspect, calibration."""

    method = "pf"

    def __init__(
        self,
        params: PfParams,
        chair: ChairConfig,
        building: MapModel,
        *,
        sd_xy_m: float = 0.1,
        sd_theta_rad: float = 0.055,
        calibration: Calibration | None = None,
        cache_dir: Path | None = None,
        table: RayTable | None = None,
    ) -> None:
        self.params = params
        self.track_m = chair.drive.track_m
        self.sd_xy_m = sd_xy_m
        self.sd_theta_rad = sd_theta_rad
        mounts = chair.sensors
        self.mounts = np.array([[s.x, s.y, s.theta] for s in mounts], dtype=float).reshape(-1, 3)
        max_range = np.array([s.max_range for s in mounts], dtype=float)
        half = params.beam_half_angle_rad or max((s.half_angle for s in mounts), default=0.26)
        geometry = BeamGeometry(half, params.specular_rad, float(max_range.max(initial=3.0)), params.table_cell_m)
        if table is None:
            polygons = [np.asarray(p.points, dtype=float) for p in building.polygons]
            table = RayTable.load_or_build(building.segments(), polygons, geometry, cache_dir)
        self.table = table
        self.beam = BeamModel(params, max_range)
        self.rng = np.random.default_rng(params.seed)
        self._prior = calibration
        self._watch: deque[tuple[int, float]] = deque(maxlen=WINDOW)  # (echoes, explained by weight)
        self._w_slow: float | None = None
        self._w_fast: float | None = None
        self.travel_m = 0.0
        self.updates = 0
        self.last_recovered = 0
        self._moved_m = 0.0
        self._turned_rad = 0.0
        self._fresh = True
        self._pose: np.ndarray | None = None
        self._cov: np.ndarray | None = None
        self._calibration: Calibration | None = None
        self._trig: tuple[np.ndarray, np.ndarray] | None = None  # cos, sin of the headings (the sweep's)
        self._particles = np.zeros((params.max_particles, 6))
        self._weights = np.full(params.max_particles, 1.0 / params.max_particles)
        self._draw_scales(self._particles)
        # the covariance's floor: the map table resolves no finer than its cell and bearing bin, nor
        # can the cloud; the variance of a uniform quantisation error (step^2 / 12) of each
        cell, step = self.table.geometry.cell_m, 2.0 * math.pi / BINS
        self._quantisation = np.diag([cell * cell / 12.0, cell * cell / 12.0, step * step / 12.0])
        # the count KLD-sampling asks for each number of occupied bins (at most the cloud's largest size)
        self._need = np.maximum(kld_count(np.arange(params.max_particles + 1), params.kld_error), params.min_particles)
        self.reset((0.0, 0.0, 0.0))

    # -- the cloud, and what is kept of it until it changes ---------------------------------------
    @property
    def particles(self) -> np.ndarray:
        """The cloud (N, 6): x, y, theta, s_left, s_right, s_track (see the module doc)."""
        self._changed()  # the caller may write into it
        return self._particles

    @particles.setter
    def particles(self, value: np.ndarray) -> None:
        self._particles = value
        self._changed()

    @property
    def weights(self) -> np.ndarray:
        """The particles' normalised weights (N,)."""
        self._changed(cloud=False)
        return self._weights

    @weights.setter
    def weights(self, value: np.ndarray) -> None:
        self._weights = value
        self._changed(cloud=False)

    def _changed(self, cloud: bool = True) -> None:
        """Drop what is kept of the estimate; with `cloud`, what is kept of the particles too (not only the weights)."""
        self._pose = self._cov = None
        self._calibration = None
        if cloud:
            self._trig = None

    # -- the interface --------------------------------------------------------------------------
    def reset(self, pose: Sequence[float], sd_xy_m: float | None = None, sd_theta_rad: float | None = None) -> None:
        """Seed the cloud around `pose` (normal, the given SDs or the configured P0'), keeping its calibration."""
        sd_xy = self.sd_xy_m if sd_xy_m is None else float(sd_xy_m)
        sd_th = self.sd_theta_rad if sd_theta_rad is None else float(sd_theta_rad)
        n = self.params.max_particles
        old = self._particles
        fresh = np.zeros((n, 6))
        # The calibration is the chair's, not the pose's: the new cloud draws it from the old one.
        fresh[:, SL:] = old[low_variance_indices(self._weights, n, self.rng), SL:]
        x, y, th = (float(v) for v in pose)
        fresh[:, X] = x + sd_xy * self.rng.standard_normal(n)
        fresh[:, Y] = y + sd_xy * self.rng.standard_normal(n)
        fresh[:, TH] = th + sd_th * self.rng.standard_normal(n)
        for _ in range(5):  # nobody stands inside a wardrobe: redraw those, then put the rest on the pose
            bad = ~self.table.is_free(fresh[:, X], fresh[:, Y])
            if not bad.any():
                break
            m = int(bad.sum())
            fresh[bad, X] = x + sd_xy * self.rng.standard_normal(m)
            fresh[bad, Y] = y + sd_xy * self.rng.standard_normal(m)
        else:
            bad = ~self.table.is_free(fresh[:, X], fresh[:, Y])
            fresh[bad, X], fresh[bad, Y] = x, y
        fresh[:, TH] = (fresh[:, TH] + np.pi) % (2.0 * np.pi) - np.pi
        self._particles = fresh
        self._weights = np.full(n, 1.0 / n)
        self._changed()
        self._watch.clear()
        self._w_slow = self._w_fast = None
        self._fresh = True

    def predict(self, v_left_m_s: float, v_right_m_s: float, dt_s: float) -> None:
        """Move the cloud by one encoder step (measured wheel speeds over dt)."""
        if not (math.isfinite(v_left_m_s) and math.isfinite(v_right_m_s) and math.isfinite(dt_s)) or dt_s <= 0.0:
            return
        sample_motion(self._particles, v_left_m_s, v_right_m_s, dt_s, self.track_m, self.params, self.rng)
        self._changed()
        step = 0.5 * abs(v_left_m_s + v_right_m_s) * dt_s
        self.travel_m += step
        self._moved_m += step
        self._turned_rad += abs(v_right_m_s - v_left_m_s) * dt_s / self.track_m

    def update(self, ranges_m: Sequence[float | None], ages_s: Sequence[float] | None = None) -> None:
        """Weigh the cloud by one sweep (ranges already brought to now), resample when it has degenerated."""
        if not self._fresh and self._moved_m < UPDATE_MIN_M and self._turned_rad < UPDATE_MIN_RAD:
            return
        self._fresh = False
        self._moved_m = self._turned_rad = 0.0
        s = len(self.mounts)
        readings = [math.nan if r is None else float(r) for r in list(ranges_m)[:s]]
        # a sensor the sweep lacks is one that heard nothing, and so is an infinite reading
        heard = [r if math.isfinite(r) else math.nan for r in readings] + [math.nan] * (s - len(readings))
        z = np.array(heard, dtype=np.float64)
        p = self._particles
        if self._trig is None:
            self._trig = (np.cos(p[:, TH]), np.sin(p[:, TH]))
        expected, free = self.table.sweep(p[:, X], p[:, Y], p[:, TH], self.mounts, trig=self._trig)
        lik = self.beam.evaluate(z, expected)
        log_p = lik.log_p
        log_p *= self.params.likelihood_power
        if not math.isfinite(float(log_p.sum())):  # any NaN or inf in the cloud (never, or nearly)
            # never NaN: a particle the arithmetic cannot judge is an unlikely one, not a poisoned cloud
            log_p = np.nan_to_num(log_p, nan=OFF_MAP_LOG, neginf=OFF_MAP_LOG)
        if not free.all():
            np.add(log_p, OFF_MAP_LOG, out=log_p, where=~free)
        # The evidence of this sweep under the cloud (per sensor, geometric): for the recovery averages.
        top = float(log_p.max())
        scaled = np.subtract(log_p, top)
        evidence = float(np.dot(self._weights, np.exp(scaled, out=scaled)))
        per_sensor = math.exp((top + math.log(max(evidence, 1e-300))) / max(s, 1))
        log_w = np.maximum(self._weights, 1e-300)
        np.log(log_w, out=log_w)
        log_w += log_p
        log_w -= log_w.max()
        w = np.exp(log_w, out=log_w)
        w /= w.sum()
        self._weights = w
        self._changed(cloud=False)
        self._watch.append((lik.echoes, float(np.dot(w, lik.explained))))
        if self._w_slow is None or self._w_fast is None:
            self._w_slow = self._w_fast = per_sensor
        else:
            self._w_slow += self.params.alpha_slow * (per_sensor - self._w_slow)
            self._w_fast += self.params.alpha_fast * (per_sensor - self._w_fast)
        self.updates += 1
        ess = 1.0 / float(np.square(w, out=scaled).sum())
        if ess < self.params.resample_ess * len(w):
            self._resample()

    @property
    def pose(self) -> np.ndarray:
        """The weighted mean of the cloud (circular for theta)."""
        if self._pose is None:
            w, p = self._weights, self._particles
            if self._trig is None:
                self._trig = (np.cos(p[:, TH]), np.sin(p[:, TH]))
            cos, sin = self._trig
            th = math.atan2(float(np.dot(w, sin)), float(np.dot(w, cos)))
            self._pose = np.array([float(np.dot(w, p[:, X])), float(np.dot(w, p[:, Y])), th])
        return self._pose.copy()

    @property
    def cov(self) -> np.ndarray:
        """The weighted covariance of the cloud about `pose`, plus the map table's quantisation variance."""
        if self._cov is None:
            # column by column (an operation across the cloud's three columns is numpy's slow case)
            p, w, mean = self._particles, self._weights, self.pose
            d = np.empty((len(w), 3))
            dw = np.empty((len(w), 3))
            for j in (X, Y, TH):
                np.subtract(p[:, j], mean[j], out=d[:, j])
            heading = d[:, TH]  # about the mean, wrapped
            heading += np.pi
            np.remainder(heading, 2.0 * np.pi, out=heading)
            heading -= np.pi
            for j in (X, Y, TH):
                np.multiply(d[:, j], w, out=dw[:, j])
            cov = dw.T @ d
            cov += self._quantisation
            self._cov = 0.5 * (cov + cov.T)
        return self._cov.copy()

    @property
    def suspect(self) -> bool:
        """Whether the sonars have kept contradicting the cloud lately (see the module doc)."""
        echoes = sum(e for e, _ in self._watch)
        return echoes >= MIN_ECHOES and sum(x for _, x in self._watch) < MIN_EXPLAINED * echoes

    @property
    def explained_share(self) -> float | None:
        """The share of the recent echoes the cloud explained (the watch's figure), None before any."""
        echoes = sum(e for e, _ in self._watch)
        return None if echoes == 0 else sum(x for _, x in self._watch) / echoes

    @property
    def calibration(self) -> Calibration:
        """The cloud's weighted mean and SD of the left, right and track scale factors."""
        if self._calibration is None:
            w, s = self._weights, self._particles[:, SL:]
            mean = w @ s
            spread = np.empty((len(w), 3))
            for j in range(3):
                np.subtract(s[:, j], mean[j], out=spread[:, j])
            np.square(spread, out=spread)
            sd = np.sqrt(np.maximum(w @ spread, 0.0))
            self._calibration = Calibration(float(mean[0]), float(mean[1]), float(mean[2]),
                                            float(sd[0]), float(sd[1]), float(sd[2]))
        return self._calibration

    @property
    def calibration_state(self) -> str:
        """prior (the configured spread), loaded (the state file's), learning (driving since), converged."""
        c = self.calibration
        if max(c.sd_left, c.sd_right, c.sd_track) < CONVERGED_SD:
            return "converged"
        if self.travel_m > 0.5:
            return "learning"
        return "loaded" if self._prior is not None else "prior"

    @property
    def count(self) -> int:
        """Particles in the cloud now (KLD-sampling varies it)."""
        return len(self._weights)

    # -- inside -----------------------------------------------------------------------------------
    def _draw_scales(self, particles: np.ndarray) -> None:
        """The calibration prior: the loaded file's (with its SD, floored) or 1 with the configured SDs."""
        n = len(particles)
        prior = self._prior
        if prior is None:
            mean = np.ones(3)
            sd = np.array([self.params.wheel_scale_sd, self.params.wheel_scale_sd, self.params.track_scale_sd])
        else:
            mean = np.array([prior.left, prior.right, prior.track])
            sd = np.maximum(np.array([prior.sd_left, prior.sd_right, prior.sd_track]), MIN_LOADED_SD)
        particles[:, SL:] = mean + sd * self.rng.standard_normal((n, 3))

    def _resample(self) -> None:
        p = self.params
        rng = self.rng
        cloud, weights, m = self._particles, self._weights, p.max_particles
        # KLD-sampling on a shuffled systematic draw: the smallest prefix whose occupied bins it covers.
        # A drawn particle's bin is its parent's: the cloud's bins are labelled once, the draw follows.
        # One integer per (x, y, theta) bin: 2^21 bins a coordinate is 200 km at 0.1 m.
        bx = np.floor(cloud[:, X] / p.kld_bin_xy_m).astype(np.int64) & 0x1FFFFF
        by = np.floor(cloud[:, Y] / p.kld_bin_xy_m).astype(np.int64) & 0x1FFFFF
        bt = np.floor(((cloud[:, TH] + np.pi) % (2 * np.pi)) / p.kld_bin_theta_rad).astype(np.int64)
        label, bins = _labels((bt << 42) | (by << 21) | bx)
        drawn = label[rng.permutation(low_variance_indices(weights, m, rng))]
        first = np.full(bins, m)  # where each bin is first drawn (m: never)
        np.minimum.at(first, drawn, np.arange(m))
        first.sort()
        # A prefix of `size` draws has seen k bins while first[k - 1] < size <= first[k]: the least size
        # in that run that is at least the count k bins ask for, the first such run's.
        least = np.empty(bins + 1)
        least[0] = 1.0
        np.add(first, 1.0, out=least[1:])
        need = self._need
        if bins >= len(need):  # a cloud set from outside, larger than any the filter draws itself
            need = np.maximum(kld_count(np.arange(bins + 1), p.kld_error), p.min_particles)
        np.maximum(least, need[: bins + 1], out=least)
        last = np.empty(bins + 1)
        last[:bins] = first
        last[bins] = m
        fits = least <= last
        n = int(least[np.argmax(fits)]) if fits.any() else m
        fresh = cloud[low_variance_indices(weights, n, rng)]
        recover = 0
        if self._w_slow and self._w_fast is not None and p.max_recovery_share > 0.0:
            share = min(p.max_recovery_share, max(0.0, 1.0 - self._w_fast / (RECOVERY_RATIO * self._w_slow)))
            recover = int(share * n)
        if recover:
            mean = self.pose
            pick = rng.choice(n, recover, replace=False)
            fresh[pick, X] = mean[0] + p.recovery_sd_xy_m * rng.standard_normal(recover)
            fresh[pick, Y] = mean[1] + p.recovery_sd_xy_m * rng.standard_normal(recover)
            fresh[pick, TH] = (mean[2] + p.recovery_sd_theta_rad * rng.standard_normal(recover) + np.pi) % (
                2 * np.pi) - np.pi
            log.debug("pf_recovery", particles=recover, w_fast=self._w_fast, w_slow=self._w_slow)
        self.last_recovered = recover
        self._particles = fresh
        self._weights = np.full(n, 1.0 / n)
        self._changed()
