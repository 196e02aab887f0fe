"""Intermediate target points on the known map: a grid route for the goal seeker (the paper's Sections 4.3 and 8).

The paper's runs are purely reactive: the goal seeker heads for the target
and the avoidance controller takes over near anything. Its own remedy for
blocking and corner situations is to "synchronise the map with the
control" through intermediate target points. This module gives them:

- a grid over the map (`cell_m`, 0.1 m), each cell's clearance (distance to
  the nearest wall or polygon edge, or remembered echo point; 0 inside a
  polygon);
- A* over the 8-connected grid; a step into a cell costs its length times
  `1 + weight * (prefer - clearance) / prefer` while the clearance is under
  `prefer_m` (the route keeps away from things when it can), and a cell
  with less than `hard_m` of clearance (the chair's half-width plus a
  margin: a 0.9 m door's centre has 0.45 m) costs `blocked_cost` times its
  length: passable only when nothing else is (the chair may stand closer
  than that to a wall at the start); a cell within half a cell diagonal of
  a surface is never entered (a zero-thickness wall between two cell
  centres passes that close to one of them);
- string pulling: from each kept point, the farthest path point reached by
  a straight line whose every cell has at least the clearance of the
  cells the grid path used there, so the polyline does not cut corners.

`Route.carrot(pose)` is what the seeker steers at: the point `lookahead_m`
along the route beyond the point nearest the chair. Pure computation, no I/O.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = ["RouteSettings", "Route", "RoutePlanner"]


class RouteSettings(BaseModel):
    """The [route] table of wheelchaird.toml (SI units); `docs/navigation.md` says why these values."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = Field(True, description="steer the seeker at points of a route on the map (off: the paper's reactive runs)")
    escape: bool = Field(True, description="a parked chair tries a governor-checked slow turn or reversal")
    cell_m: float = Field(0.1, gt=0.0, le=0.5, description="grid cell, m")
    hard_m: float = Field(0.42, ge=0.0, description="a cell with less clearance is passable only when nothing else is, m")
    prefer_m: float = Field(1.0, gt=0.0, description="below this clearance a cell costs more, m")
    weight: float = Field(4.0, ge=0.0, description="extra cost factor of a cell touching a surface")
    blocked_cost: float = Field(50.0, ge=1.0, description="cost factor of a cell under hard_m")
    lookahead_m: float = Field(1.0, gt=0.0, description="the seeker steers at the route point this far ahead, m")
    replan_every: int = Field(5, ge=1, description="plan again every this many cycles (with the remembered echoes)")
    max_expansions: int = Field(
        15000, ge=100, description="give up a plan after this many grid cells (a cycle's time budget)")
    obstacle_radius_m: float = Field(0.05, ge=0.0, description="a remembered echo point is a disc this big, m")


@dataclass
class Route:
    """A polyline from where the chair stood to the goal (world frame)."""

    points: np.ndarray
    lengths: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        seg = np.hypot(*np.diff(self.points, axis=0).T) if len(self.points) > 1 else np.zeros(0)
        self.lengths = np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def length_m(self) -> float:
        return float(self.lengths[-1])

    def _project(self, xy: np.ndarray) -> tuple[float, float]:
        """(arc length of the nearest route point, distance to it)."""
        if len(self.points) == 1:
            return 0.0, float(np.hypot(*(xy - self.points[0])))
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        den = np.maximum((ab * ab).sum(axis=1), 1e-12)
        t = np.clip(((xy - a) * ab).sum(axis=1) / den, 0.0, 1.0)
        foot = a + t[:, None] * ab
        d = np.hypot(*(xy - foot).T)
        i = int(np.argmin(d))
        return float(self.lengths[i] + t[i] * math.sqrt(den[i])), float(d[i])

    def at(self, s_m: float) -> np.ndarray:
        """The route point at arc length s (clamped to the ends)."""
        s = min(max(s_m, 0.0), self.length_m)
        i = int(np.searchsorted(self.lengths, s, side="right")) - 1
        i = min(max(i, 0), len(self.points) - 2) if len(self.points) > 1 else 0
        if len(self.points) == 1:
            return self.points[0].copy()
        span = self.lengths[i + 1] - self.lengths[i]
        t = 0.0 if span <= 0 else (s - self.lengths[i]) / span
        return self.points[i] + t * (self.points[i + 1] - self.points[i])

    def carrot(self, xy: tuple[float, float] | np.ndarray, lookahead_m: float) -> tuple[np.ndarray, float, float]:
        """(the point to steer at, the route length still to go, the chair's distance off the route)."""
        p = np.asarray(xy, dtype=float)[:2]
        s, off = self._project(p)
        return self.at(s + lookahead_m), self.length_m - s, off


_MOVES = [(dx, dy, math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]


def _points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), dtype=bool)
    n = len(polygon)
    for i in range(n):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % n]
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < xc)
    return inside


def _segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest segment (rows x1, y1, x2, y2)."""
    out = np.full(len(points), np.inf)
    for chunk in range(0, len(segments), 16):
        seg = segments[chunk:chunk + 16]
        a = seg[None, :, 0:2]
        ab = seg[None, :, 2:4] - a
        ap = points[:, None, :] - a
        den = np.maximum((ab * ab).sum(axis=2), 1e-12)
        t = np.clip((ap * ab).sum(axis=2) / den, 0.0, 1.0)
        d = np.hypot(*(ap - t[..., None] * ab).transpose(2, 0, 1))
        out = np.minimum(out, d.min(axis=1))
    return out


class RoutePlanner:
    """The map's clearance grid, built once; `plan(start, goal, obstacles)` as often as needed."""

    def __init__(self, segments: np.ndarray, polygons: list[np.ndarray], settings: RouteSettings = RouteSettings(),
                 margin_m: float = 1.0) -> None:
        self.settings = settings
        seg = np.asarray(segments, dtype=float).reshape(-1, 4)
        c = settings.cell_m
        if len(seg):
            lo = np.minimum(seg[:, 0:2], seg[:, 2:4]).min(axis=0) - margin_m
            hi = np.maximum(seg[:, 0:2], seg[:, 2:4]).max(axis=0) + margin_m
        else:
            lo, hi = np.array([-10.0, -10.0]), np.array([10.0, 10.0])
        self.origin = lo
        self.nx = int(math.ceil((hi[0] - lo[0]) / c)) + 1
        self.ny = int(math.ceil((hi[1] - lo[1]) / c)) + 1
        ix, iy = np.meshgrid(np.arange(self.nx), np.arange(self.ny))
        self.centres = lo + c * np.column_stack([ix.ravel(), iy.ravel()])
        clear = _segment_distance(self.centres, seg) if len(seg) else np.full(len(self.centres), np.inf)
        for poly in polygons:
            clear[_points_in_polygon(self.centres, np.asarray(poly, dtype=float))] = 0.0
        self.map_clearance = clear.reshape(self.ny, self.nx)

    def cell_of(self, xy: np.ndarray) -> tuple[int, int]:
        ix, iy = np.rint((np.asarray(xy, dtype=float)[:2] - self.origin) / self.settings.cell_m).astype(int)
        return int(min(max(ix, 0), self.nx - 1)), int(min(max(iy, 0), self.ny - 1))

    def clearance(self, obstacles: np.ndarray | None = None) -> np.ndarray:
        """The clearance grid with the given obstacle points (world frame) added."""
        clear = self.map_clearance
        if obstacles is None or not len(obstacles):
            return clear
        pts = np.asarray(obstacles, dtype=float).reshape(-1, 2)
        # only cells near a point can change: work on the points' bounding box
        reach = self.settings.prefer_m
        lo = self.cell_of(pts.min(axis=0) - reach)
        hi = self.cell_of(pts.max(axis=0) + reach)
        clear = clear.copy()
        sub = self.centres.reshape(self.ny, self.nx, 2)[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1].reshape(-1, 2)
        d = np.full(len(sub), np.inf)
        for k in range(0, len(pts), 64):
            chunk = pts[k:k + 64]
            d = np.minimum(d, np.hypot(sub[:, None, 0] - chunk[None, :, 0], sub[:, None, 1] - chunk[None, :, 1]).min(axis=1))
        d = np.maximum(d - self.settings.obstacle_radius_m, 0.0)
        block = clear[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1]
        clear[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1] = np.minimum(block, d.reshape(block.shape))
        return clear

    def plan(self, start: tuple[float, float] | np.ndarray, goal: tuple[float, float] | np.ndarray,
             obstacles: np.ndarray | None = None) -> Route | None:
        """A route from start to goal, or None when the goal is inside an obstacle or walled off."""
        s = self.settings
        clear = self.clearance(obstacles)
        start_xy = np.asarray(start, dtype=float)[:2]
        goal_xy = np.asarray(goal, dtype=float)[:2]
        if not (np.all(np.isfinite(start_xy)) and np.all(np.isfinite(goal_xy))):
            return None
        sx, sy = self.cell_of(start_xy)
        gx, gy = self.cell_of(goal_xy)
        if clear[gy, gx] <= s.cell_m * math.sqrt(0.5):
            return None
        # the cost factor of entering each cell
        factor = 1.0 + s.weight * np.clip((s.prefer_m - clear) / s.prefer_m, 0.0, 1.0)
        factor = np.where(clear < s.hard_m, s.blocked_cost, factor)
        # A wall (zero thickness) between two neighbouring cell centres passes within half
        # a diagonal of one of them: such cells are never entered.
        factor = np.where(clear <= s.cell_m * math.sqrt(0.5), np.inf, factor)
        fac = factor.ravel().tolist()
        nx, ny = self.nx, self.ny
        start_i, goal_i = sy * nx + sx, gy * nx + gx
        cost = {start_i: 0.0}
        parent = {start_i: start_i}
        closed = bytearray(nx * ny)
        heap = [(0.0, 0.0, start_i)]
        found = False
        expanded = 0
        while heap:
            _, g, node = heapq.heappop(heap)
            if closed[node]:
                continue
            if node == goal_i:
                found = True
                break
            closed[node] = 1
            expanded += 1
            if expanded > s.max_expansions:
                return None  # the cycle has a deadline: the seeker heads for the goal itself
            y, x = divmod(node, nx)
            for dx, dy, step in _MOVES:
                x2, y2 = x + dx, y + dy
                if not (0 <= x2 < nx and 0 <= y2 < ny):
                    continue
                nxt = y2 * nx + x2
                f = fac[nxt]
                if closed[nxt] or f == math.inf:
                    continue
                g2 = g + step * f
                if g2 < cost.get(nxt, math.inf):
                    cost[nxt] = g2
                    parent[nxt] = node
                    heapq.heappush(heap, (g2 + math.hypot(x2 - gx, y2 - gy), g2, nxt))
        if not found:
            return None
        cells = [goal_i]
        while cells[-1] != start_i:
            cells.append(parent[cells[-1]])
        cells.reverse()
        ij = np.array([divmod(c, nx) for c in cells])  # (iy, ix)
        pts = self.origin + s.cell_m * ij[:, ::-1].astype(float)
        pts[0], pts[-1] = start_xy, goal_xy
        return Route(self._pull_string(pts, ij, clear))

    def _pull_string(self, pts: np.ndarray, ij: np.ndarray, clear: np.ndarray) -> np.ndarray:
        """Keep a point only where a straight line from the last kept one would lose clearance."""
        need = np.minimum(clear[ij[:, 0], ij[:, 1]], self.settings.prefer_m)
        kept = [0]
        i = 0
        step = self.settings.cell_m / 2.0
        while i < len(pts) - 1:
            best = i + 1
            for j in range(i + 2, len(pts)):
                n = max(int(math.ceil(np.hypot(*(pts[j] - pts[i])) / step)), 1)
                line = pts[i] + np.linspace(0.0, 1.0, n + 1)[:, None] * (pts[j] - pts[i])
                cx, cy = np.rint((line - self.origin) / self.settings.cell_m).astype(int).T
                cx = np.clip(cx, 0, self.nx - 1)
                cy = np.clip(cy, 0, self.ny - 1)
                if not np.all(clear[cy, cx] >= need[i:j + 1].min() - 1e-9):
                    break
                best = j
            kept.append(best)
            i = best
        return pts[kept]


class RouteFollower:
    """The daemon's use of the planner: keeps a route to the goal, plans again every
    `replan_every` cycles (with the remembered echoes as obstacles) or when the chair
    is off it, and says where the seeker should steer."""

    def __init__(self, planner: RoutePlanner) -> None:
        self.planner = planner
        self.settings = planner.settings
        self.route: Route | None = None
        self.goal: tuple[float, float] | None = None
        self._age = 0

    def reset(self) -> None:
        """Forget the route (a new goal, a new pose)."""
        self.route = None
        self.goal = None
        self._age = 0

    def steer(self, pose: tuple[float, float, float], goal: tuple[float, float],
              obstacles: np.ndarray | None = None) -> tuple[float, float] | None:
        """(distance along the route to the goal, bearing of the steering point relative to the
        heading), or None when there is no route (the seeker then heads for the goal itself)."""
        s = self.settings
        x, y, theta = pose
        if self.goal != goal:
            self.reset()
            self.goal = goal
        off = math.inf
        if self.route is not None:
            _, _, off = self.route.carrot((x, y), s.lookahead_m)
        if self.route is None or self._age >= s.replan_every or off > 2.0 * s.cell_m + s.lookahead_m / 2.0:
            route = self.planner.plan((x, y), goal, obstacles)
            if route is None and obstacles is not None and len(obstacles):
                route = self.planner.plan((x, y), goal)  # walled in by echoes: the map's route
            self.route = route
            self._age = 0
        self._age += 1
        if self.route is None:
            return None
        carrot, remaining, _ = self.route.carrot((x, y), s.lookahead_m)
        phi = math.atan2(carrot[1] - y, carrot[0] - x) - theta
        return remaining, math.atan2(math.sin(phi), math.cos(phi))
