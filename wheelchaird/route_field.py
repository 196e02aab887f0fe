"""A goal-rooted cost-to-go field over the route's grid, searched by scipy's compiled Dijkstra.

The grid is 8-connected; a step into a cell costs its length (in cells)
times that cell's cost factor (`inf`: never entered). The field is the
cheapest cost from every cell to the goal, with each cell's next cell
towards the goal, so a route from anywhere is read off by following the
next cells: no search per plan. It is computed once per goal and per cost
grid (`CostFields.field` keeps the last few, named by the caller's key), by `scipy.sparse.csgraph.dijkstra`
from the goal over the reversed graph (an edge v -> u carries the cost of the
step u -> v, the factor of v). The graph's structure is built once per grid;
a new cost grid only rewrites the edge weights. A goal walled off from the
start costs less than a reachable one: the search ends when the goal's
region is exhausted. Pure computation, no I/O.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["CostFields", "Field"]

# Neighbour offsets (dx, dy) in the order of their flat index offset dy*nx + dx (CSR rows sorted).
_OFFSETS = [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)]


@dataclass(frozen=True)
class Field:
    """Cost to the goal of every flat cell index (`inf`: no way there) and the next cell on the way."""

    goal: int
    cost: np.ndarray
    next_cell: np.ndarray

    def reachable(self, cell: int) -> bool:
        return bool(np.isfinite(self.cost[cell]))

    def path(self, cell: int) -> list[int] | None:
        """Flat cell indices from `cell` to the goal, or None when the goal cannot be reached."""
        if not self.reachable(cell):
            return None
        out = [int(cell)]
        nxt = self.next_cell
        limit = len(nxt)
        while out[-1] != self.goal and len(out) <= limit:
            out.append(int(nxt[out[-1]]))
        return out


class CostFields:
    """The reversed grid graph of an (ny, nx) grid; `field(factor, goal)` with a small cache."""

    def __init__(self, nx: int, ny: int, keep: int = 4) -> None:
        self.nx, self.ny = nx, ny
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
        self._indices = np.column_stack(cols)[valid_m].astype(np.int32)
        self._steps = np.broadcast_to(np.array(steps), (n, 8))[valid_m]
        counts = valid_m.sum(axis=1)
        self._indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self._rows = np.repeat(np.arange(n), counts)  # row v of an entry: its weight is v's factor
        self._keep = keep
        self._cache: OrderedDict[tuple[int, tuple], Field] = OrderedDict()
        self.searches = 0  # how many Dijkstra runs (for tests and benchmarks)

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

    def search(self, factor: np.ndarray, goal: int, limit: float = np.inf, within: np.ndarray | None = None) -> Field:
        """One Dijkstra from the goal over the cost factors (ny, nx), to cost `limit` at most
        (cells beyond it read `inf`); `within` (flat bool): search only those cells (the graph
        is cut down to them first, so a small region costs little)."""
        flat = np.ascontiguousarray(factor, dtype=float).ravel()
        self.searches += 1
        if within is None or not within[int(goal)]:
            weights = self._steps * flat[self._rows]
            graph = csr_matrix((weights, self._indices, self._indptr), shape=(len(flat), len(flat)))
            cost, pred = dijkstra(graph, directed=True, indices=int(goal), return_predecessors=True, limit=limit)
            return Field(int(goal), cost, pred)
        cells = np.flatnonzero(within)
        local = np.full(len(flat), -1, dtype=np.int64)
        local[cells] = np.arange(len(cells))
        counts = self._indptr[cells + 1] - self._indptr[cells]
        offsets = np.repeat(self._indptr[cells] - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
        entries = offsets + np.arange(int(counts.sum()))
        cols = local[self._indices[entries]]
        keep = cols >= 0
        entries, cols = entries[keep], cols[keep]
        row_of = np.repeat(np.arange(len(cells)), counts)[keep]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(row_of, minlength=len(cells)))])
        weights = self._steps[entries] * flat[self._rows[entries]]
        graph = csr_matrix((weights, cols.astype(np.int32), indptr.astype(np.int32)), shape=(len(cells), len(cells)))
        sub_cost, sub_pred = dijkstra(graph, directed=True, indices=int(local[int(goal)]), return_predecessors=True,
                                      limit=limit)
        cost = np.full(len(flat), np.inf)
        cost[cells] = sub_cost
        pred = np.full(len(flat), -9999, dtype=np.int64)
        pred[cells] = np.where(sub_pred >= 0, cells[np.maximum(sub_pred, 0)], -9999)
        return Field(int(goal), cost, pred)
