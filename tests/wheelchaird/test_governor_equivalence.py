"""The fast governor refuses, slows and passes exactly what the plain one did (tests/wheelchaird/reference).

Random commands, ramp starts, ranges, mounts (as fired), explained flags and
remembered points, many of them on or next to the footprint's edges and the
swept region's reach, where a pruning or a reordered test would show first.
Equal means equal: the same floats (bit for bit, signed zeros too), the same
booleans, the same reasons.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wheelchaird.default_chair import FOOTPRINT, SONARS, TRACK
from tests.wheelchaird.reference import governor_v0 as ref
from tests.wheelchaird.reference import governor_v1 as ref_v1
from wheelchaird.governor import Governor, GovernorSettings, SonarMount, SweptRegion, echo_arc, echo_arcs

# x and y values the footprint's edges (and their margins) sit on: points exactly there, and a hair off
EDGES = [FOOTPRINT.front_x, FOOTPRINT.back_x, FOOTPRINT.width / 2.0, -FOOTPRINT.width / 2.0,
         FOOTPRINT.front_x + 0.05, FOOTPRINT.back_x - 0.05, FOOTPRINT.width / 2.0 + 0.05,
         -FOOTPRINT.width / 2.0 - 0.05, 0.0]

speed = st.one_of(st.floats(-0.3, 0.3), st.sampled_from([0.0, -0.0, 0.25, -0.25, 0.1, 0.0625, 0.0125, -0.0125, 1e-5]))
coordinate = st.one_of(
    st.floats(-3.0, 3.0),
    st.sampled_from(EDGES),
    st.builds(lambda e, d: e + d, st.sampled_from(EDGES), st.floats(-1e-9, 1e-9)),
)
points = st.lists(st.tuples(coordinate, coordinate), max_size=60).map(
    lambda p: np.array(p, dtype=float).reshape(-1, 2))
reading = st.one_of(st.none(), st.floats(0.03, 4.0), st.sampled_from([0.03, 0.3, 0.5, 1.0, 3.0]))
ranges = st.lists(reading, min_size=6, max_size=6)
mount_shift = st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-0.3, 0.3))
fired = st.one_of(st.none(), st.lists(mount_shift, min_size=6, max_size=6).map(
    lambda shifts: [SonarMount(m.x + dx, m.y + dy, m.theta + dt, m.half_angle) for m, (dx, dy, dt) in zip(SONARS, shifts)]))
explained = st.one_of(st.none(), st.lists(st.booleans(), min_size=6, max_size=6))
limits = st.builds(GovernorSettings, max_wheel_speed_m_s=st.sampled_from([0.25, 0.4]),
                   max_accel_m_s2=st.sampled_from([0.25, 0.1, 2.0, 0.03]),
                   stop_distance_m=st.sampled_from([0.25, 0.1]),
                   lateral_margin_m=st.sampled_from([0.05, 0.0]), period_s=st.sampled_from([1.0, 0.5]))


def _pair() -> tuple[Governor, ref.Governor]:
    return Governor(GovernorSettings(), FOOTPRINT, TRACK, SONARS), ref.Governor(GovernorSettings(), FOOTPRINT, TRACK, SONARS)


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=float).tobytes()


@settings(max_examples=400, deadline=None)
@given(limits, speed, speed, speed, speed, ranges, points, explained, fired)
def test_apply_equals_the_plain_governor(limits: GovernorSettings, l: float, r: float, pl: float, pr: float,
                                         rng: list[float | None], pts: np.ndarray, known: list[bool] | None,
                                         mounts: list[SonarMount] | None) -> None:
    new = Governor(limits, FOOTPRINT, TRACK, SONARS)
    old = ref.Governor(limits, FOOTPRINT, TRACK, SONARS)
    for g in (new, old):
        g.reset(pl, pr)
    remembered = pts if len(pts) else None
    a = new.apply(l, r, rng, remembered, known, mounts)
    b = old.apply(l, r, rng, remembered, known, mounts)
    assert a == b
    assert _bits(np.array(new.previous)) == _bits(np.array(old.previous))
    # and again from where that left the ramp (the kept paths and ramps must not leak)
    assert new.apply(r, l, rng, remembered, known, mounts) == old.apply(r, l, rng, remembered, known, mounts)


@settings(max_examples=300, deadline=None)
@given(speed, speed, points, st.one_of(st.none(), st.floats(0.0, 1.5)))
def test_swept_region_hits_equal_the_plain_ones(l: float, r: float, pts: np.ndarray, travel: float | None) -> None:
    new = SweptRegion(FOOTPRINT, TRACK, 0.25, 0.05)
    old = ref.SweptRegion(FOOTPRINT, TRACK, 0.25, 0.05)
    assert np.array_equal(new.hits(l, r, pts, travel), old.hits(l, r, pts, travel))
    assert _bits(np.array(new.fastest_point_m_s(l, r))) == _bits(np.array(old.fastest_point_m_s(l, r)))


@settings(max_examples=300, deadline=None)
@given(speed, speed, speed, speed, points)
def test_ramp_and_its_contact_equal_the_plain_ones(pl: float, pr: float, l: float, r: float, pts: np.ndarray) -> None:
    new, old = _pair()
    for g in (new, old):
        g.reset(pl, pr)
        g.previous = (pl, pr)  # reset() keeps a signed zero as given: so does this
    assert _bits(new.ramp_trajectory((l, r))) == _bits(old.ramp_trajectory((l, r)))
    assert new.ramp_contact((l, r), pts) == old.ramp_contact((l, r), pts)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(range(6)), st.floats(0.0, 4.0)), max_size=6), fired)
def test_echo_arcs_equal_one_arc_at_a_time(pairs: list[tuple[int, float]], mounts: list[SonarMount] | None) -> None:
    sonars = mounts or SONARS
    chosen = [sonars[i] for i, _ in pairs]
    arcs = echo_arcs(chosen, [r for _, r in pairs])
    plain = [ref.echo_arc(m, r) for m, (_, r) in zip(chosen, pairs)]
    assert _bits(arcs) == _bits(np.concatenate(plain) if plain else np.zeros((0, 2)))
    for m, (_, r) in zip(chosen, pairs):
        assert _bits(echo_arc(m, r)) == _bits(ref.echo_arc(m, r))


@settings(max_examples=200, deadline=None)
@given(speed, speed, ranges, explained, fired, st.one_of(st.none(), st.floats(0.0, 1.5)))
def test_obstacle_names_the_same_sensor(l: float, r: float, rng: list[float | None], known: list[bool] | None,
                                        mounts: list[SonarMount] | None, travel: float | None) -> None:
    new, old = _pair()
    assert new.obstacle(l, r, rng, travel, known, mounts) == old.obstacle(l, r, rng, travel, known, mounts)


def test_a_changed_margin_is_not_answered_from_the_kept_paths() -> None:
    region = SweptRegion(FOOTPRINT, TRACK, 0.25, 0.05)
    ahead = np.array([[FOOTPRINT.front_x + 0.1, FOOTPRINT.width / 2.0 + 0.12]])  # clear of 5 cm, inside 15 cm
    assert not region.hits(0.15, 0.15, ahead).any()
    turn = region.fastest_point_m_s(0.1, -0.1)
    region.margin_m = 0.15
    assert region.hits(0.15, 0.15, ahead).any()
    # nor the kept speed of the fastest corner (it is a wider corner now)
    assert region.fastest_point_m_s(0.1, -0.1) == SweptRegion(FOOTPRINT, TRACK, 0.25, 0.15).fastest_point_m_s(0.1, -0.1) > turn
    assert ref.SweptRegion(FOOTPRINT, TRACK, 0.25, 0.15).hits(0.15, 0.15, ahead).any()


step = st.tuples(
    st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-0.6, 0.6),  # the pose's change this cycle
    st.lists(st.one_of(reading, st.just(math.nan), st.floats(0.03, 1.6)), min_size=6, max_size=6),
    explained, fired, st.sampled_from([1.0, 0.0, 0.4]),  # seconds since the last update
)


def _state(memory: object) -> list[bytes]:
    return [np.ascontiguousarray(getattr(memory, name)).tobytes()
            for name in ("_points", "_times", "_confirmed", "_origins", "_source")] + [
        np.array([getattr(memory, "_clock_s")]).tobytes()]


@settings(max_examples=200, deadline=None)
@given(st.lists(step, min_size=1, max_size=25), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-3.2, 3.2))
def test_echo_memory_remembers_and_forgets_as_the_plain_one(steps: list, x: float, y: float, th: float) -> None:
    from wheelchaird.governor import EchoMemory

    new, old = EchoMemory(SONARS), ref.EchoMemory(SONARS)
    t = 0.0
    for dx, dy, dth, rng, known, mounts, dt in steps:
        x, y, th, t = x + dx, y + dy, th + dth, t + dt
        pose = (x, y, th)
        new.update(t, pose, rng, known, mounts)
        old.update(t, pose, rng, known, mounts)
        assert _state(new) == _state(old)
        assert _bits(new.points_body(pose)) == _bits(old.points_body(pose))
        for sectors in ([0, 1, 2], [4, 1, 5]):
            assert new.sector_ranges(pose, sectors) == old.sector_ranges(pose, sectors)
            assert new.sector_ranges(pose, sectors, body=new.points_body(pose)) == old.sector_ranges(pose, sectors)


delay = st.one_of(st.floats(0.0, 1.5), st.sampled_from([0.0, 0.05, 0.0671, 0.1, 0.3, 1.0, 2.0, -0.1, math.nan, math.inf]))


@settings(max_examples=400, deadline=None)
@given(limits, speed, speed, speed, speed, delay)
def test_the_ramp_stays_within_its_reach(limits: GovernorSettings, pl: float, pr: float, l: float, r: float,
                                         delay_s: float) -> None:
    # ramp_contact skips the points beyond this reach (plus the footprint's): it must bound every pose
    # of both ramps it tests, the one held for the command's delay and the one without it
    g = Governor(limits, FOOTPRINT, TRACK, SONARS)
    g.previous = (pl, pr)
    g.command_delay_s = delay_s
    reach = g._ramp_reach_m((l, r))
    for hold in (None, 0):
        assert np.abs(g.ramp_trajectory((l, r), hold)[:, :2]).max() <= reach


@settings(max_examples=400, deadline=None)
@given(limits, speed, speed, speed, speed, delay, points)
def test_the_ramp_with_a_command_delay_equals_the_one_before(limits: GovernorSettings, pl: float, pr: float,
                                                             l: float, r: float, delay_s: float, pts: np.ndarray) -> None:
    # against the ramp as it was at 7c28927 (tests/wheelchaird/reference/governor_v1.py): the two ramps
    # (held for the delay, and not) simulated and tested one after the other
    new = Governor(limits, FOOTPRINT, TRACK, SONARS)
    old = ref_v1.Governor(limits, FOOTPRINT, TRACK, SONARS)
    for g in (new, old):
        g.previous = (pl, pr)
        g.command_delay_s = delay_s
    for hold in (None, 0, 3):
        assert _bits(new.ramp_trajectory((l, r), hold)) == _bits(old.ramp_trajectory((l, r), hold))
    assert new.ramp_contact((l, r), pts) == old.ramp_contact((l, r), pts)


@settings(max_examples=300, deadline=None)
@given(limits, speed, speed, speed, speed, delay, ranges, points, explained, fired)
def test_apply_with_a_command_delay_equals_the_one_before(limits: GovernorSettings, l: float, r: float, pl: float,
                                                          pr: float, delay_s: float, rng: list[float | None],
                                                          pts: np.ndarray, known: list[bool] | None,
                                                          mounts: list[SonarMount] | None) -> None:
    new = Governor(limits, FOOTPRINT, TRACK, SONARS)
    old = ref_v1.Governor(limits, FOOTPRINT, TRACK, SONARS)
    for g in (new, old):
        g.reset(pl, pr)
        g.command_delay_s = delay_s
    remembered = pts if len(pts) else None
    assert new.apply(l, r, rng, remembered, known, mounts) == old.apply(l, r, rng, remembered, known, mounts)
    assert _bits(np.array(new.previous)) == _bits(np.array(old.previous))
    assert new.apply(r, l, rng, remembered, known, mounts) == old.apply(r, l, rng, remembered, known, mounts)


def test_the_delayed_ramp_tests_see_both_ramps_and_some_contacts() -> None:
    # the equivalence above is only worth something if the delay changes the poses and some points are met
    g = ref_v1.Governor(GovernorSettings(), FOOTPRINT, TRACK, SONARS)
    g.previous, g.command_delay_s = (0.25, 0.1), 0.2
    assert len(g.ramp_trajectory((0.1, 0.25))) > len(g.ramp_trajectory((0.1, 0.25), 0))
    ahead = np.array([[FOOTPRINT.front_x + 0.3, 0.0]])
    assert g.ramp_contact((0.25, 0.25), ahead) and not g.ramp_contact((0.25, 0.25), -ahead * 10)
