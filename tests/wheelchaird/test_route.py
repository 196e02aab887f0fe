"""Intermediate target points: the grid route on the known map and how the seeker follows it."""

from __future__ import annotations

import math

import numpy as np
import pytest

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
    assert follower.route is first and follower.kept == 1  # due, but nothing new was heard: kept
    near = first.at(2.0) + np.array([0.0, 0.3])  # an echo beside the route
    for _ in range(3):
        follower.steer((1.0, 3.0, 0.0), (7.0, 3.0), np.array([near]))
    assert follower.route is not first and follower.kept == 1  # planned again, round it
    # a new goal: a new route at once
    follower.steer((1.0, 3.0, 0.0), (1.0, 5.0))
    assert follower.route is not None and np.allclose(follower.route.points[-1], (1.0, 5.0))
    # the chair pointing at the goal along a straight route: no turn asked
    remaining, phi = follower.steer((1.0, 3.0, math.pi / 2), (1.0, 5.0))  # type: ignore[misc]
    assert abs(phi) < 1e-6 and math.isclose(remaining, 2.0, abs_tol=1e-6)


# --- the compiled search, the grid, doors, the footprint and no route --------------------------

import heapq  # noqa: E402

from wheelchaird.route_doors import find_doors  # noqa: E402
from wheelchaird.route_grid import segment_distance  # noqa: E402

DOOR_WALLS = ROOM + [((4.0, 0.0), (4.0, 2.55)), ((4.0, 3.45), (4.0, 6.0))]  # 0.9 m door at (4, 3)


def _reference_cost(factor: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> float:
    """Textbook Dijkstra (heapq) on the 8-connected grid: a step into a cell costs length x factor."""
    ny, nx = factor.shape
    best = {start: 0.0}
    heap = [(0.0, start)]
    while heap:
        g, (x, y) = heapq.heappop(heap)
        if (x, y) == goal:
            return g
        if g > best[(x, y)]:
            continue
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                x2, y2 = x + dx, y + dy
                if (dx, dy) == (0, 0) or not (0 <= x2 < nx and 0 <= y2 < ny) or not np.isfinite(factor[y2, x2]):
                    continue
                g2 = g + math.hypot(dx, dy) * factor[y2, x2]
                if g2 < best.get((x2, y2), math.inf):
                    best[(x2, y2)] = g2
                    heapq.heappush(heap, (g2, (x2, y2)))
    return math.inf


def test_the_cost_to_go_field_is_the_cheapest_way_and_its_path_costs_that() -> None:
    planner = RoutePlanner(_segments(ROOM, [BOX]), [BOX])
    clear = planner.clearance()
    factor = planner._factor(clear)
    goal, start = planner.cell_of((7.0, 3.2)), planner.cell_of((1.0, 2.9))
    field = planner._field(goal[1] * planner.nx + goal[0])  # the map's: `clear` has no echoes
    cells = field.path(start[1] * planner.nx + start[0])
    assert cells is not None and cells[-1] == goal[1] * planner.nx + goal[0]
    expected = _reference_cost(factor, start, goal)
    assert field.cost[cells[0]] == pytest.approx(expected, rel=1e-9)
    walked = 0.0
    for a, b in zip(cells[:-1], cells[1:]):
        (ya, xa), (yb, xb) = divmod(a, planner.nx), divmod(b, planner.nx)
        assert max(abs(xa - xb), abs(ya - yb)) == 1  # neighbours
        walked += math.hypot(xa - xb, ya - yb) * factor[yb, xb]
    assert walked == pytest.approx(expected, rel=1e-9)


def test_a_plan_to_the_same_goal_on_the_same_grid_searches_nothing() -> None:
    planner = RoutePlanner(_segments(DOOR_WALLS), [])
    assert planner.plan((1.0, 1.0), (7.0, 5.0)) is not None
    searches = planner.fields.searches
    for x in (1.2, 1.5, 2.0, 2.5):
        assert planner.plan((x, 1.0), (7.0, 5.0)) is not None
    assert planner.fields.searches == searches
    # echoes change the grid: one search, then the same echoes from the same cell cost none
    echoes = np.array([[2.0, 3.0], [2.0, 3.1]])
    planner.plan((1.0, 1.0), (7.0, 5.0), echoes)
    planner.plan((1.01, 1.0), (7.0, 5.0), echoes + 0.001)  # the same cells
    assert planner.fields.searches == searches + 1


@pytest.mark.parametrize("echoes", [
    np.array([[2.0, 2.0], [2.1, 2.0], [2.2, 2.0]]),  # beside the map's route: its cost bounds the search
    np.column_stack([np.full(9, 4.0), np.linspace(2.6, 3.4, 9)]) + [0.0, 0.0],  # in the door: a guess, then all
    np.column_stack([np.linspace(1.5, 3.5, 21), np.full(21, 1.6)]),  # a fence across the room
], ids=["beside", "in-the-door", "fence"])
def test_the_search_round_echoes_finds_the_cheapest_way_where_the_whole_grid_would(echoes: np.ndarray) -> None:
    planner = RoutePlanner(_segments(DOOR_WALLS), [])
    start, goal = (1.0, 1.0), (7.0, 5.0)
    found = planner._cells(np.array(start), np.array(goal), echoes)
    clear = planner.clearance(echoes)
    expected = _reference_cost(planner._factor(clear), planner.cell_of(start), planner.cell_of(goal))
    if not math.isfinite(expected):
        assert found is None
        return
    assert found is not None
    cells = found[0]
    factor = planner._factor(clear)
    walked = sum(math.hypot(*np.subtract(divmod(b, planner.nx), divmod(a, planner.nx))) * factor.ravel()[b]
                 for a, b in zip(cells[:-1], cells[1:]))
    assert walked == pytest.approx(expected, rel=1e-9)


def test_the_windowed_search_round_random_echoes_is_as_cheap_as_the_whole_grid() -> None:
    """Echo clusters anywhere in the room (beside the route, in the door, round the start): the
    A* in a window round the changes, or the whole grid when the window cannot tell, finds a way
    exactly as cheap as a textbook Dijkstra on the whole grid; both branches are exercised."""
    planner = RoutePlanner(_segments(DOOR_WALLS), [])
    start, goal = (1.0, 1.0), (7.0, 5.0)
    rng = np.random.default_rng(5)
    branches = {"window": 0, "grid": 0}
    assert planner.plan(start, goal) is not None  # the map's field: searched once, before counting
    window, grid = planner.fields._toward_window, planner.fields._toward_grid

    def counted_window(*args):  # type: ignore[no-untyped-def]
        out = window(*args)
        branches["window"] += out is not False
        return out

    def counted_grid(*args):  # type: ignore[no-untyped-def]
        branches["grid"] += 1
        return grid(*args)

    planner.fields._toward_window = counted_window  # type: ignore[method-assign]
    planner.fields._toward_grid = counted_grid  # type: ignore[method-assign]
    for k in range(40):
        centre = rng.uniform([0.5, 0.5], [7.5, 5.5])
        echoes = centre + rng.normal(0.0, 0.3 if k % 2 else 0.8, (int(rng.integers(3, 30)), 2))
        found = planner._cells(np.array(start), np.array(goal), echoes)
        clear = planner.clearance(echoes)
        factor = planner._factor(clear)
        expected = _reference_cost(factor, planner.cell_of(start), planner.cell_of(goal))
        if not math.isfinite(expected):
            assert found is None
            continue
        assert found is not None
        cells = found[0]
        walked = sum(math.hypot(*np.subtract(divmod(b, planner.nx), divmod(a, planner.nx))) * factor.ravel()[b]
                     for a, b in zip(cells[:-1], cells[1:]))
        assert walked == pytest.approx(expected, rel=1e-9)
    assert branches["window"] > 0 and branches["grid"] > 0


def test_the_grid_clearance_is_the_exact_distance_up_to_its_cap() -> None:
    seg = _segments(DOOR_WALLS, [BOX])
    planner = RoutePlanner(seg, [BOX])
    g = planner.grid
    gx, gy = np.meshgrid(g.xs, g.ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    exact = np.min([segment_distance(pts, row) for row in seg], axis=0).reshape(g.ny, g.nx)
    inside = (gx > 3.5) & (gx < 4.5) & (gy > 2.5) & (gy < 3.5)
    exact[inside] = 0.0
    assert np.allclose(g.clearance, np.minimum(exact, g.cap_m))
    assert g.cap_m >= planner.settings.prefer_m


def test_doors_are_the_gaps_narrow_for_the_chair() -> None:
    doors = find_doors(_segments(DOOR_WALLS), 0.65, 1.2)
    assert len(doors) == 1
    door = doors[0]
    assert np.allclose(door.middle, (4.0, 3.0)) and door.width_m == pytest.approx(0.9)
    assert abs(abs(door.normal[0]) - 1.0) < 1e-9  # the axis runs across the wall x = 4
    wide = ROOM + [((4.0, 0.0), (4.0, 2.3)), ((4.0, 3.7), (4.0, 6.0))]  # 1.4 m: not a door
    assert find_doors(_segments(wide), 0.65, 1.2) == []
    narrow = ROOM + [((4.0, 0.0), (4.0, 2.7)), ((4.0, 3.3), (4.0, 6.0))]  # 0.6 m: the chair cannot pass
    assert find_doors(_segments(narrow), 0.65, 1.2) == []
    assert find_doors(_segments(ROOM, [BOX]), 0.65, 1.2) == []  # a box 2.5 m from every wall


def test_an_oblique_route_enters_the_door_on_its_axis_from_an_approach_point() -> None:
    planner = RoutePlanner(_segments(DOOR_WALLS), [])
    route = planner.plan((1.0, 0.8), (7.0, 5.2))
    assert route is not None and route.fits and len(route.gates) == 1
    gate = route.gates[0]
    s = planner.settings
    assert np.allclose(gate.point, (4.0 - s.approach_m, 3.0))
    assert gate.heading == pytest.approx(0.0)
    # from the approach point to the exit point the route runs on the axis y = 3
    s_gate = route.gate_s[0]
    on_axis = np.array([route.at(v) for v in np.linspace(s_gate, s_gate + s.approach_m + s.exit_m, 50)])
    assert np.allclose(on_axis[:, 1], 3.0, atol=1e-6)
    # head-on, from on the axis further out: the same approach point, a straight route
    straight = planner.plan((1.0, 3.0), (7.0, 3.0))
    assert straight is not None and np.allclose(straight.points[:, 1], 3.0)


def test_the_rectangle_is_checked_along_the_route_with_its_swept_corners() -> None:
    planner = RoutePlanner(_segments(DOOR_WALLS), [])
    fit = planner.fit
    clear = planner.clearance()
    # on the door's axis the 0.65 m chair passes the 0.9 m door
    assert fit.first_misfit(np.array([[1.0, 3.0], [7.0, 3.0]]), clear) is None
    # 0.3 m off the axis its side meets the jamb
    assert fit.first_misfit(np.array([[1.0, 3.3], [7.0, 3.3]]), clear) is not None
    # a turn on the spot 0.5 m from a wall sweeps the front corners into it (they reach 0.86 m),
    # the same turn 1.2 m out does not
    assert fit.first_misfit(np.array([[2.0, 0.5], [5.0, 0.5], [5.0, 2.5]]), clear) is not None
    assert fit.first_misfit(np.array([[1.0, 1.2], [2.5, 1.2], [2.5, 2.5]]), clear) is None


def test_the_follower_turns_onto_the_axis_at_the_gate_then_follows_it() -> None:
    follower = RouteFollower(RoutePlanner(_segments(DOOR_WALLS), []))
    goal = (7.0, 5.2)
    d, phi = follower.steer((1.0, 0.8, 0.0), goal)  # type: ignore[misc]
    gate = follower.route.gates[0]  # type: ignore[union-attr]
    assert not follower.aligning and d < 3.0  # heading for the gate, slowing there
    # at the gate, facing 90 degrees off the axis: a turn on the spot towards it
    at_gate = (float(gate.point[0]) + 0.05, float(gate.point[1]) - 0.1, math.pi / 2)
    d, phi = follower.steer(at_gate, goal)  # type: ignore[misc]
    assert follower.aligning and d == 0.0 and phi < -1.0
    # turned towards the axis point ahead: no more turning; on the axis at the middle speed
    facing = math.atan2(0.1, follower.settings.door_lookahead_m - 0.05)
    d, phi = follower.steer((at_gate[0], at_gate[1], facing), goal)  # type: ignore[misc]
    assert not follower.aligning and abs(phi) < 0.05 and d == follower.settings.door_seek_d_m
    follower._age = 99  # a re-plan from the same place keeps the door turned
    follower.steer((at_gate[0] + 0.3, at_gate[1], 0.05), goal)
    assert not follower.aligning and follower.route is not None and not follower.route.gates


def test_a_closed_room_has_no_route_and_costs_no_more_than_an_open_one() -> None:
    closed = RoutePlanner(_segments(ROOM + [((4.0, 0.0), (4.0, 6.0))]), [])
    assert not closed.reachable((1.0, 3.0), (7.0, 3.0))
    assert closed.reachable((1.0, 3.0), (2.0, 5.0))
    field = closed._field(closed.cell_of((7.0, 3.0))[1] * closed.nx + closed.cell_of((7.0, 3.0))[0])
    assert np.isfinite(field.cost).sum() < 0.6 * field.cost.size  # only the goal's room was searched


def test_a_route_blocked_by_echoes_is_retried_then_no_route() -> None:
    planner = RoutePlanner(_segments(DOOR_WALLS), [], RouteSettings(no_route_s=20.0))
    follower = RouteFollower(planner)
    wall_in_door = np.column_stack([np.full(10, 4.0), np.linspace(2.55, 3.45, 10)])
    goal = (7.0, 3.0)
    assert follower.steer((1.0, 3.0, 0.0), goal, wall_in_door, t_s=100.0) is not None  # the map's route
    assert follower.blocked_since == 100.0 and follower.no_route(110.0) is None
    reason = follower.no_route(120.0)
    assert reason is not None and reason.startswith("no route")
    # the echoes clear (someone moved): the next plan finds the way, the clock stops
    follower._age = 99
    follower.steer((1.0, 3.0, 0.0), goal, None, t_s=121.0)
    assert follower.blocked_since is None and follower.no_route(200.0) is None


def test_echoes_that_leave_the_maps_route_alone_cost_no_search() -> None:
    planner = RoutePlanner(_segments(DOOR_WALLS), [])
    planner.plan((1.0, 1.0), (7.0, 5.0))
    searches = planner.fields.searches
    far = np.array([[1.0, 5.5], [1.1, 5.5]])  # in the far corner, metres from the route
    assert planner.plan((1.0, 1.0), (7.0, 5.0), far) is not None
    assert planner.fields.searches == searches
    near = np.array([[2.5, 2.0], [2.6, 2.0]])  # beside the route: it must be searched round
    planner.plan((1.0, 1.0), (7.0, 5.0), near)
    assert planner.fields.searches == searches + 1


def test_on_the_doors_axis_the_carrot_brings_an_offset_chair_back_onto_it() -> None:
    follower = RouteFollower(RoutePlanner(_segments(DOOR_WALLS), []))
    goal = (7.0, 5.2)
    follower.steer((1.0, 0.8, 0.0), goal)
    gate = follower.route.gates[0]  # type: ignore[union-attr]
    follower._turned.add(gate.door.key)
    # 1 m before the door, 0.15 m off its axis, facing along it: steer back towards the axis
    # (short pursuit, 0.6 m ahead: about 14 degrees), not 1 m ahead along the polyline
    d, phi = follower.steer((3.0, 2.85, 0.0), goal)  # type: ignore[misc]
    assert phi == pytest.approx(math.atan2(0.15, follower.settings.door_lookahead_m), abs=1e-6)
    # past the middle, on the far side: still along the axis, forward (the way the route goes)
    d, phi = follower.steer((4.3, 3.05, 0.0), goal)  # type: ignore[misc]
    assert -0.2 < phi < 0.0


def _path_cost(planner: RoutePlanner, cells: np.ndarray | list[int], factor: np.ndarray) -> float:
    flat = np.asarray(cells, dtype=np.int64)
    iy, ix = np.divmod(flat, planner.nx)
    return float((np.hypot(np.diff(ix), np.diff(iy)) * factor.ravel()[flat[1:]]).sum())


def test_a_skipped_replan_is_one_whose_echoes_change_neither_the_best_cost_nor_the_fit() -> None:
    """The skip rule (`judge`) against the re-plan it skips, on random changes of the echoes: new
    ones beside the route or far from it, old ones forgotten (among them a cluster that had bent
    the route). "same": a fresh plan's way costs exactly what the route's own grid path costs now,
    and the rectangle still fits the route; "fell": the route's path costs no more than when it was
    planned and still fits. Each verdict occurs, and some "changed" ones are changes a kept route
    would get wrong (the fresh way is cheaper than the route's path now, or the route's cost rose)."""
    planner = RoutePlanner(_segments(DOOR_WALLS), [])
    start, goal = (1.0, 1.2), (7.0, 4.6)
    rng = np.random.default_rng(13)
    seen = {"same": 0, "fell": 0, "changed": 0}
    wrong_if_kept = 0
    for k in range(80):
        bend = np.array([2.2, 2.0]) + rng.normal(0.0, 0.15, (int(rng.integers(3, 12)), 2))  # bends the route
        elsewhere = rng.uniform([0.3, 0.3], [7.7, 5.7], (int(rng.integers(0, 8)), 2))
        before = np.concatenate([bend, elsewhere])
        route = planner.plan(start, goal, before)
        if route is None:
            continue  # an echo in the door: no way to begin with
        assert route.basis is not None
        kind = k % 4
        keep = np.ones(len(before), dtype=bool)
        if kind == 1:
            keep[: len(bend)] = False  # the bend forgotten: a cheaper way opens
        elif kind >= 2:
            keep[len(bend):] = rng.random(len(elsewhere)) > 0.5  # some of the others forgotten
        after = before[keep]
        if kind in (0, 3):  # one new echo at a chosen distance beside the route
            s_m = rng.uniform(0.5, route.length_m - 0.5)
            tangent = route.at(s_m + 0.05) - route.at(s_m - 0.05)
            normal = np.array([-tangent[1], tangent[0]]) / max(float(np.hypot(*tangent)), 1e-9)
            side = normal * rng.choice([0.3, 0.6, 0.9, 1.2, 1.4, 2.0, 3.0]) * rng.choice([-1.0, 1.0])
            after = np.concatenate([after, (route.at(s_m) + side)[None, :]])
        verdict = planner.judge(route, after)
        seen[verdict] += 1
        clear = planner.clearance(after)
        factor = planner._factor(clear)
        fresh = planner._cells(np.array(start), np.array(goal), after)
        now = _path_cost(planner, route.basis.cells, factor)
        fits = planner.fit.first_misfit(route.points, clear, planner._snap(after)[1],
                                        planner.settings.obstacle_radius_m) is None
        if verdict == "same":
            assert fresh is not None
            assert _path_cost(planner, fresh[0], factor) == pytest.approx(now, rel=1e-9)
            assert fits == route.fits
        elif verdict == "fell":
            assert now <= route.basis.cost * (1 + 1e-9) and fits and route.fits
        else:
            best = _path_cost(planner, fresh[0], factor) if fresh is not None else math.inf
            wrong_if_kept += best < now * (1 - 1e-9) or now > route.basis.cost * (1 + 1e-9) or fits != route.fits
    assert min(seen.values()) > 0, seen
    assert wrong_if_kept > 0


def test_planners_on_one_map_share_one_read_only_grid_equal_to_a_fresh_one() -> None:
    from wheelchaird.route_grid import ClearanceGrid  # noqa: PLC0415

    seg = np.asarray(_segments(ROOM, [BOX]), dtype=float).reshape(-1, 4)
    a, b = RoutePlanner(seg, [BOX]), RoutePlanner(seg.copy(), [np.array(BOX)])
    assert a.grid is b.grid  # the same map and settings: built once
    fresh = ClearanceGrid(seg, [BOX], a.grid.cell_m, a.grid.cap_m)
    assert np.array_equal(a.grid.clearance, fresh.clearance) and np.array_equal(a.grid.origin, fresh.origin)
    with pytest.raises(ValueError):
        a.grid.clearance[0, 0] = 0.0  # shared: no planner may change it
    moved = RoutePlanner(seg + 0.5, [np.array(BOX) + 0.5])
    assert moved.grid is not a.grid
