"""The map precomputed once for the particle filter: the range a sonar cone would hear from each grid cell and bearing.

`RayTable.build` casts, from the centre of every grid cell, a fan of rays
(every `RAY_STEP_RAD`) and keeps each ray's first surface and whether that
surface would echo at the ray's incidence (the specular cut-off); walls hide
what lies behind them because only the first hit counts. Corners and free
wall ends (the "edge points") echo from any direction when nothing lies
between them and the cell. For each of `BINS` bearings the cone of the
filter's configured half-angle then hears the nearest of those echoes: the
nearest echoing ray inside it, or the nearest visible edge point inside it.
An update of the filter is then a table lookup per particle and sensor.

The table depends on the map's surfaces, the beam's half-angle and specular
cut-off, the cell size and the range cap; `key()` hashes all of them, and
`load_or_build` keeps built tables as `.npz` files under a cache directory,
and the last few it returned in memory: every filter of one process on the
same map and beam (an evaluation's runs, a test session) shares one table,
whose arrays are read-only.
Ranges are stored as uint16 millimetres; `NO_ECHO` marks "nothing within the
cap". Everything is numpy over all cells at once; nothing loops in Python
over cells.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import tempfile
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import structlog

log = structlog.get_logger(__name__)

# Bearings the table is kept for (every 5 degrees) and the ray fan behind them (every 2.5 degrees).
BINS = 72
RAY_STEP_RAD = 2.0 * math.pi / (2 * BINS)
BIN_STEP_RAD = 2.0 * math.pi / BINS
NO_ECHO = np.uint16(65535)
# Two map segments meeting at less than this angle are one straight wall: no corner echo there.
_COLLINEAR_RAD = math.radians(5.0)
_SAME_POINT_M = 1e-6
_FORMAT = 2  # bump when the table's meaning changes: old cache files are then rebuilt
# The tables load_or_build last returned, by key, the oldest first (a table of a 20 m hall is some 30 MB).
_RECENT: OrderedDict[str, RayTable] = OrderedDict()
_RECENT_KEPT = 4


@dataclass(frozen=True)
class BeamGeometry:
    """What the filter assumes about its sonars (its own configuration, not the emulator's truth)."""

    half_angle_rad: float
    specular_rad: float
    max_range_m: float
    cell_m: float = 0.05


def edge_points(segments: np.ndarray) -> np.ndarray:
    """Corners and free wall ends of a set of segments (N, 4): every end that is not a collinear junction."""
    points: list[tuple[float, float]] = []
    for i in range(len(segments)):
        d_i = segments[i, 2:] - segments[i, :2]
        for end in (0, 1):
            p = segments[i, 2 * end : 2 * end + 2]
            joined = corner = False
            for j in range(len(segments)):
                if j == i:
                    continue
                for other in (0, 1):
                    if math.dist(p, segments[j, 2 * other : 2 * other + 2]) < _SAME_POINT_M:
                        d_j = segments[j, 2:] - segments[j, :2]
                        cross = abs(d_i[0] * d_j[1] - d_i[1] * d_j[0])
                        sine = min(1.0, cross / (np.linalg.norm(d_i) * np.linalg.norm(d_j)))
                        joined = True
                        corner |= math.asin(sine) >= _COLLINEAR_RAD
            if (corner or not joined) and not any(math.dist(p, q) < _SAME_POINT_M for q in points):
                points.append((float(p[0]), float(p[1])))
    return np.asarray(points, dtype=float).reshape(-1, 2)


def _inside_polygon(px: np.ndarray, py: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Even-odd test of many points against one polygon (K, 2)."""
    inside = np.zeros(px.shape, dtype=bool)
    n = len(pts)
    for i in range(n):
        x1, y1 = pts[i]
        x2, y2 = pts[(i + 1) % n]
        if y1 == y2:
            continue
        crosses = (y1 > py) != (y2 > py)
        xc = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (px < xc)
    return inside


class RayTable:
    """Per grid cell and bearing bin, the range (mm) the filter's sonar cone hears there; and a free-space mask."""

    def __init__(self, ranges_mm: np.ndarray, free: np.ndarray, x0: float, y0: float, geometry: BeamGeometry) -> None:
        self.x0 = float(x0)
        self.y0 = float(y0)
        self.geometry = geometry
        self.ny, self.nx = free.shape
        # The lookups read a copy of the grid with one border cell all round that hears nothing and is
        # not free: a point off the grid is clipped onto the border, which answers "off the grid"
        # without a mask of its own. `ranges_mm` and `free` are views of the inside.
        self._wide = self.nx + 2
        padded = np.full((self.ny + 2, self._wide, BINS), NO_ECHO, dtype=np.uint16)
        padded[1:-1, 1:-1] = ranges_mm
        free_padded = np.zeros((self.ny + 2, self._wide), dtype=bool)
        free_padded[1:-1, 1:-1] = free
        self.ranges_mm = padded[1:-1, 1:-1]  # (ny, nx, BINS) uint16
        self.free = free_padded[1:-1, 1:-1]  # (ny, nx) bool: inside the map's outline and outside every known polygon
        self._flat = padded.reshape(-1)
        self._free_flat = free_padded.reshape(-1)
        # millimetres -> metres, NO_ECHO -> inf: one gather instead of a conversion and a mask
        self._metres = np.arange(int(NO_ECHO) + 1, dtype=np.float64) * 0.001
        self._metres[NO_ECHO] = np.inf
        for array in (padded, free_padded, self._metres):
            array.flags.writeable = False  # a table is shared (load_or_build): nothing may change it

    # -- lookups (vectorised over particles x sensors) --------------------------------------------
    def expected(self, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Range (m) a cone at (x, y) pointing along `heading` hears; inf for no echo or off the grid."""
        x, y, heading = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (x, y, heading)))
        return self._heard(self._padded_cells(np.stack([x, y])), heading.copy())

    def sweep(self, x: np.ndarray, y: np.ndarray, theta: np.ndarray, mounts: np.ndarray,
              trig: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """For poses (N,) and sensor mounts (S, 3) in the chair's frame: the range each sensor's cone hears
        (S, N: a row a sensor; inf for none) and whether each axle is free (N,), in one pass over the grid.

        Sensor-major, so every operation runs along the particles (a few hundred), not along six sensors;
        x and y side by side in one array (2, S + 1, N), so each step of the cell's arithmetic is one
        operation for both (and the axle's own position, its free-space test, is the last row)."""
        n, s = len(x), len(mounts)
        turning = np.empty((2, 1, n))  # cos, sin of the heading
        turned = np.empty((2, 1, n))  # -sin, cos: the mount's y offset turned into the world
        if trig is None:
            np.cos(theta, out=turning[0, 0])
            np.sin(theta, out=turning[1, 0])
        else:
            turning[0, 0], turning[1, 0] = trig
        np.negative(turning[1, 0], out=turned[0, 0])
        turned[1, 0] = turning[0, 0]
        pos = np.empty((2, s + 1, n))
        at = pos[:, :s]
        # x + mx cos - my sin, y + mx sin + my cos (a - b is a + -b exactly)
        np.multiply(mounts[:, 0:1], turning, out=at)
        at[0] += x
        at[1] += y
        at += np.multiply(mounts[:, 1:2], turned)
        pos[0, s] = x
        pos[1, s] = y
        cells = self._padded_cells(pos)
        free = self._free_flat[cells[s]]
        heading = np.add(theta, mounts[:, 2:3])
        return self._heard(cells[:s], heading), free

    def _padded_cells(self, pos: np.ndarray) -> np.ndarray:
        """Index of each point's cell in the bordered grid, for points (2, ...) x then y (overwritten);
        a point off the grid (or NaN) is on the border."""
        pos[0] -= self.x0
        pos[1] -= self.y0
        np.divide(pos, self.geometry.cell_m, out=pos)
        np.rint(pos, out=pos)
        np.fmax(pos, -1.0, out=pos)  # fmax: NaN becomes the border too
        np.fmin(pos[0], float(self.nx), out=pos[0])
        np.fmin(pos[1], float(self.ny), out=pos[1])
        flat = pos[1]
        flat *= float(self._wide)
        flat += pos[0]
        flat += float(self._wide + 1)
        return flat.astype(np.intp)

    def _heard(self, cells: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Metres heard from bordered-grid cells `cells` (indices, overwritten) along `heading` (overwritten)."""
        np.divide(heading, BIN_STEP_RAD, out=heading)
        np.rint(heading, out=heading)
        bins = heading.astype(np.intp)  # (a NaN heading belongs to a NaN position, which is on the border anyway)
        wraps = bins // BINS  # bins % BINS, by the quicker floor division
        wraps *= BINS
        bins -= wraps
        cells *= BINS
        cells += bins
        return np.take(self._metres, np.take(self._flat, cells))

    def is_free(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point is a place the chair's axle can be (on the map, outside known furniture)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        return self._free_flat[self._padded_cells(np.stack([x, y]))]

    # -- building ---------------------------------------------------------------------------------
    @staticmethod
    def key(segments: np.ndarray, polygons: Sequence[np.ndarray], geometry: BeamGeometry) -> str:
        """A hash of everything the table depends on: the cache file's name."""
        h = hashlib.sha256()
        h.update(f"v{_FORMAT} {BINS} {geometry.half_angle_rad!r} {geometry.specular_rad!r} "
                 f"{geometry.max_range_m!r} {geometry.cell_m!r}".encode())
        h.update(np.ascontiguousarray(segments, dtype=np.float64).tobytes())
        for p in polygons:
            h.update(b"|" + np.ascontiguousarray(p, dtype=np.float64).tobytes())
        return h.hexdigest()[:24]

    @classmethod
    def build(cls, segments: np.ndarray, polygons: Sequence[np.ndarray], geometry: BeamGeometry) -> RayTable:
        """Cast every cell's ray fan against the map (see the module doc)."""
        seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
        cell = geometry.cell_m
        cap = geometry.max_range_m
        xs = np.concatenate([seg[:, 0], seg[:, 2]]) if len(seg) else np.zeros(1)
        ys = np.concatenate([seg[:, 1], seg[:, 3]]) if len(seg) else np.zeros(1)
        x0, y0 = math.floor(xs.min() / cell) * cell - cell, math.floor(ys.min() / cell) * cell - cell
        nx = int(math.ceil((xs.max() - x0) / cell)) + 2
        ny = int(math.ceil((ys.max() - y0) / cell)) + 2
        gx, gy = np.meshgrid(x0 + cell * np.arange(nx), y0 + cell * np.arange(ny))
        px, py = gx.reshape(-1), gy.reshape(-1)
        free = (px >= xs.min()) & (px <= xs.max()) & (py >= ys.min()) & (py <= ys.max())
        for poly in polygons:
            free &= ~_inside_polygon(px, py, np.asarray(poly, dtype=float))
        rays = 2 * BINS
        angles = RAY_STEP_RAD * np.arange(rays)
        first = np.full((px.size, rays), np.inf, dtype=np.float32)
        heard = np.zeros((px.size, rays), dtype=bool)
        cos_spec = math.cos(geometry.specular_rad)
        reach = cap + 0.5  # a segment farther than this from every cell of a subset cannot matter
        for x1, y1, x2, y2 in seg:
            ex, ey = x2 - x1, y2 - y1
            length = math.hypot(ex, ey)
            nxn, nyn = -ey / length, ex / length
            near = np.nonzero((px >= min(x1, x2) - reach) & (px <= max(x1, x2) + reach)
                              & (py >= min(y1, y2) - reach) & (py <= max(y1, y2) + reach))[0]
            apx = (x1 - px[near]).astype(np.float32)
            apy = (y1 - py[near]).astype(np.float32)
            for j, a in enumerate(angles):
                dx, dy = math.cos(a), math.sin(a)
                den = dx * ey - dy * ex
                if abs(den) < 1e-12:
                    continue  # the ray runs along the segment: it never meets its face
                inv = 1.0 / den
                r = (apx * ey - apy * ex) * inv
                u = (apx * dy - apy * dx) * inv
                hit = (r > 0.0) & (u >= 0.0) & (u <= 1.0) & (r < reach)
                idx = near[hit]
                rr = r[hit]
                closer = rr < first[idx, j]
                idx, rr = idx[closer], rr[closer]
                first[idx, j] = rr
                heard[idx, j] = abs(dx * nxn + dy * nyn) >= cos_spec - 1e-12
        echo = np.where(heard, first, np.inf)
        # The cone of bin k holds the rays 2k - m .. 2k + m.
        m = int(round(geometry.half_angle_rad / RAY_STEP_RAD))
        best = echo.copy()
        for off in range(1, m + 1):
            np.minimum(best, np.roll(echo, off, axis=1), out=best)
            np.minimum(best, np.roll(echo, -off, axis=1), out=best)
        table = best[:, ::2]
        del best, echo, heard
        cls._add_edges(table, px, py, seg, geometry)
        table = np.where(table <= cap, np.rint(table * 1000.0), NO_ECHO).astype(np.uint16)
        return cls(table.reshape(ny, nx, BINS), free.reshape(ny, nx), x0, y0, geometry)

    @staticmethod
    def _add_edges(table: np.ndarray, px: np.ndarray, py: np.ndarray, seg: np.ndarray,
                   geometry: BeamGeometry) -> None:
        """Corners and free ends echo at any incidence: the nearest visible one inside each cone."""
        h = geometry.half_angle_rad
        for ex, ey in edge_points(seg):
            vx, vy = ex - px, ey - py
            dist = np.hypot(vx, vy)
            near = np.nonzero((dist <= geometry.max_range_m) & (dist > 1e-6))[0]
            if not near.size:
                continue
            d = dist[near]
            bearing = np.arctan2(vy[near], vx[near])
            # Visible when no segment crosses the open path cell -> point: the first hit of the ray
            # towards it (the fan ray nearest its bearing, or an exact test against every segment).
            hidden = np.zeros(near.size, dtype=bool)
            ax, ay = px[near], py[near]
            for x1, y1, x2, y2 in seg:
                if min(math.dist((ex, ey), (x1, y1)), math.dist((ex, ey), (x2, y2))) < _SAME_POINT_M:
                    continue  # its own segments end there
                sx, sy = x2 - x1, y2 - y1
                qx, qy = ex - ax, ey - ay  # path direction (not normalised)
                den = qx * sy - qy * sx
                ok = np.abs(den) > 1e-12
                den = np.where(ok, den, 1.0)
                t = ((x1 - ax) * sy - (y1 - ay) * sx) / den  # along the path, 0..1
                u = ((x1 - ax) * qy - (y1 - ay) * qx) / den  # along the segment, 0..1
                hidden |= ok & (t > 1e-6) & (t < 1.0 - 1e-6) & (u >= -1e-9) & (u <= 1.0 + 1e-9)
            vis = ~hidden
            if not vis.any():
                continue
            cells = near[vis]
            d, bearing = d[vis].astype(np.float32), bearing[vis]
            centre = np.rint(bearing / BIN_STEP_RAD).astype(np.int64)
            span = int(math.ceil(h / BIN_STEP_RAD)) + 1
            for off in range(-span, span + 1):
                k = centre + off
                diff = np.abs((bearing - k * BIN_STEP_RAD + math.pi) % (2.0 * math.pi) - math.pi)
                inside = diff <= h
                kk = k[inside] % BINS
                cc = cells[inside]
                table[cc, kk] = np.minimum(table[cc, kk], d[inside])

    @classmethod
    def load_or_build(cls, segments: np.ndarray, polygons: Sequence[np.ndarray], geometry: BeamGeometry,
                      cache_dir: Path | None) -> RayTable:
        """The table this process last returned for the same map and beam, else the one in `cache_dir`
        if one was built for them, else built (and kept in both)."""
        key = cls.key(segments, polygons, geometry)
        table = _RECENT.get(key)
        if table is not None:
            _RECENT.move_to_end(key)
            return table
        path = None if cache_dir is None else Path(cache_dir) / f"raytable-{key}.npz"
        if path is not None and path.is_file():
            try:
                table = cls._load(path, geometry)
            except Exception as exc:  # any damage (empty, truncated, wrong arrays): build it again
                log.warning("raytable_cache_unreadable", path=str(path), error=f"{type(exc).__name__}: {exc}")
        if table is None:
            table = cls.build(segments, polygons, geometry)
            if path is not None:
                table.save(path)
        _RECENT[key] = table
        while len(_RECENT) > _RECENT_KEPT:
            _RECENT.popitem(last=False)
        return table

    @staticmethod
    def forget() -> None:
        """Drop the tables kept in memory (the next `load_or_build` reads its cache file or builds)."""
        _RECENT.clear()

    @classmethod
    def _load(cls, path: Path, geometry: BeamGeometry) -> RayTable:
        """A cached table, checked: a file that is not whole raises (the caller builds it again)."""
        with np.load(path) as data:
            ranges_mm, free = data["ranges_mm"], data["free"]
            x0, y0 = float(data["x0"]), float(data["y0"])
        if ranges_mm.dtype != np.uint16 or ranges_mm.ndim != 3 or ranges_mm.shape[2] != BINS:
            raise ValueError(f"ranges_mm is {ranges_mm.dtype} {ranges_mm.shape}, not uint16 (ny, nx, {BINS})")
        if free.dtype != np.bool_ or free.shape != ranges_mm.shape[:2]:
            raise ValueError(f"free is {free.dtype} {free.shape}, not bool {ranges_mm.shape[:2]}")
        if not (math.isfinite(x0) and math.isfinite(y0)):
            raise ValueError(f"origin ({x0}, {y0}) is not finite")
        return cls(ranges_mm, free, x0, y0, geometry)

    def save(self, path: Path) -> None:
        """Write the table atomically (a temporary file, synced, renamed over the name); a failure is only logged."""
        tmp: str | None = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                np.savez(f, ranges_mm=self.ranges_mm, free=self.free, x0=self.x0, y0=self.y0)
                f.flush()
                os.fsync(f.fileno())  # a power cut leaves the old file or the new one, never half of it
            os.replace(tmp, path)
            tmp = None
        except OSError as exc:
            log.warning("raytable_cache_not_written", path=str(path), error=str(exc))
        finally:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
