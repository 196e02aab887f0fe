"""`MapWalls.near` and `explains_at` as they were before they were made fast (commit 7febfd2), for the tests.

Frozen on purpose: `test_mapwalls_equivalence.py` asserts the present ones give the
same points in the same order and the same verdicts, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from wheelchaird import mapwalls
from wheelchaird.governor import SonarMount
from wheelchaird.mapwalls import to_body


class MapWalls(mapwalls.MapWalls):
    """Every wall point tested; one sensor after the other."""

    def near(self, pose: Sequence[float], radius_m: float = 2.0) -> np.ndarray:
        """The wall points within `radius_m` of the pose, in its body frame."""
        pts = self.points
        if not len(pts):
            return np.zeros((0, 2))
        near = np.hypot(pts[:, 0] - pose[0], pts[:, 1] - pose[1]) < radius_m
        return to_body(pose, pts[near])

    def explains_at(self, body_walls: np.ndarray, sonars: Sequence[SonarMount], ranges_m: Sequence[float | None],
                    tolerance_m: float, widen_rad: float = 0.1) -> tuple[list[bool], np.ndarray]:
        """`explains`, and where each explained echo came from: the point at the range read, on
        the bearing of the mapped point that explains it (body frame, one row per explained echo).

        The map's surface is placed by the estimate, the range by the sonar: with the estimate a
        few centimetres and a few hundredths of a radian off, a jamb 0.1 m ahead reads 0.1 m while
        its mapped point lies 0.2 m out. The governor checks these points beside the mapped
        surface, so an explained echo is never trusted farther away than it was heard (a door
        run collided with the front sonar reading 0.11 m when only the mapped jamb was checked)."""
        out: list[bool] = []
        where: list[tuple[float, float]] = []
        for mount, r in zip(sonars, ranges_m):
            if r is None or not math.isfinite(r) or not len(body_walls):
                out.append(False)
                continue
            dx, dy = body_walls[:, 0] - mount.x, body_walls[:, 1] - mount.y
            off = np.abs(np.remainder(np.arctan2(dy, dx) - mount.theta + math.pi, math.tau) - math.pi)
            rho = np.hypot(dx, dy)
            ok = False
            for half in (mount.half_angle, mount.half_angle + widen_rad):
                inside = np.flatnonzero(off <= half)
                if not len(inside):
                    continue
                nearest = inside[int(np.argmin(rho[inside]))]
                if abs(float(rho[nearest]) - r) <= tolerance_m:
                    ok = True
                    k = float(r) / max(float(rho[nearest]), 1e-9)
                    where.append((mount.x + k * float(dx[nearest]), mount.y + k * float(dy[nearest])))
                    break
            out.append(ok)
        return out, np.array(where, dtype=float).reshape(-1, 2)
