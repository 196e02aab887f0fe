"""The safety governor: limits, non-finite input, and the geometric obstacle stop."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.wheelchaird.default_chair import FOOTPRINT, TRACK
from tests.wheelchaird.default_chair import SONARS as DEFAULT_SONARS
from wheelchaird.governor import (
    Governor,
    GovernorResult,
    GovernorSettings,
    SonarMount,
    SweptRegion,
    echo_arc,
)

# the default chair's mounts: left, front, right, rear
SONARS = DEFAULT_SONARS[:4]
FAR = [None, None, None, None]


def governor(**kw: float) -> Governor:
    return Governor(GovernorSettings(**kw), FOOTPRINT, TRACK, SONARS)


def test_free_command_passes_unchanged() -> None:
    g = governor()
    out = g.apply(0.2, 0.15, FAR)
    assert (out.left_m_s, out.right_m_s) == (0.2, 0.15)
    assert not out.stopped


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_command_gives_zero(bad: float) -> None:
    g = governor()
    g.apply(0.2, 0.2, FAR)
    out = g.apply(bad, 0.1, FAR)
    assert (out.left_m_s, out.right_m_s) == (0.0, 0.0) and out.stopped
    out = g.apply(0.1, bad, FAR)
    assert (out.left_m_s, out.right_m_s) == (0.0, 0.0)


def test_non_finite_range_gives_zero() -> None:
    out = governor().apply(0.1, 0.1, [None, math.nan, None, None])
    assert (out.left_m_s, out.right_m_s) == (0.0, 0.0) and out.stopped


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_remembered_point_gives_zero(bad: float) -> None:
    # a NaN point is "not near" every geometric test: far points alone pass, a non-finite one stops
    g = governor()
    assert not g.apply(0.2, 0.2, FAR, np.array([[5.0, 5.0]])).stopped
    out = governor().apply(0.2, 0.2, FAR, np.array([[5.0, 5.0], [bad, 0.0]]))
    assert (out.left_m_s, out.right_m_s) == (0.0, 0.0) and out.stopped
    assert out.reason is not None and out.reason.startswith("non-finite")  # the daemon makes it a fault


@pytest.mark.parametrize("field", ["x", "y", "theta", "half_angle"])
def test_a_non_finite_sensor_pose_gives_zero(field: str) -> None:
    mounts = list(SONARS)
    assert not governor().apply(0.2, 0.2, [None, None, 2.5, None], mounts=mounts).stopped
    mounts[1] = dataclasses.replace(mounts[1], **{field: math.nan})
    out = governor().apply(0.2, 0.2, [None, 0.3, None, None], mounts=mounts)
    assert (out.left_m_s, out.right_m_s) == (0.0, 0.0) and out.stopped
    assert out.reason is not None and out.reason.startswith("non-finite")


def test_speed_limit_keeps_the_ratio() -> None:
    g = governor(max_wheel_speed_m_s=0.25, max_accel_m_s2=10.0)
    out = g.apply(0.5, 0.25, FAR)
    assert out.left_m_s == pytest.approx(0.25)
    assert out.right_m_s == pytest.approx(0.125)
    assert out.reason == "speed limit"


def test_acceleration_limit_per_period() -> None:
    g = governor(max_accel_m_s2=0.1, period_s=1.0)
    speeds = [g.apply(0.25, -0.25, FAR) for _ in range(4)]
    assert [round(o.left_m_s, 6) for o in speeds] == [0.1, 0.2, 0.25, 0.25]
    assert [round(o.right_m_s, 6) for o in speeds] == [-0.1, -0.2, -0.25, -0.25]
    # deceleration is limited the same way (the board ramps both ways)
    assert g.apply(0.0, 0.0, FAR).left_m_s == pytest.approx(0.15)


@given(
    st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=20),
)
def test_output_always_within_limits(commands: list[tuple[float, float]]) -> None:
    g = governor(max_wheel_speed_m_s=0.25, max_accel_m_s2=0.1)
    prev = (0.0, 0.0)
    for left, right in commands:
        out = g.apply(left, right, FAR)
        for now, before in zip((out.left_m_s, out.right_m_s), prev):
            assert abs(now) <= 0.25 + 1e-12
            assert abs(now - before) <= 0.1 + 1e-12
        prev = (out.left_m_s, out.right_m_s)


def test_front_echo_under_stop_distance_stops_forward_motion() -> None:
    out = governor().apply(0.2, 0.2, [None, 0.20, None, None])
    assert out.stopped and (out.left_m_s, out.right_m_s) == (0.0, 0.0)
    assert "sensor 1" in (out.reason or "")


def test_front_echo_beyond_stop_distance_does_not_stop() -> None:
    out = governor().apply(0.2, 0.2, [None, 0.40, None, None])
    assert not out.stopped


def test_front_echo_does_not_stop_reverse() -> None:
    out = governor().apply(-0.1, -0.1, [None, 0.10, None, None])
    assert not out.stopped
    assert out.left_m_s == pytest.approx(-0.1)


def test_rear_echo_stops_reverse_only() -> None:
    assert governor().apply(-0.1, -0.1, [None, None, None, 0.1]).stopped
    assert not governor().apply(0.1, 0.1, [None, None, None, 0.1]).stopped


def test_door_jamb_beside_the_chair_does_not_stop_it() -> None:
    # A 0.9 m door: the jamb is 0.45 m from the centre line, 0.125 m beyond the
    # chair's side. The left sensor (facing 60 degrees left) hears it at
    # (0.45 - 0.30) / sin(60 deg) = 0.17 m: inside the stop distance, but
    # outside the corridor the chair sweeps going straight.
    range_m = (0.45 - 0.30) / math.sin(1.05)
    assert range_m < 0.25
    out = governor().apply(0.2, 0.2, [range_m, None, range_m, None])
    assert not out.stopped


def test_side_echo_stops_a_turn_towards_it() -> None:
    # The same jamb, but now the chair curves to the left: its front edge
    # sweeps over the echo. Curving right, it moves away.
    range_m = (0.45 - 0.30) / math.sin(1.05)
    assert governor().apply(0.1, 0.2, [range_m, None, None, None]).stopped
    assert not governor().apply(0.2, 0.1, [range_m, None, None, None]).stopped


def test_echo_grazing_the_side_stops_a_spin_but_not_straight_travel() -> None:
    # 5 cm from the left sensor, 60 degrees left: a point just beside the
    # chair's front-left side, inside the margin band. Going straight it stays
    # beside; turning on the spot to the left, the side swings into it.
    assert governor().apply(-0.15, 0.15, [0.05, None, None, None]).stopped
    assert not governor().apply(0.2, 0.2, [0.05, None, None, None]).stopped


def test_spin_with_nothing_near_passes() -> None:
    assert not governor().apply(-0.15, 0.15, [1.0, 1.0, 1.0, 1.0]).stopped


def test_swept_region_forward_is_the_corridor() -> None:
    region = SweptRegion(FOOTPRINT, TRACK, stop_distance_m=0.25, margin_m=0.05)
    front = FOOTPRINT.front_x
    inside = np.array([[front + 0.01, 0.0], [front + 0.24, 0.37], [front + 0.24, -0.37]])
    outside = np.array([[front + 0.27, 0.0], [front + 0.1, 0.39], [0.3, 0.40], [front + 0.1, -0.40]])
    assert region.hits(0.2, 0.2, inside).all()
    assert not region.hits(0.2, 0.2, outside).any()


def test_swept_region_on_the_spot_covers_the_corner_arcs() -> None:
    region = SweptRegion(FOOTPRINT, TRACK, stop_distance_m=0.25, margin_m=0.0)
    corner = np.array([FOOTPRINT.front_x, FOOTPRINT.width / 2])
    radius = float(np.hypot(*corner))
    # turning left (counter-clockwise), the front-left corner moves towards +y
    ahead = radius * np.array([math.cos(math.atan2(corner[1], corner[0]) + 0.2),
                               math.sin(math.atan2(corner[1], corner[0]) + 0.2)])
    beyond = corner * (radius + 0.1) / radius
    assert region.hits(-0.1, 0.1, ahead[None, :] * 0.97).all()
    assert not region.hits(-0.1, 0.1, beyond[None, :]).any()
    # turning right instead, the same corner moves away from that point
    assert not region.hits(0.1, -0.1, ahead[None, :] * 0.97).any()


def test_echo_arc_spans_the_beam() -> None:
    arc = echo_arc(SONARS[1], 0.5)
    angles = np.arctan2(arc[:, 1] - SONARS[1].y, arc[:, 0] - SONARS[1].x)
    assert angles.min() == pytest.approx(-0.26)
    assert angles.max() == pytest.approx(0.26)
    assert np.hypot(arc[:, 0] - 0.8, arc[:, 1]) == pytest.approx(np.full(len(arc), 0.5))


def test_stop_resets_the_ramp() -> None:
    g = governor(max_accel_m_s2=0.1)
    g.apply(0.1, 0.1, FAR)
    assert g.apply(0.2, 0.2, [None, 0.1, None, None]).stopped
    out = g.apply(0.25, 0.25, FAR)
    assert out.left_m_s == pytest.approx(0.1)


# ---- speed scaled to the stopping travel ---------------------------------------------

def test_slows_down_instead_of_stopping_when_an_echo_is_ahead_but_beyond_the_stop_distance() -> None:
    # at 0.25 m/s the travel to the next decision plus braking is 0.25 + 0.25 + 0.125 m
    g = governor(max_accel_m_s2=10.0)
    out = g.apply(0.25, 0.25, [None, 0.45, None, None])
    assert not out.stopped
    assert 0.0 < out.left_m_s < 0.25 and out.left_m_s == pytest.approx(out.right_m_s)
    assert "slowed" in (out.reason or "")


def test_travel_grows_with_speed() -> None:
    g = governor()
    assert g.travel_m(0.0, 0.0) == pytest.approx(0.25)
    assert g.travel_m(0.1, 0.1) < g.travel_m(0.25, 0.25)


# ---- remembered echoes and walls -------------------------------------------------------

def test_remembered_point_in_the_path_stops_the_chair() -> None:
    g = governor()
    point = np.array([[FOOTPRINT.front_x + 0.1, -0.3]])  # ahead of the front-right corner: no beam sees it
    assert g.apply(0.2, 0.2, FAR, point).stopped
    assert not g.apply(0.2, 0.2, FAR, np.array([[FOOTPRINT.front_x + 0.1, -0.6]])).stopped


def test_echo_memory_keeps_what_left_the_beam_and_forgets_what_a_beam_sees_through() -> None:
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS)
    # t = 0, at the origin: the front sensor hears something 0.9 m ahead
    memory.update(0.0, (0.0, 0.0, 0.0), [None, 0.9, None, None])
    assert len(memory) > 0
    # 0.5 m further on the front sensor hears nothing ahead (the carton is off to the
    # right, outside the narrow beam): the arc points it looks through are forgotten,
    # the ones off its axis are kept, in the body frame of the new pose
    memory.update(1.0, (0.5, 0.0, 0.0), [None, None, None, None])
    kept = memory.points_body((0.5, 0.0, 0.0))
    assert len(kept) > 0
    assert np.all(np.abs(kept[:, 1]) > 0.05)
    assert np.allclose(np.hypot(kept[:, 0] - 0.3, kept[:, 1]), 0.9, atol=1e-9)
    # they feed the sector ranges (left / front / right of the front sensor)
    sectors = memory.sector_ranges((0.5, 0.0, 0.0), [0, 1, 2])
    assert sectors[0] is not None and sectors[2] is not None
    # a parked chair keeps them: the memory ages only while the chair moves
    memory.update(100.0, (0.5, 0.0, 0.0), [None, None, None, None])
    assert len(memory) == len(kept)
    # 40 s of motion later: too old, forgotten
    memory.update(140.0, (0.55, 0.0, 0.0), [None, None, None, None])
    assert len(memory) == 0


def test_echo_memory_forgets_points_out_of_reach() -> None:
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS)
    memory.update(0.0, (0.0, 0.0, 0.0), [0.5, None, None, None])
    memory.update(1.0, (10.0, 0.0, 0.0), [None, None, None, None])
    assert len(memory) == 0


def test_the_ramp_from_the_present_motion_is_checked_not_only_the_commanded_motion() -> None:
    # A point 0.1 m ahead of the front edge, on the centre line: a turn on the spot
    # does not reach it, but a chair still rolling forward at 0.25 m/s does while its
    # wheels ramp towards that turn.
    ahead = np.array([[FOOTPRINT.front_x + 0.1, 0.0]])
    at_rest = governor()
    assert not at_rest.apply(-0.1, 0.1, FAR, ahead).stopped
    rolling = governor()
    rolling.reset(0.25, 0.25)
    assert rolling.ramp_trajectory((0.0, 0.1))[-1][0] > 0.1  # it keeps going forward while braking
    assert rolling.apply(-0.1, 0.1, FAR, ahead).stopped


def test_apply_moving_judges_the_command_from_the_given_motion_not_the_last_one_passed() -> None:
    # the acceleration limit starts at `moving`: from 0.2 m/s a stop is 0.1 m/s a period away
    g = governor(max_accel_m_s2=0.1, period_s=1.0)
    assert g.apply(0.0, 0.0, FAR).left_m_s == 0.0
    out = g.apply(0.0, 0.0, FAR, moving=(0.2, 0.2))
    assert (out.left_m_s, out.right_m_s) == pytest.approx((0.1, 0.1))
    assert g.previous == (out.left_m_s, out.right_m_s)  # what it passed is the next ramp's start
    # the ramp starts there too: a turn on the spot is clear from rest, not from a forward roll,
    # whatever this governor passed last
    ahead = np.array([[FOOTPRINT.front_x + 0.1, 0.0]])
    g = governor()
    assert not g.apply(-0.1, 0.1, FAR, ahead, moving=(0.0, 0.0)).stopped
    assert g.apply(-0.1, 0.1, FAR, ahead, moving=(0.25, 0.25)).stopped
    assert not g.apply(-0.1, 0.1, FAR, ahead, moving=(0.0, 0.0)).stopped
    # a non-finite speed in `moving` counts as rest, as in `reset`
    from_nan = governor(max_accel_m_s2=0.1).apply(0.2, 0.2, FAR, moving=(math.nan, 0.2))
    assert (from_nan.left_m_s, from_nan.right_m_s) == pytest.approx((0.1, 0.2))


def test_echo_memory_does_not_keep_echoes_the_map_explains() -> None:
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS)
    memory.update(0.0, (0.0, 0.0, 0.0), [0.5, 0.9, None, None], explained=[True, False, False, False])
    kept = memory.points_body((0.0, 0.0, 0.0))
    # only the front echo's arc: the left one is a mapped wall (the governor checks walls itself)
    assert len(kept) > 0
    assert np.allclose(np.hypot(kept[:, 0] - 0.8, kept[:, 1]), 0.9)


def test_escape_motions_are_checked_like_forward_ones() -> None:
    # what the daemon's escape asks for (slow turn on the spot, slow reversal) is refused
    # when a remembered point or wall lies where the swept footprint goes
    g = governor()
    # a point just outside the front-left corner, on the circle that corner sweeps
    # turning left on the spot (radius |corner|): a left turn swings into it
    corner = np.array([FOOTPRINT.front_x, FOOTPRINT.width / 2])
    angle = math.atan2(corner[1], corner[0]) + 0.15
    point = np.hypot(*corner) * np.array([[math.cos(angle), math.sin(angle)]])
    assert g.apply(-0.1, 0.1, FAR, point).stopped
    g.reset()
    assert not g.apply(0.1, -0.1, FAR, point).stopped  # turning right swings away from it
    g.reset()
    # a point 0.1 m behind the back edge: reversing is refused, going forward is not
    behind = np.array([[FOOTPRINT.back_x - 0.1, 0.0]])
    assert g.apply(-0.1, -0.1, FAR, behind).stopped
    g.reset()
    assert not g.apply(0.1, 0.1, FAR, behind).stopped


def test_a_parked_chair_hearing_the_same_echo_keeps_a_bounded_memory() -> None:
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS)
    memory.update(0.0, (0.0, 0.0, 0.0), [0.6, 0.9, None, None])
    once = len(memory)
    for k in range(1, 200):
        memory.update(float(k), (0.0, 0.0, 0.0), [0.6, 0.9, None, None])
    assert 0 < len(memory) <= once  # the same arcs are not stored 200 times


def _reading(mount, pose, pole) -> float | None:
    """What `mount` at the chair's `pose` hears of a thin pole: its distance, if inside the beam."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    sx, sy = x + c * mount.x - s * mount.y, y + s * mount.x + c * mount.y
    off = math.remainder(math.atan2(pole[1] - sy, pole[0] - sx) - th - mount.theta, math.tau)
    return math.hypot(pole[0] - sx, pole[1] - sy) if abs(off) <= mount.half_angle else None


def test_a_point_two_views_agree_on_is_confirmed_and_the_arcs_spread_is_not() -> None:
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS)
    pole = (2.0, 0.0)
    # heard ahead from the origin, then from 0.6 m to the left, turned towards it
    for t, pose in enumerate([(0.0, 0.0, 0.0), (0.0, 0.6, -0.3)]):
        ranges = [_reading(m, pose, pole) for m in SONARS]
        assert ranges[1] is not None
        memory.update(float(t), pose, ranges)
    world = memory.points_body((0.0, 0.0, 0.0))  # the odometry frame is the world here
    confirmed = memory.confirmed
    assert confirmed.any() and not confirmed.all()
    gap = np.hypot(world[:, 0] - pole[0], world[:, 1] - pole[1])
    assert confirmed[np.argmin(gap)]  # the arc point at the pole is confirmed
    assert np.all(gap[confirmed] < 0.35)
    # the first arc's end on the far side from the second view is not
    first_arc_end = np.argmax(world[:, 1])
    assert not confirmed[first_arc_end]


def test_the_same_view_again_confirms_nothing() -> None:
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS)
    for k in range(5):  # a parked chair hears the same echo: no second view
        memory.update(float(k), (0.0, 0.0, 0.0), [None, 0.9, None, None])
    assert len(memory) > 0 and not memory.confirmed.any()


def test_a_confirmed_obstacle_beside_the_chair_is_never_forgotten_by_age() -> None:
    # paper-exp1 seed 108: the carton was heard as the chair passed it, then lay
    # beside the chair, where no beam looks, while the chair manoeuvred for longer
    # than memory_s; it must still be there when the chair turns towards it
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS, memory_s=30.0)
    pole = (0.3, 1.0)
    for t, x in enumerate((-0.85, -0.7)):  # the left beam hears it twice, 0.15 m apart
        ranges = [_reading(m, (x, 0.0, 0.0), pole) for m in SONARS]
        assert ranges[0] is not None
        memory.update(float(t), (x, 0.0, 0.0), ranges)
    confirmed = int(memory.confirmed.sum())
    assert confirmed > 0
    # then 100 s of wiggling on the spot beside it: the age clock runs, no beam looks there
    for k in range(100):
        pose = (0.0, 0.0, 0.02 * (-1) ** k)
        ranges = [_reading(m, pose, pole) for m in SONARS]
        assert ranges == [None, None, None, None]
        memory.update(2.0 + k, pose, ranges)
    assert int(memory.confirmed.sum()) == confirmed
    assert len(memory) == confirmed  # the arcs' unconfirmed spread has aged out
    # beyond hold_within_m the confirmed points age like any other
    memory.update(200.0, (2.5, 0.0, 0.0), [None, None, None, None])
    memory.update(240.0, (2.6, 0.0, 0.0), [None, None, None, None])
    assert len(memory) == 0


def test_an_echo_the_map_explains_is_checked_as_the_mapped_surface_not_as_its_whole_arc() -> None:
    # a corner ranger (front-left, looking 0.35 rad out) hears a door jamb 0.5 m away, well
    # outside the chair's side; its echo's arc spreads across the whole beam, into the corridor
    corner = SonarMount(0.80, 0.30, 0.35, 0.26)
    g = Governor(GovernorSettings(), FOOTPRINT, TRACK, SONARS + [corner])
    jamb = np.array([[corner.x + 0.5 * math.cos(0.6), corner.y + 0.5 * math.sin(0.6)]])
    assert jamb[0, 1] > FOOTPRINT.width / 2 + 0.2
    ranges = FAR + [0.5]
    assert g.apply(0.2, 0.2, ranges, jamb).left_m_s < 0.2  # the arc slows the chair down
    g.reset()
    # the map explains it: the jamb itself (among the wall points) is what is checked
    assert g.apply(0.2, 0.2, ranges, jamb, explained=[False] * 4 + [True]) == GovernorResult(0.2, 0.2)
    g.reset()
    assert g.apply(0.2, 0.2, ranges, jamb, explained=[False] * 5).left_m_s < 0.2


def test_an_echo_is_drawn_from_where_its_sensor_fired() -> None:
    # the front sensor heard something 0.4 m ahead, but fired from 0.9 m to the chair's
    # left of where it is now: the echo lies off to the left, clear of the corridor
    g = governor()
    front = SONARS[1]
    moved = [SONARS[0], SonarMount(front.x, 0.9, 0.0, front.half_angle), SONARS[2], SONARS[3]]
    ranges = [None, 0.4, None, None]
    assert g.apply(0.15, 0.15, ranges).left_m_s < 0.15  # slowed for it
    g.reset()
    assert g.apply(0.15, 0.15, ranges, mounts=moved) == GovernorResult(0.15, 0.15)


def test_a_beam_from_another_direction_does_not_clear_what_it_cannot_have_heard() -> None:
    # a face heard head-on by the front sensor; a beam meeting the same spot from far off
    # that line of sight would have its echo reflected away (specular): its silence clears nothing
    from wheelchaird.governor import EchoMemory

    memory = EchoMemory(SONARS)
    memory.update(0.0, (0.0, 0.0, 0.0), [None, 1.0, None, None])  # heard at (1.8, 0)
    n = len(memory)
    # the chair now stands 1.2 m to the side, facing the spot across: the front beam
    # looks through it at about 70 degrees to the first line of sight, and hears nothing
    memory.update(1.0, (1.8, -1.2 - 0.8, math.pi / 2), [None, None, None, None])
    assert len(memory) == n
    # from where it was heard, the same silence does clear it
    memory.update(2.0, (0.0, 0.0, 0.0), [None, None, None, None])
    assert len(memory) < n
