"""The world a run drove through, read from the map and scenario files (shared spec v1).

The evaluation needs the whole world, not only what the daemon was told: the
map's walls and known polygons (`wheelchaird.mapfile`) and the scenario's
unmapped obstacles. The scenario is read here with a small model of just the
fields the evaluation uses (the daemon must not import the emulator's
reader); like every reader of the shared formats it ignores the rest.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from wheelchaird.chairconfig import format_validation_error, read_toml
from wheelchaird.errors import ConfigError
from wheelchaird.evaluate.geometry import Scene
from wheelchaird.mapfile import MapModel, load_map

__all__ = ["ScenarioFile", "load_scenario_file", "resolve_recorded_path", "scene_from_files", "scene_from_header"]

Point = tuple[float, float]


class _Model(BaseModel):
    model_config = ConfigDict(extra="ignore", frozen=True)


class _Pose(_Model):
    x: float
    y: float
    theta: float = 0.0


class _Point(_Model):
    x: float
    y: float


class _Circle(_Model):
    x: float
    y: float
    r: float = Field(gt=0.0)


class _Unmapped(_Model):
    name: str = ""
    circle: _Circle | None = None
    polygon: list[Point] | None = Field(default=None, min_length=3)

    @model_validator(mode="after")
    def _one_shape(self) -> _Unmapped:
        if (self.circle is None) == (self.polygon is None):
            raise ValueError("give exactly one of 'circle' or 'polygon'")
        return self


class ScenarioFile(_Model):
    """The fields of a scenario file the evaluation reads."""

    name: str = ""
    map: str
    start: _Pose
    goal: _Point
    goal_tolerance: float = Field(default=0.25, gt=0.0)
    time_limit: float = Field(gt=0.0)
    seed: int = Field(default=0, ge=0)
    unmapped: list[_Unmapped] = Field(default_factory=list)

    @property
    def start_pose(self) -> tuple[float, float, float]:
        return (self.start.x, self.start.y, self.start.theta)

    @property
    def goal_xy(self) -> tuple[float, float]:
        return (self.goal.x, self.goal.y)


def load_scenario_file(path: str | os.PathLike[str]) -> tuple[ScenarioFile, Path]:
    """The scenario at `path` and the absolute path of its map (relative to the scenario file)."""
    path = Path(path)
    data = read_toml(path)
    try:
        scenario = ScenarioFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc)) from exc
    map_path = (path.parent / scenario.map).resolve()
    if not map_path.is_file():
        raise ConfigError(f"{path}: map: no map file at {map_path}")
    return scenario, map_path


def _scene(world_map: MapModel, scenario: ScenarioFile | None, names: dict[str, str]) -> Scene:
    walls = np.asarray([[a, b] for a, b in world_map.walls], dtype=float).reshape(-1, 2, 2)
    polygons = tuple(np.asarray(p.points, dtype=float) for p in world_map.polygons)
    circles: list[tuple[float, float, float]] = []
    unmapped_polygons: list[np.ndarray] = []
    for obstacle in scenario.unmapped if scenario else []:
        if obstacle.circle is not None:
            circles.append((obstacle.circle.x, obstacle.circle.y, obstacle.circle.r))
        elif obstacle.polygon is not None:
            unmapped_polygons.append(np.asarray(obstacle.polygon, dtype=float))
    return Scene(
        walls=walls,
        polygons=polygons,
        unmapped_circles=np.asarray(circles, dtype=float).reshape(-1, 3),
        unmapped_polygons=tuple(unmapped_polygons),
        names=names,
    )


def scene_from_files(
    scenario_path: str | os.PathLike[str] | None = None, map_path: str | os.PathLike[str] | None = None
) -> Scene:
    """The world of a scenario (its map and unmapped obstacles), or of a bare map."""
    scenario = None
    if scenario_path is not None:
        scenario, scenario_map = load_scenario_file(scenario_path)
        map_path = map_path or scenario_map
    if map_path is None:
        raise ConfigError("evaluate: need a scenario or a map file to know the world")
    names = {"map": str(map_path)}
    if scenario_path is not None:
        names["scenario"] = str(scenario_path)
    return _scene(load_map(map_path), scenario, names)


def resolve_recorded_path(recorded: Any, telemetry_path: str | os.PathLike[str]) -> Path | None:
    """A file named in a telemetry header: as written, else relative to the telemetry file."""
    if not isinstance(recorded, str) or not recorded:
        return None
    candidate = Path(recorded)
    if candidate.is_file():
        return candidate
    beside = Path(telemetry_path).parent / candidate
    if not candidate.is_absolute() and beside.is_file():
        return beside
    return None


def scene_from_header(header: dict[str, Any], telemetry_path: str | os.PathLike[str]) -> Scene:
    """The world of a recorded run, from the scenario (else the map) its header names."""
    scenario = resolve_recorded_path(header.get("scenario"), telemetry_path)
    if scenario is not None:
        return scene_from_files(scenario_path=scenario)
    map_path = resolve_recorded_path(header.get("map"), telemetry_path)
    if map_path is not None:
        return scene_from_files(map_path=map_path)
    raise ConfigError(
        f"{telemetry_path}: the header names no readable scenario ({header.get('scenario')!r}) "
        f"or map ({header.get('map')!r}); pass --scenario or --map"
    )

