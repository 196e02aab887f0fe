"""The fast map walls give the points, the order and the verdicts the plain ones did (tests/wheelchaird/reference).

Random maps (short and long walls, polygons' edges meeting at corners), poses
on and off them, radii that cut runs of points in two, and readings near the
mapped ranges and at the beams' edges: bit for bit the same.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wheelchaird.default_chair import SONARS
from tests.wheelchaird.reference import mapwalls_v0 as ref
from wheelchaird.governor import SonarMount
from wheelchaird.mapfile import load_map
from wheelchaird.mapwalls import MapWalls, within

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
coordinate = st.floats(-6.0, 6.0)
segment = st.tuples(coordinate, coordinate, coordinate, coordinate)
maps = st.lists(segment, min_size=1, max_size=12).map(lambda s: np.array(s, dtype=float))
pose = st.tuples(st.floats(-7.0, 7.0), st.floats(-7.0, 7.0), st.floats(-3.2, 3.2))
reading = st.one_of(st.none(), st.just(math.nan), st.floats(0.03, 3.0))
shift = st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-0.3, 0.3))
fired = st.lists(shift, min_size=6, max_size=6).map(
    lambda shifts: [SonarMount(m.x + a, m.y + b, m.theta + c, m.half_angle) for m, (a, b, c) in zip(SONARS, shifts)])


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=float).tobytes()


def _in_beam(body: np.ndarray, m: SonarMount) -> float | None:
    """The range to the nearest wall point inside the beam (None: none is)."""
    dx, dy = body[:, 0] - m.x, body[:, 1] - m.y
    off = np.abs(np.remainder(np.arctan2(dy, dx) - m.theta + math.pi, math.tau) - math.pi)
    inside = off <= m.half_angle
    return float(np.hypot(dx, dy)[inside].min()) if inside.any() else None


def _same(new: MapWalls, old: ref.MapWalls, at: tuple[float, float, float], radius: float,
          ranges: list[float | None], mounts: list[SonarMount], tolerance: float) -> None:
    body = new.near(at, radius)
    assert _bits(body) == _bits(old.near(at, radius))
    ok, where = new.explains_at(body, mounts, ranges, tolerance)
    ok_old, where_old = old.explains_at(body, mounts, ranges, tolerance)
    assert ok == ok_old and _bits(where) == _bits(where_old) and where.shape == where_old.shape
    assert new.explains(body, mounts, ranges, tolerance) == old.explains(body, mounts, ranges, tolerance)


@settings(max_examples=300, deadline=None)
@given(maps, st.sampled_from([0.02, 0.05, 0.3]), pose, st.sampled_from([0.5, 2.0, 2.5, 9.0]),
       st.lists(reading, min_size=6, max_size=6), fired, st.sampled_from([0.1, 0.02, 1.0]))
def test_random_maps(segments: np.ndarray, step: float, at: tuple[float, float, float], radius: float,
                     ranges: list[float | None], mounts: list[SonarMount], tolerance: float) -> None:
    new, old = MapWalls(segments, step), ref.MapWalls(segments, step)
    assert _bits(new.points) == _bits(old.points)
    _same(new, old, at, radius, ranges, mounts, tolerance)


HALL = load_map(ROOT / "config" / "maps" / "cluttered-hall.toml").segments()
HALL_WALLS, HALL_REF = MapWalls(HALL, 0.02), ref.MapWalls(HALL, 0.02)


@settings(max_examples=300, deadline=None)
@given(pose, st.sampled_from([2.0, 2.5]), st.lists(st.floats(0.03, 3.0), min_size=6, max_size=6), fired)
def test_the_fig12_hall(at: tuple[float, float, float], radius: float, ranges: list[float | None],
                        mounts: list[SonarMount]) -> None:
    # readings where the map has a surface, so that some are explained (by the beam or the widened beam)
    body = HALL_REF.near(at, radius)
    for k, m in enumerate(mounts):
        mapped = _in_beam(body, m) if len(body) else None
        if mapped is not None:
            ranges[k] = mapped + (ranges[k] - 1.5) / 10.0  # within -0.15 .. +0.15 of it
    _same(HALL_WALLS, HALL_REF, at, radius, ranges, mounts, 0.1)


def test_the_hall_test_explains_some_readings_and_not_others() -> None:
    # the test above is only worth something if readings are explained and others not
    body = HALL_WALLS.near((1.0, 1.0, 0.0), 2.5)
    ok = HALL_WALLS.explains(body, SONARS, [_in_beam(body, m) for m in SONARS], 0.1)
    assert len(body) > 50 and any(ok) and not all(ok)
    assert not any(HALL_WALLS.explains(body, SONARS, [0.05] * 6, 0.01))


@settings(max_examples=200, deadline=None)
@given(pose, st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.5, 0.5)), min_size=1,
                      max_size=30), st.sampled_from([2.0, 2.5]))
def test_a_drive_through_the_hall(start: tuple[float, float, float], steps: list[tuple[float, float, float]],
                                  radius: float) -> None:
    # cycle after cycle a few centimetres on: the runs gathered round an earlier pose serve the next ones
    walls = MapWalls(HALL, 0.02)
    x, y, th = start
    for dx, dy, dth in [(0.0, 0.0, 0.0), *steps]:
        x, y, th = x + dx, y + dy, th + dth
        assert _bits(walls.near((x, y, th), radius)) == _bits(HALL_REF.near((x, y, th), radius))


radius = st.one_of(st.floats(0.0, 5.0), st.sampled_from([0.0, -1.0, 2.0, 2.5, math.inf, math.nan, 1e-12, 1e-160]))
offset = st.one_of(st.floats(-5.0, 5.0), st.sampled_from([0.0, -0.0, 1e-300, -1e-170, 1.0, -1.0]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(offset, offset), max_size=40), radius, st.floats(-1e-12, 1e-12))
def test_within_is_the_plain_hypot_test(pts: list[tuple[float, float]], r: float, nudge: float) -> None:
    p = np.array(pts, dtype=float).reshape(-1, 2)
    if len(p) and math.isfinite(r):  # a point on the radius, and one a hair off it
        a = float(np.arctan2(p[0, 1], p[0, 0]))
        p = np.vstack([p, [[r * math.cos(a), r * math.sin(a)], [(r + nudge) * math.cos(a), (r + nudge) * math.sin(a)]]])
    assert np.array_equal(within(p[:, 0], p[:, 1], r), np.hypot(p[:, 0], p[:, 1]) < r)


def test_within_on_many_points_a_few_ulps_from_the_radius() -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-math.pi, math.pi, 50000)
    for r in (2.0, 2.5, 0.7):
        d = r * (1.0 + rng.uniform(-1e-15, 1e-15, len(a)))
        dx, dy = d * np.cos(a), d * np.sin(a)
        dx[::97] = np.nan
        inside = np.hypot(dx, dy) < r
        assert np.array_equal(within(dx, dy, r), inside)
        assert inside.any() and not inside.all()  # both sides of the radius were tried
