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
    """n indices drawn by the low-variance (systematic) sampler: one random offset, n evenly spaced pointers."""
    positions = (rng.random() + np.arange(n)) / n
    cumulative = np.cumsum(weights)
    cumulative[-1] = 1.0
    return np.minimum(np.searchsorted(cumulative, positions, side="right"), len(weights) - 1)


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
        self.particles = np.zeros((params.max_particles, 6))
        self.weights = np.full(params.max_particles, 1.0 / params.max_particles)
        self._draw_scales(self.particles)
        self.reset((0.0, 0.0, 0.0))

    # -- the interface --------------------------------------------------------------------------
    def reset(self, pose: Sequence[float], sd_xy_m: float | None = None, sd_theta_rad: float | None = None) -> None:
        """Seed the cloud around `pose` (normal, the given SDs or the configured P0'), keeping its calibration."""
        sd_xy = self.sd_xy_m if sd_xy_m is None else float(sd_xy_m)
        sd_th = self.sd_theta_rad if sd_theta_rad is None else float(sd_theta_rad)
        n = self.params.max_particles
        old = self.particles
        fresh = np.zeros((n, 6))
        # The calibration is the chair's, not the pose's: the new cloud draws it from the old one.
        fresh[:, SL:] = old[low_variance_indices(self.weights, n, self.rng), SL:]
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
        self.particles = fresh
        self.weights = np.full(n, 1.0 / n)
        self._watch.clear()
        self._w_slow = self._w_fast = None
        self._fresh = True

    def predict(self, v_left_m_s: float, v_right_m_s: float, dt_s: float) -> None:
        """Move the cloud by one encoder step (measured wheel speeds over dt)."""
        if not (math.isfinite(v_left_m_s) and math.isfinite(v_right_m_s) and math.isfinite(dt_s)) or dt_s <= 0.0:
            return
        sample_motion(self.particles, v_left_m_s, v_right_m_s, dt_s, self.track_m, self.params, self.rng)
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
        z = np.full(s, np.nan)  # a sensor the sweep lacks is one that heard nothing
        for i, r in enumerate(list(ranges_m)[:s]):
            if r is not None and math.isfinite(float(r)):
                z[i] = float(r)
        p = self.particles
        m = self.mounts
        c, sn = np.cos(p[:, TH])[:, None], np.sin(p[:, TH])[:, None]
        sx = p[:, X][:, None] + m[None, :, 0] * c - m[None, :, 1] * sn
        sy = p[:, Y][:, None] + m[None, :, 0] * sn + m[None, :, 1] * c
        expected = self.table.expected(sx, sy, p[:, TH][:, None] + m[None, :, 2])
        lik = self.beam.evaluate(z, expected)
        # never NaN: a particle the arithmetic cannot judge is an unlikely one, not a poisoned cloud
        log_p = np.nan_to_num(self.params.likelihood_power * lik.log_p, nan=OFF_MAP_LOG, neginf=OFF_MAP_LOG)
        log_p = np.where(self.table.is_free(p[:, X], p[:, Y]), log_p, log_p + OFF_MAP_LOG)
        # The evidence of this sweep under the cloud (per sensor, geometric): for the recovery averages.
        top = float(log_p.max())
        evidence = float(np.dot(self.weights, np.exp(log_p - top)))
        per_sensor = math.exp((top + math.log(max(evidence, 1e-300))) / max(s, 1))
        log_w = np.log(np.maximum(self.weights, 1e-300)) + log_p
        log_w -= log_w.max()
        w = np.exp(log_w)
        self.weights = w / w.sum()
        self._watch.append((lik.echoes, float(np.dot(self.weights, lik.explained))))
        if self._w_slow is None or self._w_fast is None:
            self._w_slow = self._w_fast = per_sensor
        else:
            self._w_slow += self.params.alpha_slow * (per_sensor - self._w_slow)
            self._w_fast += self.params.alpha_fast * (per_sensor - self._w_fast)
        self.updates += 1
        ess = 1.0 / float(np.sum(self.weights ** 2))
        if ess < self.params.resample_ess * len(self.weights):
            self._resample()

    @property
    def pose(self) -> np.ndarray:
        w, p = self.weights, self.particles
        th = math.atan2(float(np.dot(w, np.sin(p[:, TH]))), float(np.dot(w, np.cos(p[:, TH]))))
        return np.array([float(np.dot(w, p[:, X])), float(np.dot(w, p[:, Y])), th])

    @property
    def cov(self) -> np.ndarray:
        mean = self.pose
        d = self.particles[:, :3] - mean
        d[:, 2] = (d[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        cov = (d * self.weights[:, None]).T @ d
        # the map table resolves no finer than its cell and bearing bin, nor can the cloud: add the
        # variance of a uniform quantisation error (step^2 / 12) of each
        cell, step = self.table.geometry.cell_m, 2.0 * math.pi / BINS
        cov += np.diag([cell * cell / 12.0, cell * cell / 12.0, step * step / 12.0])
        return 0.5 * (cov + cov.T)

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
        w, s = self.weights, self.particles[:, SL:]
        mean = w @ s
        sd = np.sqrt(np.maximum(w @ (s - mean) ** 2, 0.0))
        return Calibration(float(mean[0]), float(mean[1]), float(mean[2]), float(sd[0]), float(sd[1]), float(sd[2]))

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
        return len(self.weights)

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
        # KLD-sampling on a shuffled systematic draw: the smallest prefix whose occupied bins it covers.
        drawn = self.particles[rng.permutation(low_variance_indices(self.weights, p.max_particles, rng))]
        # one integer per (x, y, theta) bin: 2^21 bins a coordinate is 200 km at 0.1 m
        bx = np.floor(drawn[:, X] / p.kld_bin_xy_m).astype(np.int64) & 0x1FFFFF
        by = np.floor(drawn[:, Y] / p.kld_bin_xy_m).astype(np.int64) & 0x1FFFFF
        bt = np.floor(((drawn[:, TH] + np.pi) % (2 * np.pi)) / p.kld_bin_theta_rad).astype(np.int64)
        _, first = np.unique((bt << 42) | (by << 21) | bx, return_index=True)
        first.sort()
        sizes = np.arange(1, p.max_particles + 1)
        bins_seen = np.searchsorted(first, sizes, side="left")
        enough = sizes >= np.maximum(kld_count(bins_seen, p.kld_error), p.min_particles)
        n = int(sizes[np.argmax(enough)]) if enough.any() else p.max_particles
        fresh = self.particles[low_variance_indices(self.weights, n, rng)].copy()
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
        self.particles = fresh
        self.weights = np.full(n, 1.0 / n)
