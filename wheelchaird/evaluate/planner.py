"""The reference for the path-length ratio: the shortest collision-free path of the chair on a scene.

Model and why. The chair is a rectangle that turns, so its exact shortest
path lives in (x, y, theta) and depends on how it may turn; a faithful
search there is costly and depends on a controller we are trying to judge.
Instead the reference is the shortest path of the largest disc centred on
the mid-axle point that fits inside the footprint (`Box.inscribed_radius`,
0.30 m for the default chair). Every pose of the rectangle that touches
nothing has its disc touching nothing, so every collision-free path of the
chair's mid-axle point is a path of the disc: the disc's shortest path is a
**lower bound** on the chair's, and `driven / reference >= 1` is an honest
ratio (a rectangle that must turn in a narrow door needs more room still, so
the true optimum can only be longer).

Computation. A grid of `cell_m` (default 5 cm) over the scene; a cell is
free when its centre is at least `radius - cell_diagonal / 2` from every
surface (exact distances, `geometry.grid_clearance`: each surface measured
on the cells near it). Shrinking by half a
cell diagonal makes the grid never close a gap that the disc can pass, so
the lower-bound argument survives the discretisation. A* (admissible
Euclidean heuristic) over a 16-connected grid (moves of (1,0), (1,1), (1,2)
and their symmetries, none cutting a blocked cell) finds the route; string
pulling (greedy furthest straight move whose exact clearance is still above
the same threshold) turns the staircase into the any-angle polyline the
chair would drive. The result is within about a cell per corner of the
continuous optimum. Pure numpy + heapq: no SciPy needed for grids of a few
hundred thousand cells.

`reachable(start, goal)` answers only whether a path exists: the grid's
4-connected free regions, labelled once (every 16-connected move that A*
may take passes through free 4-neighbours, so the regions are exactly what
A* can join), then two look-ups per question.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from wheelchaird.evaluate.geometry import Scene, grid_clearance, segment_clearance

__all__ = ["GridPlanner", "PlannedPath", "shortest_path"]

_PAD = 2  # blocked cells around the grid: 16-connected moves reach 2 cells away
_BLOCKED = bytes([1, 0]) + bytes(254)  # bytes.translate table: free 1 -> 0, blocked 0 -> 1


@dataclass(frozen=True)
class PlannedPath:
    """A shortest path, or why there is none (`found` False, `length_m` inf)."""

    found: bool
    length_m: float
    points: np.ndarray  # (K, 2) polyline from start to goal, world frame
    radius_m: float
    cell_m: float
    reason: str = ""


def _moves(width: int) -> list[tuple[int, float, int | None, int]]:
    """(flat offset, length in cells, flat offsets of the two cells the move passes through, or
    None and 0 for a move that passes through none)."""
    moves = []
    for dx in range(-2, 3):
        for dy in range(-2, 3):
            if (dx, dy) == (0, 0) or (abs(dx) == 2 and abs(dy) != 1) or (abs(dy) == 2 and abs(dx) != 1):
                continue
            sx, sy = (dx > 0) - (dx < 0), (dy > 0) - (dy < 0)
            if abs(dx) == 1 and abs(dy) == 1:
                through = [(sx, 0), (0, sy)]
            elif abs(dy) == 2:
                through = [(0, sy), (dx, sy)]
            elif abs(dx) == 2:
                through = [(sx, 0), (sx, dy)]
            else:
                through = []
            cells = [ty * width + tx for tx, ty in through]
            moves.append((dy * width + dx, math.hypot(dx, dy), *(cells if cells else (None, 0))))
    return moves


class GridPlanner:
    """Shortest paths of a disc of `radius_m` on one scene; the grid is built once, then reused."""

    def __init__(self, scene: Scene, radius_m: float, cell_m: float = 0.05, margin_m: float = 1.0) -> None:
        if not (radius_m >= 0 and cell_m > 0):
            raise ValueError(f"planner: radius {radius_m} m must be >= 0 and cell {cell_m} m > 0")
        self.scene = scene
        self.radius_m = float(radius_m)
        self.cell_m = float(cell_m)
        self.threshold_m = max(self.radius_m - self.cell_m * math.sqrt(0.5), 0.0)
        x0, y0, x1, y1 = scene.bounds()
        self.origin = np.array([x0 - margin_m, y0 - margin_m])
        self.nx = int(math.ceil((x1 - x0 + 2 * margin_m) / cell_m)) + 1
        self.ny = int(math.ceil((y1 - y0 + 2 * margin_m) / cell_m)) + 1
        # each cell centre's clearance, capped a cell above the threshold: only the test below reads it
        self.clearance = grid_clearance(scene, self.origin[0] + cell_m * np.arange(self.nx),
                                        self.origin[1] + cell_m * np.arange(self.ny), self.threshold_m + cell_m)
        free = np.zeros((self.ny + 2 * _PAD, self.nx + 2 * _PAD), dtype=np.uint8)
        free[_PAD:-_PAD, _PAD:-_PAD] = self.clearance >= self.threshold_m
        self._width = self.nx + 2 * _PAD
        self._free = bytearray(free.ravel().tobytes())
        self._moves = _moves(self._width)
        self._regions: list[int] | None = None  # 4-connected free region of each cell, built when asked

    # grid <-> world --------------------------------------------------------
    def _cell(self, xy: np.ndarray) -> tuple[int, int] | None:
        ix, iy = np.rint((np.asarray(xy, dtype=float) - self.origin) / self.cell_m).astype(int)
        if 0 <= ix < self.nx and 0 <= iy < self.ny:
            return int(ix), int(iy)
        return None

    def _flat(self, ix: int, iy: int) -> int:
        return (iy + _PAD) * self._width + ix + _PAD

    def _xy(self, flat: int) -> np.ndarray:
        iy, ix = divmod(flat, self._width)
        return self.origin + self.cell_m * np.array([ix - _PAD, iy - _PAD], dtype=float)

    def _snap(self, xy: np.ndarray) -> int | None:
        """The free cell nearest to xy within the disc's radius (a run may end touching a wall)."""
        cell = self._cell(xy)
        if cell is None:
            return None
        if self._free[self._flat(*cell)]:
            return self._flat(*cell)
        reach = int(math.ceil(max(self.radius_m, self.cell_m) / self.cell_m)) + 1
        best: tuple[float, int] | None = None
        for iy in range(max(cell[1] - reach, 0), min(cell[1] + reach + 1, self.ny)):
            for ix in range(max(cell[0] - reach, 0), min(cell[0] + reach + 1, self.nx)):
                flat = self._flat(ix, iy)
                if self._free[flat]:
                    d = float(np.hypot(*(self._xy(flat) - xy)))
                    if d <= self.radius_m + self.cell_m and (best is None or d < best[0]):
                        best = (d, flat)
        return None if best is None else best[1]

    # search ------------------------------------------------------------------
    def _astar(self, start: int, goal: int) -> list[int] | None:
        # the moves in their order: the first of equal costs is kept
        free, width, moves = self._free, self._width, self._moves
        gy, gx = divmod(goal, width)
        inf = math.inf
        cost = [inf] * len(free)
        cost[start] = 0.0
        parent = {start: start}
        done = bytearray(free.translate(_BLOCKED))  # a cell not free, or closed
        hypot, push, pop = math.hypot, heapq.heappush, heapq.heappop
        heap = [(hypot(start % width - gx, start // width - gy), 0.0, start)]
        while heap:
            _, g, node = pop(heap)
            if done[node]:  # closed (a cell on the heap is free)
                continue
            if node == goal:
                path = [node]
                while node != start:
                    node = parent[node]
                    path.append(node)
                return path[::-1]
            done[node] = 1
            for offset, step, t1, t2 in moves:
                nxt = node + offset
                if done[nxt]:
                    continue
                if t1 is not None and not (free[node + t1] and free[node + t2]):
                    continue
                g2 = g + step
                if g2 < cost[nxt]:
                    cost[nxt] = g2
                    parent[nxt] = node
                    ny, nx = divmod(nxt, width)
                    push(heap, (g2 + hypot(nx - gx, ny - gy), g2, nxt))
        return None

    def _pull_string(self, points: np.ndarray) -> np.ndarray:
        """Greedy any-angle smoothing: from each kept point, the furthest one in straight view."""
        kept = [0]
        i = 0
        limit = self.threshold_m - 1e-9
        while i < len(points) - 1:
            clear = segment_clearance(self.scene, points[i], points[i + 1 :]) >= limit
            visible = np.flatnonzero(clear)
            i = i + 1 + (int(visible[-1]) if len(visible) else 0)
            kept.append(i)
        return points[kept]

    def _region_labels(self) -> list[int]:
        if self._regions is None:
            free, width = self._free, self._width
            labels = [0] * len(free)
            region = 0
            for seed in range(len(free)):
                if not free[seed] or labels[seed]:
                    continue
                region += 1
                labels[seed] = region
                todo = deque([seed])
                while todo:
                    node = todo.popleft()
                    for nxt in (node + 1, node - 1, node + width, node - width):
                        if free[nxt] and not labels[nxt]:  # the padding is never free: no bounds checks
                            labels[nxt] = region
                            todo.append(nxt)
            self._regions = labels
        return self._regions

    def reachable(self, start: tuple[float, float] | np.ndarray, goal: tuple[float, float] | np.ndarray) -> bool:
        """Whether the disc can go from start to goal (as `shortest_path(...).found`, without the search)."""
        ends = []
        for xy in (start, goal):
            xy = np.asarray(xy, dtype=float)[:2]
            if not np.all(np.isfinite(xy)):
                return False
            flat = self._snap(xy)
            if flat is None:
                return False
            ends.append(flat)
        labels = self._region_labels()
        return labels[ends[0]] == labels[ends[1]]

    def shortest_path(self, start: tuple[float, float] | np.ndarray, goal: tuple[float, float] | np.ndarray) -> PlannedPath:
        """The shortest path from start to goal (world xy), or `found=False` with the reason."""
        start_xy = np.asarray(start, dtype=float)[:2]
        goal_xy = np.asarray(goal, dtype=float)[:2]

        def none(reason: str) -> PlannedPath:
            return PlannedPath(False, math.inf, np.zeros((0, 2)), self.radius_m, self.cell_m, reason)

        ends = []
        for label, xy in (("start", start_xy), ("goal", goal_xy)):
            if not np.all(np.isfinite(xy)):
                return none(f"{label} {xy.tolist()} is not finite")
            flat = self._snap(xy)
            if flat is None:
                return none(
                    f"{label} ({xy[0]:.2f}, {xy[1]:.2f}) has no free place for a disc of radius "
                    f"{self.radius_m:.2f} m within reach (inside an obstacle or off the map)"
                )
            ends.append(flat)
        cells = self._astar(ends[0], ends[1])
        if cells is None:
            return none(
                f"no collision-free path from ({start_xy[0]:.2f}, {start_xy[1]:.2f}) to "
                f"({goal_xy[0]:.2f}, {goal_xy[1]:.2f}) for a disc of radius {self.radius_m:.2f} m"
            )
        points = np.vstack([start_xy, *(self._xy(c) for c in cells), goal_xy])
        points = self._pull_string(points)
        length = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
        return PlannedPath(True, length, points, self.radius_m, self.cell_m)


def shortest_path(
    scene: Scene,
    start: tuple[float, float] | np.ndarray,
    goal: tuple[float, float] | np.ndarray,
    radius_m: float,
    cell_m: float = 0.05,
) -> PlannedPath:
    """One-off convenience: build the grid for `scene` and plan start -> goal."""
    return GridPlanner(scene, radius_m, cell_m).shortest_path(start, goal)
