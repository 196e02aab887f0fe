"""Intermediate target points on the known map: a grid route for the goal seeker (the paper's Sections 4.3 and 8).

The paper's runs are purely reactive: the goal seeker heads for the target
and the avoidance controller takes over near anything. Its own remedy for
blocking and corner situations is to "synchronise the map with the
control" through intermediate target points. This module gives them:

- a grid over the map (`cell_m`, 0.1 m), each cell's clearance (distance to
  the nearest wall or polygon edge, or remembered echo point; 0 inside a
  polygon), built once per map (`route_grid`);
- a step into a cell costs its length times
  `1 + weight * (prefer - clearance) / prefer` while the clearance is under
  `prefer_m` (the route keeps away from things when it can), and a cell
  with less than `hard_m` of clearance (the chair's half-width plus a
  margin: a 0.9 m door's centre has 0.45 m) costs `blocked_cost` times its
  length: passable only when nothing else is (the chair may stand closer
  than that to a wall at the start); a cell within half a cell diagonal of
  a surface is never entered (a zero-thickness wall between two cell
  centres passes that close to one of them);
- the cheapest way is read from a goal-rooted cost-to-go field on the map's
  costs (scipy's compiled Dijkstra, once per goal: `route_field`), so a plan
  from wherever the chair stands is no search; round remembered echoes it is
  an A* with that field as its heuristic in a window round the changes,
  falling back to a bounded whole-grid search (`CostFields.toward`);
- string pulling: from each kept point, the farthest path point reached by
  a straight line whose every cell has at least the clearance of the
  cells the grid path used there, so the polyline does not cut corners;
- doors (`route_doors`): a passage narrow for the chair is entered on its
  axis, from an approach point far enough out to turn there; the route's
  gates are those points;
- the rectangle is checked along the whole route, legs and the corners
  swept by a turn on the spot (`route_fit`): a door-shaped route that does
  not fit gives way to the plain one if that fits.

`Route.carrot(pose)` is what the seeker steers at: the point `lookahead_m`
along the route beyond the point nearest the chair, never beyond a gate the
chair has not turned at yet. Pure computation, no I/O.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import cKDTree

from wheelchaird.governor import Footprint
from wheelchaird.route_doors import Gate, find_doors, shape
from wheelchaird.route_field import CostFields
from wheelchaird.route_field import Field as CostField
from wheelchaird.route_fit import FootprintCheck
from wheelchaird.route_grid import ClearanceGrid, finite_points

__all__ = ["RouteSettings", "Route", "RouteBasis", "RoutePlanner", "RouteFollower"]

# config/chair.toml's rectangle: what a planner built without a chair checks against.
DEFAULT_FOOTPRINT = Footprint(1.1, 0.65, 0.3)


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
    doors: bool = Field(True, description="enter a passage narrow for the chair on its axis")
    door_max_m: float = Field(1.2, gt=0.0, description="a gap at most this wide (and at least the chair's width) is a door, m")
    approach_m: float = Field(2.0, gt=0.0, description="the approach point on a door's axis, this far before it, m")
    exit_m: float = Field(1.0, gt=0.0, description="the route leaves a door's axis this far past it, m")
    align_rad: float = Field(0.1, gt=0.0, description="at a gate, a heading error above this is turned on the spot, rad")
    gate_radius_m: float = Field(0.15, gt=0.0, description="the chair is at a gate within this of its point, m")
    on_axis_m: float = Field(
        0.3, gt=0.0, description="a chair starting this near a door's axis, too near the door to turn, goes on through, m")
    door_lookahead_m: float = Field(
        0.6, gt=0.0, description="on a door's axis the seeker steers at the axis point this far ahead, m")
    door_seek_d_m: float = Field(
        0.6, gt=0.0, description="on a door's axis the seeker is told the goal is at most this far (its middle speed), m")
    no_route_s: float = Field(
        30.0, gt=0.0, description="a route blocked by what the sonars heard is retried this long, then the chair stops, s")
    obstacle_radius_m: float = Field(0.05, ge=0.0, description="a remembered echo point is a disc this big, m")


@dataclass(frozen=True)
class RouteBasis:
    """What a route was planned on: the echo points (snapped, as integer codes), the grid path's
    cells and its cost then, where it started, the map's field to its goal, and the points the
    route's cost, clearance and fit are read near (polyline sampled every half cell, grid path)."""

    codes: np.ndarray
    cells: np.ndarray
    cost: float
    start: tuple[int, int]
    static: CostField
    near: np.ndarray
    fallback: bool = False  # the door-shaped route did not fit, this is the plain one
    _tree: list[cKDTree] = field(default_factory=list, compare=False, repr=False)  # of `near`, when asked

    def touches(self, points: np.ndarray, radius_m: float) -> bool:
        """Whether any of `points` is nearer than `radius_m` to any of `near` (squared distances,
        x then y, against the radius squared: a k-d tree's bounded query, which one answers when
        the pairs are many)."""
        if len(points) * len(self.near) <= 1 << 16:
            dx = points[:, 0:1] - self.near[None, :, 0]
            dy = points[:, 1:2] - self.near[None, :, 1]
            return bool(np.any(dx * dx + dy * dy < radius_m * radius_m))
        if not self._tree:
            self._tree.append(cKDTree(self.near))
        d, _ = self._tree[0].query(points, distance_upper_bound=radius_m)
        return bool(np.any(np.isfinite(d)))


@dataclass
class Route:
    """A polyline from where the chair stood to the goal (world frame)."""

    points: np.ndarray
    gates: list[Gate] = field(default_factory=list)
    misfit_m: float | None = None  # where the rectangle first does not fit (None: everywhere)
    basis_of: Callable[[], RouteBasis] | None = field(default=None, repr=False)  # builds `basis`
    lengths: np.ndarray = field(init=False)
    gate_s: list[float] = field(init=False)

    def __post_init__(self) -> None:
        self.points.setflags(write=False)  # what is worked out from it below stays true
        seg = np.hypot(*np.diff(self.points, axis=0).T) if len(self.points) > 1 else np.zeros(0)
        self.lengths = np.concatenate([[0.0], np.cumsum(seg)])
        # the legs as `_project` reads them, once a route (it is asked several times a cycle)
        self._a = self.points[:-1]
        self._ab = self.points[1:] - self._a
        self._den = np.maximum((self._ab * self._ab).sum(axis=1), 1e-12)
        self._projected: dict[bytes, tuple[float, float]] = {}  # point -> `_project`: the same point, the same answer
        self._lengths = self.lengths.tolist()  # `at` in floats: the same arithmetic, no array per call
        self._xy = self.points.tolist()
        self.gate_s = [self._project(g.point)[0] for g in self.gates]

    @property
    def fits(self) -> bool:
        return self.misfit_m is None

    @property
    def basis(self) -> RouteBasis | None:
        """What the route was planned on (`RoutePlanner.judge`), built at the first asking: most
        routes are re-planned without it."""
        if self.basis_of is not None:
            self._basis = self.basis_of()
            self.basis_of = None
        return getattr(self, "_basis", None)

    @property
    def length_m(self) -> float:
        return float(self.lengths[-1])

    def _project(self, xy: np.ndarray) -> tuple[float, float]:
        """(arc length of the nearest route point, distance to it); the last few points' answers
        are kept (a cycle asks for the chair's point three times, and for each door's middle)."""
        xy = np.asarray(xy, dtype=float)
        key = xy.tobytes()
        hit = self._projected.get(key)
        if hit is not None:
            return hit
        if len(self.points) == 1:
            out = 0.0, float(np.hypot(*(xy - self.points[0])))
        else:
            a, ab, den = self._a, self._ab, self._den
            t = np.minimum(np.maximum(((xy - a) * ab).sum(axis=1) / den, 0.0), 1.0)
            foot = a + t[:, None] * ab
            d = np.hypot(*(xy - foot).T)
            i = int(np.argmin(d))
            out = float(self.lengths[i] + t[i] * math.sqrt(den[i])), float(d[i])
        if len(self._projected) >= 16:
            self._projected.clear()
        self._projected[key] = out
        return out

    def at(self, s_m: float) -> np.ndarray:
        """The route point at arc length s (clamped to the ends)."""
        lengths = self._lengths
        s = min(max(s_m, 0.0), lengths[-1])
        if len(lengths) == 1:
            return self.points[0].copy()
        i = min(max(bisect_right(lengths, s) - 1, 0), len(lengths) - 2)
        span = lengths[i + 1] - lengths[i]
        t = 0.0 if span <= 0 else (s - lengths[i]) / span
        (ax, ay), (bx, by) = self._xy[i], self._xy[i + 1]
        return np.array([ax + t * (bx - ax), ay + t * (by - ay)])

    def carrot(self, xy: tuple[float, float] | np.ndarray, lookahead_m: float,
               stop_at_m: float = math.inf) -> tuple[np.ndarray, float, float]:
        """(the point to steer at, the route length still to go, the chair's distance off the route);
        the point is never beyond arc length `stop_at_m` (a gate not yet turned at)."""
        p = np.asarray(xy, dtype=float)[:2]
        s, off = self._project(p)
        return self.at(min(s + lookahead_m, max(stop_at_m, s))), self.length_m - s, off


class _GridPath(NamedTuple):
    """A grid path (`RoutePlanner._cells`) and what it was found on: the clearance with the echoes,
    the echoes snapped to half a cell (None: none) and their codes (`_snap`), the map's field to the goal."""

    cells: list[int]
    clear: np.ndarray
    obs: np.ndarray | None
    codes: np.ndarray
    static: CostField


class RoutePlanner:
    """The map's grid, static costs, doors and graph, built once; `plan(start, goal, obstacles)` as often as needed."""

    def __init__(self, segments: np.ndarray, polygons: list[np.ndarray], settings: RouteSettings = RouteSettings(),
                 margin_m: float = 1.0, footprint: Footprint = DEFAULT_FOOTPRINT) -> None:
        self.settings = settings
        s = settings
        seg = np.asarray(segments, dtype=float).reshape(-1, 4)
        # clearance beyond prefer_m changes nothing the route does (and a swept disc needs less)
        self.grid = ClearanceGrid.shared(seg, polygons, s.cell_m, max(s.prefer_m, s.hard_m) + s.cell_m, margin_m)
        self.origin, self.nx, self.ny = self.grid.origin, self.grid.nx, self.grid.ny
        self.map_clearance = self.grid.clearance
        self.fields = CostFields(self.nx, self.ny)
        self._static_factor: np.ndarray | None = None
        self.fields.graph(self._map_factor())  # the map's weighted graph, once: a goal's field is one search
        self._snapped: tuple[bytes, np.ndarray, np.ndarray] | None = None  # `_snap`'s last echoes
        self._ways: OrderedDict[tuple[int, bytes, int], list[int] | None] = OrderedDict()
        # string pulling's steps from kept cells: (cells read, their clearance, the step) by (path on, goal)
        self._pulls: OrderedDict[tuple[bytes, bytes], tuple[np.ndarray, bytes, int]] = OrderedDict()
        self.pull_hits = 0  # string-pulling steps answered from `_pulls` (for tests and benchmarks)
        self.footprint = footprint
        self.fit = FootprintCheck(footprint, self.grid, seg)
        self.doors = find_doors(seg, footprint.width, s.door_max_m) if s.doors else []
        # how far before a door a turn on the spot clears it: the front corners' reach, and a cell
        self._turn_room_m = math.hypot(footprint.front_x, footprint.width / 2.0) + s.cell_m
        # a new echo farther than this from a route changes nothing it is (`judge`): what its cost
        # reads (below prefer_m), its string pulling (need <= prefer_m) and its rectangle check
        self.touch_m = max(s.prefer_m, self.fit.reach_m) + s.obstacle_radius_m + s.cell_m

    def cell_of(self, xy: tuple[float, float] | np.ndarray) -> tuple[int, int]:
        return self.grid.cell_of(xy)

    def _snap(self, obstacles: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(the sorted integer codes of the echo points snapped to half a cell, those points; None
        when there are none), read-only; the last echoes' are kept: a cycle's skip rule and its plan
        ask for the same."""
        pts = finite_points(obstacles)
        if pts is None:
            return np.zeros(0, dtype=np.int64), None
        key = pts.tobytes()
        if self._snapped is not None and self._snapped[0] == key:
            return self._snapped[1], self._snapped[2]
        codes = np.unique(_code(np.rint(pts / (self.settings.cell_m / 2.0))))
        obs = self._decode(codes)
        codes.setflags(write=False)
        obs.setflags(write=False)
        self._snapped = (key, codes, obs)
        return codes, obs

    def clearance(self, obstacles: np.ndarray | None = None) -> np.ndarray:
        """The clearance grid (capped) with the given obstacle points (world frame) added."""
        return self.grid.with_obstacles(self._snap(obstacles)[1], self.settings.obstacle_radius_m)

    def _factor(self, clear: np.ndarray) -> np.ndarray:
        """The cost factor of entering each cell."""
        s = self.settings
        factor = 1.0 + s.weight * np.minimum(np.maximum((s.prefer_m - clear) / s.prefer_m, 0.0), 1.0)  # np.clip
        factor = np.where(clear < s.hard_m, s.blocked_cost, factor)
        # A wall (zero thickness) between two neighbouring cell centres passes within half
        # a diagonal of one of them: such cells are never entered.
        return np.where(clear <= s.cell_m * math.sqrt(0.5), np.inf, factor)

    def _factor_near(self, clear: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int, int]]:
        """(`_factor(clear)` of the cells within reach of `obs`, that window (x0, x1, y0, y1)): a grid
        that differs from the map's only within reach of `obs` has the map's factor elsewhere."""
        _, win = self.grid.echo_window(obs, self.settings.obstacle_radius_m)
        x0, x1, y0, y1 = win
        return self._factor(clear[y0:y1, x0:x1]), win

    def _factor_whole(self, near: np.ndarray, win: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(the whole grid's factor with `near` in its window (`_factor_near`), the flat cells where
        it differs from the map's factor)."""
        x0, x1, y0, y1 = win
        factor = self._map_factor().copy()
        factor[y0:y1, x0:x1] = near
        wy, wx = np.nonzero(near != self._map_factor()[y0:y1, x0:x1])
        return factor, (wy + y0) * self.nx + (wx + x0)

    def _map_factor(self) -> np.ndarray:
        """`_factor` of the map's own clearance, computed once (read-only)."""
        if self._static_factor is None:
            self._static_factor = self._factor(self.map_clearance)
            self._static_factor.setflags(write=False)
        return self._static_factor

    def _field(self, goal_i: int) -> CostField:
        """The map's cost-to-go field to flat cell `goal_i` (kept: a goal's field is one search)."""
        return self.fields.field((b"",), goal_i, self._map_factor)

    def _cells(self, start_xy: np.ndarray, goal_xy: np.ndarray, obstacles: np.ndarray | None) -> _GridPath | None:
        """The cheapest grid path from start to goal round the echoes, with what it was found on
        (None: no way, or a non-finite end)."""
        s = self.settings
        if not (np.all(np.isfinite(start_xy)) and np.all(np.isfinite(goal_xy))):
            return None
        codes, obs = self._snap(obstacles)
        clear = self.grid.with_obstacles(obs, s.obstacle_radius_m)
        gx, gy = self.cell_of(goal_xy)
        if clear[gy, gx] <= s.cell_m * math.sqrt(0.5):
            return None
        sx, sy = self.cell_of(start_xy)
        goal_i, start_i = gy * self.nx + gx, sy * self.nx + sx
        static = self._field(goal_i)
        if obs is None or not static.reachable(start_i):
            cells = static.path(start_i)  # echoes only add cost: what the map cannot reach stays so
        else:
            cells = self._path_round(goal_i, start_i, obs, clear, static)
        if cells is None:
            return None
        return _GridPath(cells, clear, obs, codes, static)

    def _path_round(self, goal_i: int, start_i: int, obs: np.ndarray, clear: np.ndarray,
                    static: CostField) -> list[int] | None:
        """The cheapest way from the start round the echoes (None: they block every way).

        Echoes only raise costs, so the map's field `static` is a lower bound of the cost to go:
        when they leave the map's route from the start as dear as it was, it is still the
        cheapest and nothing is searched. Otherwise an A* from the start with `static` as its
        heuristic in a window round the echoes, or one search of the whole grid when that window
        cannot tell (`CostFields.toward`). Exact in every case; the way is kept for these echoes
        and this start cell."""
        key = (goal_i, obs.tobytes(), start_i)
        if key in self._ways:
            self._ways.move_to_end(key)
            return self._ways[key]
        cells = static.path(start_i)
        assert cells is not None
        near, win = self._factor_near(clear, obs)
        path = np.asarray(cells, dtype=int)
        iy, ix = np.divmod(path, self.nx)
        steps = np.hypot(*np.diff(np.column_stack([iy, ix]), axis=0).T)
        # the path's factors with the echoes: the map's, but in their window
        x0, x1, y0, y1 = win
        factors = self._map_factor().ravel()[path[1:]]
        inside = (ix[1:] >= x0) & (ix[1:] < x1) & (iy[1:] >= y0) & (iy[1:] < y1)
        factors[inside] = near[iy[1:][inside] - y0, ix[1:][inside] - x0]
        known = float((steps * factors).sum()) if len(cells) > 1 else 0.0
        c0 = float(static.cost[start_i])
        if known > c0 * (1.0 + 1e-9) + 1e-9:  # else: the map's route is as dear as ever, still the cheapest
            factor, changed = self._factor_whole(near, win)
            cells = self.fields.toward(static, factor, changed, start_i, known)
        self._ways[key] = cells
        while len(self._ways) > 4:
            self._ways.popitem(last=False)
        return cells

    def reachable(self, start: tuple[float, float] | np.ndarray, goal: tuple[float, float] | np.ndarray,
                  obstacles: np.ndarray | None = None) -> bool:
        """Whether any route joins start and goal on the map (and round the given echoes)."""
        return self._cells(np.asarray(start, dtype=float)[:2], np.asarray(goal, dtype=float)[:2], obstacles) is not None

    def plan(self, start: tuple[float, float] | np.ndarray, goal: tuple[float, float] | np.ndarray,
             obstacles: np.ndarray | None = None, entered: frozenset[tuple[float, float]] = frozenset()
             ) -> Route | None:
        """A route from start to goal, or None when the goal is inside an obstacle or walled off;
        `entered`: the doors (`Door.key`) the chair was turned onto already (no gate again)."""
        start_xy = np.asarray(start, dtype=float)[:2]
        goal_xy = np.asarray(goal, dtype=float)[:2]
        found = self._cells(start_xy, goal_xy, obstacles)
        if found is None:
            return None
        cells, clear, obs, codes, static = found
        ij = np.column_stack(np.divmod(np.asarray(cells), self.nx))  # (iy, ix)
        pts = self.origin + self.settings.cell_m * ij[:, ::-1].astype(float)
        pts[0], pts[-1] = start_xy, goal_xy
        plain = self._pull_string(pts, ij, clear)
        route, fallback = self._shaped(plain, clear, obs, entered)
        route.basis_of = lambda: self._basis(route, cells, pts, clear, codes, fallback, static)
        return route

    def _shaped(self, plain: np.ndarray, clear: np.ndarray, obs: np.ndarray | None,
                entered: frozenset[tuple[float, float]]) -> tuple[Route, bool]:
        """The pulled polyline with its doors entered on their axis, if the rectangle fits that way
        (and whether it is the plain polyline because the door-shaped one does not fit)."""
        r = self.settings.obstacle_radius_m
        if self.doors:
            shaped, gates = shape(plain, self.doors, self.settings.approach_m, self.settings.exit_m,
                                  self.settings.on_axis_m, self._turn_room_m, entered)
            if len(shaped) != len(plain) or gates:
                misfit = self.fit.first_misfit(shaped, clear, obs, r)
                if misfit is None:
                    return Route(shaped, gates=gates), False
                plain_misfit = self.fit.first_misfit(plain, clear, obs, r)
                if plain_misfit is None:
                    return Route(plain), True
                return Route(shaped, gates=gates, misfit_m=misfit), False
        return Route(plain, misfit_m=self.fit.first_misfit(plain, clear, obs, r)), False

    def _decode(self, codes: np.ndarray) -> np.ndarray:
        """The points (world, m) of integer codes (`_code` of half-cell multiples)."""
        q = self.settings.cell_m / 2.0
        hi = np.floor_divide(codes + (1 << 31), 1 << 32)
        return np.column_stack([hi, codes - hi * (1 << 32)]).astype(float) * q

    def _basis(self, route: Route, cells: list[int], pts: np.ndarray, clear: np.ndarray,
               codes: np.ndarray, fallback: bool, static: CostField) -> RouteBasis:
        flat = np.asarray(cells, dtype=np.int64)
        iy, ix = np.divmod(flat, self.nx)
        steps = np.hypot(np.diff(ix), np.diff(iy))
        cost = float((steps * self._factor(clear.ravel()[flat[1:]])).sum())
        # the polyline every half cell at most: leg by leg a + (b - a) * i / n for 0 < i <= n
        legs = route.points
        d = legs[1:] - legs[:-1]
        n = np.array([max(int(math.ceil(v / (self.settings.cell_m / 2.0))), 1)
                      for v in np.hypot(d[:, 0], d[:, 1]).tolist()], dtype=np.int64)
        leg = np.repeat(np.arange(len(n)), n)
        i = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 1
        along = legs[:-1][leg] + d[leg] * (i / n[leg])[:, None]
        near = np.concatenate([legs[:1], along, pts])
        return RouteBasis(codes, flat, cost, (int(ix[0]), int(iy[0])), static, near, fallback)

    def judge(self, route: Route, obstacles: np.ndarray | None) -> str:
        """Whether `route`, planned on its basis, is still what a plan from its start would choose
        among `obstacles` now: "same" (no echo that came since lowers the clearance, hence raises the
        cost or spoils the fit, of any cell the route's cost, string pulling or rectangle check reads,
        and none that went could open a cheaper way), "fell" (as "same", but an echo that went may
        open a cheaper way: the route is as safe as it was, perhaps no longer the shortest), or
        "changed" (plan again; also when echoes went from round a route the rectangle did not fit,
        or the plain route that replaced a door-shaped one that did not: the fit may change).
        Exact, and conservative: see docs/navigation.md.

        An echo only lowers clearance within `cap_m` + its radius of it, and those readings matter
        only below `prefer_m` (the cost), the string pulling's need (at most `prefer_m`) or the
        rectangle's unsure band (`FootprintCheck.reach_m`); so a new echo farther than
        `touch_m` from every point of the route and of its grid path changes nothing the route is.
        An echo that went raises clearance (lowers costs) only within `cap_m` + radius of it, and a
        way through such a cell c costs at least |start - c| (a step costs at least its length)
        plus the map's cost to go from c; when that is no less than the route's cost for every such
        cell, no way is cheaper."""
        basis = route.basis
        if basis is None:
            return "changed"
        codes, _ = self._snap(obstacles)
        added = np.setdiff1d(codes, basis.codes, assume_unique=True)
        if len(added):
            if basis.touches(self._decode(added), self.touch_m):
                return "changed"
        gone = np.setdiff1d(basis.codes, codes, assume_unique=True)
        if not len(gone):
            return "same"
        if not route.fits or basis.fallback:
            return "changed"  # what went may let the rectangle fit where it did not: another route
        pts = self._decode(gone)
        reach, (x0, x1, y0, y1) = self.grid.echo_window(pts, self.settings.obstacle_radius_m)
        if x0 >= x1 or y0 >= y1:
            return "same"
        ry, rx = np.nonzero(self.grid.nearest_sq(pts, reach, (x0, x1, y0, y1)) < reach * reach)  # within reach
        rx, ry = rx + x0, ry + y0
        sx, sy = basis.start
        bound = np.hypot(rx - sx, ry - sy) + basis.static.cost[ry * self.nx + rx]
        if len(bound) and float(bound.min()) < basis.cost * (1.0 - 1e-9) - 1e-9:
            return "fell"
        return "same"

    def _lines_clear(self, p0: np.ndarray, ends: np.ndarray, need: np.ndarray, clear: np.ndarray,
                     read: list[np.ndarray] | None = None) -> np.ndarray:
        """For each end, whether every cell of the straight line from p0 has at least its need
        (the flat cells read are appended to `read`, if given). The line is sampled every half
        cell: p0 + t (end - p0) at t = k / (n - 1), each sample in its nearest cell."""
        step = self.settings.cell_m / 2.0
        span = ends - p0
        lengths = np.hypot(*span.T)
        n = np.maximum(np.ceil(lengths / step).astype(int), 1) + 1
        line = np.repeat(np.arange(len(ends)), n)
        first = np.concatenate([[0], np.cumsum(n)[:-1]])
        t = (np.arange(int(n.sum())) - first[line]) / (n - 1)[line]
        # x and y apart: the arithmetic of p0 + t (end - p0) as an (n, 2) array, faster
        cx = np.rint((p0[0] + t * span[line, 0] - self.origin[0]) / self.settings.cell_m).astype(int)
        cy = np.rint((p0[1] + t * span[line, 1] - self.origin[1]) / self.settings.cell_m).astype(int)
        np.minimum(np.maximum(cx, 0, out=cx), self.nx - 1, out=cx)
        np.minimum(np.maximum(cy, 0, out=cy), self.ny - 1, out=cy)
        cells = cy * self.nx + cx
        if read is not None:
            read.append(cells)
        ok = clear.ravel()[cells] >= (need - 1e-9)[line]
        return np.logical_and.reduceat(ok, first)

    def _first_blocked(self, p0: np.ndarray, pts: np.ndarray, js: np.ndarray, need: np.ndarray,
                       clear: np.ndarray, read: list[np.ndarray]) -> int:
        """The index in `js` of the first path point whose line from p0 does not hold (`_lines_clear`
        with need[j]), len(js) when all do: lines tried in batches of 4, 8, 16, ... in order, so
        the long lines past a short one that fails are not sampled."""
        done, size = 0, 4
        while done < len(js):
            batch = js[done:done + size]
            ok = self._lines_clear(p0, pts[batch], need[batch], clear, read)
            if not ok.all():
                return done + int(np.argmin(ok))
            done += len(batch)
            size *= 2
        return len(js)

    def _pull_string(self, pts: np.ndarray, ij: np.ndarray, clear: np.ndarray) -> np.ndarray:
        """Keep a point only where a straight line from the last kept one would lose clearance.

        A step from a kept cell (not the start) reads only the path from there on, the goal and
        the clearance of the cells its lines and that path cross; when all of those are what they
        were in an earlier plan's step, its answer is that step's (`_pulls`): consecutive re-plans
        share the route's far part, and the echoes heard near the chair leave its cells alone."""
        need = np.minimum(clear[ij[:, 0], ij[:, 1]], self.settings.prefer_m)
        flat_clear = clear.ravel()
        path = ij[:, 0] * self.nx + ij[:, 1]
        kept = [0]
        i = 0
        last = len(pts) - 1
        while i < last:
            key = None
            if i > 0:
                key = (path[i:].tobytes(), pts[-1].tobytes())
                hit = self._pulls.get(key)
                if hit is not None and flat_clear[hit[0]].tobytes() == hit[1]:
                    self._pulls.move_to_end(key)
                    self.pull_hits += 1
                    i += hit[2]
                    kept.append(i)
                    continue
            read: list[np.ndarray] = [path[i:]]
            # need[i..j].min() for each j (indexed by j)
            floor = np.concatenate([np.zeros(i), np.minimum.accumulate(need[i:])])
            # coarse: i+2, i+4, i+8, ... and the end; then every point between the last line
            # that held and the first that did not
            coarse = sorted({min(i + (1 << k), last) for k in range(1, max(last - i, 2).bit_length() + 1)})
            coarse = [j for j in coarse if j > i + 1]
            best = i + 1
            if coarse:
                cj = np.asarray(coarse)
                fail = self._first_blocked(pts[i], pts, cj, floor, clear, read)
                lo = int(cj[fail - 1]) if fail > 0 else i + 1
                hi = int(cj[fail]) if fail < len(cj) else None
                best = lo
                if hi is not None and hi - lo > 1:
                    fj = np.arange(lo + 1, hi)
                    held = self._first_blocked(pts[i], pts, fj, floor, clear, read)
                    if held > 0:
                        best = int(fj[held - 1])
            if key is not None:
                cells = np.concatenate(read)
                self._pulls[key] = (cells, flat_clear[cells].tobytes(), best - i)
                self._pulls.move_to_end(key)  # a refreshed entry is the newest
                while len(self._pulls) > 64:
                    self._pulls.popitem(last=False)
            kept.append(best)
            i = best
        return pts[kept]

class RouteFollower:
    """The daemon's use of the planner: keeps a route to the goal, plans again every
    `replan_every` cycles (with the remembered echoes as obstacles) or when the chair
    is off it, and says where the seeker should steer: at a door's gate it first turns
    the chair on the spot onto the door's axis (distance 0 to the seeker: its rule base
    turns on the spot there), then follows the axis through."""

    def __init__(self, planner: RoutePlanner, seek_floor_m: float = 0.3) -> None:
        self.planner = planner
        # the least distance handed to the seeker on the way to a gate: above its goal
        # tolerance, or it would call the gate the goal and stop short of it
        self.seek_floor_m = seek_floor_m
        self.settings = planner.settings
        self.route: Route | None = None
        self.goal: tuple[float, float] | None = None
        self._age = 0
        self._turned: set[tuple[float, float]] = set()  # doors whose axis the chair was turned onto
        self.aligning = False  # the last steer asked for a turn on the spot at a gate
        self.blocked_since: float | None = None  # when plans round the heard echoes began to fail
        self.blocked_why = ""
        self._planned_age = 0  # cycles since the route was planned (a skipped re-plan does not reset it)
        self._planned_entered: frozenset[tuple[float, float]] = frozenset()
        self._planned_clean = False  # planned round the echoes, and the rectangle fits it
        self.kept = 0  # re-plans skipped (for tests and benchmarks)

    def reset(self) -> None:
        """Forget the route (a new goal, a new pose)."""
        self.route = None
        self.goal = None
        self._age = 0
        self._turned = set()
        self.aligning = False
        self.blocked_since = None
        self.blocked_why = ""

    def replan(self) -> None:
        """Plan afresh at the next steer (after an escape moved the chair), keeping the doors
        already turned at and the no-route clock: an escape is not a way round."""
        self.route = None
        self._age = 0

    def _still_best(self, obstacles: np.ndarray | None, xy: tuple[float, float]) -> bool:
        """Whether the re-plan now due may be skipped (`RoutePlanner.judge`): the route was planned
        round the echoes (not the map's route for a chair walled in, not one the rectangle does not
        fit), with the doors turned at since; the echoes heard since change nothing it is ("same"),
        or they only removed echoes ("fell": the route keeps its clearance and fit, the governor
        checks every command, only a shorter way may have opened), then for at most
        `replan_every` cycles more. And only where a plan from where the chair is now would follow
        the kept route: the chair on it (within two cells), more than twice `lookahead_m` of it
        still to go, and no door within `approach_m` + `exit_m` (a route is shaped at a door by
        where it starts, and one planned past a door no longer follows its axis)."""
        s = self.settings
        route = self.route
        if route is None or not self._planned_clean or self._planned_entered != frozenset(self._turned):
            return False
        _, remaining, off = route.carrot(xy, s.lookahead_m)
        here = np.asarray(xy, dtype=float)
        if off > 2.0 * s.cell_m or remaining < 2.0 * s.lookahead_m or any(
                float(np.hypot(*(d.middle - here))) < s.approach_m + s.exit_m for d in self.planner.doors):
            return False
        verdict = self.planner.judge(route, obstacles)
        return verdict == "same" or (verdict == "fell" and self._planned_age < 2 * s.replan_every)

    def no_route(self, t_s: float) -> str | None:
        """The reason to stop when the route has been blocked for `no_route_s` (else None)."""
        if self.blocked_since is None or t_s - self.blocked_since < self.settings.no_route_s:
            return None
        return f"no route: {self.blocked_why} for {t_s - self.blocked_since:.0f} s"

    def steer(self, pose: tuple[float, float, float], goal: tuple[float, float],
              obstacles: np.ndarray | None = None, t_s: float = 0.0) -> tuple[float, float] | None:
        """(distance for the seeker, bearing of the steering point relative to the heading), or
        None when there is no route (the seeker then heads for the goal itself). The distance is
        the route length still to go, the distance to a gate ahead, or 0 to turn on the spot.
        A plan that finds no way round the heard echoes (or none on the map) starts the
        `no_route` clock at `t_s`; the first plan that finds one stops it."""
        s = self.settings
        x, y, theta = pose
        if self.goal != goal:
            self.reset()
            self.goal = goal
        off = math.inf
        if self.route is not None:
            _, off = self.route._project(np.array([x, y]))  # the chair's distance off the route
        due = self.route is None or self._age >= s.replan_every or off > 2.0 * s.cell_m + s.lookahead_m / 2.0
        if due and self._still_best(obstacles, (x, y)):
            self._age = 0  # the route is what a plan would choose (or as safe, for a while): kept
            self.kept += 1
            due = False
        if due:
            entered = frozenset(self._turned)
            route = self.planner.plan((x, y), goal, obstacles, entered)
            why = ""
            if route is None:
                heard = obstacles is not None and len(obstacles) > 0
                why = "what the sonars heard blocks every way to the goal" if heard else "the map has no way to the goal"
                if heard:
                    route = self.planner.plan((x, y), goal, None, entered)  # walled in by echoes: the map's route
            if route is None or why:
                if self.blocked_since is None:
                    self.blocked_since = t_s
                self.blocked_why = why
            else:
                self.blocked_since = None
            self.route = route
            self._age = 0
            self._planned_age = 0
            self._planned_entered = entered
            self._planned_clean = route is not None and not why and route.fits
        self._age += 1
        self._planned_age += 1
        self.aligning = False
        if self.route is None:
            return None
        route = self.route
        here = np.array([x, y])
        along, _ = route._project(here)
        pending = next(((g, gs) for g, gs in zip(route.gates, route.gate_s)
                        if g.door.key not in self._turned and gs >= along - s.gate_radius_m), None)
        stop_at = math.inf
        to_gate = math.inf
        if pending is not None:
            gate, gate_s = pending
            to_gate = float(np.hypot(*(gate.point - here)))
            if to_gate <= s.gate_radius_m:
                carrot, _, _ = route.carrot(here, s.lookahead_m)
                phi = _bearing(carrot, x, y, theta)
                if abs(phi) > s.align_rad:
                    self.aligning = True
                    return 0.0, phi  # on the spot onto the axis (the governor checks the turn)
                self._turned.add(gate.door.key)
                to_gate = math.inf
            else:
                stop_at = gate_s
        carrot, remaining, _ = route.carrot(here, s.lookahead_m, stop_at)
        seek_d = min(remaining, max(to_gate, self.seek_floor_m))
        if pending is None or to_gate == math.inf:
            on_axis = self._door_carrot(route, here)
            if on_axis is not None:
                # on the axis at the seeker's middle speed: more periods to straighten in
                carrot = on_axis
                seek_d = min(seek_d, s.door_seek_d_m)
        return seek_d, _bearing(carrot, x, y, theta)

    def _door_carrot(self, route: Route, here: np.ndarray) -> np.ndarray | None:
        """Between a door's approach point and its far side, the point on the door's axis
        `door_lookahead_m` ahead of the chair (a short pursuit of the axis line itself, so a chair
        that came to the gate off the axis is brought onto it before the jambs); None elsewhere."""
        s = self.settings
        for door in self.planner.doors:
            mid = door.middle
            s_mid, off = route._project(mid)
            if off > 0.05:
                continue  # the route does not go through this door
            rel = here - mid
            n = door.normal
            travel = n if float((route.at(s_mid + 0.1) - route.at(s_mid - 0.1)) @ n) > 0.0 else -n  # the route's way
            a = float(rel @ travel)  # negative before the door
            lateral = abs(float(rel @ np.array([-n[1], n[0]])))
            if -(s.approach_m + s.gate_radius_m) <= a <= 0.6 * s.exit_m and lateral <= s.approach_m / 2.0:
                return mid + travel * (a + s.door_lookahead_m)
        return None


def _code(steps: np.ndarray) -> np.ndarray:
    """Integer codes of rows (x, y) of whole numbers below 2**31 in size, ordered as the rows are
    lexicographically (x, then y): one number a point, so a set of points sorts and compares fast."""
    q = steps.astype(np.int64)
    return q[:, 0] * (1 << 32) + q[:, 1]


def _bearing(point: np.ndarray, x: float, y: float, theta: float) -> float:
    phi = math.atan2(point[1] - y, point[0] - x) - theta
    return math.atan2(math.sin(phi), math.cos(phi))
