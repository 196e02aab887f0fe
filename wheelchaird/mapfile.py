"""The daemon's knowledge of the building: a map file (walls and known polygons) as segments."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from wheelchaird.chairconfig import format_validation_error, read_toml
from wheelchaird.errors import ConfigError

__all__ = ["MapModel", "MapPolygon", "load_map"]

Point = tuple[float, float]

_MIN_SEGMENT_M = 1e-6


def _check_point(p: Point) -> Point:
    if not (math.isfinite(p[0]) and math.isfinite(p[1])):
        raise ValueError(f"point {p} is not finite")
    return p


class MapPolygon(BaseModel):
    """A known piece of furniture: a closed polygon whose edges act as walls."""

    model_config = ConfigDict(extra="ignore", frozen=True)
    name: str = ""
    points: list[Point] = Field(min_length=3)

    @field_validator("points")
    @classmethod
    def _points(cls, pts: list[Point]) -> list[Point]:
        for p in pts:
            _check_point(p)
        # A closed polygon: a repeated first point at the end is tolerated.
        if len(pts) > 3 and pts[0] == pts[-1]:
            pts = pts[:-1]
        area2 = sum(pts[i][0] * pts[(i + 1) % len(pts)][1] - pts[(i + 1) % len(pts)][0] * pts[i][1] for i in range(len(pts)))
        if abs(area2) < 1e-9:
            raise ValueError("polygon has zero area")
        return pts


class MapModel(BaseModel):
    """A map (shared spec v1): straight walls and known polygons, metres."""

    model_config = ConfigDict(extra="ignore", frozen=True)
    name: str = ""
    walls: list[tuple[Point, Point]] = Field(default_factory=list)
    polygons: list[MapPolygon] = Field(default_factory=list)

    @field_validator("walls")
    @classmethod
    def _walls(cls, walls: list[tuple[Point, Point]]) -> list[tuple[Point, Point]]:
        for i, (a, b) in enumerate(walls):
            _check_point(a)
            _check_point(b)
            if math.hypot(b[0] - a[0], b[1] - a[1]) < _MIN_SEGMENT_M:
                raise ValueError(f"wall {i} has zero length")
        return walls

    def segments(self) -> np.ndarray:
        """Every wall and polygon edge as rows (x1, y1, x2, y2), shape (N, 4)."""
        rows: list[tuple[float, float, float, float]] = [(a[0], a[1], b[0], b[1]) for a, b in self.walls]
        for poly in self.polygons:
            pts = poly.points
            for i in range(len(pts)):
                a, b = pts[i], pts[(i + 1) % len(pts)]
                if math.hypot(b[0] - a[0], b[1] - a[1]) >= _MIN_SEGMENT_M:
                    rows.append((a[0], a[1], b[0], b[1]))
        return np.asarray(rows, dtype=float).reshape(-1, 4)

    def bounds(self) -> tuple[float, float, float, float] | None:
        """(xmin, ymin, xmax, ymax) of the map's outline (all walls and polygons), None if empty."""
        seg = self.segments()
        if seg.size == 0:
            return None
        xs = np.concatenate([seg[:, 0], seg[:, 2]])
        ys = np.concatenate([seg[:, 1], seg[:, 3]])
        return float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())

    def contains_free(self, x: float, y: float, clearance: float = 0.0) -> bool:
        """True when (x, y) is a place the chair may be asked to go.

        The point must lie inside the map's bounding outline (shrunk by
        `clearance`), outside every known polygon, and at least `clearance`
        from every wall and polygon edge. A non-finite point is never free.
        """
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(clearance)):
            return False
        box = self.bounds()
        if box is None:
            return True
        xmin, ymin, xmax, ymax = box
        if not (xmin + clearance <= x <= xmax - clearance and ymin + clearance <= y <= ymax - clearance):
            return False
        for poly in self.polygons:
            if _inside_polygon(x, y, poly.points):
                return False
        if clearance > 0.0:
            seg = self.segments()
            if float(_point_segment_distances(x, y, seg).min()) < clearance:
                return False
        return True


def _inside_polygon(x: float, y: float, pts: list[Point]) -> bool:
    """Even-odd ray casting."""
    inside = False
    n = len(pts)
    for i in range(n):
        x1, y1 = pts[i]
        x2, y2 = pts[(i + 1) % n]
        if (y1 > y) != (y2 > y):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < xc:
                inside = not inside
    return inside


def _point_segment_distances(x: float, y: float, seg: np.ndarray) -> np.ndarray:
    ax, ay, bx, by = seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3]
    dx, dy = bx - ax, by - ay
    t = np.clip(((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
    return np.hypot(ax + t * dx - x, ay + t * dy - y)


def load_map(path: Path | str) -> MapModel:
    """Load and validate a map file; errors name the file and the field."""
    data = read_toml(path)
    try:
        return MapModel.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc)) from exc
