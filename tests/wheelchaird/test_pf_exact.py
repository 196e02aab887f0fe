"""The particle filter's arithmetic, written as few numpy calls as it allows, is the plain formula to the bit.

Each reference below is the formula as first written (one expression per term, across the cloud's
columns); the filter's runs must not move by a bit when its calls are rearranged for speed, so
each check is an exact equality, on inputs that reach every branch (silent sensors, no prediction,
predictions inside a wall, NaN)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from wheelchaird.chairconfig import load_chair
from wheelchaird.localisation.beam import EXPLAINED_SIGMAS, MIN_RANGE_M, BeamModel
from wheelchaird.localisation.motion import SL, SR, ST, TH, X, Y, sample_motion
from wheelchaird.localisation.pf import ParticleFilter
from wheelchaird.localisation.pf_settings import PfParams
from wheelchaird.localisation.raytable import BeamGeometry, RayTable
from wheelchaird.mapfile import MapModel

ROOT = Path(__file__).resolve().parents[2]
CHAIR = load_chair(ROOT / "config" / "chair.toml")
ROOM = MapModel(walls=[((0.0, 0.0), (6.0, 0.0)), ((6.0, 0.0), (6.0, 4.0)), ((6.0, 4.0), (0.0, 4.0)),
                       ((0.0, 4.0), (0.0, 0.0))],
                polygons=[{"name": "table", "points": [(3.5, 2.5), (4.5, 2.5), (4.5, 3.2), (3.5, 3.2)]}])


def _plain_motion(particles: np.ndarray, v_l: float, v_r: float, dt: float, track: float, params: PfParams,
                  rng: np.random.Generator) -> None:
    n = len(particles)
    base_l, base_r = v_l * dt, v_r * dt
    noise = rng.standard_normal((n, 2))
    sd_l = params.odometry_sd_rel * abs(base_l) + params.odometry_sd_abs_m * (base_l != 0.0)
    sd_r = params.odometry_sd_rel * abs(base_r) + params.odometry_sd_abs_m * (base_r != 0.0)
    wheels = particles[:, SL:SR + 1] * np.array([base_l, base_r]) + noise * np.array([sd_l, sd_r])
    dl, dr = wheels[:, 0], wheels[:, 1]
    ds = (dl + dr) * 0.5
    dth = (dr - dl) / (track * particles[:, ST])
    mid = 0.5 * dth + particles[:, TH]
    particles[:, X] += np.cos(mid) * ds
    particles[:, Y] += np.sin(mid) * ds
    particles[:, TH] = (dth + particles[:, TH] + np.pi) % (2.0 * np.pi) - np.pi
    travel = 0.5 * (abs(base_l) + abs(base_r))
    if travel > 0.0 and params.scale_walk_sd > 0.0:
        particles[:, SL:ST + 1] += rng.standard_normal((n, 3)) * (params.scale_walk_sd * np.sqrt(travel))


def test_the_motion_step_is_the_plain_formula_to_the_bit_and_draws_the_same_stream() -> None:
    params = PfParams()
    for seed, (v_l, v_r, dt) in enumerate([(0.2, 0.25, 1.0), (0.0, 0.0, 1.0), (-0.1, 0.1, 0.3), (0.3, 0.0, 0.1)]):
        rng = np.random.default_rng(seed)
        cloud = np.column_stack([rng.uniform(-5, 5, (701, 2)), rng.uniform(-math.pi, math.pi, 701),
                                 rng.normal(1.0, 0.03, (701, 3))])
        fast, plain = cloud.copy(), cloud.copy()
        rng_fast, rng_plain = np.random.default_rng(seed + 10), np.random.default_rng(seed + 10)
        sample_motion(fast, v_l, v_r, dt, 0.56, params, rng_fast)
        _plain_motion(plain, v_l, v_r, dt, 0.56, params, rng_plain)
        assert fast.tobytes() == plain.tobytes()
        assert rng_fast.random() == rng_plain.random()  # the same number of draws


def _plain_beam(params: PfParams, max_range: np.ndarray, z: np.ndarray, expected: np.ndarray):
    lam = params.lambda_short_per_m
    r_max = max_range[:, None]
    z = z[:, None]
    has = np.isfinite(z)
    zr = np.where(has, z, 0.0)
    predicted = expected < r_max
    zs = np.maximum(np.fmin(expected, r_max), MIN_RANGE_M)
    norm = 1.0 / (params.sigma_m * math.sqrt(2.0 * math.pi))
    hit = np.exp(-0.5 * ((zr - zs) / params.sigma_m) ** 2) * (params.z_hit * norm)
    short = (params.z_short * lam * np.exp(-lam * zr)) / (1.0 - np.exp(zs * -lam))
    rand = params.z_rand / r_max
    echo = (hit + np.where(zr < zs, short, 0.0) + rand) * (1.0 - params.p_lost)
    den = 1.0 - math.exp(-lam * float(max_range.max()))
    no_surface = params.p_unmapped * (lam * np.exp(-lam * zr) / den * params.z_short + rand)
    prob = np.where(predicted, np.where(has, echo, params.p_lost), np.where(has, no_surface, 1.0 - params.p_unmapped))
    near = (np.abs(zr - zs) <= np.where(has, EXPLAINED_SIGMAS * params.sigma_m, -1.0)) & predicted
    return np.log(prob).sum(axis=0), near.sum(axis=0), int(has.sum())


def test_the_beam_likelihood_is_the_plain_mixture_to_the_bit_for_every_branch() -> None:
    params = PfParams()
    max_range = np.array([3.0, 3.0, 2.5, 3.0, 3.0, 2.0])
    beam = BeamModel(params, max_range)
    rng = np.random.default_rng(5)
    for trial in range(60):
        n = int(rng.integers(1, 900))
        expected = np.round(rng.uniform(0.0, 3.5, (6, n)), 3)  # the table's millimetres
        expected[rng.random((6, n)) < 0.2] = np.inf  # nothing within the cap
        expected[rng.random((6, n)) < 0.02] = 0.0  # a sensor inside a wall
        expected[rng.random((6, n)) < 0.01] = np.nan
        z = rng.uniform(0.05, 3.0, 6)
        z[rng.random(6) < (trial % 4) / 3.0] = np.nan  # from every sensor heard to none
        got = beam.evaluate(z, expected)
        log_p, explained, echoes = _plain_beam(params, max_range, z, expected)
        assert got.log_p.tobytes() == log_p.tobytes()
        assert np.array_equal(got.explained, explained) and got.echoes == echoes


def test_the_estimate_is_the_plain_weighted_moments_to_the_bit() -> None:
    polygons = [np.asarray(p.points, dtype=float) for p in ROOM.polygons]
    table = RayTable.build(ROOM.segments(), polygons, BeamGeometry(0.26, 0.5, 3.0))
    pf = ParticleFilter(PfParams(seed=3), CHAIR, ROOM, table=table)
    pf.reset((3.0, 1.5, 3.1), sd_xy_m=0.2, sd_theta_rad=0.3)  # headings across the +-pi seam
    for k in range(12):
        pf.predict(0.2, 0.22, 1.0)
        pf.update([1.0, None, 2.2, 0.8, None, 1.5][: 6 - k % 3])
        w, p = pf._weights.copy(), pf._particles.copy()  # (not the properties: they drop what is kept)
        th = math.atan2(float(np.dot(w, np.sin(p[:, TH]))), float(np.dot(w, np.cos(p[:, TH]))))
        pose = np.array([float(np.dot(w, p[:, X])), float(np.dot(w, p[:, Y])), th])
        d = p[:, :3] - pose
        d[:, 2] = (d[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        cov = (d * w[:, None]).T @ d + pf._quantisation
        cov = 0.5 * (cov + cov.T)
        mean = w @ p[:, SL:]
        sd = np.sqrt(np.maximum(w @ (p[:, SL:] - mean) ** 2, 0.0))
        # read as the cycle reads them: the headings' cos and sin kept from the sweep when only the weights moved
        assert pf.pose.tobytes() == pose.tobytes() and pf.cov.tobytes() == cov.tobytes()
        c = pf.calibration
        assert (c.left, c.right, c.track, c.sd_left, c.sd_right, c.sd_track) == tuple(float(v) for v in (*mean, *sd))
