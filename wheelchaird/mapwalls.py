"""The known map as points for the safety checks: walls near a pose, and the echoes the map explains.

The governor checks the footprint's swept region against the map's walls and
polygon edges sampled every `step_m` (world frame, placed at the EKF pose),
because a door jamb beside the chair is a wall end that no beam sees. The
echo memory need not remember an echo the map already explains: its arc
(most of which is empty air) would otherwise fill a 0.9 m door for a chair
0.65 m wide. An echo is explained when the nearest mapped point inside the
beam, seen from the sensor at the estimated pose, lies within `tolerance_m`
of the range read. Nearest point, not the nearest wall's perpendicular: a
jamb, a corner or a wall end echoes from any angle, and the EKF (which uses
only clean perpendicular echoes off long walls) skips exactly those.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from wheelchaird.governor import SonarMount

# Consecutive wall points `MapWalls.near` accepts or skips together, and how far the chair may
# move before the runs it gathered are gathered again (m; about two cycles at full speed).
CHUNK = 16
SPARE_M = 0.5
# Relative slack of `within`'s squared-distance test: far above the rounding of the squares and of
# hypot (a few 1e-16), far below any distance that matters.
SQUARE_SLACK = 1e-9


def sample_walls(segments: np.ndarray, step_m: float) -> np.ndarray:
    """Points every `step_m` along every wall and polygon edge of the map (world frame)."""
    out = []
    for x1, y1, x2, y2 in np.asarray(segments, dtype=float).reshape(-1, 4):
        n = max(1, int(math.ceil(math.hypot(x2 - x1, y2 - y1) / step_m)))
        u = np.linspace(0.0, 1.0, n + 1)
        out.append(np.stack([x1 + u * (x2 - x1), y1 + u * (y2 - y1)], axis=-1))
    return np.concatenate(out) if out else np.zeros((0, 2))


def to_body(pose: Sequence[float], world: np.ndarray) -> np.ndarray:
    """World points in the body frame of `pose` (x forward, y left)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    return _rotated(th, world[:, 0] - x, world[:, 1] - y)


def _rotated(th: float, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """The offsets (dx, dy) from a pose turned into its body frame (heading th)."""
    c, s = math.cos(th), math.sin(th)
    out = np.empty((len(dx), 2))
    out[:, 0] = c * dx + s * dy
    out[:, 1] = -s * dx + c * dy
    return out


def within(dx: np.ndarray, dy: np.ndarray, radius: float) -> np.ndarray:
    """`np.hypot(dx, dy) < radius`, the same booleans, with `hypot` (the C library's, one element at a
    time, some 5 ns each) only for the points whose squared distance lies within a billionth of the
    radius's square: elsewhere the squares tell (their rounding, and hypot's, are a few 1e-16)."""
    if not 1e-100 < radius < 1e100:  # (far from the underflow and overflow of the squares)
        return np.hypot(dx, dy) < radius
    d2 = dx * dx + dy * dy
    r2 = radius * radius
    inside = d2 < r2 * (1.0 - SQUARE_SLACK)
    border = ~inside & (d2 <= r2 * (1.0 + SQUARE_SLACK))  # NaN: neither, as hypot's NaN is not < radius
    if border.any():
        inside[border] = np.hypot(dx[border], dy[border]) < radius
    return inside


class MapWalls:
    """The map's sampled wall points, and the two questions the cycle asks of them.

    `near` looks only at the runs of `CHUNK` consecutive points whose bounding
    circle (centre, radius: computed once per map) comes within the radius (plus
    `SPARE_M`, so the same runs serve the next cycles): the others cannot hold a
    point that near. The points it returns, and their order, are those of
    testing every point.
    """

    def __init__(self, segments: np.ndarray, step_m: float = 0.02) -> None:
        self.points = sample_walls(segments, step_m)
        chunks = len(self.points) // CHUNK + (1 if len(self.points) % CHUNK else 0)
        padded = np.full((chunks * CHUNK, 2), np.nan)  # NaN: never within any radius
        padded[: len(self.points)] = self.points
        self._runs = padded.reshape(chunks, CHUNK, 2)
        lo, hi = np.nanmin(self._runs, axis=1), np.nanmax(self._runs, axis=1)
        self._centres = (lo + hi) / 2.0
        self._radii = np.nanmax(np.hypot(self._runs[:, :, 0] - self._centres[:, None, 0],
                                         self._runs[:, :, 1] - self._centres[:, None, 1]), axis=1)
        self._kept: tuple[float, float, float, np.ndarray] | None = None

    def near(self, pose: Sequence[float], radius_m: float = 2.0) -> np.ndarray:
        """The wall points within `radius_m` of the pose, in its body frame."""
        if not len(self.points):
            return np.zeros((0, 2))
        x, y = float(pose[0]), float(pose[1])
        pts = self._around(x, y, radius_m)
        dx, dy = pts[:, 0] - x, pts[:, 1] - y
        near = within(dx, dy, radius_m)
        return _rotated(float(pose[2]), dx[near], dy[near])

    def _around(self, x: float, y: float, radius_m: float) -> np.ndarray:
        """The runs (in map order) that may hold a point within `radius_m` of (x, y): those within
        radius_m + SPARE_M of where they were last gathered, while (x, y) is within SPARE_M of it
        (less 1 um: a point within radius_m of (x, y) is then within radius_m + SPARE_M of there),
        else gathered anew round (x, y). A run holds a point that near only if its bounding circle
        comes within that distance (+ 1 um for the rounding)."""
        kept = self._kept
        if kept is not None and kept[2] == radius_m and math.hypot(x - kept[0], y - kept[1]) < SPARE_M - 1e-6:
            return kept[3]
        reach = radius_m + SPARE_M
        runs = np.hypot(self._centres[:, 0] - x, self._centres[:, 1] - y) < reach + self._radii + 1e-6
        pts = self._runs[np.flatnonzero(runs)].reshape(-1, 2)
        self._kept = (x, y, radius_m, pts)
        return pts

    def explains(self, body_walls: np.ndarray, sonars: Sequence[SonarMount],
                 ranges_m: Sequence[float | None], tolerance_m: float, widen_rad: float = 0.1) -> list[bool]:
        """For each reading: whether the nearest mapped point inside its beam (`body_walls`,
        the output of `near`) lies within `tolerance_m` of the range read, in the beam as
        mounted or in the beam widened by `widen_rad` (a jamb at the beam's edge falls just
        outside it at an estimated pose a few centimetres off). Nearest, in both: an
        obstacle standing nearer than the map's surface is never explained by it."""
        return self.explains_at(body_walls, sonars, ranges_m, tolerance_m, widen_rad)[0]

    def explains_at(self, body_walls: np.ndarray, sonars: Sequence[SonarMount], ranges_m: Sequence[float | None],
                    tolerance_m: float, widen_rad: float = 0.1) -> tuple[list[bool], np.ndarray]:
        """`explains`, and where each explained echo came from: the point at the range read, on
        the bearing of the mapped point that explains it (body frame, one row per explained echo).

        The map's surface is placed by the estimate, the range by the sonar: with the estimate a
        few centimetres and a few hundredths of a radian off, a jamb 0.1 m ahead reads 0.1 m while
        its mapped point lies 0.2 m out. The governor checks these points beside the mapped
        surface, so an explained echo is never trusted farther away than it was heard (a door
        run collided with the front sonar reading 0.11 m when only the mapped jamb was checked)."""
        pairs = list(zip(sonars, ranges_m))
        out = [False] * len(pairs)
        where: list[tuple[float, float]] = []
        rows = [k for k, (_, r) in enumerate(pairs) if r is not None and math.isfinite(r)] if len(body_walls) else []
        if not rows:
            return out, np.zeros((0, 2))
        mounts = [pairs[k][0] for k in rows]
        # one row per reading: each wall point seen from that sensor (bearing off its axis, distance)
        dx = body_walls[:, 0] - np.array([m.x for m in mounts])[:, None]
        dy = body_walls[:, 1] - np.array([m.y for m in mounts])[:, None]
        off = np.abs(np.remainder(np.arctan2(dy, dx) - np.array([m.theta for m in mounts])[:, None] + math.pi,
                                  math.tau) - math.pi)
        rho = np.hypot(dx, dy)
        # the nearest point inside the beam as mounted, then inside the widened beam: the first of the
        # nearest, as argmin over the points inside would take it
        tries = []
        for half in ([m.half_angle for m in mounts], [m.half_angle + widen_rad for m in mounts]):
            inside = off <= np.array(half)[:, None]
            tries.append((inside.any(axis=1), np.where(inside, rho, np.inf).argmin(axis=1)))
        for row, k in enumerate(rows):
            mount, r = pairs[k]
            for seen, nearest_of in tries:
                if not seen[row]:
                    continue
                nearest = int(nearest_of[row])
                if abs(float(rho[row, nearest]) - r) <= tolerance_m:  # type: ignore[operator]
                    out[k] = True
                    scale = float(r) / max(float(rho[row, nearest]), 1e-9)  # type: ignore[arg-type]
                    where.append((mount.x + scale * float(dx[row, nearest]), mount.y + scale * float(dy[row, nearest])))
                    break
        return out, np.array(where, dtype=float).reshape(-1, 2)
