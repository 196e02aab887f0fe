"""Intermediate target points: the grid route on the known map and how the seeker follows it."""

from __future__ import annotations

import math

import numpy as np

from wheelchaird.route import Route, RouteFollower, RoutePlanner, RouteSettings

ROOM = [((0.0, 0.0), (8.0, 0.0)), ((8.0, 0.0), (8.0, 6.0)), ((8.0, 6.0), (0.0, 6.0)), ((0.0, 6.0), (0.0, 0.0))]
BOX = np.array([[3.5, 2.5], [4.5, 2.5], [4.5, 3.5], [3.5, 3.5]])


def _segments(walls, polygons=()) -> np.ndarray:
    rows = [(a[0], a[1], b[0], b[1]) for a, b in walls]
    for poly in polygons:
        for i in range(len(poly)):
            a, b = poly[i], poly[(i + 1) % len(poly)]
            rows.append((a[0], a[1], b[0], b[1]))
    return np.array(rows, dtype=float)


def _clearance_along(route: Route, segments: np.ndarray, step: float = 0.02) -> float:
    """Least distance of the polyline to any segment (sampled every 2 cm)."""
    s = np.arange(0.0, route.length_m + step, step)
    pts = np.array([route.at(v) for v in s])
    a, b = segments[:, 0:2], segments[:, 2:4]
    ab = b - a
    t = np.clip(((pts[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    d = np.hypot(*(pts[:, None, :] - a - t[..., None] * ab).transpose(2, 0, 1))
    return float(d.min())


def test_route_goes_round_a_box_and_keeps_its_distance() -> None:
    seg = _segments(ROOM, [BOX])
    planner = RoutePlanner(seg, [BOX])
    route = planner.plan((1.0, 3.0), (7.0, 3.0))
    assert route is not None
    assert np.allclose(route.points[0], (1.0, 3.0)) and np.allclose(route.points[-1], (7.0, 3.0))
    assert route.length_m > 6.0 + 0.3  # not through the box
    # never closer than the hard clearance to anything, less a cell for the grid
    assert _clearance_along(route, seg) >= planner.settings.hard_m - planner.settings.cell_m
    # with nothing in the way the route is the straight line
    free = RoutePlanner(_segments(ROOM), [])
    straight = free.plan((1.0, 3.0), (7.0, 3.0))
    assert straight is not None and len(straight.points) == 2
    assert math.isclose(straight.length_m, 6.0)


def test_route_takes_a_door_through_its_middle() -> None:
    # two rooms, a 0.9 m door in the wall x = 4 between y = 2.55 and 3.45
    walls = ROOM + [((4.0, 0.0), (4.0, 2.55)), ((4.0, 3.45), (4.0, 6.0))]
    planner = RoutePlanner(_segments(walls), [])
    route = planner.plan((1.0, 0.8), (7.0, 5.2))
    assert route is not None
    s = np.linspace(0.0, route.length_m, 2000)
    pts = np.array([route.at(v) for v in s])
    crossing = pts[np.argmin(np.abs(pts[:, 0] - 4.0))]
    assert abs(crossing[1] - 3.0) <= 0.1  # the door's centre line, not a jamb
    # it meets the door nearly head-on: the route runs across the wall plane there
    near = pts[np.abs(pts[:, 0] - 4.0) < 0.3]
    heading = np.arctan2(*(near[-1] - near[0])[::-1])
    assert abs(heading) < math.radians(30)


def test_no_route_into_an_obstacle_or_a_closed_room() -> None:
    planner = RoutePlanner(_segments(ROOM, [BOX]), [BOX])
    assert planner.plan((1.0, 3.0), (4.0, 3.0)) is None  # the goal is inside the box
    closed = ROOM + [((4.0, 0.0), (4.0, 6.0))]
    planner = RoutePlanner(_segments(closed), [])
    assert planner.plan((1.0, 3.0), (7.0, 3.0)) is None


def test_remembered_echoes_are_routed_round() -> None:
    planner = RoutePlanner(_segments(ROOM), [])
    # a wall of echo points across the straight line (an unmapped carton the chair heard)
    echoes = np.column_stack([np.full(13, 4.0), np.linspace(2.4, 3.6, 13)])
    route = planner.plan((1.0, 3.0), (7.0, 3.0), echoes)
    assert route is not None and len(route.points) > 2
    d = np.hypot(*(np.array([route.at(v) for v in np.linspace(0, route.length_m, 500)])[:, None, :]
                   - echoes[None, :, :]).transpose(2, 0, 1)).min()
    assert d >= planner.settings.hard_m - planner.settings.cell_m


def test_follower_steers_at_the_route_and_replans() -> None:
    settings = RouteSettings(replan_every=3, lookahead_m=1.0)
    follower = RouteFollower(RoutePlanner(_segments(ROOM, [BOX]), [BOX], settings))
    steer = follower.steer((1.0, 3.0, 0.0), (7.0, 3.0))
    assert steer is not None
    remaining, phi = steer
    assert remaining > 6.0  # along the route, round the box
    assert 0.05 < abs(phi) < math.pi / 2  # not at the box straight ahead, but forward
    first = follower.route
    follower.steer((1.0, 3.0, 0.0), (7.0, 3.0))
    assert follower.route is first  # kept between re-plans
    for _ in range(3):
        follower.steer((1.0, 3.0, 0.0), (7.0, 3.0))
    assert follower.route is not first  # planned again
    # a new goal: a new route at once
    follower.steer((1.0, 3.0, 0.0), (1.0, 5.0))
    assert follower.route is not None and np.allclose(follower.route.points[-1], (1.0, 5.0))
    # the chair pointing at the goal along a straight route: no turn asked
    remaining, phi = follower.steer((1.0, 3.0, math.pi / 2), (1.0, 5.0))  # type: ignore[misc]
    assert abs(phi) < 1e-6 and math.isclose(remaining, 2.0, abs_tol=1e-6)
