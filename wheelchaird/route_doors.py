"""Doors on the map: passages narrow for the chair, and a route reshaped to enter each on its axis.

A door is a gap between a surface's end point (a jamb, a polygon corner) and
the nearest point of another surface, at least the chair's width and at most
`door_max_m` wide (narrower than the chair is long: it cannot pass across
it), with nothing nearer its middle than its two sides. Its axis is the
normal of the gap through the middle.

`shape(points, ...)` takes a route polyline and, at each door it crosses,
replaces the part within `approach_m` of the door's middle by the approach
point on the axis (`approach_m` out on the near side: room for the chair to
turn onto the axis, its front corners sweep 0.86 m), the door's middle and
the exit point (`exit_m` out on the far side, where the back has cleared the
door and the chair may turn again). `Gate`s name the approach points, where
the follower turns the chair onto the axis before it goes on. Pure computation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Door", "Gate", "find_doors", "shape"]


@dataclass(frozen=True)
class Door:
    """A narrow passage: its two sides (world points), middle, unit normal and width."""

    a: np.ndarray
    b: np.ndarray

    @property
    def middle(self) -> np.ndarray:
        return (self.a + self.b) / 2.0

    @property
    def width_m(self) -> float:
        return float(np.hypot(*(self.b - self.a)))

    @property
    def key(self) -> tuple[float, float]:
        """The door's name in a set (its middle to the cm)."""
        m = self.middle
        return (round(float(m[0]), 2), round(float(m[1]), 2))

    @property
    def normal(self) -> np.ndarray:
        d = (self.b - self.a) / max(self.width_m, 1e-12)
        return np.array([-d[1], d[0]])


@dataclass(frozen=True)
class Gate:
    """Where the route turns onto a door's axis: the approach point and the axis heading (rad)."""

    point: np.ndarray
    heading: float
    door: Door


def _distances(points: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance (n, m) of each point to each segment, the nearest point on each (n, m, 2))."""
    a = seg[None, :, 0:2]
    ab = seg[None, :, 2:4] - a
    ap = points[:, None, :] - a
    t = np.clip((ap * ab).sum(axis=2) / np.maximum((ab * ab).sum(axis=2), 1e-12), 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.hypot(*(points[:, None, :] - q).transpose(2, 0, 1)), q


def find_doors(segments: np.ndarray, min_width_m: float, max_width_m: float) -> list[Door]:
    """Every gap on the map between `min_width_m` and `max_width_m` wide with nothing nearer its middle."""
    seg = np.asarray(segments, dtype=float).reshape(-1, 4)
    if not len(seg):
        return []
    ends = np.concatenate([seg[:, 0:2], seg[:, 2:4]])
    width, q = _distances(ends, seg)
    # a segment that meets the end point there (its own, or the next wall of a corner) is no side
    touches = (np.hypot(*(ends[:, None, :] - seg[None, :, 0:2]).transpose(2, 0, 1)) < 1e-6) | (
        np.hypot(*(ends[:, None, :] - seg[None, :, 2:4]).transpose(2, 0, 1)) < 1e-6)
    pi, sj = np.nonzero(~touches & (width >= min_width_m) & (width <= max_width_m))
    if not len(pi):
        return []
    p, qq, w = ends[pi], q[pi, sj], width[pi, sj]
    mid = (p + qq) / 2.0
    nearest, _ = _distances(mid, seg)
    open_gap = nearest.min(axis=1) >= w / 2.0 - 1e-3  # nothing else narrows it
    doors: list[Door] = []
    for k in np.nonzero(open_gap)[0]:
        if any(float(np.hypot(*(d.middle - mid[k]))) < 0.2 for d in doors):
            continue
        doors.append(Door(p[k].copy(), qq[k].copy()))
    return doors


def _crossing(p0: np.ndarray, p1: np.ndarray, door: Door) -> bool:
    """Whether the leg p0 -> p1 crosses the door's gap."""
    def side(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    d1, d2 = side(door.a, door.b, p0), side(door.a, door.b, p1)
    d3, d4 = side(p0, p1, door.a), side(p0, p1, door.b)
    # half-open on the door's line (a leg ending in the middle crosses, the next one does not)
    return (d1 >= 0.0) != (d2 >= 0.0) and d3 * d4 <= 0.0


def _circle_exit(points: np.ndarray, centre: np.ndarray, radius: float, forward: bool,
                 index: int) -> tuple[np.ndarray, int] | None:
    """Walking the polyline from leg `index` backwards (or forwards), the first point at `radius`
    from `centre`, and the index of the vertex beyond it (None: the polyline stays inside)."""
    legs = range(index, -1, -1) if not forward else range(index, len(points) - 1)
    for i in legs:
        a, b = (points[i + 1], points[i]) if not forward else (points[i], points[i + 1])
        # solve |a + t (b - a) - c| = r for the largest t in [0, 1] beyond the inside part
        d = b - a
        f = a - centre
        qa = float(d @ d)
        if qa < 1e-12:
            continue
        qb = 2.0 * float(f @ d)
        qc = float(f @ f) - radius * radius
        disc = qb * qb - 4.0 * qa * qc
        if disc < 0.0:
            continue
        t = (-qb + math.sqrt(disc)) / (2.0 * qa)
        if 0.0 <= t <= 1.0:
            return a + t * d, (i if not forward else i + 1)
    return None


def shape(points: np.ndarray, doors: list[Door], approach_m: float, exit_m: float, on_axis_m: float = 0.3,
          turn_room_m: float = 0.9, entered: frozenset[tuple[float, float]] = frozenset()
          ) -> tuple[np.ndarray, list[Gate]]:
    """The polyline with each door it crosses entered on its axis, and the gates (approach points).

    A route that starts within `approach_m` of a door turns onto the axis where it stands if
    it is within `on_axis_m` of it and at least `turn_room_m` before the door (room for the
    front corners to swing), goes on through (no gate) if it is that near the axis but
    nearer the door, and otherwise goes out to the approach point first. A door in
    `entered` (the chair was turned onto its axis already) is followed from where the chair
    stands through the middle, with no gate."""
    pts = np.asarray(points, dtype=float)
    gates: list[Gate] = []
    i = 0
    while i < len(pts) - 1:
        door = next((d for d in doors if _crossing(pts[i], pts[i + 1], d)), None)
        if door is None:
            i += 1
            continue
        n = door.normal
        if float(n @ (pts[i + 1] - pts[i])) < 0.0:
            n = -n
        mid = door.middle
        approach = mid - approach_m * n
        exit_pt = mid + exit_m * n
        before = _circle_exit(pts, mid, approach_m, forward=False, index=i)
        after = _circle_exit(pts, mid, exit_m, forward=True, index=i)
        head = [pts[: before[1] + 1], before[0][None, :]] if before is not None else [pts[:1]]
        through = before is None and door.key in entered
        if through:
            approach = pts[0]
        elif before is None:
            # the route starts near the door: near the axis, it turns onto it where it is (on
            # the axis abreast of it, or where it stands if that is nearer the door than a
            # turn on the spot needs, as far as the governor lets it); off the axis, it goes out
            # to the approach point first (room to straighten before the jambs)
            along = float((pts[0] - mid) @ n)
            if abs(float((pts[0] - mid) @ np.array([-n[1], n[0]]))) <= on_axis_m:
                foot = mid + along * n
                if along > -turn_room_m or np.hypot(*(pts[0] - foot)) <= 0.05:
                    approach = pts[0]
                else:
                    approach = foot
        if before is not None and np.hypot(*(head[1][0] - approach)) < 0.2:
            head = head[:1]  # the route met the circle next to the approach point
        tail = [after[0][None, :], pts[after[1]:]] if after is not None else [pts[-1:]]
        if after is not None and (np.hypot(*(after[0] - pts[after[1]])) < 0.2 or np.hypot(*(after[0] - exit_pt)) < 0.2):
            tail = tail[1:]  # a circle point next to a kept one
        if after is None:
            exit_pt = mid + max(float((pts[-1] - mid) @ n), 0.0) * n
        core = np.array([approach, mid, exit_pt])
        new = np.concatenate(head + [core] + tail)
        keep = np.concatenate([[True], np.hypot(*np.diff(new, axis=0).T) > 1e-6])
        new = new[keep]
        if not through:
            gates.append(Gate(approach.copy(), math.atan2(n[1], n[0]), door))
        start_again = int(np.argmin(np.hypot(*(new - exit_pt).T)))
        pts = new
        i = max(start_again, i + 1)
    return pts, gates
