"""Footprint and segment distances against hand-computed geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wheelchaird.evaluate.geometry import (
    Box,
    Scene,
    footprint_clearance,
    point_clearance,
    segment_clearance,
    segment_segment_distance,
)

BOX = Box.from_footprint(1.1, 0.65, 0.3)  # x -0.3..0.8, y -0.325..0.325


def wall_scene(*walls: tuple[tuple[float, float], tuple[float, float]], **kw: object) -> Scene:
    return Scene(walls=np.asarray(walls, dtype=float).reshape(-1, 2, 2), **kw)  # type: ignore[arg-type]


def test_front_of_the_chair_to_a_wall_ahead() -> None:
    scene = wall_scene(((1.0, -5.0), (1.0, 5.0)))
    assert footprint_clearance(scene, BOX, np.array([[0.0, 0.0, 0.0]]))[0] == pytest.approx(0.2)
    # Turned to face +y, the same wall is beside the chair: its left side is 1 - 0.325 away.
    assert footprint_clearance(scene, BOX, np.array([[0.0, 0.0, -math.pi / 2]]))[0] == pytest.approx(0.675)


def test_rotated_corner_distance() -> None:
    scene = wall_scene(((2.0, -5.0), (2.0, 5.0)))
    theta = 0.3
    corners = BOX.world_corners((0.0, 0.0, theta))
    expected = 2.0 - corners[:, 0].max()
    assert footprint_clearance(scene, BOX, np.array([[0.0, 0.0, theta]]))[0] == pytest.approx(expected)


def test_touching_crossing_and_inside_are_zero() -> None:
    touching = wall_scene(((0.8, -1.0), (0.8, 1.0)))
    crossing = wall_scene(((0.5, -3.0), (0.5, 3.0)))
    inside = wall_scene(((0.0, 0.0), (0.1, 0.1)))  # a short wall wholly under the chair
    pose = np.array([[0.0, 0.0, 0.0]])
    for scene in (touching, crossing, inside):
        assert footprint_clearance(scene, BOX, pose)[0] == pytest.approx(0.0, abs=1e-12)


def test_circle_and_solid_polygon() -> None:
    circle = Scene(walls=np.zeros((0, 2, 2)), unmapped_circles=np.array([[2.0, 0.0, 0.5]]))
    assert footprint_clearance(circle, BOX, np.array([[0.0, 0.0, 0.0]]))[0] == pytest.approx(0.7)
    big = np.array([[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]])
    solid = Scene(walls=np.zeros((0, 2, 2)), polygons=(big,))
    # Wholly inside a piece of furniture: no edge is near, but it is a collision.
    assert footprint_clearance(solid, BOX, np.array([[0.0, 0.0, 0.0]]))[0] == 0.0
    assert point_clearance(solid, np.array([[0.0, 0.0], [7.0, 0.0]])).tolist() == [0.0, 2.0]


def test_segment_distances() -> None:
    d = segment_segment_distance(
        np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.5, 1.0]), np.array([2.0, 3.0])
    )
    assert float(d) == pytest.approx(math.hypot(0.0, 1.0))
    crossing = segment_segment_distance(
        np.array([0.0, -1.0]), np.array([0.0, 1.0]), np.array([-1.0, 0.0]), np.array([1.0, 0.0])
    )
    assert float(crossing) == 0.0
    collinear_apart = segment_segment_distance(
        np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([2.0, 0.0]), np.array([3.0, 0.0])
    )
    assert float(collinear_apart) == pytest.approx(1.0)
    scene = wall_scene(((0.0, 1.0), (10.0, 1.0)))
    moves = segment_clearance(scene, np.array([0.0, 0.0]), np.array([[5.0, 0.0], [5.0, 2.0]]))
    assert moves.tolist() == pytest.approx([1.0, 0.0])


def _sampled(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-2, 2), y=st.floats(-2, 2), theta=st.floats(-4, 4),
    ax=st.floats(-3, 3), ay=st.floats(-3, 3), bx=st.floats(-3, 3), by=st.floats(-3, 3),
)
def test_footprint_clearance_matches_dense_sampling(
    x: float, y: float, theta: float, ax: float, ay: float, bx: float, by: float
) -> None:
    a, b = np.array([ax, ay]), np.array([bx, by])
    scene = wall_scene(((ax, ay), (bx, by)))
    got = footprint_clearance(scene, BOX, np.array([[x, y, theta]]))[0]
    corners = BOX.world_corners((x, y, theta))
    outline = np.concatenate([_sampled(corners[i], corners[(i + 1) % 4], 400) for i in range(4)])
    wall = _sampled(a, b, 800)
    sampled = float(np.min(np.hypot(*(outline[:, None, :] - wall[None, :, :]).transpose(2, 0, 1))))
    # The boundaries' sampled distance bounds the exact one from above (to sampling error);
    # when the wall is inside or crosses the box, the exact one is 0.
    assert got <= sampled + 1e-9
    if got > 0:
        assert sampled - got < 0.01
    else:
        assert sampled < 0.01 or _any_inside(wall, (x, y, theta))


def _to_body_single(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    x, y, theta = pose
    c, s = math.cos(theta), math.sin(theta)
    d = points - [x, y]
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def _any_inside(points: np.ndarray, pose: tuple[float, float, float]) -> bool:
    body = _to_body_single(points, pose)
    return bool(np.any((body[:, 0] >= BOX.x_min) & (body[:, 0] <= BOX.x_max) & (np.abs(body[:, 1]) <= BOX.y_max)))


def test_the_pruned_footprint_clearance_is_every_segment_measured_bit_for_bit() -> None:
    # footprint_clearance skips the segments its axle bound rules out: the numbers must be the
    # frozen every-pose-against-every-segment version's own, contact and near-contact included
    from tests.evaluate.reference_v0 import footprint_clearance_v0  # noqa: PLC0415

    rng = np.random.default_rng(11)
    for trial in range(12):
        walls = rng.uniform(-4.0, 4.0, size=(int(rng.integers(1, 40)), 2, 2))
        circles = np.column_stack([rng.uniform(-4, 4, (2, 2)), rng.uniform(0.05, 0.5, 2)])
        solid = rng.uniform(-3.0, 3.0, 2) + np.array([[0.0, 0.0], [0.8, 0.1], [0.6, 0.9], [-0.2, 0.5]])
        scene = Scene(walls=walls, unmapped_circles=circles, unmapped_polygons=(solid,))
        # more poses than one block, some on or through walls
        poses = np.column_stack([rng.uniform(-4.5, 4.5, (1500, 2)), rng.uniform(-np.pi, np.pi, 1500)])
        got = footprint_clearance(scene, BOX, poses)
        want = footprint_clearance_v0(scene, BOX, poses)
        assert np.array_equal(got, want), trial
        assert (want == 0.0).any() and (want > 0.5).any()


def test_the_pruned_footprint_clearance_along_a_recorded_hall_run() -> None:
    from pathlib import Path  # noqa: PLC0415

    from tests.evaluate.reference_v0 import footprint_clearance_v0  # noqa: PLC0415
    from wheelchaird.evaluate.scene import scene_from_files  # noqa: PLC0415

    root = Path(__file__).resolve().parents[2]
    scene = scene_from_files(scenario_path=root / "config" / "scenarios" / "paper-fig12.toml")
    # the hall's start to its goal and back, turning, hugging its furniture on the way
    t = np.linspace(0.0, 1.0, 3000)
    poses = np.column_stack([-5.0 + 13.5 * t, -5.0 + 14.5 * t ** 2, 12.0 * t])
    assert np.array_equal(footprint_clearance(scene, BOX, poses), footprint_clearance_v0(scene, BOX, poses))
