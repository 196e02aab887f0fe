"""The route's grid over a map: each cell's clearance to the map (built once) and to remembered echoes.

A cell's clearance is the exact distance from its centre to the nearest wall
or polygon edge (0 inside a polygon), capped at `cap_m`: nothing the route
does depends on clearance beyond its `prefer_m` (the cost is flat there and
string pulling asks for at most `prefer_m`), so each surface is measured only
on the cells within `cap_m` of it, which is what makes the grid quick to
build (about 20 ms for the Fig. 12 hall instead of 0.3-0.7 s for every
cell against every surface). Echo points (world frame) lower the clearance of
the cells near them (`with_obstacles`). Pure computation, no I/O.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["ClearanceGrid", "finite_points", "points_in_polygon", "segment_distance"]


def finite_points(points: np.ndarray | None) -> np.ndarray | None:
    """The finite rows (x, y) of a point array, or None when there are none."""
    if points is None or not len(points):
        return None
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    return pts if len(pts) else None


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test of each point (rows x, y) against a polygon (rows of vertices)."""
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


def segment_distance(points: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """Distance of each point (rows x, y) to one segment (x1, y1, x2, y2)."""
    a = segment[0:2]
    ab = segment[2:4] - a
    ap = points - a
    den = max(float(ab @ ab), 1e-12)
    t = np.clip(ap @ ab / den, 0.0, 1.0)
    return np.hypot(ap[:, 0] - t * ab[0], ap[:, 1] - t * ab[1])


class ClearanceGrid:
    """Cells of `cell_m` over the map's extent plus `margin_m`; `clearance` (ny, nx) capped at `cap_m`."""

    def __init__(self, segments: np.ndarray, polygons: list[np.ndarray], cell_m: float, cap_m: float,
                 margin_m: float = 1.0) -> None:
        seg = np.asarray(segments, dtype=float).reshape(-1, 4)
        self.cell_m = cell_m
        self.cap_m = cap_m
        if len(seg):
            lo = np.minimum(seg[:, 0:2], seg[:, 2:4]).min(axis=0) - margin_m
            hi = np.maximum(seg[:, 0:2], seg[:, 2:4]).max(axis=0) + margin_m
        else:
            lo, hi = np.array([-10.0, -10.0]), np.array([10.0, 10.0])
        self.origin = lo
        self.nx = int(math.ceil((hi[0] - lo[0]) / cell_m)) + 1
        self.ny = int(math.ceil((hi[1] - lo[1]) / cell_m)) + 1
        self.xs = lo[0] + cell_m * np.arange(self.nx)
        self.ys = lo[1] + cell_m * np.arange(self.ny)
        clear = np.full((self.ny, self.nx), cap_m)
        for row in seg:
            win = self.window(np.minimum(row[0:2], row[2:4]) - cap_m, np.maximum(row[0:2], row[2:4]) + cap_m)
            pts = self._centres(win)
            d = segment_distance(pts, row).reshape(win[3] - win[2], win[1] - win[0])
            block = clear[win[2]:win[3], win[0]:win[1]]
            np.minimum(block, d, out=block)
        for poly in polygons:
            poly = np.asarray(poly, dtype=float)
            win = self.window(poly.min(axis=0), poly.max(axis=0))
            inside = points_in_polygon(self._centres(win), poly).reshape(win[3] - win[2], win[1] - win[0])
            clear[win[2]:win[3], win[0]:win[1]][inside] = 0.0
        self.clearance = clear
        for array in (self.origin, self.xs, self.ys, self.clearance):
            array.setflags(write=False)

    @classmethod
    def shared(cls, segments: np.ndarray, polygons: list[np.ndarray], cell_m: float, cap_m: float,
               margin_m: float = 1.0) -> ClearanceGrid:
        """The grid the last few calls with the same map and settings built (read-only: every planner
        of a process on that map shares it), else a new one."""
        return _shared(np.ascontiguousarray(segments, dtype=float).tobytes(),
                       tuple(np.ascontiguousarray(p, dtype=float).tobytes() for p in polygons),
                       float(cell_m), float(cap_m), float(margin_m))

    def window(self, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int, int]:
        """(x0, x1, y0, y1) cell index bounds (end exclusive) of the cells whose centres lie in [lo, hi]."""
        c = self.cell_m
        x0 = max(int(math.floor((lo[0] - self.origin[0]) / c)), 0)
        y0 = max(int(math.floor((lo[1] - self.origin[1]) / c)), 0)
        x1 = min(int(math.ceil((hi[0] - self.origin[0]) / c)) + 1, self.nx)
        y1 = min(int(math.ceil((hi[1] - self.origin[1]) / c)) + 1, self.ny)
        return x0, max(x1, x0), y0, max(y1, y0)

    def _centres(self, win: tuple[int, int, int, int]) -> np.ndarray:
        gx, gy = np.meshgrid(self.xs[win[0]:win[1]], self.ys[win[2]:win[3]])
        return np.column_stack([gx.ravel(), gy.ravel()])

    def cell_of(self, xy: np.ndarray | tuple[float, float]) -> tuple[int, int]:
        """(ix, iy) of the cell nearest a point, clamped to the grid."""
        ix, iy = np.rint((np.asarray(xy, dtype=float)[:2] - self.origin) / self.cell_m).astype(int)
        return int(min(max(ix, 0), self.nx - 1)), int(min(max(iy, 0), self.ny - 1))

    def echo_window(self, pts: np.ndarray, radius_m: float) -> tuple[float, tuple[int, int, int, int]]:
        """(reach, window (x0, x1, y0, y1)) of the cells echo points (N x 2, finite) can lower: a disc
        of `radius_m` lowers a cell's clearance only within the clearance cap plus that radius. The one
        window `with_obstacles` lowers and the planner reads the echoes' factors and changes in."""
        reach = self.cap_m + radius_m
        return reach, self.window(pts.min(axis=0) - reach, pts.max(axis=0) + reach)

    def with_obstacles(self, obstacles: np.ndarray | None, radius_m: float) -> np.ndarray:
        """The clearance grid with echo points (world frame, discs of `radius_m`) added."""
        pts = finite_points(obstacles)
        if pts is None:
            return self.clearance
        clear = self.clearance.copy()
        reach, (x0, x1, y0, y1) = self.echo_window(pts, radius_m)
        if x0 >= x1 or y0 >= y1:
            return clear
        d2 = self.nearest_sq(pts, reach, (x0, x1, y0, y1))
        within = d2 < reach * reach  # as a k-d tree's query with that distance bound
        block = clear[y0:y1, x0:x1]
        block[within] = np.minimum(block[within], np.maximum(np.sqrt(d2[within]) - radius_m, 0.0))
        return clear

    def nearest_sq(self, pts: np.ndarray, reach: float, win: tuple[int, int, int, int]) -> np.ndarray:
        """The squared distance from each cell centre of the window (x0, x1, y0, y1) to the nearest
        point within `reach` of it (inf, or at least `reach` squared, where there is none).

        Each point stamps the square of cells round it that holds every cell within reach: the
        differences of the cell centres' coordinates and the point's, squared and added (x, then
        y), exactly as a k-d tree's Euclidean query computes them; the least per cell is kept (its
        square root is the least distance). A point whose square misses the window is left out, so
        the work is bounded by the window however far apart the points are."""
        x0, x1, y0, y1 = win
        c = self.cell_m
        k = int(math.ceil(reach / c + 0.5))  # a cell within reach is within k cells of the point's nearest
        side = np.arange(2 * k + 1)
        ix = np.rint((pts[:, 0] - self.origin[0]) / c).astype(np.int64) - k
        iy = np.rint((pts[:, 1] - self.origin[1]) / c).astype(np.int64) - k
        keep = (ix + 2 * k >= x0) & (ix < x1) & (iy + 2 * k >= y0) & (iy < y1)
        pts, ix, iy = pts[keep], ix[keep], iy[keep]
        pad = 2 * k + 1  # the stamps of the kept points lie within the window and this much round it
        wx, wy = x1 - x0 + 2 * pad, y1 - y0 + 2 * pad
        # a centre's coordinate as the grid's own (`xs`, `ys`): origin + cell * index
        dx = (self.origin[0] + c * (ix[:, None] + side)) - pts[:, 0:1]
        dy = (self.origin[1] + c * (iy[:, None] + side)) - pts[:, 1:2]
        d2 = (dx * dx)[:, None, :] + (dy * dy)[:, :, None]
        flat = ((iy - (y0 - pad))[:, None, None] + side[None, :, None]) * wx + (
            (ix - (x0 - pad))[:, None, None] + side[None, None, :])
        near = np.full(wx * wy, np.inf)
        np.minimum.at(near, flat.ravel(), d2.ravel())
        return near.reshape(wy, wx)[pad:pad + y1 - y0, pad:pad + x1 - x0]


@functools.lru_cache(maxsize=4)
def _shared(segments: bytes, polygons: tuple[bytes, ...], cell_m: float, cap_m: float, margin_m: float) -> ClearanceGrid:
    """`ClearanceGrid.shared` of a map given as the bytes of its float arrays (segments N x 4,
    polygons K x 2 each), kept for the last few."""
    return ClearanceGrid(np.frombuffer(segments).reshape(-1, 4),
                         [np.frombuffer(p).reshape(-1, 2) for p in polygons], cell_m, cap_m, margin_m)
