"""The shortest-path reference: exact answers where geometry gives them, clear failures where none."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wheelchaird.evaluate.geometry import Scene, point_clearance
from wheelchaird.evaluate.planner import GridPlanner, shortest_path
from wheelchaird.evaluate.scene import scene_from_files
from tests.evaluate.handmade import room_walls

ROOT = Path(__file__).resolve().parents[2]
ROOM = np.asarray(room_walls(-5, -5, 5, 5), dtype=float)


def around_square(radius: float) -> float:
    """Exact shortest path from (-3, 0) to (3, 0) of a disc around the square |x|, |y| <= 1."""
    centre_distance = math.hypot(2.0, 1.0)  # start to the corner (-1, 1)
    tangent = math.sqrt(centre_distance**2 - radius**2)
    arc = radius * (math.atan2(1.0, 2.0) + math.asin(radius / centre_distance))
    return 2.0 * (tangent + arc) + 2.0


def test_free_space_is_a_straight_line() -> None:
    plan = shortest_path(Scene(walls=ROOM), (-3.0, -2.0), (3.5, 1.0), radius_m=0.3)
    assert plan.found
    assert plan.length_m == pytest.approx(math.hypot(6.5, 3.0), abs=1e-9)
    assert len(plan.points) == 2


def test_around_a_box_matches_the_tangent_and_arc_solution() -> None:
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    planner = GridPlanner(Scene(walls=ROOM, polygons=(square,)), radius_m=0.3, cell_m=0.05)
    plan = planner.shortest_path((-3.0, 0.0), (3.0, 0.0))
    assert plan.found
    # A lower bound of the disc's path (obstacles shrunk by half a cell diagonal)
    # and no more than a few centimetres of grid error above that bound.
    assert around_square(planner.threshold_m) - 1e-6 <= plan.length_m <= around_square(0.3) + 0.02
    # The path goes round the box, never through it, keeping the planner's clearance.
    dense = np.concatenate([np.linspace(a, b, 50) for a, b in zip(plan.points[:-1], plan.points[1:], strict=True)])
    assert point_clearance(planner.scene, dense).min() >= planner.threshold_m - 1e-6


def test_a_gap_narrower_than_the_chair_is_closed() -> None:
    # A wall across the room with a 0.5 m gap: too narrow for a 0.6 m disc, open to a 0.4 m one.
    divider = np.array([[[-5.0, 0.0], [-0.25, 0.0]], [[0.25, 0.0], [5.0, 0.0]]])
    scene = Scene(walls=np.concatenate([ROOM, divider]))
    blocked = shortest_path(scene, (0.0, -3.0), (0.0, 3.0), radius_m=0.3)
    assert not blocked.found
    assert math.isinf(blocked.length_m)
    assert "no collision-free path" in blocked.reason
    opened = shortest_path(scene, (0.0, -3.0), (0.0, 3.0), radius_m=0.2)
    assert opened.found and opened.length_m == pytest.approx(6.0, abs=1e-6)


def test_start_inside_an_obstacle_is_a_clear_failure() -> None:
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    plan = shortest_path(Scene(walls=ROOM, polygons=(square,)), (0.0, 0.0), (3.0, 3.0), radius_m=0.3)
    assert not plan.found
    assert "start" in plan.reason and "inside an obstacle" in plan.reason


@pytest.mark.parametrize("radius", [0.3, 0.2, 0.24, 0.26])
def test_reachable_agrees_with_the_search(radius: float) -> None:
    # The same 0.5 m gap: closed to the larger discs, open to the smaller; and a walled-off corner.
    divider = np.array([[[-5.0, 0.0], [-0.25, 0.0]], [[0.25, 0.0], [5.0, 0.0]], [[3.0, 5.0], [5.0, 3.0]]])
    planner = GridPlanner(Scene(walls=np.concatenate([ROOM, divider])), radius_m=radius)
    pairs = [((0.0, -3.0), (0.0, 3.0)), ((-4.0, -4.0), (4.0, -1.0)), ((0.0, -3.0), (4.6, 4.6)), ((0.0, 0.0), (0.0, 3.0))]
    for start, goal in pairs:
        assert planner.reachable(start, goal) == planner.shortest_path(start, goal).found, (start, goal)
    assert planner.reachable((-4.0, -4.0), (4.0, -1.0)) and not planner.reachable((0.0, -3.0), (4.6, 4.6))
    assert not planner.reachable((float("nan"), 0.0), (0.0, 3.0))


def _centres(planner: GridPlanner) -> np.ndarray:
    """Every cell centre of the planner's grid (ny * nx, 2), row by row, as the grid places them."""
    ix, iy = np.meshgrid(np.arange(planner.nx), np.arange(planner.ny))
    return planner.origin + planner.cell_m * np.column_stack([ix.ravel(), iy.ravel()])


@pytest.mark.parametrize("scenario", ["paper-fig12.toml", "paper-exp1.toml", "doors/door085-along-partition-n.toml",
                                      "drift/drift-corridor-a.toml"])
def test_the_grid_is_every_centre_measured_against_every_surface(scenario: str) -> None:
    # the grid measures each surface only near it: below the cap its values are the brute force's own
    scene = scene_from_files(scenario_path=ROOT / "config" / "scenarios" / scenario)
    planner = GridPlanner(scene, 0.30)
    brute = point_clearance(scene, _centres(planner)).reshape(planner.ny, planner.nx)
    cap = planner.threshold_m + planner.cell_m
    assert np.array_equal(planner.clearance, np.minimum(brute, cap))
    assert (brute < planner.threshold_m).any() and (brute >= cap).any()  # both sides of the test occur


def test_the_grid_matches_the_brute_force_on_random_scenes() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        walls = rng.uniform(-4.0, 4.0, size=(int(rng.integers(1, 12)), 2, 2))
        circles = np.column_stack([rng.uniform(-4, 4, (3, 2)), rng.uniform(0.05, 0.6, 3)])
        box = rng.uniform(-3.0, 3.0, 2)
        solid = box + np.array([[0.0, 0.0], [0.7, 0.1], [0.5, 0.8], [-0.2, 0.5]])
        scene = Scene(walls=walls, unmapped_circles=circles, unmapped_polygons=(solid,))
        planner = GridPlanner(scene, float(rng.uniform(0.0, 0.5)), cell_m=0.1)
        brute = point_clearance(scene, _centres(planner)).reshape(planner.ny, planner.nx)
        assert np.array_equal(planner.clearance, np.minimum(brute, planner.threshold_m + planner.cell_m))


@pytest.mark.parametrize("scenario", ["paper-fig12.toml", "doors/door085-along-partition-n.toml"])
def test_the_search_finds_the_frozen_searchs_cells(scenario: str) -> None:
    # equal costs abound on a grid: the search must keep the first of them as it always did, or the
    # reference lengths (and every time budget and ratio built on them) would move
    from tests.evaluate.reference_v0 import astar_v0  # noqa: PLC0415

    scene = scene_from_files(scenario_path=ROOT / "config" / "scenarios" / scenario)
    planner = GridPlanner(scene, 0.30)
    x0, y0, x1, y1 = scene.bounds()
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(12):
        start, goal = planner._snap(rng.uniform([x0, y0], [x1, y1])), planner._snap(rng.uniform([x0, y0], [x1, y1]))
        if start is None or goal is None:
            continue
        cells = planner._astar(start, goal)
        assert cells == astar_v0(planner, start, goal)
        found += cells is not None
    assert found >= 6
