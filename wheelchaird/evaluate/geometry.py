"""Distances between the chair, its path and every surface of a scene, vectorised with numpy.

A `Scene` is what a run drove through: the map's walls and known polygons
(furniture, solid) and the scenario's unmapped obstacles (circles and solid
polygons). Distances are Euclidean, metres, and never negative: touching or
overlapping is 0. The footprint is the chair's rectangle in the body frame
(x forward, y left, origin mid-axle); its clearance at a pose is computed in
that frame, where the rectangle is an axis-aligned box.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Box",
    "Scene",
    "footprint_clearance",
    "grid_clearance",
    "point_clearance",
    "point_segment_distance",
    "points_in_polygon",
    "segment_clearance",
    "segment_segment_distance",
]

_CHUNK = 4096  # rows per vectorised block: bounds the memory of (rows x surfaces) arrays


@dataclass(frozen=True)
class Box:
    """The footprint: an axis-aligned rectangle in the body frame, metres."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @classmethod
    def from_footprint(cls, length: float, width: float, axle_to_back: float) -> Box:
        """The spec's footprint (`length`, `width`, `axle_to_back`) as a body-frame box."""
        if not (length > 0 and width > 0 and 0 <= axle_to_back <= length):
            raise ValueError(
                f"footprint: length {length} and width {width} must be positive, "
                f"axle_to_back {axle_to_back} within 0..length"
            )
        return cls(-axle_to_back, length - axle_to_back, -width / 2.0, width / 2.0)

    @property
    def corners(self) -> np.ndarray:
        """The four corners, counter-clockwise from rear right, shape (4, 2)."""
        return np.array(
            [[self.x_min, self.y_min], [self.x_max, self.y_min], [self.x_max, self.y_max], [self.x_min, self.y_max]]
        )

    @property
    def inscribed_radius(self) -> float:
        """The largest disc centred on the body origin (mid-axle) that fits inside the box."""
        return float(min(-self.x_min, self.x_max, -self.y_min, self.y_max))

    def world_corners(self, pose: Sequence[float]) -> np.ndarray:
        """The corners at world pose (x, y, theta), shape (4, 2)."""
        x, y, theta = pose
        c, s = np.cos(theta), np.sin(theta)
        pts = self.corners
        return np.column_stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1]])


@dataclass(frozen=True)
class Scene:
    """Every surface of a run's world, as arrays; `mapped` is what the daemon was told."""

    walls: np.ndarray  # (W, 2, 2) the map's walls
    polygons: tuple[np.ndarray, ...] = ()  # the map's known furniture, each (K, 2), solid
    unmapped_circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (C, 3) x, y, r
    unmapped_polygons: tuple[np.ndarray, ...] = ()  # each (K, 2), solid
    names: dict[str, str] = field(default_factory=dict)  # free-form labels (map, scenario)

    @property
    def solids(self) -> tuple[np.ndarray, ...]:
        """Every filled polygon: known furniture and unmapped polygons."""
        return self.polygons + self.unmapped_polygons

    @property
    def segments(self) -> np.ndarray:
        """Every straight surface: walls and the edges of every polygon, shape (S, 2, 2)."""
        parts = [np.asarray(self.walls, dtype=float).reshape(-1, 2, 2)]
        for poly in self.solids:
            pts = np.asarray(poly, dtype=float)
            parts.append(np.stack([pts, np.roll(pts, -1, axis=0)], axis=1))
        return np.concatenate(parts, axis=0)

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) over all surfaces; a unit box at the origin if empty."""
        pts = [self.segments.reshape(-1, 2)]
        circles = np.asarray(self.unmapped_circles, dtype=float).reshape(-1, 3)
        if len(circles):
            r = circles[:, 2:3]
            pts += [circles[:, :2] - r, circles[:, :2] + r]
        allpts = np.concatenate(pts, axis=0)
        if len(allpts) == 0:
            return (-0.5, -0.5, 0.5, 0.5)
        lo, hi = allpts.min(axis=0), allpts.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments a-b; all (..., 2), broadcast together."""
    ab = b - a
    ap = p - a
    denom = np.sum(ab * ab, axis=-1)
    t = np.where(denom > 0, np.sum(ap * ab, axis=-1) / np.where(denom > 0, denom, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.hypot(*np.moveaxis(p - closest, -1, 0))


def segment_segment_distance(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance between segments p1-p2 and q1-q2 (0 when they cross or touch); (..., 2) broadcast."""
    d = np.minimum(
        np.minimum(point_segment_distance(p1, q1, q2), point_segment_distance(p2, q1, q2)),
        np.minimum(point_segment_distance(q1, p1, p2), point_segment_distance(q2, p1, p2)),
    )
    # A proper crossing (each segment's ends strictly on both sides of the other) has
    # distance 0 though no end touches; touching and collinear cases are covered by d.
    u, v = p2 - p1, q2 - q1
    crosses = (_cross(u, q1 - p1) * _cross(u, q2 - p1) < 0) & (_cross(v, p1 - q1) * _cross(v, p2 - q1) < 0)
    return np.where(crosses, 0.0, d)


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of points (N, 2) lie inside polygon (K, 2)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    poly = np.asarray(polygon, dtype=float)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    straddles = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    hits = straddles & (x < x_cross)
    return (np.count_nonzero(hits, axis=1) % 2) == 1


def point_clearance(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Distance from each point (N, 2) to the nearest surface; 0 inside a solid or circle."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    seg = scene.segments
    circles = np.asarray(scene.unmapped_circles, dtype=float).reshape(-1, 3)
    out = np.full(len(pts), np.inf)
    for lo in range(0, len(pts), _CHUNK):
        block = pts[lo : lo + _CHUNK]
        best = np.full(len(block), np.inf)
        if len(seg):
            d = point_segment_distance(block[:, None, :], seg[None, :, 0, :], seg[None, :, 1, :])
            best = np.minimum(best, d.min(axis=1))
        if len(circles):
            d = np.hypot(block[:, None, 0] - circles[None, :, 0], block[:, None, 1] - circles[None, :, 1])
            best = np.minimum(best, (d - circles[None, :, 2]).min(axis=1))
        for poly in scene.solids:
            best = np.where(points_in_polygon(block, poly), 0.0, best)
        out[lo : lo + _CHUNK] = best
    return np.maximum(out, 0.0)


def grid_clearance(scene: Scene, xs: np.ndarray, ys: np.ndarray, cap_m: float) -> np.ndarray:
    """`point_clearance` of every grid centre (ny, nx), the centre of cell (ix, iy) at (xs[ix], ys[iy])
    with xs and ys increasing, capped at `cap_m` (> 0).

    Each surface is measured only on the cells within `cap_m` of its bounding box: a surface is
    farther than that from every other cell, so each value below `cap_m` is `point_clearance`'s own
    (the same arithmetic on the same numbers) and every other value is `cap_m`. About a tenth of
    the work for a grid whose cells are mostly far from any surface."""
    xs = np.asarray(xs, dtype=float)
    ys = np.asarray(ys, dtype=float)
    out = np.full((len(ys), len(xs)), float(cap_m))

    def window(lo_x: float, lo_y: float, hi_x: float, hi_y: float) -> tuple[slice, slice, np.ndarray]:
        """(rows, columns, their centres (k, 2) row by row) of the cells whose centres lie in the box."""
        cols = slice(int(np.searchsorted(xs, lo_x, "left")), int(np.searchsorted(xs, hi_x, "right")))
        rows = slice(int(np.searchsorted(ys, lo_y, "left")), int(np.searchsorted(ys, hi_y, "right")))
        gx, gy = np.meshgrid(xs[cols], ys[rows])
        return rows, cols, np.column_stack([gx.ravel(), gy.ravel()])

    for a, b in scene.segments:
        rows, cols, pts = window(min(a[0], b[0]) - cap_m, min(a[1], b[1]) - cap_m,
                                 max(a[0], b[0]) + cap_m, max(a[1], b[1]) + cap_m)
        if len(pts):
            block = out[rows, cols]
            np.minimum(block, point_segment_distance(pts, a, b).reshape(block.shape), out=block)
    for cx, cy, r in np.asarray(scene.unmapped_circles, dtype=float).reshape(-1, 3):
        reach = r + cap_m
        rows, cols, pts = window(cx - reach, cy - reach, cx + reach, cy + reach)
        if len(pts):
            block = out[rows, cols]
            np.minimum(block, (np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - r).reshape(block.shape), out=block)
    for poly in scene.solids:
        poly = np.asarray(poly, dtype=float)
        rows, cols, pts = window(*poly.min(axis=0), *poly.max(axis=0))
        if len(pts):
            block = out[rows, cols]
            block[points_in_polygon(pts, poly).reshape(block.shape)] = 0.0
    return np.maximum(out, 0.0)


def segment_clearance(scene: Scene, start: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """For the straight moves start -> each of ends (M, 2): distance to the nearest surface."""
    p = np.asarray(start, dtype=float).reshape(1, 1, 2)
    q = np.asarray(ends, dtype=float).reshape(-1, 1, 2)
    seg = scene.segments
    circles = np.asarray(scene.unmapped_circles, dtype=float).reshape(-1, 3)
    best = np.full(q.shape[0], np.inf)
    if len(seg):
        d = segment_segment_distance(p, q, seg[None, :, 0, :], seg[None, :, 1, :])
        best = np.minimum(best, d.min(axis=1))
    if len(circles):
        d = point_segment_distance(circles[None, :, :2], p, q) - circles[None, :, 2]
        best = np.minimum(best, d.min(axis=1))
    # Both ends in free space and no edge crossed: the move cannot be inside a solid.
    return np.maximum(best, 0.0)


def _point_box_distance(p: np.ndarray, box: Box) -> np.ndarray:
    dx = np.maximum(np.maximum(box.x_min - p[..., 0], p[..., 0] - box.x_max), 0.0)
    dy = np.maximum(np.maximum(box.y_min - p[..., 1], p[..., 1] - box.y_max), 0.0)
    return np.hypot(dx, dy)


def _to_body(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """World points (S, 2) into the body frames of poses (T, 3): (T, S, 2)."""
    c = np.cos(poses[:, 2])[:, None]
    s = np.sin(poses[:, 2])[:, None]
    dx = points[None, :, 0] - poses[:, None, 0]
    dy = points[None, :, 1] - poses[:, None, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def footprint_clearance(scene: Scene, box: Box, poses: np.ndarray) -> np.ndarray:
    """Distance between the footprint at each pose (T, 3) and the nearest surface; 0 on contact.

    Every point of the footprint lies within `reach` (its farthest corner) of the axle, so a
    segment is at least its distance from the axle less `reach` from the footprint. Each pose's
    exact distance is first taken to the segment nearest its axle, and then only to the segments
    that bound does not rule out: the same arithmetic on the same numbers as measuring every
    segment (the nearest one is always among them), for a few of them."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    seg = scene.segments
    circles = np.asarray(scene.unmapped_circles, dtype=float).reshape(-1, 3)
    corners = box.corners
    edges = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    # the bound's own rounding (a few 1e-16 m) is far inside this slack: it only keeps more segments
    reach = float(np.max(np.hypot(corners[:, 0], corners[:, 1]))) + 1e-9
    out = np.full(len(poses), np.inf)
    for lo in range(0, len(poses), _CHUNK // 4):
        block = poses[lo : lo + _CHUNK // 4]
        best = np.full(len(block), np.inf)
        if len(seg):
            axle = point_segment_distance(block[:, None, :2], seg[None, :, 0, :], seg[None, :, 1, :])
            nearest = np.argmin(axle, axis=1)
            rows = np.arange(len(block))
            c = np.cos(block[:, 2])  # as _to_body takes them: the same numbers for every pair below
            sn = np.sin(block[:, 2])
            bound = _pair_clearance(block, c, sn, seg, rows, nearest, box, edges)
            ti, si = np.nonzero(axle - reach <= bound[:, None])
            best = np.minimum(best, bound)
            np.minimum.at(best, ti, _pair_clearance(block, c, sn, seg, ti, si, box, edges))
        if len(circles):
            centres = _to_body(circles[:, :2], block)
            best = np.minimum(best, (_point_box_distance(centres, box) - circles[None, :, 2]).min(axis=1))
        for poly in scene.solids:
            # The footprint wholly inside a solid crosses no edge: its axle point is inside.
            best = np.where(points_in_polygon(block[:, :2], poly), 0.0, best)
        out[lo : lo + len(block)] = best
    return np.maximum(out, 0.0)


def _pair_clearance(poses: np.ndarray, c: np.ndarray, s: np.ndarray, seg: np.ndarray, ti: np.ndarray,
                    si: np.ndarray, box: Box, edges: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """The footprint at pose ti[k] (cos, sin of its heading: c, s) against segment si[k], for each k:
    `_to_body`'s and the box tests' arithmetic, pair by pair."""
    cp, sp = c[ti], s[ti]
    px, py = poses[ti, 0], poses[ti, 1]
    ends = []
    for end in (0, 1):
        dx = seg[si, end, 0] - px
        dy = seg[si, end, 1] - py
        ends.append(np.stack([cp * dx + sp * dy, -sp * dx + cp * dy], axis=-1))
    a, b = ends
    # Two disjoint convex sets are nearest boundary to boundary; a wall
    # wholly inside the box is caught by its ends' box distance (0).
    d = np.minimum(_point_box_distance(a, box), _point_box_distance(b, box))
    for e1, e2 in edges:
        d = np.minimum(d, segment_segment_distance(a, b, e1, e2))
    return d
