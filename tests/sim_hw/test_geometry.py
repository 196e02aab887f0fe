"""Hand-computed geometry of the sonar cone and of the footprint, and a brute-force check of the cone query."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_hw.geometry import Footprint, build_surfaces, cone_echo, cone_echoes, footprint_clearance, footprint_contact

# The queries never divide by zero: numpy would warn, and a warning here is a bug.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

HALF = 0.26  # the chair's sonars
SPEC = 0.5


def wall(x1: float, y1: float, x2: float, y2: float, name: str = "w") -> tuple:
    return ((x1, y1), (x2, y2), name)


def test_wall_straight_ahead_is_at_its_perpendicular_distance() -> None:
    surfaces = build_surfaces([wall(2.0, -5.0, 2.0, 5.0)])
    echo = cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, SPEC)
    assert echo is not None
    assert echo.range_m == pytest.approx(2.0)
    assert echo.incidence_rad == pytest.approx(0.0, abs=1e-9)
    assert echo.name == "w"


def test_wall_turned_within_the_cone_still_reads_the_perpendicular() -> None:
    # The wall's normal is 0.2 rad off the axis: inside the 0.26 half-angle.
    surfaces = build_surfaces([wall(2.0, -5.0, 2.0, 5.0)])
    echo = cone_echo(surfaces, 0.0, 0.0, 0.2, HALF, 3.0, SPEC)
    assert echo is not None
    assert echo.range_m == pytest.approx(2.0)


def test_wall_whose_normal_is_outside_the_cone_is_met_at_the_beam_edge() -> None:
    surfaces = build_surfaces([wall(2.0, -5.0, 2.0, 5.0)])
    heading = 0.5  # normal 0.5 rad off the axis; nearest in-beam ray is 0.24 off the normal
    echo = cone_echo(surfaces, 0.0, 0.0, heading, HALF, 3.0, SPEC)
    assert echo is not None
    assert echo.range_m == pytest.approx(2.0 / math.cos(heading - HALF))
    assert echo.incidence_rad == pytest.approx(heading - HALF)


def test_wall_beyond_the_specular_angle_returns_no_echo() -> None:
    surfaces = build_surfaces([wall(2.0, -5.0, 2.0, 5.0)])
    # Incidence at the nearest in-beam point: 0.8 - 0.26 = 0.54 > 0.5.
    assert cone_echo(surfaces, 0.0, 0.0, 0.8, HALF, 5.0, SPEC) is None
    # The same wall is heard once the cut-off allows it.
    echo = cone_echo(surfaces, 0.0, 0.0, 0.8, HALF, 5.0, 0.6)
    assert echo is not None
    assert echo.range_m == pytest.approx(2.0 / math.cos(0.8 - HALF))


def test_wall_outside_the_cone_or_beyond_range_returns_no_echo() -> None:
    surfaces = build_surfaces([wall(2.0, 0.5, 6.0, 0.5)])  # parallel, 0.5 m to the left
    # The beam (±0.26) meets y = 0.5 only beyond x = 0.5 / tan(0.26) = 1.88: outside [0, 1.5].
    assert cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 1.5, math.pi / 2, edge_echoes=False) is None
    behind = build_surfaces([wall(-2.0, -5.0, -2.0, 5.0)])
    assert cone_echo(behind, 0.0, 0.0, 0.0, HALF, 5.0, SPEC) is None
    far = build_surfaces([wall(3.5, -5.0, 3.5, 5.0)])
    assert cone_echo(far, 0.0, 0.0, 0.0, HALF, 3.0, SPEC) is None


def test_circle_ahead_and_at_the_beam_edge() -> None:
    surfaces = build_surfaces([], [(2.0, 0.0, 0.3, "person")])
    echo = cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, SPEC)
    assert echo is not None and echo.name == "person"
    assert echo.range_m == pytest.approx(1.7)
    # Centre 0.35 rad off the axis: outside the cone, but the disc reaches into it;
    # the nearest in-cone point is on the boundary ray at 0.26.
    cx, cy = 2.0 * math.cos(0.35), 2.0 * math.sin(0.35)
    surfaces = build_surfaces([], [(cx, cy, 0.3, "person")])
    echo = cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, math.pi / 2)
    ex, ey = math.cos(HALF), math.sin(HALF)
    proj = cx * ex + cy * ey
    expected = proj - math.sqrt(0.3**2 - (4.0 - proj**2))
    assert echo is not None
    assert echo.range_m == pytest.approx(expected)
    # A disc entirely outside the beam is not heard.
    far_side = build_surfaces([], [(2.0 * math.cos(0.6), 2.0 * math.sin(0.6), 0.3, "p")])
    assert cone_echo(far_side, 0.0, 0.0, 0.0, HALF, 3.0, math.pi / 2) is None


def test_the_nearest_of_several_surfaces_wins() -> None:
    surfaces = build_surfaces(
        [wall(2.5, -5.0, 2.5, 5.0, "far wall"), wall(1.2, -0.2, 1.2, 0.2, "box face")],
        [(1.8, 0.1, 0.2, "bin")],
    )
    echo = cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, SPEC, edge_echoes=False)
    assert echo is not None
    assert echo.name == "box face"
    assert echo.range_m == pytest.approx(1.2)


def test_convex_corner_seen_between_two_specular_faces_echoes_from_its_edge() -> None:
    # A box corner pointing at the sensor: both faces at 45 deg, beyond the
    # specular cut-off; the corner itself scatters back.
    corner = (2.0, 0.0)
    surfaces = build_surfaces([((3.0, -1.0), corner, "box"), (corner, (3.0, 1.0), "box")])
    echo = cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, SPEC)
    assert echo is not None
    assert echo.range_m == pytest.approx(2.0)
    assert cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, SPEC, edge_echoes=False) is None


def test_concave_room_corner_returns_the_nearest_heard_point() -> None:
    # Looking into the corner (2, 2) along the diagonal: each wall's nearest
    # in-beam point is on the beam edge nearer its normal, incidence π/4 - 0.26 < 0.6.
    surfaces = build_surfaces([wall(2.0, -3.0, 2.0, 2.0, "east"), wall(2.0, 2.0, -3.0, 2.0, "north")])
    echo = cone_echo(surfaces, 0.0, 0.0, math.pi / 4, HALF, 4.0, 0.6, edge_echoes=False)
    assert echo is not None
    assert echo.range_m == pytest.approx(2.0 / math.cos(math.pi / 4 - HALF))
    # The corner point itself (2√2 away) is farther than the walls' beam-edge points.
    assert echo.range_m < 2.0 * math.sqrt(2.0)


def test_a_straight_wall_in_two_pieces_has_no_edge_at_the_joint() -> None:
    surfaces = build_surfaces([wall(0.0, 0.0, 1.0, 0.0), wall(1.0, 0.0, 2.0, 0.0), wall(2.0, 0.0, 2.0, 1.0)])
    points = {tuple(p) for p in surfaces.edge_points.tolist()}
    assert points == {(0.0, 0.0), (2.0, 0.0), (2.0, 1.0)}


def _brute_force(segments: list, apex: tuple, heading: float, half: float, max_range: float) -> float | None:
    best = math.inf
    for (x1, y1), (x2, y2), _ in segments:
        t = np.linspace(0.0, 1.0, 4001)
        x = x1 + t * (x2 - x1) - apex[0]
        y = y1 + t * (y2 - y1) - apex[1]
        angle = np.abs(np.angle(np.exp(1j * (np.arctan2(y, x) - heading))))
        d = np.hypot(x, y)
        ok = (angle <= half) & (d <= max_range)
        if ok.any():
            best = min(best, float(d[ok].min()))
    return None if best == math.inf else best


def _point_segment_distance(p: tuple, seg: tuple) -> float:
    (x1, y1), (x2, y2), _ = seg
    dx, dy = x2 - x1, y2 - y1
    t = max(0.0, min(1.0, ((p[0] - x1) * dx + (p[1] - y1) * dy) / (dx * dx + dy * dy)))
    return math.hypot(x1 + t * dx - p[0], y1 + t * dy - p[1])


coord = st.floats(-4.0, 4.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    segs=st.lists(st.tuples(coord, coord, coord, coord), min_size=1, max_size=5),
    heading=st.floats(-math.pi, math.pi),
)
def test_cone_query_matches_a_brute_force_search(segs: list, heading: float) -> None:
    segments = [((a, b), (c, d), f"s{i}") for i, (a, b, c, d) in enumerate(segs) if math.hypot(a - c, b - d) > 0.1]
    # A segment through the sensor itself is degenerate (the apex is in the
    # cone at distance 0 whatever the direction): leave it out.
    segments = [seg for seg in segments if _point_segment_distance((0.1, -0.2), seg) > 0.01]
    if not segments:
        return
    surfaces = build_surfaces(segments)
    echo = cone_echo(surfaces, 0.1, -0.2, heading, HALF, 3.0, math.pi / 2, edge_echoes=False)
    expected = _brute_force(segments, (0.1, -0.2), heading, HALF, 3.0)
    if expected is None:
        # Sampling can only miss a sliver of a segment inside the cone: then a
        # slightly wider cone's samples must find the exact answer's point.
        if echo is not None:
            wider = _brute_force(segments, (0.1, -0.2), heading, HALF + 0.01, 3.01)
            assert wider is not None and wider <= echo.range_m + 0.01
    else:
        assert echo is not None
        # The exact answer is never farther than a sampled one, and samples are at most 11.4 m / 4000 apart.
        assert echo.range_m <= expected + 1e-9
        assert echo.range_m >= expected - 12.0 / 4000


FP = Footprint(front=0.8, back=0.3, half_width=0.325)


def test_footprint_clearance_to_a_wall_ahead_and_its_contact() -> None:
    surfaces = build_surfaces([wall(1.5, -5.0, 1.5, 5.0, "wall")])
    clearance, name = footprint_clearance(surfaces, FP, (0.0, 0.0, 0.0))
    assert clearance == pytest.approx(0.7) and name == "wall"
    assert footprint_contact(surfaces, FP, (0.0, 0.0, 0.0)) is None
    assert footprint_contact(surfaces, FP, (0.75, 0.0, 0.0)) == "wall"
    # Turned by 90 deg the chair's side faces the wall: 1.5 - 0.325.
    assert footprint_clearance(surfaces, FP, (0.0, 0.0, math.pi / 2))[0] == pytest.approx(1.5 - 0.325)


def test_footprint_corner_against_a_diagonal_wall() -> None:
    # Line x + y = 2: the front-left corner (0.8, 0.325) is the nearest point.
    surfaces = build_surfaces([wall(2.0, 0.0, 0.0, 2.0, "diagonal")])
    expected = (2.0 - 0.8 - 0.325) / math.sqrt(2.0)
    assert footprint_clearance(surfaces, FP, (0.0, 0.0, 0.0))[0] == pytest.approx(expected)


def test_a_segment_wholly_inside_the_footprint_is_a_contact() -> None:
    surfaces = build_surfaces([wall(0.1, -0.1, 0.2, 0.1, "stick")])
    assert footprint_contact(surfaces, FP, (0.0, 0.0, 0.0)) == "stick"


def test_footprint_against_circles() -> None:
    surfaces = build_surfaces([], [(0.0, 1.0, 0.2, "person")])
    clearance, name = footprint_clearance(surfaces, FP, (0.0, 0.0, 0.0))
    assert name == "person" and clearance == pytest.approx(1.0 - 0.325 - 0.2)
    assert footprint_contact(surfaces, FP, (0.0, 0.5, 0.0)) == "person"
    empty = build_surfaces([])
    assert footprint_clearance(empty, FP, (0.0, 0.0, 0.0))[0] == math.inf


def test_a_silent_glancing_wall_hides_what_is_behind_it() -> None:
    # A long wall at 40 deg to the axis crosses the whole beam 1 m out; its
    # normal is 50 deg off the axis, so at the beam edge the incidence is
    # 35 deg (0.61 rad > 0.5): silent. The wall 2.5 m ahead lies behind it.
    a, b = (1.0 - 3.0 * math.cos(0.7), -3.0 * math.sin(0.7)), (1.0 + 3.0 * math.cos(0.7), 3.0 * math.sin(0.7))
    far = wall(2.5, -5.0, 2.5, 5.0, "far")
    assert cone_echo(build_surfaces([far]), 0.0, 0.0, 0.0, HALF, 3.0, SPEC) is not None
    surfaces = build_surfaces([(a, b, "glancing"), far])
    assert cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, SPEC) is None
    # Nor is a person behind it heard.
    hidden = build_surfaces([(a, b, "glancing")], [(2.0, 0.0, 0.2, "person")])
    assert cone_echo(hidden, 0.0, 0.0, 0.0, HALF, 3.0, SPEC) is None
    # With a cut-off that lets the glancing wall be heard, it is the echo.
    echo = cone_echo(surfaces, 0.0, 0.0, 0.0, HALF, 3.0, 0.7)
    assert echo is not None and echo.name == "glancing"


def test_corners_behind_a_silent_wall_are_not_heard_through_it() -> None:
    # The same glancing wall, and a box behind it with a corner on the axis:
    # corners echo from any angle, but not through a wall.
    a, b = (1.0 - 3.0 * math.cos(0.7), -3.0 * math.sin(0.7)), (1.0 + 3.0 * math.cos(0.7), 3.0 * math.sin(0.7))
    box = [(2.2, 0.0), (2.6, -0.4), (3.0, 0.0), (2.6, 0.4)]
    sides = [(box[i], box[(i + 1) % 4], "box") for i in range(4)]
    alone = cone_echo(build_surfaces(sides), 0.0, 0.0, 0.0, HALF, 3.0, SPEC)
    assert alone is not None and alone.range_m == pytest.approx(2.2) and alone.incidence_rad == 0.0
    assert cone_echo(build_surfaces([(a, b, "glancing"), *sides]), 0.0, 0.0, 0.0, HALF, 3.0, SPEC) is None


@pytest.mark.parametrize(
    "segment",
    [
        ((-3.0, 0.0), (3.0, 0.0)),  # along the chair's axis, ends far outside
        ((0.25, -3.0), (0.25, 3.0)),  # across it, through the middle of its length
        ((-2.0, -2.2), (2.2, 2.0)),  # diagonally
        ((0.79, -3.0), (0.79, 3.0)),  # just inside the front edge
    ],
)
def test_a_segment_crossing_the_footprint_with_both_ends_outside_is_a_contact(segment: tuple) -> None:
    surfaces = build_surfaces([(segment[0], segment[1], "rail")])
    assert footprint_contact(surfaces, FP, (0.0, 0.0, 0.0)) == "rail"
    # Moved clear, the same segment is not.
    assert footprint_contact(surfaces, FP, (0.0, 10.0, 0.0)) is None


cone = st.tuples(
    st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-math.pi, math.pi), st.sampled_from([0.1, 0.26, 0.4]),
    st.floats(0.5, 6.0),
)


@settings(max_examples=200, deadline=None)
@given(
    segs=st.lists(st.tuples(coord, coord, coord, coord), max_size=8),
    circles=st.lists(st.tuples(coord, coord, st.floats(0.05, 0.8)), max_size=3),
    cones=st.lists(cone, min_size=1, max_size=7),
    specular=st.sampled_from([0.5, 0.7, math.pi / 2]),
    edges=st.booleans(),
)
def test_cones_in_one_batch_answer_bit_for_bit_as_each_cone_alone(
    segs: list, circles: list, cones: list, specular: float, edges: bool
) -> None:
    segments = [((a, b), (c, d), f"s{i}") for i, (a, b, c, d) in enumerate(segs) if math.hypot(a - c, b - d) > 0.05]
    surfaces = build_surfaces(segments, [(x, y, r, f"c{i}") for i, (x, y, r) in enumerate(circles)])
    batch = cone_echoes(surfaces, cones, specular, edges)
    alone = [cone_echo(surfaces, *one, specular, edges) for one in cones]
    assert batch == alone  # Echo is a dataclass: range, name and incidence compared exactly


def test_a_batch_of_cones_hears_each_its_own_wall() -> None:
    surfaces = build_surfaces([wall(2.0, -5.0, 2.0, 5.0, "east"), wall(-5.0, 1.5, 5.0, 1.5, "north")])
    east, north, none = cone_echoes(
        surfaces, [(0.0, 0.0, 0.0, HALF, 3.0), (0.0, 0.0, math.pi / 2, HALF, 3.0), (0.0, 0.0, math.pi, HALF, 3.0)], SPEC
    )
    assert east is not None and east.name == "east" and east.range_m == pytest.approx(2.0)
    assert north is not None and north.name == "north" and north.range_m == pytest.approx(1.5)
    assert none is None
    assert cone_echoes(surfaces, [], SPEC) == []


def _clearance_one_end_and_slab_at_a_time(segments: list, fp: Footprint, pose: tuple) -> tuple[float, str]:
    """The footprint query as it was written before the stacked one: each end, each slab in turn."""
    seg = np.array([[a[0], a[1], b[0], b[1]] for a, b, _ in segments]).reshape(-1, 4)
    c, s = math.cos(pose[2]), math.sin(pose[2])

    def body(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = x - pose[0], y - pose[1]
        return dx * c + dy * s, -dx * s + dy * c

    def box(bx: np.ndarray, by: np.ndarray) -> np.ndarray:
        return np.hypot(np.maximum(np.maximum(-fp.back - bx, bx - fp.front), 0.0), np.maximum(np.abs(by) - fp.half_width, 0.0))

    x1, y1 = body(seg[:, 0], seg[:, 1])
    x2, y2 = body(seg[:, 2], seg[:, 3])
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    cx = np.array([fp.front, fp.front, -fp.back, -fp.back])[:, None]
    cy = np.array([fp.half_width, -fp.half_width, fp.half_width, -fp.half_width])[:, None]
    dx, dy = x2 - x1, y2 - y1
    t = np.minimum(np.maximum(((cx - x1) * dx + (cy - y1) * dy) * -(-1.0 / (length * length)), 0.0), 1.0)
    d = np.minimum(np.minimum(box(x1, y1), box(x2, y2)), np.hypot(x1 + t * dx - cx, y1 + t * dy - cy).min(axis=0))
    i = int(d.argmin())
    if d[i] <= fp.half_diagonal:
        lo, hi, ok = np.zeros_like(x1), np.ones_like(x1), np.ones(x1.shape, dtype=bool)
        for p, q in ((-dx, x1 + fp.back), (dx, fp.front - x1), (-dy, y1 + fp.half_width), (dy, fp.half_width - y1)):
            parallel = p == 0
            ok &= ~(parallel & (q < 0))
            with np.errstate(over="ignore"):
                r = q / (p + parallel)
            lo = np.where(~parallel & (p < 0), np.maximum(lo, r), lo)
            hi = np.where(~parallel & (p > 0), np.minimum(hi, r), hi)
        hit = ok & (lo <= hi)
        if hit.any():
            return 0.0, segments[int(np.argmax(hit))][2]
    return max(float(d[i]), 0.0), segments[i][2]


@settings(max_examples=300, deadline=None)
@given(
    segs=st.lists(st.tuples(coord, coord, coord, coord), min_size=1, max_size=8),
    pose=st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-math.pi, math.pi)),
)
def test_the_footprint_query_on_both_ends_and_all_slabs_at_once_is_bit_for_bit_the_one_at_a_time(
    segs: list, pose: tuple
) -> None:
    segments = [((a, b), (c, d), f"s{i}") for i, (a, b, c, d) in enumerate(segs) if math.hypot(a - c, b - d) > 0.05]
    if not segments:
        return
    assert footprint_clearance(build_surfaces(segments), FP, pose) == _clearance_one_end_and_slab_at_a_time(segments, FP, pose)


def test_a_segment_all_but_parallel_to_a_slab_is_judged_as_the_parallel_one() -> None:
    # A heading of 2.2e-311 (subnormal) makes a wall's body-frame delta subnormal on one axis:
    # its slab bound overflows to infinity, which is the limit, not an error (Hypothesis found it).
    segments = [((-2.0, 0.0), (2.0, 0.0), "along"), ((0.5, -1.0), (0.5, 1.0), "across")]
    for theta in (2.2e-311, 0.0):
        assert footprint_clearance(build_surfaces(segments), FP, (0.0, 0.0, theta)) == (0.0, "along")
        assert _clearance_one_end_and_slab_at_a_time(segments, FP, (0.0, 0.0, theta)) == (0.0, "along")


def test_the_same_surfaces_are_built_once_and_cannot_be_changed() -> None:
    segments = [wall(2.0, -5.0, 2.0, 5.0, "east"), wall(2.0, 5.0, -3.0, 5.0, "north")]
    a = build_surfaces(segments, [(0.0, 1.0, 0.3, "person")])
    b = build_surfaces(list(segments), [(0.0, 1.0, 0.3, "person")])
    assert a is b
    assert build_surfaces(segments, [(0.0, 1.0, 0.3, "child")]) is not a  # a name is part of a surface
    with pytest.raises(ValueError):
        a.x1[0] = 9.0
    assert a.edge_names == ("east", "east", "north")  # a free end, the corner (its first wall's), a free end
