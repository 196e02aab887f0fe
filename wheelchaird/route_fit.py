"""Whether the chair's rectangle fits along a route: straight legs and the corners it turns on the spot.

The rectangle (the governor's `Footprint`) is covered by discs on its centre
line, `spacing_m` apart, each of radius sqrt((w/2)^2 + (spacing/2)^2), so a
pose fits when every disc centre has at least that radius (plus `margin_m`)
of clearance. Poses are taken every `step_m` along each leg with the leg's
heading, and at each vertex the headings between the two legs every
`turn_step_rad` (the swept corners of a turn on the spot, the worst a
follower does there). Clearance is read from the route's grid (bilinear);
only where the grid says a disc is within a cell of touching is it measured
exactly against the map's segments and the echo points. Pure computation.
"""

from __future__ import annotations

import math
from itertools import accumulate

import numpy as np

from wheelchaird.governor import Footprint
from wheelchaird.route_grid import ClearanceGrid

__all__ = ["FootprintCheck"]


def _wrap(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


class FootprintCheck:
    """`first_misfit(points, clearance, obstacles)`: the arc length where the rectangle first does not fit."""

    def __init__(self, footprint: Footprint, grid: ClearanceGrid, segments: np.ndarray, margin_m: float = 0.02,
                 spacing_m: float = 0.1, step_m: float = 0.05, turn_step_rad: float = math.radians(3.0),
                 skip_m: float = 0.5) -> None:
        n = max(int(math.ceil(footprint.length / spacing_m)), 1)
        spacing = footprint.length / n
        self.body_x = footprint.back_x + spacing * (np.arange(n) + 0.5)
        self.radius = math.hypot(footprint.width / 2.0, spacing / 2.0)
        self.margin = margin_m
        self.grid = grid
        self.segments = np.asarray(segments, dtype=float).reshape(-1, 4)
        self.step_m = step_m
        self.turn_step = turn_step_rad
        self.skip_m = skip_m
        # how far from a pose on the route a clearance reading can change its verdict: the farthest
        # disc centre, the clearance the unsure band reaches (need + a cell), and the cells the
        # bilinear reading takes (a cell diagonal)
        self.reach_m = float(np.abs(self.body_x).max()) + self.radius + margin_m + grid.cell_m * (1.0 + math.sqrt(2.0))

    def poses(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(poses (n, 3) along the route and at its turns, the arc length of each).

        Along each leg (legs shorter than 1e-9 m skipped) a pose every `step_m` from its start,
        with the leg's heading; at the start of each leg after the first, the headings between
        the last leg's and this one's every `turn_step` at most; the last point with the last
        heading. All rows are built at once, with the arithmetic a leg's own arrays would use
        (`np.arange(0, length, step)`, `np.linspace(0, 1, k + 1)`), so the poses are the same floats."""
        pts = np.asarray(points, dtype=float)
        d = pts[1:] - pts[:-1]
        keep = ~(np.hypot(d[:, 0], d[:, 1]) < 1e-9)
        if not keep.any():
            return np.zeros((0, 3)), np.zeros(0)
        a, d = pts[:-1][keep], d[keep]
        lengths = np.hypot(d[:, 0], d[:, 1])
        h = np.array([math.atan2(y, x) for x, y in d.tolist()])
        s0 = np.array(list(accumulate(lengths.tolist(), initial=0.0)))  # each leg's start, summed in order
        steps = np.array([math.ceil(v / self.step_m) for v in lengths.tolist()], dtype=np.int64)  # len(arange)
        # leg j's block of rows: k_j - 1 turn rows (j > 0; at a, heading h[j-1] + f * turn, f = i / k
        # for 0 < i < k), then its steps rows (a + d * t / length, heading h, arc s0 + t, t = i * step_m)
        turn = np.zeros(len(a))
        turn[1:] = _wrap(h[1:] - h[:-1])
        k = np.array([1] + [int(abs(v) // self.turn_step) + 1 for v in turn[1:].tolist()], dtype=np.int64)
        size = k - 1 + steps
        row = np.repeat(np.arange(len(a)), size)
        at = np.arange(int(size.sum())) - np.repeat(np.cumsum(size) - size, size)  # the row's place in its block
        rk = k[row]
        turning = at < rk - 1
        t = (at - (rk - 1)) * self.step_m
        f = (at + 1) * (1.0 / rk) + 0.0
        ll, hp = lengths[row], h[np.maximum(row - 1, 0)]
        ax, ay = a[row, 0], a[row, 1]
        rows = np.column_stack([np.where(turning, ax, ax + d[row, 0] * t / ll), np.where(turning, ay, ay + d[row, 1] * t / ll),
                                np.where(turning, hp + f * turn[row], h[row])])
        arcs = np.where(turning, s0[row], s0[row] + t)
        end = np.array([[pts[-1][0], pts[-1][1], h[-1]]])
        return np.concatenate([rows, end]), np.concatenate([arcs, s0[-1:]])

    def _bilinear(self, clear: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The clearance at points (x, y), bilinear between the four cell centres round each."""
        g = self.grid
        fx = np.minimum(np.maximum((x - g.origin[0]) / g.cell_m, 0.0), g.nx - 1.000001)  # np.clip's arithmetic
        fy = np.minimum(np.maximum((y - g.origin[1]) / g.cell_m, 0.0), g.ny - 1.000001)
        x0 = fx.astype(int)
        y0 = fy.astype(int)
        tx, ty = fx - x0, fy - y0
        flat = clear.ravel()
        i00 = y0 * g.nx + x0
        c00, c10 = flat[i00], flat[i00 + 1]
        c01, c11 = flat[i00 + g.nx], flat[i00 + g.nx + 1]
        return (c00 * (1 - tx) + c10 * tx) * (1 - ty) + (c01 * (1 - tx) + c11 * tx) * ty

    def _exact(self, xy: np.ndarray, obstacles: np.ndarray | None, obstacle_radius_m: float) -> np.ndarray:
        out = np.full(len(xy), np.inf)
        seg = self.segments
        if len(seg):
            a = seg[None, :, 0:2]
            ab = seg[None, :, 2:4] - a
            ap = xy[:, None, :] - a
            den = np.maximum((ab * ab).sum(axis=2), 1e-12)
            t = np.clip((ap * ab).sum(axis=2) / den, 0.0, 1.0)
            out = np.hypot(*(ap - t[..., None] * ab).transpose(2, 0, 1)).min(axis=1)
        if obstacles is not None and len(obstacles):
            d = np.hypot(xy[:, None, 0] - obstacles[None, :, 0], xy[:, None, 1] - obstacles[None, :, 1])
            out = np.minimum(out, np.maximum(d.min(axis=1) - obstacle_radius_m, 0.0))
        return out

    def first_misfit(self, points: np.ndarray, clear: np.ndarray, obstacles: np.ndarray | None = None,
                     obstacle_radius_m: float = 0.0) -> float | None:
        """The arc length of the first pose where the rectangle does not fit, or None when it fits
        everywhere. The first and last `skip_m` are not checked: the chair stands where it
        stands, and it stops short of a goal it may not face in the route's heading."""
        poses, arcs = self.poses(np.asarray(points, dtype=float))
        total = arcs[-1] if len(arcs) else 0.0
        keep = (arcs >= min(self.skip_m, total)) & (arcs <= max(total - self.skip_m, 0.0))
        poses, arcs = poses[keep], arcs[keep]
        if not len(poses):
            return None
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        # the disc centres, pose by pose (x and y apart: the arithmetic of an (n, 2) array, faster)
        x = (poses[:, 0:1] + c[:, None] * self.body_x[None, :]).ravel()
        y = (poses[:, 1:2] + s[:, None] * self.body_x[None, :]).ravel()
        need = self.radius + self.margin
        approx = self._bilinear(clear, x, y)
        bad = approx < need
        unsure = (approx < need + self.grid.cell_m) & (approx > 0.0)
        if np.any(unsure):
            idx = np.nonzero(unsure)[0]
            exact = self._exact(np.column_stack([x[idx], y[idx]]), obstacles, obstacle_radius_m)
            # a cell inside a polygon reads 0 on the grid: only those stay judged by the grid
            bad[idx] = exact < need
        per_pose = bad.reshape(len(poses), len(self.body_x)).any(axis=1)
        if not np.any(per_pose):
            return None
        return float(arcs[int(np.argmax(per_pose))])
