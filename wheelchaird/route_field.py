"""The map's goal-rooted cost-to-go field over the route's grid, and the way round echoes by A* on it (scipy).

The grid is 8-connected; a step into a cell costs its length (in cells)
times that cell's cost factor (`inf`: never entered). The map's field is the
cheapest cost from every cell to the goal, with each cell's next cell
towards the goal, so a route from anywhere on the map alone is read off by
following the next cells: no search per plan. It is computed once per goal
(`CostFields.field` keeps the last few, named by the caller's key), by
`scipy.sparse.csgraph.dijkstra` from the goal over the reversed graph (an
edge v -> u carries the cost of the step u -> v, the factor of v); the
graph's structure is built once per grid. Echoes only raise costs, so that
field is a consistent heuristic for the way round them: `CostFields.toward`
is A* from the start (scipy's Dijkstra on the reduced costs), in a window
round the changed cells when that can tell, else on the whole grid. A goal
walled off from the start costs less than a reachable one: the search ends
when the goal's region is exhausted. Pure computation, no I/O.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["CostFields", "Field"]

# Neighbour offsets (dx, dy) in the order of their flat index offset dy*nx + dx (CSR rows sorted).
_OFFSETS = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)]


def _span(lo: int, hi: int, n: int, quantum: int = 8) -> tuple[int, int]:
    """[lo, hi) widened to a multiple of `quantum` cells (so window shapes repeat), within [0, n)."""
    size = min(-(-(hi - lo) // quantum) * quantum, n)
    lo = min(max(lo, 0), n - size)
    return lo, lo + size


@dataclass(frozen=True)
class Field:
    """Cost to the goal of every flat cell index (`inf`: no way there) and the next cell on the way."""

    goal: int
    cost: np.ndarray
    next_cell: np.ndarray
    # the last path read off to the goal in full, and where each of its cells is on it: the next
    # cells from a cell are fixed, so a path that reaches one of them goes on as that path does
    _last: dict[str, object] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        # `_last` reads paths on from the last one: valid while the field never changes
        self.cost.setflags(write=False)
        self.next_cell.setflags(write=False)

    def reachable(self, cell: int) -> bool:
        return bool(np.isfinite(self.cost[cell]))

    def path(self, cell: int) -> list[int] | None:
        """Flat cell indices from `cell` to the goal, or None when the goal cannot be reached."""
        if not self.reachable(cell):
            return None
        last: list[int] = self._last.get("path", [])  # type: ignore[assignment]
        at: dict[int, int] = self._last.get("at", {})  # type: ignore[assignment]
        out = [int(cell)]
        nxt = self.next_cell
        limit = len(nxt)
        while out[-1] != self.goal and len(out) <= limit:
            k = at.get(out[-1])
            if k is not None:  # on the last path (one that reached the goal): from here it is its rest
                return out + last[k + 1:]
            out.append(int(nxt[out[-1]]))
        if out[-1] == self.goal:
            self._last["path"] = out
            self._last["at"] = {c: i for i, c in enumerate(out)}
        return list(out)


@lru_cache(maxsize=4)
def _structure(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The grid graph's CSR structure, read-only and shared by every CostFields of that size: (column
    of each entry, its step length in cells, each row's first entry, the row of each entry: its
    weight is that cell's factor)."""
    n = nx * ny
    iy, ix = np.divmod(np.arange(n), nx)
    cols = []
    steps = []
    valid = []
    for dx, dy in _OFFSETS:
        ok = (ix + dx >= 0) & (ix + dx < nx) & (iy + dy >= 0) & (iy + dy < ny)
        valid.append(ok)
        cols.append(np.arange(n) + dy * nx + dx)
        steps.append(math.hypot(dx, dy))
    valid_m = np.column_stack(valid)
    indices = np.column_stack(cols)[valid_m].astype(np.int32)
    step = np.broadcast_to(np.array(steps), (n, 8))[valid_m]
    counts = valid_m.sum(axis=1)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    rows = np.repeat(np.arange(n), counts)
    for array in (indices, step, indptr, rows):
        array.flags.writeable = False
    return indices, step, indptr, rows


class CostFields:
    """The reversed grid graph of an (ny, nx) grid; `field(key, goal, factor_of)` with a small cache."""

    def __init__(self, nx: int, ny: int, keep: int = 4) -> None:
        self.nx, self.ny = nx, ny
        self._indices, self._steps, self._indptr, self._rows = _structure(nx, ny)
        self._keep = keep
        self._cache: OrderedDict[tuple[int, tuple], Field] = OrderedDict()
        self.searches = 0  # how many Dijkstra runs (for tests and benchmarks)
        self._windows: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}
        self._graph: tuple[np.ndarray, csr_matrix] | None = None  # (factor array, its graph)

    def field(self, key: tuple, goal: int, factor_of: Callable[[], np.ndarray]) -> Field:
        """The cost-to-go field to flat cell `goal`; `key` names the cost grid `factor_of()` would
        build (ny, nx), which is built and searched only when that (key, goal) is not cached."""
        hit = self.cached(key, goal)
        if hit is not None:
            return hit
        result = self.search(factor_of(), goal)
        self.keep(key, goal, result)
        return result

    def cached(self, key: tuple, goal: int) -> Field | None:
        hit = self._cache.get((int(goal), key))
        if hit is not None:
            self._cache.move_to_end((int(goal), key))
        return hit

    def keep(self, key: tuple, goal: int, result: Field) -> None:
        self._cache[(int(goal), key)] = result
        while len(self._cache) > self._keep:
            self._cache.popitem(last=False)

    def search(self, factor: np.ndarray, goal: int) -> Field:
        """One Dijkstra from the goal over the cost factors (ny, nx): every cell's cost to go."""
        self.searches += 1
        cost, pred = dijkstra(self.graph(factor), directed=True, indices=int(goal), return_predecessors=True)
        return Field(int(goal), cost, pred)

    def graph(self, factor: np.ndarray) -> csr_matrix:
        """The reversed graph weighted by the cost factors (ny, nx); that of a read-only factor array
        (the map's, searched once per goal) is kept while that array is the one given."""
        if self._graph is not None and self._graph[0] is factor:
            return self._graph[1]
        flat = np.ascontiguousarray(factor, dtype=float).ravel()
        weights = self._steps * flat[self._rows]
        graph = csr_matrix((weights, self._indices, self._indptr), shape=(len(flat), len(flat)))
        if not factor.flags.writeable:
            self._graph = (factor, graph)
        return graph

    def toward(self, static: Field, factor: np.ndarray, changed: np.ndarray, start: int, bound: float = math.inf,
               margin: int = 10) -> list[int] | None:
        """The cheapest way from `start` to the static field's goal on the cost factors `factor`
        (ny, nx), which are nowhere below the factors `static` was computed on and differ from them
        only at the flat cells `changed`.

        First an A* with the map's exact cost to go h = `static.cost` as its heuristic, run as
        scipy's Dijkstra from the start over the reduced costs w(u -> v) - h(u) + h(v) (never
        negative: h is consistent, as no factor is below the map's), in a window round the start
        and the changed cells (`margin` cells beyond them) whose border cells end the search with
        the map's cost to go: any way leaves the window through a border cell b (or ends at the
        goal in it), so it costs at least the window's way to b plus h(b). The cheapest such end
        is the answer when the map's route from it meets no changed cell (then it costs h(b)).
        Else, or when the window would be over a third of the grid, one Dijkstra from the goal over the
        whole grid, to cost `bound` at most (what a known way from the start costs, if any): the map's
        weights with those of the steps into the changed cells rewritten (a goal walled off ends it
        with the goal's own region)."""
        flat = np.ascontiguousarray(factor, dtype=float).ravel()
        changed = np.asarray(changed, dtype=np.int64)
        if len(changed):
            cy, cx = np.divmod(np.append(changed, start), self.nx)
            x0, x1 = _span(int(cx.min()) - margin, int(cx.max()) + margin + 1, self.nx)
            y0, y1 = _span(int(cy.min()) - margin, int(cy.max()) + margin + 1, self.ny)
            if (x1 - x0) * (y1 - y0) <= len(flat) // 3:
                self.searches += 1
                found = self._toward_window(static, flat, changed, start, (x0, x1, y0, y1))
                if found is not False:
                    return found  # type: ignore[return-value]
        return self._toward_grid(static, flat, changed, start, bound)

    def _toward_grid(self, static: Field, flat: np.ndarray, changed: np.ndarray, start: int, bound: float
                     ) -> list[int] | None:
        """`toward` by one Dijkstra from the goal over the whole grid, to cost `bound` at most."""
        self.searches += 1
        same = None
        if self._graph is not None:
            same = flat == self._graph[0].ravel()
            same[changed] = True
        if same is not None and same.all():
            weights = self._graph[1].data.copy()  # the kept graph's: only the changed cells' rows differ
            counts = self._indptr[changed + 1] - self._indptr[changed]
            entries = np.repeat(self._indptr[changed] - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(
                int(counts.sum()))
            weights[entries] = self._steps[entries] * flat[self._rows[entries]]
            graph = csr_matrix((weights, self._indices, self._indptr), shape=(len(flat), len(flat)))
        else:
            graph = self.graph(flat.reshape(self.ny, self.nx))
        limit = bound * (1.0 + 1e-9) + 1e-9 if math.isfinite(bound) else np.inf
        cost, pred = dijkstra(graph, directed=True, indices=int(static.goal), return_predecessors=True, limit=limit)
        return Field(int(static.goal), cost, pred).path(start)

    def _window_graph(self, wx: int, wy: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(rows, columns, step lengths, CSR row pointers, each local cell's flat offset) of the
        8-connected graph of a wx x wy window, rows in order; kept for the last few shapes."""
        hit = self._windows.get((wx, wy))
        if hit is not None:
            return hit
        dxs = np.array([o[0] for o in _OFFSETS])
        dys = np.array([o[1] for o in _OFFSETS])
        # a step is in the window when its x and its y are: (wy, wx, 8) from a column and a row test
        ok_x = (np.arange(wx)[:, None] + dxs >= 0) & (np.arange(wx)[:, None] + dxs < wx)
        ok_y = (np.arange(wy)[:, None] + dys >= 0) & (np.arange(wy)[:, None] + dys < wy)
        ok = (ok_y[:, None, :] & ok_x[None, :, :]).reshape(wx * wy, 8)
        counts = ok.sum(axis=1)
        u = np.repeat(np.arange(wx * wy), counts)
        v = (np.arange(wx * wy, dtype=np.int32)[:, None] + (dys * wx + dxs).astype(np.int32))[ok]
        st = np.broadcast_to(np.hypot(dxs, dys), ok.shape)[ok]
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        offset = (np.arange(wy)[:, None] * self.nx + np.arange(wx)).ravel()
        out = (u, v, np.ascontiguousarray(st), indptr, offset)
        self._windows[(wx, wy)] = out
        while len(self._windows) > 8:
            self._windows.pop(next(iter(self._windows)))
        return out

    def _toward_window(self, static: Field, flat: np.ndarray, changed: np.ndarray, start: int,
                       win: tuple[int, int, int, int]) -> list[int] | None | bool:
        """`toward` inside the window (x0, x1, y0, y1); False when the window cannot tell."""
        x0, x1, y0, y1 = win
        wx, wy = x1 - x0, y1 - y0
        u, v, st, indptr, offset = self._window_graph(wx, wy)
        cells = y0 * self.nx + x0 + offset  # local index -> flat cell
        # the window's border cells (but the grid's edge) and the goal end the search: no steps out
        border = np.zeros((wy, wx), dtype=bool)
        border[:, 0] |= x0 > 0
        border[:, -1] |= x1 < self.nx
        border[0, :] |= y0 > 0
        border[-1, :] |= y1 < self.ny
        gy, gx = divmod(int(static.goal), self.nx)
        if x0 <= gx < x1 and y0 <= gy < y1:
            border[gy - y0, gx - x0] = True
        border = border.ravel()
        hc = static.cost.reshape(self.ny, self.nx)[y0:y1, x0:x1].ravel()
        fc = flat.reshape(self.ny, self.nx)[y0:y1, x0:x1].ravel()
        with np.errstate(invalid="ignore"):
            w = st * fc[v] + hc[v] - hc[u]
        lost = ~np.isfinite(hc)  # a step from or to a cell the map's field cannot reach, or from the border
        w[(lost | border)[u] | lost[v]] = np.inf
        graph = csr_matrix((np.maximum(w, 0.0), v, indptr), shape=(wx * wy, wx * wy))
        sy, sx = divmod(int(start), self.nx)
        s_local = (sy - y0) * wx + (sx - x0)
        dist, pred = dijkstra(graph, directed=True, indices=s_local, return_predecessors=True)
        ends = np.flatnonzero(border & np.isfinite(dist))
        if not len(ends):
            return None  # walled in within the window: no way at all
        best = int(ends[np.argmin(dist[ends])])
        tail = static.path(int(cells[best]))
        if tail is None:
            return False
        dirty = np.zeros(len(flat), dtype=bool)
        dirty[changed] = True
        if dirty[np.asarray(tail[1:], dtype=np.int64)].any():
            return False  # the map's route from that end meets a changed cell: h(b) may be too low
        out = [best]
        while out[-1] != s_local:
            out.append(int(pred[out[-1]]))
        return [int(c) for c in cells[np.asarray(out[::-1])]] + tail[1:]
